"""Perception on synthetic camera frames ray-cast analytically with the Camera conventions
(optical axis horizontal along the yaw, u right, v down, pixel centres at integer (u, v),
metric z-depth in mm), and the obstacle memory."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from agents import planners as pl
from agents.geometry import (
    box_polygon,
    convex_hull,
    enclosing_circle,
    polygon_distance,
    polygon_overlap_m,
    thinnest_direction,
)
from agents.perception import (
    GRADE_BOX,
    GRADE_FIT,
    GRADE_FIT_CLIPPED,
    Observation,
    back_project,
    fit_circle_kasa,
    footprint,
    merge_memory,
    perceive,
    segments_rms_m,
)
from agents.planners import PlannerState
from agents.types import MemObstacle, Own
from swarm.core import scenario
from swarm.core.config import PlannerParams
from swarm.core.messages import SEG_OBSTACLE_BASE, Camera, Header

P = PlannerParams()
CAM_XYZ = (10.0, -3.0, 3.0)


@dataclasses.dataclass(frozen=True)
class Cyl:
    x: float
    y: float
    radius: float
    height: float = 8.0
    label: int = SEG_OBSTACLE_BASE


def camera(depth_mm: np.ndarray, seg: np.ndarray, pos=CAM_XYZ, yaw=0.0, fov_deg=90.0) -> Camera:
    height, width = depth_mm.shape
    f = (width / 2) / math.tan(math.radians(fov_deg) / 2)
    return Camera(Header("test", "world", 0, 0, 0.0), 0, tuple(pos), yaw, f, f,
                  (width - 1) / 2, (height - 1) / 2, 0.1, 30.0,
                  depth_mm.astype(np.uint16), seg.astype(np.uint16))


def render(cyls, pos=CAM_XYZ, yaw=0.0, size=128, fov_deg=90.0, far_m=30.0, walls=()) -> Camera:
    """Ray-cast vertical cylinders, vertical walls x = const (world, label given) and the ground
    plane (label 0) into a z-depth + segmentation frame."""
    f = (size / 2) / math.tan(math.radians(fov_deg) / 2)
    c0 = (size - 1) / 2
    r = np.broadcast_to(((np.arange(size) - c0) / f)[None, :], (size, size))
    q = np.broadcast_to(((np.arange(size) - c0) / f)[:, None], (size, size))
    cos_yaw, sin_yaw = math.cos(yaw), math.sin(yaw)
    # ray per unit z-depth: forward + r * right + q * down
    dx, dy, dz = cos_yaw + r * sin_yaw, sin_yaw - r * cos_yaw, -q
    x0, y0, z0 = pos
    with np.errstate(divide="ignore"):
        best = np.where(dz < 0, -z0 / np.where(dz < 0, dz, -1.0), np.inf)
    seg = np.zeros((size, size), dtype=np.uint16)
    for c in cyls:
        ox, oy = x0 - c.x, y0 - c.y
        a = dx * dx + dy * dy
        b = 2 * (ox * dx + oy * dy)
        disc = b * b - 4 * a * (ox * ox + oy * oy - c.radius**2)
        t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / (2 * a), np.inf)
        z = z0 + t * dz
        hit = (disc >= 0) & (t > 0) & (z >= 0) & (z <= c.height) & (t < best)
        best, seg = np.where(hit, t, best), np.where(hit, c.label, seg)
    for wall_x, label in walls:
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (wall_x - x0) / dx
        hit = (t > 0) & (t < best)
        best, seg = np.where(hit, t, best), np.where(hit, label, seg)
    depth = np.where(best < far_m, np.round(best * 1000.0), 0)
    return camera(depth, np.where(np.isfinite(best) & (best < far_m), seg, 0), pos, yaw, fov_deg)


def at_bearing(dist: float, bearing_deg: float, yaw: float = 0.0) -> tuple[float, float]:
    a = yaw + math.radians(bearing_deg)
    return CAM_XYZ[0] + dist * math.cos(a), CAM_XYZ[1] + dist * math.sin(a)


# --- back-projection conventions --------------------------------------------------------------

def test_back_project_axes_and_intrinsics():
    depth = np.zeros((5, 5))
    depth[2, 2], depth[2, 4], depth[0, 2] = 4000, 4000, 2000  # (v, u)
    cam = dataclasses.replace(camera(depth, np.zeros((5, 5))), fx_px=2.0, fy_px=2.0, cx_px=2.0, cy_px=2.0)
    idx = np.array([2 * 5 + 2, 2 * 5 + 4, 0 * 5 + 2])
    x0, y0, z0 = CAM_XYZ
    pts = back_project(cam, idx)
    # yaw 0 looks along +x; right of +x is -y; up the image is +z
    np.testing.assert_allclose(pts.T, [[x0 + 4, y0, z0], [x0 + 4, y0 - 4, z0], [x0 + 2, y0, z0 + 2]])
    turned = dataclasses.replace(cam, cam_yaw_rad=math.pi / 2)  # looks along +y, right is +x
    np.testing.assert_allclose(back_project(turned, idx).T,
                               [[x0, y0 + 4, z0], [x0 + 4, y0 + 4, z0], [x0, y0 + 2, z0 + 2]], atol=1e-12)


def test_render_and_back_project_agree():
    cam = render([Cyl(15.0, -2.0, 1.0)], yaw=0.3)
    idx = np.flatnonzero(cam.seg.ravel() == SEG_OBSTACLE_BASE)
    x, y, _ = back_project(cam, idx)
    np.testing.assert_allclose(np.hypot(x - 15.0, y + 2.0), 1.0, atol=2e-3)  # mm depth rounding


# --- the circle fit ---------------------------------------------------------------------------

def test_kasa_exact_on_an_arc_and_none_when_collinear():
    a = np.linspace(-1.2, 1.2, 50)
    centre, radius = fit_circle_kasa(3.0 + 1.5 * np.cos(a), -2.0 + 1.5 * np.sin(a))
    np.testing.assert_allclose(centre, [3.0, -2.0], atol=1e-9)
    assert radius == pytest.approx(1.5, abs=1e-9)
    assert fit_circle_kasa(np.linspace(0, 1, 10), 2 * np.linspace(0, 1, 10)) is None
    assert fit_circle_kasa(np.array([1.0, 1.0, 2.0, 2.0]), np.array([0.0, 0.0, 1.0, 1.0])) is None


# --- perceive ---------------------------------------------------------------------------------

CASES = [(radius, dist, bearing, yaw)
         for radius in (0.3, 0.8, 1.2, 1.5)
         for dist in (2.5, 4.0, 6.0)
         for bearing in (-38.0, -20.0, 0.0, 12.0, 35.0)
         for yaw in (0.0, 2.2)]


@pytest.mark.parametrize(("radius", "dist", "bearing", "yaw"), CASES)
def test_cylinder_centre_and_radius_accuracy(radius, dist, bearing, yaw):
    x, y = at_bearing(dist, bearing, yaw)
    obs = perceive(render([Cyl(x, y, radius)], yaw=yaw), P, frozenset())
    assert len(obs) == 1
    o = obs[0]
    assert o.label == SEG_OBSTACLE_BASE and o.fitted
    edge_deg = math.degrees(math.atan(63.5 / 64.0))  # the outermost pixel centres' ray
    assert o.clipped == (abs(bearing) + math.degrees(math.asin(radius / dist)) > edge_deg)
    assert math.hypot(o.centre_xy[0] - x, o.centre_xy[1] - y) < 0.15
    assert abs(o.radius_m - radius) < 0.2
    assert o.nearest_m == pytest.approx(dist - radius, abs=0.03)
    assert math.hypot(*(o.closest_xy - np.array([x, y]))) == pytest.approx(radius, abs=0.01)
    assert o.box_min_world[2] >= P.ground_z_min_m and o.box_max_world[2] <= 8.0


def test_ideal_frame_fit_is_millimetre_accurate():
    x, y = at_bearing(5.0, 10.0)
    o = perceive(render([Cyl(x, y, 1.0)]), P, frozenset())[0]
    assert math.hypot(o.centre_xy[0] - x, o.centre_xy[1] - y) < 0.01
    assert abs(o.radius_m - 1.0) < 0.01


def test_partly_occluded_cylinder_still_fitted():
    front = Cyl(*at_bearing(3.0, -6.0), 0.4, label=SEG_OBSTACLE_BASE)
    back = Cyl(*at_bearing(5.5, 0.0), 1.0, label=SEG_OBSTACLE_BASE + 1)
    obs = {o.label: o for o in perceive(render([front, back]), P, frozenset())}
    o = obs[SEG_OBSTACLE_BASE + 1]
    assert math.hypot(*(o.centre_xy - np.array([back.x, back.y]))) < 0.15
    assert abs(o.radius_m - 1.0) < 0.2


def test_bounding_box_and_ground_points_dropped():
    x, y = at_bearing(4.0, 0.0)
    o = perceive(render([Cyl(x, y, 1.0, height=2.0)]), P, frozenset())[0]
    assert o.box_max_world[2] == pytest.approx(2.0, abs=0.08)  # about one pixel
    assert P.ground_z_min_m <= o.box_min_world[2] < 0.2
    # the visible arc ends at the tangent points: x = x_c - R^2 / D, y = y_c +- R sin(acos(R / D))
    half_width = math.sin(math.acos(0.25))
    np.testing.assert_allclose(o.box_min_world[:2], [x - 1.0, y - half_width], atol=0.1)
    np.testing.assert_allclose(o.box_max_world[:2], [x - 0.25, y + half_width], atol=0.1)
    # an obstacle label painted on ground pixels only: nothing is left after the height filter
    ground = render([])
    seg = np.where(ground.depth_mm > 0, SEG_OBSTACLE_BASE, 0)
    assert perceive(dataclasses.replace(ground, seg=seg.astype(np.uint16)), P, frozenset()) == ()


def test_ground_sky_and_empty_frames_give_nothing():
    assert perceive(render([]), P, frozenset()) == ()
    blank = camera(np.zeros((128, 128)), np.zeros((128, 128)))
    assert perceive(blank, P, frozenset()) == ()


def test_live_neighbours_skipped_other_uavs_are_obstacles():
    uav = Cyl(*at_bearing(3.0, 5.0), 0.3, height=3.2, label=1 + 4)  # body of UAV 4
    obst = Cyl(*at_bearing(5.0, -20.0), 1.0)
    labels = [o.label for o in perceive(render([uav, obst]), P, frozenset({4}))]
    assert labels == [SEG_OBSTACLE_BASE]
    labels = [o.label for o in perceive(render([uav, obst]), P, frozenset({2, 7}))]
    assert labels == [5, SEG_OBSTACLE_BASE]


def test_distance_threshold():
    near = Cyl(*at_bearing(6.9, 0.0), 1.0)  # nearest point 5.9 m
    far = Cyl(*at_bearing(7.3, 30.0), 1.0, label=SEG_OBSTACLE_BASE + 1)  # 6.3 m
    assert [o.label for o in perceive(render([near, far]), P, frozenset())] == [SEG_OBSTACLE_BASE]


def test_components_per_label_and_tiny_ones_ignored():
    a = Cyl(*at_bearing(4.0, -25.0), 0.8)
    b = Cyl(*at_bearing(5.0, 25.0), 0.8)  # same label, separate in the image
    cam = render([a, b])
    obs = perceive(cam, P, frozenset())
    assert len(obs) == 2 and {o.label for o in obs} == {SEG_OBSTACLE_BASE}
    for c in (a, b):
        assert min(math.hypot(o.centre_xy[0] - c.x, o.centre_xy[1] - c.y) for o in obs) < 0.15
    # a speck of 3 x 3 pixels of another label is below min_component_px
    seg = cam.seg.copy()
    rows, cols = np.nonzero(seg == SEG_OBSTACLE_BASE)
    seg[rows[0]:rows[0] + 3, cols[0]:cols[0] + 3] = SEG_OBSTACLE_BASE + 7
    labels = [o.label for o in perceive(dataclasses.replace(cam, seg=seg), P, frozenset())]
    assert SEG_OBSTACLE_BASE + 7 not in labels


def test_flat_wall_is_a_polygon_swept_back_from_the_camera():
    cam = render([], walls=[(14.0, SEG_OBSTACLE_BASE + 2)])  # a wall 4 m ahead, facing the camera
    o = perceive(cam, P, frozenset())[0]
    assert not o.fitted and o.grade == GRADE_BOX and o.hull_xy is not None
    # the seen face, x = 14, swept box_unseen_depth_m away from the camera (+x)
    (x0, y0), (x1, y1) = o.hull_xy.min(axis=0), o.hull_xy.max(axis=0)
    assert (x0, x1) == pytest.approx((14.0, 14.0 + P.box_unseen_depth_m), abs=1e-3)
    assert (y0, y1) == pytest.approx((o.box_min_world[1], o.box_max_world[1]))
    assert len(o.hull_xy) == 4
    np.testing.assert_allclose(o.centre_xy, [14.0 + P.box_unseen_depth_m / 2, (y0 + y1) / 2], atol=1e-3)
    assert o.radius_m == pytest.approx(math.hypot(P.box_unseen_depth_m, y1 - y0) / 2, abs=1e-3)
    assert o.nearest_m == pytest.approx(4.0, abs=1e-3)
    assert polygon_distance(np.array(CAM_XYZ[:2]), o.hull_xy)[0] == pytest.approx(4.0, abs=1e-3)


def test_perceive_is_deterministic():
    cyls = [Cyl(14, -2, 1.0), Cyl(13, 0, 0.5, label=SEG_OBSTACLE_BASE + 1),
            Cyl(15, -5, 1.2, label=SEG_OBSTACLE_BASE + 2)]
    cam = render(cyls, yaw=0.3)
    a, b = perceive(cam, P, frozenset()), perceive(cam, P, frozenset())
    assert len(a) == 3
    for oa, ob in zip(a, b, strict=True):
        assert oa.centre_xy.tobytes() == ob.centre_xy.tobytes() and oa.radius_m == ob.radius_m
    # its speed is a benchmark's business (`swarm bench agent`), not a timed assertion here


# --- flat or round: footprint polygons -------------------------------------------------------

EYE = np.array([0.0, 0.0])


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.hypot(v[..., 0], v[..., 1])[..., None]


def noisy(points: np.ndarray, noise_m: float, seed: int = 0) -> np.ndarray:
    """`points` (N, 2) moved along their view rays from EYE by uniform noise up to +-noise_m (depth noise)."""
    rng = np.random.default_rng(seed)
    return points + noise_m * rng.uniform(-1.0, 1.0, len(points))[:, None] * unit(points - EYE)


def seen_faces(centre, size, yaw_rad, step_m=0.02, noise_m=0.001) -> tuple[np.ndarray, int]:
    """Points every step_m on the faces of a box turned to EYE (the footprint a camera sees),
    and how many faces those are."""
    poly = box_polygon(centre, size, yaw_rad)
    out = []
    for a, b in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        normal = np.array([b[1] - a[1], a[0] - b[0]])  # outward (CCW)
        if normal @ (EYE - (a + b) / 2) > 0:
            t = np.linspace(0.0, 1.0, int(math.dist(a, b) / step_m) + 1)[:, None]
            out.append(a + t * (b - a))
    return noisy(np.unique(np.concatenate(out), axis=0), noise_m), len(out)


def seen_arc(centre, radius, step_m=0.02, noise_m=0.001) -> np.ndarray:
    """Points every step_m on the arc of a circle that EYE sees."""
    c = np.asarray(centre, dtype=float)
    phi, half = math.atan2(*(EYE - c)[::-1]), math.acos(radius / math.dist(EYE, c))
    a = np.linspace(phi - half, phi + half, int(2 * half * radius / step_m) + 1)
    return noisy(c + radius * np.stack([np.cos(a), np.sin(a)], axis=1), noise_m)


def footprint_of(pts: np.ndarray, params: PlannerParams = P):
    x, y = pts[:, 0], pts[:, 1]
    i = int(np.argmin(np.hypot(x, y)))
    return footprint(x, y, EYE, pts[i], float(np.hypot(x[i], y[i])), pts.min(axis=0), pts.max(axis=0), params)


def test_two_lines_fit_the_faces_of_a_box_not_an_arc():
    for (pts, _) in (seen_faces((4.0, 1.0), (3.0, 2.0), 0.7), seen_faces((4.0, 0.0), (3.0, 2.0), 0.0)):  # L, a face
        i = int(np.argmin(np.hypot(*pts.T)))
        assert segments_rms_m(pts[:, 0], pts[:, 1], EYE, pts[i]) < 0.001  # the 1 mm depth noise
    for radius in (0.3, 1.0, 2.0):
        pts = seen_arc((4.0, 1.0), radius)
        i = int(np.argmin(np.hypot(*pts.T)))
        assert segments_rms_m(pts[:, 0], pts[:, 1], EYE, pts[i]) > P.flat_rms_max_m


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, 45.0, 70.0, 90.0])
@pytest.mark.parametrize("centre", [(4.5, 0.8), (3.5, -2.5)])
def test_a_box_is_flat_and_its_polygon_covers_what_was_seen(centre, yaw_deg):
    size = (3.0, 2.0)
    truth = box_polygon(centre, size, math.radians(yaw_deg))
    pts, faces = seen_faces(centre, size, math.radians(yaw_deg))
    c, r, fitted, hull = footprint_of(pts)
    assert hull is not None and not fitted
    assert all(polygon_distance(p, hull)[0] <= 1e-9 for p in pts)  # every seen point
    area = 0.5 * np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
    assert area > 0  # counter-clockwise
    assert max(polygon_distance(v, truth)[0] for v in hull) <= 0.002  # never outside the box
    assert polygon_distance(EYE, hull)[0] == pytest.approx(polygon_distance(EYE, truth)[0], abs=0.002)
    assert np.hypot(*(hull - c).T).max() == pytest.approx(r)  # the circle is the smallest around it
    if faces == 2:  # a corner seen: the two faces complete the rectangle, the whole box
        np.testing.assert_allclose(c, centre, atol=0.01)
        assert r == pytest.approx(math.hypot(*size) / 2, abs=0.01)
        assert max(polygon_distance(v, hull)[0] for v in truth) <= 0.01  # every true corner covered


def test_absorbing_polygons_that_a_grown_one_overlaps():
    """A box first seen as two separate slabs (two faces, far apart in time) that a later view
    of its corner joins: one obstacle, the lowest key, the hull of all three."""
    a = box_polygon((4.5, 0.0), (1.0, 3.0), 0.0)  # the face x = 4, swept 1 m
    b = box_polygon((7.0, 2.0), (3.0, 1.0), 0.0)  # the face y = 2.5 seen from beyond: apart from a
    mem, key = merge_memory((), (flat_obs(a), flat_obs(b)), P, 0)
    assert len(mem) == 2
    corner = box_polygon((5.0, 1.75), (2.0, 1.5), 0.0)  # overlaps b most, and a
    mem, key = merge_memory(mem, (flat_obs(corner),), P, key)
    assert len(mem) == 1 and mem[0].key == 0 and key == 2
    np.testing.assert_array_equal(mem[0].hull_xy, convex_hull(np.concatenate([a, corner, b])))


def test_one_face_is_swept_away_from_the_camera_by_the_unseen_depth():
    pts, faces = seen_faces((5.0, 0.3), (2.0, 3.0), 0.0)  # the face x = 4, seen head-on
    assert faces == 1
    _, _, _, hull = footprint_of(pts)
    np.testing.assert_allclose(hull[:, 0].min(), 4.0, atol=0.002)
    np.testing.assert_allclose(hull[:, 0].max(), 4.0 + P.box_unseen_depth_m, atol=0.002)
    assert hull[:, 1].min() == pytest.approx(-1.2, abs=0.002) and hull[:, 1].max() == pytest.approx(1.8, abs=0.002)
    _, _, _, deep = footprint_of(pts, dataclasses.replace(P, box_unseen_depth_m=2.5))
    np.testing.assert_allclose(deep[:, 0].max(), 6.5, atol=0.002)


@pytest.mark.parametrize("radius", [0.3, 0.6, 1.0, 1.5, 2.5])
def test_a_cylinder_is_round(radius):
    c, r, fitted, hull = footprint_of(seen_arc((4.0, -1.0), radius))
    assert hull is None and fitted
    np.testing.assert_allclose(c, [4.0, -1.0], atol=0.02)


def test_round_when_too_short_or_fitting_neither():
    # a face shorter than flat_length_min_m: too short to tell from an arc
    short, _ = seen_faces((4.0, 0.0), (0.5, 0.6), 0.0)
    assert math.hypot(*np.ptp(short, axis=0)) < P.flat_length_min_m
    assert footprint_of(short)[3] is None
    # a sphere's footprint fills a half-disc: no two lines, and a circle fits about as badly
    rng = np.random.default_rng(1)
    a, rho = rng.uniform(math.pi / 2, 3 * math.pi / 2, 400), 0.6 * np.sqrt(rng.uniform(0, 1, 400))
    disc = np.array([4.0, 0.0]) + rho[:, None] * np.stack([np.cos(a), np.sin(a)], axis=1)
    assert footprint_of(disc)[3] is None
    # neither fits and the circle is rejected: the bounding box's circumcircle
    c, r, fitted, hull = footprint_of(disc, dataclasses.replace(P, fit_radius_max_m=0.1))
    assert hull is None and not fitted
    np.testing.assert_allclose(c, (disc.min(axis=0) + disc.max(axis=0)) / 2)
    assert r == pytest.approx(math.hypot(*np.ptp(disc, axis=0)) / 2)


def test_polygon_helpers():
    rect = box_polygon((1.0, 2.0), (4.0, 1.0), 0.0)
    width, normal = thinnest_direction(rect)
    assert width == pytest.approx(1.0) and abs(normal[1]) == pytest.approx(1.0)
    assert thinnest_direction(np.array([[0.0, 0.0], [2.0, 0.0]]))[0] == 0.0
    centre, radius = enclosing_circle(np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 2.0]]))  # right triangle
    np.testing.assert_allclose(centre, [1.5, 1.0], atol=1e-6)
    assert radius == pytest.approx(math.hypot(3, 2) / 2, abs=1e-6)
    square = box_polygon((0.0, 0.0), (2.0, 2.0), 0.0)
    assert polygon_overlap_m(square, square + [1.5, 0.2]) == pytest.approx(0.5)
    assert polygon_overlap_m(square, square + [2.0, 0.0]) == pytest.approx(0.0)
    assert polygon_overlap_m(square, box_polygon((2.6, 2.6), (2.0, 2.0), math.pi / 4)) < 0.0  # corner to corner, apart


# --- obstacle memory --------------------------------------------------------------------------

def obs_at(x: float, y: float, radius: float, px: int = 500, fitted: bool = True,
           clipped: bool = False) -> Observation:
    return Observation(1000, np.array([x - radius, y - radius, 0.1]), np.array([x, y + radius, 8.0]),
                       np.array([x, y]), radius, np.array([x - radius, y]), 3.0, px, fitted, clipped)


def test_new_observations_become_new_obstacles():
    mem, key = merge_memory((), (obs_at(5, 0, 1.0), obs_at(5, 6, 0.5)), P, 10)
    assert [m.key for m in mem] == [10, 11] and key == 12
    np.testing.assert_allclose(mem[1].centre_xy, [5, 6])
    assert mem[1].radius_m == 0.5 and mem[1].estimate_px == 500 and mem[1].estimate_grade == GRADE_FIT
    np.testing.assert_allclose(mem[0].box_min_xy, [4, -1])
    np.testing.assert_allclose(mem[0].box_max_xy, [5, 1])


def test_overlap_updates_with_better_estimate_and_union_box():
    mem, key = merge_memory((), (obs_at(5, 0, 1.0, px=500),), P, 0)
    better = obs_at(5.1, 0.1, 1.1, px=900)
    mem2, key2 = merge_memory(mem, (better,), P, key)
    assert key2 == key and len(mem2) == 1 and mem2[0].key == 0
    np.testing.assert_allclose(mem2[0].centre_xy, [5.1, 0.1])
    assert mem2[0].radius_m == 1.1 and mem2[0].estimate_px == 900
    np.testing.assert_allclose(mem2[0].box_min_xy, [4.0, -1.0])
    np.testing.assert_allclose(mem2[0].box_max_xy, [5.1, 1.2])
    worse = obs_at(4.9, 0.0, 0.9, px=100)
    mem3, _ = merge_memory(mem2, (worse,), P, key2)
    np.testing.assert_allclose(mem3[0].centre_xy, [5.1, 0.1])  # the better estimate is kept


def test_estimate_grades_box_then_clipped_fit_then_whole_fit():
    mem, key = merge_memory((), (obs_at(5, 0, 1.5, px=2000, fitted=False),), P, 0)
    assert mem[0].estimate_grade == GRADE_BOX
    mem, key = merge_memory(mem, (obs_at(5.3, 0, 1.3, px=900, clipped=True),), P, key)
    assert mem[0].estimate_grade == GRADE_FIT_CLIPPED and mem[0].radius_m == 1.3
    mem, key = merge_memory(mem, (obs_at(5.2, 0, 1.0, px=300),), P, key)
    assert mem[0].estimate_grade == GRADE_FIT and mem[0].radius_m == 1.0
    for worse in (obs_at(5.2, 0, 1.4, px=5000, fitted=False), obs_at(5.2, 0, 1.4, px=5000, clipped=True)):
        mem, key = merge_memory(mem, (worse,), P, key)
        assert mem[0].estimate_grade == GRADE_FIT and mem[0].radius_m == 1.0


def test_box_fallback_footprint_follows_the_union_box():
    first = Observation(1002, np.array([4.0, -1.0, 0.1]), np.array([4.2, 1.0, 3.0]),
                        np.array([4.1, 0.0]), math.hypot(0.2, 2.0) / 2, np.array([4.0, 0.0]), 4.0, 300, False, False)
    second = Observation(1002, np.array([4.0, 0.5, 0.1]), np.array([4.2, 3.0, 3.0]),
                         np.array([4.1, 1.75]), math.hypot(0.2, 2.5) / 2, np.array([4.0, 1.0]), 4.0, 200, False, False)
    mem, _ = merge_memory((), (first,), P, 0)
    mem, _ = merge_memory(mem, (second,), P, 1)
    assert len(mem) == 1 and mem[0].estimate_grade == GRADE_BOX
    np.testing.assert_allclose(mem[0].centre_xy, [4.1, 1.0])
    assert mem[0].radius_m == pytest.approx(math.hypot(0.2, 4.0) / 2)


def test_merges_into_the_most_overlapping_and_keeps_key_order():
    remembered = (MemObstacle(8, np.array([10.0, 0.0]), 1.0, np.array([9.0, -1.0]), np.array([11.0, 1.0]), GRADE_FIT, 400),
                  MemObstacle(3, np.array([7.5, 0.0]), 1.0, np.array([6.5, -1.0]), np.array([8.5, 1.0]), GRADE_FIT, 400))
    mem, key = merge_memory(remembered, (obs_at(9.7, 0.0, 1.5, px=900),), P, 9)  # overlaps both
    assert [m.key for m in mem] == [3, 8] and key == 9
    np.testing.assert_allclose(mem[1].centre_xy, [9.7, 0.0])
    np.testing.assert_allclose(mem[0].centre_xy, [7.5, 0.0])


def test_split_views_of_one_new_obstacle_merge_in_one_frame():
    mem, key = merge_memory((), (obs_at(5, 0, 1.0, px=300), obs_at(5.05, 0, 1.0, px=200)), P, 0)
    assert len(mem) == 1 and key == 1


def flat_obs(hull: np.ndarray, px: int = 500) -> Observation:
    centre, radius = enclosing_circle(hull)
    lo, hi = hull.min(axis=0), hull.max(axis=0)
    return Observation(1000, np.array([*lo, 0.1]), np.array([*hi, 8.0]), centre, radius, hull[0], 3.0, px,
                       False, False, hull)


def test_views_of_a_box_merge_into_the_hull_of_both():
    front = box_polygon((4.5, 0.0), (1.0, 3.0), 0.0)  # face x = 4 swept 1 m
    side = box_polygon((5.5, -1.0), (3.0, 1.0), 0.0)  # face y = -1.5 swept 1 m: overlaps at the corner
    mem, key = merge_memory((), (flat_obs(front),), P, 0)
    mem, key = merge_memory(mem, (flat_obs(side, px=300),), P, key)
    assert len(mem) == 1 and key == 1
    np.testing.assert_array_equal(mem[0].hull_xy, convex_hull(np.concatenate([front, side])))
    centre, radius = enclosing_circle(mem[0].hull_xy)
    np.testing.assert_array_equal(mem[0].centre_xy, centre)
    assert mem[0].radius_m == radius
    np.testing.assert_allclose(mem[0].box_min_xy, [4.0, -1.5])
    np.testing.assert_allclose(mem[0].box_max_xy, [7.0, 1.5])


def test_boxes_whose_circles_overlap_but_polygons_do_not_stay_apart():
    # two walls along a 2 m corridor: their circumcircles overlap across it, the walls do not
    left, right = box_polygon((6.0, 1.5), (8.0, 1.0), 0.0), box_polygon((6.0, -1.5), (8.0, 1.0), 0.0)
    a, b = flat_obs(left), flat_obs(right)
    assert a.radius_m + b.radius_m > math.dist(a.centre_xy, b.centre_xy)
    mem, key = merge_memory((), (a, b), P, 0)
    assert len(mem) == 2 and key == 2
    np.testing.assert_array_equal(mem[0].hull_xy, left)
    np.testing.assert_array_equal(mem[1].hull_xy, right)


def test_a_circle_beside_a_polygon_is_kept_apart_by_the_polygon():
    wall = convex_hull(box_polygon((6.0, 0.0), (8.0, 1.0), 0.0))  # circumradius 4.03 m
    pole = obs_at(6.0, 1.6, 0.5)  # 0.6 m off the wall's side, well inside its circle
    mem, key = merge_memory((), (flat_obs(wall), pole), P, 0)
    assert len(mem) == 2 and key == 2 and mem[1].hull_xy is None and mem[1].radius_m == 0.5
    touching = obs_at(6.0, 0.9, 0.5)  # reaches 0.1 m into the wall: the same obstacle
    mem, key = merge_memory(mem, (touching,), P, key)
    assert len(mem) == 2 and key == 2
    np.testing.assert_array_equal(mem[0].hull_xy, wall)


def test_a_polygon_once_known_stays():
    hull = convex_hull(box_polygon((5.0, 0.0), (2.0, 2.0), 0.3))
    round_first, _ = merge_memory((), (obs_at(5.0, 0.0, 1.2, px=400),), P, 0)
    assert round_first[0].hull_xy is None
    mem, _ = merge_memory(round_first, (flat_obs(hull, px=100),), P, 1)
    assert mem[0].estimate_grade == GRADE_FIT and mem[0].estimate_px == 400  # the grade rule as before
    np.testing.assert_array_equal(mem[0].hull_xy, hull)
    centre, radius = enclosing_circle(hull)
    np.testing.assert_array_equal(mem[0].centre_xy, centre)
    better_round = obs_at(5.0, 0.0, 1.0, px=900)
    mem, _ = merge_memory(mem, (better_round,), P, 1)
    assert mem[0].estimate_px == 900
    np.testing.assert_array_equal(mem[0].hull_xy, hull)  # the round estimate changes neither
    np.testing.assert_array_equal(mem[0].centre_xy, centre)
    assert mem[0].radius_m == radius


def test_memory_from_a_fly_past_remembers_obstacles_behind():
    cyls = [Cyl(16.0, -1.5, 1.0), Cyl(20.0, -4.5, 1.2, label=SEG_OBSTACLE_BASE + 1)]
    mem, key = (), 0
    for x in np.arange(10.0, 24.0, 0.5):  # fly east past both; the camera looks ahead only
        obs = perceive(render(cyls, pos=(x, -3.0, 3.0)), P, frozenset())
        mem, key = merge_memory(mem, obs, P, key)
    assert len(mem) == 2 and key == 2
    for m, c in zip(mem, cyls, strict=True):
        assert math.hypot(*(m.centre_xy - np.array([c.x, c.y]))) < 0.15
        assert abs(m.radius_m - c.radius) < 0.2
    # the last frame sees neither, yet both are remembered
    assert perceive(render(cyls, pos=(23.5, -3.0, 3.0)), P, frozenset()) == ()


def test_closed_loop_oapf_with_perception_in_the_loop():
    """1 UAV through the paper scenario, memory built only from rendered camera frames."""
    sc = scenario.load("paper", n=1)
    cyls = [Cyl(o.x_m, o.y_m, o.radius_m, o.height_m, SEG_OBSTACLE_BASE + i) for i, o in enumerate(sc.obstacles)]
    start, target = np.array(sc.starts_xy[0]), np.array(sc.targets_xy[0])
    pos, vel, state, memory, key = start.copy(), np.zeros(2), PlannerState(), (), 0
    clearance = math.inf
    for _ in range(int(3 * sc.nominal_time_s(P.v_max_mps) / P.dt_s)):
        me = Own(0, pos, vel, start, target)
        heading = pl.heading_xy(me, P)
        cam = render(cyls, pos=(pos[0], pos[1], sc.altitude_m), yaw=math.atan2(heading[1], heading[0]))
        memory, key = merge_memory(memory, perceive(cam, P, frozenset()), P, key)
        out = pl.oapf(me, (), memory, state, P)
        state, vel = out.state, out.vel_cmd_xy
        pos = pos + vel * P.dt_s
        clearance = min(clearance, *(math.hypot(pos[0] - c.x, pos[1] - c.y) - c.radius - P.r_uav_m for c in cyls))
        if math.hypot(*(pos - target)) < P.eps_goal_m:
            break
    assert math.hypot(*(pos - target)) < P.eps_goal_m
    assert clearance > 0.0
    assert len(memory) == len(cyls)  # one remembered obstacle per cylinder, no ghosts
    for m in memory:
        assert min(math.hypot(m.centre_xy[0] - c.x, m.centre_xy[1] - c.y) for c in cyls) < 0.15
