"""The seeded scenario families random-boxes-K, crossing-G and circle-N (random-K: test_scenario.py).

The rules are checked with geometry of the test's own: footprints sampled along their edges,
and a grid of its own with scipy's connected-component labelling for solvability."""

import math

import numpy as np
import pytest
from scipy import ndimage, spatial

from swarm.core import scenario
from swarm.core.errors import ScenarioError
from tools import bench_mc

R_UAV = 0.3
STEP = 0.01  # [m] between sampled edge points
FAMILIES = ["random-boxes-4", "random-boxes-6", "random-boxes-10", "crossing-2", "crossing-3", "crossing-4", "circle-8"]


def outline(ob):
    """Points along a box's footprint edges, STEP apart, and its corners."""
    c, s = math.cos(ob.yaw_rad), math.sin(ob.yaw_rad)
    hx, hy = ob.size_m[0] / 2, ob.size_m[1] / 2
    corners = np.array([(ob.x_m + c * u - s * v, ob.y_m + s * u + c * v)
                        for u, v in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))])
    edges = [np.linspace(a, b, int(math.dist(a, b) / STEP) + 2) for a, b in zip(corners, np.roll(corners, -1, 0))]
    return np.concatenate(edges), corners


def inside(ob, pts):
    """Which of the points (k, 2) lie in the box's footprint."""
    d = np.atleast_2d(pts) - (ob.x_m, ob.y_m)
    c, s = math.cos(ob.yaw_rad), math.sin(ob.yaw_rad)
    u, v = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    return (np.abs(u) <= ob.size_m[0] / 2) & (np.abs(v) <= ob.size_m[1] / 2)


def clearance(ob, p):
    """Distance from p to the box's footprint, 0 inside (within STEP)."""
    return 0.0 if inside(ob, p)[0] else float(np.hypot(*(outline(ob)[0] - p).T).min())


def box_gap(a, b):
    """Distance between two box footprints, 0 where one has a corner in the other (within STEP)."""
    (ea, ca), (eb, cb) = outline(a), outline(b)
    if inside(a, cb).any() or inside(b, ca).any():
        return 0.0
    return float(spatial.cKDTree(eb).query(ea)[0].min())


def components(points, obstacles, cell=0.1):
    """The free component of each point (0: blocked) on a grid of `cell` [m] around everything,
    cells inside a box footprint or within r_uav of one of its edges blocked."""
    pts = np.array(points)
    lo = np.minimum(pts.min(0), min(((o.x_m - 5, o.y_m - 5) for o in obstacles), default=(0, 0))) - 6
    hi = np.maximum(pts.max(0), max(((o.x_m + 5, o.y_m + 5) for o in obstacles), default=(0, 0))) + 6
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], cell), np.arange(lo[1], hi[1], cell), indexing="ij")
    flat = np.stack([gx.ravel(), gy.ravel()], 1)
    blocked = np.zeros(len(flat), bool)
    for ob in obstacles:
        _, corners = outline(ob)
        near = np.flatnonzero(np.hypot(flat[:, 0] - ob.x_m, flat[:, 1] - ob.y_m) <= ob.footprint_radius_m + R_UAV + cell)
        q = flat[near]
        d = np.full(len(q), np.inf)
        for a, b in zip(corners, np.roll(corners, -1, 0)):  # distance to each edge segment
            t = np.clip((q - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            d = np.minimum(d, np.hypot(*(q - a - t[:, None] * (b - a)).T))
        blocked[near] |= inside(ob, q) | (d < R_UAV)
    labels, _ = ndimage.label(~blocked.reshape(gx.shape))
    return [labels[round((x - lo[0]) / cell), round((y - lo[1]) / cell)] for x, y in pts]


@pytest.mark.parametrize("name", FAMILIES)
def test_a_family_is_deterministic_and_its_layout_does_not_depend_on_n(name):
    full = scenario.load(name, 20, 3)
    assert full == scenario.load(name, 20, 3)
    assert scenario.seeded(name)
    for n in range(1, 21):
        sc = scenario.load(name, n, 3)
        assert sc.obstacles == full.obstacles and sc.n == n and len(sc.targets_xy) == n
    assert scenario.load(name, 20, 4) != full  # another seed, another layout


@pytest.mark.parametrize("name", FAMILIES + ["circle-2"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_every_n_from_1_to_20_gives_distinct_starts_and_targets_outside_every_obstacle(name, seed):
    for n in range(1, 21):
        sc = scenario.load(name, n, seed)
        assert sc.n == n
        for pts in (sc.starts_xy, sc.targets_xy):
            assert min((math.dist(a, b) for i, a in enumerate(pts) for b in pts[:i]), default=2.0) >= 2.0 - 1e-9
        for p in sc.starts_xy + sc.targets_xy:
            assert all(ob.surface_distance_m(p) > 0 for ob in sc.obstacles)


@pytest.mark.parametrize("count", [4, 6, 10])
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_random_boxes_keep_every_rule_of_the_family(count, seed):
    sc = scenario.load(f"random-boxes-{count}", 5, seed)
    paper = scenario.load("paper")
    assert sc.name == f"random-boxes-{count}-s{seed}" and len(sc.obstacles) == count
    assert sc.starts_xy == paper.starts_xy and sc.targets_xy == paper.targets_xy
    for ob in sc.obstacles:
        assert ob.shape == "box" and ob.height_m == 8.0 and 0.0 <= ob.yaw_rad < math.pi
        assert all(1.0 <= side <= 3.0 for side in ob.size_m[:2])
        assert 10.0 <= ob.x_m <= 33.0 and -7.0 <= ob.y_m <= 7.0
        for p in sc.starts_xy + sc.targets_xy:
            assert clearance(ob, p) >= 6.0 - STEP
    for i, a in enumerate(sc.obstacles):
        for b in sc.obstacles[:i]:
            assert box_gap(a, b) >= 2 * R_UAV + 1.0 - STEP
    # one box across the leader's straight line, between its start and its slot
    assert any(inside(ob, np.c_[np.arange(0.0, 45.0, STEP), np.zeros(4500)]).any() for ob in sc.obstacles)
    ids = components(sc.starts_xy + sc.targets_xy, sc.obstacles)
    for i in range(sc.n):  # every UAV's start and slot in one free component
        assert ids[i] == ids[sc.n + i] != 0


def test_random_boxes_with_many_uavs_keep_6_m_from_every_box():
    sc = scenario.load("random-boxes-10", 20, 2)
    for p in sc.starts_xy + sc.targets_xy:
        assert all(ob.surface_distance_m(p) >= 6.0 for ob in sc.obstacles)


def test_crossing_4_seed_0_is_rvo2_blocks_at_a_fifth():
    sc = scenario.load("crossing-4", 20, 0)
    assert sc.name == "crossing-4-s0"
    assert {(o.x_m, o.y_m, o.size_m, o.yaw_rad) for o in sc.obstacles} == \
        {(x, y, (6.0, 6.0, 8.0), 0.0) for x in (-5.0, 5.0) for y in (-5.0, 5.0)}
    for qx, qy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        corner = {p for p in sc.starts_xy if (p[0] * qx > 0 and p[1] * qy > 0)}
        block = {(qx * (11.0 + 2 * a), qy * (11.0 + 2 * b)) for a in range(3) for b in range(3)}
        assert len(corner) == 5 and corner <= block  # five per corner on its 2 m grid from (11, 11) m
        assert (qx * 11.0, qy * 11.0) in corner
    assert sc.targets_xy == tuple((-x, -y) for x, y in sc.starts_xy)
    assert [sc.starts_xy[i] for i in range(4)] == [(11.0, 11.0), (-11.0, 11.0), (-11.0, -11.0), (11.0, -11.0)]


@pytest.mark.parametrize("groups,angles", [(2, (45, 225)), (3, (45, 165, 285)), (4, (45, 135, 225, 315))])
def test_crossing_groups_sit_at_their_angles_and_fly_to_the_antipode(groups, angles):
    sc = scenario.load(f"crossing-{groups}", 20, 0)
    for i, (s, t) in enumerate(zip(sc.starts_xy, sc.targets_xy)):
        assert t == (-s[0], -s[1])
        if i < groups:  # each group's first UAV, 11 sqrt(2) m out along its angle
            assert math.hypot(*s) == pytest.approx(11 * math.sqrt(2))
            assert math.degrees(math.atan2(s[1], s[0])) % 360 == pytest.approx(angles[i])
        else:  # the rest 2 m grid steps away from their group's first
            first = sc.starts_xy[i % groups]
            assert math.hypot(*s) > math.hypot(*first)
            assert (math.dist(s, first) / 2.0) ** 2 == pytest.approx(round((math.dist(s, first) / 2.0) ** 2))


@pytest.mark.parametrize("groups", [2, 3, 4])
@pytest.mark.parametrize("seed", [0, 1, 2, 5])
def test_crossing_keeps_the_cross_open_and_every_start_clear(groups, seed):
    sc = scenario.load(f"crossing-{groups}", 20, seed)
    boxes = sc.obstacles
    for ob, (qx, qy) in zip(boxes, ((1, 1), (-1, 1), (-1, -1), (1, -1))):
        assert all(5.0 <= side <= 6.5 for side in ob.size_m[:2]) and ob.height_m == 8.0
        assert abs(ob.x_m - 5.0 * qx) <= 0.5 and abs(ob.y_m - 5.0 * qy) <= 0.5
        assert abs(ob.yaw_rad) <= math.radians(10.0)
        for p in sc.starts_xy + sc.targets_xy:
            assert clearance(ob, p) >= 3.0 - STEP
    for i, a in enumerate(boxes):
        for b in boxes[:i]:
            assert box_gap(a, b) >= 2 * R_UAV + 1.0 - STEP  # every arm of the cross at least this wide
    assert len(set(components([(0.0, 0.0), *sc.starts_xy, *sc.targets_xy], boxes)) - {0}) == 1  # all through the centre


def test_crossing_seeds_jitter_the_layout():
    a, b = scenario.load("crossing-4", 8, 1), scenario.load("crossing-4", 8, 2)
    assert a.obstacles != b.obstacles and a.starts_xy != b.starts_xy
    assert scenario.load("crossing-4", 8, 1).obstacles != scenario.load("crossing-4", 8, 0).obstacles


@pytest.mark.parametrize("n", [1, 2, 3, 8, 20, 50])
def test_circle_seed_0_is_symmetric(n):
    sc = scenario.load("circle-4", n, 0)
    assert sc.n == n and sc.obstacles == ()
    radius = max(8.0, 1.25 / math.sin(math.pi / n)) if n > 1 else 8.0
    for i, (s, t) in enumerate(zip(sc.starts_xy, sc.targets_xy)):
        assert t == (-s[0], -s[1])
        assert s == pytest.approx((radius * math.cos(2 * math.pi * i / n), radius * math.sin(2 * math.pi * i / n)))
    if n > 1:
        assert min(math.dist(a, b) for i, a in enumerate(sc.starts_xy) for b in sc.starts_xy[:i]) >= 2.5 - 1e-9


def test_circle_n_defaults_to_its_parameter_and_seeds_jitter_the_starts():
    assert scenario.load("circle-8").n == 8
    assert scenario.load("circle-8", 12, 3) == scenario.load("circle-12", None, 3)
    base = scenario.load("circle-8", None, 0)
    for seed in (1, 2):
        sc = scenario.load("circle-8", None, seed)
        assert sc.starts_xy != base.starts_xy
        assert sc.starts_xy != scenario.load("circle-8", None, 3 - seed).starts_xy
        for s, t, s0 in zip(sc.starts_xy, sc.targets_xy, base.starts_xy):
            assert t == (-s[0], -s[1])
            assert abs(math.hypot(*s) - 8.0) <= 0.1 + 1e-9
            dang = math.remainder(math.atan2(s[1], s[0]) - math.atan2(s0[1], s0[0]), 2 * math.pi)
            assert abs(dang) <= 0.02 + 1e-9


@pytest.mark.parametrize("name,needle", [
    ("random-boxes-5", "write e.g. random-boxes-6"),
    ("random-boxes-x", "write e.g. random-boxes-6"),
    ("crossing-7", "G = 2, 3 or 4 groups; write e.g. crossing-4"),
    ("circle-1", "N = 2 to 50 UAVs; write e.g. circle-8"),
    ("circle-51", "N = 2 to 50"),
    ("circle-x", "write e.g. circle-8"),
    ("random-5", "write e.g. random-6"),
])
def test_a_bad_family_parameter_is_one_line_naming_the_fix(name, needle):
    with pytest.raises(ScenarioError, match=needle) as err:
        scenario.load(name)
    assert "\n" not in str(err.value) and repr(name) in str(err.value)
    assert not scenario.seeded(name)


def test_bad_n_for_a_family_names_the_range():
    with pytest.raises(ScenarioError, match="--n 51"):
        scenario.load("crossing-4", 51)
    with pytest.raises(ScenarioError, match="--n 0"):
        scenario.load("circle-4", 0)


def test_gap_between_footprints():
    box = lambda x, y, sx=2.0, sy=2.0, yaw=0.0: scenario.Obstacle("box", x, y, 8.0, size_m=(sx, sy, 8.0), yaw_rad=yaw)  # noqa: E731
    cyl = scenario.Obstacle("cylinder", 0.0, 5.0, 8.0, radius_m=1.0)
    assert scenario.gap_m(box(0, 0), box(5, 0)) == pytest.approx(3.0)
    assert scenario.gap_m(box(0, 0), box(3, 3)) == pytest.approx(math.sqrt(2))  # corner to corner
    assert scenario.gap_m(box(0, 0), box(3, 0, yaw=math.pi / 4)) == pytest.approx(2 - math.sqrt(2))  # edge to corner
    assert scenario.gap_m(box(0, 0), box(1, 1)) <= 0.0
    assert scenario.gap_m(box(0, 0, 10, 10), box(0, 0)) <= 0.0  # one inside the other
    assert scenario.gap_m(box(0, 0), cyl) == scenario.gap_m(cyl, box(0, 0)) == pytest.approx(3.0)
    for a, b in ((box(0, 0, 3, 1, 0.4), box(2.5, 1.7, 1.2, 2.8, 2.0)), (box(20, 0, 1.5, 2.5, 1.0), box(23, 2, 1, 3, 0.1))):
        assert scenario.gap_m(a, b) == pytest.approx(box_gap(a, b), abs=STEP)


def test_bench_mc_grid_runs_every_seed_of_every_family():
    names = ["random-boxes-6", "crossing-3", "circle-5"]
    tasks = bench_mc.grid(["oapf"], ["cbf"], [1, 20], names, range(0, 3))
    assert len(tasks) == 2 * 3 * 3
    for name in names:
        assert sorted(t.seed for t in tasks if t.scenario == name) == [0, 0, 1, 1, 2, 2]
    with pytest.raises(ScenarioError, match="crossing-5"):
        bench_mc.grid(["oapf"], ["cbf"], [1], ["crossing-5"], range(1))
