"""The vehicle's parameters, defined once for the world and the agents.

`WorldParams` and `PlannerParams` (swarm/core/config.py) both derive from
`VehicleParams`, so `P.v_max_mps` reads the same wherever it is read. The run's configuration
(swarm/core/run_config.py) resolves them once, from the vehicle and the world's `--set`, into both:
`swarm up --set v_max_mps=1.5` is one setting for the world and every agent.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TypeVar

from swarm.core.errors import ConfigError

P = TypeVar("P", bound="VehicleParams")


@dataclass(frozen=True)
class VehicleParams:
    dt_s: float = 0.1  # control period [s]
    v_max_mps: float = 2.0  # speed limit [m/s]
    a_max_mps2: float = 4.0  # acceleration limit [m/s^2]
    r_uav_m: float = 0.3  # UAV body radius [m]
    eps_goal_m: float = 0.5  # arrival radius: a UAV within this of its target has arrived and holds [m]
    # what the safety filter adds for flight (swarm/core/flight.py derives them from the vehicle,
    # the wind and the noise): the path's error against the commanded one, and the estimate's
    margin_track_m: float = 0.0  # one UAV's tracking error bound [m]
    margin_est_obs_m: float = 0.0  # estimate error against a remembered obstacle [m]
    margin_est_pair_m: float = 0.0  # estimate error between two UAVs [m]
    margin_est_own_m: float = 0.0  # a UAV's own estimate error, as against its slot (the planners' hold) [m]
    lag_s: float = 0.0  # how long the flown velocity trails the commanded one (a quadrotor's) [s]

    def __post_init__(self) -> None:
        for name in VEHICLE_FIELDS:
            value = getattr(self, name)
            if name in _MAY_BE_ZERO and not value >= 0:
                raise ConfigError(f"vehicle parameter {name}={value!r} must be >= 0")
            if name not in _MAY_BE_ZERO and not value > 0:
                raise ConfigError(f"vehicle parameter {name}={value!r} must be > 0")


VEHICLE_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(VehicleParams))
_MAY_BE_ZERO = frozenset(("margin_track_m", "margin_est_obs_m", "margin_est_pair_m", "margin_est_own_m", "lag_s"))


def vehicle_of(params: VehicleParams) -> VehicleParams:
    """The vehicle part of world or planner parameters."""
    return VehicleParams(**{name: getattr(params, name) for name in VEHICLE_FIELDS})


def with_vehicle(params: P, vehicle: VehicleParams) -> P:
    """`params` with every vehicle field taken from `vehicle`."""
    return dataclasses.replace(params, **{name: getattr(vehicle, name) for name in VEHICLE_FIELDS})


def differences(a: VehicleParams, b: VehicleParams) -> list[str]:
    """The vehicle fields in which `a` and `b` differ, as `name=a_value`."""
    return [f"{name}={getattr(a, name)!r}" for name in VEHICLE_FIELDS if getattr(a, name) != getattr(b, name)]
