"""The one codec: message dataclasses <-> msgpack bytes. The only user of msgspec.

Wire form: a msgpack map of field name -> value; the header is a nested map; arrays are maps
`{"dtype", "shape", "data"}` with raw little-endian bytes. Decoding validates every field
against the class's type hints and field metadata (types, lengths, finiteness, ranges, dtypes,
shapes, sizes) and raises `DecodeError` with a short reason code, for any input and nothing
else; it never returns a half-valid message.

msgspec does the work in C: each message class has a msgspec Struct built once from its hints
and metadata, the bounds as `Meta` constraints (floats' bounds clipped to the finite floats, so
they also refuse inf and NaN), string choices as `Literal`s. What msgspec cannot state is
checked in Python after it: an array's dtype, its element count against its shape and size,
and finiteness. A refusal's msgspec message is then translated to the reason code.
"""

from __future__ import annotations

import dataclasses
import math
import re
import sys
import types
import typing
from collections.abc import Callable
from functools import cache
from typing import Annotated, Any, Literal, TypeVar

import msgspec
import numpy as np

from swarm.core.errors import DecodeError
from swarm.core.messages import SCHEMA_VERSION

T = TypeVar("T")

MAX_MESSAGE_BYTES = 8 * 1024 * 1024
_ARRAY_PARTS = ("dtype", "shape", "data")


def _enc_hook(value: Any) -> Any:
    """What msgspec does not write itself, as msgpack-python writes it: arrays as their wire map,
    subclasses of float, int and str (numpy's float64) as the base value; nothing else."""
    if isinstance(value, np.ndarray):  # as _array_wire, the data a view (msgspec copies it once, into the bytes)
        arr = np.ascontiguousarray(value)
        return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.data}
    for base in (float, int, str):
        if isinstance(value, base):
            return base(value)
    raise TypeError(f"codec cannot encode {type(value).__name__}")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_enc_hook)
_WIRE_ENCODER = msgspec.msgpack.Encoder()


def encode(msg: Any) -> bytes:
    """msgspec writes a dataclass as the map of its fields in order, a tuple as an array."""
    return _ENCODER.encode(msg)


def pack_wire(wire: Any) -> bytes:
    """msgpack bytes of a wire structure (tools use it to craft malformed input)."""
    return _WIRE_ENCODER.encode(wire)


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


def content_type(cls: type) -> str:
    """The encoding every sample of `cls` carries on the wire (Zenoh's encoding field):
    msgpack, the message class and the schema version, e.g. application/msgpack;swarm/Command@1."""
    return f"application/msgpack;swarm/{cls.__name__}@{SCHEMA_VERSION}"


def decode(data: bytes | bytearray | memoryview, cls: type[T]) -> T:
    """Bytes -> a validated instance of `cls`; raises DecodeError(reason, detail)."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise DecodeError("too_large", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    if type(data) is not bytes:  # decoded arrays are views of these bytes: never of a mutable buffer
        data = bytes(data)
    decoder, convert = _decoder(cls)
    try:
        msg = convert(decoder.decode(data))
    except msgspec.ValidationError as exc:
        reason, where, detail = _translate(str(exc), cls, data)
        raise DecodeError(reason, f"{cls.__name__}{where}: {detail}") from None
    except (msgspec.DecodeError, RecursionError) as exc:  # RecursionError: nested deeper than msgspec goes
        raise DecodeError("not_msgpack", f"{cls.__name__}: {str(exc)[:80]}") from None
    except _Invalid as bad:
        raise DecodeError(bad.reason, f"{cls.__name__}{''.join(reversed(bad.path))}: {bad.msg}") from None
    schema = getattr(getattr(msg, "header", None), "schema", SCHEMA_VERSION)
    if schema != SCHEMA_VERSION:  # another version's fields may mean other things: refused whole
        raise DecodeError("wrong_schema", f"{cls.__name__} of schema {schema}; this process speaks schema {SCHEMA_VERSION}")
    return msg


class _Invalid(Exception):
    """An array failed the checks after msgspec; `path` collects the field names on the way out."""

    def __init__(self, reason: str, msg: str):
        self.reason, self.msg, self.path = reason, msg, []


@cache
def _spec(cls: type) -> tuple[tuple[str, Any, dict, Any], ...]:
    """(name, hint, metadata, default or NODEFAULT) of each field of message class `cls`."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            default = f.default
        elif f.default_factory is not dataclasses.MISSING:
            default = f.default_factory()  # only the arrays' empty defaults: read-only, shared
            if isinstance(default, np.ndarray):
                default.flags.writeable = False
        else:
            default = msgspec.NODEFAULT
        out.append((f.name, hints[f.name], dict(f.metadata), default))
    return tuple(out)


# Built once per message class: a msgspec Decoder of its Struct, and the function that makes the
# Struct it returns the message (nested messages and arrays converted, the arrays checked).

@cache
def _decoder(cls: type) -> tuple[msgspec.msgpack.Decoder, Callable[[Any], Any]]:
    struct, convert = _struct(cls)
    return msgspec.msgpack.Decoder(struct), convert


@cache
def _struct(cls: type) -> tuple[type, Callable[[Any], Any]]:
    fields, converts = [], []
    for i, (name, hint, meta, default) in enumerate(_spec(cls)):
        typ, conv = _field(hint, meta)
        fields.append((name, typ, default))
        if conv is not None:
            converts.append((i, conv))
    struct = msgspec.defstruct(f"{cls.__name__}Wire", fields)
    astuple = msgspec.structs.astuple

    def convert(s: Any) -> Any:
        values = astuple(s)
        if converts:
            values = list(values)
            for i, conv in converts:
                try:
                    values[i] = conv(values[i])
                except _Invalid as bad:
                    bad.path.append(f".{struct.__struct_fields__[i]}")
                    raise
        return cls(*values)

    return struct, convert


def _field(hint: Any, meta: dict) -> tuple[Any, Callable[[Any], Any] | None]:
    """The msgspec type of a field, and the conversion its decoded value needs (None: none)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        typ, conv = _field([a for a in typing.get_args(hint) if a is not type(None)][0], meta)
        return typ | None, None if conv is None else (lambda v: None if v is None else conv(v))
    if dataclasses.is_dataclass(hint):
        return _struct(hint)
    if hint is np.ndarray:
        return _array_struct(meta["ndim"], meta["max_elems"]), lambda v: _array(v, meta)
    if hint is bool:
        return bool, None
    if hint is int:
        return Annotated[int, msgspec.Meta(**_bounds(meta))], None
    if hint is float:
        lo = max(meta.get("lo", -math.inf), -sys.float_info.max)
        hi = min(meta.get("hi", math.inf), sys.float_info.max)
        return Annotated[float, msgspec.Meta(ge=float(lo), le=float(hi))], None
    if hint is str:
        if meta.get("choices") is not None:
            return Literal[tuple(meta["choices"])], None
        return Annotated[str, msgspec.Meta(max_length=meta.get("max_len", 256))], None
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            item, conv = _field(args[0], meta)
            if conv is not None:
                raise TypeError(f"codec cannot convert the items of {hint}")  # a bug in messages.py
            return Annotated[tuple[item, ...], msgspec.Meta(max_length=meta.get("max_len", 1024))], None
        items = [_field(a, meta) for a in args]
        if any(c is not None for _, c in items):
            raise TypeError(f"codec cannot convert the items of {hint}")  # a bug in messages.py
        return tuple[tuple(t for t, _ in items)], None
    raise TypeError(f"codec cannot handle {hint}")  # a bug in messages.py, not input


def _bounds(meta: dict) -> dict:
    return {k: v for k, v in (("ge", meta.get("lo")), ("le", meta.get("hi"))) if v is not None}


@cache
def _array_struct(ndim: int, max_elems: int) -> type:
    """An array's wire map: exactly the keys dtype, shape (`ndim` sizes of at most `max_elems`)
    and data; the data a view of the received bytes."""
    size = Annotated[int, msgspec.Meta(ge=0, le=max_elems)]
    shape = Annotated[list[size], msgspec.Meta(min_length=ndim, max_length=ndim)]
    return msgspec.defstruct(f"Array{ndim}x{max_elems}", [("dtype", str), ("shape", shape), ("data", memoryview)],
                             forbid_unknown_fields=True)


@cache
def _dtypes(name: str) -> dict[str, np.dtype]:
    """The spellings of dtype `name` a sender may use: its little-endian form (what `to_wire`
    writes, e.g. "<u2") and its name ("uint16")."""
    dt = np.dtype(name).newbyteorder("<")
    return {dt.str: dt, dt.name: dt}


def _array(raw: Any, meta: dict) -> np.ndarray:
    if type(raw) is np.ndarray:  # the field's default
        return raw
    # the dtype string is compared, never parsed: numpy's parser raises ValueError, TypeError
    # (and more) for hostile strings such as "(99999999999,)u2"
    dt = _dtypes(meta["dtype"]).get(raw.dtype)
    if dt is None:
        raise _Invalid("bad_array", f"dtype {raw.dtype[:40]!r}, expected {meta['dtype']}")
    n = math.prod(raw.shape)
    if n > meta["max_elems"]:
        raise _Invalid("too_large", f"{n} elements > {meta['max_elems']}")
    if len(raw.data) != n * dt.itemsize:
        raise _Invalid("bad_array", f"{len(raw.data)} bytes for shape {raw.shape}")
    arr = np.frombuffer(raw.data, dtype=dt).reshape(raw.shape)  # a read-only view of the received bytes
    if dt.kind == "f" and not np.isfinite(arr).all():
        raise _Invalid("non_finite", "array holds NaN or inf")
    return arr


# msgspec's refusals, "<what> - at `$.field[i]...`", as reason codes. The patterns are msgspec's
# messages (tests/test_codec.py and tests/test_codec_fuzz.py hold every kind to a known reason).
_AT = re.compile(r"^(?P<what>.*?)(?: - at `(?:key` in `)?\$(?P<path>[^`]*)`)?$", re.S)
_STEP = re.compile(r"\.(\w+)|\[(\d+)\]")
_RULES = (
    (re.compile(r"^Object missing required field `(\w+)`"), "missing_field"),
    (re.compile(r"^Expected `(array|str)` of length <= \d+"), "too_large"),
    (re.compile(r"^Expected `array` of length (>= )?\d+"), "bad_shape"),
    (re.compile(r"^Expected `(int|float)` [<>]=? "), "out_of_range"),
    (re.compile(r"^Invalid enum value "), "out_of_range"),
    (re.compile(r"^Expected `[^`]+`, got `[^`]+`"), "wrong_type"),
)


def _translate(text: str, cls: type, data: bytes) -> tuple[str, str, str]:
    """(reason, field path, what) of msgspec's refusal `text` of `data` as a `cls`. As the codec
    has always done, bytes that are not msgpack throughout are refused as such first (msgspec
    checks while it parses, so a field's refusal may come before bad bytes further on)."""
    try:
        wire = msgspec.msgpack.decode(data)
    except (msgspec.DecodeError, RecursionError) as exc:
        return "not_msgpack", "", str(exc)[:80]
    m = _AT.match(text)
    what, path = m["what"], m["path"] or ""
    reason = next((r for pattern, r in _RULES if pattern.match(what)), "wrong_type")
    if reason == "missing_field":
        path += f".{_RULES[0][0].match(what)[1]}"
    steps = [int(i) if i else name for name, i in _STEP.findall(path)]
    array = _array_at(cls, steps)
    if array is not None:  # inside an array's map: as the codec checks it, keys, dtype, then shape
        k, meta = array
        raw = _value_at(wire, steps[:k + 1])
        keys_and_dtype = (type(raw) is dict and raw.keys() == set(_ARRAY_PARTS)
                          and type(raw["dtype"]) is str and raw["dtype"] in _dtypes(meta["dtype"]))
        reason = "bad_shape" if keys_and_dtype and steps[k + 1:k + 2] == ["shape"] else "bad_array"
    elif reason == "out_of_range" and what.startswith("Expected `float`"):
        value = _value_at(wire, steps)
        if type(value) is float and not math.isfinite(value):
            reason, what = "non_finite", f"{value}"
    return reason, path, what


def _array_at(cls: type, steps: list) -> tuple[int, dict] | None:
    """(index in `steps`, metadata) of the array field that `steps` lead into, or None."""
    for k, step in enumerate(steps):
        hint, meta = next(((h, m) for name, h, m, _ in _spec(cls) if name == step), (None, None))
        if hint is np.ndarray:
            return k, meta
        if not dataclasses.is_dataclass(hint):
            return None
        cls = hint
    return None


def _value_at(wire: Any, steps: list) -> Any:
    """The value at `steps` in the plain decoding `wire`, or None where there is none: in a map
    with a key twice msgspec refused one value, and the plain decoding kept the last."""
    for step in steps:
        if type(step) is int and type(wire) is list and step < len(wire):
            wire = wire[step]
        elif type(step) is str and type(wire) is dict and step in wire:
            wire = wire[step]
        else:
            return None
    return wire
