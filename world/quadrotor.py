"""Rigid-body quadrotors under a cascaded flight controller, integrated in numpy for every UAV at once.

Pure float math, no PyBullet and no randomness: the world server and the in-process evaluator that
feed it the same commands and wind get bitwise identical flights (component-wise numpy only, no
BLAS products whose rounding could depend on the array's size).

The vehicle (swarm/core/airframe.py), X configuration, body frame x forward, y left, z up:
- rotor i spins at w_i [rad/s] with a first-order lag towards its command (tau_up_s, tau_down_s);
  thrust f_i = k_f w_i^2 along body z, drag torque s_i c_m f_i about it (s_i = +1 CW, -1 CCW);
- rotor drag against the airspeed v_air = v - wind across the rotor axis:
  F_d = -k_d (sum_i w_i) (v_air - (v_air . z_b) z_b);
- m dv/dt = (sum f_i) z_b + F_d - m g e_z;  J dw_b/dt = tau - w_b x J w_b.
Semi-implicit Euler at SUBSTEP_HZ or more; the attitude as a unit quaternion.

The flight controller, in the structure of PX4's multicopter controllers:
1. reference (once per control period dt): the agent's velocity command shaped by the kinematic
   model the agents plan with (world/kinematics.py: the change clipped to a_max dt, the speed to
   v_max), flown as a constant acceleration a_ref over the period; p_ref integrates it; the
   heading reference turns towards the reference velocity at yaw_rate_max;
2. position and velocity (every OUTER_EVERY substeps): v_sp = v_ref + K_p (p_ref - p), altitude held
   by K_z; a_sp = a_ref + K_v (v_sp - v) + K_i int(v_sp - v), horizontally within g tan(tilt_max);
3. attitude: the thrust direction of m (a_sp + g e_z) and the heading give R_d; body rate set-point
   w_d = -K_att e_R, e_R = vee(R_d^T R - R^T R_d) / 2 (K_yaw about z);
4. rates (every substep): tau = J K_rate (w_d - w_b) + w_b x J w_b; the mixer turns the collective
   thrust and the torques into the four rotor thrusts, clipped to what the rotors give.
The reference is kept within LEASH_M of the vehicle (after a large push it restarts from where the
vehicle is, instead of racing back).
"""

from __future__ import annotations

import math

import numpy as np

from swarm.core.airframe import GRAVITY_MPS2, Airframe
from swarm.core.config import WorldParams
from world.kinematics import YAW_MIN_SPEED_MPS, Kin, wrap_angle

SUBSTEP_HZ = 240.0  # the least integration rate [Hz]
OUTER_EVERY = 4  # position and velocity loops run every this many substeps (60 Hz at 240 Hz)
LEASH_M = 1.0  # the reference stays within this of the vehicle [m]
VZ_MAX_MPS = 1.0  # the altitude loop's climb rate limit [m/s]
RATE_MAX_RPS = 3.8  # body rate set-point limit (PX4 MC_ROLLRATE_MAX 220 deg/s) [rad/s]
INT_MAX_MPS2 = 3.0  # velocity integrator limit, as an acceleration [m/s^2]

_S = np.array([-1.0, -1.0, 1.0, 1.0])  # spin: front-right CCW, rear-left CCW, front-left CW, rear-right CW
_RX = np.array([1.0, -1.0, 1.0, -1.0])  # rotor x / (arm / sqrt 2)
_RY = np.array([-1.0, 1.0, 1.0, -1.0])  # rotor y / (arm / sqrt 2)


def _cross(a: tuple, b: tuple) -> tuple:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _dot(a: tuple, b: tuple) -> np.ndarray:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class Quadrotors:
    """Every UAV's rigid body, rotors and flight controller state, as arrays over UAVs."""

    def __init__(self, airframe: Airframe, params: WorldParams, starts_xy, yaws_rad, altitude_m: float,
                 trim_wind_xy: tuple[float, float] = (0.0, 0.0)):
        """`trim_wind_xy`: the steady wind [m/s] the UAVs start trimmed for (velocity integrators
        holding its drag), as a UAV that has hovered in it before the run would be."""
        self.af = af = airframe
        self.p = params
        n = len(starts_xy)
        self.n = n
        self.substeps = max(1, math.ceil(params.dt_s * SUBSTEP_HZ - 1e-9))
        self.h = params.dt_s / self.substeps
        self.z_ref = float(altitude_m)
        a = af.arm_m / math.sqrt(2.0)
        mix = np.array([np.ones(4), a * _RY, -a * _RX, af.torque_per_thrust_m * _S])
        self._unmix = np.linalg.inv(mix)  # (thrust, tau_x, tau_y, tau_z) -> rotor thrusts
        self._rx, self._ry = a * _RX, a * _RY
        self._f_max = af.thrust_coeff_n_per_radps2 * af.max_speed_radps ** 2
        self._j = af.inertia_kgm2
        self._alpha_up = 1.0 - math.exp(-self.h / af.tau_up_s)
        self._alpha_down = 1.0 - math.exp(-self.h / af.tau_down_s)
        self._tan_tilt = math.tan(math.radians(af.tilt_max_deg))

        xy = np.asarray(starts_xy, dtype=np.float64).reshape(n, 2)
        yaw = np.asarray(yaws_rad, dtype=np.float64).reshape(n)
        self.pos = np.column_stack([xy, np.full(n, self.z_ref)])
        self.vel = np.zeros((n, 3))
        self.quat = np.column_stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)])  # w, x, y, z
        self.rate = np.zeros((n, 3))
        self.rotor = np.full((n, 4), af.hover_speed_radps)
        self.p_ref = xy.copy()
        self.v_ref = np.zeros((n, 2))
        self.yaw_ref = yaw.copy()
        self.v_int = np.zeros((n, 3))
        if af.vel_int_gain_per_s2 > 0:
            trim = af.drag_per_mps * np.asarray(trim_wind_xy, dtype=np.float64) / af.vel_int_gain_per_s2
            self.v_int[:, 0], self.v_int[:, 1] = -trim[0], -trim[1]
        self._setpoint = None  # (thrust direction z_d, R_d columns, collective force) from the outer loop

    # -- the state as the world reports it -------------------------------------------------

    def kin(self, i: int) -> Kin:
        w, x, y, z = self.quat[i]
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        return Kin((float(self.pos[i, 0]), float(self.pos[i, 1])),
                   (float(self.vel[i, 0]), float(self.vel[i, 1])), wrap_angle(yaw))

    def tilt_rad(self) -> np.ndarray:
        """Each UAV's angle between body z and the vertical [rad]."""
        x, y = self.quat[:, 1], self.quat[:, 2]
        return np.arccos(np.clip(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0))

    def set_kin(self, i: int, kin: Kin) -> None:
        """Put UAV i at `kin`, level, hovering, its reference there (a resume without flight state)."""
        self.pos[i] = (kin.pos_xy[0], kin.pos_xy[1], self.z_ref)
        self.vel[i] = (kin.vel_xy[0], kin.vel_xy[1], 0.0)
        self.quat[i] = (math.cos(kin.yaw_rad / 2), 0.0, 0.0, math.sin(kin.yaw_rad / 2))
        self.rate[i] = 0.0
        self.rotor[i] = self.af.hover_speed_radps
        self.p_ref[i] = kin.pos_xy
        self.v_ref[i] = kin.vel_xy
        self.yaw_ref[i] = kin.yaw_rad
        self._setpoint = None

    STATE = ("pos", "vel", "quat", "rate", "rotor", "p_ref", "v_ref", "yaw_ref", "v_int")

    def state(self) -> dict[str, list]:
        """Everything that carries from one period to the next (the world's checkpoint)."""
        return {name: getattr(self, name).tolist() for name in self.STATE}

    def restore(self, state: dict[str, list]) -> None:
        for name in self.STATE:
            value = np.asarray(state[name], dtype=np.float64)
            if value.shape != getattr(self, name).shape:
                raise ValueError(f"quadrotor state {name} has shape {value.shape}, not {getattr(self, name).shape}")
            setattr(self, name, value)
        self._setpoint = None

    # -- one control period ------------------------------------------------------------------

    def step(self, cmd_xy: np.ndarray, held: np.ndarray, wind_start: np.ndarray, wind_end: np.ndarray) -> None:
        """Fly one period dt: `cmd_xy` (n, 2) velocity commands [m/s] (held UAVs: zero), the wind
        (n, 3) [m/s] at the period's start and end, linear between."""
        pp, af = self.p, self.af
        dt = pp.dt_s
        cmd = np.where(held[:, None], 0.0, np.asarray(cmd_xy, dtype=np.float64))
        v0 = self.v_ref
        v1 = v0 + _clip_rows(cmd - v0, pp.a_max_mps2 * dt)
        v1 = _clip_rows(v1, pp.v_max_mps)
        a_ref = (v1 - v0) / dt
        self._turn_heading(v1)
        h = self.h
        self._setpoint = None
        for k in range(self.substeps):
            wind = wind_start + (wind_end - wind_start) * ((k + 0.5) / self.substeps)
            if k % OUTER_EVERY == 0 or self._setpoint is None:
                self._outer(a_ref, h * OUTER_EVERY)
            self._inner_and_integrate(wind, h)
            self.p_ref = self.p_ref + self.v_ref * h + a_ref * (0.5 * h * h)
            self.v_ref = self.v_ref + a_ref * h
        self.v_ref = v1
        off = self.p_ref - self.pos[:, :2]
        dist = np.hypot(off[:, 0], off[:, 1])
        far = dist > LEASH_M
        if far.any():
            self.p_ref = np.where(far[:, None], self.pos[:, :2] + off * (LEASH_M / np.maximum(dist, LEASH_M))[:, None],
                                  self.p_ref)

    def _turn_heading(self, v_xy: np.ndarray) -> None:
        """The heading reference: towards the reference velocity at yaw_rate_max, as the kinematic model."""
        max_turn = self.p.yaw_rate_max_rps * self.p.dt_s
        for i in range(self.n):
            vx, vy = float(v_xy[i, 0]), float(v_xy[i, 1])
            if math.hypot(vx, vy) > YAW_MIN_SPEED_MPS:
                err = wrap_angle(math.atan2(vy, vx) - float(self.yaw_ref[i]))
                self.yaw_ref[i] = wrap_angle(float(self.yaw_ref[i]) + min(max(err, -max_turn), max_turn))

    def _outer(self, a_ref: np.ndarray, h_outer: float) -> None:
        """Position, velocity and altitude loops -> thrust vector and attitude set-point."""
        af = self.af
        e_xy = self.p_ref - self.pos[:, :2]
        vsx = self.v_ref[:, 0] + af.pos_gain_per_s * e_xy[:, 0]
        vsy = self.v_ref[:, 1] + af.pos_gain_per_s * e_xy[:, 1]
        vsz = np.clip(af.z_gain_per_s * (self.z_ref - self.pos[:, 2]), -VZ_MAX_MPS, VZ_MAX_MPS)
        ev = np.column_stack([vsx, vsy, vsz]) - self.vel
        ki = af.vel_int_gain_per_s2
        if ki > 0:
            self.v_int = np.clip(self.v_int + ev * h_outer, -INT_MAX_MPS2 / ki, INT_MAX_MPS2 / ki)
        ax = a_ref[:, 0] + af.vel_gain_per_s * ev[:, 0] + ki * self.v_int[:, 0]
        ay = a_ref[:, 1] + af.vel_gain_per_s * ev[:, 1] + ki * self.v_int[:, 1]
        az = np.maximum(af.vel_gain_per_s * ev[:, 2] + ki * self.v_int[:, 2], -0.7 * GRAVITY_MPS2)
        a_h = np.hypot(ax, ay)
        a_lim = (GRAVITY_MPS2 + az) * self._tan_tilt
        scale = np.where(a_h > a_lim, a_lim / np.maximum(a_h, 1e-12), 1.0)
        fx, fy, fz = ax * scale, ay * scale, az + GRAVITY_MPS2  # force per unit mass
        fn = np.sqrt(fx * fx + fy * fy + fz * fz)
        zd = (fx / fn, fy / fn, fz / fn)
        xc = (np.cos(self.yaw_ref), np.sin(self.yaw_ref), np.zeros(self.n))
        yd = _cross(zd, xc)
        yn = np.sqrt(_dot(yd, yd))
        yd = (yd[0] / yn, yd[1] / yn, yd[2] / yn)
        xd = _cross(yd, zd)
        self._setpoint = (xd, yd, zd, (fx * af.mass_kg, fy * af.mass_kg, fz * af.mass_kg))

    def _inner_and_integrate(self, wind: np.ndarray, h: float) -> None:
        af = self.af
        q0, q1, q2, q3 = self.quat[:, 0], self.quat[:, 1], self.quat[:, 2], self.quat[:, 3]
        b1 = (1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2))
        b2 = (2 * (q1 * q2 - q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 + q0 * q1))
        b3 = (2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2))
        xd, yd, zd, force = self._setpoint
        thrust = np.maximum(_dot(force, b3), 0.0)
        # e_R = vee(R_d^T R - R^T R_d) / 2, with (R_d^T R)_ij = d_i . b_j
        er = (0.5 * (_dot(zd, b2) - _dot(yd, b3)), 0.5 * (_dot(xd, b3) - _dot(zd, b1)),
              0.5 * (_dot(yd, b1) - _dot(xd, b2)))
        wx, wy, wz = self.rate[:, 0], self.rate[:, 1], self.rate[:, 2]
        jx, jy, jz = self._j
        wdx = np.clip(-af.att_gain_per_s * er[0], -RATE_MAX_RPS, RATE_MAX_RPS)
        wdy = np.clip(-af.att_gain_per_s * er[1], -RATE_MAX_RPS, RATE_MAX_RPS)
        wdz = np.clip(-af.yaw_gain_per_s * er[2], -RATE_MAX_RPS, RATE_MAX_RPS)
        gyro = ((jz - jy) * wy * wz, (jx - jz) * wz * wx, (jy - jx) * wx * wy)  # w x J w
        tx = jx * af.rate_gain_per_s * (wdx - wx) + gyro[0]
        ty = jy * af.rate_gain_per_s * (wdy - wy) + gyro[1]
        tz = jz * af.rate_gain_per_s * (wdz - wz) + gyro[2]
        u = self._unmix
        f_cmd = np.column_stack([u[i, 0] * thrust + u[i, 1] * tx + u[i, 2] * ty + u[i, 3] * tz for i in range(4)])
        w_cmd = np.sqrt(np.clip(f_cmd, 0.0, self._f_max) / af.thrust_coeff_n_per_radps2)
        rotor = self.rotor
        rotor = rotor + np.where(w_cmd > rotor, self._alpha_up, self._alpha_down) * (w_cmd - rotor)
        self.rotor = rotor
        f = af.thrust_coeff_n_per_radps2 * rotor * rotor
        total = f[:, 0] + f[:, 1] + f[:, 2] + f[:, 3]
        tau_x = self._ry[0] * f[:, 0] + self._ry[1] * f[:, 1] + self._ry[2] * f[:, 2] + self._ry[3] * f[:, 3]
        tau_y = -(self._rx[0] * f[:, 0] + self._rx[1] * f[:, 1] + self._rx[2] * f[:, 2] + self._rx[3] * f[:, 3])
        c = af.torque_per_thrust_m
        tau_z = c * (_S[0] * f[:, 0] + _S[1] * f[:, 1] + _S[2] * f[:, 2] + _S[3] * f[:, 3])

        air = (self.vel[:, 0] - wind[:, 0], self.vel[:, 1] - wind[:, 1], self.vel[:, 2] - wind[:, 2])
        along = _dot(air, b3)
        kd = af.drag_coeff_n_per_radps_mps * (rotor[:, 0] + rotor[:, 1] + rotor[:, 2] + rotor[:, 3])
        m = af.mass_kg
        acc = np.column_stack([(total * b3[k] - kd * (air[k] - along * b3[k])) / m for k in range(3)])
        acc[:, 2] -= GRAVITY_MPS2
        self.vel = self.vel + acc * h
        self.pos = self.pos + self.vel * h
        dwx = (tau_x - gyro[0]) / jx
        dwy = (tau_y - gyro[1]) / jy
        dwz = (tau_z - gyro[2]) / jz
        wx, wy, wz = wx + dwx * h, wy + dwy * h, wz + dwz * h
        self.rate = np.column_stack([wx, wy, wz])
        # dq/dt = q (x) (0, w_b) / 2
        hh = 0.5 * h
        n0 = q0 - hh * (q1 * wx + q2 * wy + q3 * wz)
        n1 = q1 + hh * (q0 * wx + q2 * wz - q3 * wy)
        n2 = q2 + hh * (q0 * wy + q3 * wx - q1 * wz)
        n3 = q3 + hh * (q0 * wz + q1 * wy - q2 * wx)
        norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
        self.quat = np.column_stack([n0 / norm, n1 / norm, n2 / norm, n3 / norm])


def _clip_rows(v: np.ndarray, limit: float) -> np.ndarray:
    """Each row of `v` (n, 2) scaled down to norm `limit` where longer."""
    norm = np.hypot(v[:, 0], v[:, 1])
    return v * np.where(norm > limit, limit / np.maximum(norm, 1e-300), 1.0)[:, None]
