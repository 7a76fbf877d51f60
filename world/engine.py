"""The world's tick, written once: what the world server (world/server.py) and the in-process
evaluator (swarm/runtime/evaluator.py) both do with a tick's commands.

Per tick k: `snapshot` (every UAV's Kin and mode, what tick k tells the agents); `step` (apply the
commands of the UAVs not held, count new collisions, mark arrivals, track the minimum separation
and clearance; returns the step's events); `row` (record row k: the snapshot, the commands, their
safety filter flags and the events); `done`; then `final_row` (the final state); and, for a
resumable run, `checkpoint` / `restore`.

No messaging and no timing: the server adds those around it, the evaluator its in-process agents.
Which UAVs are lost is decided outside (by the server's lockstep barrier) and passed in; the
evaluator has none.
"""

from __future__ import annotations

import math

from swarm.core.config import WorldParams
from swarm.core.messages import EventKind, UavMode
from swarm.core.record import CollisionWith, EventRow, TickRow, UavRow
from swarm.core.scenario import Scenario
from world.checkpoint import Checkpoint
from world.kinematics import Kin
from world.sim import WorldSim

Snapshot = dict[int, tuple[Kin, UavMode]]  # uav id -> (pose, mode) at the start of a tick


def max_ticks_for(scenario: Scenario, params: WorldParams) -> int:
    """The default tick limit: time_limit_factor x nominal time [ticks]."""
    limit_s = params.time_limit_factor * scenario.nominal_time_s(params.v_max_mps)
    return math.ceil(limit_s / params.dt_s)


class WorldEngine:
    """The world's state between ticks: the PyBullet world (`sim`), arrivals, collision counts
    and the minimum separation / clearance so far."""

    def __init__(self, scenario: Scenario, params: WorldParams):
        self.sc = scenario
        self.p = params
        self.ids = list(range(scenario.n))
        self.sim = WorldSim(scenario, params)
        self.arrived: set[int] = set()
        self.collisions = {kind.value: 0 for kind in CollisionWith}
        self.min_sep_m = math.inf  # UAV-UAV centre distance [m]
        self.min_clear_m = math.inf  # UAV centre to obstacle surface [m]

    def mode(self, uav: int, lost: frozenset[int] | set[int] = frozenset()) -> UavMode:
        if uav in lost:
            return UavMode.LOST
        if uav in self.arrived:
            return UavMode.ARRIVED
        return UavMode.FLYING

    def snapshot(self, lost: frozenset[int] | set[int] = frozenset()) -> Snapshot:
        return {i: (self.sim.kin(i), self.mode(i, lost)) for i in self.ids}

    def step(self, tick: int, cmds: dict[int, tuple[float, float]],
             lost: frozenset[int] | set[int] = frozenset()) -> list[EventRow]:
        """Tick -> tick + 1: lost and arrived UAVs hold their pose, the others follow their command
        (or brake without one); returns the collision and arrival events of the step."""
        held = frozenset(lost) | frozenset(self.arrived)
        report = self.sim.step({i: c for i, c in cmds.items() if i not in held}, held)
        events = []
        for kind, a, b in report.new_collisions:
            other = CollisionWith(kind)
            self.collisions[other.value] += 1
            detail = f"uav {a}-{b}" if other is CollisionWith.UAV else f"obstacle {b}"
            events.append(EventRow(EventKind.COLLISION, a, detail, other, b))
        for i in report.arrived:
            if i not in held:
                self.arrived.add(i)
                events.append(EventRow(EventKind.ARRIVAL, i, f"tick {tick + 1}"))
        self.min_sep_m = min(self.min_sep_m, report.min_separation_m)
        self.min_clear_m = min(self.min_clear_m, report.min_clearance_m)
        return events

    def row(self, tick: int, snapshot: Snapshot, cmds: dict[int, tuple[float, float]],
            flags: dict[int, int], events: list[EventRow]) -> TickRow:
        """Record row `tick`: the snapshot, the commands applied (None where none) with their
        safety filter flags, and the events of the tick."""
        uavs = tuple(UavRow(i, kin.pos_xy, kin.vel_xy, kin.yaw_rad, cmds.get(i), mode.value,
                            flags.get(i, 0) if i in cmds else 0)
                     for i, (kin, mode) in snapshot.items())
        return TickRow(tick, tick * self.p.dt_s, uavs, tuple(events))

    def final_row(self, ticks: int, lost: frozenset[int] | set[int] = frozenset()) -> TickRow:
        """The row after the last step: the final state, no commands, so every UAV's last move is
        in the record."""
        return self.row(ticks, self.snapshot(lost), {}, {}, [])

    def flying(self, lost: frozenset[int] | set[int] = frozenset()) -> list[int]:
        return [i for i in self.ids if i not in lost and i not in self.arrived]

    def done(self, ticks: int, max_ticks: int, until_done: bool,
             lost: frozenset[int] | set[int] = frozenset()) -> bool:
        """After `ticks` steps: the tick limit is reached, or (`until_done`) no UAV is flying."""
        return (until_done and not self.flying(lost)) or ticks >= max_ticks

    def checkpoint(self, next_tick: int, lost: frozenset[int] | set[int],
                   nbr_cells: tuple[tuple[int, int, int], ...]) -> Checkpoint:
        return Checkpoint(next_tick, {i: self.sim.kin(i) for i in self.ids}, sorted(self.arrived),
                          sorted(lost), dict(self.collisions), nbr_cells)

    def restore(self, ckpt: Checkpoint) -> None:
        """The poses, arrivals and collision counts of `ckpt` (its lost set and neighbour cells
        are the server's)."""
        for i, kin in ckpt.kin.items():
            self.sim.set_kin(i, kin)
        self.sim.reset_contacts()  # contacts at the checkpoint were counted before the crash
        self.arrived = set(ckpt.arrived)
        self.collisions = dict(ckpt.collisions)

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> WorldEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
