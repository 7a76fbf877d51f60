"""Codec round trips and every rejection path."""

import math

import msgpack
import numpy as np
import pytest

from swarm.core import codec
from swarm.core.errors import DecodeError
from swarm.core.messages import (
    MESSAGE_TYPES,
    Camera,
    Command,
    Debug,
    Event,
    Header,
    Hold,
    NeighbourState,
    Status,
    Tick,
    UavState,
)

H = Header("run1", "world", 7, 12, 1.2)


def samples():
    img = np.arange(128 * 128, dtype=np.uint16).reshape(128, 128)
    return [
        Tick(H, 0.1, (0, 1, 2)),
        UavState(H, 3, (1.0, 2.0, 3.0), (0.5, -0.5, 0.0), 0.3, (0.0, 0.0), (45.0, 0.0), "arrived"),
        Camera(H, 3, (1.0, 2.0, 3.0), 0.1, 64.0, 64.0, 64.0, 64.0, 0.1, 30.0, img, img[::-1].copy()),
        Command(H, 3, (1.5, -0.25), 0.42),
        NeighbourState(H, 3, (1.0, 2.0, 3.0), (0.1, 0.2, 0.0), True),
        Status(H, (0, 1), (2,), (1,), 0, 1, 0.7, 1.2, 5, True),
        Event(H, "collision", 2, "obstacle 3"),
        Hold(H, 40),
        Debug(H, 3, "oapf", (1.0, 0.0), (0.0, 1.0), (0.1, 0.1), (1.0, 1.0), (3.0, 4.0), 0.5, (1, 2),
              np.array([[14.0, 1.2, 1.5, 0.3]])),
    ]


def test_every_message_type_has_a_sample():
    assert {type(m) for m in samples()} == set(MESSAGE_TYPES)


@pytest.mark.parametrize("msg", samples(), ids=lambda m: type(m).__name__)
def test_round_trip(msg):
    back = codec.decode(codec.encode(msg), type(msg))
    for name in msg.__dataclass_fields__:
        a, b = getattr(msg, name), getattr(back, name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
        else:
            assert a == b, name


@pytest.mark.parametrize("msg", samples() + [Tick(H, 0.1, (0, 1), ((0, -1, 2), (1, 3, 4))),
                                       Command(H, 3, (1.5, -0.25), 0.42, 7, (-2, 5))],
                         ids=lambda m: type(m).__name__)
def test_the_compiled_encoder_writes_the_wire_format_byte_for_byte(msg):
    """The wire format is the map of field name -> value, nested maps, arrays as maps: the
    per-class encoder writes exactly the bytes of that structure."""
    assert codec.encode(msg) == msgpack.packb(codec.to_wire(msg), use_bin_type=True)


def test_a_refusal_names_the_field_that_failed():
    with pytest.raises(DecodeError) as exc:
        codec.decode(_mutated(CMD, ["vel_cmd_xy"], [0.0, math.inf]), Command)
    assert exc.value.detail.startswith("Command.vel_cmd_xy[1]: ")
    with pytest.raises(DecodeError) as exc:
        codec.decode(_mutated(CMD, ["header", "run"], KeyError), Command)
    assert exc.value.reason == "missing_field" and exc.value.detail.startswith("Command.header.run")


def test_defaults_fill_fields_an_older_sender_did_not_send():
    wire = msgpack.unpackb(codec.encode(Command(H, 1, (0.0, 0.0), 2.0)))
    del wire["compute_ms"]
    assert codec.decode(msgpack.packb(wire), Command).compute_ms == 0.0


def test_unknown_fields_from_a_newer_sender_are_ignored():
    wire = msgpack.unpackb(codec.encode(Command(H, 1, (0.0, 0.0))))
    wire["future_field"] = [1, 2, 3]
    assert codec.decode(msgpack.packb(wire), Command).uav_id == 1


def _mutated(msg, path, value):
    wire = msgpack.unpackb(codec.encode(msg))
    node = wire
    for p in path[:-1]:
        node = node[p]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return msgpack.packb(wire, use_bin_type=True)


CMD = Command(H, 1, (0.5, 0.5))
CAM = samples()[2]


@pytest.mark.parametrize("data,cls,reason", [
    (b"\xc1\xff\x00garbage", Command, "not_msgpack"),
    (msgpack.packb([1, 2, 3]), Command, "wrong_type"),
    (_mutated(CMD, ["uav_id"], KeyError), Command, "missing_field"),
    (_mutated(CMD, ["header", "run"], KeyError), Command, "missing_field"),
    (_mutated(CMD, ["uav_id"], "1"), Command, "wrong_type"),
    (_mutated(CMD, ["uav_id"], True), Command, "wrong_type"),
    (_mutated(CMD, ["uav_id"], -5), Command, "out_of_range"),
    (_mutated(CMD, ["vel_cmd_xy"], [1.0]), Command, "bad_shape"),
    (_mutated(CMD, ["vel_cmd_xy"], [math.nan, 0.0]), Command, "non_finite"),
    (_mutated(CMD, ["vel_cmd_xy"], [math.inf, 0.0]), Command, "non_finite"),
    (_mutated(CMD, ["vel_cmd_xy"], [1e6, 0.0]), Command, "out_of_range"),
    (_mutated(CMD, ["vel_cmd_xy"], "fast"), Command, "wrong_type"),
    (_mutated(CMD, ["header", "tick"], -1), Command, "out_of_range"),
    (_mutated(CMD, ["header", "run"], "x" * 1000), Command, "too_large"),
    (_mutated(CMD, ["header"], 5), Command, "wrong_type"),
    (_mutated(Event(H, "arrival"), ["kind"], "explosion"), Event, "out_of_range"),
    (_mutated(CAM, ["depth_mm", "dtype"], "<f8"), Camera, "bad_array"),
    (_mutated(CAM, ["depth_mm", "dtype"], "no-such-dtype"), Camera, "bad_array"),
    (_mutated(CAM, ["depth_mm", "shape"], [128]), Camera, "bad_shape"),
    (_mutated(CAM, ["depth_mm", "shape"], [64, 64]), Camera, "bad_array"),
    (_mutated(CAM, ["depth_mm", "shape"], [100000, 100000]), Camera, "too_large"),
    (_mutated(CAM, ["depth_mm", "data"], b"\x00" * 10), Camera, "bad_array"),
    (_mutated(CAM, ["depth_mm"], [1, 2]), Camera, "bad_array"),
    (_mutated(Tick(H, 0.1, (1,)), ["live"], list(range(5000))), Tick, "too_large"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_rejections(data, cls, reason):
    with pytest.raises(DecodeError) as exc:
        codec.decode(data, cls)
    assert exc.value.reason == reason


def test_nan_inside_a_float_array_is_rejected():
    dbg = samples()[-1]
    bad = Debug(H, 3, "oapf", (1.0, 0.0), (0.0, 1.0), (0.1, 0.1), (1.0, 1.0), None, 0.5, (),
                np.array([[math.nan, 0.0, 1.0, 0.0]]))
    assert codec.decode(codec.encode(dbg), Debug).obstacles.shape == (1, 4)
    with pytest.raises(DecodeError) as exc:
        codec.decode(codec.encode(bad), Debug)
    assert exc.value.reason == "non_finite"


def test_oversized_payload_is_rejected_before_parsing():
    with pytest.raises(DecodeError) as exc:
        codec.decode(b"\x00" * (codec.MAX_MESSAGE_BYTES + 1), Command)
    assert exc.value.reason == "too_large"


def test_decoded_arrays_are_read_only_views_not_copies_of_garbage():
    back = codec.decode(codec.encode(CAM), Camera)
    assert not back.depth_mm.flags.writeable
    assert back.depth_mm[5, 7] == CAM.depth_mm[5, 7]


def test_a_message_of_another_schema_version_is_refused_naming_both():
    from swarm.core.messages import SCHEMA_VERSION, Command, Header

    later = codec.encode(Command(Header("r", "uav-0", 1, 2, 0.2, schema=SCHEMA_VERSION + 1), 0, (1.0, 0.0)))
    with pytest.raises(DecodeError, match=f"Command of schema {SCHEMA_VERSION + 1}; this process speaks schema {SCHEMA_VERSION}") as err:
        codec.decode(later, Command)
    assert err.value.reason == "wrong_schema"


def test_numpy_scalars_are_written_as_msgpack_writes_them_and_int64_is_refused():
    """Messages built from numpy arithmetic hold float64 scalars: written as plain floats."""
    msg = NeighbourState(H, 3, (np.float64(1.25), 2.0, np.float64(3.0)), (0.1, np.float64(-0.2), 0.0))
    assert codec.encode(msg) == msgpack.packb(codec.to_wire(msg), use_bin_type=True)
    assert codec.decode(codec.encode(msg), NeighbourState).pos_world == (1.25, 2.0, 3.0)
    with pytest.raises(TypeError):
        codec.encode(Hold(H, np.int64(4)))


def test_bytes_that_are_not_msgpack_throughout_are_refused_as_such_before_a_bad_field():
    wire = msgpack.unpackb(codec.encode(CMD))
    wire["uav_id"] = "one"
    with pytest.raises(DecodeError) as exc:
        codec.decode(msgpack.packb(wire) + b"\xc1", Command)
    assert exc.value.reason == "not_msgpack"


def test_an_array_is_checked_keys_then_dtype_then_shape():
    wire = msgpack.unpackb(codec.encode(CAM))
    wire["depth_mm"].update(dtype="<f8", shape=[128])
    with pytest.raises(DecodeError) as exc:
        codec.decode(msgpack.packb(wire, use_bin_type=True), Camera)
    assert exc.value.reason == "bad_array" and exc.value.detail.startswith("Camera.depth_mm")
    wire["depth_mm"]["dtype"] = "<u2"
    with pytest.raises(DecodeError) as exc:
        codec.decode(msgpack.packb(wire, use_bin_type=True), Camera)
    assert exc.value.reason == "bad_shape" and exc.value.detail.startswith("Camera.depth_mm.shape")


@pytest.mark.parametrize("where", ["whole", "an unknown field", "after a bad field"])
def test_input_nested_too_deep_is_refused_as_not_msgpack(where):
    deep = b"\x91" * 200_000 + b"\xc0"  # an array in an array ... 200000 deep
    good = codec.encode(CMD)
    data = {"whole": deep,
            "an unknown field": bytes([good[0] + 1]) + good[1:] + b"\xa1x" + deep,
            "after a bad field": b"\x82\xa6uav_id\xa3one\xa1x" + deep}[where]
    with pytest.raises(DecodeError) as exc:
        codec.decode(data, Command)
    assert exc.value.reason == "not_msgpack"


def _map_of(pairs) -> bytes:
    """A msgpack map of `pairs` as they are, a key twice included."""
    out = bytes([0x80 + len(pairs)])
    for k, v in pairs:
        out += msgpack.packb(k) + msgpack.packb(v, use_bin_type=True)
    return out


@pytest.mark.parametrize("cls,key,first,last", [
    (Command, "header", {**codec.to_wire(H), "t_sim": math.inf}, 5),
    (Command, "vel_cmd_xy", [1e9, 0.0], 7),
    (Camera, "depth_mm", {**codec.to_wire(CAM)["depth_mm"], "shape": [1]}, 3),
    (Command, "uav_id", 1, 2),
])
def test_a_key_twice_in_a_map_is_decoded_or_refused(cls, key, first, last):
    wire = codec.to_wire(CMD if cls is Command else CAM)
    data = _map_of([(key, first), (key, last)] + [(k, v) for k, v in wire.items() if k != key])
    try:
        msg = codec.decode(data, cls)
    except DecodeError:
        return
    assert getattr(msg, key) in (first, last)
