"""The wind each UAV feels: a pure function of simulated time, drawn once from a seed.

`WindField.at(t_s)` is mean wind + Dryden turbulence + 1-cosine gusts (swarm/core/wind.py has
the numbers and their sources), in the world frame (x east, y north, z up) [m/s]. Nothing
changes after construction, so a world resumed from a checkpoint, or a second process built
from the same (spec, n, seed, altitude_m), gets bit-identical values at the same t.

Turbulence, by the spectral representation method (Shinozuka & Deodatis 1991): per UAV and axis
    u(t) = sum_k sqrt(2 * integral over bin k of Phi(omega) d omega) * cos(omega_k t + phi_k)
over K bins log-spaced in the reduced frequency x = L omega / V from X_MIN to X_MAX, omega_k
uniform inside its bin and phi_k uniform in [0, 2 pi), so the realisation does not repeat. Each
bin's amplitude carries its exact share of sigma^2 (dryden_cdf); the bins hold 98.7 % of it
(the tails below X_MIN and above X_MAX are left out). V = max(speed, 1 m/s) converts the spatial
scales into time (Taylor's frozen turbulence; a hovering UAV in calm air still sees eddies pass
at walking pace). Each UAV draws its own frequencies and phases: spatially independent
turbulence, which is conservative for the separation between UAVs. Note that at the 0.1 s tick
(Nyquist 31 rad/s) the bins above that alias when sampled.

Gusts: one schedule for the whole swarm (a gust is larger than the swarm), drawn up to
WIND_HORIZON_S: Poisson onsets, each gust horizontal with the level's amplitude and duration
and a direction within +-spread of the mean wind's.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.core.wind import GUSTS, WindSpec, dryden_cdf, dryden_params

STREAM_WIND = 0x57494E44  # "WIND": keeps the wind's random draws apart from other seeded noise
N_BINS = 64  # K, cosines per UAV and axis (16 a decade)
X_MIN, X_MAX = 0.01, 100.0  # the reduced-frequency range L omega / V the bins cover
MIN_AIRSPEED_MPS = 1.0  # V for Taylor's hypothesis is max(wind speed, this)
WIND_HORIZON_S = 36000.0  # at() answers for 0 <= t_s <= this (the gusts are drawn up to it)


class WindField:
    """The wind [m/s] at each of `n` UAVs flying at `altitude_m` [m] under `spec`, from `seed`."""

    def __init__(self, spec: WindSpec, n: int, seed: int, altitude_m: float):
        self.spec, self.n = spec, n
        d = math.radians(spec.dir_deg)
        self._u_xy = (-math.sin(d), -math.cos(d))  # unit vector the wind blows towards (u axis)
        mx, my = spec.mean_xy_mps()
        self._mean = np.array([mx, my, 0.0])
        self._freq_hz = None
        if spec.turbulence != "none":
            sigmas, lengths = dryden_params(spec.turbulence, altitude_m)
            airspeed_mps = max(spec.speed_mps, MIN_AIRSPEED_MPS)
            x_edges = np.geomspace(X_MIN, X_MAX, N_BINS + 1)
            lo = np.array([x_edges[:-1] * airspeed_mps / L for L in lengths])  # (3, K) [rad/s]
            hi = np.array([x_edges[1:] * airspeed_mps / L for L in lengths])
            share = np.array([dryden_cdf(a, x_edges[1:]) - dryden_cdf(a, x_edges[:-1])
                              for a in range(3)])
            amp = np.sqrt(2.0 * share) * np.array(sigmas)[:, None]
            self._amp = amp.astype(np.float32)  # (3, K) [m/s]
            draws = [np.random.default_rng([seed, STREAM_WIND, 0, i]).random((2, 3, N_BINS))
                     for i in range(n)]  # UAV i's turbulence depends on (seed, i) only
            r = np.array(draws).reshape(n, 2, 3, N_BINS)
            self._freq_hz = (lo + (hi - lo) * r[:, 0]) / (2.0 * math.pi)  # (n, 3, K) omega_k/2pi
            self._phase_cyc = r[:, 1]  # (n, 3, K) phi_k / 2pi
        self._onsets = np.empty(0)
        if spec.gusts:
            g = GUSTS[spec.turbulence]
            rng = np.random.default_rng([seed, STREAM_WIND, 1])
            self._onsets = np.sort(rng.uniform(0.0, WIND_HORIZON_S,
                                               rng.poisson(WIND_HORIZON_S / g.mean_interval_s)))
            yaw = math.atan2(self._u_xy[1], self._u_xy[0]) + np.radians(
                rng.uniform(-g.spread_deg, g.spread_deg, self._onsets.size))
            self._gust_xy = g.amplitude_mps * np.stack([np.cos(yaw), np.sin(yaw)], axis=1)
            self._gust_s = g.duration_s

    def at(self, t_s: float) -> np.ndarray:
        """The wind velocity (n, 3) [m/s, ENU] at each UAV at sim time `t_s` [s]."""
        if not 0.0 <= t_s <= WIND_HORIZON_S:
            raise ValueError(f"wind asked at t={t_s!r} s; it is defined for 0 to {WIND_HORIZON_S:g} s")
        out = np.tile(self._mean, (self.n, 1))
        if self._freq_hz is not None:
            c = self._freq_hz * t_s
            c += self._phase_cyc  # the angles in cycles (n, 3, K)
            c -= np.rint(c)  # reduced, in float64, to [-0.5, 0.5] cycles
            c *= 2.0 * math.pi
            # numpy's float32 cos is SIMD, 15x faster here than libm's float64 one; with the angle
            # reduced first the sum stays within 3e-6 m/s of the float64 one (measured, severe)
            uvw = np.einsum("ijk,jk->ij", np.cos(c.astype(np.float32)), self._amp)  # (n, 3) [m/s]
            ux, uy = self._u_xy  # u along the wind, v 90 deg counter-clockwise from it
            out[:, 0] += ux * uvw[:, 0] - uy * uvw[:, 1]
            out[:, 1] += uy * uvw[:, 0] + ux * uvw[:, 1]
            out[:, 2] += uvw[:, 2]
        if self._onsets.size:
            i0, i1 = np.searchsorted(self._onsets, [t_s - self._gust_s, t_s], side="right")
            if i1 > i0:
                shape = 0.5 * (1.0 - np.cos(2.0 * math.pi * (t_s - self._onsets[i0:i1]) / self._gust_s))
                out[:, :2] += shape @ self._gust_xy[i0:i1]
        return out
