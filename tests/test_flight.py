"""The flight of a run (swarm/core/flight.py): options, what cannot fly, the margins the filter
derives, and that the world and the evaluator fly it the same."""

from __future__ import annotations

import math

import pytest

from swarm.core import scenario
from swarm.core.config import planner_params
from swarm.core.errors import ConfigError
from swarm.core.flight import (
    BENCH_DYNAMICS,
    DEFAULT_DYNAMICS,
    Flight,
    apply,
    flight,
    l1_gain_s,
    tracking_margin_m,
)
from swarm.core.noise import estimate_margins_m, own_estimate_margin_m
from swarm.runtime.evaluator import options, simulate

ALT_M = 3.0


def test_the_default_flight_is_the_x500_in_calm_air_with_its_tracking_margins_only():
    fl = flight()
    assert fl.quadrotor and fl.vehicle.name == "x500" and fl.wind.name == "calm" and fl.noise.name == "off"
    pp = apply(fl, planner_params("cbf"), ALT_M)
    assert pp.margin_track_m > 0 and pp.lag_s > 0
    assert (pp.margin_est_obs_m, pp.margin_est_pair_m, pp.margin_est_own_m) == (0.0, 0.0, 0.0)
    assert fl.to_json()["dynamics"] == "quadrotor" and fl.to_json()["wind"] == "calm"


def test_the_kinematic_point_flies_without_margins():
    fl = flight("kinematic")
    assert not fl.quadrotor and fl.wind.name == "calm" and fl.noise.name == "off"
    pp = apply(fl, planner_params("cbf"), ALT_M)
    assert (pp.margin_track_m, pp.margin_est_obs_m, pp.margin_est_pair_m, pp.margin_est_own_m, pp.lag_s) == (0.0,) * 5
    assert fl.to_json()["dynamics"] == "kinematic"


@pytest.mark.parametrize("args,message", [
    (("hover",), r"--dynamics 'hover'; choose one of kinematic, quadrotor"),
    (("kinematic", "x500", "light"), r"--wind light needs --dynamics quadrotor"),
    (("quadrotor", "x900"), r"--vehicle 'x900' is neither a preset"),
    (("quadrotor", "x500", "gale"), r"--wind 'gale'"),
    (("quadrotor", "x500", "calm", "loud"), r"loud"),
])
def test_a_flight_that_cannot_fly_is_one_line(args, message):
    with pytest.raises(ConfigError, match=message) as err:
        flight(*args)
    assert "\n" not in str(err.value)


def test_the_x500_is_refused_in_severe_wind_at_its_a_max_and_flies_it_with_less():
    fl = flight("quadrotor", "x500", "severe")
    with pytest.raises(ConfigError, match=r"cannot reach a_max_mps2 4.0 .*--set a_max_mps2=3.1") as err:
        apply(fl, planner_params("cbf"), ALT_M)
    assert "\n" not in str(err.value)
    assert apply(fl, planner_params("cbf"), ALT_M, ("a_max_mps2=3.1",)).a_max_mps2 == 3.1


def test_the_margins_grow_with_the_wind_and_the_noise():
    track = [tracking_margin_m(flight("quadrotor", "x500", w), ALT_M) for w in ("calm", "light", "moderate")]
    af = flight("quadrotor").vehicle
    assert track[0] == af.track_calm_m < track[1] < track[2]
    pp = apply(flight("quadrotor", "x500", "light", "on"), planner_params("cbf"), ALT_M)
    assert (pp.margin_est_obs_m, pp.margin_est_pair_m) == estimate_margins_m(flight(noise="on").noise)
    assert pp.margin_est_own_m == own_estimate_margin_m(flight(noise="on").noise) > 0
    assert pp.margin_track_m == track[1] and pp.lag_s == af.lag_s
    assert apply(flight("quadrotor", "x500", "light"), planner_params("cbf"), ALT_M,
                 ("margin_track_m=0",)).margin_track_m == 0.0  # --set still has the last word


def test_the_velocity_loops_l1_gain_bounds_its_peak_response():
    # a first-order loop (K_i = 0) has h_v(t) = exp(-K_v t): ||h_v||_1 = 1 / K_v
    assert l1_gain_s(4.0, 0.0) == pytest.approx(0.25, rel=1e-3)
    assert l1_gain_s(5.0, 1.0) >= 1.0 / 5.0  # an integrator only adds to it


def test_a_quadrotor_in_wind_with_noise_records_truth_estimate_tilt_and_wind():
    sc = scenario.load("random-4", 3, 2)
    fl = flight("quadrotor", "x500", "light", "on", 2, sc.altitude_m)
    rows = simulate(sc, options(sc, planner="oapf", fl=fl, max_ticks=60))
    flying = [u for r in rows[:-1] for u in r.uav]
    assert all(u.tilt is not None and u.wind is not None and u.est is not None for u in flying)
    assert max(math.dist(u.est[:2], u.pos) for u in flying) < 0.5  # an estimate, not a stray value
    assert any(u.est[:2] != u.pos for u in flying)
    assert max(math.hypot(*u.wind) for u in flying) > 2.0  # the 5 m/s light wind blows


def test_the_same_flight_is_the_same_record_and_another_seed_another():
    sc = scenario.load("random-4", 3, 0)
    runs = [simulate(sc, options(sc, planner="oapf", fl=flight("quadrotor", "x500", "moderate", "on", s, sc.altitude_m),
                                 max_ticks=40)) for s in (5, 5, 6)]
    assert [r.to_json() for r in runs[0]] == [r.to_json() for r in runs[1]]
    assert [r.to_json() for r in runs[0]] != [r.to_json() for r in runs[2]]


def test_the_bare_flight_value_is_the_kinematic_point_and_a_runs_default_the_quadrotor():
    assert Flight().dynamics == "kinematic" and Flight().vehicle.name == "x500"
    assert DEFAULT_DYNAMICS == "quadrotor" and BENCH_DYNAMICS == "kinematic"


def test_a_quadrotor_world_resumed_from_its_checkpoint_flies_on_as_the_uninterrupted_one(tmp_path):
    from swarm.core.config import WorldParams
    from swarm.core.flight import apply
    from world.checkpoint import load_checkpoint, save_checkpoint
    from world.engine import WorldEngine

    sc = scenario.load("open", 3)
    fl = flight("quadrotor", "x500", "moderate", "on", 4, sc.altitude_m)
    wp = apply(fl, WorldParams(), sc.altitude_m)
    cmds = {0: (1.5, 0.3), 1: (1.0, -0.8), 2: (2.0, 0.0)}
    with WorldEngine(sc, wp, fl) as a:
        for k in range(20):
            a.step(k, cmds)
        save_checkpoint(tmp_path, a.checkpoint(20, frozenset(), ()))  # JSON, as a killed world leaves it
        with WorldEngine(sc, wp, fl) as b:
            b.restore(load_checkpoint(tmp_path))
            for k in range(20, 40):
                a.step(k, cmds)
                b.step(k, cmds)
            assert [a.sim.kin(i) for i in a.ids] == [b.sim.kin(i) for i in b.ids]
            assert a.estimate(40, a.snapshot()) == b.estimate(40, b.snapshot())
