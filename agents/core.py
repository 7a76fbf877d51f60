"""The per-tick logic of one agent without any I/O: perceive -> neighbours -> plan.

Shared by the agent process (`agents.uav`) and the in-process evaluator, so both compute the
same commands from the same messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.neighbours import select_neighbours
from agents.params import PlannerParams
from agents.perception import merge_memory, perceive
from agents.planners import PLANNERS, MemObstacle, Neighbour, Own, PlannerState, PlanOutput
from swarm.errors import ConfigError
from swarm.keys import heard_radius_m
from swarm.messages import Camera, Debug, Header, NeighbourState, UavMode, UavState


def predict(heard: dict[int, NeighbourState], dt_s: float) -> list[Neighbour]:
    """Neighbour states of the previous tick, each moved one control period ahead."""
    return [Neighbour(j, np.array([m.pos_world[0] + m.vel_world[0] * dt_s, m.pos_world[1] + m.vel_world[1] * dt_s]),
                      np.array(m.vel_world[:2])) for j, m in sorted(heard.items())]


def neighbour_msg(hdr: Header, state: UavState) -> NeighbourState:
    """What an agent tells the others about itself for tick `hdr.tick`."""
    return NeighbourState(hdr, state.uav_id, state.pos_world, state.vel_world,
                          state.mode == UavMode.ARRIVED.value)


@dataclass(frozen=True)
class StepResult:
    vel_cmd_xy: tuple[float, float]  # [m/s]
    plan: PlanOutput


class AgentCore:
    def __init__(self, uav_id: int, planner: str, params: PlannerParams):
        if planner not in PLANNERS:
            raise ConfigError(f"unknown planner {planner!r}; choose one of {', '.join(sorted(PLANNERS))}")
        self.uav_id = uav_id
        self.planner = planner
        self.p = params
        self._plan = PLANNERS[planner]
        self.memory: tuple[MemObstacle, ...] = ()
        self._next_key = 0
        self.pstate = PlannerState()
        self._prev_xy: tuple[float, float] | None = None
        self._heard_radius_m = heard_radius_m(params.r_comm_m, params.v_max_mps * params.dt_s)

    def step(self, state: UavState, cam: Camera | None, received: dict[int, NeighbourState]) -> StepResult:
        """`received`: neighbour states of tick k-1 by sender id. Only those within the heard
        radius of this UAV's own tick k-1 position are used, whatever else arrived."""
        prev, self._prev_xy = self._prev_xy, state.pos_world[:2]
        heard = {} if prev is None else {
            j: m for j, m in received.items()
            if j != self.uav_id and math.dist(m.pos_world[:2], prev) <= self._heard_radius_m}
        if cam is not None:
            self.remember(cam, frozenset(heard))
        return self.plan(state, heard)

    def remember(self, cam: Camera, heard_ids: frozenset[int]) -> None:
        """Perceive one frame and merge it into the obstacle memory (UAVs heard from are not
        obstacles)."""
        obs = perceive(cam, self.p, heard_ids)
        self.memory, self._next_key = merge_memory(self.memory, obs, self.p, self._next_key)

    def plan(self, state: UavState, heard: dict[int, NeighbourState]) -> StepResult:
        own = Own(self.uav_id, np.array(state.pos_world[:2]), np.array(state.vel_world[:2]),
                  np.array(state.start_xy), np.array(state.target_xy))
        nbrs = select_neighbours(own.pos_xy, predict(heard, self.p.dt_s), self.p.r_comm_m, self.p.k_nn)
        out = self._plan(own, nbrs, self.memory, self.pstate, self.p)
        self.pstate = out.state
        return StepResult((float(out.vel_cmd_xy[0]), float(out.vel_cmd_xy[1])), out)

    def debug(self, hdr: Header, res: StepResult) -> Debug:
        out = res.plan
        risks = out.risks if len(out.risks) == len(self.memory) else (0.0,) * len(self.memory)
        obstacles = np.array([[m.centre_xy[0], m.centre_xy[1], m.radius_m, r]
                              for m, r in zip(self.memory, risks)], dtype=float).reshape(-1, 4)
        sub = out.state.sub_goal_xy
        return Debug(hdr, self.uav_id, self.planner, _vec(out.f_att), _vec(out.f_rep), _vec(out.f_int),
                     res.vel_cmd_xy, None if sub is None else _vec(sub),
                     float(min(1.0, max(risks, default=0.0))), tuple(out.neighbours), obstacles)


def _vec(v) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))
