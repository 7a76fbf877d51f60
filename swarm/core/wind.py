"""Wind: the `--wind` preset or SPEC, the Dryden turbulence model's numbers and the gust table.

Pure data and float math (numpy only for the array forms); world/wind.py turns a WindSpec into each UAV's wind over time.

Directions are meteorological: `dir_deg` is where the wind blows FROM, degrees clockwise from
north, so dir=270 (the presets') blows from the west towards +x (world frame: x east, y north,
z up). Turbulence axes: u along the mean wind (the way it blows), v 90 deg counter-clockwise
from u, w up.

Dryden model, MIL-F-8785C section 3.7 / MIL-HDBK-1797 appendix, low altitude (h < 1000 ft),
with h in feet and W20 the wind speed at 20 ft (15 / 30 / 45 knots for light / moderate /
severe):
    sigma_w = 0.1 W20,   sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4
    L_w = h,             L_u = L_v = h / (0.177 + 0.000823 h)^1.2
h is clamped to >= 10 ft, the model's lower validity bound (the UAVs fly at ~1.5 m).
Temporal one-sided PSDs [(m/s)^2 / (rad/s)], omega in rad/s, by Taylor's frozen-turbulence
hypothesis with the airspeed V (see `dryden_psd`); each integrates over [0, inf) to sigma^2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm.core.errors import ConfigError

TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
W20_KNOTS = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
KNOT_MPS = 0.514444  # 1 knot [m/s]
FOOT_M = 0.3048  # 1 foot [m]
DRYDEN_MIN_ALTITUDE_FT = 10.0  # the low-altitude model's lower bound
MAX_WIND_SPEED_MPS = 30.0  # beyond this --wind is refused (a storm, not a flying day)
DEFAULT_DIR_DEG = 270.0  # from the west, blowing towards +x


@dataclass(frozen=True)
class WindSpec:
    """Steady mean wind `speed_mps` [m/s] from `dir_deg` [deg, clockwise from north], with a
    Dryden turbulence level and 1-cosine gusts on or off; `name` is the preset's or "custom"."""

    speed_mps: float
    dir_deg: float
    turbulence: str
    gusts: bool
    name: str = "custom"

    def __post_init__(self) -> None:
        s, d = self.speed_mps, self.dir_deg
        if not (isinstance(s, int | float) and math.isfinite(s) and 0.0 <= s <= MAX_WIND_SPEED_MPS):
            raise ConfigError(f"speed={s!r}: speed must be a number from 0 to "
                              f"{MAX_WIND_SPEED_MPS:g} m/s, e.g. speed=6")
        if not (isinstance(d, int | float) and math.isfinite(d) and 0.0 <= d <= 360.0):
            raise ConfigError(f"dir={d!r}: dir must be a number from 0 to 360 degrees (where "
                              "the wind blows from, clockwise from north), e.g. dir=270")
        if self.turbulence not in TURBULENCE_LEVELS:
            raise ConfigError(f"turbulence={self.turbulence!r}: choose one of "
                              f"{'|'.join(TURBULENCE_LEVELS)}")

    def mean_xy_mps(self) -> tuple[float, float]:
        """The mean wind velocity (east, north) [m/s]: dir=0 blows towards -y, dir=90 towards -x."""
        d = math.radians(self.dir_deg)
        return -self.speed_mps * math.sin(d), -self.speed_mps * math.cos(d)

    def label(self) -> str:
        """The preset's name, or the SPEC normalised: speed=6,dir=90,turbulence=moderate,gusts=on."""
        if self.name != "custom":
            return self.name
        return (f"speed={self.speed_mps:g},dir={self.dir_deg:g},turbulence={self.turbulence},"
                f"gusts={'on' if self.gusts else 'off'}")

    def to_json(self) -> dict:
        """All fields, for meta.json and summary.json."""
        return {"name": self.name, "speed_mps": self.speed_mps, "dir_deg": self.dir_deg,
                "turbulence": self.turbulence, "gusts": self.gusts}


WIND_PRESETS = {
    "calm": WindSpec(0.0, DEFAULT_DIR_DEG, "none", False, "calm"),
    "light": WindSpec(5.0, DEFAULT_DIR_DEG, "light", False, "light"),
    "moderate": WindSpec(8.0, DEFAULT_DIR_DEG, "moderate", True, "moderate"),
    "severe": WindSpec(12.0, DEFAULT_DIR_DEG, "severe", True, "severe"),
}
_SPEC_HELP = ("choose a preset (" + ", ".join(WIND_PRESETS) + ") or a SPEC like "
              "speed=6,dir=90,turbulence=moderate,gusts=on")


def parse_wind(text: str) -> WindSpec:
    """A preset name, or comma-separated key=value: speed [m/s], dir [deg], turbulence
    (none|light|moderate|severe), gusts (on|off); unset keys are 0, 270, none, off."""
    text = text.strip()
    if text in WIND_PRESETS:
        return WIND_PRESETS[text]
    where = f"--wind {text!r}"
    fields: dict[str, object] = {}
    for item in text.split(","):
        key, sep, value = (part.strip() for part in item.partition("="))
        if not sep or not key:
            raise ConfigError(f"{where}: {item.strip()!r} is not a preset or key=value; {_SPEC_HELP}")
        if key in fields:
            raise ConfigError(f"{where}: {key} is given twice; give each key once")
        if key in ("speed", "dir"):
            try:
                fields[key] = float(value)
            except ValueError:
                unit = "m/s, e.g. speed=6" if key == "speed" else "degrees, e.g. dir=270"
                raise ConfigError(f"{where}: {key} must be a number in {unit}") from None
        elif key == "turbulence":
            fields[key] = value
        elif key == "gusts":
            if value not in ("on", "off"):
                raise ConfigError(f"{where}: gusts={value!r}; choose on or off")
            fields[key] = value == "on"
        else:
            raise ConfigError(f"{where}: unknown key {key!r}; choose from speed, dir, "
                              "turbulence, gusts, e.g. speed=6,dir=90,turbulence=moderate,gusts=on")
    try:
        return WindSpec(fields.get("speed", 0.0), fields.get("dir", DEFAULT_DIR_DEG),
                        fields.get("turbulence", "none"), fields.get("gusts", False))
    except ConfigError as e:
        raise ConfigError(f"{where}: {e}") from None


def dryden_params(turbulence: str, altitude_m: float) -> tuple[tuple[float, float, float],
                                                                tuple[float, float, float]]:
    """(sigma_u, sigma_v, sigma_w) [m/s] and (L_u, L_v, L_w) [m] of the low-altitude Dryden
    model (formulas in the module docstring) at `altitude_m`, clamped to >= 10 ft."""
    h_ft = max(altitude_m / FOOT_M, DRYDEN_MIN_ALTITUDE_FT)
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * W20_KNOTS[turbulence] * KNOT_MPS
    sigma_uv = sigma_w / k**0.4
    length_uv = h_ft / k**1.2 * FOOT_M
    return (sigma_uv, sigma_uv, sigma_w), (length_uv, length_uv, h_ft * FOOT_M)


def dryden_psd(axis: int, omega_rad_s, sigma_mps: float, length_m: float, airspeed_mps: float):
    """The one-sided temporal PSD [(m/s)^2/(rad/s)] of axis 0 (u), 1 (v) or 2 (w) at `omega_rad_s`
    (a float or an array), airspeed V [m/s] converting the spatial scale into time:
        Phi_u = sigma^2 (2 L / (pi V)) / (1 + (L omega / V)^2)
        Phi_v = Phi_w = sigma^2 (L / (pi V)) (1 + 3 (L omega / V)^2) / (1 + (L omega / V)^2)^2"""
    x2 = (length_m * omega_rad_s / airspeed_mps) ** 2
    scale = sigma_mps**2 * length_m / (math.pi * airspeed_mps)
    return 2.0 * scale / (1.0 + x2) if axis == 0 else scale * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2


def dryden_cdf(axis: int, x):
    """The share of sigma^2 below the reduced frequency x = L omega / V (float or array): the
    integral of `dryden_psd` from 0, closed form; 1 as x -> inf."""
    if axis == 0:
        return 2.0 / math.pi * np.arctan(x)
    return (2.0 * np.arctan(x) - x / (1.0 + x * x)) / math.pi


@dataclass(frozen=True)
class GustParams:
    """Discrete gusts of one level, the 1-cosine shape of MIL-F-8785C 3.7.5:
    v(t') = A/2 (1 - cos(2 pi t' / T)) for 0 <= t' <= T (peak A at T/2), horizontal, one for the
    whole swarm; onsets a Poisson process, directions uniform within +-spread of the mean wind's."""

    amplitude_mps: float  # A, the peak
    duration_s: float  # T, rise plus fall
    mean_interval_s: float  # mean time between onsets
    spread_deg: float  # half-width of the direction's spread about the way the wind blows


# Chosen, not from the standard (it leaves A and the gust length to the designer): the sizes
# grow with the level; with turbulence=none the light gust is used.
GUSTS = {
    "none": GustParams(1.5, 2.0, 10.0, 30.0),
    "light": GustParams(1.5, 2.0, 10.0, 30.0),
    "moderate": GustParams(3.0, 2.0, 8.0, 30.0),
    "severe": GustParams(5.0, 3.0, 6.0, 30.0),
}
