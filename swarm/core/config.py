"""Frozen parameter objects shared by several processes, and `--set name=value` overrides."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import TypeVar

from swarm.core.errors import ConfigError
from swarm.core.vehicle import VEHICLE_FIELDS, VehicleParams

P = TypeVar("P")


@dataclass(frozen=True)
class WorldParams(VehicleParams):
    """The simulated world: the vehicle (control period, speed, acceleration, body, arrival
    radius; swarm/core/vehicle.py), heading rate, camera and time limit."""

    yaw_rate_max_rps: float = 3.0  # heading rate limit [rad/s]
    cam_width_px: int = 128
    cam_height_px: int = 128
    cam_fov_deg: float = 90.0  # horizontal and vertical field of view
    cam_near_m: float = 0.1
    cam_far_m: float = 30.0
    time_limit_factor: float = 3.0  # a run ends unsuccessful after this x the nominal time

    def __post_init__(self) -> None:
        super().__post_init__()
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name not in VEHICLE_FIELDS and not value > 0:
                raise ConfigError(f"world parameter {f.name}={value!r} must be > 0")


def apply_overrides(params: P, assignments: list[str] | tuple[str, ...]) -> P:
    """Return `params` with `name=value` assignments applied, converted to each field's type."""
    types = {f.name: type(getattr(params, f.name)) for f in dataclasses.fields(params)}
    changes: dict[str, object] = {}
    for item in assignments:
        name, sep, text = item.partition("=")
        name = name.strip()
        if not sep:
            raise ConfigError(f"--set {item!r} is not name=value; write e.g. --set k_rep=300")
        if name not in types:
            raise ConfigError(
                f"--set {name}: no such parameter of {type(params).__name__}; "
                f"choose one of {', '.join(sorted(types))}"
            )
        kind = types[name]
        text = text.strip()
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                value: object = text.lower() in ("true", "1")
            else:
                value = kind(text)
        except ValueError:
            raise ConfigError(f"--set {name}={text!r}: expected a {kind.__name__}") from None
        changes[name] = value
    try:
        return dataclasses.replace(params, **changes)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--set: {exc}") from None
