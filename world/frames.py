"""World model -> messages. The world server and the in-process evaluator both build their
messages here, so an agent sees the same bytes either way."""

from __future__ import annotations

from swarm.core.messages import Camera, Header, UavMode, UavState
from swarm.core.scenario import Scenario
from world.kinematics import Kin
from world.sim import Frame


def state_msg(hdr: Header, uav_id: int, kin: Kin, mode: UavMode, sc: Scenario,
              tilt_rad: float = 0.0, wind_xy: tuple[float, float] = (0.0, 0.0),
              vel_ref_xy: tuple[float, float] | None = None) -> UavState:
    """`kin`: what the agent is told of itself (WorldEngine.estimate); `tilt_rad` and `wind_xy`
    (WorldEngine.attitude_and_wind) for observers; `vel_ref_xy` a quadrotor's velocity set-point."""
    return UavState(hdr, uav_id, (kin.pos_xy[0], kin.pos_xy[1], sc.altitude_m),
                    (kin.vel_xy[0], kin.vel_xy[1], 0.0), kin.yaw_rad,
                    sc.starts_xy[uav_id], sc.targets_xy[uav_id], mode.value,
                    tilt_rad=float(tilt_rad), wind_world=(float(wind_xy[0]), float(wind_xy[1])),
                    vel_ref_xy=None if vel_ref_xy is None else (float(vel_ref_xy[0]), float(vel_ref_xy[1])))


def camera_msg(hdr: Header, uav_id: int, f: Frame, truth: Kin | None = None, est: Kin | None = None) -> Camera:
    """The frame, its camera placed where the agent believes it is: moved by `est` - `truth`
    where both are given (the agent maps what it sees in the frame of its own estimate)."""
    x, y, z = f.cam_pos_world
    if truth is not None and est is not None:
        x, y = x + (est.pos_xy[0] - truth.pos_xy[0]), y + (est.pos_xy[1] - truth.pos_xy[1])
    return Camera(hdr, uav_id, (x, y, z), f.cam_yaw_rad, f.fx_px, f.fy_px, f.cx_px, f.cy_px,
                  f.near_m, f.far_m, f.depth_mm, f.seg)
