"""The planners' mathematics against hand-computed values (ALGORITHM.md), and a closed-loop 2-D
run of each method through the paper scenario with ideal obstacle knowledge."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agents import planners as pl
from agents.geometry import box_polygon, convex_hull, enclosing_circle, polygon_distance
from agents.planners import PlannerState
from agents.plugins import load_planner, planner_names
from agents.types import MemObstacle, Neighbour, Own
from swarm.core import scenario
from swarm.core.config import PlannerParams, WorldParams
from swarm.core.errors import ConfigError
from world.kinematics import Kin, step_kinematics

P = PlannerParams()


def v(x: float, y: float) -> np.ndarray:
    return np.array([x, y], dtype=float)


def ob(x: float, y: float, radius: float, key: int = 0) -> MemObstacle:
    return MemObstacle(key, v(x, y), radius, v(x - radius, y - radius), v(x + radius, y + radius))


def own(pos=(0.0, 0.0), target=(10.0, 0.0), vel=(0.0, 0.0), start=None, uav_id=0) -> Own:
    return Own(uav_id, v(*pos), v(*vel), v(*(start if start is not None else pos)), v(*target))


# --- eq 5 ------------------------------------------------------------------------------------

def test_eq5_below_d_pushes_away():
    # dist 2 < d 4: -beta (1/2 - 1/4) (1/2)^2 e = -10 * 0.25 * 0.25 = -0.625 along e = +x
    f = pl.formation_force_eq5(v(0, 0), v(2, 0), P)
    np.testing.assert_allclose(f, [-0.625, 0.0], rtol=0, atol=1e-15)


def test_eq5_at_d_is_zero():
    assert np.array_equal(pl.formation_force_eq5(v(1, 1), v(1, 5), P), np.zeros(2))


def test_eq5_above_d_pulls_towards():
    # dist 5 > d: alpha (2 / (1 + e^-5) - 1) (5 - 4) e, e = +y; 2/(1+e^-5) - 1 = tanh(2.5)
    f = pl.formation_force_eq5(v(0, 0), v(0, 5), P)
    assert f[0] == 0.0
    assert f[1] == pytest.approx(0.1 * 0.98661429815143, rel=1e-12)


def test_eq5_direction_is_from_i_towards_j_in_any_direction():
    f = pl.formation_force_eq5(v(1, 2), v(1 + 0.6 * 2, 2 + 0.8 * 2), P)  # dist 2 along (0.6, 0.8)
    np.testing.assert_allclose(f, [-0.625 * 0.6, -0.625 * 0.8], atol=1e-15)


def test_interaction_force_sums_neighbours():
    nbs = (Neighbour(1, v(2, 0), v(0, 0)), Neighbour(2, v(0, 5), v(0, 0)))
    f = pl.interaction_force(v(0, 0), nbs, P)
    np.testing.assert_allclose(f, [-0.625, 0.1 * 0.98661429815143], rtol=1e-12)


# --- eq 11 -----------------------------------------------------------------------------------
# Obstacle at (5, 0), R = 1, seen from the origin: theta = asin(1.3 / 5), theta_b = asin(2.8 / 5).
THETA = math.asin(1.3 / 5)  # 0.26302
THETA_B = math.asin(2.8 / 5)  # 0.59438
OB5 = ob(5, 0, 1.0)


def goal_at(angle: float, dist: float = 10.0) -> np.ndarray:
    return v(dist * math.cos(angle), dist * math.sin(angle))


def test_risk_one_inside_contact_cone():
    g = goal_at(0.1)
    assert pl.collision_risk_eq11(v(0, 0), g, g, OB5, P) == 1.0
    g = goal_at(THETA)  # on the boundary: phi <= theta
    assert pl.collision_risk_eq11(v(0, 0), g, g, OB5, P) == 1.0


def test_risk_linear_between_boundaries():
    g = goal_at(0.4)
    expected = 1.0 - (0.4 - THETA) / (THETA_B - THETA)  # 0.58662
    assert pl.collision_risk_eq11(v(0, 0), g, g, OB5, P) == pytest.approx(expected, rel=1e-12)
    assert expected == pytest.approx(0.58662, abs=1e-5)


def test_risk_zero_beyond_safety_boundary():
    g = goal_at(THETA_B + 1e-9)
    assert pl.collision_risk_eq11(v(0, 0), g, g, OB5, P) == 0.0
    g = goal_at(0.7)
    assert pl.collision_risk_eq11(v(0, 0), g, g, OB5, P) == 0.0


def test_risk_inside_safety_circle_and_beyond_right_angle():
    # D = 2 < d_safe 2.8: theta_b = pi/2, theta = asin(0.65)
    near = ob(2, 0, 1.0)
    theta = math.asin(0.65)
    g = goal_at(1.5)
    expected = 1.0 - (1.5 - theta) / (math.pi / 2 - theta)  # 0.08202
    assert pl.collision_risk_eq11(v(0, 0), g, g, near, P) == pytest.approx(expected, rel=1e-12)
    g = goal_at(math.pi / 2 + 0.01)  # phi > pi/2
    assert pl.collision_risk_eq11(v(0, 0), g, g, near, P) == 0.0


def test_risk_zero_for_obstacle_not_nearer_than_goal():
    # D - R = 4: a goal 3 m ahead on the same line sees no risk, one 4.5 m ahead does
    assert pl.collision_risk_eq11(v(0, 0), v(3, 0), v(3, 0), OB5, P) == 0.0
    assert pl.collision_risk_eq11(v(0, 0), v(4, 0), v(4, 0), OB5, P) == 0.0
    assert pl.collision_risk_eq11(v(0, 0), v(4.5, 0), v(4.5, 0), OB5, P) == 1.0


def test_risk_side_from_cross_product():
    assert pl.risk_side(v(0, 0), OB5, goal_at(0.3)) == 1  # target counter-clockwise: theta_L
    assert pl.risk_side(v(0, 0), OB5, goal_at(-0.3)) == -1  # clockwise: theta_R
    assert pl.risk_side(v(0, 0), OB5, v(10, 0)) == 1  # collinear: +1


def test_risk_equal_on_both_sides_of_a_circle():
    left, right = goal_at(0.4), goal_at(-0.4)
    r_left = pl.collision_risk_eq11(v(0, 0), left, left, OB5, P)
    r_right = pl.collision_risk_eq11(v(0, 0), right, right, OB5, P)
    assert r_left == pytest.approx(r_right, rel=1e-12)
    theta, theta_l, theta_r = pl.risk_boundaries_eq11(5.0, OB5, P)
    assert (theta, theta_l, theta_r) == pytest.approx((THETA, THETA_B, THETA_B), rel=1e-12)


def test_risk_against_active_goal_not_target():
    # the direction comes from the goal argument; the target only picks the side
    g = goal_at(0.1)
    assert pl.collision_risk_eq11(v(0, 0), g, goal_at(-1.0), OB5, P) == 1.0


# --- eq 9 and the weighting ------------------------------------------------------------------

def test_eq9_repulsion_value_and_direction():
    # rho = 3 - 1 = 2, n = -x: 500 (1/2 - 1/6) / 4 = 41.666...
    f = pl.repulsion_eq9(v(0, 0), ob(3, 0, 1.0), P)
    np.testing.assert_allclose(f, [-500 * (1 / 2 - 1 / 6) / 4, 0.0], rtol=1e-12)
    assert f[0] == pytest.approx(-41.6666667, rel=1e-8)


def test_eq9_zero_beyond_d_o_and_finite_inside():
    assert np.array_equal(pl.repulsion_eq9(v(0, 0), ob(8, 0, 1.0), P), np.zeros(2))  # rho 7 > 6
    f = pl.repulsion_eq9(v(0, 0), ob(0.5, 0, 1.0), P)  # inside: rho floored, pushes outwards
    rho = P.rho_min_m
    np.testing.assert_allclose(f, [-500 * (1 / rho - 1 / 6) / rho**2, 0.0], rtol=1e-12)


def test_repulsion_weight_continuous_binary_and_override():
    far = ob(10, 0, 1.0)  # D = 10 > d_safe
    assert pl.repulsion_weight(0.3, v(0, 0), far, P) == 0.3
    binary = dataclasses.replace(P, weighting="binary")
    assert pl.repulsion_weight(0.3, v(0, 0), far, binary) == 1.0
    assert pl.repulsion_weight(0.0, v(0, 0), far, binary) == 0.0
    near = ob(2.7, 0, 1.0)  # D = 2.7 < d_safe 2.8
    assert pl.repulsion_weight(0.0, v(0, 0), near, P) == 1.0
    assert pl.repulsion_weight(0.0, v(0, 0), near, binary) == 1.0


def test_unknown_weighting_is_a_config_error():
    with pytest.raises(ConfigError, match="weighting"):
        PlannerParams(weighting="smooth")


# --- sub-goal (eqs 12-13) --------------------------------------------------------------------

def test_sub_goal_position_both_sides():
    np.testing.assert_allclose(pl.sub_goal_eq12_13(v(0, 0), OB5, 1, P), [5.0, 2.8], atol=1e-15)
    np.testing.assert_allclose(pl.sub_goal_eq12_13(v(0, 0), OB5, -1, P), [5.0, -2.8], atol=1e-15)


def test_sub_goal_position_oblique_line():
    # u = (0.6, 0.8), rot90(u) = (-0.8, 0.6), d_safe = 2.8: the printed eqs 12-13 break here
    o = ob(3, 4, 1.0)
    p_aux = pl.sub_goal_eq12_13(v(0, 0), o, 1, P)
    np.testing.assert_allclose(p_aux, [3 - 2.24, 4 + 1.68], atol=1e-12)
    assert np.hypot(*(p_aux - o.centre_xy)) == pytest.approx(2.8, rel=1e-12)
    assert np.dot(p_aux - o.centre_xy, o.centre_xy) == pytest.approx(0.0, abs=1e-12)


def test_feasible_sub_goal_switches_side_only_if_other_side_clear():
    target = goal_at(0.3)  # sigma = +1: preferred side (5, 2.8)
    blocker = ob(5, 4.5, 0.5, key=1)  # 1.2 m from (5, 2.8) - 0.5 = 1.2 < m_safe
    memory = (OB5, blocker)
    np.testing.assert_allclose(pl.feasible_sub_goal(v(0, 0), target, OB5, (OB5,), P), [5, 2.8])
    np.testing.assert_allclose(pl.feasible_sub_goal(v(0, 0), target, OB5, memory, P), [5, -2.8])
    both = memory + (ob(5, -4.5, 0.5, key=2),)
    np.testing.assert_allclose(pl.feasible_sub_goal(v(0, 0), target, OB5, both, P), [5, 2.8])


def test_a_real_flight_sub_goal_avoids_a_gap_the_filter_would_not_pass():
    """The preferred side's point is clear of the blocker, but the way there runs through the
    0.96 m gap between the blocker and the obstacle, where the filter keeps 0.8 m from each
    surface (1.6 m): with flight margins the other side is taken; without them (the paper's
    rule) the preferred one. A way past an obstacle that leaves a gap wide enough stays."""
    target = goal_at(0.3)  # sigma = +1: the preferred side is +y
    base = dataclasses.replace(P, m_safe_m=0.3)  # the filter's m_safe: d_safe 1.6 m
    flown = dataclasses.replace(base, margin_track_m=0.28, margin_est_obs_m=0.12)  # d_safe 1.8 m
    blocker = ob(3.6, 1.9, 0.4, key=1)  # 1.0 m from (5, 1.8); a 0.96 m gap to OB5
    memory = (OB5, blocker)
    assert not pl.sub_goal_blocked(v(5, 1.8), OB5, memory, flown)
    np.testing.assert_allclose(pl.feasible_sub_goal(v(0, 0), target, OB5, memory, base), [5, 1.6])
    assert not pl.passage_blocked(v(0, 0), v(5, 1.6), OB5, memory, base)
    assert pl.passage_blocked(v(0, 0), v(5, 1.8), OB5, memory, flown)
    assert not pl.passage_blocked(v(0, 0), v(5, -1.8), OB5, memory, flown)
    np.testing.assert_allclose(pl.feasible_sub_goal(v(0, 0), target, OB5, memory, flown), [5, -1.8])
    both = memory + (ob(3.6, -1.9, 0.4, key=2),)  # both ways blocked: the preferred side
    np.testing.assert_allclose(pl.feasible_sub_goal(v(0, 0), target, OB5, both, flown), [5, 1.8])
    wide = ob(2.5, 2.0, 0.5, key=1)  # 0.54 m from the way there (keep 0.8 m), but a 1.70 m gap to OB5
    assert pl.segment_distance_m(v(0, 0), v(5, 1.8), wide.centre_xy) - 0.5 == pytest.approx(0.54, abs=0.01)
    assert not pl.passage_blocked(v(0, 0), v(5, 1.8), OB5, (OB5, wide), flown)
    # flat-faced footprints keep the paper's rule: a gap between enclosing circles overstates them
    square = np.array([[3.2, 1.5], [4.0, 1.5], [4.0, 2.3], [3.2, 2.3]])
    assert not pl.passage_blocked(v(0, 0), v(5, 1.8), OB5, (OB5, dataclasses.replace(blocker, hull_xy=square)), flown)
    assert not pl.passage_blocked(v(0, 0), v(5, 1.8), dataclasses.replace(OB5, hull_xy=square + 1.0), memory, flown)


def test_segment_distance():
    assert pl.segment_distance_m(v(0, 0), v(4, 0), v(2, 3)) == 3.0
    assert pl.segment_distance_m(v(0, 0), v(4, 0), v(7, 4)) == 5.0
    assert pl.segment_distance_m(v(1, 1), v(1, 1), v(4, 5)) == 5.0


def test_sub_goal_created_frozen_and_released_on_arrival():
    me = own(pos=(0, 0), target=(20, 0.5), vel=(2, 0))
    out = pl.oapf(me, (), (OB5,), PlannerState(), P)
    assert out.state.sub_goal_owner == 0
    np.testing.assert_allclose(out.state.sub_goal_xy, [5, 2.8], atol=1e-12)  # sigma = +1
    # frozen: from elsewhere the sub-goal is not recomputed
    moved = own(pos=(1, 0.5), target=(20, 0.5), vel=(2, 1))
    again = pl.oapf(moved, (), (OB5,), out.state, P)
    assert again.state is out.state
    # released once within eps_aux of it
    there = own(pos=(5, 2.45), target=(20, 0.5), vel=(2, 0))
    assert pl.release_sub_goal(there, (OB5,), out.state, P) == PlannerState()


def test_sub_goal_released_when_owner_risk_to_target_is_zero():
    state = PlannerState(v(5, 2.8), 0)
    me = own(pos=(0, 0), target=goal_at(0.7, 20), vel=(2, 0))  # phi 0.7 > theta_b towards t
    assert pl.release_sub_goal(me, (OB5,), state, P) == PlannerState()
    me = own(pos=(0, 0), target=goal_at(0.1, 20), vel=(2, 0))  # still at risk: kept
    assert pl.release_sub_goal(me, (OB5,), state, P) is state
    assert pl.release_sub_goal(me, (), state, P) == PlannerState()  # owner forgotten


def test_trigger_needs_obstacle_in_view():
    me = own(pos=(0, 0), target=(20, 0), vel=(2, 0))
    behind = ob(-5, 0, 1.0)  # risk 0 anyway; also outside the fan
    side = ob(0, 4, 1.0, key=1)  # 90 degrees off the heading
    far = ob(8, 0, 1.0, key=2)  # nearest point 7 m > d_pre
    memory = (behind, side, far)
    risks = tuple(pl.collision_risk_eq11(me.pos_xy, me.target_xy, me.target_xy, o, P) for o in memory)
    assert risks[2] == 1.0
    assert pl.trigger_sub_goal(me, memory, risks, PlannerState(), P) == PlannerState()
    # before motion the heading is unit(t - p); in the fan the far obstacle's twin triggers
    ahead = ob(6, 0, 1.0, key=3)
    out = pl.trigger_sub_goal(own(target=(20, 0)), (ahead,), (1.0,), PlannerState(), P)
    assert out.sub_goal_owner == 3


def test_in_view_fan_edges():
    heading = v(1, 0)
    assert pl.in_view(v(0, 0), heading, ob(4, 3.9, 0.5), P)  # nearest point at about 44 degrees
    assert not pl.in_view(v(0, 0), heading, ob(4, 4.3, 0.5), P)  # about 47 degrees
    assert pl.in_view(v(0, 0), heading, ob(6.5, 0, 0.5), P)  # nearest point exactly d_pre
    assert not pl.in_view(v(0, 0), heading, ob(6.6, 0, 0.5), P)


def test_trigger_picks_highest_risk_then_nearest_and_skips_owner():
    me = own(pos=(0, 0), target=(20, 0), vel=(2, 0))
    a, b, c = ob(5, 0, 1.0, key=0), ob(4, 1, 0.5, key=1), ob(6, -1, 0.5, key=2)
    out = pl.trigger_sub_goal(me, (a, b, c), (0.5, 0.9, 0.9), PlannerState(), P)
    assert out.sub_goal_owner == 1  # highest risk; tie with key 2 broken by distance
    owned = PlannerState(v(4, 3), 1)
    out = pl.trigger_sub_goal(me, (a, b, c), (0.5, 0.9, 0.9), owned, P)
    assert out.sub_goal_owner == 2
    assert pl.trigger_sub_goal(me, (a,), (0.0,), PlannerState(), P) == PlannerState()  # R <= R_on


# --- attraction (eqs 7, 14-17) ---------------------------------------------------------------

def test_eq15_and_eq14_values():
    me = own(pos=(0, 0), start=(0, 0), target=(45, 0))
    rho = 45**1.2 / (22.5 + 45)
    assert pl.rho_eq15(me, P) == pytest.approx(rho, rel=1e-12)
    assert rho == pytest.approx(1.42742, abs=1e-5)  # 45^1.2 = 96.351
    np.testing.assert_allclose(pl.enhanced_attraction_eq14(me, P), [math.exp(rho), 0.0], rtol=1e-12)
    near = own(pos=(44, 0), start=(0, 0), target=(45, 0))  # stronger near the target
    assert pl.rho_eq15(near, P) == pytest.approx(45**1.2 / 23.5, rel=1e-12)


def test_eq16_value_and_exponent_cap():
    f = pl.aux_attraction_eq16(v(0, 0), v(16, 0), P)  # (16/16)^2 = 1
    np.testing.assert_allclose(f, [math.e, 0.0], rtol=1e-12)
    f = pl.aux_attraction_eq16(v(0, 0), v(0, 4), P)  # (16/4)^2 = 16 < cap
    np.testing.assert_allclose(f, [0.0, math.exp(16)], rtol=1e-12)
    f = pl.aux_attraction_eq16(v(0, 0), v(0, 1), P)  # 256 capped at 50
    np.testing.assert_allclose(f, [0.0, math.exp(50)], rtol=1e-12)
    f = pl.aux_attraction_eq16(v(0, 0), v(1e-3, 0), P)  # would overflow uncapped
    assert np.all(np.isfinite(f))


def test_eq17_switch():
    me = own(pos=(0, 0), start=(0, 0), target=(45, 0))
    np.testing.assert_array_equal(pl.attraction_eq17(me, PlannerState(), P),
                                  pl.enhanced_attraction_eq14(me, P))
    sub = PlannerState(v(0, 8), 0)
    np.testing.assert_array_equal(pl.attraction_eq17(me, sub, P),
                                  pl.aux_attraction_eq16(me.pos_xy, v(0, 8), P))


def test_tapf_attraction_points_at_target():
    np.testing.assert_allclose(pl.linear_attraction_eq7(v(1, 1), v(4, 5), P), [3, 4])
    out = pl.tapf(own(pos=(1, 1), target=(4, 5)), (), (), PlannerState(), P)
    np.testing.assert_allclose(out.f_att, [3, 4])
    np.testing.assert_allclose(out.vel_cmd_xy, [1.2, 1.6])  # saturated to v_max 2


def test_tapf_repels_every_obstacle_within_d_o_without_risk():
    behind = ob(-3, 0, 1.0)  # risk 0, still repels under T-APF
    out = pl.tapf(own(target=(10, 0)), (), (behind,), PlannerState(), P)
    np.testing.assert_allclose(out.f_rep, pl.repulsion_eq9(v(0, 0), behind, P))
    assert out.state == PlannerState()
    gated = pl.oapf(own(target=(10, 0)), (), (behind,), PlannerState(), P)
    np.testing.assert_array_equal(gated.f_rep, np.zeros(2))


def test_iapf_pulls_linearly_towards_the_sub_goal():
    me = own(pos=(0, 0), target=(20, 0.5), vel=(2, 0))
    out = pl.iapf(me, (), (OB5,), PlannerState(), P)
    np.testing.assert_allclose(out.f_att, out.state.sub_goal_xy - me.pos_xy)


# --- command ---------------------------------------------------------------------------------

def test_saturation_and_final_approach_limit():
    out = pl.oapf(own(target=(30, 0)), (), (), PlannerState(), P)
    assert np.hypot(*out.vel_cmd_xy) == pytest.approx(2.0, rel=1e-12)
    out = pl.oapf(own(pos=(29, 0), target=(30, 0), start=(0, 0)), (), (), PlannerState(), P)
    np.testing.assert_allclose(out.vel_cmd_xy, [1.0, 0.0], rtol=1e-12)  # v_lim = |t - p| / tau
    assert pl.velocity_limit(own(pos=(29.2, 0), target=(30, 0)), P) == pytest.approx(0.8)
    np.testing.assert_allclose(pl.saturate(v(0.3, 0.4), 1.0), [0.3, 0.4])
    np.testing.assert_allclose(pl.saturate(v(3, 4), 1.0), [0.6, 0.8])


@pytest.mark.parametrize("name", ["tapf", "iapf", "oapf"])
def test_hold_within_eps_goal(name):
    state = PlannerState(v(1, 1), 0)
    nbs = (Neighbour(1, v(12, 0), v(0, 0)),)
    out = load_planner(name)(own(pos=(9.6, 0.2), target=(10, 0)), nbs, (OB5,), state, P)
    assert np.array_equal(out.vel_cmd_xy, np.zeros(2))
    assert out.state == PlannerState() and not out.stalled
    assert len(out.risks) == 1


@pytest.mark.parametrize("name", ["straight", "tapf", "iapf", "oapf", "orca"])
def test_a_noisy_estimate_holds_nearer_its_target(name):
    """Where the agent's position is an estimate, it holds only once the estimate is within eps_goal
    less the estimate's error: 0.45 m from the target by the estimate is not yet near enough (the
    truth may be 0.6 m away), 0.3 m is; without noise 0.45 m holds, as the paper has it."""
    noisy = dataclasses.replace(P, margin_est_own_m=0.16)
    assert pl.hold_radius_m(P) == P.eps_goal_m and pl.hold_radius_m(noisy) == pytest.approx(0.34)
    assert pl.hold_radius_m(dataclasses.replace(P, margin_est_own_m=0.4)) == 0.5 * P.eps_goal_m
    plan = load_planner(name)
    at = own(pos=(9.55, 0.0), target=(10, 0), start=(0, 0))
    assert np.array_equal(plan(at, (), (), PlannerState(), P).vel_cmd_xy, np.zeros(2))
    assert plan(at, (), (), PlannerState(), noisy).vel_cmd_xy[0] > 0.0
    nearer = own(pos=(9.7, 0.0), target=(10, 0), start=(0, 0))
    assert np.array_equal(plan(nearer, (), (), PlannerState(), noisy).vel_cmd_xy, np.zeros(2))


def test_stall_when_resultant_vanishes():
    no_pull = dataclasses.replace(P, k_att=0.0)
    out = pl.tapf(own(), (), (), PlannerState(), no_pull)
    assert out.stalled and np.array_equal(out.vel_cmd_xy, np.zeros(2))


def test_outputs_risks_in_memory_order_and_neighbours_used():
    memory = (ob(5, 0.2, 1.0, key=7), ob(-5, 0, 1.0, key=3), ob(5, 3.5, 0.5, key=9))
    nbs = tuple(Neighbour(i, v(0, y), v(0, 0)) for i, y in ((4, 5.9), (5, 2.0), (6, -3.0), (7, 6.0), (8, 4.0)))
    me = own(target=(20, 0))
    out = pl.tapf(me, nbs + (Neighbour(0, v(0, 0), v(0, 0)),), memory, PlannerState(), P)
    expected = tuple(pl.collision_risk_eq11(me.pos_xy, me.target_xy, me.target_xy, o, P) for o in memory)
    assert out.risks == expected
    assert out.risks[0] == 1.0 and out.risks[1] == 0.0
    assert out.neighbours == (5, 6, 8)  # k_nn = 3 nearest within r; 7 is at r, 0 is itself
    f_int = pl.interaction_force(me.pos_xy, tuple(n for n in nbs if n.uav_id in (5, 6, 8)), P)
    np.testing.assert_allclose(out.f_int, f_int, rtol=1e-15)


@pytest.mark.parametrize("name", ["tapf", "iapf", "oapf"])
def test_deterministic_and_independent_of_neighbour_order(name):
    memory = (ob(5, 0.5, 1.0, key=0), ob(8, -2, 1.0, key=1))
    nbs = (Neighbour(3, v(-2, 3), v(1, 0)), Neighbour(1, v(2, -3), v(1, 0)),
           Neighbour(2, v(-3, 2), v(1, 0)), Neighbour(4, v(3, 2), v(1, 0)))
    me = own(target=(30, 1), vel=(1.5, 0.1))
    a = load_planner(name)(me, nbs, memory, PlannerState(), P)
    b = load_planner(name)(me, nbs[::-1], memory, PlannerState(), P)
    for field in ("vel_cmd_xy", "f_att", "f_rep", "f_int"):
        assert getattr(a, field).tobytes() == getattr(b, field).tobytes()
    assert a.risks == b.risks and a.neighbours == b.neighbours
    assert (a.state.sub_goal_owner, a.stalled) == (b.state.sub_goal_owner, b.stalled)


def test_planner_registry():
    assert {"straight", "tapf", "iapf", "oapf"} <= set(planner_names())


# --- closed loop: 1 UAV through the paper scenario, ideal obstacle knowledge ------------------

def fly(name: str, n: int = 1):
    """Pure 2-D kinematic run: p += v dt with v the command. Returns (path length per UAV [m],
    arrived, min obstacle clearance of the centre to R + r_uav [m], ticks)."""
    sc = scenario.load("paper", n=n)
    memory = tuple(ob(o.x_m, o.y_m, o.radius_m, key=i) for i, o in enumerate(sc.obstacles))
    planner = load_planner(name)
    pos = [v(*s) for s in sc.starts_xy]
    vel = [v(0, 0) for _ in range(n)]
    states = [PlannerState() for _ in range(n)]
    length = [0.0] * n
    clearance = math.inf
    ticks = int(3 * sc.nominal_time_s(P.v_max_mps) / P.dt_s)
    for tick in range(ticks):
        outs = []
        for i in range(n):
            me = Own(i, pos[i], vel[i], v(*sc.starts_xy[i]), v(*sc.targets_xy[i]))
            nbs = tuple(Neighbour(j, pos[j], vel[j]) for j in range(n) if j != i)
            outs.append(planner(me, nbs, memory, states[i], P))
        for i, out in enumerate(outs):
            states[i], vel[i] = out.state, out.vel_cmd_xy
            step = vel[i] * P.dt_s
            length[i] += math.hypot(*step)
            pos[i] = pos[i] + step
            for o in memory:
                clearance = min(clearance, math.hypot(*(pos[i] - o.centre_xy)) - o.radius_m - P.r_uav_m)
        if all(math.hypot(*(pos[i] - v(*sc.targets_xy[i]))) < P.eps_goal_m for i in range(n)):
            return length, True, clearance, tick + 1
    return length, False, clearance, ticks


@pytest.mark.parametrize("name", ["tapf", "iapf", "oapf"])
def test_closed_loop_single_uav_reaches_target_without_collision(name):
    length, arrived, clearance, _ = fly(name)
    assert arrived
    assert clearance > 0.0  # centre distance > R + r_uav throughout
    assert 45.0 < length[0] < 1.2 * 45.0


def test_closed_loop_path_lengths_keep_the_papers_order():
    lengths = {name: fly(name)[0][0] for name in ("tapf", "iapf", "oapf")}
    assert lengths["oapf"] < lengths["iapf"] < lengths["tapf"]


# --- ORCA with footprint polygons ------------------------------------------------------------

def test_orca_flies_a_corridor_between_box_polygons_that_circles_would_close():
    walls = []
    for key, y in enumerate((1.5, -1.5)):  # 8 m x 1 m walls either side of a 2 m corridor along x
        hull = convex_hull(box_polygon((8.0, y), (8.0, 1.0), 0.0))
        centre, radius = enclosing_circle(hull)
        walls.append(MemObstacle(key, centre, radius, hull.min(axis=0), hull.max(axis=0), 0, 500, hull))
    assert walls[0].radius_m + walls[1].radius_m > 3.0 + 2 * P.r_uav_m  # the circles overlap across it
    assert pl.footprint_polygon(walls[0]) == [(float(x), float(y)) for x, y in walls[0].hull_xy]

    def fly(memory: tuple[MemObstacle, ...]) -> tuple[tuple[float, float], float]:
        k, state, wp, clearance = Kin((0.0, 0.0), (0.0, 0.0), 0.0), PlannerState(), WorldParams(), math.inf
        for _ in range(200):
            out = pl.orca(own(k.pos_xy, (16.0, 0.0), k.vel_xy, start=(0.0, 0.0)), (), memory, state, P)
            state = out.state
            k = step_kinematics(k, (float(out.vel_cmd_xy[0]), float(out.vel_cmd_xy[1])), wp)
            clearance = min(clearance, *(polygon_distance(np.array(k.pos_xy), w.hull_xy)[0] for w in walls))
        return k.pos_xy, clearance

    end, clearance = fly(tuple(walls))
    assert math.dist(end, (16.0, 0.0)) < P.eps_goal_m  # through the corridor
    assert clearance >= P.r_uav_m - 0.02
    round_end, _ = fly(tuple(dataclasses.replace(w, hull_xy=None) for w in walls))
    assert round_end[0] < 4.0  # the 12-gons round the circles close it


# --- box footprints ---------------------------------------------------------------------------

def box_ob(x: float, y: float, sx: float, sy: float, key: int = 0) -> MemObstacle:
    hull = box_polygon((x, y), (sx, sy), 0.0)
    c, r = enclosing_circle(hull)
    return MemObstacle(key, c, r, hull.min(axis=0), hull.max(axis=0), 0, 500, hull)


def test_eq9_acts_from_a_box_face_not_from_its_circumcircle():
    # beside the outer face x = 8 of a 6 m box: 0.4 m from the face, inside the 4.24 m circle
    box = box_ob(5.0, 5.0, 6.0, 6.0)
    pos = v(8.4, 3.5)
    closest, rho = pl.closest_footprint_point(pos, box)
    np.testing.assert_allclose(closest, [8.0, 3.5])
    assert rho == pytest.approx(0.4)
    push = pl.repulsion_eq9(pos, box, P)
    assert push[0] > 0 and abs(push[1]) < 1e-9  # straight out of the face
    round_ = MemObstacle(0, box.centre_xy, box.radius_m, box.box_min_xy, box.box_max_xy, 2)
    assert pl.closest_footprint_point(pos, round_)[1] < 0  # the circle would put it inside


def test_a_sub_goal_the_memory_grew_over_is_dropped():
    wall = box_ob(5.0, 0.0, 2.0, 6.0, key=0)
    me = own(pos=(0.0, 0.0), target=(10.0, 0.0))
    held = PlannerState(v(5.0, -2.0), 0)  # made when only part of the wall was known
    assert pl.release_sub_goal(me, (wall,), held, P).sub_goal_xy is None
    clear = PlannerState(v(5.0, -4.0), 0)  # outside the footprint: kept
    assert pl.release_sub_goal(me, (wall,), clear, P) is clear
