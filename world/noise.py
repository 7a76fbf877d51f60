"""The world's sensing-noise generators: what a UAV believes its state is, and what its depth
camera returns. Both are pure functions of their arguments (seed, tick, time), with no state
advanced between calls, so a resumed world and two separate processes agree bit for bit.

Random streams: numpy SeedSequence pads an entropy list with zeros ([s, a] and [s, a, 0] seed
the same generator), so each use has its own constant in the second place. Another noise source
in the world (wind) must use a constant of its own.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.core.noise import NoiseSpec

STREAM_STATE = 0x6E6F6973  # white state noise: [seed, STREAM_STATE, tick]
STREAM_BIAS = 0x62696173  # the biases' frequencies and phases: [seed, STREAM_BIAS], once
STREAM_DEPTH = 0x64707468  # depth noise: [seed, STREAM_DEPTH, tick, uav_id]
BIAS_BINS = 20  # cosines per bias component: 4 per decade of 2 pi f tau over 10^-2.5 .. 10^2.5
_BIN_ANGLES = np.arctan(np.logspace(-2.5, 2.5, BIAS_BINS + 1))  # atan(2 pi f tau) at the bin edges


class StateNoise:
    """Estimated positions and velocities of `n` UAVs: truth + bias(t) + white noise.

    Each bias component (position x, y and velocity x, y of each UAV, independent) is a sum of
    BIAS_BINS cosines b(t) = sum_k a_k cos(2 pi f_k t + phi_k) (the spectral representation of a
    stationary process). Its target is the first-order Gauss-Markov process of std sigma and
    correlation time tau: autocorrelation sigma^2 exp(-|lag| / tau), one-sided PSD
    S(f) = 4 sigma^2 tau / (1 + (2 pi f tau)^2). Bin k, between x = 2 pi f tau = x_k and x_k+1
    (log-spaced), holds the share P_k = (2/pi)(atan x_k+1 - atan x_k) of the variance
    (renormalised to sum 1: the band misses 0.4 %), so a_k = sigma sqrt(2 P_k); f_k is drawn in
    its bin with density proportional to S (so the mean over seeds of b(t) b(t + lag) is the
    target's autocorrelation over the bins' band) and phi_k uniformly in [0, 2 pi), once, from
    the seed. Over seeds, the variance of b(t) is sigma^2 at every t.
    """

    def __init__(self, spec: NoiseSpec, n: int, seed: int):
        self._spec, self._n, self._seed = spec, n, seed
        share = np.diff(_BIN_ANGLES)
        share /= share.sum()
        rng = np.random.default_rng([seed, STREAM_BIAS])
        shape = (2, n, 2, BIAS_BINS)  # (position | velocity, UAV, axis, bin)
        # S's cumulative is atan(x): a uniform draw in atan inverts it within the bin
        angle = _BIN_ANGLES[:-1] + rng.random(shape) * np.diff(_BIN_ANGLES)
        self._omega = np.tan(angle) / spec.bias_time_s  # 2 pi f_k [rad/s]
        self._phase = rng.random(shape) * (2.0 * math.pi)  # [rad]
        sigma = np.array([spec.pos_bias_m, spec.vel_bias_mps])[:, None, None, None]
        self._amp = sigma * np.sqrt(2.0 * share)  # [m] and [m/s]
        self._white = np.array([spec.pos_sigma_m, spec.vel_sigma_mps])[:, None, None]

    def bias(self, t_s: float) -> np.ndarray:
        """(2, n, 2): the position bias [m] and the velocity bias [m/s] at time `t_s` [s],
        world frame, per UAV and axis."""
        return np.einsum("qiak,qiak->qia", self._amp, np.cos(self._omega * t_s + self._phase))

    def estimate(self, tick: int, t_s: float, pos_xy: np.ndarray,
                 vel_xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(estimated positions [m], estimated velocities [m/s]), each (n, 2) world frame, of
        the true `pos_xy` and `vel_xy` at `tick`, time `t_s` [s]. New arrays; with the spec off
        their values are the inputs' exactly."""
        pos_xy, vel_xy = np.asarray(pos_xy, dtype=float), np.asarray(vel_xy, dtype=float)
        if pos_xy.shape != (self._n, 2) or vel_xy.shape != (self._n, 2):
            raise ValueError(f"StateNoise for n={self._n} got positions {pos_xy.shape}, "
                             f"velocities {vel_xy.shape}; pass ({self._n}, 2) arrays")
        if not self._spec.enabled:
            return pos_xy.copy(), vel_xy.copy()
        white = np.random.default_rng([self._seed, STREAM_STATE, tick]).standard_normal((2, self._n, 2))
        error = self.bias(t_s) + self._white * white
        return pos_xy + error[0], vel_xy + error[1]


def noisy_depth(depth_mm: np.ndarray, spec: NoiseSpec, seed: int, tick: int, uav_id: int) -> np.ndarray:
    """The depth image (H, W) uint16 [mm] UAV `uav_id`'s camera returns at `tick`, read-only:
    each return at true depth z gets Gaussian noise of std sigma(z) = depth_sigma0_m +
    depth_k_per_m z^2 along the optical axis, rounded to mm and clipped to [1, 65535] (it stays a
    return); then a fraction depth_dropout of the pixels become 0 (no return). Pixels at 0 stay
    0. With the spec off, `depth_mm` itself."""
    if not spec.enabled:
        return depth_mm
    rng = np.random.default_rng([seed, STREAM_DEPTH, tick, uav_id])
    z_mm = depth_mm.astype(float)
    noisy = rng.standard_normal(z_mm.shape)  # then in place: a quarter less time than new arrays
    noisy *= z_mm * z_mm * (spec.depth_k_per_m * 1e-3) + spec.depth_sigma0_m * 1e3  # sigma(z) [mm]
    noisy += z_mm
    np.clip(np.rint(noisy, out=noisy), 1.0, 65535.0, out=noisy)
    out = noisy.astype(np.uint16)
    out[(depth_mm == 0) | (rng.random(z_mm.shape) < spec.depth_dropout)] = 0
    out.flags.writeable = False
    return out
