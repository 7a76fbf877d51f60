"""Sensing noise: the spec and its parser (swarm/core/noise.py), the state-estimate and depth
generators (world/noise.py) against the spec's statistics, their determinism, and the margins."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from agents.geometry import box_polygon, polygon_distance
from agents.perception import perceive
from swarm.core import scenario
from swarm.core.config import PlannerParams, WorldParams
from swarm.core.errors import ConfigError
from swarm.core.messages import Header
from swarm.core.noise import (
    MEMORY_AGE_S,
    OFF,
    ON,
    NoiseSpec,
    estimate_margins_m,
    own_estimate_margin_m,
    parse_noise,
)
from world.frames import camera_msg
from world.kinematics import Kin
from world.noise import StateNoise, noisy_depth
from world.sim import CAM_FORWARD_OFFSET_M, WorldSim

KEYS = ("pos", "bias", "bias_time", "vel", "vel_bias", "depth0", "depth_k", "dropout")

# -- the spec and its parser -----------------------------------------------------------------------


def test_presets():
    assert parse_noise("off") is OFF and parse_noise(" on ") is ON
    assert not OFF.enabled and ON.enabled
    assert all(getattr(OFF, f.name) == 0.0 for f in dataclasses.fields(OFF) if f.name not in ("bias_time_s", "name"))
    assert (ON.pos_sigma_m, ON.pos_bias_m, ON.bias_time_s, ON.vel_sigma_mps, ON.vel_bias_mps) == (0.02, 0.05, 60.0, 0.03, 0.01)
    assert (ON.depth_sigma0_m, ON.depth_k_per_m, ON.depth_dropout) == (0.002, 0.0005, 0.01)
    assert OFF.label() == "off" and ON.label() == "on"
    assert json.loads(json.dumps(ON.to_json())) == dataclasses.asdict(ON)


def test_spec_starts_from_on_and_its_label_reads_back():
    spec = parse_noise("pos=0.05, dropout=0 ,bias_time=30")
    assert spec.name == "custom" and spec.enabled
    assert (spec.pos_sigma_m, spec.depth_dropout, spec.bias_time_s) == (0.05, 0.0, 30.0)
    assert spec.pos_bias_m == ON.pos_bias_m and spec.depth_k_per_m == ON.depth_k_per_m
    assert spec.label() == "pos=0.05,bias_time=30.0,dropout=0.0"
    assert parse_noise(spec.label()) == spec
    assert parse_noise("pos=0.02,vel=0.03") is ON  # the values of a preset give the preset
    assert parse_noise(",".join(f"{k}=0" for k in KEYS if k != "bias_time")) is OFF


@pytest.mark.parametrize("text,named", [
    ("posx=0.1", "'posx'"), ("pos=abc", "pos='abc'"), ("pos=-0.1", "pos=-0.1"),
    ("dropout=1", "dropout=1.0"), ("bias_time=0", "bias_time=0.0"), ("depth0=nan", "depth0=nan"),
    ("pos", "'pos'"), ("pos=0.1,,vel=0.1", "''"), ("vel=0.1,vel=0.2", "'vel'"), ("", "''"),
])
def test_bad_spec_is_one_line_naming_it_and_the_keys(text, named):
    with pytest.raises(ConfigError) as exc:
        parse_noise(text)
    msg = str(exc.value)
    assert "\n" not in msg and named in msg, msg
    assert ", ".join(KEYS) in msg and "off, on" in msg


def test_spec_fields_are_checked_on_construction():
    with pytest.raises(ConfigError, match="pos_sigma_m=-1"):
        NoiseSpec(pos_sigma_m=-1.0)
    with pytest.raises(ConfigError, match="bias_time_s=0"):
        NoiseSpec(bias_time_s=0.0)
    with pytest.raises(ConfigError, match="name='loud'"):
        NoiseSpec(name="loud")


def test_margins():
    assert estimate_margins_m(OFF) == (0.0, 0.0)
    s, b, tau = ON.pos_sigma_m, ON.pos_bias_m, ON.bias_time_s
    obstacle, pair = estimate_margins_m(ON)
    assert obstacle == pytest.approx(3 * math.sqrt(2 * s**2 + 2 * b**2 * (1 - math.exp(-MEMORY_AGE_S / tau))))
    assert pair == pytest.approx(3 * math.sqrt(2 * (s**2 + b**2)))
    assert obstacle == pytest.approx(0.1188, abs=1e-4) and pair == pytest.approx(0.2285, abs=1e-4)
    assert own_estimate_margin_m(OFF) == 0.0
    assert own_estimate_margin_m(ON) == pytest.approx(3 * math.hypot(s, b)) == pytest.approx(0.1616, abs=1e-4)


# -- the state estimate ----------------------------------------------------------------------------

N_UAV, DT_S = 100, 1.0


def errors(spec: NoiseSpec, seed: int, ticks: int) -> tuple[np.ndarray, np.ndarray]:
    """(ticks, n, 2) position [m] and velocity [m/s] errors at t = tick * DT_S, truth not zero."""
    rng = np.random.default_rng(99)
    pos, vel = rng.uniform(-50, 50, (N_UAV, 2)), rng.uniform(-2, 2, (N_UAV, 2))
    sn = StateNoise(spec, N_UAV, seed)
    out = [sn.estimate(k, k * DT_S, pos, vel) for k in range(ticks)]
    return np.stack([p - pos for p, _ in out]), np.stack([v - vel for _, v in out])


def test_white_noise_std_matches_the_spec():
    for field in ("pos_sigma_m", "vel_sigma_mps"):
        spec = dataclasses.replace(OFF, name="custom", **{field: 0.1})
        pos_err, vel_err = errors(spec, seed=1, ticks=300)
        err, other = (pos_err, vel_err) if field == "pos_sigma_m" else (vel_err, pos_err)
        assert np.all(other == 0.0)
        for axis in (0, 1):  # 30000 samples each: the std's sampling error is 0.4 %
            assert err[..., axis].std() == pytest.approx(0.1, rel=0.05)
            assert abs(err[..., axis].mean()) < 0.005
        lag1 = np.mean(err[1:] * err[:-1]) / np.mean(err * err)
        assert abs(lag1) < 0.03  # white: fresh every tick


def test_bias_std_autocorrelation_and_mean_match_the_spec():
    spec = dataclasses.replace(OFF, name="custom", pos_bias_m=0.05, vel_bias_mps=0.01, bias_time_s=60.0)
    pos_err, vel_err = errors(spec, seed=2, ticks=1200)  # 20 correlation times, 200 series each
    for err, sigma in ((pos_err, 0.05), (vel_err, 0.01)):
        assert err.std() == pytest.approx(sigma, rel=0.05)  # seeds 0-19: within 1.2 %
        assert abs(err.mean()) < 0.1 * sigma
        series = err.reshape(len(err), -1)
        lag = int(spec.bias_time_s / DT_S)
        rho = np.mean(series[lag:] * series[:-lag]) / np.mean(series * series)
        assert rho == pytest.approx(math.exp(-1.0), abs=0.05)  # seeds 0-19: 0.349-0.389
        lag1 = np.mean(series[1:] * series[:-1]) / np.mean(series * series)
        assert lag1 == pytest.approx(math.exp(-DT_S / spec.bias_time_s), abs=0.02)
    # position and velocity biases, and the UAVs, are independent
    assert abs(np.corrcoef(pos_err[..., 0].ravel(), vel_err[..., 0].ravel())[0, 1]) < 0.1
    assert abs(np.corrcoef(pos_err[:, 0, 0], pos_err[:, 1, 0])[0, 1]) < 0.9


def test_on_error_is_bias_plus_white():
    pos_err, vel_err = errors(ON, seed=3, ticks=600)
    assert pos_err.std() == pytest.approx(math.hypot(ON.pos_sigma_m, ON.pos_bias_m), rel=0.15)
    assert vel_err.std() == pytest.approx(math.hypot(ON.vel_sigma_mps, ON.vel_bias_mps), rel=0.15)
    sn = StateNoise(ON, N_UAV, 3)
    white = pos_err[10] - sn.bias(10 * DT_S)[0]
    assert white.std() == pytest.approx(ON.pos_sigma_m, rel=0.2)


def test_the_own_margin_covers_the_estimate_error_along_a_direction():
    """What the planners' hold takes off eps_goal (agents.planners.hold_radius_m): the error along
    the way to the slot stays within it as a 3-sigma bound does (0.27 % beyond, for a Gaussian)."""
    pos_err, _ = errors(ON, seed=4, ticks=600)  # 120000 samples an axis
    beyond = np.mean(np.abs(pos_err) > own_estimate_margin_m(ON))
    assert 0.0005 < beyond < 0.01


def test_off_returns_the_inputs_values():
    rng = np.random.default_rng(5)
    pos, vel = rng.normal(size=(4, 2)), rng.normal(size=(4, 2))
    p, v = StateNoise(OFF, 4, 0).estimate(7, 0.7, pos, vel)
    assert np.array_equal(p, pos) and np.array_equal(v, vel)
    assert p is not pos and v is not vel


def test_estimate_is_a_pure_function_of_its_arguments():
    rng = np.random.default_rng(6)
    pos, vel = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    a, b = StateNoise(ON, 5, 11), StateNoise(ON, 5, 11)
    forward = [a.estimate(k, 0.1 * k, pos, vel) for k in range(20)]
    backward = [b.estimate(k, 0.1 * k, pos, vel) for k in reversed(range(20))][::-1]
    for (p1, v1), (p2, v2) in zip(forward, backward, strict=True):
        assert p1.tobytes() == p2.tobytes() and v1.tobytes() == v2.tobytes()
    p_seed, _ = StateNoise(ON, 5, 12).estimate(3, 0.3, pos, vel)
    p_tick, _ = a.estimate(4, 0.3, pos, vel)
    p_time, _ = a.estimate(3, 0.4, pos, vel)
    assert all(not np.array_equal(forward[3][0], p) for p in (p_seed, p_tick, p_time))


def test_a_separate_process_gets_the_same_bits():
    code = ("import numpy as np; from swarm.core.noise import ON; from world.noise import StateNoise, noisy_depth; "
            "p, v = StateNoise(ON, 3, 21).estimate(40, 4.0, np.ones((3, 2)), np.zeros((3, 2))); "
            "d = noisy_depth(np.full((8, 8), 3000, np.uint16), ON, 21, 40, 2); "
            "print((p.tobytes() + v.tobytes() + d.tobytes()).hex())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    p, v = StateNoise(ON, 3, 21).estimate(40, 4.0, np.ones((3, 2)), np.zeros((3, 2)))
    d = noisy_depth(np.full((8, 8), 3000, np.uint16), ON, 21, 40, 2)
    assert out == (p.tobytes() + v.tobytes() + d.tobytes()).hex()


def test_estimate_rejects_the_wrong_shape():
    with pytest.raises(ValueError, match=r"n=3"):
        StateNoise(ON, 3, 0).estimate(0, 0.0, np.zeros((2, 2)), np.zeros((2, 2)))


# -- depth -----------------------------------------------------------------------------------------

SIDE = 512  # 262144 pixels a frame


@pytest.mark.parametrize("depth_mm", [1000, 2000, 4000, 6000])
def test_depth_noise_std_matches_sigma_of_z(depth_mm):
    spec = dataclasses.replace(ON, name="custom", depth_dropout=0.0)
    z_m = depth_mm / 1000
    sigma_mm = 1000 * (spec.depth_sigma0_m + spec.depth_k_per_m * z_m**2)
    out = noisy_depth(np.full((SIDE, SIDE), depth_mm, np.uint16), spec, 1, 2, 3)
    err = out.astype(float) - depth_mm
    assert err.std() == pytest.approx(math.sqrt(sigma_mm**2 + 1 / 12), rel=0.05)  # + the mm rounding
    assert abs(err.mean()) < 0.05 * sigma_mm


def test_dropout_zeros_clipping_and_read_only():
    depth = np.full((SIDE, SIDE), 4000, np.uint16)
    depth[:, :100] = 0  # no return
    depth[:10, 100:] = 1  # nearer than the noise: clipped up to 1 mm, still a return
    depth[10:20, 100:] = 65000  # far: clipped below 65535, never wrapped
    out = noisy_depth(depth, ON, 7, 8, 9)
    assert out.dtype == np.uint16 and out.shape == depth.shape and not out.flags.writeable
    assert np.all(out[:, :100] == 0)
    returns = depth > 0
    dropped = np.mean(out[returns] == 0)
    assert dropped == pytest.approx(ON.depth_dropout, abs=0.001)  # binomial std 0.0002
    kept = out[10:20, 100:][out[10:20, 100:] > 0]
    assert kept.min() > 50000 and np.any(kept == 65535)
    assert set(np.unique(out[:10, 100:])) <= set(range(0, 10))


def test_depth_is_a_pure_function_and_off_is_identity():
    depth = np.random.default_rng(0).integers(0, 8000, (64, 64)).astype(np.uint16)
    assert noisy_depth(depth, OFF, 1, 2, 3) is depth
    a = noisy_depth(depth, ON, 1, 2, 3)
    assert np.array_equal(a, noisy_depth(depth.copy(), ON, 1, 2, 3))
    assert np.all(a[depth == 0] == 0)
    for args in ((9, 2, 3), (1, 9, 3), (1, 2, 9)):
        assert not np.array_equal(a, noisy_depth(depth, ON, *args))


# -- perception of a box through the "on" depth noise ---------------------------------------------

def box_view(face_m: float, box_yaw: float) -> tuple[object, np.ndarray, np.ndarray]:
    """(camera frame, true footprint, eye) of a 3 x 2 m box straight ahead of a UAV at the
    origin heading 0.4 rad, its nearest face `face_m` from the eye, rotated `box_yaw` [rad]."""
    yaw_m = 0.4
    unit = np.array([math.cos(yaw_m), math.sin(yaw_m)])
    eye = (WorldParams().r_uav_m + CAM_FORWARD_OFFSET_M) * unit
    lo, hi = face_m, face_m + 3.0  # bisect the centre's distance
    for _ in range(40):
        mid = (lo + hi) / 2
        truth = box_polygon(tuple(eye + mid * unit), (3.0, 2.0), box_yaw)
        lo, hi = (mid, hi) if polygon_distance(eye, truth)[0] < face_m else (lo, mid)
    cx, cy = (float(v) for v in eye + mid * unit)
    text = (f"altitude = 3.0\nstarts = [[0.0, 0.0]]\ntargets = [[500.0, 500.0]]\n[[obstacles]]\n"
            f'shape = "box"\nx = {cx!r}\ny = {cy!r}\nsize = [3.0, 2.0, 8.0]\nyaw = {box_yaw!r}\n')
    with WorldSim(scenario.parse(text, "box.toml"), WorldParams()) as w:
        w.set_kin(0, Kin((0.0, 0.0), (0.0, 0.0), yaw_m))
        return camera_msg(Header("r", "world", 1, 0, 0.0), 0, w.render(0)), truth, eye


def polygon_cover(cam, depth_mm: np.ndarray, truth: np.ndarray, eye: np.ndarray) -> tuple[np.ndarray, float]:
    """(how far each point of the faces turned to the eye lies outside the perceived polygon,
    the eye's distance to the polygon) [m]."""
    (o,) = perceive(dataclasses.replace(cam, depth_mm=depth_mm), PlannerParams(), frozenset())
    assert o.hull_xy is not None, "not flat-faced"
    faces = [a + t * (b - a) for a, b in zip(truth, np.roll(truth, -1, axis=0))
             if np.array([b[1] - a[1], a[0] - b[0]]) @ (eye - (a + b) / 2) > 0 for t in np.linspace(0.0, 1.0, 11)]
    return np.array([polygon_distance(q, o.hull_xy)[0] for q in faces]), polygon_distance(eye, o.hull_xy)[0]


@pytest.mark.parametrize("box_yaw", [0.4, 0.75], ids=["one-face", "two-faces"])
@pytest.mark.parametrize("face_m", [2.5, 3.5])
def test_a_box_stays_flat_faced_and_covered_under_on_depth_noise(face_m, box_yaw):
    """At 2-4 m sigma(z) is 0.5-1 cm against flat_rms_max_m 2 cm (measured: the two-line RMS
    at most 1.1 cm at 3 m, 1.7 cm at 4 m). Against the noiseless frame, the polygon must not
    uncover any point of a seen face, nor be farther from the camera (noise pulls it nearer).
    (A face seen at a grazing angle is missed near its far end in the noiseless frame too.)"""
    cam, truth, eye = box_view(face_m, box_yaw)
    clean, clean_dist = polygon_cover(cam, cam.depth_mm, truth, eye)
    for tick in range(3):
        noisy, noisy_dist = polygon_cover(cam, noisy_depth(cam.depth_mm, ON, 5, tick, 0), truth, eye)
        assert np.all(noisy <= np.maximum(clean, 0.0) + 0.005), (tick, noisy - clean)
        assert noisy_dist <= clean_dist + 0.005
