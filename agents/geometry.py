"""Planar geometry of obstacle footprints: convex polygons in the world frame, (K, 2) vertices
counter-clockwise [m]. Pure numpy (OpenCV for the enclosing circle's centre)."""

from __future__ import annotations

import math

import cv2
import numpy as np


def polygon_distance(p_xy: np.ndarray, hull_xy: np.ndarray) -> tuple[float, np.ndarray]:
    """(signed distance [m], unit normal) from point `p_xy` to the convex polygon `hull_xy`.

    Outside: the distance to the nearest boundary point q and n = unit(p - q) (at a corner, from
    the corner). Inside: minus the distance to the nearest edge, n that edge's outward normal, so
    moving along n always leaves the polygon fastest. A polygon of one or two vertices (a point,
    a segment) works the same way from outside."""
    px, py = float(p_xy[0]), float(p_xy[1])
    a = hull_xy
    b = np.roll(hull_xy, -1, axis=0)
    e = b - a
    len_sq = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1]
    t = np.where(len_sq > 0.0, ((px - a[:, 0]) * e[:, 0] + (py - a[:, 1]) * e[:, 1]) / np.where(len_sq > 0.0, len_sq, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    qx, qy = a[:, 0] + t * e[:, 0], a[:, 1] + t * e[:, 1]
    d = np.hypot(px - qx, py - qy)
    k = int(np.argmin(d))
    # inside a CCW polygon every edge has the point on its left
    inside = len(hull_xy) >= 3 and bool(np.all(e[:, 0] * (py - a[:, 1]) - e[:, 1] * (px - a[:, 0]) >= 0.0))
    if not inside:
        dist = float(d[k])
        if dist == 0.0:
            return 0.0, _edge_normal(e[k])
        return dist, np.array([(px - qx[k]) / dist, (py - qy[k]) / dist])
    # inside: nearest edge by perpendicular distance, its outward normal
    normals = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.sqrt(np.where(len_sq > 0.0, len_sq, 1.0))[:, None]
    depth = (px - a[:, 0]) * normals[:, 0] + (py - a[:, 1]) * normals[:, 1]  # <= 0 inside
    depth = np.where(len_sq > 0.0, depth, -math.inf)
    k = int(np.argmax(depth))
    return float(depth[k]), normals[k]


def _edge_normal(edge: np.ndarray) -> np.ndarray:
    n = math.hypot(float(edge[0]), float(edge[1]))
    return np.array([edge[1] / n, -edge[0] / n]) if n > 0.0 else np.array([1.0, 0.0])


def convex_hull(points_xy: np.ndarray) -> np.ndarray:
    """The convex hull of (N, 2) points, counter-clockwise from the lowest-then-leftmost
    (Andrew's monotone chain; collinear points dropped). One or two points come back as they are."""
    pts = np.unique(np.asarray(points_xy, dtype=float), axis=0)  # sorted by x, then y
    if len(pts) <= 2:
        return pts

    def chain(seq: np.ndarray) -> list[np.ndarray]:
        out: list[np.ndarray] = []
        for q in seq:
            while len(out) >= 2 and _cross(out[-2], out[-1], q) <= 0.0:
                out.pop()
            out.append(q)
        return out

    lower, upper = chain(pts), chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def _cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def box_polygon(centre_xy: tuple[float, float], size_xy: tuple[float, float], yaw_rad: float) -> np.ndarray:
    """The four corners of an oriented rectangle, counter-clockwise [m]."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    hx, hy = size_xy[0] / 2.0, size_xy[1] / 2.0
    local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
    return local @ np.array([[c, s], [-s, c]]) + np.asarray(centre_xy, dtype=float)


def thinnest_direction(hull_xy: np.ndarray) -> tuple[float, np.ndarray]:
    """(width [m], unit normal) of a convex polygon's thinnest direction: the smallest extent
    across one of its edges, and that edge's outward normal (CCW order). A segment has width 0
    across its own normal; a point has width 0 and the normal (1, 0)."""
    if len(hull_xy) == 1:
        return 0.0, np.array([1.0, 0.0])
    if len(hull_xy) == 2:
        return 0.0, _edge_normal(hull_xy[1] - hull_xy[0])
    e = np.roll(hull_xy, -1, axis=0) - hull_xy
    length = np.hypot(e[:, 0], e[:, 1])
    normals = np.stack([e[:, 1], -e[:, 0]], axis=1) / np.where(length > 0.0, length, 1.0)[:, None]
    # depth of every vertex behind every edge's line, >= 0 for a convex polygon
    depth = np.einsum("ik,ik->i", hull_xy, normals)[:, None] - normals @ hull_xy.T
    width = np.where(length > 0.0, depth.max(axis=1), math.inf)
    k = int(np.argmin(width))
    return float(width[k]), normals[k]


def enclosing_circle(hull_xy: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre, radius [m]) of the smallest circle around a polygon's vertices. OpenCV finds the
    centre (in float32, about the first vertex); the radius is the farthest vertex's distance
    from it in float64, so the circle covers every vertex exactly."""
    origin = hull_xy[0]
    (cx, cy), _ = cv2.minEnclosingCircle((hull_xy - origin).astype(np.float32))
    centre = origin + np.array([cx, cy], dtype=float)
    d = hull_xy - centre
    return centre, float(np.sqrt((d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]).max()))


def polygon_overlap_m(a_xy: np.ndarray, b_xy: np.ndarray) -> float:
    """How far two convex polygons (>= 2 vertices each: a segment counts its normal) overlap [m]:
    the smallest overlap of their projections on the edge normals of both (separating axis
    theorem). Positive exactly when their interiors intersect (then it is the depth to push them
    apart), else <= 0."""
    axes = []
    for poly in (a_xy, b_xy):
        e = np.roll(poly, -1, axis=0) - poly
        length = np.hypot(e[:, 0], e[:, 1])
        keep = length > 0.0
        axes.append(np.stack([e[keep, 1], -e[keep, 0]], axis=1) / length[keep, None])
    n = np.concatenate(axes)
    pa, pb = n @ a_xy.T, n @ b_xy.T
    overlap = np.minimum(pa.max(axis=1), pb.max(axis=1)) - np.maximum(pa.min(axis=1), pb.min(axis=1))
    return float(overlap.min())
