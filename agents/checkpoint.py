"""An agent's checkpoint: what a restarted agent needs to go on exactly where its process died.

Lockstep only (`swarm up --restart` writes it): the agent rewrites it after computing each
command and before sending it, so the file holds either the state before tick k (the command
for k never left; the restarted agent computes it again from the same inputs, which the world
publishes again) or the state after it with the command sent or about to be (re-sent as it was).
Values keep their exact types (numpy dtypes included), so the continued run is bit-identical.
"""

from __future__ import annotations

import base64
import json
import os
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from agents.planners import MemObstacle, PlannerState
from swarm.core import codec
from swarm.core.errors import RecordError
from swarm.core.messages import Command, NeighbourState

VERSION = 1
_DATACLASSES = {c.__name__: c for c in (MemObstacle, PlannerState)}


@dataclass(frozen=True)
class AgentCheckpoint:
    uav_id: int
    planner: str
    core: dict[str, Any]  # AgentCore.state()
    steps: int  # the agent's steps so far
    cell: tuple[int, int] | None  # the cell its neighbour state is published on
    prev_cell: tuple[int, int] | None
    cell_since: dict[tuple[int, int], int]  # subscribed neighbour cells: the step each was subscribed in
    sent: dict[int, tuple[NeighbourState, tuple[int, int], Command | None]]  # the last two ticks' messages


def _enc(v: Any) -> Any:
    if isinstance(v, np.ndarray):
        return {"nd": v.dtype.str, "shape": list(v.shape), "v": v.ravel().tolist()}
    if isinstance(v, np.generic):
        return {"np": v.dtype.str, "v": v.item()}
    if isinstance(v, (NeighbourState, Command)):
        return {"msg": type(v).__name__, "v": base64.b64encode(codec.encode(v)).decode("ascii")}
    if isinstance(v, (MemObstacle, PlannerState)):
        return {"dc": type(v).__name__, "v": {f.name: _enc(getattr(v, f.name)) for f in fields(v)}}
    if isinstance(v, tuple):
        return {"t": [_enc(x) for x in v]}
    if isinstance(v, dict):
        return {"d": [[_enc(k), _enc(x)] for k, x in v.items()]}
    if isinstance(v, list):
        return [_enc(x) for x in v]
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    raise TypeError(f"cannot checkpoint a {type(v).__name__}")


def encodable(v: Any) -> None:
    """ValueError naming the type where `v` holds a value a checkpoint cannot keep."""
    try:
        _enc(v)
    except TypeError as exc:
        raise ValueError(f"its state's memo holds what a checkpoint cannot keep ({exc})") from None


def _dec(v: Any) -> Any:
    if isinstance(v, list):
        return [_dec(x) for x in v]
    if not isinstance(v, dict):
        return v
    if "nd" in v:
        return np.array(v["v"], dtype=np.dtype(v["nd"])).reshape(v["shape"])
    if "np" in v:
        return np.dtype(v["np"]).type(v["v"])
    if "msg" in v:
        cls = {"NeighbourState": NeighbourState, "Command": Command}[v["msg"]]
        return codec.decode(base64.b64decode(v["v"]), cls)
    if "dc" in v:
        return _DATACLASSES[v["dc"]](**{k: _dec(x) for k, x in v["v"].items()})
    if "t" in v:
        return tuple(_dec(x) for x in v["t"])
    if "d" in v:
        return {_dec(k): _dec(x) for k, x in v["d"]}
    raise ValueError(f"unknown checkpoint value {sorted(v)}")


def save(path: Path, ckpt: AgentCheckpoint) -> None:
    """Write whole or not at all (a refused write raises RecordError, the old file stays)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    data = {"version": VERSION, **{f.name: _enc(getattr(ckpt, f.name)) for f in fields(ckpt)}}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_text(json.dumps(data), encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RecordError(path, exc) from None


def load(path: Path) -> AgentCheckpoint | None:
    """The checkpoint at `path`, or None if there is none. Raises ValueError (or a codec
    DecodeError) for a file that is not one."""
    path = Path(path)
    if not path.exists():
        return None
    data = json.loads(path.read_text(encoding="utf-8"))
    if data.get("version") != VERSION:
        raise ValueError(f"checkpoint version {data.get('version')!r}, not {VERSION}")
    return AgentCheckpoint(**{f.name: _dec(data[f.name]) for f in fields(AgentCheckpoint)})
