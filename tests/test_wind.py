"""The wind model: --wind parsing, the Dryden numbers, and WindField's statistics and determinism."""

import math

import numpy as np
import pytest

from swarm.core.errors import ConfigError
from swarm.core.wind import (
    GUSTS,
    WIND_PRESETS,
    WindSpec,
    dryden_cdf,
    dryden_params,
    dryden_psd,
    parse_wind,
)
from world.wind import WindField

ALTITUDE_M = 1.5  # the UAVs' altitude, below the model's 10 ft: clamped to it


def test_presets():
    assert {k: (s.speed_mps, s.dir_deg, s.turbulence, s.gusts) for k, s in WIND_PRESETS.items()} == {
        "calm": (0.0, 270.0, "none", False), "light": (5.0, 270.0, "light", False),
        "moderate": (8.0, 270.0, "moderate", True), "severe": (12.0, 270.0, "severe", True)}
    for name, spec in WIND_PRESETS.items():
        assert parse_wind(name) is spec and spec.label() == name and spec.name == name
    assert WIND_PRESETS["moderate"].to_json() == {"name": "moderate", "speed_mps": 8.0,
                                                  "dir_deg": 270.0, "turbulence": "moderate",
                                                  "gusts": True}


@pytest.mark.parametrize("dir_deg,towards", [(270, (1, 0)), (90, (-1, 0)), (0, (0, -1)), (180, (0, 1))])
def test_the_mean_wind_blows_away_from_dir(dir_deg, towards):
    x, y = WindSpec(2.0, dir_deg, "none", False).mean_xy_mps()
    assert (x, y) == pytest.approx((2 * towards[0], 2 * towards[1]), abs=1e-12)


def test_spec_parsing_and_labels():
    spec = parse_wind(" speed=6, dir=90,turbulence=moderate,gusts=on ")
    assert spec == WindSpec(6.0, 90.0, "moderate", True, "custom")
    assert spec.label() == "speed=6,dir=90,turbulence=moderate,gusts=on"
    assert parse_wind(spec.label()) == spec
    assert parse_wind("speed=3.5") == WindSpec(3.5, 270.0, "none", False)
    assert parse_wind("turbulence=light").label() == "speed=0,dir=270,turbulence=light,gusts=off"


@pytest.mark.parametrize("text,needles", [
    ("speed=x", ["'speed=x'", "speed must be a number in m/s, e.g. speed=6"]),
    ("speed=-1", ["speed=-1.0", "from 0 to 30 m/s"]),
    ("speed=31", ["speed=31.0", "from 0 to 30 m/s"]),
    ("speed=nan", ["speed=nan", "from 0 to 30 m/s"]),
    ("dir=east", ["dir must be a number in degrees, e.g. dir=270"]),
    ("dir=400", ["dir=400.0", "from 0 to 360 degrees"]),
    ("turbulence=wild", ["turbulence='wild'", "none|light|moderate|severe"]),
    ("gusts=yes", ["gusts='yes'", "choose on or off"]),
    ("colour=red", ["unknown key 'colour'", "speed, dir, turbulence, gusts"]),
    ("stormy", ["'stormy' is not a preset", "calm, light, moderate, severe", "speed=6,dir=90"]),
    ("speed=1,speed=2", ["speed is given twice"]),
    ("", ["is not a preset", "calm, light, moderate, severe"]),
])
def test_bad_specs_say_what_and_how_in_one_line(text, needles):
    with pytest.raises(ConfigError) as e:
        parse_wind(text)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"--wind {text!r}: ")
    for needle in needles:
        assert needle in msg


@pytest.mark.parametrize("level,sigma_uv_mps,sigma_w_mps", [
    # at h = 10 ft: sigma_w = 0.1 W20 [kt] * 0.514444; sigma_u = sigma_w / 0.18523^0.4 = sigma_w / 0.50943
    ("light", 1.51476, 0.771666), ("moderate", 3.02953, 1.543332), ("severe", 4.54429, 2.314998)])
def test_dryden_params_at_10_ft(level, sigma_uv_mps, sigma_w_mps):
    # L_w = 10 ft = 3.048 m; L_u = 10 ft / 0.18523^1.2 = 10 / 0.132207 ft = 23.0548 m
    for altitude_m in (3.048, ALTITUDE_M, 0.0):  # below 10 ft it is clamped to 10 ft
        sigmas, lengths = dryden_params(level, altitude_m)
        assert sigmas == pytest.approx((sigma_uv_mps, sigma_uv_mps, sigma_w_mps), rel=1e-5)
        assert lengths == pytest.approx((23.0548, 23.0548, 3.048), rel=1e-5)
    assert dryden_params("none", ALTITUDE_M)[0] == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_psds_integrate_to_sigma_squared_and_the_cdf_is_their_integral(axis):
    sigma, length, speed = 2.0, 23.0, 8.0
    w = np.geomspace(1e-8, 1e8, 400_001)
    psd = dryden_psd(axis, w, sigma, length, speed)
    assert np.trapezoid(psd, w) == pytest.approx(sigma**2, rel=1e-5)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (psd[1:] + psd[:-1]) * np.diff(w))])
    x = length * w / speed
    pick = (x > 1e-3) & (x < 1e3)
    assert np.allclose(sigma**2 * dryden_cdf(axis, x[pick]), cum[pick], rtol=1e-4)


def test_calm_is_exactly_zero_and_no_turbulence_is_exactly_the_mean():
    calm = WindField(WIND_PRESETS["calm"], 7, 0, ALTITUDE_M)
    steady = WindField(parse_wind("speed=6,dir=90"), 7, 0, ALTITUDE_M)
    mx, my = steady.spec.mean_xy_mps()  # (-6, -3.7e-16): cos(90 deg) in floating point
    for t in (0.0, 0.1, 13.7, 999.9):
        assert calm.at(t).shape == (7, 3) and not calm.at(t).any()
        assert np.array_equal(steady.at(t), np.tile([mx, my, 0.0], (7, 1)))
    with pytest.raises(ValueError, match="defined for 0 to"):
        calm.at(-1.0)


# One long realisation shared by the statistics tests: moderate turbulence without gusts, from
# 30 deg (so the wind axes are not the world's), 32 UAVs sampled at 10 Hz for 3200 s.
SPEC = parse_wind("speed=8,dir=30,turbulence=moderate")
N_UAV, FS_HZ, DURATION_S = 32, 10.0, 3200.0


@pytest.fixture(scope="module")
def realisation():
    """The turbulence (N_UAV, 3, samples) on the wind axes u, v, w [m/s]."""
    field = WindField(SPEC, N_UAV, 11, ALTITUDE_M)
    enu = np.array([field.at(t) for t in np.arange(0.0, DURATION_S, 1.0 / FS_HZ)])
    mx, my = SPEC.mean_xy_mps()
    ux, uy = mx / SPEC.speed_mps, my / SPEC.speed_mps
    ex, ey = enu[..., 0] - mx, enu[..., 1] - my
    return np.stack([ux * ex + uy * ey, -uy * ex + ux * ey, enu[..., 2]]).transpose(2, 0, 1)


def test_the_long_run_mean_is_the_mean_wind(realisation):
    # For a spectrum flat down to 0 the standard error of u's mean over 32 UAVs and 3200 s would
    # be sqrt(2 sigma_u^2 L_u / (V T) / 32) = 0.023 m/s; the bins start at 0.0035 rad/s, which
    # makes it smaller (measured: < 0.008 m/s for seeds 1, 2 and 11).
    mean = realisation.mean(axis=(0, 2))
    assert np.all(np.abs(mean) < 0.05), mean


def test_the_variance_is_sigma_squared(realisation):
    # Expected: 98.7 % of sigma^2 (the bins leave out the spectrum's tails); measured 98.5 to
    # 99.0 % for seeds 1, 2 and 11.
    sigmas, _ = dryden_params(SPEC.turbulence, ALTITUDE_M)
    ratio = realisation.var(axis=2).mean(axis=0) / np.square(sigmas)
    assert np.all(np.abs(ratio - 1.0) < 0.05), ratio


def welch_psd(x, fs_hz, nseg):
    """One-sided PSD [(m/s)^2/(rad/s)] of the rows of `x`, Hann-windowed segments of `nseg`
    samples overlapping by half, averaged over segments and rows; and omega [rad/s]."""
    window = np.hanning(nseg)
    starts = range(0, x.shape[-1] - nseg + 1, nseg // 2)
    segs = np.stack([x[..., s:s + nseg] for s in starts], axis=-2)
    segs = (segs - segs.mean(axis=-1, keepdims=True)) * window
    p = np.abs(np.fft.rfft(segs, axis=-1)) ** 2 / (fs_hz * np.sum(window**2))
    p[..., 1:-1] *= 2.0  # one-sided: the negative frequencies folded in
    p = p.reshape(-1, p.shape[-1]).mean(axis=0)
    return p / (2.0 * math.pi), 2.0 * math.pi * np.fft.rfftfreq(nseg, 1.0 / fs_hz)


BANDS_RAD_S = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0)  # resolved (2 pi / 205 s = 0.03 rad/s) and well
# below the 31 rad/s Nyquist, where the w content above it that aliases adds < 3 %


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_the_spectrum_is_drydens(realisation, axis):
    sigmas, lengths = dryden_params(SPEC.turbulence, ALTITUDE_M)
    psd, omega = welch_psd(realisation[:, axis], FS_HZ, 2048)
    speed = SPEC.speed_mps
    errors = []
    for lo, hi in zip(BANDS_RAD_S[:-1], BANDS_RAD_S[1:]):
        pick = (omega >= lo) & (omega < hi)
        x_lo, x_hi = lengths[axis] * lo / speed, lengths[axis] * hi / speed
        expected = sigmas[axis] ** 2 * (dryden_cdf(axis, x_hi) - dryden_cdf(axis, x_lo)) / (hi - lo)
        errors.append(psd[pick].mean() / expected - 1.0)
    assert np.all(np.abs(errors) < 0.15), np.round(errors, 3)  # measured: within 6 % (seeds 1, 2, 11)


def test_the_same_arguments_give_the_same_wind_and_the_order_of_calls_does_not_matter():
    spec = WIND_PRESETS["severe"]
    a, b = WindField(spec, 5, 3, ALTITUDE_M), WindField(spec, 5, 3, ALTITUDE_M)
    ts = np.random.default_rng(0).uniform(0.0, 3000.0, 200)
    forward = [a.at(t) for t in ts]
    backward = [b.at(t) for t in ts[::-1]][::-1]
    assert all(np.array_equal(f, g) for f, g in zip(forward, backward))
    assert all(np.array_equal(f, a.at(t)) for f, t in zip(forward, ts))  # asked again, later
    other = WindField(spec, 5, 4, ALTITUDE_M)
    assert not any(np.array_equal(f, other.at(t)) for f, t in zip(forward, ts))
    # UAV i's turbulence depends on (seed, i), not on how many UAVs there are
    assert np.array_equal(WindField(spec, 3, 3, ALTITUDE_M).at(ts[0]), forward[0][:3])


@pytest.mark.parametrize("level", ["light", "moderate", "severe"])
def test_gusts_have_the_levels_amplitude_duration_direction_and_rate(level):
    g = GUSTS[level]
    on = WindField(parse_wind(f"speed=8,dir=30,turbulence={level},gusts=on"), 2, 5, ALTITUDE_M)
    off = WindField(parse_wind(f"speed=8,dir=30,turbulence={level},gusts=off"), 2, 5, ALTITUDE_M)
    dt_s, ts = 0.05, np.arange(0.0, 1200.0, 0.05)
    gust = np.array([on.at(t) - off.at(t) for t in ts])  # the turbulence is the same in both
    assert np.allclose(gust[:, 0], gust[:, 1], atol=1e-9)  # one gust for the whole swarm
    assert np.allclose(gust[..., 2], 0.0, atol=1e-9)  # horizontal
    speed = np.hypot(gust[:, 0, 0], gust[:, 0, 1])
    active = speed > 1e-6
    edges = np.flatnonzero(np.diff(np.concatenate([[0], active.astype(int), [0]])))
    runs = list(zip(edges[::2], edges[1::2]))  # [start, stop) of each stretch with a gust
    assert len(runs) > 20
    peaks = []
    mx, my = on.spec.mean_xy_mps()
    to_deg = math.degrees(math.atan2(my, mx))  # the way the mean wind blows
    for start, stop in runs:
        length_s = (stop - start) * dt_s
        assert length_s >= g.duration_s - 2 * dt_s  # every gust lasts its duration
        peak = start + int(np.argmax(speed[start:stop]))
        bearing = math.degrees(math.atan2(gust[peak, 0, 1], gust[peak, 0, 0]))
        assert abs((bearing - to_deg + 180.0) % 360.0 - 180.0) <= g.spread_deg + 1e-6
        if length_s <= g.duration_s + dt_s:  # one gust, or (rarely) two with onsets < dt apart
            peaks.append(speed[peak] / g.amplitude_mps)
            assert abs(peak - (start + stop - 1) / 2) <= 1  # 1-cosine: the peak halfway
    assert len(peaks) >= 10 and min(peaks) >= 0.99  # sampled within dt/2 of the peak
    assert 0.99 <= np.median(peaks) <= 1.0 + 1e-9  # most are alone: the peak is the amplitude
    # time with a gust blowing: 1 - exp(-T / interval) for Poisson onsets (22 % at moderate);
    # ~100 gusts in 1200 s give a ~10 % standard error (measured: within 2 %)
    expected = 1.0 - math.exp(-g.duration_s / g.mean_interval_s)
    assert active.mean() == pytest.approx(expected, rel=0.25)
    steady = WindField(parse_wind("speed=8,dir=30,gusts=off"), 2, 5, ALTITUDE_M)
    assert all(np.array_equal(steady.at(t), steady.at(0.0)) for t in ts[::100])  # no gusts
