"""The one codec: message dataclasses <-> msgpack bytes. The only user of msgpack.

Wire form: a msgpack map of field name -> value; the header is a nested map; arrays are maps
`{"dtype", "shape", "data"}` with raw little-endian bytes. Decoding validates every field
against the class's type hints and field metadata (types, lengths, finiteness, ranges, dtypes,
shapes, sizes) and raises `DecodeError` with a short reason code, for any input and nothing
else; it never returns a half-valid message. The checks of each class are built once from its
hints, so a message costs no reflection.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import types
import typing
from collections.abc import Callable
from functools import cache
from typing import Any, TypeVar

import msgpack
import numpy as np

from swarm.core.errors import DecodeError
from swarm.core.messages import SCHEMA_VERSION

T = TypeVar("T")

MAX_MESSAGE_BYTES = 8 * 1024 * 1024
_ARRAY_KEYS = {"dtype", "shape", "data"}


def encode(msg: Any) -> bytes:
    return msgpack.packb(_encoder(type(msg))(msg), use_bin_type=True)


def pack_wire(wire: Any) -> bytes:
    """msgpack bytes of a wire structure (tools use it to craft malformed input)."""
    return msgpack.packb(wire, use_bin_type=True)


def to_wire(value: Any) -> Any:
    """A message as its wire structure: maps, lists, numbers, strings, bytes."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_wire(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, np.ndarray):
        return _array_wire(value)
    if isinstance(value, tuple):
        return [to_wire(v) for v in value]
    return value


def _array_wire(value: np.ndarray) -> dict:
    arr = np.ascontiguousarray(value)
    return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}


@cache
def _encoder(cls: type) -> Callable[[Any], dict]:
    """The wire map of a `cls` message, built from its fields once (msgpack writes a tuple as
    the same array a list would be, so tuples pass as they are)."""
    parts = []
    for name, hint, _meta, _ in _spec(cls):
        if dataclasses.is_dataclass(hint):
            parts.append((name, _encoder(hint)))
        elif hint is np.ndarray:
            parts.append((name, _array_wire))
        else:
            parts.append((name, None))

    def enc(msg: Any) -> dict:
        return {name: getattr(msg, name) if conv is None else conv(getattr(msg, name)) for name, conv in parts}

    return enc


def content_type(cls: type) -> str:
    """The encoding every sample of `cls` carries on the wire (Zenoh's encoding field):
    msgpack, the message class and the schema version, e.g. application/msgpack;swarm/Command@1."""
    return f"application/msgpack;swarm/{cls.__name__}@{SCHEMA_VERSION}"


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
    try:
        msg = _decoder(cls)(wire)
    except _Invalid as bad:
        raise DecodeError(bad.reason, f"{cls.__name__}{''.join(reversed(bad.path))}: {bad.msg}") from None
    schema = getattr(getattr(msg, "header", None), "schema", SCHEMA_VERSION)
    if schema != SCHEMA_VERSION:  # another version's fields may mean other things: refused whole
        raise DecodeError("wrong_schema", f"{cls.__name__} of schema {schema}; this process speaks schema {SCHEMA_VERSION}")
    return msg


class _Invalid(Exception):
    """A field failed validation; `path` collects the field names on the way out."""

    def __init__(self, reason: str, msg: str):
        self.reason, self.msg, self.path = reason, msg, []


@cache
def _spec(cls: type) -> tuple[tuple[str, Any, dict, bool], ...]:
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        has_default = f.default is not dataclasses.MISSING or f.default_factory is not dataclasses.MISSING
        out.append((f.name, hints[f.name], dict(f.metadata), has_default))
    return tuple(out)


# Decoders are built once per message class from its type hints and metadata: a decode then
# calls one small checking function per field, with no reflection per message.

@cache
def _decoder(cls: type) -> Callable[[Any], Any]:
    fields = tuple((name, _field(hint, meta), has_default) for name, hint, meta, has_default in _spec(cls))

    def dec(wire: Any) -> Any:
        if type(wire) is not dict:
            raise _Invalid("wrong_type", f"expected a map, got {type(wire).__name__}")
        kwargs = {}
        for name, check, has_default in fields:
            if name in wire:
                try:
                    kwargs[name] = check(wire[name])
                except _Invalid as bad:
                    bad.path.append(f".{name}")
                    raise
            elif not has_default:
                bad = _Invalid("missing_field", "missing")
                bad.path.append(f".{name}")
                raise bad
        return cls(**kwargs)

    return dec


def _field(hint: Any, meta: dict) -> Callable[[Any], Any]:
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        inner = _field([a for a in typing.get_args(hint) if a is not type(None)][0], meta)
        return lambda raw: None if raw is None else inner(raw)
    if dataclasses.is_dataclass(hint):
        return _decoder(hint)
    if hint is np.ndarray:
        return lambda raw: _array(raw, meta)
    if hint is bool:
        return _bool
    if hint is int:
        return _int(meta)
    if hint is float:
        return _float(meta)
    if hint is str:
        return _str(meta)
    if origin is tuple:
        return _tuple(typing.get_args(hint), meta)
    raise TypeError(f"codec cannot handle {hint}")  # a bug in messages.py, not input


def _bool(raw: Any) -> bool:
    if raw is True or raw is False:
        return raw
    raise _Invalid("wrong_type", f"expected bool, got {type(raw).__name__}")


def _str(meta: dict) -> Callable[[Any], str]:
    max_len, choices = meta.get("max_len", 256), meta.get("choices")

    def check(raw: Any) -> str:
        if type(raw) is not str:
            raise _Invalid("wrong_type", f"expected str, got {type(raw).__name__}")
        if len(raw) > max_len:
            raise _Invalid("too_large", f"string of {len(raw)} characters")
        if choices is not None and raw not in choices:
            raise _Invalid("out_of_range", f"{raw[:40]!r} not one of {choices}")
        return raw

    return check


def _tuple(args: tuple, meta: dict) -> Callable[[Any], tuple]:
    if len(args) == 2 and args[1] is Ellipsis:
        item, max_len = _field(args[0], meta), meta.get("max_len", 1024)

        def check_var(raw: Any) -> tuple:
            if type(raw) is not list:
                raise _Invalid("wrong_type", f"expected a list, got {type(raw).__name__}")
            if len(raw) > max_len:
                raise _Invalid("too_large", f"list of {len(raw)} items")
            try:
                return tuple(map(item, raw))
            except _Invalid:
                _locate(raw, [item] * len(raw))
                raise

        return check_var
    items = tuple(_field(a, meta) for a in args)

    def check_fixed(raw: Any) -> tuple:
        if type(raw) is not list:
            raise _Invalid("wrong_type", f"expected a list, got {type(raw).__name__}")
        if len(raw) != len(items):
            raise _Invalid("bad_shape", f"expected {len(items)} items, got {len(raw)}")
        try:
            return tuple([check(v) for check, v in zip(items, raw)])
        except _Invalid:
            _locate(raw, items)
            raise

    return check_fixed


def _locate(raw: list, checks) -> None:
    """Re-check item by item (only after a failure) to name the item that failed."""
    for i, (check, v) in enumerate(zip(checks, raw)):
        try:
            check(v)
        except _Invalid as bad:
            bad.path.append(f"[{i}]")
            raise


def _int(meta: dict) -> Callable[[Any], int]:
    lo, hi = meta.get("lo", -math.inf), meta.get("hi", math.inf)

    def check(raw: Any) -> int:
        if type(raw) is not int:
            raise _Invalid("wrong_type", f"expected int, got {type(raw).__name__}")
        if not lo <= raw <= hi:
            raise _Invalid("out_of_range", f"{raw} outside [{meta.get('lo')}, {meta.get('hi')}]")
        return raw

    return check


def _float(meta: dict) -> Callable[[Any], float]:
    # bounds clipped to the finite floats, so one comparison also refuses inf and NaN
    lo = max(meta.get("lo", -math.inf), -sys.float_info.max)
    hi = min(meta.get("hi", math.inf), sys.float_info.max)

    def check(raw: Any) -> float:
        t = type(raw)
        if t is float:
            value = raw
        elif t is int:
            value = float(raw)
        else:
            raise _Invalid("wrong_type", f"expected float, got {t.__name__}")
        if not lo <= value <= hi:
            if not math.isfinite(value):
                raise _Invalid("non_finite", f"{value}")
            raise _Invalid("out_of_range", f"{value} outside [{meta.get('lo')}, {meta.get('hi')}]")
        return value

    return check


@cache
def _dtypes(name: str) -> dict[str, np.dtype]:
    """The spellings of dtype `name` a sender may use: its little-endian form (what `to_wire`
    writes, e.g. "<u2") and its name ("uint16")."""
    dt = np.dtype(name).newbyteorder("<")
    return {dt.str: dt, dt.name: dt}


def _array(raw: Any, meta: dict) -> np.ndarray:
    if type(raw) is not dict or raw.keys() != _ARRAY_KEYS:
        raise _Invalid("bad_array", f"expected a map with keys {sorted(_ARRAY_KEYS)}")
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    # the dtype string is compared, never parsed: numpy's parser raises ValueError, TypeError
    # (and more) for hostile strings such as "(99999999999,)u2"
    dt = _dtypes(meta["dtype"]).get(dtype) if type(dtype) is str else None
    if dt is None:
        raise _Invalid("bad_array", f"dtype {str(dtype)[:40]!r}, expected {meta['dtype']}")
    if (type(shape) is not list or len(shape) != meta["ndim"]
            or not all(type(s) is int and 0 <= s <= meta["max_elems"] for s in shape)):
        raise _Invalid("bad_shape", f"shape {str(shape)[:60]}, expected {meta['ndim']} dims "
                       f"of at most {meta['max_elems']}")
    n = math.prod(shape)
    if n > meta["max_elems"]:
        raise _Invalid("too_large", f"{n} elements > {meta['max_elems']}")
    if type(data) is not bytes or len(data) != n * dt.itemsize:
        raise _Invalid("bad_array", f"{len(data) if type(data) is bytes else type(data).__name__} bytes for shape {shape}")
    arr = np.frombuffer(data, dtype=dt).reshape(shape)  # a read-only view of the received bytes
    if dt.kind == "f" and not np.isfinite(arr).all():
        raise _Invalid("non_finite", "array holds NaN or inf")
    return arr
