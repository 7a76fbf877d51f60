"""Planners: pure functions `(own state, neighbours, obstacle memory, planner state, params)
-> PlanOutput`. No I/O; the agent process is a thin shell around them.

Frames: world ENU, planar (x, y) at the flight altitude; metres, seconds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agents.params import PlannerParams


@dataclass(frozen=True)
class Own:
    uav_id: int
    pos_xy: np.ndarray  # [m]
    vel_xy: np.ndarray  # [m/s]
    start_xy: np.ndarray  # mission start s [m]
    target_xy: np.ndarray  # own formation slot t [m]


@dataclass(frozen=True)
class Neighbour:
    uav_id: int
    pos_xy: np.ndarray  # [m]
    vel_xy: np.ndarray  # [m/s]


@dataclass(frozen=True)
class MemObstacle:
    """A remembered obstacle: footprint centre and circumradius on the flight plane, and the
    horizontal bounding box of what was seen, all in the world frame [m]."""

    key: int  # stable identity within one agent's memory
    centre_xy: np.ndarray
    radius_m: float
    box_min_xy: np.ndarray
    box_max_xy: np.ndarray


@dataclass(frozen=True)
class PlannerState:
    """What a planner carries from one tick to the next (the frozen sub-goal)."""

    sub_goal_xy: np.ndarray | None = None
    sub_goal_owner: int | None = None  # MemObstacle.key of the obstacle that made it


@dataclass(frozen=True)
class PlanOutput:
    vel_cmd_xy: np.ndarray  # [m/s]
    state: PlannerState
    f_att: np.ndarray = field(default_factory=lambda: np.zeros(2))
    f_rep: np.ndarray = field(default_factory=lambda: np.zeros(2))
    f_int: np.ndarray = field(default_factory=lambda: np.zeros(2))
    risks: tuple[float, ...] = ()  # per obstacle of the memory, in memory order
    neighbours: tuple[int, ...] = ()
    stalled: bool = False


Planner = Callable[[Own, tuple[Neighbour, ...], tuple[MemObstacle, ...], PlannerState, PlannerParams], PlanOutput]


def saturate(force: np.ndarray, v_lim: float) -> np.ndarray:
    """sat(F, v) = F * min(1, v / |F|)."""
    norm = float(np.hypot(force[0], force[1]))
    if norm <= v_lim or norm == 0.0:
        return force.copy()
    return force * (v_lim / norm)


def velocity_limit(own: Own, params: PlannerParams) -> float:
    """v_lim = min(v_max, |t - p| / tau): slows down on the final approach."""
    return min(params.v_max_mps, float(np.hypot(*(own.target_xy - own.pos_xy))) / params.tau_s)


def straight(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
             state: PlannerState, params: PlannerParams) -> PlanOutput:
    """Target attraction only, k_att (t - p), saturated: exercises the runtime, avoids nothing."""
    to_goal = own.target_xy - own.pos_xy
    if float(np.hypot(*to_goal)) < params.eps_goal_m:
        return PlanOutput(np.zeros(2), state)
    f_att = params.k_att * to_goal
    return PlanOutput(saturate(f_att, velocity_limit(own, params)), state, f_att=f_att)


PLANNERS: dict[str, Planner] = {
    "straight": straight,
}
