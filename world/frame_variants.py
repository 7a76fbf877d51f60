"""Other ways to draw a UAV's depth and segmentation frame, measured against `WorldSim.render` by
`swarm bench frames` (tools/bench_frames.py); no run uses them. They read the world's PyBullet
client and tables, so they live beside it.

* `camera_image`: PyBullet's `getCameraImage` alone, with the renderer's options (lighting,
  mask flags): what the C renderer costs before `render` turns its buffers into a `Frame`.
* `ray_frame`: one ray per pixel with `rayTestBatch` against the collision shapes, giving the
  z-depth and the body hit (hence the label) directly. It samples the same pixel rays as the
  renderer (`Frame`'s cx, cy) but hits the exact shapes, not their tessellation (a UAV's sphere
  is a 42-vertex hull in the renderer, a cylinder 48 facets), and the ground box by ray where
  `render` fills the ground in analytically: pixels near silhouettes get other labels and depths
  differ by millimetres.
"""

from __future__ import annotations

import math

import numpy as np

from world.sim import CAM_FORWARD_OFFSET_M, WorldSim, p

RAY_BATCH_MAX = 16383  # rayTestBatch refuses more rays in one call
MASK_OBJECT_AND_LINK = p.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX  # `camera_image` flags, named for tools/
NO_MASK = p.ER_NO_SEGMENTATION_MASK


def _eye(sim: WorldSim, uav_id: int) -> tuple[tuple[float, float, float], float, float]:
    """The camera's position [m] and the cosine and sine of its yaw, as `WorldSim.render` has them."""
    k = sim.kin(uav_id)
    c, s = math.cos(k.yaw_rad), math.sin(k.yaw_rad)
    ahead = sim._params.r_uav_m + CAM_FORWARD_OFFSET_M
    return (k.pos_xy[0] + ahead * c, k.pos_xy[1] + ahead * s, sim._altitude_m), c, s


def camera_image(sim: WorldSim, uav_id: int, **options) -> tuple:
    """`getCameraImage` of UAV `uav_id`'s camera with `render`'s view, projection and renderer,
    the other options (shadow, flags, light*) as given (shadow 0 and flags 0 by default)."""
    eye, c, s = _eye(sim, uav_id)
    view = p.computeViewMatrix(eye, (eye[0] + c, eye[1] + s, eye[2]), (0.0, 0.0, 1.0), physicsClientId=sim._cid)
    return p.getCameraImage(sim._w, sim._h, viewMatrix=view, projectionMatrix=sim._proj,
                            renderer=p.ER_TINY_RENDERER, physicsClientId=sim._cid,
                            **{"shadow": 0, "flags": 0, **options})


def ray_frame(sim: WorldSim, uav_id: int, threads: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(depth_mm, seg) of UAV `uav_id`'s camera by ray casts, encoded as `Frame`'s: z-depth [mm]
    (0 where nothing is hit between the near and far planes) and the label of the body hit.
    `threads`: rayTestBatch's numThreads (0: Bullet decides)."""
    eye, c, s = _eye(sim, uav_id)
    right = (np.arange(sim._w) - sim._cx) / sim._fx
    down = (np.arange(sim._h) - sim._cy) / sim._fy
    rr, dd = np.meshgrid(right, down)
    # the ray through each pixel, scaled to unit forward component: z-depth = length along it
    ray = np.stack([c + rr * s, s - rr * c, -dd], axis=-1).reshape(-1, 3)
    start = np.asarray(eye) + sim._near * ray
    end = np.asarray(eye) + sim._far * ray
    hits = []
    for k in range(0, len(ray), RAY_BATCH_MAX):
        hits += p.rayTestBatch(start[k:k + RAY_BATCH_MAX], end[k:k + RAY_BATCH_MAX], numThreads=threads,
                               physicsClientId=sim._cid)
    uid = np.fromiter((h[0] for h in hits), dtype=np.int64, count=len(hits))
    frac = np.fromiter((h[2] for h in hits), dtype=np.float64, count=len(hits))
    z_mm = np.rint((sim._near + frac * (sim._far - sim._near)) * 1000.0)
    depth_mm = np.where(uid >= 0, np.minimum(z_mm, 65535.0), 0.0).astype(np.uint16)
    return depth_mm.reshape(sim._h, sim._w), sim._seg_lut[uid].reshape(sim._h, sim._w)
