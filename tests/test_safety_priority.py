"""The safety filter's priority rule (obstacle barriers hard, neighbour barriers relaxed first),
its box barrier and its jam rule: pure functions, flown through the world's kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from agents import safety
from agents.core import AgentCore, jam_bias
from agents.geometry import box_polygon, polygon_distance
from agents.types import MemObstacle, Neighbour, Own
from swarm.core import scenario
from swarm.core.config import PlannerParams, WorldParams
from swarm.core.messages import FILTER_BACKUP, FILTER_INFEASIBLE
from swarm.runtime.evaluator import EvalOptions, evaluate
from world.kinematics import Kin, step_kinematics

P = PlannerParams()
W = WorldParams()
R_KEEP_M = P.r_uav_m + P.cbf_margin_obs_m  # what the filter keeps from a footprint [m]
# the braking curve lets the last step before h = 0 cross it by up to a_b dt^2 / 8 (docs/safety.md)
OVERSHOOT_M = P.cbf_brake_share * P.a_max_mps2 * P.dt_s**2 / 8.0


def box(x: float, y: float, sx: float, sy: float, yaw: float = 0.0, key: int = 0) -> MemObstacle:
    hull = box_polygon((x, y), (sx, sy), yaw)
    return MemObstacle(key, np.array([x, y]), math.hypot(sx, sy) / 2.0, hull.min(axis=0), hull.max(axis=0), 2,
                       0, hull)


def kept(v: np.ndarray, bs: list[safety.Barrier]) -> bool:
    return all(-(b.normal_xy[0] * v[0] + b.normal_xy[1] * v[1]) <= b.allowed_mps + 1e-7 for b in bs)


def flyable(v: np.ndarray, v_now: np.ndarray) -> bool:
    return (math.hypot(*v) <= P.v_max_mps + 1e-9
            and math.hypot(*(v - v_now)) <= P.a_max_mps2 * P.dt_s + 1e-9)


def test_the_box_barrier_is_the_distance_to_the_polygon_not_to_its_circle():
    wall = box(0.0, 3.0, 6.0, 2.0)  # face at y = 2; the circumcircle reaches y = 3 - 3.16
    b = safety.obstacle_barrier(np.zeros(2), wall, P)
    assert b.hard and b.normal_xy == (0.0, -1.0)
    h = 2.0 - R_KEEP_M
    assert b.allowed_mps == safety.approach_limit(h, P.a_max_mps2, P)
    corner = safety.obstacle_barrier(np.array([4.0, 1.0]), wall, P)  # nearest the corner (3, 2)
    assert corner.normal_xy == pytest.approx((math.sqrt(0.5), -math.sqrt(0.5)))


@settings(max_examples=300, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(0.55, 1.5), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0),
       st.lists(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2), st.floats(-2, 2), st.floats(-2, 2)),
                min_size=1, max_size=5),
       st.floats(0.0, math.pi))
def test_an_infeasible_tick_keeps_every_obstacle_barrier(px, wall_gap, vx, vy, crowd, yaw):
    """Whenever the obstacle barriers alone can be kept, the command keeps every one of them,
    however the neighbours press; only where they cannot is the backup sent (and flagged)."""
    pos = np.array([px, 0.0])
    v_now = np.array([vx, vy]) * min(1.0, P.v_max_mps / max(1e-9, math.hypot(vx, vy)))
    memory = (box(px, wall_gap + 1.0, 8.0, 2.0, 0.0, 0), box(px + 2.5, -wall_gap - 1.5, 2.0, 2.0, yaw, 1))
    nbrs = tuple(Neighbour(j + 1, pos + np.array([dx, dy]), np.array([ux, uy]))
                 for j, (dx, dy, ux, uy) in enumerate(crowd) if math.hypot(dx, dy) > 1e-3)
    res = safety.cbf_filter(pos, v_now, np.array([0.0, 2.0]), nbrs, memory, P)
    v = np.array(res.vel_cmd_xy)
    if res.flags == 0:  # passed through: the world flies it clipped
        v = safety.reachable_velocity(v_now, v, P)
    bs = safety.barriers(pos, nbrs, memory, P)
    hard = [b for b in bs if b.hard]
    assert flyable(v, v_now)
    obstacles_alone = safety.solve_qp(v, v_now, hard, P) is not None
    if res.flags & FILTER_BACKUP:
        assert not obstacles_alone or safety.prioritised_qp(np.array([0.0, 2.0]), v_now, bs, P) is None
    else:
        assert kept(v, hard)
    if res.flags & FILTER_INFEASIBLE and not res.flags & FILTER_BACKUP:
        assert not kept(v, bs) or safety.solve_qp(np.array([0.0, 2.0]), v_now, bs, P) is None


def test_a_crowd_pressing_a_uav_towards_a_wall_never_pushes_it_in():
    """Four neighbours that do not avoid (no filter, full speed) drive at a UAV standing 0.8 m
    from a wall and keep coming. The neighbour barriers cannot all be kept, so they are
    relaxed; the wall's never is: the UAV's centre stays r_uav + margin off the face."""
    wall = box(0.0, 2.0, 20.0, 2.0)  # face at y = 1
    uav = Kin((0.0, 0.2), (0.0, 0.0), 0.0)
    crowd = [Kin((x, -3.0), (0.0, 2.0), 0.0) for x in (-1.2, -0.4, 0.4, 1.2)]
    prev = list(crowd)
    infeasible, clearance = 0, []
    for _ in range(60):
        nbrs = tuple(Neighbour(j + 1, np.array(k.pos_xy) + np.array(k.vel_xy) * P.dt_s, np.array(k.vel_xy))
                     for j, k in enumerate(prev))
        res = safety.cbf_filter(np.array(uav.pos_xy), np.array(uav.vel_xy), np.array([0.0, 0.0]), nbrs, (wall,), P)
        infeasible += bool(res.flags & FILTER_INFEASIBLE)
        assert not res.flags & FILTER_BACKUP
        prev = crowd
        uav = step_kinematics(uav, res.vel_cmd_xy, W)
        crowd = [step_kinematics(k, (0.0, 2.0), W) for k in crowd]
        clearance.append(polygon_distance(np.array(uav.pos_xy), wall.hull_xy)[0])
    assert infeasible > 0  # the crowd really cornered it
    assert min(clearance) >= R_KEEP_M - OVERSHOOT_M - 1e-9
    assert min(clearance) >= P.r_uav_m  # never inside the wall


@settings(max_examples=300, deadline=None)
@given(st.floats(0.45, 3.0), st.floats(0.0, 2.0), st.floats(-1.0, 1.0), st.floats(-2.0, 2.0),
       st.floats(-2.0, 2.0), st.floats(0.0, math.pi / 2))
def test_a_kept_obstacle_barrier_stays_keepable_next_tick(gap, closing, slide, nx, ny, yaw):
    """Recursive feasibility against one footprint: from a state whose closing speed is within
    the barrier's limit, the filtered command flown for one period leaves a state from which the
    obstacle barrier can still be kept, whatever the planner asks (docs/safety.md, the proof)."""
    wall = box(0.0, gap + R_KEEP_M + 1.0, 6.0, 2.0, yaw)
    d0, _ = polygon_distance(np.zeros(2), wall.hull_xy)
    assume(d0 > R_KEEP_M)  # a turned box can reach past its gap
    limit = safety.approach_limit(d0 - R_KEEP_M, P.a_max_mps2, P)
    b0 = safety.obstacle_barrier(np.zeros(2), wall, P)
    n = np.array(b0.normal_xy)
    v_now = -n * min(closing, limit) + np.array([-n[1], n[0]]) * slide
    v_now *= min(1.0, P.v_max_mps / max(1e-9, math.hypot(*v_now)))
    if -(n @ v_now) > limit:
        return  # the speed cap turned it: not a state the barrier admits
    kin = Kin((0.0, 0.0), (float(v_now[0]), float(v_now[1])), 0.0)
    for _ in range(3):
        res = safety.cbf_filter(np.array(kin.pos_xy), np.array(kin.vel_xy), np.array([nx, ny]), (), (wall,), P)
        assert not res.flags & FILTER_INFEASIBLE
        kin = step_kinematics(kin, res.vel_cmd_xy, W)
        assert polygon_distance(np.array(kin.pos_xy), wall.hull_xy)[0] >= R_KEEP_M - OVERSHOOT_M - 1e-9


def test_the_jam_bias_turns_right_and_only_when_jammed():
    v = np.array([2.0, 0.0])
    assert jam_bias(v, False, P) is v
    turned = jam_bias(v, True, P)
    assert turned[1] < 0.0 and math.hypot(*turned) == math.hypot(*v)  # clockwise, same speed
    assert math.degrees(math.atan2(-turned[1], turned[0])) == pytest.approx(P.jam_turn_deg)


def test_a_core_biases_only_after_jam_ticks_without_progress():
    core = AgentCore(0, "oapf", P, safety="cbf")
    stuck = Own(0, np.array([0.0, 0.0]), np.zeros(2), np.zeros(2), np.array([10.0, 0.0]))
    jammed = [core._jammed(stuck) for _ in range(P.jam_ticks + P.jam_hold_ticks + 2)]
    # the first step sets the nearest distance; jam_ticks more without progress start the bias
    assert not any(jammed[:P.jam_ticks])
    assert all(jammed[P.jam_ticks:P.jam_ticks + P.jam_hold_ticks])
    flying = AgentCore(1, "oapf", P, safety="cbf")
    assert not any(flying._jammed(Own(1, np.array([0.2 * k, 0.0]), np.array([2.0, 0.0]), np.zeros(2),
                                      np.array([30.0, 0.0]))) for k in range(100))


def symmetric_swap_toml(n: int, radius_m: float) -> str:
    starts = [(radius_m * math.cos(2 * math.pi * i / n), radius_m * math.sin(2 * math.pi * i / n)) for i in range(n)]
    pts = lambda ps: "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in ps) + "]"  # noqa: E731
    return f'altitude = 3.0\nstarts = {pts(starts)}\ntargets = {pts([(-x, -y) for x, y in starts])}\n'


def test_symmetric_head_on_pair_and_quadruple_resolve_without_contact():
    """Exactly symmetric swaps, through the whole loop (renders, perception, O-APF, the
    filter): without the jam rule the pair and the quadruple rock to and fro in the middle
    until the time limit (measured); with it every UAV arrives and none touches another."""
    for n in (2, 4):
        sc = scenario.parse(symmetric_swap_toml(n, 8.0), f"{n}-swap")
        s = evaluate(sc, EvalOptions(planner="oapf", safety="cbf")).summary
        assert s["success"] and s["collisions"] == {"obstacle": 0, "uav": 0}, (n, s["arrived"])
        assert s["min_separation_m"] >= 2 * P.r_uav_m + P.cbf_margin_uav_m - 0.02
        stuck = evaluate(sc, EvalOptions(planner="oapf", safety="cbf",
                                         planner_params=P.__class__(m_safe_m=0.3, jam_ticks=10**6))).summary
        assert not stuck["success"]  # the rule is what resolves it
