"""The PyBullet world model: static obstacles, UAV spheres, cameras and collisions.

The UAVs fly as kinematic points (world/kinematics.py) or, given an airframe, as rigid-body
quadrotors under their flight controller (world/quadrotor.py). Either way PyBullet places each
UAV's sphere where its model put it and draws the cameras; it does not integrate the flight.

No networking and no clock: the world server process and an in-process evaluator both build a
`WorldSim` and call `step` once per tick and `render` once per UAV camera. Render workers can hold
their own copy of the static world and follow the UAVs with `set_kin`.

Frames: world x east, y north, z up; the ground's top face is z = 0; UAVs fly at the scenario's
altitude. Each instance owns its own `p.DIRECT` client, so several can live in one process.

Camera conventions (measured against PyBullet's TinyRenderer, see tests/test_world_sim.py):
pixel (u, v) is the image column and row with u to the right and v downwards, and the integer
index is the point the renderer samples. Under that convention the optical axis is at
u = W / 2 but at v = H / 2 - 1: the TinyRenderer samples rows at integer positions counted from
the image bottom, and the returned image is flipped, which moves the row samples by a whole pixel
against the column samples. So cx_px = W / 2 and cy_px = H / 2 - 1. A camera-frame point
(x right, y down, z forward) projects to u = cx + fx x / z, v = cy + fy y / z.
`cam_fov_deg` is PyBullet's vertical field of view; pixels are square, so the horizontal one is
equal for square images and wider for W > H.

The TinyRenderer's cost is per covered pixel, and the ground covers half of every frame. By default
the ground box is therefore invisible to the camera (alpha 0, which the renderer skips) and its
depth is filled in analytically where nothing else was hit: the camera is level, so row v sees the
plane z = 0 at z-depth altitude * fy / (v - cy). Nothing stands below the ground, so this is the
same picture (tests compare it with the rasterised ground) for about 1.4 ms less per 128 x 128 frame.

The TinyRenderer also transforms every vertex of every visible body for every frame, in view or
not: with 50 UAVs that costs more than the pixels. Before each frame, `render` therefore makes
invisible (alpha 0, one cheap call per body that changes) every UAV and obstacle whose bounding
sphere lies wholly outside the camera's view volume, widened by a pixel and `CULL_MARGIN_M`: such
a body covers no pixel, so the frame is the same (tests compare it with one drawn with every body).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from dataclasses import dataclass
from types import TracebackType

import numpy as np

from swarm.core.airframe import Airframe
from swarm.core.config import WorldParams
from swarm.core.messages import SEG_OBSTACLE_BASE
from swarm.core.scenario import Scenario
from world.kinematics import Kin, step_kinematics


def _import_pybullet():
    """PyBullet's C module prints its build time on stderr when imported, a stray line in every
    command's output and log: stderr goes to /dev/null (C buffers flushed) meanwhile."""
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    try:
        import pybullet

        ctypes.CDLL(None).fflush(None)
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)
    return pybullet


p = _import_pybullet()

SEG_GROUND = 0  # also "nothing hit" (sky, or beyond far_m)
CAM_FORWARD_OFFSET_M = 0.05  # eye this far in front of the UAV's sphere surface [m]
CLEARANCE_QUERY_M = 10.0  # clearance beyond this is reported as inf [m]
CYLINDER_SEGMENTS = 48  # rendered cylinders: at r = 1.5 m the facets lie within 3.2 mm of the surface
GROUND_HALF_EXTENT_MIN_M = 1000.0
GROUND_HALF_THICKNESS_M = 0.05
CULL_MARGIN_M = 0.05  # a culled body's bounding sphere is this far outside the widened view volume [m]

_GROUND_RGBA = (0.45, 0.55, 0.40, 1.0)
_OBSTACLE_RGBA = (0.60, 0.60, 0.65, 1.0)
_UAV_RGBA = (0.85, 0.20, 0.15, 1.0)


@dataclass(frozen=True)
class Frame:
    """One rendered camera frame; the arrays are read-only.

    `depth_mm`: metric z-depth along the optical axis [mm], 0 where nothing was hit within
    `far_m`. `seg`: 0 ground or nothing, 1 + uav_id for a UAV, SEG_OBSTACLE_BASE + obstacle index.
    `rgb` (H x W x 3 uint8) only when asked for.
    """

    depth_mm: np.ndarray  # uint16, H x W
    seg: np.ndarray  # uint16, H x W
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    near_m: float
    far_m: float
    cam_pos_world: tuple[float, float, float]  # [m]
    cam_yaw_rad: float
    rgb: np.ndarray | None = None


Collision = tuple[str, int, int]  # ("obstacle", uav_id, obstacle_index) or ("uav", i, j), i < j


@dataclass(frozen=True)
class StepReport:
    """What one `step` did. Collisions count once, at onset; a contact that persists is not repeated."""

    new_collisions: tuple[Collision, ...]
    min_separation_m: float  # min UAV-UAV centre distance; inf with one UAV [m]
    min_clearance_m: float  # min UAV-centre to obstacle-surface distance; inf beyond CLEARANCE_QUERY_M [m]
    arrived: tuple[int, ...]  # UAVs within eps_goal_m of their target after this step


class WorldSim:
    """Kinematic UAVs among static obstacles, in a private PyBullet DIRECT client."""

    def __init__(self, scenario: Scenario, params: WorldParams,
                 clearance_query_m: float = CLEARANCE_QUERY_M, raster_ground: bool = False,
                 airframe: Airframe | None = None, trim_wind_xy: tuple[float, float] = (0.0, 0.0),
                 cull: bool = True):
        """`raster_ground`: draw the ground box with the renderer instead of filling its depth in
        analytically (slower; the same frames to within depth rounding). `airframe`: fly the UAVs
        as these quadrotors (trimmed for the steady wind `trim_wind_xy` [m/s]) instead of as points.
        `cull`: hide the bodies out of a camera's view while it draws (faster; the same frames)."""
        if not clearance_query_m > 0:
            raise ValueError(f"clearance_query_m={clearance_query_m!r} must be > 0 m")
        self._params = params
        self._query_m = float(clearance_query_m)
        self._raster_ground = bool(raster_ground)
        self._cull = bool(cull)
        self._altitude_m = float(scenario.altitude_m)
        self._targets = np.asarray(scenario.targets_xy, dtype=np.float64).reshape(-1, 2)
        self._cid = p.connect(p.DIRECT)
        if self._cid < 0:
            raise RuntimeError("pybullet could not open a DIRECT physics client")
        self._closed = False
        try:
            self._build(scenario)
        except BaseException:
            self.close()
            raise

        w, h = params.cam_width_px, params.cam_height_px
        self._w, self._h = w, h
        self._near, self._far = params.cam_near_m, params.cam_far_m
        fov_rad = math.radians(params.cam_fov_deg)
        self._fy = h / (2.0 * math.tan(fov_rad / 2.0))
        self._fx = self._fy  # = W / (2 tan(fov_x / 2)) with tan(fov_x / 2) = (W / H) tan(fov / 2)
        self._cx = w / 2.0
        self._cy = h / 2.0 - 1.0
        # tangents of the half-angles of the view volume, one pixel wider than the pixels sampled
        self._tan_x = (w / 2.0 + 1.0) / self._fx
        self._tan_y = (h / 2.0 + 1.0) / self._fy
        rows = np.arange(h, dtype=np.float64) - self._cy
        with np.errstate(divide="ignore"):
            ground_z_m = np.where(rows > 0, self._altitude_m * self._fy / rows, np.inf)
        ground_mm = np.where((ground_z_m >= self._near) & (ground_z_m <= self._far),
                             np.rint(ground_z_m * 1000.0), 0.0)
        # depth [mm] of the ground seen through each pixel, 0 where the ground is not in range
        self._ground_mm = np.broadcast_to(np.minimum(ground_mm, 65535.0)[:, None], (h, w))
        self._proj = p.computeProjectionMatrixFOV(params.cam_fov_deg, w / h, self._near, self._far,
                                                  physicsClientId=self._cid)

        self._kin: list[Kin] = []
        for i, (start, target) in enumerate(zip(scenario.starts_xy, scenario.targets_xy)):
            yaw = math.atan2(target[1] - start[1], target[0] - start[0])
            self._kin.append(Kin((float(start[0]), float(start[1])), (0.0, 0.0), yaw))
            self._place(i)
        self._active: frozenset[Collision] = frozenset()
        self._quad = None
        if airframe is not None:
            from world.quadrotor import Quadrotors  # numba compiles (or loads) its kernel on import

            self._quad = Quadrotors(airframe, params, scenario.starts_xy, [k.yaw_rad for k in self._kin],
                                    self._altitude_m, trim_wind_xy)

    def _build(self, scenario: Scenario) -> None:
        cid = self._cid
        self._seg_of_uid: dict[int, int] = {}

        coords = [abs(c) for pt in (*scenario.starts_xy, *scenario.targets_xy) for c in pt]
        coords += [abs(c) + o.footprint_radius_m for o in scenario.obstacles for c in (o.x_m, o.y_m)]
        half = max(GROUND_HALF_EXTENT_MIN_M, max(coords, default=0.0) + 4.0 * self._params.cam_far_m)
        ext = [half, half, GROUND_HALF_THICKNESS_M]
        ground = p.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=p.createCollisionShape(p.GEOM_BOX, halfExtents=ext, physicsClientId=cid),
            baseVisualShapeIndex=p.createVisualShape(
                p.GEOM_BOX, halfExtents=ext,
                rgbaColor=_GROUND_RGBA if self._raster_ground else (*_GROUND_RGBA[:3], 0.0),
                physicsClientId=cid),
            basePosition=[0.0, 0.0, -GROUND_HALF_THICKNESS_M], physicsClientId=cid)
        self._seg_of_uid[ground] = SEG_GROUND

        self._obstacle_uids: list[int] = []
        cull_bodies: list[tuple[int, tuple[float, ...], tuple[float, float, float], float]] = []
        for k, ob in enumerate(scenario.obstacles):
            if ob.shape == "cylinder":
                col = p.createCollisionShape(p.GEOM_CYLINDER, radius=ob.radius_m, height=ob.height_m,
                                             physicsClientId=cid)
                verts, normals, idx = _cylinder_mesh(ob.radius_m, ob.height_m, CYLINDER_SEGMENTS)
                vis = p.createVisualShape(p.GEOM_MESH, vertices=verts, normals=normals, indices=idx,
                                          rgbaColor=_OBSTACLE_RGBA, physicsClientId=cid)
                orn = (0.0, 0.0, 0.0, 1.0)
            elif ob.shape == "box":
                half_ext = [s / 2.0 for s in ob.size_m]
                col = p.createCollisionShape(p.GEOM_BOX, halfExtents=half_ext, physicsClientId=cid)
                vis = p.createVisualShape(p.GEOM_BOX, halfExtents=half_ext, rgbaColor=_OBSTACLE_RGBA,
                                          physicsClientId=cid)
                orn = (0.0, 0.0, math.sin(ob.yaw_rad / 2.0), math.cos(ob.yaw_rad / 2.0))
            else:
                raise ValueError(f"obstacle {k} has shape {ob.shape!r}; use 'cylinder' or 'box'")
            uid = p.createMultiBody(baseMass=0, baseCollisionShapeIndex=col, baseVisualShapeIndex=vis,
                                    basePosition=[ob.x_m, ob.y_m, ob.height_m / 2.0],
                                    baseOrientation=orn, physicsClientId=cid)
            self._obstacle_uids.append(uid)
            self._seg_of_uid[uid] = SEG_OBSTACLE_BASE + k
            half_diag_m = math.hypot(ob.footprint_radius_m, ob.height_m / 2.0)
            cull_bodies.append((uid, _OBSTACLE_RGBA, (ob.x_m, ob.y_m, ob.height_m / 2.0), half_diag_m))
        self._obstacle_xy = np.array([(o.x_m, o.y_m) for o in scenario.obstacles],
                                     dtype=np.float64).reshape(-1, 2)
        self._obstacle_footprint = np.array([o.footprint_radius_m for o in scenario.obstacles],
                                            dtype=np.float64)

        r = self._params.r_uav_m
        sphere_col = p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=cid)
        sphere_vis = p.createVisualShape(p.GEOM_SPHERE, radius=r, rgbaColor=_UAV_RGBA, physicsClientId=cid)
        self._uav_uids: list[int] = []
        for i, start in enumerate(scenario.starts_xy):
            uid = p.createMultiBody(baseMass=0, baseCollisionShapeIndex=sphere_col,
                                    baseVisualShapeIndex=sphere_vis,
                                    basePosition=[start[0], start[1], scenario.altitude_m],
                                    physicsClientId=cid)
            self._uav_uids.append(uid)
            self._seg_of_uid[uid] = 1 + i
            cull_bodies.append((uid, _UAV_RGBA, (start[0], start[1], scenario.altitude_m), r))

        # Culling (`render`): obstacles first, then UAVs; their centres (UAVs' moved by `_place`) [m]
        self._cull_uids = [uid for uid, _, _, _ in cull_bodies]
        self._cull_rgba = [rgba for _, rgba, _, _ in cull_bodies]
        self._cull_centre = np.array([c for _, _, c, _ in cull_bodies], dtype=np.float64).reshape(-1, 3)
        self._cull_radius = np.array([rad for _, _, _, rad in cull_bodies], dtype=np.float64) + CULL_MARGIN_M
        self._shown = np.ones(len(cull_bodies), dtype=bool)

        # Mask value -> seg label; the mask's -1 (nothing hit) indexes the last entry, which is 0.
        lut = np.zeros(max(self._seg_of_uid) + 2, dtype=np.uint16)
        for uid, label in self._seg_of_uid.items():
            lut[uid] = label
        self._seg_lut = lut

    # -- state ---------------------------------------------------------------------------------

    @property
    def uav_ids(self) -> tuple[int, ...]:
        return tuple(range(len(self._kin)))

    @property
    def active_contacts(self) -> frozenset[Collision]:
        """The contacts present after the last `step` (each was reported once, at its onset)."""
        return self._active

    def kin(self, uav_id: int) -> Kin:
        return self._kin[self._check_id(uav_id)]

    def vel_ref_xy(self, uav_id: int) -> tuple[float, float] | None:
        """A quadrotor's velocity set-point [m/s]; None for a kinematic point."""
        if self._quad is None:
            return None
        v = self._quad.v_ref[self._check_id(uav_id)]
        return (float(v[0]), float(v[1]))

    def tilt_rad(self) -> np.ndarray | None:
        """Each UAV's tilt from the vertical [rad]; None for kinematic points."""
        return None if self._quad is None else self._quad.tilt_rad()

    def flight_state(self) -> dict[str, list] | None:
        """The quadrotors' state beyond their poses (for a checkpoint); None for kinematic points."""
        return None if self._quad is None else self._quad.state()

    def restore_flight_state(self, state: dict[str, list]) -> None:
        if self._quad is None:
            raise ValueError("this world flies kinematic points; the checkpoint holds quadrotor state")
        self._quad.restore(state)
        for i in range(len(self._kin)):
            self._kin[i] = self._quad.kin(i)
            self._place(i)

    def set_kin(self, uav_id: int, kin: Kin) -> None:
        """Put a UAV at `kin` (checkpoint resume, render workers). Contacts are re-evaluated at the
        next `step`; call `reset_contacts` afterwards if the current ones were already counted."""
        i = self._check_id(uav_id)
        values = (*kin.pos_xy, *kin.vel_xy, kin.yaw_rad)
        if len(values) != 5 or not all(math.isfinite(v) for v in values):
            raise ValueError(f"set_kin({uav_id}, {kin!r}): every component must be a finite number")
        self._kin[i] = Kin((float(kin.pos_xy[0]), float(kin.pos_xy[1])),
                           (float(kin.vel_xy[0]), float(kin.vel_xy[1])), float(kin.yaw_rad))
        if self._quad is not None:
            self._quad.set_kin(i, self._kin[i])
        self._place(i)

    def reset_contacts(self) -> None:
        """Treat the contacts at the current poses as already counted (after a resume)."""
        self._active = frozenset(self._measure()[0])

    # -- stepping ------------------------------------------------------------------------------

    def step(self, vel_cmds: dict[int, tuple[float, float]],
             held: frozenset[int] = frozenset(), wind: tuple[np.ndarray, np.ndarray] | None = None) -> StepReport:
        """Advance every UAV one period `dt_s`: the others follow their command, or brake without
        one. Kinematic points in `held` keep their pose with zero velocity; held quadrotors fly a
        zero command (they hover where their reference stops). Either stays a collision object.
        `wind`: each UAV's wind (n, 3) [m/s] at the period's start and end (quadrotors only)."""
        n = len(self._kin)
        for uid in (*vel_cmds, *held):
            self._check_id(uid)
        if self._quad is not None:
            cmd = np.array([vel_cmds.get(i, (0.0, 0.0)) for i in range(n)], dtype=np.float64).reshape(n, 2)
            if not np.isfinite(cmd).all():
                raise ValueError(f"velocity commands {vel_cmds!r} are not finite; send finite m/s values")
            calm = np.zeros((n, 3))
            w0, w1 = wind if wind is not None else (calm, calm)
            self._quad.step(cmd, np.array([i in held for i in range(n)]), w0, w1)
            for i in range(n):
                self._kin[i] = self._quad.kin(i)
                self._place(i)
        else:
            for i in range(n):
                k = self._kin[i]
                if i in held:
                    self._kin[i] = Kin(k.pos_xy, (0.0, 0.0), k.yaw_rad)
                    continue
                self._kin[i] = step_kinematics(k, vel_cmds.get(i, (0.0, 0.0)), self._params)
                self._place(i)

        contacts, min_sep, min_clear = self._measure()
        new = tuple(sorted(contacts - self._active))
        self._active = frozenset(contacts)
        pos = np.array([k.pos_xy for k in self._kin], dtype=np.float64)
        dist_goal = np.hypot(pos[:, 0] - self._targets[:, 0], pos[:, 1] - self._targets[:, 1])
        arrived = tuple(int(i) for i in np.flatnonzero(dist_goal <= self._params.eps_goal_m))
        return StepReport(new_collisions=new, min_separation_m=min_sep, min_clearance_m=min_clear,
                          arrived=arrived)

    def _measure(self) -> tuple[set[Collision], float, float]:
        """Current contacts, min UAV separation and min obstacle clearance (all UAVs at one altitude)."""
        r = self._params.r_uav_m
        contacts: set[Collision] = set()
        pos = np.array([k.pos_xy for k in self._kin], dtype=np.float64)
        n = len(pos)

        min_sep = math.inf
        if n > 1:
            d = np.hypot(pos[:, None, 0] - pos[None, :, 0], pos[:, None, 1] - pos[None, :, 1])
            iu, ju = np.triu_indices(n, k=1)
            pair_d = d[iu, ju]
            min_sep = float(pair_d.min())
            for a, b in zip(iu[pair_d < 2.0 * r], ju[pair_d < 2.0 * r]):
                contacts.add(("uav", int(a), int(b)))

        min_clear = math.inf
        if len(self._obstacle_uids):
            # Horizontal distance to the footprint disc bounds the 3-D surface distance from below.
            lower = np.hypot(pos[:, None, 0] - self._obstacle_xy[None, :, 0],
                             pos[:, None, 1] - self._obstacle_xy[None, :, 1]) - self._obstacle_footprint
            query = self._query_m - r
            for i, k in zip(*np.nonzero(lower <= self._query_m)):
                pts = p.getClosestPoints(self._uav_uids[i], self._obstacle_uids[k], query,
                                         physicsClientId=self._cid)
                if not pts:
                    continue
                surf = min(pt[8] for pt in pts)  # sphere surface to obstacle surface [m]
                min_clear = min(min_clear, surf + r)
                if surf <= 0.0:
                    contacts.add(("obstacle", int(i), int(k)))
        return contacts, min_sep, min_clear

    def _place(self, i: int) -> None:
        x, y = self._kin[i].pos_xy
        self._cull_centre[len(self._obstacle_uids) + i, :2] = (x, y)
        p.resetBasePositionAndOrientation(self._uav_uids[i], [x, y, self._altitude_m],
                                          [0.0, 0.0, 0.0, 1.0], physicsClientId=self._cid)

    # -- camera --------------------------------------------------------------------------------

    def render(self, uav_id: int, with_rgb: bool = False) -> Frame:
        """UAV `uav_id`'s forward camera: eye r_uav + 5 cm ahead of its centre, looking horizontally
        along its heading, +z up."""
        k = self._kin[self._check_id(uav_id)]
        c, s = math.cos(k.yaw_rad), math.sin(k.yaw_rad)
        ahead = self._params.r_uav_m + CAM_FORWARD_OFFSET_M
        eye = (k.pos_xy[0] + ahead * c, k.pos_xy[1] + ahead * s, self._altitude_m)
        view = p.computeViewMatrix(eye, (eye[0] + c, eye[1] + s, eye[2]), (0.0, 0.0, 1.0),
                                   physicsClientId=self._cid)
        if self._cull:
            self._show_only(self._in_view(eye, c, s))
        # flags=0: the mask holds the body unique id (no link index bits), -1 where nothing was hit.
        _, _, rgba, zbuf, mask = p.getCameraImage(
            self._w, self._h, viewMatrix=view, projectionMatrix=self._proj, shadow=0,
            renderer=p.ER_TINY_RENDERER, flags=0, physicsClientId=self._cid)
        zbuf = np.asarray(zbuf, dtype=np.float32).reshape(self._h, self._w)
        mask = np.asarray(mask, dtype=np.int32).reshape(self._h, self._w)

        near, far = self._near, self._far
        # z-depth [mm] = 1000 far near / (far - (far - near) zbuf), in place (a frame is 16k pixels:
        # each temporary array costs as much as the arithmetic)
        depth = zbuf.astype(np.float64)
        depth *= far - near
        np.subtract(far, depth, out=depth)
        np.divide(far * near, depth, out=depth)
        depth *= 1000.0
        np.rint(depth, out=depth)
        np.clip(depth, 0.0, 65535.0, out=depth)
        # Nothing hit: the mask says so exactly (a z-buffer threshold such as 0.9999 would also
        # blank real surfaces beyond ~29 m at near 0.1 m, far 30 m).
        missed = (mask < 0) | (zbuf >= 1.0)
        np.copyto(depth, 0.0 if self._raster_ground else self._ground_mm, where=missed)
        depth_mm = depth.astype(np.uint16)
        seg = self._seg_lut.take(mask)  # take: a third of the time of lut[mask]
        depth_mm.flags.writeable = False
        seg.flags.writeable = False
        rgb = None
        if with_rgb:
            rgb = np.asarray(rgba, dtype=np.uint8).reshape(self._h, self._w, 4)[:, :, :3].copy()
            if not self._raster_ground:
                rgb[missed & (self._ground_mm > 0)] = [round(255 * ch) for ch in _GROUND_RGBA[:3]]
            rgb.flags.writeable = False
        return Frame(depth_mm=depth_mm, seg=seg, fx_px=self._fx, fy_px=self._fy, cx_px=self._cx,
                     cy_px=self._cy, near_m=near, far_m=far, cam_pos_world=eye,
                     cam_yaw_rad=k.yaw_rad, rgb=rgb)

    def _in_view(self, eye: tuple[float, float, float], cos_yaw: float, sin_yaw: float) -> np.ndarray:
        """Which culled bodies' bounding spheres reach into the widened view volume of a level
        camera at `eye` looking along yaw (forward z, right x, up y in the camera's frame)."""
        d = self._cull_centre - np.asarray(eye)
        fwd = d[:, 0] * cos_yaw + d[:, 1] * sin_yaw
        right = d[:, 0] * sin_yaw - d[:, 1] * cos_yaw
        rad = self._cull_radius
        tx, ty = self._tan_x, self._tan_y
        return ((fwd >= self._near - rad) & (fwd <= self._far + rad)
                & (np.abs(right) - tx * fwd <= rad * math.sqrt(1.0 + tx * tx))
                & (np.abs(d[:, 2]) - ty * fwd <= rad * math.sqrt(1.0 + ty * ty)))

    def _show_only(self, shown: np.ndarray) -> None:
        for j in np.flatnonzero(shown != self._shown):
            rgba = self._cull_rgba[j]
            p.changeVisualShape(self._cull_uids[j], -1, rgbaColor=rgba if shown[j] else (*rgba[:3], 0.0),
                                physicsClientId=self._cid)
        self._shown = shown

    # -- lifetime ------------------------------------------------------------------------------

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            p.disconnect(physicsClientId=self._cid)

    def __enter__(self) -> WorldSim:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def _check_id(self, uav_id: int) -> int:
        if not (isinstance(uav_id, (int, np.integer)) and 0 <= uav_id < len(self._kin)):
            raise KeyError(f"no UAV {uav_id!r} in this world; ids are 0..{len(self._kin) - 1}")
        return int(uav_id)


def _cylinder_mesh(radius_m: float, height_m: float, segments: int
                   ) -> tuple[list[list[float]], list[list[float]], list[int]]:
    """A closed cylinder about the z axis, centred at the origin, with outward counter-clockwise
    faces (the TinyRenderer culls back faces). Vertices lie on the true surface."""
    verts: list[list[float]] = []
    normals: list[list[float]] = []
    idx: list[int] = []
    hz = height_m / 2.0
    ring = [(math.cos(2.0 * math.pi * j / segments), math.sin(2.0 * math.pi * j / segments))
            for j in range(segments)]
    for ca, sa in ring:  # side: vertex 2j at the bottom, 2j + 1 at the top
        verts += [[radius_m * ca, radius_m * sa, -hz], [radius_m * ca, radius_m * sa, hz]]
        normals += [[ca, sa, 0.0], [ca, sa, 0.0]]
    for j in range(segments):
        b0, t0 = 2 * j, 2 * j + 1
        b1, t1 = (2 * j + 2) % (2 * segments), (2 * j + 3) % (2 * segments)
        idx += [b0, b1, t1, b0, t1, t0]
    for z, nz in ((hz, 1.0), (-hz, -1.0)):  # caps: a centre vertex and a ring
        centre = len(verts)
        verts.append([0.0, 0.0, z])
        normals.append([0.0, 0.0, nz])
        for ca, sa in ring:
            verts.append([radius_m * ca, radius_m * sa, z])
            normals.append([0.0, 0.0, nz])
        for j in range(segments):
            a, b = centre + 1 + j, centre + 1 + (j + 1) % segments
            idx += [centre, a, b] if nz > 0 else [centre, b, a]
    return verts, normals, idx
