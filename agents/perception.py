"""Obstacle detection and localisation from one camera frame (the paper's section 2.2.1), and
the agent's obstacle memory. Pure functions of typed inputs.

Pipeline: metric z-depth -> back-projection with the intrinsics -> world-frame points ->
connected components per segmentation label (OpenCV, 8-connectivity) -> components whose
nearest point is within dis_threshold -> 3-D bounding box and a footprint: a circle, and for a
flat-faced (box) view also a convex polygon (`footprint`).

Camera conventions (swarm.core.messages.Camera): the optical axis is horizontal along cam_yaw_rad;
pixel (u, v) = (column, row) with u to the right and v downwards, and its centre at the integer
coordinates (the OpenCV convention). A pixel at z-depth z lies at forward z, right
z (u - cx) / fx and down z (v - cy) / fy from the camera. The publisher must give the cx, cy
its renderer samples on the optical axis: PyBullet's TinyRenderer puts it on column W/2 and
row H/2 - 1 (measured; see docs/algorithm.md), an ideal pinhole on (W - 1)/2, (H - 1)/2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from agents.geometry import (
    convex_hull,
    enclosing_circle,
    polygon_distance,
    polygon_overlap_m,
    thinnest_direction,
)
from agents.types import MemObstacle
from swarm.core.config import PlannerParams
from swarm.core.messages import SEG_OBSTACLE_BASE, Camera

_COLLINEAR_REL = 1e-12  # circle fit degenerate below this det / trace^2 of the point scatter
GRADE_BOX, GRADE_FIT_CLIPPED, GRADE_FIT = 0, 1, 2  # footprint estimate quality, worst first


@dataclass(frozen=True)
class Observation:
    """One obstacle seen in one frame, world frame [m]."""

    label: int  # segmentation label it came from
    box_min_world: np.ndarray  # (3,) min x, y, z of the visible points
    box_max_world: np.ndarray  # (3,) max x, y, z of the visible points
    centre_xy: np.ndarray  # footprint centre
    radius_m: float  # footprint radius
    closest_xy: np.ndarray  # visible point nearest to the camera (horizontally)
    nearest_m: float  # horizontal distance from the camera to closest_xy
    pixel_count: int
    fitted: bool  # footprint from the circle fit (else from the bounding box or hull_xy)
    clipped: bool  # the component touches the image's left or right side: part may be unseen
    hull_xy: np.ndarray | None = None  # flat-faced view: footprint polygon (K, 2), CCW (box_hull)

    @property
    def grade(self) -> int:
        """Quality of the circle estimate (MemObstacle.estimate_grade): 0 not fitted (bounding
        box fallback, or a flat-faced view), 1 circle fit to a clipped view, 2 to a whole view."""
        if not self.fitted:
            return GRADE_BOX
        return GRADE_FIT_CLIPPED if self.clipped else GRADE_FIT


def back_project(cam: Camera, pixel_idx: np.ndarray) -> np.ndarray:
    """World-frame points (3, N), rows x, y, z [m], of the pixels with flat (raster) indices
    `pixel_idx`, from their z-depth d:  x = x0 + d (cos + r sin),  y = y0 + d (sin - r cos),
    z = z0 - d q, with r = (u - cx) / fx and q = (v - cy) / fy (in-place for speed)."""
    height, width = cam.depth_mm.shape
    r = np.tile((np.arange(width) - cam.cx_px) / cam.fx_px, height).take(pixel_idx)
    q = np.repeat((np.arange(height) - cam.cy_px) / cam.fy_px, width).take(pixel_idx)
    depth_m = cam.depth_mm.ravel().take(pixel_idx) * 1e-3
    cos_yaw, sin_yaw = math.cos(cam.cam_yaw_rad), math.sin(cam.cam_yaw_rad)
    x0, y0, z0 = cam.cam_pos_world
    points = np.empty((3, len(pixel_idx)))
    x, y, z = points
    np.multiply(r, sin_yaw, out=x)
    x += cos_yaw
    x *= depth_m
    x += x0
    np.multiply(r, -cos_yaw, out=y)
    y += sin_yaw
    y *= depth_m
    y += y0
    np.multiply(q, depth_m, out=z)
    np.subtract(z0, z, out=z)
    return points


def fit_circle_kasa(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, float] | None:
    """Algebraic least-squares circle x^2 + y^2 + D x + E y + F = 0 (Kasa) through the points
    (x, y) [m]: (centre, radius), or None when they do not determine a circle (collinear).

    In coordinates centred on the mean the normal equations split into F = -mean(w) and a
    2 x 2 system for (D, E), with w = x^2 + y^2.
    """
    mx, my = float(x.mean()), float(y.mean())
    qx, qy = x - mx, y - my
    w = qx * qx
    w += qy * qy
    sxx, sxy, syy = float(qx @ qx), float(qx @ qy), float(qy @ qy)
    det = sxx * syy - sxy * sxy
    if not det > _COLLINEAR_REL * (sxx + syy) ** 2:
        return None
    bx, by = -float(qx @ w), -float(qy @ w)
    d_coef = (syy * bx - sxy * by) / det
    e_coef = (sxx * by - sxy * bx) / det
    r_sq = (d_coef * d_coef + e_coef * e_coef) / 4.0 + float(w.mean())
    return np.array([mx - d_coef / 2.0, my - e_coef / 2.0]), math.sqrt(r_sq)


def box_footprint(box_min_xy: np.ndarray, box_max_xy: np.ndarray) -> tuple[np.ndarray, float]:
    """Fallback footprint: the circumcircle of a horizontal bounding box [m]."""
    return (box_min_xy + box_max_xy) / 2.0, math.hypot(*(box_max_xy - box_min_xy)) / 2.0


def segments_rms_m(x: np.ndarray, y: np.ndarray, cam_xy: np.ndarray, split_xy: np.ndarray) -> float:
    """RMS distance [m] of the points (x, y) to two straight lines: the total-least-squares line
    of the points left of the camera's ray through `split_xy` and that of the points right of it.

    With `split_xy` the nearest seen point, a box seen on two faces splits at its corner (a
    camera that sees both faces is outside both faces' lines, where a rectangle's nearest point
    is that corner) and each face fits its line to the depth noise; one face fits both lines; a
    cylinder's arc fits neither half (the residual grows with the half-arc's sagitta).
    """
    ux, uy = split_xy[0] - cam_xy[0], split_xy[1] - cam_xy[1]
    left = ux * (y - cam_xy[1]) - uy * (x - cam_xy[0]) >= 0.0
    ssr = 0.0
    for half in (left, ~left):
        px, py = x[half], y[half]
        if len(px) < 2:
            continue
        qx, qy = px - px.mean(), py - py.mean()
        sxx, sxy, syy = float(qx @ qx), float(qx @ qy), float(qy @ qy)
        # the scatter's smaller eigenvalue: the summed squared distances to the best line
        ssr += max(0.0, (sxx + syy) / 2.0 - math.hypot((sxx - syy) / 2.0, sxy))
    return math.sqrt(ssr / len(x))


def box_hull(x: np.ndarray, y: np.ndarray, cam_xy: np.ndarray, unseen_depth_m: float,
             corner_xy: np.ndarray | None = None) -> np.ndarray:
    """Footprint polygon of a flat-faced view, (K, 2) counter-clockwise [m].

    The convex hull of the seen points (x, y): they lie on the faces turned to the camera, so
    the hull's near side is those faces and it covers everything seen. With `corner_xy`, the
    seen point nearest the camera (a box seen on two faces is nearest at their corner q), the
    parallelogram of the two faces is added: the fourth corner e1 + e2 - q, e1 and e2 the seen
    ends of the faces, each the point farthest from q on its side of the camera's ray through
    q. A box's footprint is a rectangle, so that corner lies inside the box (on it where both
    faces were seen whole); on one face seen, e1, q and e2 are collinear and it adds nothing.
    Where the hull is thinner than `unseen_depth_m` (one face seen, or a second one only
    glimpsed), it is swept away from the camera along the normal of its thinnest direction until
    it is `unseen_depth_m` thick there, so the polygon has an inside and the UAV is on the seen
    side of it.

    Cost: a component's pixels repeat few distinct points (a column of a vertical face is one
    point), and of the points that share an x only the lowest and highest can be vertices; OpenCV
    picks the vertices among those in float32 about their mean (a seen point may fall inside the
    hull by float32 rounding, about a micrometre), and `agents.geometry.convex_hull` orders them.
    """
    order = np.argsort(x, kind="stable")
    xs, ys = x[order], y[order]
    starts = np.flatnonzero(np.concatenate(([True], xs[1:] != xs[:-1])))
    cand = np.concatenate([np.stack([xs[starts], np.minimum.reduceat(ys, starts)], axis=1),
                           np.stack([xs[starts], np.maximum.reduceat(ys, starts)], axis=1)])
    idx = cv2.convexHull((cand - cand.mean(axis=0)).astype(np.float32), returnPoints=False).ravel()
    vertices = cand[idx]
    if corner_xy is not None:
        vertices = np.concatenate([vertices, _far_corner(vertices, cam_xy, corner_xy)])
    hull = convex_hull(vertices)
    width, normal = thinnest_direction(hull)
    if width < unseen_depth_m:
        away = hull.mean(axis=0) - cam_xy
        if len(hull) == 1:  # a single point: sweep along the view ray
            normal = away / max(math.hypot(*away), 1e-12)
        elif normal @ away < 0.0:
            normal = -normal
        hull = convex_hull(np.concatenate([hull, hull + (unseen_depth_m - width) * normal]))
    return hull


def _far_corner(points: np.ndarray, cam_xy: np.ndarray, corner_xy: np.ndarray) -> np.ndarray:
    """(0 or 1, 2): e1 + e2 - q for `box_hull`, e1 and e2 the points farthest from q = `corner_xy`
    on either side of the camera's ray through q; none where one side has no point."""
    ux, uy = corner_xy[0] - cam_xy[0], corner_xy[1] - cam_xy[1]
    left = ux * (points[:, 1] - cam_xy[1]) - uy * (points[:, 0] - cam_xy[0]) >= 0.0
    ends = []
    for half in (points[left], points[~left]):
        if not len(half):
            return np.zeros((0, 2))
        d = np.hypot(half[:, 0] - corner_xy[0], half[:, 1] - corner_xy[1])
        ends.append(half[int(np.argmax(d))])
    return (ends[0] + ends[1] - corner_xy)[None, :]


def footprint(x: np.ndarray, y: np.ndarray, cam_xy: np.ndarray, closest_xy: np.ndarray, nearest_m: float,
              box_min_xy: np.ndarray, box_max_xy: np.ndarray,
              params: PlannerParams) -> tuple[np.ndarray, float, bool, np.ndarray | None]:
    """(centre, radius, fitted, hull) of the footprint of the visible points (x, y) [m];
    `closest_xy` is the one nearest to the camera, `nearest_m` its distance.

    The camera sees only the front surface of a cylinder, so the centre comes from a circle fit
    to that arc. The fit is rejected when it is degenerate, its radius exceeds fit_radius_max,
    or its centre is not behind the visible surface (beyond the nearest point along the ray).

    Flat or round: the view is flat-faced (a box) when it is at least flat_length_min_m long
    (its bounding box's diagonal) and its points lie within flat_rms_max_m (RMS) of two straight
    lines split at the nearest point (`segments_rms_m`) but not within flat_rms_max_m (RMS
    radial residual) of an accepted circle fit. A shorter view does not tell the two apart (an
    arc too flat for the circle fit bulges from its chord by no more than the noise; a UAV's
    sphere, 0.6 m across, stays round). Its hull is `box_hull` and its circle the smallest one
    around that hull, so planners that use circles still cover the whole polygon; `fitted` is
    False. Otherwise the circle fit, if accepted, with a radius at
    least the farthest visible point's distance from its centre (it covers everything seen);
    else the bounding box's circumcircle. No hull in either case.
    """
    fit = fit_circle_kasa(x, y)
    circle_rms_m, circle = math.inf, None
    if fit is not None:
        centre, radius = fit
        # behind: beyond the nearest seen point along the camera's ray to it (a circle through
        # a flat face seen obliquely can have its centre on the camera's side)
        if radius <= params.fit_radius_max_m and float((centre - closest_xy) @ (closest_xy - cam_xy)) > 0.0:
            dist = np.sqrt((x - centre[0]) ** 2 + (y - centre[1]) ** 2)
            circle_rms_m = math.sqrt(float(np.mean((dist - radius) ** 2)))
            circle = centre, max(radius, float(dist.max()))
    if (math.hypot(*(box_max_xy - box_min_xy)) >= params.flat_length_min_m and circle_rms_m > params.flat_rms_max_m
            and segments_rms_m(x, y, cam_xy, closest_xy) <= params.flat_rms_max_m):
        hull = box_hull(x, y, cam_xy, params.box_unseen_depth_m, closest_xy)
        centre, radius = enclosing_circle(hull)
        return centre, radius, False, hull
    if circle is not None:
        return circle[0], circle[1], True, None
    centre, radius = box_footprint(box_min_xy, box_max_xy)
    return centre, radius, False, None


def _observe(label: int, points: np.ndarray, clipped: bool, cam_xy: np.ndarray,
             params: PlannerParams) -> Observation | None:
    """The observation of one connected component's points (3, N), or None if too far."""
    x, y, z = points
    dx, dy = x - cam_xy[0], y - cam_xy[1]
    dist_sq = dx * dx
    dist_sq += dy * dy
    i_near = int(np.argmin(dist_sq))
    nearest_m = math.sqrt(float(dist_sq[i_near]))
    if nearest_m > params.dis_threshold_m:
        return None
    box_min = np.array([x.min(), y.min(), z.min()])
    box_max = np.array([x.max(), y.max(), z.max()])
    closest = np.array([x[i_near], y[i_near]])
    centre, radius, fitted, hull = footprint(x, y, cam_xy, closest, nearest_m, box_min[:2], box_max[:2], params)
    return Observation(label, box_min, box_max, centre, radius, closest, nearest_m, len(x), fitted, clipped, hull)


def perceive(cam: Camera, params: PlannerParams, live_neighbour_ids: frozenset[int]) -> tuple[Observation, ...]:
    """Obstacles in one camera frame, ordered by label, then by OpenCV's component order.

    Ignored: pixels without a hit (depth 0), label 0 (ground or sky), points lower than
    ground_z_min, bodies of live neighbours (label 1 + uav_id, uav_id in live_neighbour_ids;
    other UAV bodies are obstacles), components under min_component_px pixels, and components
    whose nearest point is farther than dis_threshold.
    """
    seg_in = cam.seg.ravel()
    hit_idx = np.flatnonzero((cam.depth_mm.ravel() > 0) & (seg_in != 0))
    points = back_project(cam, hit_idx)
    kept = points[2] >= params.ground_z_min_m
    kept_idx = hit_idx[kept]
    seg = np.zeros_like(seg_in)  # labels of the kept pixels, 0 elsewhere
    seg[kept_idx] = seg_in[kept_idx]
    column = np.zeros(seg.size, dtype=np.intp)  # pixel -> its column in `points`
    column[hit_idx] = np.arange(len(hit_idx))
    seg = seg.reshape(cam.seg.shape)
    cam_xy = np.array(cam.cam_pos_world[:2], dtype=float)
    # only labels with a kept point within dis_threshold can yield a kept component
    dx, dy = points[0] - cam_xy[0], points[1] - cam_xy[1]
    near = kept & (dx * dx + dy * dy <= params.dis_threshold_m**2)
    labels = np.flatnonzero(np.bincount(seg_in[hit_idx[near]]))
    out: list[Observation] = []
    for label in (int(x) for x in labels):
        if label < SEG_OBSTACLE_BASE and label - 1 in live_neighbour_ids:
            continue
        count, comp = cv2.connectedComponents((seg == label).view(np.uint8), connectivity=8)
        for k in range(1, count):
            pixel_idx = np.flatnonzero(comp == k)
            if len(pixel_idx) < params.min_component_px:
                continue
            clipped = bool(np.any(comp[:, 0] == k) or np.any(comp[:, -1] == k))
            obs = _observe(label, points.take(column.take(pixel_idx), axis=1), clipped, cam_xy, params)
            if obs is not None:
                out.append(obs)
    return tuple(out)


def _overlap_m(obs: Observation, ob: MemObstacle) -> float:
    """How far two footprints overlap [m] (positive when they do): two polygons by separating
    axes, a circle and a polygon by how far the circle reaches past the polygon's boundary,
    two circles by their radii against their distance."""
    if obs.hull_xy is not None and ob.hull_xy is not None:
        return polygon_overlap_m(obs.hull_xy, ob.hull_xy)
    if ob.hull_xy is not None:
        return obs.radius_m - polygon_distance(obs.centre_xy, ob.hull_xy)[0]
    if obs.hull_xy is not None:
        return ob.radius_m - polygon_distance(ob.centre_xy, obs.hull_xy)[0]
    return obs.radius_m + ob.radius_m - math.hypot(*(obs.centre_xy - ob.centre_xy))


def _merged(ob: MemObstacle, obs: Observation) -> MemObstacle:
    """`ob` updated by an overlapping observation: union bounding box; the footprint of the
    better estimate (higher grade, then more pixels; ties keep the remembered one); a box
    footprint is recomputed from the union box. A polygon, once known, stays and grows: the
    convex hull of both polygons' vertices, and the circle is the smallest one around it."""
    box_min = np.minimum(ob.box_min_xy, obs.box_min_world[:2])
    box_max = np.maximum(ob.box_max_xy, obs.box_max_world[:2])
    if (obs.grade, obs.pixel_count) > (ob.estimate_grade, ob.estimate_px):
        centre, radius, grade, px = obs.centre_xy, obs.radius_m, obs.grade, obs.pixel_count
    else:
        centre, radius, grade, px = ob.centre_xy, ob.radius_m, ob.estimate_grade, ob.estimate_px
    hulls = [h for h in (ob.hull_xy, obs.hull_xy) if h is not None]
    hull = convex_hull(np.concatenate(hulls)) if hulls else None
    if hull is not None:
        centre, radius = enclosing_circle(hull)
    elif grade == GRADE_BOX:
        centre, radius = box_footprint(box_min, box_max)
    return MemObstacle(ob.key, centre, radius, box_min, box_max, grade, px, hull)


def merge_memory(memory: tuple[MemObstacle, ...], observations: tuple[Observation, ...],
                 params: PlannerParams, next_key: int) -> tuple[tuple[MemObstacle, ...], int]:
    """Fold one frame's observations into the obstacle memory (world frame), in order.

    An observation whose footprint overlaps remembered footprints updates the one it overlaps
    most (`_overlap_m`: by the polygons where there are any, else the circles; ties: lowest
    key); otherwise it becomes a new obstacle with key `next_key`. A polygon that has grown to
    overlap other remembered polygons takes them in (`_absorb`: one box seen in parts is one
    obstacle). Returns the memory sorted by key and the next unused key. Nothing is forgotten: an obstacle beside or behind the UAV, out
    of the camera's view, still repels it. (`params` is part of the interface; the present rule
    needs none of them.)
    """
    merged = list(memory)
    for obs in observations:
        best: tuple[tuple[float, int], int] | None = None
        for i, ob in enumerate(merged):
            overlap = _overlap_m(obs, ob)
            if overlap > 0.0 and (best is None or (-overlap, ob.key) < best[0]):
                best = ((-overlap, ob.key), i)
        if best is None:
            box_min, box_max = obs.box_min_world[:2].copy(), obs.box_max_world[:2].copy()
            merged.append(MemObstacle(next_key, obs.centre_xy, obs.radius_m, box_min, box_max,
                                      obs.grade, obs.pixel_count, obs.hull_xy))
            next_key += 1
        else:
            merged[best[1]] = _merged(merged[best[1]], obs)
            merged = _absorb(merged, best[1])
    return tuple(sorted(merged, key=lambda ob: ob.key)), next_key


def _absorb(memory: list[MemObstacle], i: int) -> list[MemObstacle]:
    """`memory` with every other polygon that overlaps polygon `i` folded into it, until none
    does: the union of their hulls and bounding boxes, the smallest circle around the hull, the
    lowest key of them, the better estimate grade. Round footprints are left as they are."""
    ob = memory[i]
    if ob.hull_xy is None:
        return memory
    while True:
        others = [j for j, o in enumerate(memory)
                  if j != i and o.hull_xy is not None and polygon_overlap_m(ob.hull_xy, o.hull_xy) > 0.0]
        if not others:
            return memory
        parts = [ob] + [memory[j] for j in others]
        hull = convex_hull(np.concatenate([o.hull_xy for o in parts]))
        centre, radius = enclosing_circle(hull)
        grade, px = max((o.estimate_grade, o.estimate_px) for o in parts)
        ob = MemObstacle(min(o.key for o in parts), centre, radius,
                         np.min([o.box_min_xy for o in parts], axis=0), np.max([o.box_max_xy for o in parts], axis=0),
                         grade, px, hull)
        memory = [o for j, o in enumerate(memory) if j != i and j not in others]
        memory.append(ob)
        i = len(memory) - 1
