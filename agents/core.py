"""The per-tick logic of one agent without any I/O: perceive -> neighbours -> plan -> filter.

Shared by the agent process (`agents.uav`) and the in-process evaluator, so both compute the
same commands from the same messages.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from agents import checkpoint
from agents.neighbours import heard_radius_m
from agents.perception import merge_memory, perceive
from agents.planners import PlannerState, PlanOutput
from agents.plugins import load_filter, load_planner
from agents.safety import (
    FilterResult,
    cbf_filter,
    lag_model_velocity,
    neighbour_uncertainty_m,
    reachable_velocity,
)
from agents.types import MemObstacle, Neighbour, Own
from swarm.core.config import PlannerParams, Safety, safety_mode
from swarm.core.messages import (
    FILTER_FAILED,
    FILTER_INFEASIBLE,
    FILTER_INTERVENED,
    MAX_UAVS,
    PLANNER_FAILED,
    SEG_OBSTACLE_BASE,
    Camera,
    Debug,
    Header,
    NeighbourState,
    UavMode,
    UavState,
)


def predict(heard: dict[int, NeighbourState], dt_s: float, tick: int, lead_ticks: int = 0) -> list[Neighbour]:
    """Neighbour states moved on with their velocity to the period this agent's command for
    `tick` is flown in: by their age (`tick` less their stamp; one period in lockstep) plus
    `lead_ticks` (realtime: the periods before the world flies it, `Lead`)."""
    out = []
    for j, m in sorted(heard.items()):
        age = tick - m.header.tick + lead_ticks
        t = dt_s * age
        out.append(Neighbour(j, np.array([m.pos_world[0] + m.vel_world[0] * t, m.pos_world[1] + m.vel_world[1] * t]),
                             np.array(m.vel_world[:2]), age))
    return out


@dataclass(frozen=True)
class Lead:
    """Realtime: the world flies this agent's command late. `pending`: the commands it sent
    before and the world has not flown yet, oldest first; it flies them one a period (so the
    command is flown len(pending) periods after its state), and may then fly it for
    `hold_ticks` periods, until a newer one arrives. Lockstep has no lead (None)."""

    pending: tuple[tuple[float, float], ...] = ()
    hold_ticks: int = 1

    @property
    def horizon_ticks(self) -> int:
        """The oldest the command may be when flown: its Command.horizon_ticks."""
        return len(self.pending) + self.hold_ticks - 1


def ahead(own: Own, pending: tuple[tuple[float, float], ...], p: PlannerParams) -> Own:
    """`own` after the world has flown `pending`, one a period (world/kinematics.py's step,
    `reachable_velocity`, then p += v dt)."""
    pos, vel = own.pos_xy, own.vel_xy
    for u in pending:
        vel = reachable_velocity(vel, np.array(u), p)
        pos = pos + vel * p.dt_s
    return dataclasses.replace(own, pos_xy=pos, vel_xy=vel)


def neighbour_msg(hdr: Header, state: UavState, horizon_ticks: int = 0) -> NeighbourState:
    """What an agent tells the others about itself for tick `hdr.tick`; `horizon_ticks`: that
    of its command for the tick (realtime)."""
    return NeighbourState(hdr, state.uav_id, state.pos_world, state.vel_world,
                          state.mode == UavMode.ARRIVED.value, horizon_ticks)


def braked_neighbour(m: NeighbourState, age_ticks: int, p: PlannerParams) -> Neighbour | None:
    """Realtime: a neighbour silent since its state `m`, `age_ticks` periods ago, past the
    horizon of the command it sent with it (`m.horizon_ticks` + 1 periods): None if not yet.

    The world flies a command no later than its horizon and then brakes the UAV (world/barrier.py),
    so if what this agent no longer hears did not reach the world either (one router carries both),
    the neighbour flew at most k = horizon + 1 periods on from `m`, to within e(k) of p + v k dt
    (`neighbour_uncertainty_m`), then braked at a_max from at most v_max after its lag:
    v_max lag_s + v_max^2 / (2 a_max) further. It is held there, at rest (lost UAVs hover), until
    it is heard again."""
    k = m.horizon_ticks + 1
    if m.horizon_ticks == 0 or age_ticks <= k:
        return None
    vx, vy = m.vel_world[0], m.vel_world[1]
    stop_m = p.v_max_mps * p.lag_s + p.v_max_mps**2 / (2.0 * p.a_max_mps2)
    centre = np.array([m.pos_world[0] + vx * k * p.dt_s, m.pos_world[1] + vy * k * p.dt_s])
    return Neighbour(m.uav_id, centre, np.zeros(2), age_ticks,
                     spread_m=neighbour_uncertainty_m(k, math.hypot(vx, vy), p) + stop_m)


LISTEN_STEPS = 2  # an agent's first steps, before any neighbour state can have reached it
MAX_NEIGHBOUR_AGE_S = 2.0  # realtime: an older neighbour state is not used (the neighbour is unknown) [s]
ALL_UAV_IDS = frozenset(range(MAX_UAVS + 1))
CAMERA_AHEAD_MARGIN_M = 0.1  # the camera sits r_uav + 5 cm ahead of the UAV's centre (world/sim.py)


def neighbour_reach_m(p: PlannerParams) -> float:
    """How far away a neighbour can matter: within r for the formation, or close enough for its
    body to be seen within dis_threshold of the camera (it must be heard, or it is an obstacle)."""
    return max(p.r_comm_m, p.dis_threshold_m + 2.0 * p.r_uav_m + CAMERA_AHEAD_MARGIN_M)


@dataclass(frozen=True)
class StepResult:
    vel_cmd_xy: tuple[float, float]  # the command sent, after the safety filter [m/s]
    plan: PlanOutput  # plan.vel_cmd_xy: the planner's command before the filter
    filter_flags: int = 0  # swarm.core.messages FILTER_* bits


class AgentCore:
    def __init__(self, uav_id: int, planner: str, params: PlannerParams, safety: Safety | str = Safety.OFF):
        self.uav_id = uav_id
        self.planner = planner
        self.safety = safety_mode(safety)
        self.p = params
        self.filter_interventions = 0  # ticks the filter changed the command by > 1 cm/s
        self.filter_infeasible = 0  # ticks it found no safe command (it sent the least violating one)
        self._plan = load_planner(planner)
        self._filter = load_filter(self.safety)  # None: off
        self.planner_failures = 0  # periods the planner raised or returned no usable command
        self.planner_error: str | None = None  # the first such failure, for the agent's log
        self.filter_failures = 0  # periods a filter plugin raised or returned no usable command
        self.filter_error: str | None = None  # the first such failure, for the agent's log
        self.static_memory: tuple[MemObstacle, ...] = ()
        self._bodies: dict[int, tuple[int, MemObstacle]] = {}  # seg label -> (step seen, body)
        self._next_key = 0
        self._steps = 0
        self.pstate = PlannerState()
        self._prev_xy: tuple[float, float] | None = None
        self._best_goal_m = math.inf  # nearest the UAV has come to its target (jam_bias) [m]
        self._stuck_ticks = 0  # steps since it last came jam_progress_m nearer than that
        self._bias_left = 0  # steps the right-hand bias still holds
        self._last_set: tuple[int, tuple[float, float]] | None = None  # (tick, a quadrotor's set-point then)
        self._heard_radius_m = heard_radius_m(neighbour_reach_m(params), params.v_max_mps * params.dt_s)
        self._near: tuple[int, ...] = ()  # neighbours last heard within the heard radius, or braked (braked_neighbour)

    STATE_FIELDS = ("filter_interventions", "filter_infeasible", "static_memory", "_bodies", "_next_key",
                    "_steps", "pstate", "_prev_xy", "_near",
                    "_best_goal_m", "_stuck_ticks", "_bias_left", "_last_set")  # what changes from tick to tick

    def state(self) -> dict[str, object]:
        """What this core carries from one tick to the next (agents/checkpoint.py saves it)."""
        return {name: getattr(self, name) for name in self.STATE_FIELDS}

    def restore(self, state: dict[str, object]) -> None:
        """Take back a `state()`: the next step computes what this core's would have."""
        if set(state) != set(self.STATE_FIELDS):
            raise ValueError(f"agent state fields {sorted(state)}, not {sorted(self.STATE_FIELDS)}")
        for name, value in state.items():
            setattr(self, name, value)

    @property
    def memory(self) -> tuple[MemObstacle, ...]:
        """Obstacles the planner avoids: the static memory, then unheard UAV bodies by label."""
        return self.static_memory + tuple(body for _, (_, body) in sorted(self._bodies.items()))

    def step(self, state: UavState, cam: Camera | None, received: dict[int, NeighbourState],
             lead: Lead | None = None) -> StepResult:
        """`received`: neighbour states by sender id, of tick k-1 (lockstep; realtime: the newest
        heard, one without a horizon `MAX_NEIGHBOUR_AGE_S` old at most). Only those within the
        heard radius of this UAV's own previous position are used (wider by 2 v_max dt a period
        that a state is older than one tick, or that `lead` flies the command later), whatever
        else arrived. A realtime state older than its command's horizon is a braked neighbour for
        the filter (`braked_neighbour`) if it was last heard within the heard radius, else not
        used; its body, when the camera sees it, is an obstacle too. In its first
        LISTEN_STEPS steps an agent uses none (the others' subscriptions to its cell may not have
        been in place when they were sent) and takes no UAV body for an obstacle (it could not
        have heard from anyone yet)."""
        self._steps += 1
        listening = self._steps > LISTEN_STEPS
        prev, self._prev_xy = self._prev_xy, state.pos_world[:2]
        tick = state.header.tick
        late = 0 if lead is None else len(lead.pending)
        heard, braked = {}, []
        if prev is not None and listening:
            for j, m in received.items():
                if j == self.uav_id:
                    continue
                age = tick - m.header.tick + late
                ghost = braked_neighbour(m, age, self.p)
                if ghost is None:
                    if math.dist(m.pos_world[:2], prev) <= self._radius_m(age - 1):
                        heard[j] = m
                elif j in self._near and math.dist(ghost.pos_xy, prev) <= self._heard_radius_m + ghost.spread_m:
                    braked.append(ghost)
            # a neighbour last heard within the heard radius is in a subscribed cell: silent there, it
            # has not flown out of hearing, and is held where it braked; one further off may have
            self._near = tuple(sorted({g.uav_id for g in braked} | {
                j for j, m in heard.items() if math.dist(m.pos_world[:2], prev) <= self._heard_radius_m}))
        if cam is not None:
            self.remember(cam, frozenset(heard) if listening else ALL_UAV_IDS)
        return self.plan(state, heard, lead, tuple(braked))

    def _radius_m(self, extra_ticks: int) -> float:
        """The heard radius for a state `extra_ticks` periods older than one tick [m]."""
        if extra_ticks <= 0:
            return self._heard_radius_m
        return self._heard_radius_m + 2.0 * self.p.v_max_mps * self.p.dt_s * extra_ticks

    def remember(self, cam: Camera, heard_ids: frozenset[int]) -> None:
        """Perceive one frame: static obstacles merge into the lasting memory; the body of a UAV
        not heard from (lost, or out of reach) is an obstacle while it is seen and for
        body_memory_ticks after, and is dropped as soon as that UAV is heard."""
        obs = perceive(cam, self.p, heard_ids)
        static = tuple(o for o in obs if o.label >= SEG_OBSTACLE_BASE)
        self.static_memory, self._next_key = merge_memory(self.static_memory, static, self.p, self._next_key)
        for o in obs:
            if o.label < SEG_OBSTACLE_BASE:
                self._bodies[o.label] = (self._steps, MemObstacle(
                    -o.label, o.centre_xy, o.radius_m, o.box_min_world[:2].copy(),
                    o.box_max_world[:2].copy(), o.grade, o.pixel_count, o.hull_xy))
        for label in list(self._bodies):
            seen, _ = self._bodies[label]
            if label - 1 in heard_ids or self._steps - seen > self.p.body_memory_ticks:
                del self._bodies[label]

    def plan(self, state: UavState, heard: dict[int, NeighbourState], lead: Lead | None = None,
             braked: tuple[Neighbour, ...] = ()) -> StepResult:
        """The planner gets every heard neighbour and selects those within r itself (the k_nn
        nearest for the APFs, all for ORCA), once; the filter (if on) guards against every heard
        neighbour and every remembered obstacle. With a `lead` (realtime) both plan from where
        the UAV will be when the world flies the command (`ahead`), with the neighbours moved on
        as far (`predict`), and the filter allows for the command being flown `hold_ticks`. The
        filter alone also guards against the `braked` silent neighbours (`braked_neighbour`)."""
        own = Own(self.uav_id, np.array(state.pos_world[:2]), np.array(state.vel_world[:2]),
                  np.array(state.start_xy), np.array(state.target_xy))
        # a quadrotor's flight controller shapes each command from its last set-point, which the
        # flown velocity trails (the lag is in the barriers, agents/safety.py): the filter plans
        # from it, and in realtime the commands still in flight are flown on from it
        v_set = None if state.vel_ref_xy is None else np.array(state.vel_ref_xy)
        # where the vehicle flies faster than the lag model has it (the set-point of lag_s ago:
        # a turn of its heading while it accelerates overshoots far more than a straight stop),
        # each barrier leaves room for that lead (agents/safety.py, lead_closing_mps); with no
        # lag model (lag_s 0: the flight allowances set off) there is no lead either
        lead_xy = None
        if v_set is not None and self.p.lag_s > 0:
            lead_xy = own.vel_xy - lag_model_velocity(v_set, self._last_set_before(state.header.tick), self.p)
        self._last_set = None if v_set is None else (state.header.tick, (float(v_set[0]), float(v_set[1])))
        late, hold = 0, 1
        if lead is not None:
            start = own if v_set is None else dataclasses.replace(own, vel_xy=v_set)
            own, late, hold = ahead(start, lead.pending, self.p), len(lead.pending), lead.hold_ticks
            v_set = None if v_set is None else own.vel_xy
        predicted = tuple(predict(heard, self.p.dt_s, state.header.tick, late))
        memory = self.memory
        out, failed = self._planned(own, predicted, memory)
        self.pstate = out.state
        cmd = (float(out.vel_cmd_xy[0]), float(out.vel_cmd_xy[1]))
        if self._filter is None:
            return StepResult(cmd, out, failed)
        v_nom = jam_bias(np.array(cmd), self._jammed(own), self.p) if self.safety == Safety.CBF else np.array(cmd)
        res = self._filtered(own.pos_xy, own.vel_xy if v_set is None else v_set, v_nom, predicted + braked, memory,
                             hold, lead_xy)
        self.filter_interventions += bool(res.flags & FILTER_INTERVENED)
        self.filter_infeasible += bool(res.flags & FILTER_INFEASIBLE)
        return StepResult(res.vel_cmd_xy, out, res.flags | failed)

    def _filtered(self, pos_xy: np.ndarray, vel_xy: np.ndarray, v_nom: np.ndarray, neighbours: tuple[Neighbour, ...],
                  memory: tuple[MemObstacle, ...], hold: int, lead_xy: np.ndarray | None) -> FilterResult:
        """The filter's answer, or, where a filter plugin raised or returned no finite 2-vector,
        the built-in cbf filter's answer for a zero command (the UAV holds) with FILTER_FAILED."""
        try:
            res = self._filter(pos_xy, vel_xy, v_nom, neighbours, memory, self.p, hold, lead_xy)
            v = np.asarray(res.vel_cmd_xy, dtype=float)
            if not isinstance(res, FilterResult) or v.shape != (2,) or not np.isfinite(v).all():
                raise ValueError(f"it returned {res!r}; a filter returns a FilterResult with a finite 2-vector")
        except Exception as exc:  # whatever a plugin raises: counted, logged once by the agent, the UAV holds
            self.filter_failures += 1
            if self.filter_error is None:
                self.filter_error = f"{type(exc).__name__}: {exc}"
            res = cbf_filter(pos_xy, vel_xy, np.zeros(2), neighbours, memory, self.p, hold, lead_xy)
            return dataclasses.replace(res, flags=res.flags | FILTER_FAILED)
        return res

    def _planned(self, own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...]) -> tuple[PlanOutput, int]:
        """The planner's output, or a hold (a zero command, the state kept) and PLANNER_FAILED
        where it raised or returned no finite 2-vector: a plugin's bug holds its UAV, it does
        not stop the agent (agents/plugins.py)."""
        try:
            out = self._plan(own, neighbours, memory, self.pstate, self.p)
            v = np.asarray(out.vel_cmd_xy, dtype=float)
            if v.shape != (2,) or not np.isfinite(v).all() or not isinstance(out.state, PlannerState):
                raise ValueError(f"it returned vel_cmd_xy {out.vel_cmd_xy!r} and state {type(out.state).__name__}; "
                                 "a PlanOutput holds a finite 2-vector and a PlannerState")
            if out.state.memo:
                checkpoint.encodable(out.state.memo)
        except Exception as exc:  # whatever a plugin raises: counted, logged once by the agent, the UAV holds
            self.planner_failures += 1
            if self.planner_error is None:
                self.planner_error = f"{type(exc).__name__}: {exc}"
            return PlanOutput(np.zeros(2), self.pstate), PLANNER_FAILED
        return out, 0

    def _last_set_before(self, tick: int) -> np.ndarray | None:
        """The set-point of the period before `tick`, where this core saw it (None otherwise)."""
        if self._last_set is None or self._last_set[0] != tick - 1:
            return None
        return np.array(self._last_set[1])

    def _jammed(self, own: Own) -> bool:
        """True while the right-hand bias holds. It starts once the UAV has not come
        jam_progress_m nearer its target for jam_ticks steps (stopped, or rocking to and fro)
        with the target farther than jam_goal_m, and holds for jam_hold_ticks steps."""
        goal_m = math.dist(own.pos_xy, own.target_xy)
        if goal_m < self._best_goal_m - self.p.jam_progress_m:
            self._best_goal_m, self._stuck_ticks = goal_m, 0
        else:
            self._stuck_ticks += 1
        far = goal_m > self.p.jam_goal_m
        if far and self._stuck_ticks >= self.p.jam_ticks:
            self._best_goal_m, self._stuck_ticks, self._bias_left = goal_m, 0, self.p.jam_hold_ticks
        if far and self._bias_left > 0:
            self._bias_left -= 1
            return True
        self._bias_left = 0
        return False

    def debug(self, hdr: Header, res: StepResult) -> Debug:
        out = res.plan
        risks = out.risks if len(out.risks) == len(self.memory) else (0.0,) * len(self.memory)
        obstacles = np.array([[m.centre_xy[0], m.centre_xy[1], m.radius_m, r]
                              for m, r in zip(self.memory, risks)], dtype=float).reshape(-1, 4)
        sub = out.state.sub_goal_xy
        return Debug(hdr, self.uav_id, self.planner, _vec(out.f_att), _vec(out.f_rep), _vec(out.f_int),
                     res.vel_cmd_xy, None if sub is None else _vec(sub),
                     float(min(1.0, max(risks, default=0.0))), tuple(out.neighbours), obstacles,
                     self.safety, _vec(out.vel_cmd_xy), self.filter_interventions, self.filter_infeasible)


def jam_bias(v_nom: np.ndarray, jammed: bool, params: PlannerParams) -> np.ndarray:
    """The planner's command turned jam_turn_deg to the right (clockwise) while `jammed`, else
    as it is. Barrier certificates and potential fields stall under exact symmetry (two UAVs
    head-on each brake to a stop); every UAV turning the same way makes them pass on the same
    side, and the filter still keeps every barrier on the turned command."""
    if not jammed:
        return v_nom
    a = -math.radians(params.jam_turn_deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v_nom[0] - s * v_nom[1], s * v_nom[0] + c * v_nom[1]])


def _vec(v) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))
