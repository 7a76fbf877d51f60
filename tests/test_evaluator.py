"""The in-process evaluator: the world server's lockstep semantics, and (slow) the same record as a
real distributed `swarm up` run."""

from __future__ import annotations

import math

import pytest

from agents import core
from swarm.core import scenario
from swarm.core.config import WorldParams, planner_params, split_sets
from swarm.core.flight import DEFAULT_DYNAMICS, flight
from swarm.core.record import read_ticks
from swarm.runtime.evaluator import EvalOptions, evaluate, max_ticks_for, options, simulate
from world.kinematics import Kin, step_kinematics


def test_rows_hold_the_snapshot_the_command_and_a_final_row():
    sc = scenario.load("open", 3)
    rows = simulate(sc, EvalOptions(planner="straight", max_ticks=5))
    assert [r.tick for r in rows] == [0, 1, 2, 3, 4, 5]
    assert [r.t_sim for r in rows] == [k * 0.1 for k in range(6)]
    assert rows[0].uav[1].pos == sc.starts_xy[1]
    assert all(u.cmd is not None for r in rows[:-1] for u in r.uav)
    assert all(u.cmd is None for u in rows[-1].uav)  # the final state, no command
    # row k + 1's pose is row k's pose moved by row k's command through the world's kinematics
    wp = WorldParams()
    for a, b in zip(rows, rows[1:]):
        for ua, ub in zip(a.uav, b.uav):
            kin = step_kinematics(Kin(ua.pos, ua.vel, ua.yaw), ua.cmd, wp)
            assert (kin.pos_xy, kin.vel_xy, kin.yaw_rad) == (ub.pos, ub.vel, ub.yaw)


def test_agents_hear_every_other_uav_of_the_previous_tick(monkeypatch):
    heard: dict[tuple[int, int], list[tuple[int, int]]] = {}
    step = core.AgentCore.step

    def spy(self, state, cam, received):
        assert cam is not None and cam.header.tick == state.header.tick
        heard[(state.header.tick, self.uav_id)] = sorted((j, m.header.tick) for j, m in received.items())
        return step(self, state, cam, received)

    monkeypatch.setattr(core.AgentCore, "step", spy)
    simulate(scenario.load("open", 3), EvalOptions(planner="straight", max_ticks=3))
    assert heard[(0, 0)] == [] and heard[(0, 2)] == []
    assert heard[(1, 0)] == [(1, 0), (2, 0)]
    assert heard[(2, 1)] == [(0, 1), (2, 1)]


def test_straight_flight_into_an_obstacle_is_a_recorded_collision():
    sc = scenario.load("paper", 1)  # the leader's straight line passes obstacle 0 at y = 1.2, R = 1.5
    ev = evaluate(sc, EvalOptions(planner="straight"))
    hits = [(r.tick, e.detail) for r in ev.rows for e in r.events if e.kind == "collision"]
    assert hits and hits[0][1] == "obstacle 0"
    x_at_hit = ev.rows[hits[0][0] + 1].uav[0].pos[0]
    x_touch = 14.0 - math.sqrt(1.8**2 - 1.2**2)  # centre within r_uav = 0.3 m of the surface
    assert x_touch <= x_at_hit < x_touch + 2.0 * 0.1  # in the step that crossed it (2 m/s)
    assert ev.summary["collisions"]["obstacle"] >= 1 and ev.summary["success"] is False


def test_until_done_ends_when_every_uav_has_arrived_and_holds_it():
    sc = scenario.load("open", 1)
    ev = evaluate(sc, EvalOptions(planner="straight"))
    rows = ev.rows
    arrivals = [r.tick for r in rows for e in r.events if e.kind == "arrival"]
    assert arrivals == [len(rows) - 2]  # arrived in the last step; the final row follows
    assert rows[-1].uav[0].mode == "arrived" and rows[-2].uav[0].mode == "flying"
    assert math.dist(rows[-1].uav[0].pos, sc.targets_xy[0]) <= 0.5
    assert ev.summary["success"] is True and ev.summary["ticks"] == len(rows)
    assert len(rows) - 1 < max_ticks_for(sc, WorldParams())


def test_the_tick_limit_ends_a_run_that_never_arrives():
    sc = scenario.load("open", 1)
    rows = simulate(sc, EvalOptions(planner="straight", max_ticks=7))
    assert len(rows) == 8 and rows[-1].uav[0].mode == "flying"
    assert max_ticks_for(sc, WorldParams()) == math.ceil(3.0 * 45.0 / 2.0 / 0.1)


def test_the_filters_narrower_sub_goal_margin_changes_the_flight():
    """What the bit-exact cbf run below relies on: an agent that planned with the paper's margin
    under the filter would fly another path on the paper scenario."""
    sc = scenario.load("paper", 3)
    narrow = simulate(sc, EvalOptions(planner="oapf", safety="cbf", max_ticks=120))
    paper = simulate(sc, EvalOptions(planner="oapf", safety="cbf", planner_params=planner_params("off"), max_ticks=120))
    assert [[u.pos for u in r.uav] for r in narrow] != [[u.pos for u in r.uav] for r in paper]


def test_in_process_runs_are_deterministic():
    sc = scenario.load("paper", 3)
    a = simulate(sc, EvalOptions(planner="oapf", max_ticks=40))
    b = simulate(sc, EvalOptions(planner="oapf", max_ticks=40))
    assert a == b


@pytest.mark.slow
@pytest.mark.parametrize("planner,safety,n,sets,flight_args", [
    ("oapf", "cbf", 3, (), ()),  # swarm up's default: the filter after the planner, x500 quadrotors in calm air
    ("oapf", "cbf", 3, ("time_limit_factor=1.0",), ("--dynamics", "kinematic")),  # ideal points
    # the real flight in full: quadrotors in moderate wind (turbulence, gusts) with noisy sensing
    ("oapf", "cbf", 3, ("time_limit_factor=1.0",), ("--dynamics", "quadrotor", "--wind", "moderate", "--noise", "on",
                                                    "--seed", "3")),
    # T-APF's tick 1 depends on every tick-0 neighbour state (an unheard UAV's body is an
    # obstacle to it, and T-APF is repelled by every obstacle); one nominal flight time is enough.
    # The agents take v_max from the world, the evaluator's planner from the same --set
    ("tapf", "off", 3, ("time_limit_factor=1.0", "v_max_mps=1.8"), ("--dynamics", "kinematic")),
])
def test_lockstep_distributed_run_gives_the_in_process_record(procs, endpoint, tmp_path, planner, safety, n, sets,
                                                              flight_args):
    """`swarm up` (world + n agent processes over Zenoh, lockstep) and the evaluator: the same
    positions on every tick, to 1e-9 m, with the same flight (dynamics, wind, noise, seed)."""
    run_dir = tmp_path / "run"
    res = procs.run("up", "--n", str(n), "--until-done", "--planner", planner, "--safety", safety, "--scenario", "paper",
                    "--run-dir", str(run_dir), "--listen", endpoint, *flight_args,
                    *(a for s in sets for a in ("--set", s)), timeout=240)
    dist = read_ticks(run_dir)
    import json

    summary = json.loads((run_dir / "summary.json").read_text())
    assert res.returncode == (0 if summary["success"] else 2), res.stdout[-3000:]
    psets, wsets = split_sets(list(sets))  # as swarm up routes them
    opts = dict(zip(flight_args[::2], flight_args[1::2]))
    sc = scenario.load("paper", n)
    fl = flight(opts.get("--dynamics", DEFAULT_DYNAMICS), "x500", opts.get("--wind", "calm"), opts.get("--noise", "off"),
                int(opts.get("--seed", 0)), sc.altitude_m)
    assert summary["dynamics"] == fl.dynamics and summary["wind"] == fl.wind.label() and summary["noise"] == fl.noise.label()
    ours = simulate(sc, options(sc, planner=planner, safety=safety, fl=fl, planner_sets=psets, world_sets=wsets))
    assert len(dist) == len(ours), f"distributed {len(dist)} rows, in-process {len(ours)}"
    worst, where = 0.0, None
    for rd, ro in zip(dist, ours):
        assert rd.tick == ro.tick
        for ud, uo in zip(rd.uav, ro.uav):
            dev = math.dist(ud.pos, uo.pos)
            if dev > worst:
                worst, where = dev, (rd.tick, ud.id)
    first_cmd = next(((rd.tick, ud.id, ud.cmd, uo.cmd) for rd, ro in zip(dist, ours)
                      for ud, uo in zip(rd.uav, ro.uav) if ud.cmd != uo.cmd), None)
    assert worst <= 1e-9, (f"max deviation {worst:.3g} m at (tick, uav) {where}; first differing command "
                           f"(tick, uav, distributed, in-process): {first_cmd}")
    assert [[u.mode for u in r.uav] for r in dist] == [[u.mode for u in r.uav] for r in ours]
    assert [[u.filter for u in r.uav] for r in dist] == [[u.filter for u in r.uav] for r in ours]
    meta = json.loads((run_dir / "meta.json").read_text())  # the parameters the agents were given
    assert meta["planner_params"]["m_safe_m"] == planner_params(safety, psets).m_safe_m
    if fl.quadrotor:  # the truth differs from what the agents were told, and both are kept
        assert all(u.tilt is not None for r in dist for u in r.uav)
        assert [[u.est for u in r.uav] for r in dist] == [[u.est for u in r.uav] for r in ours]
