"""Kinematic UAV model: a planar point with acceleration, speed and yaw-rate limits.

Pure float math (no PyBullet, no randomness), so the world server and an in-process
evaluator that feed it the same commands get bitwise identical trajectories.

One control period `dt_s`, in this order:
1. the velocity change towards the command is clipped as a vector: |dv| <= a_max * dt;
2. the new velocity is clipped to the speed limit: |v| <= v_max;
3. the position integrates the new velocity: p += v * dt;
4. the heading turns towards atan2(v) by at most yaw_rate_max * dt, and only while
   |v| > `YAW_MIN_SPEED_MPS` (a hovering UAV keeps its heading). Angles are wrapped to (-pi, pi].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from swarm.core.config import WorldParams

YAW_MIN_SPEED_MPS = 1e-3  # below this speed the heading is left alone [m/s]


@dataclass(frozen=True)
class Kin:
    """Kinematic state of one UAV in the world frame (x east, y north, yaw from +x, CCW)."""

    pos_xy: tuple[float, float]  # [m]
    vel_xy: tuple[float, float]  # [m/s]
    yaw_rad: float  # heading, in (-pi, pi]


def wrap_angle(a_rad: float) -> float:
    """`a_rad` wrapped to (-pi, pi]."""
    r = math.remainder(a_rad, 2.0 * math.pi)
    return math.pi if r <= -math.pi else r


def _clip_norm(x: float, y: float, limit: float) -> tuple[float, float]:
    n = math.hypot(x, y)
    if n > limit:
        s = limit / n
        return x * s, y * s
    return x, y


def step_kinematics(kin: Kin, vel_cmd_xy: tuple[float, float], params: WorldParams) -> Kin:
    """The state one control period `params.dt_s` after `kin` under the command `vel_cmd_xy` [m/s]."""
    cx, cy = float(vel_cmd_xy[0]), float(vel_cmd_xy[1])
    if not (math.isfinite(cx) and math.isfinite(cy)):
        raise ValueError(f"velocity command {vel_cmd_xy!r} is not finite; send finite m/s values")
    dt = params.dt_s
    vx, vy = kin.vel_xy
    dvx, dvy = _clip_norm(cx - vx, cy - vy, params.a_max_mps2 * dt)
    vx, vy = _clip_norm(vx + dvx, vy + dvy, params.v_max_mps)
    px, py = kin.pos_xy
    pos = (px + vx * dt, py + vy * dt)
    yaw = kin.yaw_rad
    if math.hypot(vx, vy) > YAW_MIN_SPEED_MPS:
        err = wrap_angle(math.atan2(vy, vx) - yaw)
        max_turn = params.yaw_rate_max_rps * dt
        yaw = wrap_angle(yaw + min(max(err, -max_turn), max_turn))
    return Kin(pos_xy=pos, vel_xy=(vx, vy), yaw_rad=yaw)
