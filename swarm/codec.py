"""The one codec: message dataclasses <-> msgpack bytes. The only user of msgpack.

Wire form: a msgpack map of field name -> value; the header is a nested map; arrays are maps
`{"dtype", "shape", "data"}` with raw little-endian bytes. Decoding validates every field
against the class's type hints and field metadata (types, lengths, finiteness, ranges, dtypes,
shapes, sizes) and raises `DecodeError` with a short reason code; it never returns a
half-valid message.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from functools import cache
from typing import Any, TypeVar

import msgpack
import numpy as np

from swarm.errors import DecodeError

T = TypeVar("T")

MAX_MESSAGE_BYTES = 8 * 1024 * 1024
_ARRAY_KEYS = {"dtype", "shape", "data"}


def encode(msg: Any) -> bytes:
    return pack_wire(to_wire(msg))


def pack_wire(wire: Any) -> bytes:
    """msgpack bytes of a wire structure (tools use it to craft malformed input)."""
    return msgpack.packb(wire, use_bin_type=True)


def to_wire(value: Any) -> Any:
    """A message as its wire structure: maps, lists, numbers, strings, bytes."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_wire(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        arr = np.ascontiguousarray(value)
        return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}
    if isinstance(value, tuple):
        return [to_wire(v) for v in value]
    return value


def decode(data: bytes | bytearray | memoryview, cls: type[T]) -> T:
    """Bytes -> a validated instance of `cls`; raises DecodeError(reason, detail)."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise DecodeError("too_large", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        wire = msgpack.unpackb(
            bytes(data), raw=False, strict_map_key=True, max_bin_len=MAX_MESSAGE_BYTES
        )
    except Exception as exc:  # msgpack raises many types (ValueError, TypeError, its own) for bad bytes
        raise DecodeError("not_msgpack", f"{cls.__name__}: {type(exc).__name__}: {str(exc)[:80]}") from None
    return _from_wire(wire, cls, cls.__name__)


@cache
def _spec(cls: type) -> tuple[tuple[str, Any, dict, bool], ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        out.append((f.name, hints[f.name], dict(f.metadata), has_default))
    return tuple(out)


def _from_wire(wire: Any, cls: type, where: str) -> Any:
    if not isinstance(wire, dict):
        raise DecodeError("wrong_type", f"{where}: expected a map, got {type(wire).__name__}")
    kwargs = {}
    for name, hint, meta, has_default in _spec(cls):
        path = f"{where}.{name}"
        if name not in wire:
            if has_default:
                continue
            raise DecodeError("missing_field", path)
        kwargs[name] = _value(wire[name], hint, meta, path)
    return cls(**kwargs)


def _value(raw: Any, hint: Any, meta: dict, path: str) -> Any:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(hint) if a is not type(None)]
        if raw is None:
            return None
        return _value(raw, args[0], meta, path)
    if dataclasses.is_dataclass(hint):
        return _from_wire(raw, hint, path)
    if hint is np.ndarray:
        return _array(raw, meta, path)
    if hint is bool:
        if not isinstance(raw, bool):
            raise DecodeError("wrong_type", f"{path}: expected bool, got {type(raw).__name__}")
        return raw
    if hint is int:
        return _int(raw, meta, path)
    if hint is float:
        return _float(raw, meta, path)
    if hint is str:
        if not isinstance(raw, str):
            raise DecodeError("wrong_type", f"{path}: expected str, got {type(raw).__name__}")
        if len(raw) > meta.get("max_len", 256):
            raise DecodeError("too_large", f"{path}: string of {len(raw)} characters")
        if "choices" in meta and raw not in meta["choices"]:
            raise DecodeError("out_of_range", f"{path}: {raw!r} not one of {meta['choices']}")
        return raw
    if origin is tuple:
        return _tuple(raw, typing.get_args(hint), meta, path)
    raise TypeError(f"codec cannot handle {hint} at {path}")  # a bug in messages.py, not input


def _tuple(raw: Any, args: tuple, meta: dict, path: str) -> tuple:
    if not isinstance(raw, list):
        raise DecodeError("wrong_type", f"{path}: expected a list, got {type(raw).__name__}")
    if len(args) == 2 and args[1] is Ellipsis:
        if len(raw) > meta.get("max_len", 1024):
            raise DecodeError("too_large", f"{path}: list of {len(raw)} items")
        return tuple(_value(v, args[0], meta, f"{path}[{i}]") for i, v in enumerate(raw))
    if len(raw) != len(args):
        raise DecodeError("bad_shape", f"{path}: expected {len(args)} items, got {len(raw)}")
    return tuple(_value(v, a, meta, f"{path}[{i}]") for i, (v, a) in enumerate(zip(raw, args)))


def _int(raw: Any, meta: dict, path: str) -> int:
    if isinstance(raw, bool) or not isinstance(raw, int):
        raise DecodeError("wrong_type", f"{path}: expected int, got {type(raw).__name__}")
    if not meta.get("lo", -math.inf) <= raw <= meta.get("hi", math.inf):
        raise DecodeError("out_of_range", f"{path}: {raw} outside [{meta.get('lo')}, {meta.get('hi')}]")
    return raw


def _float(raw: Any, meta: dict, path: str) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise DecodeError("wrong_type", f"{path}: expected float, got {type(raw).__name__}")
    value = float(raw)
    if not math.isfinite(value):
        raise DecodeError("non_finite", f"{path}: {value}")
    if not meta.get("lo", -math.inf) <= value <= meta.get("hi", math.inf):
        raise DecodeError("out_of_range", f"{path}: {value} outside [{meta.get('lo')}, {meta.get('hi')}]")
    return value


@cache
def _dtypes(name: str) -> dict[str, np.dtype]:
    """The spellings of dtype `name` a sender may use: its little-endian form (what `to_wire`
    writes, e.g. "<u2") and its name ("uint16")."""
    dt = np.dtype(name).newbyteorder("<")
    return {dt.str: dt, dt.name: dt}


def _array(raw: Any, meta: dict, path: str) -> np.ndarray:
    if not isinstance(raw, dict) or set(raw) != _ARRAY_KEYS:
        raise DecodeError("bad_array", f"{path}: expected a map with keys {sorted(_ARRAY_KEYS)}")
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    # the dtype string is compared, never parsed: numpy's parser raises ValueError, TypeError
    # (and more) for hostile strings such as "(99999999999,)u2"
    dt = _dtypes(meta["dtype"]).get(dtype) if isinstance(dtype, str) else None
    if dt is None:
        raise DecodeError("bad_array", f"{path}: dtype {str(dtype)[:40]!r}, expected {meta['dtype']}")
    if (not isinstance(shape, list) or len(shape) != meta["ndim"]
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= meta["max_elems"]
                       for s in shape)):
        raise DecodeError("bad_shape", f"{path}: shape {str(shape)[:60]}, expected {meta['ndim']} dims "
                          f"of at most {meta['max_elems']}")
    n = math.prod(shape)
    if n > meta["max_elems"]:
        raise DecodeError("too_large", f"{path}: {n} elements > {meta['max_elems']}")
    if not isinstance(data, bytes) or len(data) != n * dt.itemsize:
        raise DecodeError("bad_array", f"{path}: {len(data) if isinstance(data, bytes) else type(data).__name__} bytes for shape {shape}")
    arr = np.frombuffer(data, dtype=dt).reshape(shape)
    if dt.kind == "f" and not np.isfinite(arr).all():
        raise DecodeError("non_finite", f"{path}: array holds NaN or inf")
    return arr
