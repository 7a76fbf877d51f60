"""Print the generated part of docs/protocol.md: the keys, and every message's fields with their
types, bounds and defaults, read from the registry (swarm/core/keys.py) and the message classes
(swarm/core/messages.py). `tests/test_protocol.py` checks the doc holds exactly this output.

    python docs/scripts/protocol_tables.py
"""

from __future__ import annotations

import dataclasses
import types
import typing

from swarm.core import bus, codec, keys
from swarm.core.messages import MESSAGE_TYPES, SCHEMA_VERSION, Header


def lane(prio: keys.Prio) -> str:
    """Zenoh priority and congestion control of a lane, in lockstep and in realtime (swarm/core/bus.py)."""
    def name(x: object) -> str:
        return str(x).rsplit(".", 1)[1]

    lockstep, realtime = name(bus.congestion(prio, False)).lower(), name(bus.congestion(prio, True)).lower()
    how = lockstep if lockstep == realtime else f"{lockstep} in lockstep, {realtime} in realtime"
    return f"{name(bus._PRIORITY[prio])}, {how}"


WHO = {  # publisher, rate, and the logins that may put it (swarm/core/security.py)
    "tick": ("world", "once a tick (every dt_s in realtime; in lockstep once every agent has answered), "
             "again every barrier timeout while it waits", "swarm"),
    "status": ("world", "once a tick", "swarm"),
    "state": ("world", "once a tick per UAV", "swarm"),
    "camera": ("world", "once a tick per UAV", "swarm"),
    "cmd": ("agent of UAV {id}", "once a tick", "swarm, join-NAME for its own ids"),
    "debug": ("agent of UAV {id}", "once a tick", "swarm, join-NAME for its own ids"),
    "nbr": ("agent of UAV {id}", "once a tick, on the key of the cell it is in", "swarm, join-NAME for its own ids"),
    "events": ("world", "as they happen", "swarm"),
    "hold": ("a test (swarm.testing's hold and resume)", "on request", "swarm"),
    "obs_tick": ("world", "once a tick, while an observer subscribes", "swarm"),
    "obs_state": ("world", "once a tick per UAV, while an observer subscribes", "swarm"),
    "obs_camera": ("world", "once a tick per UAV, while an observer subscribes", "swarm"),
}


def _type(hint: object) -> str:
    if hint is type(None):
        return "nil"
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"array of {_type(args[0])}"
        return f"array[{len(args)}] of {_type(args[0])}" if len(set(args)) == 1 else f"array({', '.join(map(_type, args))})"
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_type(a) for a in typing.get_args(hint))
    if dataclasses.is_dataclass(hint):
        return f"map ({hint.__name__})"
    return {int: "int", float: "float", str: "str", bool: "bool"}.get(hint, getattr(hint, "__name__", str(hint)))


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() else f"{x:g}"


def _bounds(meta: dict) -> str:
    parts = []
    if "lo" in meta:
        parts.append(f"[{_num(meta['lo'])}, {_num(meta['hi'])}]")
    if "choices" in meta:
        parts.append("one of " + ", ".join(meta["choices"]))
    if "max_len" in meta:
        parts.append(f"at most {meta['max_len']} long")
    if "dtype" in meta:
        parts.append(f"ndarray {meta['dtype']}, {meta['ndim']} dims, at most {meta['max_elems']} elements")
    return "; ".join(parts) or "-"


def message_table(cls: type) -> str:
    hints = typing.get_type_hints(cls)
    rows = ["| field | type | bounds | default |", "|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        kind = "array map {dtype, shape, data}" if "dtype" in f.metadata else _type(hint)
        if f.default is not dataclasses.MISSING:
            default = repr(f.default)
        elif f.default_factory is not dataclasses.MISSING:
            default = "empty"
        else:
            default = "required"
        rows.append(f"| `{f.name}` | {kind} | {_bounds(dict(f.metadata))} | {default} |")
    return "\n".join(rows)


def main() -> None:
    print(f"Schema version: {SCHEMA_VERSION}.\n")
    print("| key (after `swarm/{run}/`) | message | encoding | lane (priority, congestion) | published by | rate | may put |")
    print("|---|---|---|---|---|---|---|")
    for t in keys.TOPICS:
        who, rate, logins = WHO[t.name]
        print(f"| `{t.template}` | {t.msg.__name__} | `{codec.content_type(t.msg)}` | {lane(t.prio)} | {who} | {rate} | {logins} |")
    for cls in (Header, *MESSAGE_TYPES):
        print(f"\n### {cls.__name__}\n")
        doc = " ".join((cls.__doc__ or "").strip().split("\n\n")[0].split())
        if doc and not doc.startswith(cls.__name__ + "("):
            print(doc + "\n")
        print(message_table(cls))


if __name__ == "__main__":
    main()
