"""The safety filter (agents/safety.py) and the ORCA planner, as pure functions, flown through the
world's kinematics (world/kinematics.py) with neighbour states one tick old, as agents hear them."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import safety
from agents.planners import PlannerState
from agents.plugins import load_planner
from agents.types import MemObstacle, Neighbour, Own
from swarm.core.config import PlannerParams, WorldParams
from swarm.core.errors import ConfigError
from swarm.core.messages import FILTER_BACKUP, FILTER_INFEASIBLE, FILTER_INTERVENED
from world.kinematics import Kin, step_kinematics

P = PlannerParams()
W = WorldParams()
D_UU = 2 * P.r_uav_m + P.cbf_margin_uav_m


def cylinder(x: float, y: float, r: float, key: int = 0) -> MemObstacle:
    return MemObstacle(key, np.array([x, y]), r, np.array([x - r, y - r]), np.array([x + r, y + r]), 2)


def fly(starts, targets, planner: str, use_filter: bool, memory=(), ticks: int = 200, vels=None):
    """Step UAVs with `planner` (and the filter) in lockstep, from rest or from `vels`; each hears
    the others' states of the previous tick moved one period ahead (agents.core.predict).
    Returns the (T, N, 2) path and the filter flags of every tick."""
    kins = [Kin(tuple(s), tuple(v), 0.0) for s, v in zip(starts, vels or [(0.0, 0.0)] * len(starts))]
    prev = list(kins)
    states = [PlannerState() for _ in starts]
    path, flags = [], []
    for _ in range(ticks):
        path.append([k.pos_xy for k in kins])
        cmds, tick_flags = [], []
        for i, k in enumerate(kins):
            own = Own(i, np.array(k.pos_xy), np.array(k.vel_xy), np.array(starts[i]), np.array(targets[i]))
            nbrs = tuple(Neighbour(j, np.array(m.pos_xy) + np.array(m.vel_xy) * P.dt_s, np.array(m.vel_xy))
                         for j, m in enumerate(prev) if j != i)
            out = load_planner(planner)(own, nbrs, tuple(memory), states[i], P)
            states[i] = out.state
            cmd = out.vel_cmd_xy
            if use_filter:
                res = safety.cbf_filter(own.pos_xy, own.vel_xy, cmd, nbrs, tuple(memory), P)
                cmd, f = np.array(res.vel_cmd_xy), res.flags
            else:
                f = 0
            cmds.append(cmd)
            tick_flags.append(f)
        prev = kins
        kins = [step_kinematics(k, (float(c[0]), float(c[1])), W) for k, c in zip(kins, cmds)]
        flags.append(tick_flags)
    path.append([k.pos_xy for k in kins])
    return np.array(path), np.array(flags)


def separation(path: np.ndarray) -> float:
    return float(np.hypot(*(path[:, 0] - path[:, 1]).T).min())


def test_a_head_on_pair_keeps_d_uu():
    starts, targets = [(0.0, 0.0), (12.0, 0.02)], [(12.0, 0.0), (0.0, 0.02)]
    unfiltered, _ = fly(starts, targets, "straight", False, ticks=60)
    assert separation(unfiltered) < 2 * P.r_uav_m  # straight lines collide without the filter
    path, flags = fly(starts, targets, "straight", True, ticks=60)
    assert separation(path) >= D_UU - 0.02
    assert (flags & FILTER_INTERVENED).any()


def test_a_uav_aimed_at_a_wall_stops_before_it():
    wall = cylinder(10.0, 0.0, 3.0)
    path, flags = fly([(0.0, 0.0)], [(20.0, 0.0)], "straight", True, memory=[wall], ticks=80)
    clearance = np.hypot(path[:, 0, 0] - 10.0, path[:, 0, 1]) - 3.0
    assert clearance.min() >= P.r_uav_m + P.cbf_margin_obs_m - 0.02
    assert np.hypot(*(path[-1, 0] - path[-2, 0])) < 1e-3  # at rest in front of it
    assert not (flags & FILTER_INFEASIBLE).any()  # braked in time, never cornered


def test_no_barrier_near_leaves_the_command_unchanged():
    v_nom = np.array([1.3, -0.7])
    far = (Neighbour(1, np.array([30.0, 0.0]), np.array([-2.0, 0.0])),)
    res = safety.cbf_filter(np.zeros(2), np.array([0.2, 0.0]), v_nom, far, (cylinder(0.0, 25.0, 1.0),), P)
    assert res.vel_cmd_xy == (1.3, -0.7) and res.flags == 0 and res.barriers == 0


def test_a_near_barrier_that_the_command_keeps_is_left_alone():
    wall = cylinder(0.0, 2.0, 1.0)  # 1 m to the side, the UAV flies along it
    res = safety.cbf_filter(np.zeros(2), np.array([2.0, 0.0]), np.array([2.0, 0.0]), (), (wall,), P)
    assert res.barriers == 1 and res.vel_cmd_xy == (2.0, 0.0) and res.flags == 0


def test_infeasible_brakes_at_the_acceleration_limit():
    # 2 m/s straight at a footprint already inside the margin: backing off cannot be reached,
    # so the least violating command brakes by a_max dt (to the inscribed polygon's edge)
    wall = cylinder(0.5, 0.0, 0.1)
    v_now = np.array([2.0, 0.0])
    res = safety.cbf_filter(np.zeros(2), v_now, np.array([2.0, 0.0]), (), (wall,), P)
    assert res.flags == FILTER_INFEASIBLE | FILTER_BACKUP | FILTER_INTERVENED
    assert res.vel_cmd_xy == pytest.approx((2.0 - P.a_max_mps2 * P.dt_s * safety._INSCRIBED, 0.0))


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-3, 3), min_size=6, max_size=6), st.floats(0.1, 2.0))
def test_a_changed_command_can_be_flown(xs, r):
    px, py, vx, vy, nx, ny = xs
    v_now = np.array([vx, vy]) * min(1.0, P.v_max_mps / max(1e-9, math.hypot(vx, vy)))
    nb = (Neighbour(1, np.array([px, py]), np.array([-vx, -vy])),)
    res = safety.cbf_filter(np.zeros(2), v_now, np.array([nx, ny]), nb, (cylinder(-px, py, r),), P)
    v = np.array(res.vel_cmd_xy)
    if res.flags:  # the filter's own command: within the speed and acceleration limits
        assert math.hypot(*v) <= P.v_max_mps + 1e-9
        assert math.hypot(*(v - v_now)) <= P.a_max_mps2 * P.dt_s + 1e-9
    assert res == safety.cbf_filter(np.zeros(2), v_now, np.array([nx, ny]), nb, (cylinder(-px, py, r),), P)


def test_the_neighbour_budget_takes_up_what_the_other_does_not():
    assert safety.neighbour_budget(1.0, 0.0) == 0.5  # j keeps away: half each
    assert safety.neighbour_budget(1.0, 0.8) == pytest.approx(0.2)  # j closes at 0.8: i leaves 0.2


def test_a_lagging_neighbour_sheds_less_of_its_closing_speed():
    """A point sheds a_max for the m + 1 periods since its report; a vehicle whose flown velocity
    trails its set-point by lag_s only for the time after that lag, and never less than nothing."""
    kinematic = dataclasses.replace(P, lag_s=0.0)
    assert safety.neighbour_shed_mps(1, kinematic) == 2 * P.a_max_mps2 * P.dt_s
    lagging = dataclasses.replace(P, lag_s=0.1)
    assert safety.neighbour_shed_mps(1, lagging) == pytest.approx(P.a_max_mps2 * (2 * P.dt_s - 0.1))
    assert safety.neighbour_shed_mps(0, lagging) == pytest.approx(0.0)
    assert safety.neighbour_shed_mps(0, dataclasses.replace(P, lag_s=0.2)) == 0.0


def test_filter_parameters_take_set_and_are_checked():
    from swarm.core.config import apply_overrides

    assert apply_overrides(P, ["cbf_margin_uav_m=0.2", "cbf_gain=0.3"]).cbf_gain == 0.3
    with pytest.raises(ConfigError, match="cbf_gain"):
        PlannerParams(cbf_gain=1.5)
    with pytest.raises(ConfigError, match="safety"):
        from agents.core import AgentCore

        AgentCore(0, "oapf", P, safety="on")


def test_orca_crossing_pair_passes_without_contact_and_arrives():
    starts, targets = [(0.0, 0.0), (6.0, -6.0)], [(12.0, 0.0), (6.0, 6.0)]
    straight, _ = fly(starts, targets, "straight", False, ticks=100)
    assert separation(straight) < 2 * P.r_uav_m  # the straight lines meet at (6, 0) at once
    path, _ = fly(starts, targets, "orca", False, ticks=100)
    assert separation(path) >= 2 * P.r_uav_m - 0.02
    for i in range(2):
        assert math.dist(path[-1, i], targets[i]) < P.eps_goal_m


def test_orca_goes_round_a_remembered_obstacle():
    wall = cylinder(6.0, 0.1, 1.5)
    path, _ = fly([(0.0, 0.0)], [(12.0, 0.0)], "orca", False, memory=[wall], ticks=120)
    clearance = np.hypot(path[:, 0, 0] - 6.0, path[:, 0, 1] - 0.1) - 1.5
    assert clearance.min() >= P.r_uav_m - 0.02
    assert math.dist(path[-1, 0], (12.0, 0.0)) < P.eps_goal_m


# --- through the system: evaluator, record, summary, and a real swarm ----------------------

COLLIDING_LAYOUT = ("random-4", 1)  # found with swarm bench mc: O-APF alone has a UAV-UAV collision


def test_the_filter_flags_reach_the_record_and_the_summary():
    from swarm.analysis import metrics
    from swarm.core.record import TickRow, UavRow

    rows = [TickRow(k, k * 0.1, (UavRow(0, (0.0, 0.0), (0.0, 0.0), 0.0, (0.0, 0.0), "flying", f),
                                 UavRow(1, (5.0, 0.0), (0.0, 0.0), 0.0, (0.0, 0.0), "flying", 0)), ())
            for k, f in enumerate((0, 1, 3, 1))]
    assert metrics.filter_counts(rows, FILTER_INTERVENED) == {"total": 3, "per_uav": {"0": 3, "1": 0}}
    assert metrics.filter_counts(rows, FILTER_INFEASIBLE)["total"] == 1
    assert TickRow.from_json(rows[2].to_json()) == rows[2]
    old = rows[2].to_json().replace(',"filter":3', "").replace(',"filter":0', "")
    assert TickRow.from_json(old).uav[0].filter == 0  # records written before the filter read as 0


def test_on_a_layout_where_oapf_collides_the_filter_keeps_every_uav_apart():
    from swarm.core import scenario
    from swarm.runtime.evaluator import EvalOptions, evaluate

    sc = scenario.load(COLLIDING_LAYOUT[0], 5, COLLIDING_LAYOUT[1])
    off = evaluate(sc, EvalOptions(planner="oapf", safety="off")).summary
    assert off["collisions"]["uav"] >= 1
    on = evaluate(sc, EvalOptions(planner="oapf", safety="cbf")).summary
    assert on["success"] and on["collisions"] == {"obstacle": 0, "uav": 0}
    assert on["min_separation_m"] >= 2 * P.r_uav_m
    assert on["filter_interventions"]["total"] > 0


@pytest.mark.slow
def test_swarm_up_flies_with_the_filter_by_default_on_a_layout_where_oapf_collides(procs, endpoint, tmp_path):
    import json

    run_dir = tmp_path / "run"
    layout, seed = COLLIDING_LAYOUT
    res = procs.run("up", "--n", "5", "--until-done", "--scenario", layout, "--seed", str(seed),
                    "--run-dir", str(run_dir), "--listen", endpoint, timeout=400)
    assert res.returncode == 0, res.stdout[-3000:]
    s = json.loads((run_dir / "summary.json").read_text())
    assert s["safety"] == "cbf" and s["planner"] == "oapf"
    assert s["success"] is True and s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["filter_interventions"]["total"] > 0
    assert set(s["filter_interventions"]["per_uav"]) == {"0", "1", "2", "3", "4"}


def test_the_agent_filters_its_plan_and_reports_it_in_command_flags_and_debug():
    from agents.core import AgentCore
    from swarm.core import codec
    from swarm.core.messages import Debug, Header, NeighbourState, UavState

    hdr = Header("r", "world", 1, 5, 0.5)
    core = AgentCore(0, "straight", P, safety="cbf")
    state = UavState(hdr, 0, (0.0, 0.0, 3.0), (2.0, 0.0, 0.0), 0.0, (-10.0, 0.0), (10.0, 0.0))
    oncoming = {1: NeighbourState(Header("r", "uav-1", 5, 4, 0.4), 1, (1.2, 0.0, 3.0), (-2.0, 0.0, 0.0))}
    res = core.plan(state, oncoming)
    assert res.plan.vel_cmd_xy[0] == pytest.approx(2.0)  # the planner flies on
    assert res.filter_flags & FILTER_INTERVENED and res.vel_cmd_xy[0] < 2.0 - P.a_max_mps2 * P.dt_s * 0.9
    d = codec.decode(codec.encode(core.debug(hdr, res)), Debug)
    assert d.safety == "cbf" and d.vel_plan_xy == pytest.approx((2.0, 0.0)) and d.vel_cmd_xy == res.vel_cmd_xy
    assert d.filter_interventions == 1 and d.filter_infeasible == int(bool(res.filter_flags & FILTER_INFEASIBLE))
    off = AgentCore(0, "straight", P).plan(state, oncoming)
    assert off.vel_cmd_xy == pytest.approx((2.0, 0.0)) and off.filter_flags == 0


def test_a_converging_pair_shares_the_braking_and_passes():
    # random-6 seed 76, 0.5 s before the collision: closing at 1.8 m/s, each UAV reading the
    # other's one-tick-old speed. Leaving the pair only what that stale speed leaves (counting
    # the other's braking twice) made both infeasible from here on; they braked to a stop
    # inside each other's margin and stayed. Now at most a tick is infeasible (the stale
    # speed makes the predicted distance shrink faster than the true one), and both pass.
    starts, vels = [(18.543, -2.852), (17.699, -4.234)], [(0.984, -1.741), (1.987, -0.231)]
    targets = [(28.4, -20.3), (37.6, -6.5)]
    path, flags = fly(starts, targets, "straight", True, ticks=200, vels=vels)
    assert (flags & FILTER_INFEASIBLE).astype(bool).sum() <= 2
    assert (flags & FILTER_INTERVENED).any()
    assert separation(path) >= D_UU - 0.02
    for i in range(2):
        assert math.dist(path[-1, i], targets[i]) < P.eps_goal_m


def test_a_pair_at_rest_inside_each_others_margin_backs_out_and_passes():
    # the deadlock seen in random-6 seed 76: two UAVs stopped 0.57 m apart (inside D_uu plus the
    # prediction allowance), each planner pulling it through the other. Backing off at gain h / dt
    # would need more than a_max dt from rest; capped at cbf_backoff_max_mps, each backs off at
    # what it can reach, and a plain brake would hold them there for good. They back apart, then pass.
    starts, targets = [(0.0, 0.0), (0.55, 0.14)], [(8.0, 1.5), (-7.45, -1.36)]
    path, flags = fly(starts, targets, "straight", True, ticks=200)
    assert (flags[0] & FILTER_INTERVENED).all()  # both are turned back at the start
    assert separation(path) >= math.dist(*starts) - 0.01  # never closer than they started
    for i in range(2):
        assert math.dist(path[-1, i], targets[i]) < P.eps_goal_m


# --- realtime: late neighbour states, late commands (docs/safety.md) ----------------------------


def test_a_neighbour_is_known_to_e_m_which_is_lockstep_s_a_max_dt2_for_one_period():
    e = [safety.neighbour_uncertainty_m(m, 1.0, P) for m in range(6)]
    assert e[0] == 0.0 and e[1] == P.a_max_mps2 * P.dt_s**2
    assert e[4] == pytest.approx(10 * P.a_max_mps2 * P.dt_s**2)
    assert safety.neighbour_uncertainty_m(40, 1.0, P) == pytest.approx((P.v_max_mps + 1.0) * 40 * P.dt_s)
    nb = Neighbour(1, np.array([2.0, 0.0]), np.array([-1.0, 0.0]))  # age 1: the lockstep barrier
    old = Neighbour(1, np.array([2.0, 0.0]), np.array([-1.0, 0.0]), age_ticks=5)
    here = np.zeros(2)
    assert safety.neighbour_barrier(here, old, P).allowed_mps < safety.neighbour_barrier(here, nb, P).allowed_mps
    assert safety.approach_limit(1.0, P.a_max_mps2, P, hold_ticks=3) < safety.approach_limit(1.0, P.a_max_mps2, P)


def test_the_agent_flies_its_pending_commands_as_the_world_does():
    from agents.core import ahead

    pending = ((2.0, 0.0), (2.0, 1.0), (-1.0, 0.5), (0.0, 0.0))
    own = Own(0, np.array([1.0, 2.0]), np.array([0.5, -0.3]), np.zeros(2), np.zeros(2))
    kin = Kin((1.0, 2.0), (0.5, -0.3), 0.0)
    for u in pending:
        kin = step_kinematics(kin, u, W)
    got = ahead(own, pending, P)
    assert tuple(got.pos_xy) == pytest.approx(kin.pos_xy, abs=1e-12)
    assert tuple(got.vel_xy) == pytest.approx(kin.vel_xy, abs=1e-12)


def _fly_late(lag: int, age: int, aware: bool, n: int = 4, ticks: int = 120) -> float:
    """n UAVs on a circle swapping to the antipodes (straight planner, filter on); the world flies
    each command `lag` periods after its state, each agent hears the others' states `age`
    periods old. `aware`: the states carry their real tick and the agent plans for its lag
    (agents.core.Lead), else it takes them for one period old and its command for flown at once.
    Returns the least separation [m]."""
    from agents.core import AgentCore, Lead
    from swarm.core.messages import Header, NeighbourState, UavState

    starts = [(6.0 * math.cos(2 * math.pi * i / n), 6.0 * math.sin(2 * math.pi * i / n)) for i in range(n)]
    cores = [AgentCore(i, "straight", P, "cbf") for i in range(n)]
    kins = [Kin(s, (0.0, 0.0), 0.0) for s in starts]
    hist, cmds, worst = [], [{} for _ in range(n)], math.inf
    for k in range(ticks):
        hist.append(kins)
        for i in range(n):
            state = UavState(Header("r", "world", k, k, k * P.dt_s), i, (*kins[i].pos_xy, 3.0), (*kins[i].vel_xy, 0.0),
                             0.0, starts[i], (-starts[i][0], -starts[i][1]))
            heard = {j: NeighbourState(Header("r", f"uav-{j}", 0, k - age if aware else k - 1, 0.0), j,
                                       (*hist[k - age][j].pos_xy, 3.0), (*hist[k - age][j].vel_xy, 0.0))
                     for j in range(n) if j != i and k >= age}
            lead = Lead(tuple(cmds[i][t] for t in range(k - lag, k) if t in cmds[i]), 3) if aware else None
            cmds[i][k] = cores[i].plan(state, heard, lead).vel_cmd_xy
        kins = [step_kinematics(kins[i], cmds[i].get(k - lag, (0.0, 0.0)), W) for i in range(n)]
        worst = min(worst, min(math.dist(a.pos_xy, b.pos_xy) for a in kins for b in kins if a is not b))
    return worst


def _clearance_flown(cmd, hold: int, start_gap_m: float) -> float:
    """A UAV at rest `start_gap_m` from a cylinder's surface, flying `cmd` straight at it for
    `hold` periods (the world flies a command until a newer one or its horizon), then braked by
    the world (a zero command) to rest: its least distance to the surface [m]."""
    kin, least = Kin((0.0, 0.0), (0.0, 0.0), 0.0), start_gap_m
    for k in range(hold + 40):
        kin = step_kinematics(kin, cmd if k < hold else (0.0, 0.0), W)
        least = min(least, start_gap_m - kin.pos_xy[0])
    return least


@pytest.mark.parametrize("hold", [1, 5, 8])
def test_a_command_that_may_be_flown_for_several_periods_is_safe_for_all_of_them(hold):
    """At rest 1.3 m in front of an obstacle, the planner asks for v_max at it. In the first
    period the UAV reaches only a_max dt, which the barrier allows; but a command the world may
    fly `hold` periods (a realtime agent whose next command is late) keeps ramping towards v_max,
    so the filter must judge the command itself, not only its first period."""
    gap = 1.3
    wall = cylinder(gap + 3.0, 0.0, 3.0)
    v_nom = np.array([P.v_max_mps, 0.0])
    res = safety.cbf_filter(np.zeros(2), np.zeros(2), v_nom, (), (wall,), P, hold_ticks=hold)
    keep = P.r_uav_m + P.cbf_margin_obs_m - P.cbf_brake_share * P.a_max_mps2 * P.dt_s ** 2 / 8
    assert _clearance_flown(res.vel_cmd_xy, hold, gap) >= keep
    if hold == 1:
        assert res.vel_cmd_xy == (P.v_max_mps, 0.0)  # lockstep: flown one period, then replanned
    else:
        assert _clearance_flown(tuple(v_nom), hold, gap) < keep  # the planner's command held would not be
        assert res.flags & FILTER_INTERVENED


@pytest.mark.parametrize(("lag", "age"), [(2, 3), (4, 5), (4, 8)])
def test_late_states_and_late_commands_keep_uavs_apart_only_when_planned_for(lag, age):
    assert _fly_late(lag, age, aware=True) > 2 * P.r_uav_m
    if age <= 5:
        assert _fly_late(lag, age, aware=False) < 2 * P.r_uav_m  # the filter as if lockstep: contact


def test_a_lead_over_the_lag_model_tightens_each_barrier_by_its_closing_part():
    # a quadrotor flying faster towards a footprint than the lag model has it (the set-point of
    # lag_s ago) must leave room for that lead; a lead along the footprint or away from it, or
    # none (a kinematic point), leaves the barrier as it is
    # beyond the lead the tracking margin covers over the braking plan's horizon
    p = dataclasses.replace(P, margin_track_m=0.05, lag_s=0.1)
    covered = safety.covered_lead_mps(p)
    assert covered == pytest.approx(0.05 / (p.v_max_mps / (p.cbf_brake_share * p.a_max_mps2) + p.dt_s))
    wall = cylinder(0.0, 1.6, 1.0)  # the UAV 0.6 m from its face, closing along +y
    plain = safety.barriers(np.zeros(2), (), (wall,), p)
    assert len(plain) == 1 and plain[0].normal_xy == pytest.approx((0.0, -1.0))
    towards = safety.barriers(np.zeros(2), (), (wall,), p, lead_xy=np.array([0.3, 0.4]))
    assert towards[0].allowed_mps == pytest.approx(plain[0].allowed_mps - (0.4 - covered))
    for lead in (np.array([0.5, 0.0]), np.array([0.0, -0.4]), np.array([0.0, covered])):
        assert safety.barriers(np.zeros(2), (), (wall,), p, lead_xy=lead) == plain
    v_set, v_prev = np.array([0.0, 1.6]), np.array([0.0, 1.2])
    assert safety.lag_model_velocity(v_set, None, p) is v_set
    assert safety.lag_model_velocity(v_set, v_prev, p) == pytest.approx(v_prev)  # lag_s = dt: the last one


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 15), st.floats(-2.0, 2.0), st.floats(-2.0, 2.0), st.integers(0, 2**32 - 1))
def test_a_silent_neighbour_stops_within_the_spread_of_where_it_braked(horizon, vx, vy, seed):
    # whatever it was commanded for the horizon of its last command (+ 1 period), the world then
    # brakes it: from there on, until at rest, it stays within spread_m of braked_neighbour's centre
    from agents.core import braked_neighbour
    from swarm.core.messages import Header, NeighbourState

    v = np.array([vx, vy]) * min(1.0, P.v_max_mps / max(1e-9, math.hypot(vx, vy)))
    m = NeighbourState(Header("r", "uav-1", 0, 10, 1.0), 1, (3.0, -2.0, 3.0), (float(v[0]), float(v[1]), 0.0),
                       horizon_ticks=horizon)
    assert braked_neighbour(m, horizon + 1, P) is None  # the world may still fly its command
    ghost = braked_neighbour(m, horizon + 2, P)
    assert ghost is not None and not ghost.vel_xy.any() and ghost.spread_m > 0
    rng = np.random.default_rng(seed)
    kin = Kin((3.0, -2.0), (float(v[0]), float(v[1])), 0.0)
    for _ in range(horizon + 1):  # any commands, within v_max
        c = rng.uniform(-1.0, 1.0, 2) * P.v_max_mps
        kin = step_kinematics(kin, (float(c[0]), float(c[1])), W)
    for _ in range(30):  # braked
        assert math.dist(kin.pos_xy, ghost.pos_xy) <= ghost.spread_m + 1e-9
        kin = step_kinematics(kin, (0.0, 0.0), W)
    assert kin.vel_xy == (0.0, 0.0)


def _fly_past_a_silent_neighbour(horizon: int) -> float:
    """UAV 0 flies (straight planner, filter on, realtime) from the origin to (10, 0); UAV 1
    hovers at (2.5, 0) and falls silent after tick 4. Its state states `horizon` (0: none, and
    it is dropped at 2 s old, as agents.uav does). Returns the least distance between them [m]."""
    from agents.core import MAX_NEIGHBOUR_AGE_S, AgentCore, Lead
    from swarm.core.messages import Header, NeighbourState, UavState

    core = AgentCore(0, "straight", P, safety="cbf")
    kin, last_heard, ahead_xy, least = Kin((0.0, 0.0), (0.0, 0.0), 0.0), 4, (2.5, 0.0), math.inf
    for tick in range(1, 60):
        hdr = Header("r", "world", 1, tick, tick * P.dt_s)
        state = UavState(hdr, 0, (*kin.pos_xy, 3.0), (*kin.vel_xy, 0.0), kin.yaw_rad, (0.0, 0.0), (10.0, 0.0),
                         realtime=True, cmd_tick=tick - 1)
        stamp = min(tick - 1, last_heard)
        heard = {1: NeighbourState(Header("r", "uav-1", 1, stamp, stamp * P.dt_s), 1, (*ahead_xy, 3.0),
                                   (0.0, 0.0, 0.0), horizon_ticks=horizon)}
        if not horizon and (tick - stamp) * P.dt_s > MAX_NEIGHBOUR_AGE_S:
            heard = {}
        kin = step_kinematics(kin, core.step(state, None, heard, Lead((), 1)).vel_cmd_xy, W)
        least = min(least, math.dist(kin.pos_xy, ahead_xy))
    return least


def test_an_agent_keeps_off_a_neighbour_that_went_silent_beside_it():
    # realtime: the silent UAV's last state ages past its command's horizon; UAV 0 takes it for
    # braked where it fell silent and goes round it. A state without a horizon is forgotten at
    # 2 s old, and UAV 0 flies through the hovering UAV
    assert _fly_past_a_silent_neighbour(horizon=3) >= D_UU - 0.02
    assert _fly_past_a_silent_neighbour(horizon=0) < 2 * P.r_uav_m
