"""Quadrotors in wind with noisy sensing, flown by the real runtime (a Zenoh router, the world
server, one agent process per UAV, lockstep) and by the in-process evaluator, on layouts where
what a real flight adds decides the outcome: the filter's flight margins (random-boxes-10 seed 6,
where the kinematic margins alone let UAVs hit boxes: `swarm bench mc --dynamics quadrotor --wind
moderate --noise on --scenario random-boxes-10 --seed 6 --n 5` with --set margin_track_m=0 --set
margin_est_obs_m=0 --set margin_est_pair_m=0 --set lag_s=0, and without), the hold under an
estimate, and a sub-goal's way through a gap."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from agents import planners
from swarm.core import scenario
from swarm.core.flight import flight
from swarm.runtime.evaluator import evaluate, options

pytestmark = pytest.mark.slow

LAYOUT = {"scenario": "random-boxes-10", "seed": 6, "n": 5}
FLIGHT = {"dynamics": "quadrotor", "wind": "moderate", "noise": "on"}
NO_FLIGHT_MARGINS = ("margin_track_m=0", "margin_est_obs_m=0", "margin_est_pair_m=0", "lag_s=0")


def test_without_the_flight_margins_the_layout_has_a_collision():
    sc = scenario.load(LAYOUT["scenario"], LAYOUT["n"], LAYOUT["seed"])
    fl = flight(FLIGHT["dynamics"], "x500", FLIGHT["wind"], FLIGHT["noise"], LAYOUT["seed"], sc.altitude_m)
    s = evaluate(sc, options(sc, planner="oapf", safety="cbf", fl=fl, world_sets=NO_FLIGHT_MARGINS)).summary
    assert s["collisions"]["obstacle"] + s["collisions"]["uav"] > 0


@pytest.mark.timeout(900)
def test_quadrotors_in_moderate_wind_with_noise_fly_it_without_contact(swarm):
    s = swarm(planner="oapf", **LAYOUT, **FLIGHT).wait_done(timeout=600.0)
    assert (s["dynamics"], s["wind"], s["noise"], s["vehicle"]) == ("quadrotor", "moderate", "on", "x500")
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["success"] is True and s["exit_code"] == 0, s["reason"]
    assert s["min_clearance_m"] > 0.3 and s["min_separation_m"] > 0.6
    # what a user sees of the flight in summary.json
    assert s["tilt_max_deg"] > 5.0 and s["tracking_error_mps"]["p99"] > 0.0
    assert 0.0 < s["estimate_error_m"]["p99"] < 0.5


# -- arrival judged on the truth, the hold on the estimate -----------------------------------------
# random-4 seed 4, n = 10, calm air, noise on: holding at eps_goal of its estimate, UAV 7 parked
# 0.536 m from its slot (its estimate 0.422 m) and the run ran to its time limit
PARKED = {"scenario": "random-4", "seed": 4, "n": 10}
CALM_NOISY = {"dynamics": "quadrotor", "wind": "calm", "noise": "on"}


def test_holding_at_eps_goal_of_the_estimate_parks_a_uav_outside_its_slot():
    sc = scenario.load(PARKED["scenario"], PARKED["n"], PARKED["seed"])
    fl = flight("quadrotor", "x500", "calm", "on", PARKED["seed"], sc.altitude_m)
    ev = evaluate(sc, options(sc, planner="oapf", safety="cbf", fl=fl, world_sets=("margin_est_own_m=0",)))
    assert not ev.summary["success"] and ev.summary["collisions"] == {"obstacle": 0, "uav": 0}
    (parked,) = set(range(sc.n)) - set(ev.summary["arrived"])
    last = ev.rows[-1].uav[parked]
    target = sc.targets_xy[parked]
    assert 0.5 < math.dist(last.pos[:2], target) < 0.6  # the truth, outside eps_goal
    assert math.dist(last.est[:2], target) < 0.5  # the estimate, inside: it held


@pytest.mark.timeout(900)
def test_in_calm_air_with_noise_every_uav_reaches_its_slot(swarm):
    s = swarm(planner="oapf", **PARKED, **CALM_NOISY).wait_done(timeout=600.0)
    assert (s["dynamics"], s["wind"], s["noise"], s["seed"]) == ("quadrotor", "calm", "on", PARKED["seed"])
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["arrived"] == list(range(PARKED["n"]))
    assert s["success"] is True and s["exit_code"] == 0, s["reason"]


# -- a sub-goal beyond a gap too narrow for the filter ---------------------------------------------
# One UAV, two cylinders 1.5 m apart (tests/data/narrow_gap.toml), moderate wind with noise: the
# side rule puts its sub-goal round the first cylinder beyond the gap to the second, where the
# filter keeps 0.80 m from each surface; judged by the point alone, the UAV pushes into the gap
# until the time limit. (random-6 seed 18 at n = 10 showed it first, while the sub-goal margin
# was m_safe plus the flight margins.)
NARROW_GAP = str(Path(__file__).parent / "data" / "narrow_gap.toml")


@pytest.mark.parametrize("way_checked", [True, False])
def test_a_sub_goal_is_not_taken_through_a_gap_the_filter_would_not_pass(monkeypatch, way_checked):
    if not way_checked:
        monkeypatch.setattr(planners, "passage_blocked", lambda *args: False)
    sc = scenario.load(NARROW_GAP)
    fl = flight("quadrotor", "x500", "moderate", "on", 0, sc.altitude_m)
    run = evaluate(sc, options(sc, planner="oapf", safety="cbf", fl=fl))
    s = run.summary
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    # abreast of the cylinders (x 11.5-12.5 m): beyond the far side of the first, or in the gap
    passing_y = [row.uav[0].pos[1] for row in run.rows if 11.5 < row.uav[0].pos[0] < 12.5]
    if way_checked:
        assert s["success"] and s["arrived"] == [0]
        assert min(passing_y) > 0.4 + 1.0  # round the first cylinder's far side
    else:
        assert not s["success"] and s["arrived"] == []
        assert max(passing_y) < 0.4 - 1.0  # in the gap, below the first cylinder
