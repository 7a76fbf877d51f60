"""Boids (Reynolds 1987) as a swarm planner: separation, alignment and cohesion between heard
neighbours, a pull towards the UAV's own slot, and a push away from remembered obstacles.

A plugin of uav-swarm-runtime: it imports only the plugin API (agents.plugins) and registers
itself in the `swarm.planners` entry-point group (pyproject.toml), so `swarm up --planner boids`,
`swarm bench mc --planner boids,oapf` and the evaluator find it. Its gains are constants here;
the run's parameters give the speed limit, the communication radius and the arrival radius.
"""

from __future__ import annotations

import numpy as np

from agents.plugins import MemObstacle, Neighbour, Own, PlannerParams, PlannerState, PlanOutput

SEPARATION_M = 2.0  # neighbours nearer than this push apart [m]
K_SEPARATION = 2.0  # [m/s per 1/m]
K_ALIGNMENT = 0.3  # share of the neighbours' mean velocity taken [1]
K_COHESION = 0.05  # pull towards the neighbours' centre [1/s]
K_GOAL = 1.0  # pull towards the own slot [1/s]
OBSTACLE_RANGE_M = 3.0  # obstacles whose surface is nearer than this push away [m]
K_OBSTACLE = 3.0  # [m/s per 1/m]


def boids(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
          state: PlannerState, params: PlannerParams) -> PlanOutput:
    """One period's velocity command [m/s]: the sum of the five rules, at most v_max."""
    to_goal = own.target_xy - own.pos_xy
    dist_goal = float(np.hypot(*to_goal))
    if dist_goal < params.eps_goal_m:
        return PlanOutput(np.zeros(2), state)
    v = K_GOAL * to_goal
    near = [nb for nb in neighbours if float(np.hypot(*(nb.pos_xy - own.pos_xy))) < params.r_comm_m]
    if near:
        centre = np.mean([nb.pos_xy for nb in near], axis=0)
        v = v + K_COHESION * (centre - own.pos_xy) + K_ALIGNMENT * np.mean([nb.vel_xy for nb in near], axis=0)
        for nb in near:
            away = own.pos_xy - nb.pos_xy
            d = max(float(np.hypot(*away)), 1e-3)
            if d < SEPARATION_M:
                v = v + K_SEPARATION * (1.0 / d - 1.0 / SEPARATION_M) * away / d
    for ob in memory:
        away = own.pos_xy - ob.centre_xy
        d = max(float(np.hypot(*away)), 1e-3)
        surface = d - ob.radius_m - params.r_uav_m
        if surface < OBSTACLE_RANGE_M:
            v = v + K_OBSTACLE * (1.0 / max(surface, 0.05) - 1.0 / OBSTACLE_RANGE_M) * away / d
    v_lim = min(params.v_max_mps, dist_goal / params.tau_s)
    speed = float(np.hypot(*v))
    return PlanOutput(v * (v_lim / speed) if speed > v_lim else v, state, f_att=K_GOAL * to_goal)
