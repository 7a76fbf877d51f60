"""The world's tick, written once: what the world server (world/server.py) and the in-process
evaluator (swarm/runtime/evaluator.py) both do with a tick's commands.

Per tick k: `snapshot` (every UAV's true Kin and mode); `estimate` (what tick k tells the agents:
their state estimates, the truth without noise) and `sense` (each camera frame as the sensor
returns it); `step` (apply the commands of the UAVs not held, in the wind, count new collisions,
mark arrivals, track the minimum separation and clearance; returns the step's events); `row`
(record row k: the truth, the estimates, tilt and wind, the commands, their safety filter flags
and the events); `done`; then `final_row` (the final state); and, for a resumable run,
`checkpoint` / `restore`. The flight (swarm/core/flight.py: dynamics, vehicle, wind, noise, seed)
is fixed at construction; wind and noise are pure functions of the tick and the seed.

No messaging and no timing: the server adds those around it, the evaluator its in-process agents.
Which UAVs are lost is decided outside (by the server's lockstep barrier) and passed in; the
evaluator has none.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from swarm.core.config import WorldParams
from swarm.core.flight import Flight
from swarm.core.messages import EventKind, UavMode
from swarm.core.record import CollisionWith, EventRow, TickRow, UavRow
from swarm.core.scenario import Scenario
from world.checkpoint import Checkpoint
from world.kinematics import Kin
from world.noise import StateNoise, noisy_depth
from world.sim import Frame, WorldSim
from world.wind import WindField

Snapshot = dict[int, tuple[Kin, UavMode]]  # uav id -> (pose, mode) at the start of a tick


def max_ticks_for(scenario: Scenario, params: WorldParams) -> int:
    """The default tick limit: time_limit_factor x nominal time [ticks]."""
    limit_s = params.time_limit_factor * scenario.nominal_time_s(params.v_max_mps)
    return math.ceil(limit_s / params.dt_s)


class WorldEngine:
    """The world's state between ticks: the PyBullet world (`sim`), arrivals, collision counts
    and the minimum separation / clearance so far."""

    def __init__(self, scenario: Scenario, params: WorldParams, flight: Flight | None = None):
        self.sc = scenario
        self.p = params
        self.flight = fl = flight if flight is not None else Flight()
        self.ids = list(range(scenario.n))
        self.wind = WindField(fl.wind, scenario.n, fl.seed, scenario.altitude_m) if fl.quadrotor else None
        self.noise = StateNoise(fl.noise, scenario.n, fl.seed) if fl.noise.enabled else None
        self.sim = WorldSim(scenario, params, airframe=fl.vehicle if fl.quadrotor else None,
                            trim_wind_xy=fl.wind.mean_xy_mps())
        self._est: tuple[int, dict[int, Kin]] | None = None  # (tick, estimates) of the last `estimate`
        self._wind_by_tick: dict[int, np.ndarray] = {}  # the wind of the ticks just asked for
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

    def estimate(self, tick: int, snapshot: Snapshot) -> dict[int, Kin]:
        """Every UAV's state estimate at tick `tick` (its true pose where the noise is off)."""
        if self.noise is None:
            est = {i: kin for i, (kin, _) in snapshot.items()}
        else:
            pos = np.array([snapshot[i][0].pos_xy for i in self.ids], dtype=np.float64)
            vel = np.array([snapshot[i][0].vel_xy for i in self.ids], dtype=np.float64)
            e_pos, e_vel = self.noise.estimate(tick, tick * self.p.dt_s, pos, vel)
            est = {i: Kin((float(e_pos[i, 0]), float(e_pos[i, 1])), (float(e_vel[i, 0]), float(e_vel[i, 1])),
                          snapshot[i][0].yaw_rad) for i in self.ids}
        self._est = (tick, est)
        return est

    def sense(self, tick: int, uav: int, frame: Frame) -> Frame:
        """UAV `uav`'s frame as its depth camera returns it (noise and dropouts where on)."""
        if self.noise is None:
            return frame
        fl = self.flight
        return dataclasses.replace(frame, depth_mm=noisy_depth(frame.depth_mm, fl.noise, fl.seed, tick, uav))

    def attitude_and_wind(self, tick: int) -> dict[int, tuple[float, tuple[float, float], tuple[float, float] | None]]:
        """Each UAV's (tilt [rad], horizontal wind [m/s], velocity set-point [m/s]) now, at tick
        `tick` (0, calm and None for points)."""
        tilt, wind = self.sim.tilt_rad(), self.wind_at(tick)
        return {i: (0.0 if tilt is None else float(tilt[i]),
                    (0.0, 0.0) if wind is None else (float(wind[i, 0]), float(wind[i, 1])),
                    self.sim.vel_ref_xy(i)) for i in self.ids}

    def wind_at(self, tick: int) -> np.ndarray | None:
        """Each UAV's wind (n, 3) [m/s] at tick `tick`; None for kinematic points. A tick's wind
        is asked for by the state messages, the step (at its start and end) and the row: it is
        drawn once (the field is a pure function of time, so this only saves the work)."""
        if self.wind is None:
            return None
        if tick not in self._wind_by_tick:
            self._wind_by_tick = {t: w for t, w in self._wind_by_tick.items() if t >= tick - 1}
            self._wind_by_tick[tick] = self.wind.at(tick * self.p.dt_s)
        return self._wind_by_tick[tick]

    def step(self, tick: int, cmds: dict[int, tuple[float, float]],
             lost: frozenset[int] | set[int] = frozenset()) -> list[EventRow]:
        """Tick -> tick + 1: lost and arrived UAVs hold (points keep their pose, quadrotors hover),
        the others follow their command (or brake without one) in the wind; returns the collision
        and arrival events of the step."""
        held = frozenset(lost) | frozenset(self.arrived)
        wind = None if self.wind is None else (self.wind_at(tick), self.wind_at(tick + 1))
        report = self.sim.step({i: c for i, c in cmds.items() if i not in held}, held, wind)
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
        """Record row `tick`: the snapshot (the truth), the estimates where noisy, each quadrotor's
        tilt and wind, the commands applied (None where none) with their safety filter flags,
        and the events of the tick. Call it before `step` (the tilt is the snapshot's)."""
        est = self._est[1] if self._est is not None and self._est[0] == tick and self.noise is not None else {}
        tilt = self.sim.tilt_rad()
        wind = self.wind_at(tick)
        uavs = tuple(UavRow(i, kin.pos_xy, kin.vel_xy, kin.yaw_rad, cmds.get(i), mode.value,
                            flags.get(i, 0) if i in cmds else 0,
                            (*est[i].pos_xy, *est[i].vel_xy) if i in est else None,
                            None if tilt is None else float(tilt[i]),
                            None if wind is None else (float(wind[i, 0]), float(wind[i, 1])))
                     for i, (kin, mode) in snapshot.items())
        return TickRow(tick, tick * self.p.dt_s, uavs, tuple(events))

    def final_row(self, ticks: int, lost: frozenset[int] | set[int] = frozenset()) -> TickRow:
        """The row after the last step: the final state, no commands, so every UAV's last move is
        in the record."""
        snapshot = self.snapshot(lost)
        self.estimate(ticks, snapshot)
        return self.row(ticks, snapshot, {}, {}, [])

    def flying(self, lost: frozenset[int] | set[int] = frozenset()) -> list[int]:
        return [i for i in self.ids if i not in lost and i not in self.arrived]

    def done(self, ticks: int, max_ticks: int, until_done: bool,
             lost: frozenset[int] | set[int] = frozenset()) -> bool:
        """After `ticks` steps: the tick limit is reached, or (`until_done`) no UAV is flying."""
        return (until_done and not self.flying(lost)) or ticks >= max_ticks

    def checkpoint(self, next_tick: int, lost: frozenset[int] | set[int],
                   nbr_cells: tuple[tuple[int, int, int], ...]) -> Checkpoint:
        return Checkpoint(next_tick, {i: self.sim.kin(i) for i in self.ids}, sorted(self.arrived),
                          sorted(lost), dict(self.collisions), nbr_cells, self.sim.flight_state())

    def restore(self, ckpt: Checkpoint) -> None:
        """The poses, arrivals and collision counts of `ckpt` (its lost set and neighbour cells
        are the server's)."""
        for i, kin in ckpt.kin.items():
            self.sim.set_kin(i, kin)
        if ckpt.flight_state is not None:
            self.sim.restore_flight_state(ckpt.flight_state)
        self.sim.reset_contacts()  # contacts at the checkpoint were counted before the crash
        self.arrived = set(ckpt.arrived)
        self.collisions = dict(ckpt.collisions)

    def close(self) -> None:
        self.sim.close()

    def __enter__(self) -> WorldEngine:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
