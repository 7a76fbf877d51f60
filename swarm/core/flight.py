"""How the UAVs fly: the dynamics, the vehicle, the wind and the sensing noise of a run, and the
margins the safety filter derives from them.

`--dynamics kinematic` flies ideal points (world/kinematics.py); `quadrotor` rigid bodies under a
flight controller (world/quadrotor.py). Either flies the vehicle's planner limits (v_max_mps,
a_max_mps2, r_uav_m), so one vehicle file sets the world and the agents. Everything random is drawn
from the run's seed, so a run is reproduced bit for bit by the evaluator and by the distributed world.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from swarm.core.airframe import DEFAULT_VEHICLE, Airframe, load_vehicle
from swarm.core.config import apply_overrides
from swarm.core.errors import ConfigError
from swarm.core.noise import NoiseSpec, estimate_margins_m, own_estimate_margin_m, parse_noise
from swarm.core.wind import GUSTS, WindSpec, dryden_params, dryden_psd, parse_wind


class Dynamics(StrEnum):
    KINEMATIC = "kinematic"  # ideal points that fly their command (world/kinematics.py)
    QUADROTOR = "quadrotor"  # rigid bodies under a flight controller (world/quadrotor.py)


DYNAMICS = tuple(d.value for d in Dynamics)
MIN_AIRSPEED_MPS = 1.0  # the turbulence's time scale uses V = max(wind speed, this) (world/wind.py)
DEFAULT_DYNAMICS = Dynamics.QUADROTOR  # what a run flies unless told (swarm up, swarm world, RunConfig)
# the benches compare methods on the ideal point unless told (`swarm bench paper` always: Table 2)
BENCH_DYNAMICS = Dynamics.KINEMATIC


@dataclass(frozen=True)
class Flight:
    dynamics: str = Dynamics.KINEMATIC.value  # the bare value, for pure code; a run's is DEFAULT_DYNAMICS
    vehicle: Airframe = field(default_factory=lambda: load_vehicle(DEFAULT_VEHICLE))
    wind: WindSpec = field(default_factory=lambda: parse_wind("calm"))
    noise: NoiseSpec = field(default_factory=lambda: parse_noise("off"))
    seed: int = 0  # the run's seed: wind, noise

    @property
    def quadrotor(self) -> bool:
        return self.dynamics == "quadrotor"

    def to_json(self) -> dict:
        """What meta.json and summary.json record of it."""
        return {"dynamics": self.dynamics, "vehicle": self.vehicle.name, "wind": self.wind.label(),
                "noise": self.noise.label(), "flight_seed": self.seed,
                "wind_spec": self.wind.to_json(), "noise_spec": self.noise.to_json()}


def flight(dynamics: str = DEFAULT_DYNAMICS, vehicle: str = DEFAULT_VEHICLE, wind: str = "calm",
           noise: str = "off", seed: int = 0, altitude_m: float = 1.5) -> Flight:
    """The flight of the command-line options, checked: one-line ConfigError for what cannot fly."""
    if dynamics not in DYNAMICS:
        raise ConfigError(f"--dynamics {dynamics!r}; choose one of {', '.join(DYNAMICS)}")
    fl = Flight(str(dynamics), load_vehicle(vehicle), parse_wind(wind), parse_noise(noise), int(seed))
    if not fl.quadrotor and fl.wind.name != "calm":
        raise ConfigError(f"--wind {wind} needs --dynamics quadrotor: a kinematic point flies its "
                          "command exactly and feels no wind")
    return fl


def check_reach(fl: Flight, a_max_mps2: float, altitude_m: float) -> None:
    """ConfigError where the vehicle cannot accelerate at `a_max_mps2` (what the agents plan
    with) in the strongest wind of the flight."""
    if not fl.quadrotor:
        return
    reach = brake_reach_mps2(fl, altitude_m)
    if a_max_mps2 > reach:
        raise ConfigError(f"vehicle {fl.vehicle.name!r} cannot reach a_max_mps2 {a_max_mps2} in --wind "
                          f"{fl.wind.label()} (g tan(tilt_max) less the drag of the strongest wind leaves "
                          f"{reach:.2f} m/s^2); plan with less (--set a_max_mps2={math.floor(reach * 10) / 10}) "
                          "or choose a calmer wind")


def worst_wind_mps(wind: WindSpec, altitude_m: float) -> tuple[float, float]:
    """(mean, unsteady) wind [m/s]: the steady speed, and 3 sigma of the turbulence plus a gust."""
    sigma = 0.0
    if wind.turbulence != "none":
        sigmas, _ = dryden_params(wind.turbulence, altitude_m)
        sigma = max(sigmas[0], sigmas[1])
    gust = GUSTS[wind.turbulence].amplitude_mps if wind.gusts else 0.0
    return wind.speed_mps, 3.0 * sigma + gust


def brake_reach_mps2(fl: Flight, altitude_m: float) -> float:
    """The horizontal acceleration left to the reference in the strongest wind [m/s^2]."""
    mean, unsteady = worst_wind_mps(fl.wind, altitude_m)
    return fl.vehicle.accel_reach_mps2 - fl.vehicle.drag_per_mps * (mean + unsteady)


def velocity_gain_s(af: Airframe, omega_rps: np.ndarray) -> np.ndarray:
    """|E_v / D| at angular frequency omega: the velocity error [m/s] per disturbance acceleration
    [m/s^2] of the velocity loop a moving quadrotor flies under (world/quadrotor.py, attitude
    taken as fast): E_v / D = s / (s^2 + K_v s + K_i)."""
    s = 1j * omega_rps
    return np.abs(s / (s ** 2 + af.vel_gain_per_s * s + af.vel_int_gain_per_s2))


def horizon_s(fl: Flight) -> float:
    """How far ahead the filter's braking plan reaches: a stop from v_max at the filter's default
    braking share of a_max (0.8, swarm/core/config.py cbf_brake_share), plus the period [s]."""
    return fl.vehicle.v_max_mps / (0.8 * fl.vehicle.a_max_mps2) + 0.1


def tracking_margin_m(fl: Flight, altitude_m: float) -> float:
    """One UAV's tracking error bound [m]: 0 for kinematic points; for a quadrotor, the calm-air
    figure of its vehicle file (`track_calm_m`: its lag against the kinematic model the filter
    plans with, measured with `swarm bench step`) plus, in wind, the distance the wind's
    unsteady part can push it off the filter's plan over the plan's horizon T_h (`horizon_s`):

        T_h (3 sigma_v + k_d A ||h_v||_1),  sigma_v^2 = integral |E_v/D(w)|^2 k_d^2 Phi(w) dw

    with k_d the vehicle's drag per m/s (Airframe.drag_per_mps), Phi the Dryden PSD of the
    horizontal axis (u or v) that gives the larger sigma_v, A a gust's amplitude and ||h_v||_1 the
    L1 norm of the velocity loop's impulse response (`l1_gain_s`), which bounds its velocity
    error for any disturbance no larger than k_d A. The steady wind is trimmed out by the
    velocity loop's integrator and does not count."""
    if not fl.quadrotor:
        return 0.0
    af, wind = fl.vehicle, fl.wind
    dv = 0.0
    if wind.turbulence != "none":
        v = max(wind.speed_mps, MIN_AIRSPEED_MPS)
        (su, sv, _), (lu, lv, _) = dryden_params(wind.turbulence, altitude_m)
        w = np.geomspace(1e-4, 100.0, 4000)
        gain2 = (velocity_gain_s(af, w) * af.drag_per_mps) ** 2
        var = max(np.trapezoid(gain2 * dryden_psd(0, w, su, lu, v), w), np.trapezoid(gain2 * dryden_psd(1, w, sv, lv, v), w))
        dv += 3.0 * math.sqrt(var)
    if wind.gusts:
        dv += af.drag_per_mps * GUSTS[wind.turbulence].amplitude_mps * l1_gain_s(af.vel_gain_per_s, af.vel_int_gain_per_s2)
    return af.track_calm_m + horizon_s(fl) * dv


@functools.lru_cache(maxsize=16)
def l1_gain_s(kv: float, ki: float, horizon_s: float = 60.0, h_s: float = 2e-3) -> float:
    """integral |h_v(t)| dt of E_v / D's impulse response [s], on its canonical state space
    stepped exactly (x <- exp(A h) x, the exponential by its Taylor series: |A h| << 1)."""
    a = np.array([[0.0, 1.0], [-ki, -kv]]) * h_s
    phi, term = np.eye(2), np.eye(2)
    for k in range(1, 12):
        term = term @ a / k
        phi = phi + term
    x = np.array([0.0, 1.0])  # the state just after a unit impulse; the output is x[1]
    total = 0.5 * abs(x[1])  # the trapezoid rule
    for _ in range(int(horizon_s / h_s)):
        x = phi @ x
        total += abs(x[1])
    return total * h_s


def vehicle_params(fl: Flight, altitude_m: float) -> dict[str, float]:
    """The vehicle fields of world and planner parameters under `fl` (dataclasses.replace them)."""
    obs, pair = estimate_margins_m(fl.noise)
    return {"v_max_mps": fl.vehicle.v_max_mps, "a_max_mps2": fl.vehicle.a_max_mps2,
            "r_uav_m": fl.vehicle.r_uav_m, "margin_track_m": tracking_margin_m(fl, altitude_m),
            "margin_est_obs_m": obs, "margin_est_pair_m": pair, "margin_est_own_m": own_estimate_margin_m(fl.noise),
            "lag_s": fl.vehicle.lag_s if fl.quadrotor else 0.0}


def apply(fl: Flight, params, altitude_m: float, sets: tuple[str, ...] = ()):
    """`params` (world or planner) with the vehicle fields of `fl`, then the `--set` assignments
    (`swarm.core.config.apply_overrides`), checked against what the vehicle can reach."""
    out = apply_overrides(dataclasses.replace(params, **vehicle_params(fl, altitude_m)), sets)
    check_reach(fl, out.a_max_mps2, altitude_m)
    return out
