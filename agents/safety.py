"""The safety filter: a stage after any planner (perceive -> plan -> filter -> command).

Pure: it sees only what the agent knows (its own state, the neighbours it heard, its obstacle
memory) and returns the velocity command to send. Not in the paper; docs/safety.md states each
equation, maps it to its function here and proves the priority rule.

`cbf`: v_safe = argmin |v - v_nom|^2 subject to, for every barrier near enough to bind,

    -n . v <= s_allowed                        (closing speed along the barrier normal n)

with s_allowed from `approach_limit` (braking distance under a share of a_max; inside the
margin the discrete barrier gain), split between two UAVs by `neighbour_budget`; and to the
world's kinematics, |v| <= v_max and |v - v_now| <= a_max dt, as inscribed polygons (so the
answer is flown exactly); for a quadrotor each s_allowed less the part of its flown
velocity's lead over the lag model that closes on the barrier (`lead_closing_mps`). Solved by
quadprog (Goldfarb-Idnani, dense; the fastest of quadprog / osqp on this 2-variable problem,
see docs/safety.md).

Static obstacles never yield, neighbours also avoid: where no command keeps every barrier, the
obstacle barriers and the kinematic limits stay hard and only the neighbour barriers are
relaxed (`prioritised_qp`, lexicographic). Where even the obstacle barriers alone cannot be
kept, `backup` sends the flyable command that violates them least (braking along their normals).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import quadprog

from agents.geometry import polygon_distance
from agents.types import MemObstacle, Neighbour
from swarm.core.config import PlannerParams
from swarm.core.messages import FILTER_BACKUP, FILTER_INFEASIBLE, FILTER_INTERVENED

POLYGON_SIDES = 32  # sides of the polygons inscribed in the speed and acceleration discs
INTERVENTION_MPS = 0.01  # a change of the command larger than this counts as an intervention [m/s]

_DIRS = np.array([[math.cos(2 * math.pi * k / POLYGON_SIDES), math.sin(2 * math.pi * k / POLYGON_SIDES)]
                  for k in range(POLYGON_SIDES)])
_INSCRIBED = math.cos(math.pi / POLYGON_SIDES)  # edge distance of the inscribed polygon / radius


@dataclass(frozen=True)
class Barrier:
    """One constraint -normal . v <= allowed_mps on the command v."""

    normal_xy: tuple[float, float]  # unit, pointing away from the hazard
    allowed_mps: float  # largest closing speed towards the hazard [m/s] (negative: must back off)
    hard: bool = False  # a static obstacle's: never relaxed for a neighbour's


@dataclass(frozen=True)
class FilterResult:
    vel_cmd_xy: tuple[float, float]  # [m/s]
    flags: int  # swarm.core.messages FILTER_* bits
    barriers: int  # barriers near enough to bind this tick


def reachable_velocity(v_now: np.ndarray, v_cmd: np.ndarray, params: PlannerParams) -> np.ndarray:
    """The velocity the world flies for command `v_cmd` (world/kinematics.py: the change clipped
    to a_max dt, then the speed to v_max) [m/s]."""
    dv = _clip_norm(v_cmd - v_now, params.a_max_mps2 * params.dt_s)
    return _clip_norm(v_now + dv, params.v_max_mps)


def approach_limit(h_m: float, a_mps2: float, params: PlannerParams, hold_ticks: int = 1) -> float:
    """Largest closing speed s [m/s] at barrier value h [m] (distance left to the margin).

    h >= 0: s solves h = s^2 / (2 a_b) + s (H - 1/2) dt, H = `hold_ticks`: the distance flown
    in H periods at s (1 in lockstep; in realtime the world may fly a command for several) and
    then braking in steps of dt at a_b = cbf_brake_share * `a_mps2` (the share left over absorbs
    the polygons, the curvature of the barrier and the neighbour's one-tick-old state), so
    along the curve the next period's limit is at most one braking step lower and stays reachable.
    h < 0 (inside the margin): the discrete barrier h(k+1) >= (1 - gain) h(k), s = gain h / dt,
    negative, so the UAV must back off, at most at cbf_backoff_max_mps: where two margins
    overlap (a gap narrower than both, or a UAV pushed in by the wind) each asks for no more,
    so together they ask for a stop rather than a dash into one of them."""
    dt = params.dt_s
    if h_m < 0.0:
        return max(params.cbf_gain * h_m / dt, -params.cbf_backoff_max_mps)
    a_b = params.cbf_brake_share * a_mps2
    c = (hold_ticks - 0.5) * dt + params.lag_s  # dt / 2 for one period of a kinematic point
    return a_b * (math.sqrt(c**2 + 2.0 * h_m / a_b) - c)


def flight_margin_obs_m(params: PlannerParams) -> float:
    """What a real flight adds against an obstacle: the UAV's tracking error bound and its
    estimate's error against the map (both 0 for a kinematic point without noise) [m]."""
    return params.margin_track_m + params.margin_est_obs_m


def flight_margin_pair_m(params: PlannerParams) -> float:
    """What a real flight adds between two UAVs: both tracking errors and the pair's estimate error [m]."""
    return 2.0 * params.margin_track_m + params.margin_est_pair_m


def obstacle_barrier(pos_xy: np.ndarray, ob: MemObstacle, params: PlannerParams,
                     hold_ticks: int = 1) -> Barrier | None:
    """h_k = d(p, F_k) - (r_uav + margin_obs + flight margin), one UAV braking at a_max; hard.

    F_k is the remembered footprint: the polygon `hull_xy` where perception found flat faces
    (d signed, n = unit(p - nearest point of F_k), from the corner at a corner), else the circle
    (d = |p - c| - R, n = unit(p - c))."""
    if ob.hull_xy is not None:
        dist, n = polygon_distance(pos_xy, ob.hull_xy)
    else:
        offset = pos_xy - ob.centre_xy
        centre_m = math.hypot(float(offset[0]), float(offset[1]))
        if centre_m == 0.0:
            return None  # centre on the obstacle's centre: no direction to back off along
        dist, n = centre_m - ob.radius_m, offset / centre_m
    h = dist - params.r_uav_m - params.cbf_margin_obs_m - flight_margin_obs_m(params)
    return Barrier((float(n[0]), float(n[1])), approach_limit(h, params.a_max_mps2, params, hold_ticks), hard=True)


def neighbour_uncertainty_m(age_ticks: int, speed_mps: float, params: PlannerParams) -> float:
    """e(m): how far a neighbour can be from its state of m = `age_ticks` periods ago moved on
    m dt with the velocity it reported then (speed `speed_mps`) [m].

    Its velocity changes by at most a_max dt a period and each period flies the new velocity
    (world/kinematics.py), so after m periods it is off by at most sum_{i=1..m} i a_max dt^2 =
    a_max dt^2 m (m + 1) / 2: a_max dt^2 for the one-period-old state of lockstep. Beyond one
    period it is also within (v_max + |v_j|) m dt (it flies at most v_max)."""
    grown = params.a_max_mps2 * params.dt_s**2 * (age_ticks * (age_ticks + 1) // 2)
    if age_ticks <= 1:
        return grown
    return min(grown, (params.v_max_mps + speed_mps) * age_ticks * params.dt_s)


def neighbour_barrier(pos_xy: np.ndarray, nb: Neighbour, params: PlannerParams,
                      hold_ticks: int = 1) -> Barrier | None:
    """h_ij = |p_i - p_j| - D_uu - e(m) - flight margin, D_uu = 2 r_uav + margin_uav, n = unit(p_i - p_j).

    p_j is j's state of m = `nb.age_ticks` periods ago (1 in lockstep) moved on m dt with its
    velocity then; its velocity may have changed by a_max dt a period since, so p_j is known to
    e(m) (`neighbour_uncertainty_m`; a_max dt^2 for m = 1), or to its `spread_m` where that is set
    (a silent neighbour the world has braked). The closing speed both can brake
    from (2 a_max together) is shared by `neighbour_budget`, with j's reported closing speed
    less what it can shed before this period ends (`neighbour_shed_mps`)."""
    offset = pos_xy - nb.pos_xy
    dist = math.hypot(float(offset[0]), float(offset[1]))
    if dist == 0.0:
        return None
    m = nb.age_ticks
    speed_j = math.hypot(float(nb.vel_xy[0]), float(nb.vel_xy[1]))
    spread = neighbour_uncertainty_m(m, speed_j, params) if nb.spread_m is None else nb.spread_m
    h = dist - 2.0 * params.r_uav_m - params.cbf_margin_uav_m - spread - flight_margin_pair_m(params)
    n = offset / dist
    pair = approach_limit(h, 2.0 * params.a_max_mps2, params, hold_ticks)
    closing_j = float(n[0] * nb.vel_xy[0] + n[1] * nb.vel_xy[1])  # j's speed towards i when it reported
    return Barrier((float(n[0]), float(n[1])), neighbour_budget(pair, closing_j - neighbour_shed_mps(m, params)))


def neighbour_shed_mps(age_ticks: int, params: PlannerParams) -> float:
    """How much of its reported closing speed a neighbour can have shed by the end of this
    period, `age_ticks` + 1 periods after its report [m/s]: a_max for that time less the lag
    lag_s, for which its flown velocity still follows the set-point it had before (a kinematic
    point has no lag: (m + 1) a_max dt)."""
    a = params.a_max_mps2
    return max(0.0, (age_ticks + 1) * a * params.dt_s - a * params.lag_s)


def neighbour_budget(pair_mps: float, closing_j_mps: float) -> float:
    """UAV i's share of the pair's allowed closing speed: half (j, running the same filter,
    keeps to its half), or what j leaves when `closing_j_mps`, the least closing speed j can
    fly this period, is more than its half. j's reported speed itself would count j's braking
    twice (both UAVs read the other's one-tick-old speed and each would leave the pair too little)."""
    return min(pair_mps / 2.0, pair_mps - closing_j_mps)


def barriers(pos_xy: np.ndarray, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
             params: PlannerParams, hold_ticks: int = 1, lead_xy: np.ndarray | None = None) -> list[Barrier]:
    """Every barrier that can bind: those allowing less closing speed than v_max, each less the
    closing part of `lead_xy` (`lead_closing_mps`)."""
    out = [obstacle_barrier(pos_xy, ob, params, hold_ticks) for ob in memory]
    out += [neighbour_barrier(pos_xy, nb, params, hold_ticks) for nb in neighbours]
    out = [b for b in out if b is not None]
    if lead_xy is not None:
        out = [Barrier(b.normal_xy, b.allowed_mps - lead_closing_mps(b.normal_xy, lead_xy, params), b.hard)
               for b in out]
    return [b for b in out if b.allowed_mps < params.v_max_mps]


def lag_model_velocity(v_set: np.ndarray, v_set_prev: np.ndarray | None, params: PlannerParams) -> np.ndarray:
    """The velocity the braking curve's lag model has the vehicle fly now: the set-point of lag_s
    ago (`approach_limit`: the flown velocity trails the set-point by lag_s), between this
    period's set-point `v_set` and the last one `v_set_prev` (lag_s <= dt; at most the last one
    beyond), or `v_set` itself where the last one is not known [m/s]."""
    if v_set_prev is None:
        return v_set
    w = min(1.0, params.lag_s / params.dt_s)
    return v_set + w * (v_set_prev - v_set)


def covered_lead_mps(params: PlannerParams) -> float:
    """The lead the tracking margin already covers [m/s]: margin_track_m is the distance the
    vehicle may drift off the braking plan over its horizon T_h = v_max / (a_b) + dt
    (swarm.core.flight.tracking_margin_m, horizon_s), so a lead of margin_track_m / T_h held
    over the whole plan stays within it."""
    horizon = params.v_max_mps / (params.cbf_brake_share * params.a_max_mps2) + params.dt_s
    return params.margin_track_m / horizon


def lead_closing_mps(normal_xy: tuple[float, float], lead_xy: np.ndarray, params: PlannerParams) -> float:
    """How much faster than the lag model the vehicle closes on a barrier, beyond what the
    tracking margin covers (`covered_lead_mps`) [m/s]: the part of its lead `lead_xy` (the
    flown velocity less `lag_model_velocity`) against the normal, none where it trails. The
    braking curve holds for the closing speed flown, so the command must leave room for it; a
    trailing vehicle is not given more (the lag term already counts it)."""
    closing = -(normal_xy[0] * float(lead_xy[0]) + normal_xy[1] * float(lead_xy[1]))
    return max(0.0, closing - covered_lead_mps(params))


def _satisfies(v: np.ndarray, bs: list[Barrier]) -> bool:
    return all(-(b.normal_xy[0] * v[0] + b.normal_xy[1] * v[1]) <= b.allowed_mps for b in bs)


def _kinematic_rows(v_now: np.ndarray, params: PlannerParams) -> tuple[np.ndarray, np.ndarray]:
    """The inscribed speed and acceleration polygons as rows C v >= b."""
    v_lim = params.v_max_mps * _INSCRIBED
    dv_lim = params.a_max_mps2 * params.dt_s * _INSCRIBED
    return (np.vstack([-_DIRS, -_DIRS]),
            np.concatenate([np.full(POLYGON_SIDES, -v_lim), -dv_lim - _DIRS @ v_now]))


def solve_qp(v_nom: np.ndarray, v_now: np.ndarray, bs: list[Barrier], params: PlannerParams) -> np.ndarray | None:
    """argmin |v - v_nom|^2 over the barriers and the inscribed speed and acceleration
    polygons; None where infeasible."""
    kc, kb = _kinematic_rows(v_now, params)
    c = np.vstack([np.array([b.normal_xy for b in bs]).reshape(-1, 2), kc]).T  # C^T v >= b
    b = np.concatenate([np.array([-b.allowed_mps for b in bs], dtype=float), kb])
    try:
        return quadprog.solve_qp(np.eye(2), v_nom.astype(float), c, b, 0)[0]
    except ValueError:  # quadprog's "constraints are inconsistent, no solution"
        return None


RELAX_WEIGHT = 1e-6  # weight of |v - v_nom|^2 against the slacks^2 in a relaxed first stage [1]
SLACK_EPS_MPS = 1e-9  # slack added to the first stage's, so rounding keeps the second feasible [m/s]


def _slack_qp(v_nom: np.ndarray, v_now: np.ndarray, hard: list[Barrier], soft: list[Barrier],
              params: PlannerParams) -> np.ndarray | None:
    """min sum s_j^2 + w |v - v_nom|^2 over x = (v, s) with the `hard` rows and the kinematic
    polygons kept, and -n_j . v <= s_allowed,j + s_j, s_j >= 0 for each `soft` barrier j (w =
    RELAX_WEIGHT). Returns x, or None where the hard rows alone are infeasible."""
    m = len(soft)
    kc, kb = _kinematic_rows(v_now, params)
    rows = [np.hstack([np.array([b.normal_xy for b in hard]).reshape(-1, 2), np.zeros((len(hard), m))]),
            np.hstack([np.array([b.normal_xy for b in soft]).reshape(-1, 2), np.eye(m)]),
            np.hstack([np.zeros((m, 2)), np.eye(m)]),
            np.hstack([kc, np.zeros((len(kc), m))])]
    b = np.concatenate([[-bb.allowed_mps for bb in hard], [-bb.allowed_mps for bb in soft], np.zeros(m), kb])
    g = np.diag([RELAX_WEIGHT, RELAX_WEIGHT] + [1.0] * m)
    a = np.concatenate([RELAX_WEIGHT * v_nom.astype(float), np.zeros(m)])
    try:
        return quadprog.solve_qp(g, a, np.vstack(rows).T, b, 0)[0]
    except ValueError:  # quadprog's "constraints are inconsistent, no solution"
        return None


def prioritised_qp(v_nom: np.ndarray, v_now: np.ndarray, bs: list[Barrier],
                   params: PlannerParams) -> np.ndarray | None:
    """The command where `solve_qp` is infeasible, lexicographically:

    1. the neighbour barriers' slacks s_j >= 0 as small as can be (min sum s_j^2) with every
       obstacle barrier and both kinematic polygons kept hard;
    2. the command nearest v_nom with the neighbour barriers relaxed by those slacks (the first
       stage's v where rounding leaves this infeasible).

    None where stage 1 is infeasible: the obstacle barriers alone cannot be kept (`backup`)."""
    hard = [b for b in bs if b.hard]
    soft = [b for b in bs if not b.hard]
    x = _slack_qp(v_nom, v_now, hard, soft, params)
    if x is None:
        return None
    relaxed = [Barrier(b.normal_xy, b.allowed_mps + max(0.0, float(s)) + SLACK_EPS_MPS) for b, s in zip(soft, x[2:])]
    v = solve_qp(v_nom, v_now, hard + relaxed, params)
    return x[:2] if v is None else v


def backup(v_nom: np.ndarray, v_now: np.ndarray, bs: list[Barrier], params: PlannerParams) -> np.ndarray:
    """The flyable command that violates the obstacle barriers least, where no command keeps
    them all (the UAV is already closer to a footprint than one braking step allows): one slack
    sigma >= 0 on every obstacle row, min sigma^2 + w |v - v_nom|^2, then the command nearest
    v_nom among those as safe. It brakes at a_max along the obstacle normals, away from the
    footprint it is inside; neighbour barriers are left out."""
    hard = [b for b in bs if b.hard]
    kc, kb = _kinematic_rows(v_now, params)
    c = np.vstack([np.hstack([np.array([b.normal_xy for b in hard]).reshape(-1, 2), np.ones((len(hard), 1))]),
                   np.hstack([kc, np.zeros((len(kc), 1))]),
                   [[0.0, 0.0, 1.0]]]).T
    b = np.concatenate([[-bb.allowed_mps for bb in hard], kb, [0.0]])
    g = np.diag([RELAX_WEIGHT, RELAX_WEIGHT, 1.0])
    a = np.array([RELAX_WEIGHT * float(v_nom[0]), RELAX_WEIGHT * float(v_nom[1]), 0.0])
    x = quadprog.solve_qp(g, a, c, b, 0)[0]  # feasible: the kinematic polygons always intersect
    sigma = max(0.0, float(x[2])) + SLACK_EPS_MPS
    v = solve_qp(v_nom, v_now, [Barrier(bb.normal_xy, bb.allowed_mps + sigma, True) for bb in hard], params)
    return x[:2] if v is None else v


def cbf_filter(pos_xy: np.ndarray, vel_xy: np.ndarray, v_nom: np.ndarray, neighbours: tuple[Neighbour, ...],
               memory: tuple[MemObstacle, ...], params: PlannerParams, hold_ticks: int = 1,
               lead_xy: np.ndarray | None = None) -> FilterResult:
    """The command to send instead of the planner's `v_nom`. Unchanged when the velocity the
    world would fly for it keeps every barrier and, where it may be flown for more than one
    period, so does v_nom itself (the world goes on ramping towards it a_max dt a period, along
    the segment from the first period's velocity to v_nom, which keeps a row if both ends do);
    else the QP's answer (within one period's change of the velocity, so flown as it is however
    long); else (infeasible) the prioritised answer that keeps every obstacle barrier; else the
    obstacle `backup`.
    `hold_ticks`: periods the world may fly this command (`approach_limit`); 1 in lockstep.
    `lead_xy`: a quadrotor's flown velocity less `lag_model_velocity` (None for a kinematic
    point, which flies its command): every barrier allows that much less closing speed."""
    bs = barriers(pos_xy, neighbours, memory, params, hold_ticks, lead_xy)
    # the world's reference starts from within the speed limit (world/quadrotor.py); a flown or
    # estimated velocity beyond it (an overshoot, a gust, noise) counts as at the limit
    vel_xy = _clip_norm(np.asarray(vel_xy, dtype=float), params.v_max_mps)
    if _satisfies(reachable_velocity(vel_xy, v_nom, params), bs) and (
            hold_ticks <= 1 or _satisfies(_clip_norm(np.asarray(v_nom, dtype=float), params.v_max_mps), bs)):
        return FilterResult((float(v_nom[0]), float(v_nom[1])), 0, len(bs))
    v = solve_qp(v_nom, vel_xy, bs, params)
    flags = 0
    if v is None:
        flags |= FILTER_INFEASIBLE
        v = prioritised_qp(v_nom, vel_xy, bs, params)
        if v is None:
            flags |= FILTER_BACKUP
            v = backup(v_nom, vel_xy, bs, params)
    if math.hypot(float(v[0] - v_nom[0]), float(v[1] - v_nom[1])) > INTERVENTION_MPS:
        flags |= FILTER_INTERVENED
    return FilterResult((float(v[0]), float(v[1])), flags, len(bs))


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    n = math.hypot(float(v[0]), float(v[1]))
    return v * (limit / n) if n > limit else v
