"""Planners: pure functions `(own state, neighbours, obstacle memory, planner state, params)
-> PlanOutput`. No I/O; the agent process is a thin shell around them.

The methods of "Multi-UAV Swarm Obstacle Avoidance Based on Potential Field Optimization"
(T-APF, I-APF, O-APF), exactly as fixed by ALGORITHM.md; one function per term, named after
its equation. docs/algorithm.md maps every equation to its function and lists the departures.
`orca` is a baseline outside the paper (RVO2 through pyrvo; docs/safety.md).

Frames: world ENU, planar (x, y) at the flight altitude; metres, seconds, radians. Forces are
velocity-like [m/s]: the command is the saturated resultant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pyrvo

from agents.geometry import polygon_distance
from agents.neighbours import select_neighbours
from agents.safety import flight_margin_obs_m
from agents.types import MemObstacle, Neighbour, Own
from swarm.core.config import PlannerParams


@dataclass(frozen=True)
class PlannerState:
    """What a planner carries from one tick to the next (the frozen sub-goal)."""

    sub_goal_xy: np.ndarray | None = None
    sub_goal_owner: int | None = None  # MemObstacle.key of the obstacle that made it
    # a plugin's own memory: None, bools, numbers, strings, numpy arrays and scalars, and
    # tuples, lists and dicts of these (what an agent's checkpoint keeps, agents/checkpoint.py)
    memo: tuple = ()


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


def saturate(force: np.ndarray, v_lim: float) -> np.ndarray:
    """sat(F, v) = F * min(1, v / |F|)."""
    norm = float(np.hypot(force[0], force[1]))
    if norm <= v_lim or norm == 0.0:
        return force.copy()
    return force * (v_lim / norm)


def hold_radius_m(params: PlannerParams) -> float:
    """How near its own estimate must put the UAV to its target before it holds [m]: eps_goal
    less the estimate's error (`margin_est_own_m`, 0 without noise), so that the truth, which the
    world judges arrival on, is within eps_goal too; never below eps_goal / 2. Holding at eps_goal
    of the estimate parked UAVs just outside eps_goal of their slots in calm air for good."""
    return max(params.eps_goal_m - params.margin_est_own_m, 0.5 * params.eps_goal_m)


def velocity_limit(own: Own, params: PlannerParams) -> float:
    """v_lim = min(v_max, |t - p| / tau): slows down on the final approach."""
    return min(params.v_max_mps, float(np.hypot(*(own.target_xy - own.pos_xy))) / params.tau_s)


def straight(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
             state: PlannerState, params: PlannerParams) -> PlanOutput:
    """Target attraction only, k_att (t - p), saturated: exercises the runtime, avoids nothing."""
    to_goal = own.target_xy - own.pos_xy
    if float(np.hypot(*to_goal)) < hold_radius_m(params):
        return PlanOutput(np.zeros(2), state)
    f_att = params.k_att * to_goal
    return PlanOutput(saturate(f_att, velocity_limit(own, params)), state, f_att=f_att)


# --- planar geometry -------------------------------------------------------------------------

def _norm(v: np.ndarray) -> float:
    return math.hypot(float(v[0]), float(v[1]))


def unit(v: np.ndarray) -> np.ndarray:
    """v / |v|; the zero vector for v = 0 (no direction)."""
    n = _norm(v)
    return np.zeros(2) if n == 0.0 else np.asarray(v, dtype=float) / n


def cross(a: np.ndarray, b: np.ndarray) -> float:
    """a.x * b.y - a.y * b.x: positive when b is counter-clockwise of a."""
    return float(a[0]) * float(b[1]) - float(a[1]) * float(b[0])


def angle_between(a: np.ndarray, b: np.ndarray) -> float:
    """Unsigned angle between a and b in [0, pi] (0 if either is zero)."""
    return math.atan2(abs(cross(a, b)), float(a[0]) * float(b[0]) + float(a[1]) * float(b[1]))


def rot90(v: np.ndarray) -> np.ndarray:
    """(x, y) -> (-y, x): a quarter turn counter-clockwise."""
    return np.array([-float(v[1]), float(v[0])])


# --- formation (eqs 2, 5) --------------------------------------------------------------------

def formation_force_eq5(pos_xy: np.ndarray, nb_pos_xy: np.ndarray, params: PlannerParams) -> np.ndarray:
    """Eq 5: force on UAV i at `pos_xy` from neighbour j at `nb_pos_xy` [m/s].

    dist < d pushes i away from j, dist = d is neutral, dist > d pulls i towards j.
    Coincident UAVs give 0 (the direction is undefined).
    """
    offset = nb_pos_xy - pos_xy
    dist = _norm(offset)
    if dist == 0.0:
        return np.zeros(2)
    e = offset / dist  # from i towards j
    if dist < params.d_m:
        return -params.beta * (1.0 / dist - 1.0 / params.d_m) * (1.0 / dist) ** 2 * e
    if dist > params.d_m:
        return params.alpha * (2.0 / (1.0 + math.exp(-dist)) - 1.0) * (dist - params.d_m) * e
    return np.zeros(2)


def interaction_force(pos_xy: np.ndarray, neighbours: tuple[Neighbour, ...],
                      params: PlannerParams) -> np.ndarray:
    """F_int: eq 5 summed over the selected neighbours, in their given order."""
    total = np.zeros(2)
    for nb in neighbours:
        total = total + formation_force_eq5(pos_xy, nb.pos_xy, params)
    return total


# --- obstacle footprint ----------------------------------------------------------------------

def flown_margin_m(params: PlannerParams) -> float:
    """The sub-goal's margin beyond the UAV's body: m_safe, or the safety filter's own obstacle
    margin where that is wider (cbf_margin_obs_m and, for a real flight, its tracking and
    estimate margins, agents/safety.py), so a sub-goal never lies where the filter would not let
    the UAV fly [m]. For a kinematic point without noise this is m_safe (0.3 or 1.5 m against
    the filter's 0.1). Adding the flight margins to m_safe instead put every sub-goal of an
    x500 with noise 0.17 to 0.20 m further out, and the wider swings broke the formation sooner."""
    return max(params.m_safe_m, params.cbf_margin_obs_m + flight_margin_obs_m(params))


def safe_distance(ob: MemObstacle, params: PlannerParams) -> float:
    """d_safe = R_obs + r_uav + m_safe, m_safe at least the filter's margin (`flown_margin_m`) [m]."""
    return ob.radius_m + params.r_uav_m + flown_margin_m(params)


def closest_footprint_point(pos_xy: np.ndarray, ob: MemObstacle) -> tuple[np.ndarray, float]:
    """The footprint's point nearest to `pos_xy`, and the signed distance to it [m] (negative
    inside the footprint): of the polygon where perception found flat faces, else of the circle."""
    if ob.hull_xy is not None:
        dist, n = polygon_distance(pos_xy, ob.hull_xy)
        return pos_xy - dist * n, dist
    offset = pos_xy - ob.centre_xy
    return ob.centre_xy + ob.radius_m * unit(offset), _norm(offset) - ob.radius_m


def away_from_footprint(pos_xy: np.ndarray, ob: MemObstacle) -> np.ndarray:
    """Unit direction out of the footprint at `pos_xy`: the polygon's normal (agents.geometry),
    else unit(p - c), which equals unit(p - closest point) outside the circle and still points
    outwards inside it."""
    if ob.hull_xy is not None:
        return polygon_distance(pos_xy, ob.hull_xy)[1]
    return unit(pos_xy - ob.centre_xy)


def heading_xy(own: Own, params: PlannerParams) -> np.ndarray:
    """Unit heading: the velocity direction, or unit(t - p) before motion."""
    if _norm(own.vel_xy) < params.v_heading_min_mps:
        return unit(own.target_xy - own.pos_xy)
    return unit(own.vel_xy)


def in_view(pos_xy: np.ndarray, heading: np.ndarray, ob: MemObstacle, params: PlannerParams) -> bool:
    """The nearest footprint point lies within d_pre and within the +-45 degree fan around the
    heading (the paper's Fig. 6 detection area). Inside the footprint counts as in view."""
    closest, rho = closest_footprint_point(pos_xy, ob)
    if rho > params.d_pre_m:
        return False
    if rho <= 0.0:
        return True
    return angle_between(closest - pos_xy, heading) <= math.radians(params.view_half_angle_deg)


# --- collision risk (eq 11) ------------------------------------------------------------------

def risk_side(pos_xy: np.ndarray, ob: MemObstacle, target_xy: np.ndarray) -> int:
    """sigma = sign(cross(-d_o, d_t)) = sign(cross(u, unit(t - p))), +1 when zero.

    +1: the target lies counter-clockwise of the obstacle, so the UAV passes on the left and
    eq 11 uses theta_L; -1: theta_R.
    """
    return -1 if cross(ob.centre_xy - pos_xy, target_xy - pos_xy) < 0.0 else 1


def risk_boundaries_eq11(dist_m: float, ob: MemObstacle, params: PlannerParams) -> tuple[float, float, float]:
    """(theta, theta_L, theta_R) of eq 11 at centre distance `dist_m` [rad].

    theta: tangent half-angle of the contact circle R + r_uav (risk 1 inside it);
    theta_L, theta_R: tangent angles of the safety circle d_safe (risk 0 beyond them), equal
    for a circular footprint.
    """
    theta = math.asin(min(1.0, (ob.radius_m + params.r_uav_m) / dist_m))
    theta_b = math.asin(min(1.0, safe_distance(ob, params) / dist_m))
    return theta, theta_b, theta_b


def collision_risk_eq11(pos_xy: np.ndarray, goal_xy: np.ndarray, target_xy: np.ndarray,
                        ob: MemObstacle, params: PlannerParams) -> float:
    """Eq 11: risk in [0, 1] of obstacle `ob` against the direction to `goal_xy`.

    phi = angle(u, unit(g - p)), u = unit(c - p). R = 1 for phi <= theta, linear down to 0 at
    the boundary theta_L or theta_R picked by the side rule (against the real target t), and 0
    for phi beyond the boundary, phi > pi/2, or an obstacle not nearer than the goal.
    """
    to_centre = ob.centre_xy - pos_xy
    to_goal = goal_xy - pos_xy
    dist_m = _norm(to_centre)
    if dist_m - ob.radius_m >= _norm(to_goal):
        return 0.0
    if dist_m == 0.0:
        return 1.0
    phi = angle_between(to_centre, to_goal)
    if phi > math.pi / 2:
        return 0.0
    theta, theta_l, theta_r = risk_boundaries_eq11(dist_m, ob, params)
    theta_b = theta_l if risk_side(pos_xy, ob, target_xy) > 0 else theta_r
    if phi <= theta:
        return 1.0
    if phi >= theta_b:
        return 0.0
    return 1.0 - (phi - theta) / (theta_b - theta)


# --- repulsion (eqs 8-9), risk-gated ---------------------------------------------------------

def repulsion_eq9(pos_xy: np.ndarray, ob: MemObstacle, params: PlannerParams) -> np.ndarray:
    """Eq 9: k_rep (1/rho - 1/d_o) (1/rho^2) n for rho <= d_o, else 0 [m/s].

    rho: distance to the closest footprint point, floored at rho_min (finite inside a
    footprint); n = `away_from_footprint`.
    """
    _, rho = closest_footprint_point(pos_xy, ob)
    if rho > params.d_o_m:
        return np.zeros(2)
    rho = max(rho, params.rho_min_m)
    magnitude = params.k_rep * (1.0 / rho - 1.0 / params.d_o_m) / rho**2
    return magnitude * away_from_footprint(pos_xy, ob)


def repulsion_weight(risk: float, pos_xy: np.ndarray, ob: MemObstacle, params: PlannerParams) -> float:
    """w_k: the risk itself ("continuous") or 1 if risk > R_on else 0 ("binary"); always 1
    inside the safety circle (D < d_safe)."""
    if _norm(ob.centre_xy - pos_xy) < safe_distance(ob, params):
        return 1.0
    if params.weighting == "binary":
        return 1.0 if risk > params.r_on else 0.0
    return risk


# --- auxiliary sub-goal (eqs 12-13) ----------------------------------------------------------

def sub_goal_eq12_13(pos_xy: np.ndarray, ob: MemObstacle, sigma: int, params: PlannerParams) -> np.ndarray:
    """Eqs 12-13 in vector form: p_aux = c + d_safe * sigma * rot90(unit(c - p)), where the
    perpendicular L2 to the obstacle line L1 through c meets the safety circle."""
    return ob.centre_xy + safe_distance(ob, params) * sigma * rot90(unit(ob.centre_xy - pos_xy))


def sub_goal_blocked(point_xy: np.ndarray, owner: MemObstacle, memory: tuple[MemObstacle, ...],
                     params: PlannerParams) -> bool:
    """True if `point_xy` lies within the sub-goal margin (`flown_margin_m`) of another known obstacle's footprint."""
    return any(_norm(point_xy - ob.centre_xy) - ob.radius_m < flown_margin_m(params)
               for ob in memory if ob.key != owner.key)


def segment_distance_m(a_xy: np.ndarray, b_xy: np.ndarray, point_xy: np.ndarray) -> float:
    """Distance from `point_xy` to the segment a-b [m]."""
    ab = b_xy - a_xy
    length_sq = float(ab @ ab)
    t = 0.0 if length_sq == 0.0 else min(1.0, max(0.0, float((point_xy - a_xy) @ ab) / length_sq))
    return _norm(point_xy - (a_xy + t * ab))


def passage_blocked(pos_xy: np.ndarray, point_xy: np.ndarray, owner: MemObstacle,
                    memory: tuple[MemObstacle, ...], params: PlannerParams) -> bool:
    """For a real flight (flight margins on; False without them, as the paper's rule has it):
    True if the straight way from `pos_xy` to the sub-goal passes another known obstacle (nearer
    than the sub-goal keeps from its own, r_uav + `flown_margin_m`) that leaves its
    owner a gap the UAV cannot fly through: narrower than the safety filter's obstacle margin
    on both sides, 2 (r_uav + cbf_margin_obs_m + the flight margins). The paper's rule judges the
    point alone, and a sub-goal beyond a 1.50 m gap (the filter keeps 0.80 m from each surface
    in moderate wind) held a UAV in it until the time limit (random-6 seed 18, n = 10). Round
    footprints only: the gap is measured between circles, which a flat-faced footprint's
    enclosing circle overstates (with boxes judged so, one UAV of RVO2's Blocks, crossing-4 at
    n = 16, wandered in the open cross until the time limit)."""
    if flight_margin_obs_m(params) == 0.0 or owner.hull_xy is not None:
        return False
    keep_m = params.r_uav_m + flown_margin_m(params)
    fits_m = 2.0 * (params.r_uav_m + params.cbf_margin_obs_m + flight_margin_obs_m(params))
    return any(segment_distance_m(pos_xy, point_xy, ob.centre_xy) - ob.radius_m < keep_m
               and _norm(ob.centre_xy - owner.centre_xy) - ob.radius_m - owner.radius_m < fits_m
               for ob in memory if ob.key != owner.key and ob.hull_xy is None)


def feasible_sub_goal(pos_xy: np.ndarray, target_xy: np.ndarray, ob: MemObstacle,
                      memory: tuple[MemObstacle, ...], params: PlannerParams) -> np.ndarray:
    """The sub-goal on the side sigma of the side rule, or on the other side when only the
    other side is clear of the remaining obstacles (the point, and for a real flight the way
    there: `passage_blocked`)."""
    def blocked(point_xy: np.ndarray) -> bool:
        return (sub_goal_blocked(point_xy, ob, memory, params)
                or passage_blocked(pos_xy, point_xy, ob, memory, params))

    sigma = risk_side(pos_xy, ob, target_xy)
    preferred = sub_goal_eq12_13(pos_xy, ob, sigma, params)
    if blocked(preferred):
        other = sub_goal_eq12_13(pos_xy, ob, -sigma, params)
        if not blocked(other):
            return other
    return preferred


def active_goal(own: Own, state: PlannerState) -> np.ndarray:
    """g: the sub-goal if one exists, else the target t."""
    return own.target_xy if state.sub_goal_xy is None else state.sub_goal_xy


def release_sub_goal(own: Own, memory: tuple[MemObstacle, ...], state: PlannerState,
                     params: PlannerParams) -> PlannerState:
    """Drop the sub-goal when reached (|p - p_aux| < eps_aux), when its obstacle's risk towards
    the real target t is 0, when its obstacle is no longer remembered, or when it lies inside a
    remembered footprint (the memory grew over it since it was made: it cannot be reached)."""
    if state.sub_goal_xy is None:
        return state
    owner = next((ob for ob in memory if ob.key == state.sub_goal_owner), None)
    if owner is None or _norm(own.pos_xy - state.sub_goal_xy) < params.eps_aux_m:
        return PlannerState()
    if any(closest_footprint_point(state.sub_goal_xy, ob)[1] < 0.0 for ob in memory):
        return PlannerState()
    if collision_risk_eq11(own.pos_xy, own.target_xy, own.target_xy, owner, params) == 0.0:
        return PlannerState()
    return state


def trigger_sub_goal(own: Own, memory: tuple[MemObstacle, ...], risks: tuple[float, ...],
                     state: PlannerState, params: PlannerParams) -> PlannerState:
    """Create or replace the sub-goal for the in-view obstacle (not the current owner) with the
    highest risk towards the active goal (ties: nearest, then lowest key) if it exceeds R_on.
    The new sub-goal is frozen until released."""
    heading = heading_xy(own, params)
    best: tuple[tuple[float, float, int], MemObstacle] | None = None
    for ob, risk in zip(memory, risks, strict=True):
        if ob.key == state.sub_goal_owner or not in_view(own.pos_xy, heading, ob, params):
            continue
        rank = (-risk, _norm(ob.centre_xy - own.pos_xy), ob.key)
        if best is None or rank < best[0]:
            best = (rank, ob)
    if best is None or -best[0][0] <= params.r_on:
        return state
    ob = best[1]
    return PlannerState(feasible_sub_goal(own.pos_xy, own.target_xy, ob, memory, params), ob.key)


# --- attraction (eqs 7, 14-17) ---------------------------------------------------------------

def linear_attraction_eq7(pos_xy: np.ndarray, goal_xy: np.ndarray, params: PlannerParams) -> np.ndarray:
    """Eq 7 with its sign corrected: k_att (g - p), towards the goal [m/s]."""
    return params.k_att * (goal_xy - pos_xy)


def rho_eq15(own: Own, params: PlannerParams) -> float:
    """Eq 15: rho = |s - t|^gamma / (|s - t|/2 + |p - t|), distances in metres (0 when s = p = t)."""
    span = _norm(own.start_xy - own.target_xy)
    denominator = span / 2.0 + _norm(own.pos_xy - own.target_xy)
    return 0.0 if denominator == 0.0 else span**params.gamma / denominator


def enhanced_attraction_eq14(own: Own, params: PlannerParams) -> np.ndarray:
    """Eq 14: F_en_att = k_att exp(rho) unit(t - p), growing as the UAV nears its target [m/s]."""
    return params.k_att * math.exp(rho_eq15(own, params)) * unit(own.target_xy - own.pos_xy)


def aux_attraction_eq16(pos_xy: np.ndarray, sub_goal_xy: np.ndarray, params: PlannerParams) -> np.ndarray:
    """Eq 16: F_aux_att = k_att exp(min((delta / |p - p_aux|)^2, e_cap)) unit(p_aux - p) [m/s].

    The cap only guards against float overflow, which exp would hit below 0.6 m; with the
    default e_cap = 50 it binds below 2.26 m, where the pull (e^50) still dominates."""
    dist = _norm(sub_goal_xy - pos_xy)
    if dist == 0.0:
        return np.zeros(2)
    exponent = min((params.delta / dist) ** 2, params.e_cap)
    return params.k_att * math.exp(exponent) * unit(sub_goal_xy - pos_xy)


def attraction_eq17(own: Own, state: PlannerState, params: PlannerParams) -> np.ndarray:
    """Eq 17: the sub-goal's eq 16 pull if a sub-goal exists, else the target's eq 14 pull."""
    if state.sub_goal_xy is None:
        return enhanced_attraction_eq14(own, params)
    return aux_attraction_eq16(own.pos_xy, state.sub_goal_xy, params)


# --- the three methods -----------------------------------------------------------------------

def _plan(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
          state: PlannerState, params: PlannerParams, *, risk_gated: bool, enhanced: bool) -> PlanOutput:
    """One tick of T-APF (neither flag), I-APF (risk_gated) or O-APF (both).

    F = F_att + sum_k w_k F_rep,k + F_int (eq 10 plus eq 5), commanded as sat(F, v_lim).
    """
    pos = own.pos_xy
    target = own.target_xy
    if _norm(target - pos) < hold_radius_m(params):
        risks = tuple(collision_risk_eq11(pos, target, target, ob, params) for ob in memory)
        return PlanOutput(np.zeros(2), PlannerState(), risks=risks)

    used = select_neighbours(pos, (nb for nb in neighbours if nb.uav_id != own.uav_id),
                             params.r_comm_m, params.k_nn)

    if risk_gated:
        state = release_sub_goal(own, memory, state, params)
        goal = active_goal(own, state)
        risks = tuple(collision_risk_eq11(pos, goal, target, ob, params) for ob in memory)
        triggered = trigger_sub_goal(own, memory, risks, state, params)
        if triggered is not state:
            state = triggered
            goal = active_goal(own, state)
            risks = tuple(collision_risk_eq11(pos, goal, target, ob, params) for ob in memory)
        weights = tuple(repulsion_weight(r, pos, ob, params) for r, ob in zip(risks, memory, strict=True))
    else:
        goal = target
        risks = tuple(collision_risk_eq11(pos, target, target, ob, params) for ob in memory)  # reported only
        weights = (1.0,) * len(memory)

    if enhanced:
        f_att = attraction_eq17(own, state, params)
    else:
        f_att = linear_attraction_eq7(pos, goal, params)
    f_rep = np.zeros(2)
    for w, ob in zip(weights, memory, strict=True):
        if w > 0.0:
            f_rep = f_rep + w * repulsion_eq9(pos, ob, params)
    f_int = interaction_force(pos, used, params)
    force = f_att + f_rep + f_int

    ids = tuple(nb.uav_id for nb in used)
    if _norm(force) < params.f_stall:
        return PlanOutput(np.zeros(2), state, f_att, f_rep, f_int, risks, ids, stalled=True)
    return PlanOutput(saturate(force, velocity_limit(own, params)), state, f_att, f_rep, f_int, risks, ids)


def tapf(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
         state: PlannerState, params: PlannerParams) -> PlanOutput:
    """T-APF: eq 5 + sign-corrected eq 7 towards t + eq 9 for every remembered obstacle.

    No risk gating and no sub-goals; the reported risks (towards t) are for display only."""
    return _plan(own, neighbours, memory, state, params, risk_gated=False, enhanced=False)


def iapf(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
         state: PlannerState, params: PlannerParams) -> PlanOutput:
    """I-APF (a documented reconstruction of the paper's reference [28]): eq 5, risk-gated
    eq 9, sub-goals, and linear attraction k_att (g - p) towards the active goal."""
    return _plan(own, neighbours, memory, state, params, risk_gated=True, enhanced=False)


def oapf(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
         state: PlannerState, params: PlannerParams) -> PlanOutput:
    """O-APF, the paper's method: eq 5, risk-gated eq 9, sub-goals, and eq 17 attraction."""
    return _plan(own, neighbours, memory, state, params, risk_gated=True, enhanced=True)


# --- the ORCA baseline (not in the paper; ALGORITHM.md "Beyond the paper") -------------------

ORCA_POLYGON_SIDES = 12  # sides of the polygon circumscribing a remembered footprint circle


def footprint_polygon(ob: MemObstacle) -> list[tuple[float, float]]:
    """The obstacle's footprint as a convex polygon, counter-clockwise (RVO2's order): its
    hull where perception found flat faces, else the regular polygon circumscribing its circle.
    RVO2 computes in float32: a hull vertex equal to the one before it there is dropped (an edge
    of zero length has no direction)."""
    if ob.hull_xy is not None:
        single = ob.hull_xy.astype(np.float32)
        distinct = np.any(single != np.roll(single, 1, axis=0), axis=1)
        return [(float(x), float(y)) for x, y in ob.hull_xy[distinct]]
    k = ORCA_POLYGON_SIDES
    r = ob.radius_m / math.cos(math.pi / k)
    cx, cy = float(ob.centre_xy[0]), float(ob.centre_xy[1])
    return [(cx + r * math.cos(2 * math.pi * i / k), cy + r * math.sin(2 * math.pi * i / k)) for i in range(k)]


def orca(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
         state: PlannerState, params: PlannerParams) -> PlanOutput:
    """ORCA through RVO2 (`pyrvo`): a fresh RVO2 problem per tick from what this agent knows.

    Agent 0 is this UAV (radius r_uav, its velocity, preferred velocity towards its slot capped
    at v_lim = min(v_max, |t - p| / tau)); each heard neighbour within r_comm is an agent (nearest
    first) at its predicted position with its reported velocity as its velocity and preferred
    velocity; each remembered
    obstacle is its `footprint_polygon` (RVO2 keeps the UAV's radius from it).
    Neighbour distance r_comm, orca_max_neighbours, horizons orca_horizon_s (UAVs) and
    orca_horizon_obst_s (obstacles); RVO2 steps once with dt and agent 0's new velocity is the
    command. RVO2 computes in float32."""
    to_goal = own.target_xy - own.pos_xy
    if _norm(to_goal) < hold_radius_m(params):
        return PlanOutput(np.zeros(2), state)
    pref = saturate(to_goal, velocity_limit(own, params))
    sim = pyrvo.RVOSimulator(params.dt_s, params.r_comm_m, params.orca_max_neighbours, params.orca_horizon_s,
                             params.orca_horizon_obst_s, params.r_uav_m, params.v_max_mps)
    others = select_neighbours(own.pos_xy, [nb for nb in neighbours if nb.uav_id != own.uav_id],
                               params.r_comm_m, len(neighbours))
    for pos, vel, pref_v in ((own.pos_xy, own.vel_xy, pref), *((nb.pos_xy, nb.vel_xy, nb.vel_xy) for nb in others)):
        i = sim.add_agent((float(pos[0]), float(pos[1])))
        sim.set_agent_velocity(i, (float(vel[0]), float(vel[1])))
        sim.set_agent_pref_velocity(i, (float(pref_v[0]), float(pref_v[1])))
    for ob in memory:
        sim.add_obstacle(footprint_polygon(ob))
    if memory:
        sim.process_obstacles()
    sim.do_step()
    v = sim.get_agent_velocity(0)
    ids = tuple(nb.uav_id for nb in others[:params.orca_max_neighbours])
    return PlanOutput(np.array([float(v.x), float(v.y)]), state, f_att=pref, neighbours=ids)
