"""Property-based: whatever bytes arrive, the decoder returns a valid message or raises
DecodeError, never anything else."""

import math

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm import codec
from swarm.errors import DecodeError
from swarm.messages import MESSAGE_TYPES, Camera, Command, Header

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
