"""Sensing-noise specification: how far the state estimate and the depth camera are from the
truth. Pure data and arithmetic; the world's noise generators are in world/noise.py.

Errors are per horizontal axis (ENU x east, y north), in the world frame. A state estimate is
truth + a slowly wandering bias (first-order Gauss-Markov: std `*_bias_*`, correlation time
`bias_time_s`) + white noise drawn afresh every tick. Depth noise is along the optical axis.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from swarm.core.errors import ConfigError

NAMES = ("off", "on", "custom")
MEMORY_AGE_S = 10.0  # how old a remembered obstacle the obstacle margin allows for [s]

_KEYS = {  # SPEC key -> NoiseSpec field
    "pos": "pos_sigma_m", "bias": "pos_bias_m", "bias_time": "bias_time_s", "vel": "vel_sigma_mps",
    "vel_bias": "vel_bias_mps", "depth0": "depth_sigma0_m", "depth_k": "depth_k_per_m",
    "dropout": "depth_dropout",
}
_HELP = f"write off, on or key=value,... with keys {', '.join(_KEYS)}"


def _check(what: str, value: float) -> None:
    """One-line ConfigError unless `value` suits the field or key `what`."""
    if not isinstance(value, int | float) or not math.isfinite(value):
        raise ConfigError(f"--noise {what}={value!r} must be a finite number; {_HELP}")
    if what in ("bias_time", "bias_time_s"):
        if not value > 0:
            raise ConfigError(f"--noise {what}={value!r} must be > 0 [s]; {_HELP}")
    elif what in ("dropout", "depth_dropout"):
        if not 0 <= value < 1:
            raise ConfigError(f"--noise {what}={value!r} must be in [0, 1); {_HELP}")
    elif not value >= 0:
        raise ConfigError(f"--noise {what}={value!r} must be >= 0; {_HELP}")


@dataclass(frozen=True)
class NoiseSpec:
    """Standard deviations of the sensing errors; all zero (`enabled` False) for "off"."""

    pos_sigma_m: float = 0.0  # white position noise, per axis [m]
    pos_bias_m: float = 0.0  # std of the wandering position bias, per axis [m]
    bias_time_s: float = 60.0  # correlation time of both biases [s]
    vel_sigma_mps: float = 0.0  # white velocity noise, per axis [m/s]
    vel_bias_mps: float = 0.0  # std of the wandering velocity bias, per axis [m/s]
    depth_sigma0_m: float = 0.0  # depth noise std at zero range: sigma(z) = sigma0 + k z^2 [m]
    depth_k_per_m: float = 0.0  # its growth with the true depth z [1/m]
    depth_dropout: float = 0.0  # fraction of pixels returned as 0 ("no return") [1]
    name: str = "custom"  # "off", "on" or "custom"

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            if f.name != "name":
                _check(f.name, getattr(self, f.name))
        if self.name not in NAMES:
            raise ConfigError(f"noise spec name={self.name!r}; choose one of {', '.join(NAMES)}")

    @property
    def enabled(self) -> bool:
        """False when every error is zero (bias_time_s then means nothing)."""
        return any(getattr(self, f) != 0.0 for f in _KEYS.values() if f != "bias_time_s")

    def to_json(self) -> dict:
        """Every field, for meta.json and summary.json."""
        return dataclasses.asdict(self)

    def label(self) -> str:
        """The preset's name, else the SPEC that `parse_noise` reads back to this spec: the keys
        that differ from "on", in the order of `_KEYS`."""
        if self.name != "custom":
            return self.name
        return ",".join(f"{key}={getattr(self, f)!r}" for key, f in _KEYS.items()
                        if getattr(self, f) != getattr(ON, f))


OFF = NoiseSpec(name="off")
# Typical figures for a small UAV with RTK GNSS fused with visual-inertial odometry, and a
# short-range depth camera. Orders of magnitude, not one product's datasheet.
ON = NoiseSpec(
    pos_sigma_m=0.02,  # RTK GNSS with a fixed solution (u-blox F9P class): ~1-2 cm horizontal
    pos_bias_m=0.05,  # slow multipath / VIO drift between RTK corrections: a few cm
    bias_time_s=60.0,  # that drift wanders over about a minute
    vel_sigma_mps=0.03,  # GNSS Doppler / VIO velocity: a few cm/s
    vel_bias_mps=0.01,  # a small slowly varying velocity offset (e.g. IMU bias not yet estimated)
    # ~1.2 cm at 4 m, ~2 cm at 6 m: a time-of-flight / short-range stereo figure. A RealSense
    # D435-class stereo camera (RMS ~2 % of range at 2 m) would be several times larger.
    depth_sigma0_m=0.002,
    depth_k_per_m=0.0005,
    depth_dropout=0.01,  # ~1 % of pixels with no valid return (edges, dark or shiny surfaces)
    name="on",
)
PRESETS = {"off": OFF, "on": ON}

def parse_noise(text: str) -> NoiseSpec:
    """`off`, `on`, or a SPEC `key=value,...` (SI units: m, s, m/s) applied to the "on" values.
    A SPEC that gives the values of a preset returns that preset."""
    text = text.strip()
    if text in PRESETS:
        return PRESETS[text]
    values: dict[str, float] = {}
    for item in text.split(","):
        key, sep, raw = (s.strip() for s in item.partition("="))
        if not sep:
            raise ConfigError(f"--noise item {item.strip()!r} is not key=value; {_HELP}")
        if key not in _KEYS:
            raise ConfigError(f"--noise key {key!r} is unknown; {_HELP}")
        if _KEYS[key] in values:
            raise ConfigError(f"--noise key {key!r} is given twice; {_HELP}")
        try:
            value = float(raw)
        except ValueError:
            raise ConfigError(f"--noise {key}={raw!r} is not a number; {_HELP}") from None
        _check(key, value)
        values[_KEYS[key]] = value
    spec = dataclasses.replace(ON, name="custom", **values)
    if not spec.enabled:
        return OFF
    same_as_on = all(getattr(spec, f) == getattr(ON, f) for f in _KEYS.values())
    return ON if same_as_on else spec


def estimate_margins_m(spec: NoiseSpec) -> tuple[float, float]:
    """(obstacle, neighbour pair) [m]: 3-sigma distance errors a safety filter should add for
    the position estimate's error e(t) = b(t) + w(t) (bias b, white noise w, per axis).

    Obstacle: the agent maps an obstacle through the camera pose it believes at t1, so the map
    is off by e(t1); it later steers from its belief at t2, off by e(t2). The bias shared by
    both cancels; what is left is e(t2) - e(t1), per axis of variance
    2 pos_sigma^2 + 2 pos_bias^2 (1 - rho), rho = exp(-(t2 - t1) / bias_time) the bias's
    autocorrelation. The margin takes t2 - t1 = MEMORY_AGE_S (10 s; an older memory is off by
    more, up to the neighbour figure). Depth noise is not in it (perception's footprints are
    built to cover the seen points).
    Neighbour pair: two UAVs' independent estimates, e_i - e_j, variance 2 (pos_sigma^2 +
    pos_bias^2). A distance's error is the error along one direction, which has the per-axis
    variance, so 3 sqrt(variance). Both 0 for "off".
    """
    white_sq, bias_sq = spec.pos_sigma_m**2, spec.pos_bias_m**2
    drift = 1.0 - math.exp(-MEMORY_AGE_S / spec.bias_time_s)
    return 3.0 * math.sqrt(2.0 * white_sq + 2.0 * bias_sq * drift), 3.0 * math.sqrt(2.0 * (white_sq + bias_sq))


def own_estimate_margin_m(spec: NoiseSpec) -> float:
    """3-sigma error of a UAV's own position estimate along one direction, 3 sqrt(pos_sigma^2 +
    pos_bias^2) [m]: how far the truth can be from where the agent believes it is, as when it
    judges its distance to its slot. 0 for "off"."""
    return 3.0 * math.sqrt(spec.pos_sigma_m**2 + spec.pos_bias_m**2)
