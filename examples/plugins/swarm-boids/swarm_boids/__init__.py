"""Boids (Reynolds 1987) as a swarm planner: separation, alignment and cohesion between heard
neighbours, a pull towards the UAV's own slot, and a push away from remembered obstacles.

A plugin of uav-swarm-runtime: it imports only the plugin API (agents.plugins) and registers
itself in the `swarm.planners` and `swarm.filters` entry-point groups (pyproject.toml), so
`swarm up --planner boids --safety cautious`, `swarm bench mc --planner boids,oapf` and the
evaluator find it. Its gains are parameters of its own (`BoidsParams`): `--set k_separation=3`
sets one as it sets a built-in's. The run's parameters give the speed limit, the communication
radius and the arrival radius.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from agents.plugins import (
    FilterResult,
    MemObstacle,
    Neighbour,
    Own,
    PlannerParams,
    PlannerState,
    PlanOutput,
    cbf_filter,
)


@dataclass(frozen=True)
class BoidsParams(PlannerParams):
    """The built-in parameters, and the five rules' gains."""

    separation_m: float = 2.0  # neighbours nearer than this push apart [m]
    k_separation: float = 2.0  # [m/s per 1/m]
    k_alignment: float = 0.3  # share of the neighbours' mean velocity taken [1]
    k_cohesion: float = 0.05  # pull towards the neighbours' centre [1/s]
    k_goal: float = 1.0  # pull towards the own slot [1/s]
    obstacle_range_m: float = 3.0  # obstacles whose surface is nearer than this push away [m]
    k_obstacle: float = 3.0  # [m/s per 1/m]

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("separation_m", "obstacle_range_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"boids parameter {name}={getattr(self, name)!r} must be > 0")


def boids(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
          state: PlannerState, params: BoidsParams) -> PlanOutput:
    """One period's velocity command [m/s]: the sum of the five rules, at most v_max."""
    to_goal = own.target_xy - own.pos_xy
    dist_goal = float(np.hypot(*to_goal))
    if dist_goal < params.eps_goal_m:
        return PlanOutput(np.zeros(2), state)
    v = params.k_goal * to_goal
    near = [nb for nb in neighbours if float(np.hypot(*(nb.pos_xy - own.pos_xy))) < params.r_comm_m]
    if near:
        centre = np.mean([nb.pos_xy for nb in near], axis=0)
        v = (v + params.k_cohesion * (centre - own.pos_xy)
             + params.k_alignment * np.mean([nb.vel_xy for nb in near], axis=0))
        for nb in near:
            away = own.pos_xy - nb.pos_xy
            d = max(float(np.hypot(*away)), 1e-3)
            if d < params.separation_m:
                v = v + params.k_separation * (1.0 / d - 1.0 / params.separation_m) * away / d
    for ob in memory:
        away = own.pos_xy - ob.centre_xy
        d = max(float(np.hypot(*away)), 1e-3)
        surface = d - ob.radius_m - params.r_uav_m
        if surface < params.obstacle_range_m:
            v = v + params.k_obstacle * (1.0 / max(surface, 0.05) - 1.0 / params.obstacle_range_m) * away / d
    v_lim = min(params.v_max_mps, dist_goal / params.tau_s)
    speed = float(np.hypot(*v))
    return PlanOutput(v * (v_lim / speed) if speed > v_lim else v, state, f_att=params.k_goal * to_goal)


boids.params = BoidsParams  # what `--set` may set, and what the planner receives

CAUTIOUS_EXTRA_M = 0.5  # the cautious filter's extra room around every hazard [m]


def cautious(pos_xy: np.ndarray, vel_xy: np.ndarray, v_nom: np.ndarray, neighbours: tuple[Neighbour, ...],
             memory: tuple[MemObstacle, ...], params: PlannerParams, hold_ticks: int,
             lead_xy: np.ndarray | None) -> FilterResult:
    """A safety filter: the built-in barrier filter with CAUTIOUS_EXTRA_M more room around every
    neighbour and obstacle."""
    wider = dataclasses.replace(params, cbf_margin_uav_m=params.cbf_margin_uav_m + CAUTIOUS_EXTRA_M,
                                cbf_margin_obs_m=params.cbf_margin_obs_m + CAUTIOUS_EXTRA_M)
    return cbf_filter(pos_xy, vel_xy, v_nom, neighbours, memory, wider, hold_ticks, lead_xy)
