"""Rigid-body quadrotors under a cascaded flight controller, every UAV at once.

Pure float math, no PyBullet and no randomness: the world server and the in-process evaluator that
feed it the same commands and wind get bitwise identical flights. The substeps run in one numba
kernel (`_fly`, scalar IEEE arithmetic, no fast-math), compiled on first use and cached beside
this module; the state lives in numpy arrays over UAVs.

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
   v_max), flown as a constant acceleration a_ref over the period; the heading reference turns
   towards the reference velocity at yaw_rate_max;
2. velocity (every OUTER_EVERY substeps): v_sp = v_ref while the reference moves (the vehicle
   flies the command, no hidden position loop that would pull it back to a path the agents do
   not know); once the reference rests (a zero command: arrived, held), position hold at where it
   came to rest, v_sp = K_p (p_ref - p) within CORRECTION_MAX_MPS; the altitude held by K_z;
   a_sp = a_ref + k_d v_ref + K_v (v_sp - v) + K_i int(v_sp - v) (k_d v_ref: the rotor drag of the
   reference speed in still air), horizontally within g tan(tilt_max) (the integrator holds
   while that limit binds);
3. attitude, tilt first (PX4's reduced attitude): the body rates that turn body z onto the thrust
   direction z_d of m (a_sp + g e_z), w_d,xy = K_att theta (b_z x z_d / |b_z x z_d|) in the body
   frame (theta the angle between them), and apart from it the heading, w_d,z = K_yaw (psi_ref - psi);
4. rates (every substep): tau = J K (w_d - w_b) + w_b x J w_b, K = K_rate about roll and pitch and
   K_yaw,rate (slower: the yaw torque is weak) about the heading; the mixer turns the collective
   thrust and the torques into the four rotor thrusts in the priorities of PX4's mixer: the roll
   and pitch torque first (scaled down only where the rotors' range cannot hold it), the
   collective thrust within what it leaves, then as much of the yaw torque (weak: rotor drag
   only) as still fits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from swarm.core.airframe import GRAVITY_MPS2, Airframe
from swarm.core.config import WorldParams
from world.kinematics import YAW_MIN_SPEED_MPS, Kin, wrap_angle

SUBSTEP_HZ = 240.0  # the least integration rate [Hz]
OUTER_EVERY = 4  # position and velocity loops run every this many substeps (60 Hz at 240 Hz)
HOLD_SPEED_MPS = 0.05  # a reference slower than this, commanded no faster, holds position [m/s]
CORRECTION_MAX_MPS = 0.5  # the position hold adds at most this to the reference velocity [m/s]
VZ_MAX_MPS = 1.0  # the altitude loop's climb rate limit [m/s]
RATE_MAX_RPS = 3.8  # body rate set-point limit (PX4 MC_ROLLRATE_MAX 220 deg/s) [rad/s]
INT_MAX_MPS2 = 3.0  # velocity integrator limit, as an acceleration [m/s^2]

_S = np.array([-1.0, -1.0, 1.0, 1.0])  # spin: front-right CCW, rear-left CCW, front-left CW, rear-right CW
_RX = np.array([1.0, -1.0, 1.0, -1.0])  # rotor x / (arm / sqrt 2)
_RY = np.array([-1.0, 1.0, 1.0, -1.0])  # rotor y / (arm / sqrt 2)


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
        h = self.h
        self._k = np.array([  # the kernel's constants, in the order `_fly` unpacks them
            params.dt_s, h, params.a_max_mps2, params.v_max_mps, self.z_ref, af.mass_kg, *af.inertia_kgm2,
            af.thrust_coeff_n_per_radps2, af.torque_per_thrust_m,
            af.thrust_coeff_n_per_radps2 * af.max_speed_radps ** 2,
            1.0 - math.exp(-h / af.tau_up_s), 1.0 - math.exp(-h / af.tau_down_s),
            math.tan(math.radians(af.tilt_max_deg)), af.pos_gain_per_s, af.vel_gain_per_s,
            af.vel_int_gain_per_s2, af.att_gain_per_s, af.rate_gain_per_s, af.yaw_gain_per_s,
            af.z_gain_per_s, af.drag_coeff_n_per_radps_mps, a, float(self.substeps), af.drag_per_mps,
            af.yaw_rate_gain_per_s])
        self._unmix = np.ascontiguousarray(np.linalg.inv(mix))  # (thrust, tau_x, tau_y, tau_z) -> rotor thrusts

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

    STATE = ("pos", "vel", "quat", "rate", "rotor", "p_ref", "v_ref", "yaw_ref", "v_int")

    def state(self) -> dict[str, list]:
        """Everything that carries from one period to the next (the world's checkpoint)."""
        return {name: getattr(self, name).tolist() for name in self.STATE}

    def restore(self, state: dict[str, list]) -> None:
        for name in self.STATE:
            value = np.asarray(state[name], dtype=np.float64)
            if value.shape != getattr(self, name).shape:
                raise ValueError(f"quadrotor state {name} has shape {value.shape}, not {getattr(self, name).shape}")
            setattr(self, name, np.ascontiguousarray(value))

    # -- one control period ------------------------------------------------------------------

    def step(self, cmd_xy: np.ndarray, held: np.ndarray, wind_start: np.ndarray, wind_end: np.ndarray) -> None:
        """Fly one period dt: `cmd_xy` (n, 2) velocity commands [m/s] (held UAVs: zero), the wind
        (n, 3) [m/s] at the period's start and end, linear between."""
        pp = self.p
        dt = pp.dt_s
        cmd = np.where(held[:, None], 0.0, np.asarray(cmd_xy, dtype=np.float64))
        v1 = _clip_rows(self.v_ref + _clip_rows(cmd - self.v_ref, pp.a_max_mps2 * dt), pp.v_max_mps)
        self._turn_heading(v1)
        _fly(self._k, self._unmix, self.pos, self.vel, self.quat, self.rate, self.rotor, self.p_ref,
             self.v_ref, self.yaw_ref, self.v_int, v1, np.ascontiguousarray(wind_start, dtype=np.float64),
             np.ascontiguousarray(wind_end, dtype=np.float64))

    def _turn_heading(self, v_xy: np.ndarray) -> None:
        """The heading reference: towards the reference velocity at yaw_rate_max, as the kinematic model."""
        max_turn = self.p.yaw_rate_max_rps * self.p.dt_s
        for i in range(self.n):
            vx, vy = float(v_xy[i, 0]), float(v_xy[i, 1])
            if math.hypot(vx, vy) > YAW_MIN_SPEED_MPS:
                err = wrap_angle(math.atan2(vy, vx) - float(self.yaw_ref[i]))
                self.yaw_ref[i] = wrap_angle(float(self.yaw_ref[i]) + min(max(err, -max_turn), max_turn))

def _clip_rows(v: np.ndarray, limit: float) -> np.ndarray:
    """Each row of `v` (n, 2) scaled down to norm `limit` where longer."""
    norm = np.hypot(v[:, 0], v[:, 1])
    return v * np.where(norm > limit, limit / np.maximum(norm, 1e-300), 1.0)[:, None]


@njit(cache=True)
def _fly(k, unmix, pos, vel, quat, rate, rotor, p_ref, v_ref, yaw_ref, v_int, v1, wind0, wind1):  # noqa: C901
    """One control period for every UAV, in place: the reference ramps from v_ref to v1 [m/s]."""
    dt, h, _, v_max, z_ref, m, jx, jy, jz, kf, cm, f_max, al_up, al_down, tan_tilt = k[:15]
    kp, kv, ki, katt, krate, kyaw, kz, kd, a, substeps, drag_ff, kyrate = k[15:27]
    g = GRAVITY_MPS2
    i_lim = INT_MAX_MPS2 / ki if ki > 0 else 0.0
    h_outer = h * OUTER_EVERY
    f = np.empty(4)
    rp = np.empty(4)
    for i in range(pos.shape[0]):
        ax_ref = (v1[i, 0] - v_ref[i, 0]) / dt
        ay_ref = (v1[i, 1] - v_ref[i, 1]) / dt
        moving = math.hypot(v_ref[i, 0], v_ref[i, 1]) > HOLD_SPEED_MPS or math.hypot(v1[i, 0], v1[i, 1]) > HOLD_SPEED_MPS
        zd0 = zd1 = zd2 = fx = fy = fz = 0.0
        for s in range(int(substeps)):
            q0, q1, q2, q3 = quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3]
            b10, b11, b12 = 1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 + q0 * q3), 2 * (q1 * q3 - q0 * q2)
            b20, b21, b22 = 2 * (q1 * q2 - q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 + q0 * q1)
            b30, b31, b32 = 2 * (q1 * q3 + q0 * q2), 2 * (q2 * q3 - q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)
            if s % OUTER_EVERY == 0:  # position, velocity and altitude -> thrust vector, attitude set-point
                if moving:  # velocity control: the vehicle flies the reference velocity, nothing else
                    p_ref[i, 0], p_ref[i, 1] = pos[i, 0], pos[i, 1]
                    vsx, vsy = v_ref[i, 0], v_ref[i, 1]
                else:  # holding: back to where the reference came to rest
                    ux, uy = kp * (p_ref[i, 0] - pos[i, 0]), kp * (p_ref[i, 1] - pos[i, 1])
                    un = math.hypot(ux, uy)
                    if un > CORRECTION_MAX_MPS:
                        ux, uy = ux * CORRECTION_MAX_MPS / un, uy * CORRECTION_MAX_MPS / un
                    vsx, vsy = v_ref[i, 0] + ux, v_ref[i, 1] + uy
                evx, evy = vsx - vel[i, 0], vsy - vel[i, 1]
                evz = min(max(kz * (z_ref - pos[i, 2]), -VZ_MAX_MPS), VZ_MAX_MPS) - vel[i, 2]
                ax = ax_ref + drag_ff * v_ref[i, 0] + kv * evx + ki * v_int[i, 0]
                ay = ay_ref + drag_ff * v_ref[i, 1] + kv * evy + ki * v_int[i, 1]
                az = max(kv * evz + ki * v_int[i, 2], -0.7 * g)
                a_h = math.hypot(ax, ay)
                a_lim = (g + az) * tan_tilt
                if a_h > a_lim:
                    ax, ay = ax * a_lim / a_h, ay * a_lim / a_h
                elif ki > 0:  # integrate only while the tilt limit leaves room (no wind-up)
                    v_int[i, 0] = min(max(v_int[i, 0] + evx * h_outer, -i_lim), i_lim)
                    v_int[i, 1] = min(max(v_int[i, 1] + evy * h_outer, -i_lim), i_lim)
                if ki > 0:
                    v_int[i, 2] = min(max(v_int[i, 2] + evz * h_outer, -i_lim), i_lim)
                fx, fy, fz = m * ax, m * ay, m * (az + g)
                fn = math.sqrt(fx * fx + fy * fy + fz * fz)
                zd0, zd1, zd2 = fx / fn, fy / fn, fz / fn
            thrust = max(fx * b30 + fy * b31 + fz * b32, 0.0)
            # tilt first: the rotation taking b3 to z_d (axis b3 x z_d, angle between them), in the
            # body frame; the heading apart, at its own gain, so a large yaw error never tips it
            c0, c1, c2 = b31 * zd2 - b32 * zd1, b32 * zd0 - b30 * zd2, b30 * zd1 - b31 * zd0
            sn = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2)
            ang = math.atan2(sn, b30 * zd0 + b31 * zd1 + b32 * zd2)
            scale = ang / sn if sn > 1e-12 else 1.0
            etx = scale * (c0 * b10 + c1 * b11 + c2 * b12)
            ety = scale * (c0 * b20 + c1 * b21 + c2 * b22)
            yaw_err = yaw_ref[i] - math.atan2(b11, b10)
            yaw_err = math.atan2(math.sin(yaw_err), math.cos(yaw_err))
            wx, wy, wz = rate[i, 0], rate[i, 1], rate[i, 2]
            wdx = min(max(katt * etx, -RATE_MAX_RPS), RATE_MAX_RPS)
            wdy = min(max(katt * ety, -RATE_MAX_RPS), RATE_MAX_RPS)
            wdz = min(max(kyaw * yaw_err, -RATE_MAX_RPS), RATE_MAX_RPS)
            gx, gy, gz = (jz - jy) * wy * wz, (jx - jz) * wz * wx, (jy - jx) * wx * wy  # w x J w
            tx = jx * krate * (wdx - wx) + gx
            ty = jy * krate * (wdy - wy) + gy
            tz = jz * kyrate * (wdz - wz) + gz
            # the mixer keeps the roll and pitch torque (scaled down only where the rotors' range
            # cannot hold it at all), fits the collective thrust into what is left, then adds as
            # much of the yaw torque as still fits: the priorities of PX4's mixer
            rp_lo, rp_hi = 0.0, 0.0
            for r in range(4):
                rp[r] = unmix[r, 1] * tx + unmix[r, 2] * ty
                rp_lo, rp_hi = min(rp_lo, rp[r]), max(rp_hi, rp[r])
            if rp_hi - rp_lo > f_max:
                shrink = f_max / (rp_hi - rp_lo)
                for r in range(4):
                    rp[r] *= shrink
                rp_lo, rp_hi = rp_lo * shrink, rp_hi * shrink
            for r in range(4):
                f[r] = min(max(unmix[r, 0] * thrust, -rp_lo), f_max - rp_hi) + rp[r]
            yaw_share = 1.0
            for r in range(4):
                fy = unmix[r, 3] * tz
                if fy > 0.0:
                    yaw_share = min(yaw_share, max(0.0, (f_max - f[r]) / fy))
                elif fy < 0.0:
                    yaw_share = min(yaw_share, max(0.0, f[r] / -fy))
            total = 0.0
            w_sum = 0.0
            for r in range(4):
                fc = f[r] + yaw_share * unmix[r, 3] * tz
                w_cmd = math.sqrt(min(max(fc, 0.0), f_max) / kf)
                w = rotor[i, r]
                w += (al_up if w_cmd > w else al_down) * (w_cmd - w)
                rotor[i, r] = w
                f[r] = kf * w * w
                total += f[r]
                w_sum += w
            tau_x = a * (-f[0] + f[1] + f[2] - f[3])
            tau_y = -a * (f[0] - f[1] + f[2] - f[3])
            tau_z = cm * (-f[0] - f[1] + f[2] + f[3])

            frac = (s + 0.5) / substeps
            air0 = vel[i, 0] - (wind0[i, 0] + (wind1[i, 0] - wind0[i, 0]) * frac)
            air1 = vel[i, 1] - (wind0[i, 1] + (wind1[i, 1] - wind0[i, 1]) * frac)
            air2 = vel[i, 2] - (wind0[i, 2] + (wind1[i, 2] - wind0[i, 2]) * frac)
            along = air0 * b30 + air1 * b31 + air2 * b32
            drag = kd * w_sum
            acc0 = (total * b30 - drag * (air0 - along * b30)) / m
            acc1 = (total * b31 - drag * (air1 - along * b31)) / m
            acc2 = (total * b32 - drag * (air2 - along * b32)) / m - g
            for c, acc in ((0, acc0), (1, acc1), (2, acc2)):
                vel[i, c] += acc * h
                pos[i, c] += vel[i, c] * h
            wx += (tau_x - gx) / jx * h
            wy += (tau_y - gy) / jy * h
            wz += (tau_z - gz) / jz * h
            rate[i, 0], rate[i, 1], rate[i, 2] = wx, wy, wz
            hh = 0.5 * h  # dq/dt = q (x) (0, w_b) / 2
            n0 = q0 - hh * (q1 * wx + q2 * wy + q3 * wz)
            n1 = q1 + hh * (q0 * wx + q2 * wz - q3 * wy)
            n2 = q2 + hh * (q0 * wy + q3 * wx - q1 * wz)
            n3 = q3 + hh * (q0 * wz + q1 * wy - q2 * wx)
            norm = math.sqrt(n0 * n0 + n1 * n1 + n2 * n2 + n3 * n3)
            quat[i, 0], quat[i, 1], quat[i, 2], quat[i, 3] = n0 / norm, n1 / norm, n2 / norm, n3 / norm
            v_ref[i, 0] += ax_ref * h
            v_ref[i, 1] += ay_ref * h
        v_ref[i, 0], v_ref[i, 1] = v1[i, 0], v1[i, 1]
