"""Quadrotors in moderate wind with noisy sensing, flown by the real runtime (a Zenoh router, the
world server, five agent processes, lockstep), on a layout where the filter's kinematic margins
alone let UAVs hit boxes: `swarm bench mc --dynamics quadrotor --wind moderate --noise on
--scenario random-boxes-10 --seed 6 --n 5` with the flight margins (--set margin_track_m=0
--set margin_est_obs_m=0 --set margin_est_pair_m=0 --set lag_s=0) and without."""

from __future__ import annotations

import pytest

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
