"""The run record: every tick's ground truth, appended to `ticks.jsonl` and flushed per tick, so
a crash loses at most the tick being written.

Row k holds the world state at tick k (what the agents were told), the command applied for
tick k (null where none arrived), each UAV's mode, and the events of the step k -> k+1:

    {"tick": k, "t_sim": s, "uav": [{"id", "pos": [x, y], "vel": [vx, vy], "yaw", "cmd", "mode", "filter"}],
     "events": [{"kind", "uav_id", "detail"}]}

A collision event also names the other party: "other" ("obstacle" or "uav") and "other_id" (the
obstacle's index or the other UAV's id); records written before these fields read them from
"detail" ("obstacle B" or "uav A-B").

"filter" is the safety filter's flags on that command (Command.filter_flags: bit 1 changed it,
bit 2 infeasible, bit 4 backup); rows of records without it read as 0. Where the flight has them
(swarm/core/flight.py), a UAV's entry also holds "est" (the state estimate told the agent: x, y,
vx, vy, where the noise is on), "tilt" (a quadrotor's angle from the vertical [rad]) and "wind"
(the horizontal wind at it [m/s]); "pos" and "vel" are always the truth.

JSON keeps floats exact (Python writes the shortest repr that reads back bit for bit).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

from swarm.core.errors import ConfigError, RecordError
from swarm.core.messages import EventKind

TICKS_FILE = "ticks.jsonl"
META_FILE = "meta.json"
SUMMARY_FILE = "summary.json"


@dataclass(frozen=True)
class UavRow:
    id: int
    pos: tuple[float, float]
    vel: tuple[float, float]
    yaw: float
    cmd: tuple[float, float] | None
    mode: str
    filter: int = 0  # safety filter flags of `cmd` (agents/safety.py)
    est: tuple[float, float, float, float] | None = None  # the state estimate told the agent (x, y, vx, vy), where noisy
    tilt: float | None = None  # a quadrotor's angle from the vertical [rad]
    wind: tuple[float, float] | None = None  # the horizontal wind at it [m/s]


class CollisionWith(str, Enum):
    """What a UAV collided with."""

    OBSTACLE = "obstacle"
    UAV = "uav"


@dataclass(frozen=True)
class EventRow:
    kind: EventKind
    uav_id: int
    detail: str
    other: CollisionWith | None = None  # a collision's other party
    other_id: int = -1  # its obstacle index or UAV id

    def to_dict(self) -> dict:
        d = {"kind": self.kind.value, "uav_id": self.uav_id, "detail": self.detail}
        if self.other is not None:
            d |= {"other": self.other.value, "other_id": self.other_id}
        return d

    @staticmethod
    def from_dict(e: dict) -> EventRow:
        kind = EventKind(e["kind"])
        if "other" in e:
            return EventRow(kind, e["uav_id"], e["detail"], CollisionWith(e["other"]), e["other_id"])
        if kind is EventKind.COLLISION:  # a record from before the structured fields
            what, _, who = e["detail"].partition(" ")
            return EventRow(kind, e["uav_id"], e["detail"], CollisionWith(what), int(who.rpartition("-")[2]))
        return EventRow(kind, e["uav_id"], e["detail"])


@dataclass(frozen=True)
class TickRow:
    tick: int
    t_sim: float
    uav: tuple[UavRow, ...]
    events: tuple[EventRow, ...]

    def to_json(self) -> str:
        return json.dumps({
            "tick": self.tick,
            "t_sim": self.t_sim,
            "uav": [{"id": u.id, "pos": list(u.pos), "vel": list(u.vel), "yaw": u.yaw,
                     "cmd": None if u.cmd is None else list(u.cmd), "mode": u.mode, "filter": u.filter,
                     **({} if u.est is None else {"est": list(u.est)}),
                     **({} if u.tilt is None else {"tilt": u.tilt}),
                     **({} if u.wind is None else {"wind": list(u.wind)})}
                    for u in self.uav],
            "events": [e.to_dict() for e in self.events],
        }, separators=(",", ":"))

    @staticmethod
    def from_json(line: str) -> TickRow:
        d = json.loads(line)
        return TickRow(
            d["tick"], d["t_sim"],
            tuple(UavRow(u["id"], tuple(u["pos"]), tuple(u["vel"]), u["yaw"],
                         None if u["cmd"] is None else tuple(u["cmd"]), u["mode"], u.get("filter", 0),
                         tuple(u["est"]) if "est" in u else None, u.get("tilt"),
                         tuple(u["wind"]) if "wind" in u else None)
                  for u in d["uav"]),
            tuple(EventRow.from_dict(e) for e in d["events"]),
        )


class RecordWriter:
    """Appends tick rows, unbuffered: a write the disk refuses raises RecordError and leaves at
    most a torn last line, which readers skip; nothing is left to flush on close."""

    def __init__(self, run_dir: Path):
        self.path = Path(run_dir) / TICKS_FILE
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._f = open(self.path, "ab", buffering=0)
        except OSError as exc:
            raise RecordError(self.path, exc) from None

    def append(self, row: TickRow) -> None:
        data = memoryview((row.to_json() + "\n").encode("utf-8"))
        try:
            while data:
                data = data[self._f.write(data):]
        except OSError as exc:
            raise RecordError(self.path, exc) from None

    def close(self) -> None:
        self._f.close()


def truncate_after(run_dir: Path, last_tick: int) -> None:
    """Keep rows with tick <= last_tick (and drop a torn last line) before a resumed world appends."""
    path = Path(run_dir) / TICKS_FILE
    if not path.exists():
        return
    kept = [r.to_json() for r in read_ticks(run_dir) if r.tick <= last_tick]
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(line + "\n" for line in kept), encoding="utf-8")
    os.replace(tmp, path)


def read_ticks(run_dir: Path) -> list[TickRow]:
    return list(iter_ticks(run_dir))


def iter_ticks(run_dir: Path) -> Iterator[TickRow]:
    path = Path(run_dir) / TICKS_FILE
    with open(path, encoding="utf-8") as f:
        for line in f:
            if not line.endswith("\n"):
                return  # a torn last line from a crash mid-write
            yield TickRow.from_json(line)


def write_json(path: Path, data: object) -> None:
    """Write whole or not at all: a refused write (RecordError) leaves the old file as it was."""
    tmp = Path(str(path) + ".tmp")
    try:
        tmp.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise RecordError(path, exc) from None


RECORD_FILES = (TICKS_FILE, SUMMARY_FILE, META_FILE)  # any of them: the folder holds a run


def holds_run(run_dir: Path, record_files: tuple[str, ...] = RECORD_FILES) -> bool:
    return any((Path(run_dir) / name).exists() for name in record_files)


def prepare_run_dir(run_dir: Path, overwrite: bool = False, flag: str = "--run-dir", *,
                    record_files: tuple[str, ...] = RECORD_FILES, only_runs: bool = True) -> bool:
    """Make `run_dir` ready for a new run's record; returns whether it was created.

    A folder that already holds a run (any of `record_files`) is refused unless `overwrite`,
    which empties it. With `only_runs`, a non-empty folder that holds no run is refused too (it
    is never emptied), except for the logs a failed start kept; a world started by `swarm up`
    finds the supervisor's meta.json and logs there."""
    run_dir = Path(run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"{flag} {run_dir}: is a file, not a folder; choose a folder for the run record")
    if run_dir.is_dir():
        if holds_run(run_dir, record_files):
            if not overwrite:
                raise ConfigError(f"{flag} {run_dir} already holds a run record; pass --overwrite to "
                                  f"replace it, or choose another {flag} (or --run)")
            _empty(run_dir)
        elif only_runs:
            if any(e.name != "logs" for e in run_dir.iterdir()):
                raise ConfigError(f"{flag} {run_dir} is not empty and holds no run record; choose a "
                                  "new or empty folder")
            _empty(run_dir)  # at most the logs of a start that failed
        created = False
    else:
        try:
            run_dir.mkdir(parents=True)
        except OSError as exc:
            raise ConfigError(f"{flag} {run_dir}: cannot create it ({exc.strerror}); choose a folder "
                              "you can write") from None
        created = True
    if not os.access(run_dir, os.W_OK | os.X_OK):
        raise ConfigError(f"{flag} {run_dir}: not writable; choose a folder you can write")
    return created


def _empty(run_dir: Path) -> None:
    for entry in run_dir.iterdir():
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()
