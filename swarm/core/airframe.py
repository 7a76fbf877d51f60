"""Vehicles as data: a quadrotor's body, rotors, flight controller gains and planner limits, read
from one TOML file (`--vehicle NAME|path.toml`). The presets live in swarm/core/vehicles/.

A vehicle file has the tables [planner] (v_max_mps, a_max_mps2, r_uav_m: what the agents plan
with, so one file sets the world and the agents), [body], [rotor], [controller] and [source],
where every parameter of the other tables names where its value comes from.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from swarm.core.errors import ConfigError

DEFAULT_VEHICLE = "x500"
GRAVITY_MPS2 = 9.81


@dataclass(frozen=True)
class Airframe:
    """An X-configuration quadrotor. Body frame: x forward, y left, z up."""

    name: str
    description: str
    # [planner]
    v_max_mps: float
    a_max_mps2: float
    r_uav_m: float
    # [body]
    mass_kg: float
    inertia_kgm2: tuple[float, float, float]  # principal moments about body x, y, z
    arm_m: float  # rotor axis to the centre of mass, horizontally
    # [rotor]
    thrust_coeff_n_per_radps2: float  # thrust f = k w^2 [N / (rad/s)^2]
    torque_per_thrust_m: float  # rotor drag torque = this x its thrust [m]
    max_speed_radps: float
    tau_up_s: float  # first-order motor lag, speeding up
    tau_down_s: float  # and slowing down
    drag_coeff_n_per_radps_mps: float  # rotor drag: F = -this x rotor speed x airspeed across the rotor axis
    # [controller]
    tilt_max_deg: float
    pos_gain_per_s: float
    vel_gain_per_s: float
    vel_int_gain_per_s2: float
    att_gain_per_s: float
    rate_gain_per_s: float
    yaw_gain_per_s: float
    yaw_rate_gain_per_s: float  # the heading's rate loop, apart from roll and pitch (PX4 MC_YAWRATE_P)
    z_gain_per_s: float
    track_calm_m: float  # position error in calm air beyond what the lag explains [m]
    lag_s: float  # how long the flown velocity trails the commanded one [s]
    sources: tuple[tuple[str, str], ...] = ()  # (parameter, where its value comes from)

    @property
    def hover_speed_radps(self) -> float:
        return math.sqrt(self.mass_kg * GRAVITY_MPS2 / (4.0 * self.thrust_coeff_n_per_radps2))

    @property
    def accel_reach_mps2(self) -> float:
        """The horizontal acceleration the tilt limit allows at constant altitude [m/s^2]."""
        return GRAVITY_MPS2 * math.tan(math.radians(self.tilt_max_deg))

    @property
    def drag_per_mps(self) -> float:
        """Rotor drag at hover, per m/s of airspeed, as an acceleration [1/s]."""
        return 4.0 * self.drag_coeff_n_per_radps_mps * self.hover_speed_radps / self.mass_kg

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["inertia_kgm2"] = list(self.inertia_kgm2)
        d["sources"] = dict(self.sources)
        return d


_TABLES = {
    "planner": ("v_max_mps", "a_max_mps2", "r_uav_m"),
    "body": ("mass_kg", "inertia_kgm2", "arm_m"),
    "rotor": ("thrust_coeff_n_per_radps2", "torque_per_thrust_m", "max_speed_radps", "tau_up_s",
              "tau_down_s", "drag_coeff_n_per_radps_mps"),
    "controller": ("tilt_max_deg", "pos_gain_per_s", "vel_gain_per_s", "vel_int_gain_per_s2",
                   "att_gain_per_s", "rate_gain_per_s", "yaw_gain_per_s", "yaw_rate_gain_per_s", "z_gain_per_s", "track_calm_m",
                   "lag_s"),
}


def preset_names() -> tuple[str, ...]:
    return tuple(sorted(p.name[:-5] for p in resources.files("swarm.core.vehicles").iterdir()
                        if p.name.endswith(".toml")))


def load_vehicle(name_or_path: str) -> Airframe:
    """A preset by name, or a vehicle file; ConfigError (one line) for anything unusable."""
    if name_or_path in preset_names():
        text = resources.files("swarm.core.vehicles").joinpath(f"{name_or_path}.toml").read_text("utf-8")
        return parse_vehicle(text, f"vehicle preset {name_or_path!r}")
    path = Path(name_or_path)
    if not path.is_file():
        raise ConfigError(f"--vehicle {name_or_path!r} is neither a preset ({', '.join(preset_names())}) "
                          "nor a readable .toml file; pass one of those")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"vehicle file {str(path)!r} cannot be read ({exc}); check the path") from None
    return parse_vehicle(text, f"vehicle file {str(path)!r}")


def parse_vehicle(text: str, where: str) -> Airframe:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{where} is not valid TOML ({exc}); fix the file") from None
    values: dict[str, object] = {}
    for table, names in _TABLES.items():
        got = doc.get(table)
        if not isinstance(got, dict):
            raise ConfigError(f"{where} has no [{table}] table; it needs {', '.join(names)}")
        unknown = set(got) - set(names)
        if unknown:
            raise ConfigError(f"{where} [{table}] has unknown {', '.join(sorted(unknown))}; "
                              f"the table takes {', '.join(names)}")
        for name in names:
            if name not in got:
                raise ConfigError(f"{where} [{table}] lacks {name}; add it with its unit ({name.rsplit('_', 1)[-1]})")
            values[name] = _number(got[name], name, where, vector=name == "inertia_kgm2")
    sources = doc.get("source", {})
    missing = [name for names in _TABLES.values() for name in names if not str(sources.get(name, "")).strip()]
    if missing:
        raise ConfigError(f"{where} [source] names no source for {', '.join(missing)}; "
                          "say where each value comes from (a file, a measurement, 'chosen here')")
    if values["a_max_mps2"] >= GRAVITY_MPS2 * math.tan(math.radians(values["tilt_max_deg"])):
        raise ConfigError(f"{where}: a_max_mps2 {values['a_max_mps2']} is beyond what tilt_max_deg "
                          f"{values['tilt_max_deg']} reaches (g tan(tilt)); lower a_max_mps2 or raise the tilt")
    af = Airframe(name=str(doc.get("name", "custom")), description=str(doc.get("description", "")),
                  sources=tuple(sorted((k, str(v)) for k, v in sources.items())), **values)
    if af.hover_speed_radps >= af.max_speed_radps:
        raise ConfigError(f"{where}: the rotors cannot lift mass_kg {af.mass_kg} "
                          f"(hover needs {af.hover_speed_radps:.0f} rad/s > max_speed_radps); fix the rotor table")
    return af


def _number(value: object, name: str, where: str, vector: bool) -> object:
    if vector:
        if not (isinstance(value, list) and len(value) == 3):
            raise ConfigError(f"{where}: {name} must be three numbers [x, y, z]")
        return tuple(_number(v, name, where, False) for v in value)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ConfigError(f"{where}: {name} = {value!r} is not a finite number")
    if name not in ("track_calm_m", "lag_s") and not value > 0:
        raise ConfigError(f"{where}: {name} = {value!r} must be > 0")
    if value < 0:
        raise ConfigError(f"{where}: {name} = {value!r} must be >= 0")
    return float(value)
