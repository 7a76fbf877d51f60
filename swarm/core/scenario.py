"""Scenario files (TOML): the world's obstacles, the UAVs' starts and their target slots.

Format (a contract; unknown fields are ignored so other tools may add their own):

    name = "paper"
    altitude = 3.0                                  # [m]
    starts = [[0.0, 0.0], [-3.464, 2.0]]            # [m]; --n N takes the first N
    goal_offset = [45.0, 0.0]                       # targets = starts + offset
    # or: targets = [[x, y], ...]
    spacing = 4.0                                   # [m] wedge spacing when --n > len(starts)
    # more UAVs than listed starts: the listed ones, then a filled wedge behind the first; the
    # block starts further back / the goal lies further on until every start and slot is 6 m
    # clear of every obstacle (see `generate`)
    [[obstacles]]
    shape = "cylinder"                              # or "box": size = [sx, sy, sz], yaw [rad]
    x = 14.0
    y = 1.2
    radius = 1.5
    height = 8.0

Besides files: the seeded families of FAMILIES (random-K, random-boxes-K, crossing-G, circle-N),
generated from (family, parameter, seed), the obstacles the same for every n.
"""

from __future__ import annotations

import math
import random
import re
import tomllib
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from importlib import resources
from pathlib import Path

from swarm.core.errors import ScenarioError

MAX_UAVS = 50


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle standing on the ground. Footprint: centre (x, y), circumradius."""

    shape: str  # "cylinder" or "box"
    x_m: float
    y_m: float
    height_m: float
    radius_m: float = 0.0  # cylinder
    size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # box full extents
    yaw_rad: float = 0.0  # box

    @property
    def footprint_radius_m(self) -> float:
        if self.shape == "cylinder":
            return self.radius_m
        return math.hypot(self.size_m[0], self.size_m[1]) / 2.0

    def corners_xy(self) -> list[tuple[float, float]]:
        """A box's footprint corners, counter-clockwise [m]."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        hx, hy = self.size_m[0] / 2, self.size_m[1] / 2
        return [(self.x_m + c * u - s * v, self.y_m + s * u + c * v)
                for u, v in ((hx, hy), (-hx, hy), (-hx, -hy), (hx, -hy))]

    def surface_distance_m(self, p: tuple[float, float]) -> float:
        """Signed distance from the point p to the footprint's edge [m], negative inside."""
        if self.shape == "cylinder":
            return math.dist(p, (self.x_m, self.y_m)) - self.radius_m
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = p[0] - self.x_m, p[1] - self.y_m
        qx = abs(c * dx + s * dy) - self.size_m[0] / 2  # in the box's frame
        qy = abs(-s * dx + c * dy) - self.size_m[1] / 2
        return math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)


@dataclass(frozen=True)
class Scenario:
    name: str
    altitude_m: float
    starts_xy: tuple[tuple[float, float], ...]
    targets_xy: tuple[tuple[float, float], ...]
    obstacles: tuple[Obstacle, ...]
    spacing_m: float
    source: str  # where it came from, for messages

    @property
    def n(self) -> int:
        return len(self.starts_xy)

    def nominal_time_s(self, v_max_mps: float) -> float:
        """Straight-line flight time of the farthest UAV at full speed [s]."""
        return max(math.dist(s, t) for s, t in zip(self.starts_xy, self.targets_xy)) / v_max_mps


def builtin_names() -> list[str]:
    return sorted(p.name[:-5] for p in resources.files("swarm.core.scenarios").iterdir()
                  if p.name.endswith(".toml"))


def read_text(name_or_path: str) -> tuple[str, str]:
    """(TOML text, source description) for a built-in name or a file path."""
    if name_or_path in builtin_names():
        res = resources.files("swarm.core.scenarios").joinpath(f"{name_or_path}.toml")
        return res.read_text(encoding="utf-8"), f"built-in scenario {name_or_path!r}"
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(
            f"scenario {name_or_path!r} is neither a built-in ({', '.join(builtin_names())}), a seeded "
            f"family ({', '.join(f.form for f in FAMILIES)}) nor a readable file; pass one of those or a .toml path"
        )
    try:
        return path.read_text(encoding="utf-8"), f"scenario file {str(path)!r}"
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read ({exc}); check the path") from None


def load(name_or_path: str, n: int | None = None, seed: int = 0) -> Scenario:
    """A built-in name, a seeded family's layout drawn with `seed` (FAMILIES: random-K,
    random-boxes-K, crossing-G, circle-N), or a TOML file path."""
    fam, param = _family(name_or_path)
    if fam is not None and param is None and not Path(name_or_path).is_file():
        raise ScenarioError(f"scenario {name_or_path!r}: {fam.form} takes {fam.rule}; write e.g. {fam.example}")
    if fam is not None and param is not None:
        _check_n(n)
        return fam.build(param, seed, n)
    text, source = read_text(name_or_path)
    return parse(text, source, n)


def seeded(name_or_path: str) -> bool:
    """True for a seeded family's layout, the only kind `seed` changes."""
    return _family(name_or_path)[1] is not None


def _check_n(n: int | None) -> None:
    if n is not None and not 1 <= n <= MAX_UAVS:
        raise ScenarioError(f"--n {n} is out of range; choose 1 to {MAX_UAVS}")


def to_toml(sc: Scenario) -> str:
    """The scenario as loaded, as a scenario file (explicit starts and targets)."""
    pts = lambda ps: "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in ps) + "]"  # noqa: E731
    lines = [f"name = {sc.name!r}".replace("'", '"'), f"altitude = {sc.altitude_m!r}",
             f"spacing = {sc.spacing_m!r}", f"starts = {pts(sc.starts_xy)}", f"targets = {pts(sc.targets_xy)}"]
    return "\n".join(lines + [line for ob in sc.obstacles for line in ["", *_obstacle_toml(ob)]]) + "\n"


def _obstacle_toml(ob: Obstacle) -> list[str]:
    lines = ["[[obstacles]]", f'shape = "{ob.shape}"', f"x = {ob.x_m!r}", f"y = {ob.y_m!r}"]
    if ob.shape == "cylinder":
        return lines + [f"radius = {ob.radius_m!r}", f"height = {ob.height_m!r}"]
    return lines + [f"size = [{', '.join(repr(v) for v in ob.size_m)}]", f"yaw = {ob.yaw_rad!r}"]


# --- seeded families: the layout depends on (family, parameter, seed) only, never on n --------

R_UAV_M = 0.3
GRID_M = 0.2  # solvability grid
GRID_MARGIN_M = 5.0  # the grid reaches this far beyond the points and the obstacles

# random-K and random-boxes-K: ALGORITHM.md's Monte Carlo family among the paper's starts and slots
RANDOM_RADIUS_M = (0.8, 1.5)
RANDOM_BOX_SIDE_M = (1.0, 3.0)
RANDOM_HEIGHT_M = 8.0
RANDOM_X_M = (10.0, 33.0)
RANDOM_Y_M = (-7.0, 7.0)
RANDOM_GAP_M = 2 * R_UAV_M + 1.0  # surface gap between obstacles: 2 r_uav + 1 m
RANDOM_CLEAR_M = 6.0  # surface clearance from every start and slot


def random_layout(family: str, count: int, seed: int, n: int | None = None) -> Scenario:
    """`count` obstacles drawn with `seed` among the paper scenario's starts and slots, cylinders
    (family "random": R in [0.8, 1.5] m) or boxes ("random-boxes": sides in [1, 3] m, yaw in
    [0, pi), 8 m high): centres in x [10, 33], y [-7, 7] m, surface gaps >= 2 r_uav + 1 m,
    >= 6 m from every start and slot of the 5-UAV wedge, at least one on the leader's straight
    line, and a path for every UAV on a grid with the obstacles inflated by r_uav. --n > 5
    generates the wedge as for `paper`."""
    obstacles = _random_obstacles(family, count, seed)
    what = "cylinders" if family == "random" else "boxes"
    text = (read_text("paper")[0].split("[[obstacles]]")[0].replace('name = "paper"', f'name = "{family}-{count}-s{seed}"')
            + "".join("\n" + "\n".join(_obstacle_toml(ob)) + "\n" for ob in obstacles))
    return parse(text, f"random layout of {count} {what}, seed {seed}", n)


def _draw_cylinder(rng: random.Random, line_y_m: float | None) -> Obstacle:
    """One cylinder; with line_y_m its footprint crosses the line y = line_y_m."""
    r = rng.uniform(*RANDOM_RADIUS_M)
    x = rng.uniform(*RANDOM_X_M)
    y = line_y_m + rng.uniform(-r * 0.9, r * 0.9) if line_y_m is not None else rng.uniform(*RANDOM_Y_M)
    return Obstacle("cylinder", x, y, RANDOM_HEIGHT_M, radius_m=r)


def _draw_box(rng: random.Random, line_y_m: float | None) -> Obstacle:
    """One box; with line_y_m its footprint crosses the line y = line_y_m."""
    sx, sy = rng.uniform(*RANDOM_BOX_SIDE_M), rng.uniform(*RANDOM_BOX_SIDE_M)
    yaw = rng.uniform(0.0, math.pi)
    x = rng.uniform(*RANDOM_X_M)
    half_y = (sx * abs(math.sin(yaw)) + sy * abs(math.cos(yaw))) / 2  # half the footprint's extent in y
    y = line_y_m + rng.uniform(-half_y * 0.9, half_y * 0.9) if line_y_m is not None else rng.uniform(*RANDOM_Y_M)
    return Obstacle("box", x, y, RANDOM_HEIGHT_M, size_m=(sx, sy, RANDOM_HEIGHT_M), yaw_rad=yaw)


@cache
def _random_obstacles(family: str, count: int, seed: int) -> tuple[Obstacle, ...]:
    """The layout's obstacles (see random_layout)."""
    draw = _draw_cylinder if family == "random" else _draw_box
    base = load("paper")
    rng = random.Random(f"{family}-{count}-{seed}")
    points = base.starts_xy + base.targets_xy
    area = (RANDOM_X_M, RANDOM_Y_M)
    for _ in range(1000):
        obs: list[Obstacle] = []
        for _ in range(200 * count):  # draws for this layout
            if len(obs) == count:
                break
            ob = draw(rng, None if obs else base.starts_xy[0][1])  # the first on the leader's line
            if any(ob.surface_distance_m(p) < RANDOM_CLEAR_M for p in points):
                continue
            if any(gap_m(ob, o) < RANDOM_GAP_M for o in obs):
                continue
            obs.append(ob)
        if len(obs) == count and all(_connected([s, t], obs, area) for s, t in zip(base.starts_xy, base.targets_xy)):
            return tuple(obs)
    raise ScenarioError(f"{family}-{count} with seed {seed}: no valid layout in 1000 tries; try another seed")


# crossing-G: RVO2's Blocks example at 0.2 scale (seed 0, G = 4): four 6 m boxes around a 4 m
# wide cross, a block of UAVs in each corner flying through it to the opposite corner
CROSSING_BOX_M = 6.0  # side [m]; seeds > 0: uniform in CROSSING_BOX_JITTER_M
CROSSING_BOX_JITTER_M = (5.0, 6.5)
CROSSING_CENTRE_M = 5.0  # box centres at (+-5, +-5) m; seeds > 0: +- 0.5 m
CROSSING_CENTRE_JITTER_M = 0.5
CROSSING_YAW_JITTER_RAD = math.radians(10.0)
CROSSING_FIRST_M = 11.0  # a group's first UAV at (11, 11) m for the (+, +) corner
CROSSING_GROUP_JITTER_M = 1.0
CROSSING_SPACING_M = 2.0  # between the UAVs of a group
CROSSING_CLEAR_M = 3.0  # every start and target from every box surface
CROSSING_PER_GROUP = 4  # UAVs per group without --n


def crossing_layout(groups: int, seed: int, n: int | None = None) -> Scenario:
    """`groups` (2, 3 or 4) blocks of UAVs at the angles 45 + 360 k / groups degrees, 11 sqrt(2) m
    from the centre, each UAV flying to its start mirrored through the origin. UAV i belongs to
    group i % groups; the group's UAVs fill a square grid of 2 m spacing growing outwards from
    its first. Seed 0 with 4 groups is RVO2's Blocks at 0.2 scale; other seeds jitter box sizes
    ([5, 6.5] m), centres (+- 0.5 m), yaws (+- 10 deg) and group positions (+- 1 m), keeping
    every start and target 3 m clear of the boxes, the boxes 2 r_uav + 1 m apart (so every arm
    of the cross is open) and every UAV's start, its target and the centre connected on the grid."""
    boxes, starts = _crossing(groups, seed)
    count = groups * CROSSING_PER_GROUP if n is None else n
    return Scenario(f"crossing-{groups}-s{seed}", 3.0, starts[:count], tuple((-x, -y) for x, y in starts[:count]),
                    boxes, CROSSING_SPACING_M, f"crossing layout of {groups} groups, seed {seed}")


@cache
def _crossing(groups: int, seed: int) -> tuple[tuple[Obstacle, ...], tuple[tuple[float, float], ...]]:
    """The layout's boxes and the starts of MAX_UAVS UAVs (see crossing_layout)."""
    rng = random.Random(f"crossing-{groups}-{seed}")
    jitter = (lambda a: rng.uniform(-a, a)) if seed else (lambda a: 0.0)  # noqa: E731
    side = (lambda: rng.uniform(*CROSSING_BOX_JITTER_M)) if seed else (lambda: CROSSING_BOX_M)  # noqa: E731
    per_group = -(-MAX_UAVS // groups)
    # a group's grid cells (a, b) nearest its first UAV first: a 2 x 2 square, then (2, 0), (0, 2), ...
    cells = sorted(((a, b) for a in range(per_group) for b in range(per_group)),
                   key=lambda c: (c[0] ** 2 + c[1] ** 2, c[1]))[:per_group]
    tries = 1000 if seed else 1  # seed 0 draws nothing
    for _ in range(tries):
        boxes = []
        for qx, qy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
            sx, sy = side(), side()
            boxes.append(Obstacle("box", qx * CROSSING_CENTRE_M + jitter(CROSSING_CENTRE_JITTER_M),
                                  qy * CROSSING_CENTRE_M + jitter(CROSSING_CENTRE_JITTER_M), RANDOM_HEIGHT_M,
                                  size_m=(sx, sy, RANDOM_HEIGHT_M), yaw_rad=jitter(CROSSING_YAW_JITTER_RAD)))
        blocks = []
        for k in range(groups):
            deg = 45.0 + 360.0 * k / groups
            e1, e2 = _unit(deg - 45.0), _unit(deg + 45.0)  # the grid's axes, away from the centre
            bx = CROSSING_FIRST_M * (e1[0] + e2[0]) + jitter(CROSSING_GROUP_JITTER_M)
            by = CROSSING_FIRST_M * (e1[1] + e2[1]) + jitter(CROSSING_GROUP_JITTER_M)
            blocks.append([(bx + CROSSING_SPACING_M * (a * e1[0] + b * e2[0]), by + CROSSING_SPACING_M * (a * e1[1] + b * e2[1]))
                           for a, b in cells])
        starts = [blocks[i % groups][i // groups] for i in range(MAX_UAVS)]
        targets = [(-x, -y) for x, y in starts]
        if (all(ob.surface_distance_m(p) >= CROSSING_CLEAR_M for ob in boxes for p in starts + targets)
                and all(math.dist(p, q) >= CROSSING_SPACING_M - 1e-9 for i, p in enumerate(starts) for q in starts[:i])
                and all(gap_m(a, b) >= RANDOM_GAP_M for i, a in enumerate(boxes) for b in boxes[:i])
                and _connected([(0.0, 0.0), *starts, *targets], boxes)):
            return tuple(boxes), tuple(starts)
    raise ScenarioError(f"crossing-{groups} with seed {seed}: no valid layout in {tries} tries; try another seed")


def _unit(deg: float) -> tuple[float, float]:
    """(cos, sin) of an angle in degrees, rounded to 1e-12 so quarter turns are exact."""
    return round(math.cos(math.radians(deg)), 12), round(math.sin(math.radians(deg)), 12)


# circle-N: RVO2's Circle example, every UAV to its antipode through the crowded centre
CIRCLE_MIN_RADIUS_M = 8.0
CIRCLE_CHORD_M = 2.5  # at least this far between neighbours along the chord
CIRCLE_ANGLE_JITTER_RAD = 0.02  # seeds > 0
CIRCLE_RADIUS_JITTER_M = 0.1


def circle_layout(count: int, seed: int, n: int | None = None) -> Scenario:
    """n (default `count`) UAVs on a circle about the origin, no obstacles, each flying to its
    antipode; radius max(8 m, the one that puts neighbours 2.5 m apart along the chord). Seed 0:
    angles 2 pi i / n exactly; other seeds move each start by up to +- 0.02 rad and +- 0.1 m,
    its target staying the exact antipode."""
    m = count if n is None else n
    radius = max(CIRCLE_MIN_RADIUS_M, CIRCLE_CHORD_M / 2 / math.sin(math.pi / m)) if m > 1 else CIRCLE_MIN_RADIUS_M
    rng = random.Random(f"circle-{m}-{seed}")
    starts = []
    for i in range(m):
        a, r = 2 * math.pi * i / m, radius
        if seed:
            a += rng.uniform(-CIRCLE_ANGLE_JITTER_RAD, CIRCLE_ANGLE_JITTER_RAD)
            r += rng.uniform(-CIRCLE_RADIUS_JITTER_M, CIRCLE_RADIUS_JITTER_M)
        starts.append((r * math.cos(a), r * math.sin(a)))
    return Scenario(f"circle-{m}-s{seed}", 3.0, tuple(starts), tuple((-x, -y) for x, y in starts), (),
                    CIRCLE_CHORD_M, f"circle of {m} UAVs, seed {seed}")


@dataclass(frozen=True)
class Family:
    prefix: str  # the name is prefix-<parameter>
    form: str  # for messages
    rule: str
    example: str
    valid: Callable[[int], bool]
    build: Callable[[int, int, int | None], Scenario]  # (parameter, seed, n)


FAMILIES = (
    Family("random", "random-K", "K = 4, 6 or 10 cylinders", "random-6", lambda k: k in (4, 6, 10),
           lambda k, seed, n: random_layout("random", k, seed, n)),
    Family("random-boxes", "random-boxes-K", "K = 4, 6 or 10 boxes", "random-boxes-6", lambda k: k in (4, 6, 10),
           lambda k, seed, n: random_layout("random-boxes", k, seed, n)),
    Family("crossing", "crossing-G", "G = 2, 3 or 4 groups", "crossing-4", lambda g: g in (2, 3, 4), crossing_layout),
    Family("circle", "circle-N", f"N = 2 to {MAX_UAVS} UAVs", "circle-8", lambda k: 2 <= k <= MAX_UAVS, circle_layout),
)
# the longest prefix first, so random-boxes-6 is not read as random-<boxes-6>
_FAMILY_RE = re.compile("^(" + "|".join(re.escape(f.prefix) for f in sorted(FAMILIES, key=lambda f: -len(f.prefix)))
                        + r")-(\w+)$")


def _family(name: str) -> tuple[Family | None, int | None]:
    """The family a name belongs to and its parameter; the parameter is None where it is not one
    the family takes (or the name belongs to none)."""
    m = _FAMILY_RE.match(name)
    if m is None:
        return None, None
    fam = next(f for f in FAMILIES if f.prefix == m.group(1))
    p = m.group(2)
    return fam, (int(p) if p.isascii() and p.isdigit() and fam.valid(int(p)) else None)


# --- footprint geometry and the solvability grid --------------------------------------------

def gap_m(a: Obstacle, b: Obstacle) -> float:
    """Distance between two obstacles' footprints [m]; <= 0 where they touch or overlap."""
    if a.shape == "cylinder" and b.shape == "cylinder":
        return math.dist((a.x_m, a.y_m), (b.x_m, b.y_m)) - a.radius_m - b.radius_m
    if a.shape == "cylinder" or b.shape == "cylinder":
        cyl, box = (a, b) if a.shape == "cylinder" else (b, a)
        return box.surface_distance_m((cyl.x_m, cyl.y_m)) - cyl.radius_m
    pa, pb = a.corners_xy(), b.corners_xy()
    if _polygons_overlap(pa, pb):
        return 0.0
    # two disjoint convex polygons are closest at a corner of one of them
    return min(min(b.surface_distance_m(p) for p in pa), min(a.surface_distance_m(p) for p in pb))


def _polygons_overlap(pa: list[tuple[float, float]], pb: list[tuple[float, float]]) -> bool:
    """Separating-axis test for two convex polygons: they overlap unless the projections on some
    edge's normal are disjoint."""
    for poly in (pa, pb):
        for (x1, y1), (x2, y2) in zip(poly, poly[1:] + poly[:1]):
            nx, ny = y2 - y1, x1 - x2
            ra = [nx * x + ny * y for x, y in pa]
            rb = [nx * x + ny * y for x, y in pb]
            if max(ra) < min(rb) or max(rb) < min(ra):
                return False
    return True


def _solvable(start: tuple[float, float], goal: tuple[float, float], obstacles: Sequence[Obstacle]) -> bool:
    """A grid path from start to goal around the obstacles inflated by r_uav (see _connected)."""
    return _connected([start, goal], obstacles)


def _connected(points: Sequence[tuple[float, float]], obstacles: Sequence[Obstacle],
               area_m: tuple[tuple[float, float], tuple[float, float]] | None = None) -> bool:
    """True where a breadth-first search from points[0] on a GRID_M grid reaches every other point,
    cells closer than r_uav to an obstacle's footprint blocked. The grid covers the points and
    area_m ((x0, x1), (y0, y1) [m], default the obstacles' circumscribed extent) with a
    GRID_MARGIN_M margin, so a way around every obstacle is on it."""
    if area_m is None:
        area_m = ((min((o.x_m - o.footprint_radius_m for o in obstacles), default=0.0),
                   max((o.x_m + o.footprint_radius_m for o in obstacles), default=0.0)),
                  (min((o.y_m - o.footprint_radius_m for o in obstacles), default=0.0),
                   max((o.y_m + o.footprint_radius_m for o in obstacles), default=0.0)))
    xs, ys = [p[0] for p in points], [p[1] for p in points]
    x0 = min(*xs, area_m[0][0]) - GRID_MARGIN_M
    y0 = min(*ys, area_m[1][0]) - GRID_MARGIN_M
    nx = int((max(*xs, area_m[0][1]) + GRID_MARGIN_M - x0) / GRID_M) + 1
    ny = int((max(*ys, area_m[1][1]) + GRID_MARGIN_M - y0) / GRID_M) + 1
    blocked = bytearray(nx * ny)  # cell (i, j) at index i * ny + j
    for ob in obstacles:  # only the cells near each footprint are looked at
        reach = ob.footprint_radius_m + R_UAV_M
        for i in range(max(0, int((ob.x_m - reach - x0) / GRID_M)), min(nx, int((ob.x_m + reach - x0) / GRID_M) + 2)):
            for j in range(max(0, int((ob.y_m - reach - y0) / GRID_M)), min(ny, int((ob.y_m + reach - y0) / GRID_M) + 2)):
                if ob.surface_distance_m((x0 + i * GRID_M, y0 + j * GRID_M)) <= R_UAV_M:
                    blocked[i * ny + j] = 1
    cells = [round((p[0] - x0) / GRID_M) * ny + round((p[1] - y0) / GRID_M) for p in points]
    todo = set(cells[1:]) - {cells[0]}
    seen = bytearray(nx * ny)
    seen[cells[0]] = 1
    queue = deque([cells[0]])
    while queue and todo:
        k = queue.popleft()
        i, j = divmod(k, ny)
        for q, ok in ((k + ny, i + 1 < nx), (k - ny, i > 0), (k + 1, j + 1 < ny), (k - 1, j > 0)):
            if ok and not seen[q] and not blocked[q]:
                seen[q] = 1
                todo.discard(q)
                queue.append(q)
    return not todo


def parse(text: str, source: str, n: int | None = None) -> Scenario:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source} is not valid TOML ({exc}); fix the syntax") from None

    def fail(msg: str) -> ScenarioError:
        return ScenarioError(f"{source}: {msg}")

    name = doc.get("name", Path(source).stem)
    if not isinstance(name, str) or not name:
        raise fail("'name' must be a non-empty string")
    altitude = _number(doc.get("altitude", 3.0), "altitude", fail)
    if altitude <= 0:
        raise fail(f"altitude = {altitude} must be > 0 m")
    spacing = _number(doc.get("spacing", 4.0), "spacing", fail)
    if spacing <= 0:
        raise fail(f"spacing = {spacing} must be > 0 m")
    starts = _points(doc.get("starts"), "starts", fail)
    if not starts:
        raise fail("'starts' must list at least one [x, y] start")

    _check_n(n)
    count = len(starts) if n is None else n

    obstacles = tuple(_obstacle(o, i, fail) for i, o in enumerate(_list(doc.get("obstacles", []), "obstacles", fail)))
    if "targets" in doc and "goal_offset" in doc:
        raise fail("give either 'targets' or 'goal_offset', not both")
    if "targets" in doc:
        targets = _points(doc["targets"], "targets", fail)
        if len(targets) != len(starts):
            raise fail(f"{len(targets)} targets for {len(starts)} starts; give one target per start")
        if count > len(starts):
            raise fail(f"--n {count} needs {count} starts but 'targets' lists {len(targets)}; "
                       "use goal_offset so a wedge can be generated, or lower --n")
        targets = targets[:count]
        starts = starts[:count]
    else:
        offset = _points([doc.get("goal_offset")], "goal_offset", fail)[0] if "goal_offset" in doc else None
        if offset is None:
            raise fail("give 'targets' or 'goal_offset'")
        if count > len(starts):
            starts, targets = generate(count, spacing, starts, offset, obstacles, fail)
        else:
            starts = starts[:count]
            targets = [(x + offset[0], y + offset[1]) for x, y in starts]

    for i, (s, t) in enumerate(zip(starts, targets)):
        for j, ob in enumerate(obstacles):
            for what, p in (("start", s), ("target", t)):
                if math.dist(p, (ob.x_m, ob.y_m)) <= ob.footprint_radius_m:
                    raise fail(f"UAV {i}'s {what} {p} lies inside obstacle {j}; move one of them")
    for i in range(len(starts)):
        for j in range(i):
            if math.dist(starts[i], starts[j]) < 1e-6:
                raise fail(f"UAVs {j} and {i} share the start {starts[i]}; give distinct starts")
    return Scenario(name, altitude, tuple(starts), tuple(targets), obstacles, spacing, source)


GEN_CLEARANCE_M = 6.0  # generated starts and slots: surface clearance from every obstacle
GEN_STEP_M = 1.0  # how far a generated wedge or its goal is moved per try


def generate(n: int, spacing_m: float, listed: list[tuple[float, float]], offset: tuple[float, float],
             obstacles: tuple[Obstacle, ...], fail) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Starts and slots for more UAVs than a scenario lists: the listed starts, then the points
    of a filled wedge behind the first one (`wedge`) at least `spacing_m` from every start taken,
    all flying `offset`. The scenario's rule holds for every start and slot (GEN_CLEARANCE_M from
    every obstacle surface): where a start would break it the whole block starts further back,
    where a slot would, the goal lies further on, both along the offset's direction in
    GEN_STEP_M steps, so the formation and its heading are kept."""
    block = list(listed)
    for p in wedge(4 * n + len(listed), spacing_m, listed[0]):
        if len(block) == n:
            break
        if all(math.dist(p, q) >= spacing_m - 1e-6 for q in block):
            block.append(p)
    norm = math.hypot(*offset)
    ux, uy = (offset[0] / norm, offset[1] / norm) if norm > 0 else (1.0, 0.0)

    def clear(points: list[tuple[float, float]]) -> bool:
        return all(math.dist(p, (ob.x_m, ob.y_m)) - ob.footprint_radius_m >= GEN_CLEARANCE_M
                   for p in points for ob in obstacles)

    for back in range(500):
        bx, by = back * GEN_STEP_M * ux, back * GEN_STEP_M * uy
        starts = [(x - bx, y - by) for x, y in block]
        if clear(starts):
            break
    else:
        raise fail(f"no clear start wedge for --n {n} within {500 * GEN_STEP_M:.0f} m; lower --n or move obstacles")
    for on in range(500):
        dx, dy = offset[0] + on * GEN_STEP_M * ux, offset[1] + on * GEN_STEP_M * uy
        targets = [(x + dx, y + dy) for x, y in starts]
        if clear(targets):
            return starts, targets
    raise fail(f"no clear slots for --n {n} within {500 * GEN_STEP_M:.0f} m beyond the goal; lower --n or move obstacles")


def wedge(n: int, spacing_m: float, apex: tuple[float, float] = (0.0, 0.0)) -> list[tuple[float, float]]:
    """A filled triangular wedge behind `apex` (facing +x): row k holds k + 1 UAVs, every
    neighbouring pair `spacing_m` apart. Order: row by row, centre-out within a row."""
    out: list[tuple[float, float]] = []
    row = 0
    while len(out) < n:
        x = apex[0] - row * spacing_m * math.sqrt(3) / 2
        ys = [apex[1] + (j - row / 2) * spacing_m for j in range(row + 1)]
        ys.sort(key=lambda y: (abs(y - apex[1]), -y))
        out.extend((x, y) for y in ys)
        row += 1
    return out[:n]


def _number(value: object, what: str, fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(f"{what} = {value!r} must be a finite number")
    return float(value)


def _list(value: object, what: str, fail) -> list:
    if not isinstance(value, list):
        raise fail(f"'{what}' must be a list")
    return value


def _points(value: object, what: str, fail) -> list[tuple[float, float]]:
    if value is None:
        return []
    out = []
    for i, p in enumerate(_list(value, what, fail)):
        if not isinstance(p, list) or len(p) != 2:
            raise fail(f"{what}[{i}] = {p!r} must be a pair [x, y] in metres")
        out.append((_number(p[0], f"{what}[{i}][0]", fail), _number(p[1], f"{what}[{i}][1]", fail)))
    return out


def _obstacle(o: object, i: int, fail) -> Obstacle:
    if not isinstance(o, dict):
        raise fail(f"obstacles[{i}] must be a table")
    shape = o.get("shape", "cylinder")
    x = _number(o.get("x"), f"obstacles[{i}].x", fail)
    y = _number(o.get("y"), f"obstacles[{i}].y", fail)
    height = _number(o.get("height", 8.0), f"obstacles[{i}].height", fail)
    if height <= 0:
        raise fail(f"obstacles[{i}].height = {height} must be > 0 m")
    if shape == "cylinder":
        radius = _number(o.get("radius"), f"obstacles[{i}].radius", fail)
        if radius <= 0:
            raise fail(f"obstacles[{i}].radius = {radius} must be > 0 m")
        return Obstacle("cylinder", x, y, height, radius_m=radius)
    if shape == "box":
        size = o.get("size")
        if not isinstance(size, list) or len(size) != 3:
            raise fail(f"obstacles[{i}].size = {size!r} must be [sx, sy, sz] in metres")
        sx, sy, sz = (_number(v, f"obstacles[{i}].size", fail) for v in size)
        if min(sx, sy, sz) <= 0:
            raise fail(f"obstacles[{i}].size = {size} must be positive")
        yaw = _number(o.get("yaw", 0.0), f"obstacles[{i}].yaw", fail)
        return Obstacle("box", x, y, sz, size_m=(sx, sy, sz), yaw_rad=yaw)
    raise fail(f"obstacles[{i}].shape = {shape!r}; use \"cylinder\" or \"box\"")
