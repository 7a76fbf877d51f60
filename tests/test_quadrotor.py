"""The quadrotor model and its flight controller (world/quadrotor.py) under each vehicle preset,
and vehicles as data (swarm/core/airframe.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.core.airframe import load_vehicle, parse_vehicle, preset_names
from swarm.core.errors import ConfigError
from tools.bench_step import brake_extra_m, hover_thrust_ratio, params_of, step_response, wind_hold
from world.quadrotor import Quadrotors

PRESETS = preset_names()
# what docs/dynamics.md states of each preset's 0 -> v_max step (swarm bench step measures it)
STEP_BOUNDS = {"x500": {"rise_s": 0.4, "overshoot": 0.15}, "cf2x": {"rise_s": 0.3, "overshoot": 0.15}}


def test_the_presets_are_the_default_x500_and_the_crazyflie():
    assert set(PRESETS) >= {"x500", "cf2x"}
    x500 = load_vehicle("x500")
    assert 1.5 <= x500.mass_kg <= 2.0 and x500.r_uav_m == 0.3
    assert load_vehicle("cf2x").mass_kg == 0.027


@pytest.mark.parametrize("name", PRESETS)
def test_hover_thrust_balances_the_weight(name):
    assert hover_thrust_ratio(load_vehicle(name)) == pytest.approx(1.0, abs=1e-3)


@pytest.mark.parametrize("across_deg", [0.0, 90.0, 180.0])
@pytest.mark.parametrize("name", PRESETS)
def test_a_velocity_step_meets_the_documented_rise_time_and_overshoot(name, across_deg):
    """Along the heading, sideways and backwards: a step the heading must turn onto is flown as
    closely as a straight one (the heading's rate loop must not starve the tilt of the rotors)."""
    af = load_vehicle(name)
    r = step_response(af, across_deg)
    assert r["rise_s"] <= STEP_BOUNDS[name]["rise_s"]
    assert r["overshoot"] <= STEP_BOUNDS[name]["overshoot"]
    # the lag and the calm-air residual of the vehicle file bound the trail behind the kinematic model
    assert r["track_err_max_m"] <= af.v_max_mps * af.lag_s + af.track_calm_m
    assert abs(r["v_mps"][-1] - af.v_max_mps) < 0.02 * af.v_max_mps  # and it settles on the command
    assert r["tilt_max_deg"] <= af.tilt_max_deg + 1.0


@pytest.mark.parametrize("name", PRESETS)
def test_a_stop_from_v_max_overruns_the_kinematic_prediction_by_no_more_than_the_vehicle_says(name):
    af = load_vehicle(name)
    extra = brake_extra_m(af)
    assert 0.0 < extra <= af.v_max_mps * af.lag_s + af.track_calm_m  # a real vehicle lags; the filter plans for it


@pytest.mark.parametrize("name", PRESETS)
def test_a_steady_5_mps_wind_with_a_zero_command_holds_position(name):
    assert wind_hold(load_vehicle(name), 5.0) <= 0.5


def _fly(q: Quadrotors, ticks: int, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(ticks):
        cmd = rng.uniform(-3.0, 3.0, (q.n, 2))
        wind = rng.uniform(-4.0, 4.0, (q.n, 3))
        q.step(cmd, np.array([i == 0 for i in range(q.n)]), wind, wind * 0.5)


def test_two_fleets_fed_the_same_are_bitwise_identical_and_a_restored_one_goes_on_alike():
    af = load_vehicle("x500")
    make = lambda: Quadrotors(af, params_of(af), [(0.0, 0.0), (3.0, 1.0), (-2.0, 4.0)], [0.0, 1.0, -2.0], 1.5)  # noqa: E731
    a, b = make(), make()
    _fly(a, 30)
    _fly(b, 30)
    assert all(np.array_equal(getattr(a, k), getattr(b, k)) for k in Quadrotors.STATE)
    c = make()
    c.restore(a.state())
    _fly(a, 10, seed=1)
    _fly(c, 10, seed=1)
    assert all(np.array_equal(getattr(a, k), getattr(c, k)) for k in Quadrotors.STATE)


def test_a_held_quadrotor_hovers_and_the_tilt_stays_within_its_limit():
    af = load_vehicle("x500")
    q = Quadrotors(af, params_of(af), [(0.0, 0.0), (5.0, 0.0)], [0.0, 0.0], 1.5)
    start = q.pos[0].copy()
    worst = 0.0
    for k in range(80):
        cmd = np.array([[2.0, 0.0], [2.0 if (k // 10) % 2 else -2.0, 0.0]])  # UAV 1 reverses every second
        q.step(cmd, np.array([True, False]), np.zeros((2, 3)), np.zeros((2, 3)))
        worst = max(worst, float(q.tilt_rad()[1]))
    assert np.linalg.norm(q.pos[0] - start) < 1e-6  # held: a zero command, no wind
    # the set-point is limited to tilt_max; a full 4 m/s reversal overshoots it by ~6 deg (docs/dynamics.md)
    assert math.degrees(worst) <= af.tilt_max_deg + 10.0
    assert abs(q.pos[1, 2] - 1.5) < 0.3  # the altitude is held through the reversals


def test_every_preset_names_a_source_for_every_parameter():
    for name in PRESETS:
        af = load_vehicle(name)
        sources = dict(af.sources)
        assert {"mass_kg", "thrust_coeff_n_per_radps2", "tau_up_s", "v_max_mps"} <= set(sources)
        assert all(text.strip() for text in sources.values())


def _x500_text() -> str:
    from importlib import resources

    return resources.files("swarm.core.vehicles").joinpath("x500.toml").read_text("utf-8")


@pytest.mark.parametrize("edit,message", [
    (lambda t: t.replace("mass_kg = 2.0\n", ""), r"\[body\] lacks mass_kg"),
    (lambda t: t.replace('mass_kg = "x500_base', 'mass_kgX = "x'), r"names no source for mass_kg"),
    (lambda t: t.replace("mass_kg = 2.0", "mass_kg = -2.0"), r"mass_kg = -2.0 must be > 0"),
    (lambda t: t.replace("mass_kg = 2.0", "mass_kg = 20.0"), r"cannot lift mass_kg 20.0"),
    (lambda t: t.replace("a_max_mps2 = 4.0", "a_max_mps2 = 9.0"), r"a_max_mps2 9.0 is beyond what tilt_max_deg"),
    (lambda t: t.replace("arm_m = 0.24607", "arm_m = 0.24607\nwings = 2"), r"\[body\] has unknown wings"),
    (lambda t: t + "\n[[", r"not valid TOML"),
])
def test_a_broken_vehicle_file_is_one_line_naming_the_problem(edit, message):
    with pytest.raises(ConfigError, match=message) as err:
        parse_vehicle(edit(_x500_text()), "vehicle file 'v.toml'")
    assert "\n" not in str(err.value)


def test_an_unknown_vehicle_names_the_presets(tmp_path):
    with pytest.raises(ConfigError, match=r"--vehicle 'x900' is neither a preset \(cf2x, x500\)"):
        load_vehicle("x900")
    path = tmp_path / "mine.toml"
    path.write_text(_x500_text().replace('name = "x500"', 'name = "mine"'))
    assert load_vehicle(str(path)).name == "mine"


@pytest.mark.parametrize("name", PRESETS)
def test_a_braked_quadrotor_stops_within_the_spread_its_neighbours_allow(name):
    # agents.core.braked_neighbour: from a state with horizon H, any commands for H + 1 periods,
    # then the world's brake (a zero command) to rest: every position within spread_m of the centre
    import dataclasses

    from agents.core import braked_neighbour
    from swarm.core.config import PlannerParams
    from swarm.core.messages import Header, NeighbourState

    af = load_vehicle(name)
    p = dataclasses.replace(PlannerParams(), v_max_mps=af.v_max_mps, a_max_mps2=af.a_max_mps2, lag_s=af.lag_s)
    rng = np.random.default_rng(0)
    calm, free = np.zeros((1, 3)), np.zeros(1, bool)
    for _ in range(20):
        q = Quadrotors(af, params_of(af), [(0.0, 0.0)], [0.0], 1.5)
        for _ in range(20):
            q.step(rng.uniform(-1.0, 1.0, (1, 2)) * af.v_max_mps, free, calm, calm)
        horizon = int(rng.integers(1, 12))
        m = NeighbourState(Header("r", "uav-1", 0, 0, 0.0), 1, tuple(map(float, q.pos[0])),
                           tuple(map(float, q.vel[0])), horizon_ticks=horizon)
        ghost = braked_neighbour(m, horizon + 2, p)
        for _ in range(horizon + 1):
            q.step(rng.uniform(-1.0, 1.0, (1, 2)) * af.v_max_mps, free, calm, calm)
        for _ in range(40):
            q.step(np.zeros((1, 2)), free, calm, calm)
            assert math.dist(q.pos[0, :2], ghost.pos_xy) <= ghost.spread_m
