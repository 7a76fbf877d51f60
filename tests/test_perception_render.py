"""Perception on frames that PyBullet really renders: the scenario parser, the world model
(`WorldSim.render`), the message builder (`camera_msg`) and, once, the codec, then `perceive`
and `merge_memory` - against the known scene geometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.geometry import box_polygon, polygon_distance
from agents.perception import Observation, merge_memory, perceive
from swarm.core import codec, scenario
from swarm.core.config import PlannerParams, WorldParams
from swarm.core.messages import SEG_OBSTACLE_BASE, Camera, Header
from world.frames import camera_msg
from world.kinematics import Kin
from world.sim import CAM_FORWARD_OFFSET_M, WorldSim

P = PlannerParams()
WP = WorldParams()
HDR = Header("r", "world", 1, 0, 0.0)
EYE_M = WP.r_uav_m + CAM_FORWARD_OFFSET_M  # camera ahead of the UAV centre [m]
HALF_FOV_DEG = WP.cam_fov_deg / 2.0  # square image: horizontal = vertical field of view
CENTRE_TOL_M, RADIUS_TOL_M = 0.15, 0.2


def toml(starts, cylinders=(), boxes=()) -> str:
    """Scenario text: `starts` [(x, y)], `cylinders` [(x, y, r[, height])], `boxes` [(x, y, (sx, sy, sz), yaw)],
    obstacle indices in that order (cylinders first)."""
    lines = ["altitude = 3.0",
             "starts = [" + ", ".join(f"[{x!r}, {y!r}]" for x, y in starts) + "]",
             "targets = [" + ", ".join(f"[{500.0 + 10 * i}, 500.0]" for i in range(len(starts))) + "]"]
    for x, y, r, *h in cylinders:
        lines += ["[[obstacles]]", 'shape = "cylinder"', f"x = {x!r}", f"y = {y!r}",
                  f"radius = {r!r}", f"height = {h[0] if h else 8.0!r}"]
    for x, y, size, yaw in boxes:
        lines += ["[[obstacles]]", 'shape = "box"', f"x = {x!r}", f"y = {y!r}",
                  f"size = [{size[0]!r}, {size[1]!r}, {size[2]!r}]", f"yaw = {yaw!r}"]
    return "\n".join(lines) + "\n"


def eye_xy(pose) -> np.ndarray:
    x, y, yaw = pose
    return np.array([x + EYE_M * math.cos(yaw), y + EYE_M * math.sin(yaw)])


def ahead(pose, surface_dist_m: float, bearing_deg: float, radius_m: float) -> tuple[float, float]:
    """Centre of a cylinder of `radius_m` whose nearest surface point is `surface_dist_m` from
    the camera of a UAV at `pose`, at `bearing_deg` from its heading (positive to the left)."""
    e = eye_xy(pose)
    a = pose[2] + math.radians(bearing_deg)
    return (float(e[0] + (surface_dist_m + radius_m) * math.cos(a)),
            float(e[1] + (surface_dist_m + radius_m) * math.sin(a)))


def render(sc: scenario.Scenario, poses: dict[int, tuple[float, float, float]], uav_id: int = 0) -> Camera:
    with WorldSim(sc, WorldParams()) as w:
        for i, (x, y, yaw) in poses.items():
            w.set_kin(i, Kin((x, y), (0.0, 0.0), yaw))
        return camera_msg(HDR, uav_id, w.render(uav_id))


def by_label(obs: tuple[Observation, ...]) -> dict[int, list[Observation]]:
    out: dict[int, list[Observation]] = {}
    for o in obs:
        out.setdefault(o.label, []).append(o)
    return out


def assert_cylinder(o: Observation, x: float, y: float, r: float) -> None:
    err_c = math.dist(o.centre_xy, (x, y))
    assert err_c <= CENTRE_TOL_M, f"label {o.label}: centre {o.centre_xy} is {err_c:.3f} m from ({x}, {y})"
    assert abs(o.radius_m - r) <= RADIUS_TOL_M, f"label {o.label}: radius {o.radius_m:.3f} for {r}"


def box_distance(box, xy) -> float:
    """Signed horizontal distance from `xy` to a box's footprint rectangle [m] (negative inside)."""
    bx, by, size, yaw = box
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = xy[0] - bx, xy[1] - by
    qx, qy = abs(c * dx + s * dy) - size[0] / 2, abs(-s * dx + c * dy) - size[1] / 2
    return math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)


def same_observations(a: tuple[Observation, ...], b: tuple[Observation, ...]) -> bool:
    """Field-by-field equality (the arrays exactly)."""
    return len(a) == len(b) and all(
        all(np.array_equal(getattr(oa, f), getattr(ob, f)) for f in Observation.__dataclass_fields__)
        for oa, ob in zip(a, b))


def fully_in_view(pose, x, y, r, margin_deg=2.0) -> bool:
    """The cylinder's whole horizontal angular extent lies inside the field of view."""
    e = eye_xy(pose)
    d = math.dist(e, (x, y))
    bearing = math.degrees(math.remainder(math.atan2(y - e[1], x - e[0]) - pose[2], 2 * math.pi))
    return abs(bearing) + math.degrees(math.asin(r / d)) < HALF_FOV_DEG - margin_deg


# -- one cylinder at known distances and bearings ------------------------------------------------

POSES = [(0.0, 0.0, 0.0), (7.0, -4.0, 2.2), (-3.0, 5.0, -1.1)]


@pytest.mark.parametrize("pose", POSES, ids=["level", "yaw+2.2", "yaw-1.1"])
@pytest.mark.parametrize("dist,bearing,radius", [
    (2.0, 0.0, 0.8), (2.5, -20.0, 0.5), (3.0, 25.0, 1.5), (4.0, -35.0, 1.0),
    (5.0, 10.0, 1.2), (5.8, -30.0, 0.6), (5.8, 38.0, 0.5),
])
def test_single_cylinder_centre_and_radius(pose, dist, bearing, radius):
    x, y = ahead(pose, dist, bearing, radius)
    sc = scenario.parse(toml([pose[:2]], [(x, y, radius)]), "test.toml")
    obs = perceive(render(sc, {0: pose}), P, frozenset())
    assert [o.label for o in obs] == [SEG_OBSTACLE_BASE], obs
    o = obs[0]
    assert o.nearest_m == pytest.approx(dist, abs=0.05)
    if fully_in_view(pose, x, y, radius):
        assert not o.clipped
    if not o.clipped:
        assert o.fitted
        assert_cylinder(o, x, y, radius)


def test_cylinder_cut_by_the_image_side_is_flagged_clipped():
    pose = (0.0, 0.0, 0.0)
    x, y = ahead(pose, 2.0, 40.0, 1.5)  # straddles the left image edge
    sc = scenario.parse(toml([pose[:2]], [(x, y, 1.5)]), "test.toml")
    (o,) = perceive(render(sc, {0: pose}), P, frozenset())
    assert o.clipped and o.label == SEG_OBSTACLE_BASE


@pytest.mark.parametrize("dist", [6.3, 7.5, 12.0])
@pytest.mark.parametrize("pose", POSES[:2], ids=["level", "yaw+2.2"])
def test_cylinder_beyond_dis_threshold_is_not_reported(pose, dist):
    assert dist > P.dis_threshold_m
    x, y = ahead(pose, dist, 5.0, 1.0)
    sc = scenario.parse(toml([pose[:2]], [(x, y, 1.0)]), "test.toml")
    cam = render(sc, {0: pose})
    assert np.any(cam.seg == SEG_OBSTACLE_BASE), "the cylinder should be in the frame"
    assert perceive(cam, P, frozenset()) == ()


# -- a mixed scene: labels map to obstacle indices ------------------------------------------------

YAWED = (12.0, -6.0, 0.9)
SCENE_CYLS = [  # (surface distance from the camera, bearing, radius); no view occludes another
    (2.5, 12.0, 0.6),  # 0
    (4.2, 33.0, 0.8),  # 1
    (5.5, -25.0, 0.6),  # 2
    (3.5, -42.0, 0.7),  # 3: cut by the right image side
    (8.0, -3.0, 1.2),  # 4: beyond dis_threshold, 20 m tall: seen above the box
    (15.0, -10.0, 1.5),  # 5: far beyond, 20 m tall
]
FAR_HEIGHT_M = 20.0
SCENE_BOX = (4.0, -8.0, (1.2, 0.8, 6.0), 0.6)  # surface distance, bearing, size, yaw


def mixed_scene(pose):
    cyls = [(*ahead(pose, d, b, r), r) for d, b, r in SCENE_CYLS]
    tall = [(*c, FAR_HEIGHT_M) if d > P.dis_threshold_m else c for c, (d, _, _) in zip(cyls, SCENE_CYLS)]
    d, b, size, yaw = SCENE_BOX
    box = (*ahead(pose, d, b, math.hypot(size[0], size[1]) / 2), size, yaw)  # index len(cyls)
    return scenario.parse(toml([pose[:2]], tall, [box]), "test.toml"), cyls, box


def test_mixed_scene_labels_positions_and_threshold():
    sc, cyls, box = mixed_scene(YAWED)
    cam = render(sc, {0: YAWED})
    assert all(np.any(cam.seg == SEG_OBSTACLE_BASE + k) for k in range(len(sc.obstacles))), \
        "every obstacle, the far ones too, should be in the frame"
    obs = perceive(cam, P, frozenset())
    labels = by_label(obs)
    box_label = SEG_OBSTACLE_BASE + len(cyls)
    assert set(labels) == {SEG_OBSTACLE_BASE + k for k in (0, 1, 2, 3)} | {box_label}, obs
    assert all(len(v) == 1 for v in labels.values()), obs
    e = eye_xy(YAWED)
    for k, (x, y, r) in enumerate(cyls):
        true_near = math.dist(e, (x, y)) - r
        got = labels.get(SEG_OBSTACLE_BASE + k)
        if true_near > P.dis_threshold_m:
            assert got is None, f"obstacle {k} at {true_near:.2f} m reported"
            continue
        (o,) = got
        # the label names the obstacle: its index's cylinder is the nearest true one
        nearest = min(range(len(sc.obstacles)),
                      key=lambda j: math.dist(o.centre_xy, (sc.obstacles[j].x_m, sc.obstacles[j].y_m)))
        assert nearest == k
        assert o.nearest_m == pytest.approx(true_near, abs=0.05)
        assert o.clipped == (not fully_in_view(YAWED, x, y, r)), (k, o)
        if not o.clipped:
            assert_cylinder(o, x, y, r)
    # the yawed box: right distance, the nearest point on its surface, the footprint about it
    (ob,) = labels[box_label]
    bx, by, size, yaw = box
    assert ob.nearest_m == pytest.approx(box_distance(box, e), abs=0.05)
    assert abs(box_distance(box, ob.closest_xy)) <= 0.03
    assert math.dist(ob.centre_xy, (bx, by)) <= 0.2
    assert 0.4 <= ob.radius_m <= math.hypot(size[0], size[1]) / 2 + 0.1
    c, s = math.cos(yaw), math.sin(yaw)
    corners = [(bx + c * sx * size[0] / 2 - s * sy * size[1] / 2,
                by + s * sx * size[0] / 2 + c * sy * size[1] / 2) for sx in (-1, 1) for sy in (-1, 1)]
    lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
    assert np.all(ob.box_min_world[:2] >= lo - 0.03) and np.all(ob.box_max_world[:2] <= hi + 0.03)
    assert ob.box_max_world[2] <= size[2] + 0.03


def test_wire_form_gives_identical_observations():
    sc, _, _ = mixed_scene(YAWED)
    cam = render(sc, {0: YAWED})
    wire = codec.decode(codec.encode(cam), Camera)
    assert np.array_equal(wire.depth_mm, cam.depth_mm) and np.array_equal(wire.seg, cam.seg)
    a, b = perceive(cam, P, frozenset()), perceive(wire, P, frozenset())
    assert len(a) == 5
    assert same_observations(a, b)


# -- other UAV bodies ----------------------------------------------------------------------------

@pytest.mark.parametrize("other_id", [1, 2])
def test_other_uav_body_is_an_obstacle_unless_a_live_neighbour(other_id):
    me = (0.0, 0.0, 0.3)
    starts = [(0.0, 0.0), (-10.0, 10.0), (-10.0, -10.0)]
    ox, oy = ahead(me, 2.5, -10.0, WP.r_uav_m)
    sc = scenario.parse(toml(starts, [(*ahead(me, 3.5, 25.0, 0.7), 0.7)]), "test.toml")
    cam = render(sc, {0: me, other_id: (ox, oy, 0.0)})
    uav_label = 1 + other_id
    assert np.any(cam.seg == uav_label)

    obs = perceive(cam, P, frozenset())
    labels = by_label(obs)
    assert set(labels) == {uav_label, SEG_OBSTACLE_BASE}, obs
    (o,) = labels[uav_label]
    assert math.dist(o.centre_xy, (ox, oy)) <= 0.3
    assert o.nearest_m == pytest.approx(math.dist(eye_xy(me), (ox, oy)) - WP.r_uav_m, abs=0.05)

    other = 3 - other_id  # the remaining UAV, out of view: listing it changes nothing
    assert same_observations(perceive(cam, P, frozenset({other})), obs)
    live = perceive(cam, P, frozenset({other_id}))
    assert [o.label for o in live] == [SEG_OBSTACLE_BASE]


# -- memory over a fly-past ----------------------------------------------------------------------

def test_memory_over_a_real_fly_past_keeps_one_entry():
    cx, cy, r = 10.0, 2.5, 1.0
    sc = scenario.parse(toml([(0.0, 0.0)], [(cx, cy, r)]), "test.toml")
    memory, next_key, seen_from, beside_or_behind = (), 0, None, 0
    with WorldSim(sc, WorldParams()) as w:
        for x in np.arange(0.0, 16.01, 0.5):
            w.set_kin(0, Kin((float(x), 0.0), (2.0, 0.0), 0.0))
            cam = camera_msg(HDR, 0, w.render(0))
            obs = perceive(cam, P, frozenset())
            assert all(o.label == SEG_OBSTACLE_BASE for o in obs)
            if obs and seen_from is None:
                seen_from = float(x)
            memory, next_key = merge_memory(memory, obs, P, next_key)
            if seen_from is not None:
                assert len(memory) == 1, (x, memory)
                assert memory[0].key == 0
            # nearest angular edge of the cylinder from the heading: beyond the field of view it is
            # beside or behind the UAV, not seen, and still remembered
            d = math.hypot(cx - x - EYE_M, cy)
            edge = math.degrees(math.atan2(cy, cx - x - EYE_M) - math.asin(r / d))
            if edge > HALF_FOV_DEG + 3:
                assert obs == (), x
                beside_or_behind += 1
    assert seen_from is not None and seen_from < cx - 4
    assert next_key == 1 and beside_or_behind >= 8
    (ob,) = memory
    assert math.dist(ob.centre_xy, (cx, cy)) <= CENTRE_TOL_M
    assert abs(ob.radius_m - r) <= RADIUS_TOL_M
    assert ob.estimate_grade == 2  # a whole, fitted view was kept


# -- boxes: remembered as convex polygons --------------------------------------------------------

BOX_SIZE = (3.0, 2.0, 8.0)
VERTEX_TOL_M = 0.1  # a hull vertex outside the true box by more than this must be swept, unseen
DIST_TOL_M = 0.05  # camera and UAV to the hull against the true box (pixel sampling cuts corners)
COVER_TOL_M = 0.05  # a point of a seen face from the hull, plus the face's length in one pixel there
PIXEL_RAD = 2.0 * math.tan(math.radians(HALF_FOV_DEG)) / WP.cam_width_px  # one pixel's angle near the axis


def truth_polygon(box) -> np.ndarray:
    bx, by, size, yaw = box
    return box_polygon((bx, by), size[:2], yaw)


def seen_face_points(truth: np.ndarray, eye: np.ndarray, n: int = 30) -> list[tuple[np.ndarray, float]]:
    """Points along the edges of the true footprint that face the camera, each with how far the
    polygon may miss it: COVER_TOL_M plus the length of face one pixel spans there (a face seen
    at a grazing angle ends within a pixel that is not sampled)."""
    out = []
    for a, b in zip(truth, np.roll(truth, -1, axis=0), strict=True):
        if np.array([b[1] - a[1], a[0] - b[0]]) @ (eye - (a + b) / 2) > 0:  # outward normal towards the eye
            along = (b - a) / math.dist(a, b)
            for q in a + np.linspace(0.0, 1.0, n)[:, None] * (b - a):
                sight = q - eye
                grazing = abs(sight[0] * along[1] - sight[1] * along[0]) / math.hypot(*sight)  # sin(incidence)
                out.append((q, COVER_TOL_M + PIXEL_RAD * math.hypot(*sight) / grazing))
    return out


def hidden_behind(v: np.ndarray, truth: np.ndarray, eye: np.ndarray) -> bool:
    """The sight line from the eye to `v` passes through the true box."""
    return any(polygon_distance(eye + t * (v - eye), truth)[0] < 0.0 for t in np.linspace(0.0, 1.0, 200))


def check_polygon(hull: np.ndarray, truth: np.ndarray, eyes: list[np.ndarray], centre, radius) -> None:
    """The footprint polygon against the true box seen from `eyes` (also the circle around it)."""
    area = 0.5 * np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1])
    assert area > 0.0, "counter-clockwise, with an inside"
    for v in hull:
        d = polygon_distance(v, truth)[0]
        assert d <= VERTEX_TOL_M or (d <= P.box_unseen_depth_m and any(hidden_behind(v, truth, e) for e in eyes)), \
            f"vertex {v} is {d:.3f} m outside the box, and in sight"
    for e in eyes:
        for q, tol in seen_face_points(truth, e):
            miss = polygon_distance(q, hull)[0]
            assert miss <= tol, f"the point {q} of a seen face is {miss:.3f} m outside the polygon (> {tol:.3f})"
    assert np.hypot(*(hull - centre).T).max() <= radius + 1e-9, "the circle covers the polygon"


def looking_at(target_xy, bearing_rad: float, dist_m: float) -> tuple[float, float, float]:
    """Pose of a UAV whose eye is `dist_m` from `target_xy`, in direction `bearing_rad` from it,
    looking at it."""
    yaw = bearing_rad + math.pi
    ex, ey = target_xy[0] + dist_m * math.cos(bearing_rad), target_xy[1] + dist_m * math.sin(bearing_rad)
    return ex - EYE_M * math.cos(yaw), ey - EYE_M * math.sin(yaw), yaw


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0, 45.0, 70.0])
@pytest.mark.parametrize("centre_m,offset_deg", [(4.5, 0.0), (5.5, 12.0), (6.5, -15.0)])
def test_a_box_seen_once_is_a_polygon_on_its_seen_faces(yaw_deg, centre_m, offset_deg):
    pose = (1.0, -2.0, 0.4)  # the box's centre at centre_m from the eye, offset_deg from the heading
    e = eye_xy(pose)
    a = pose[2] + math.radians(offset_deg)
    box = (float(e[0] + centre_m * math.cos(a)), float(e[1] + centre_m * math.sin(a)), BOX_SIZE, math.radians(yaw_deg))
    truth = truth_polygon(box)
    sc = scenario.parse(toml([pose[:2]], boxes=[box]), "test.toml")
    (o,) = perceive(render(sc, {0: pose}), P, frozenset())
    assert o.hull_xy is not None and not o.fitted and not o.clipped
    assert 2.5 <= polygon_distance(e, truth)[0] <= 5.5
    check_polygon(o.hull_xy, truth, [e], o.centre_xy, o.radius_m)
    for p in (e, np.array(pose[:2])):  # the camera and the UAV's centre
        assert polygon_distance(p, o.hull_xy)[0] == pytest.approx(polygon_distance(p, truth)[0], abs=DIST_TOL_M)
    assert o.nearest_m == pytest.approx(polygon_distance(e, truth)[0], abs=DIST_TOL_M)


@pytest.mark.parametrize("radius", [0.3, 1.0, 2.0])
def test_cylinders_get_no_polygon_from_any_view(radius):
    sc = scenario.parse(toml([(-20.0, 0.0)], [(0.0, 0.0, radius)]), "test.toml")
    seen = 0
    with WorldSim(sc, WorldParams()) as w:
        for dist in (1.0, 3.0, 5.5):
            for offset in np.arange(-55.0, 56.0, 5.0):  # out to beyond the image sides: slivers
                x, y, yaw = looking_at((0.0, 0.0), 0.7, dist + radius)
                yaw += math.radians(offset)
                w.set_kin(0, Kin((x, y), (0.0, 0.0), yaw))
                for o in perceive(camera_msg(HDR, 0, w.render(0)), P, frozenset()):
                    seen += 1
                    assert o.hull_xy is None, (dist, offset, o)
                    assert o.fitted or o.clipped, (dist, offset, o)
    assert seen >= 50


def test_a_box_seen_from_two_sides_merges_into_one_polygon():
    box = (10.0, 0.0, BOX_SIZE, math.radians(20.0))  # face normals at 20, 110, 200 and 290 degrees
    truth = truth_polygon(box)
    sc = scenario.parse(toml([(0.0, -6.0)], boxes=[box]), "test.toml")
    poses = [looking_at((10.0, 0.0), math.radians(b), 4.8) for b in (245.0, 155.0)]  # two corners: three faces
    runs = []
    for _ in range(2):
        memory, key = (), 0
        with WorldSim(sc, WorldParams()) as w:
            for pose in poses:
                w.set_kin(0, Kin(pose[:2], (0.0, 0.0), pose[2]))
                obs = perceive(camera_msg(HDR, 0, w.render(0)), P, frozenset())
                assert len(obs) == 1 and obs[0].hull_xy is not None
                memory, key = merge_memory(memory, obs, P, key)
                assert len(memory) == 1 and key == 1
        runs.append(memory[0])
    ob = runs[0]
    check_polygon(ob.hull_xy, truth, [eye_xy(p) for p in poses], ob.centre_xy, ob.radius_m)
    assert runs[0].hull_xy.tobytes() == runs[1].hull_xy.tobytes() and runs[0].radius_m == runs[1].radius_m
    # three faces seen: the polygon is nearly the whole box, and its circle the box's
    assert math.dist(ob.centre_xy, box[:2]) <= 0.1
    assert ob.radius_m == pytest.approx(math.hypot(*BOX_SIZE[:2]) / 2, abs=0.1)


def test_memory_over_a_fly_past_a_box_keeps_one_growing_polygon():
    box = (10.0, 2.5, BOX_SIZE, math.radians(20.0))
    truth = truth_polygon(box)
    sc = scenario.parse(toml([(0.0, 0.0)], boxes=[box]), "test.toml")
    memory, next_key, eyes, areas = (), 0, [], []
    with WorldSim(sc, WorldParams()) as w:
        for x in np.arange(0.0, 14.01, 0.5):
            pose = (float(x), -1.0, 0.0)
            w.set_kin(0, Kin(pose[:2], (2.0, 0.0), 0.0))
            obs = perceive(camera_msg(HDR, 0, w.render(0)), P, frozenset())
            memory, next_key = merge_memory(memory, obs, P, next_key)
            if obs:
                assert all(o.hull_xy is not None for o in obs if not o.clipped), x
                eyes += [eye_xy(pose)] * any(not o.clipped for o in obs)
            if memory:
                assert len(memory) == 1 and memory[0].key == 0, (x, memory)
                hull = memory[0].hull_xy
                areas.append(0.5 * np.sum(hull[:, 0] * np.roll(hull[:, 1], -1) - np.roll(hull[:, 0], -1) * hull[:, 1]))
    assert next_key == 1 and len(eyes) >= 2  # near the box its views are cut by the image side
    assert all(b >= a - 1e-9 for a, b in zip(areas, areas[1:], strict=False)), "the polygon only grows"
    (ob,) = memory
    check_polygon(ob.hull_xy, truth, eyes, ob.centre_xy, ob.radius_m)
