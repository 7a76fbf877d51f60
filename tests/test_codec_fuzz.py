"""Property-based: whatever bytes arrive, the decoder returns a valid message or raises
DecodeError, never anything else."""

import logging
import math

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.core import codec
from swarm.core.bus import Rejections
from swarm.core.errors import DecodeError
from swarm.core.messages import MESSAGE_TYPES, Camera, Command, Header

wire_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=20) | st.binary(max_size=64),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=30,
)


def _decodes_or_refuses(data: bytes, cls) -> None:
    try:
        msg = codec.decode(data, cls)
    except DecodeError as exc:
        assert exc.reason in {"not_msgpack", "wrong_type", "missing_field", "out_of_range", "non_finite",
                              "too_large", "bad_shape", "bad_array"}
        return
    assert isinstance(msg, cls)
    for name in msg.__dataclass_fields__:
        v = getattr(msg, name)
        if isinstance(v, float):
            assert math.isfinite(v)


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(st.binary(max_size=300), st.sampled_from(MESSAGE_TYPES))
def test_random_bytes(data, cls):
    _decodes_or_refuses(data, cls)


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow], deadline=None)
@given(wire_values, st.sampled_from(MESSAGE_TYPES))
def test_random_msgpack_structures(value, cls):
    _decodes_or_refuses(msgpack.packb(value, use_bin_type=True), cls)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["header", "uav_id", "vel_cmd_xy", "compute_ms"]), wire_values)
def test_one_field_of_a_valid_command_replaced(field, value):
    wire = codec.to_wire(_cmd())
    wire[field] = value
    _decodes_or_refuses(msgpack.packb(wire, use_bin_type=True), Command)


@settings(max_examples=200, deadline=None)
@given(st.sampled_from(["dtype", "shape", "data"]), wire_values)
def test_array_parts_replaced(part, value):
    wire = codec.to_wire(_camera())
    wire["depth_mm"][part] = value
    _decodes_or_refuses(msgpack.packb(wire, use_bin_type=True), Camera)


def _cmd() -> Command:
    return Command(Header("r", "uav-1", 1, 1, 0.1), 1, (0.5, 0.5))


def _camera() -> Camera:
    img = np.zeros((8, 8), np.uint16)
    return Camera(Header("r", "world", 1, 1, 0.1), 1, (0.0, 0.0, 3.0), 0.0, 4.0, 4.0, 4.0, 3.0, 0.1, 30.0, img, img)


# numpy's own dtype syntax, shapes inside the type, byte orders, structured and odd types
dtype_strings = (
    st.text(max_size=30)
    | st.builds(lambda dims, base: f"({','.join(map(str, dims))},){base}",
                st.lists(st.integers(-2**40, 2**40), min_size=1, max_size=3),
                st.sampled_from(["u2", "<u2", ">u2", "f8", "O", "V0", "S0"]))
    | st.sampled_from(["(99999999999,)u2", "u2,u2", "O", "V0", "S0", ">u2", "M8[99999999999999999999s]",
                       "uint16", "<u2", "|u1", "<f8", "U9999999999", "a" * 1000, "[('a','u2')]"])
)
shapes = st.lists(st.integers(-2**63, 2**64 - 1) | st.sampled_from([0, 1, 8, 2**31, 2**62]), max_size=4)


@settings(max_examples=300, deadline=None)
@given(dtype_strings, shapes)
def test_any_dtype_string_and_shape_is_decoded_or_refused(dtype, shape):
    wire = codec.to_wire(_camera())
    wire["depth_mm"]["dtype"] = dtype
    wire["depth_mm"]["shape"] = shape
    wire["depth_mm"]["data"] = b""
    _decodes_or_refuses(msgpack.packb(wire, use_bin_type=True), Camera)


def test_hostile_dtype_and_zero_sized_huge_shape_are_decode_errors():
    for dtype, shape in (("(99999999999,)u2", [8, 8]), ("<u2", [0, 2**62])):
        wire = codec.to_wire(_camera())
        wire["depth_mm"].update(dtype=dtype, shape=shape, data=b"")
        with pytest.raises(DecodeError) as exc:
            codec.decode(msgpack.packb(wire, use_bin_type=True), Camera)
        assert exc.value.reason in {"bad_array", "bad_shape"}


def test_refusal_logging_is_rate_limited(caplog):
    t = [0.0]
    rej = Rejections(now_s=lambda: t[0])
    with caplog.at_level(logging.WARNING, logger="swarm.core.bus"):
        for i in range(100):  # a flood: every sample on a key of its own
            rej.add(f"swarm/r/nbr/{i}/0/1", "bad_array", "x")
        assert len(caplog.records) == Rejections.LOG_BURST
        rej.add("swarm/r/nbr/0/0/1", "bad_array", "x")  # an old key: counted only
        t[0] += Rejections.LOG_WINDOW_S
        rej.add("swarm/r/nbr/999/0/1", "bad_array", "x")
    assert rej.total == 102 and rej.snapshot() == {"bad_array": 102}
    assert len(caplog.records) == Rejections.LOG_BURST + 1
    assert "95 refusals on keys not yet logged were held back" in caplog.records[-1].getMessage()
