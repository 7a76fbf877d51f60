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
"""

from __future__ import annotations

import math
import random
import re
import tomllib
from collections import deque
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
            f"scenario {name_or_path!r} is neither a built-in ({', '.join(builtin_names())}) "
            "nor a readable file; pass one of those names or a path to a .toml file"
        )
    try:
        return path.read_text(encoding="utf-8"), f"scenario file {str(path)!r}"
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"scenario file {str(path)!r} cannot be read ({exc}); check the path") from None


def load(name_or_path: str, n: int | None = None, seed: int = 0) -> Scenario:
    """A built-in name, a `random-K` layout (K = 4, 6 or 10 cylinders, drawn with `seed`), or a
    TOML file path."""
    m = _RANDOM_RE.match(name_or_path)
    if m:
        return random_layout(int(m.group(1)), seed, n)
    text, source = read_text(name_or_path)
    return parse(text, source, n)


def seeded(name_or_path: str) -> bool:
    """True for a `random-K` layout, the only kind `seed` changes."""
    return _RANDOM_RE.match(name_or_path) is not None


def to_toml(sc: Scenario) -> str:
    """The scenario as loaded, as a scenario file (explicit starts and targets)."""
    pts = lambda ps: "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in ps) + "]"  # noqa: E731
    lines = [f"name = {sc.name!r}".replace("'", '"'), f"altitude = {sc.altitude_m!r}",
             f"spacing = {sc.spacing_m!r}", f"starts = {pts(sc.starts_xy)}", f"targets = {pts(sc.targets_xy)}"]
    for ob in sc.obstacles:
        lines += ["", "[[obstacles]]", f'shape = "{ob.shape}"', f"x = {ob.x_m!r}", f"y = {ob.y_m!r}"]
        if ob.shape == "cylinder":
            lines += [f"radius = {ob.radius_m!r}", f"height = {ob.height_m!r}"]
        else:
            lines += [f"size = [{', '.join(repr(v) for v in ob.size_m)}]", f"yaw = {ob.yaw_rad!r}"]
    return "\n".join(lines) + "\n"


# --- ALGORITHM.md's random family for Monte Carlo -------------------------------------------

_RANDOM_RE = re.compile(r"^random-(4|6|10)$")
RANDOM_RADIUS_M = (0.8, 1.5)
RANDOM_X_M = (10.0, 33.0)
RANDOM_Y_M = (-7.0, 7.0)
RANDOM_GAP_M = 2 * 0.3 + 1.0  # surface gap between cylinders: 2 r_uav + 1 m
RANDOM_CLEAR_M = 6.0  # surface clearance from every start and slot
GRID_M = 0.2  # solvability grid
R_UAV_M = 0.3


def random_layout(count: int, seed: int, n: int | None = None) -> Scenario:
    """`count` cylinders drawn with `seed` among the paper scenario's starts and slots: R in
    [0.8, 1.5] m, centres in x [10, 33], y [-7, 7] m, surface gaps >= 2 r_uav + 1 m, >= 6 m from
    every start and slot of the 5-UAV wedge, at least one on the leader's straight line, and a
    path for every UAV on a grid with the cylinders inflated by r_uav. The layout depends only
    on (count, seed), never on n, so every method and swarm size flies the same one."""
    cyl = _random_cylinders(count, seed)
    # the paper's starts and goal offset, so --n > 5 generates the wedge as for `paper`
    text = (read_text("paper")[0].split("[[obstacles]]")[0].replace('name = "paper"', f'name = "random-{count}-s{seed}"')
            + "".join(f"\n[[obstacles]]\nshape = \"cylinder\"\nx = {x!r}\ny = {y!r}\nradius = {r!r}\nheight = 8.0\n"
                      for x, y, r in cyl))
    return parse(text, f"random layout of {count} cylinders, seed {seed}", n)


@cache
def _random_cylinders(count: int, seed: int) -> tuple[tuple[float, float, float], ...]:
    """(x, y, radius) of the layout's cylinders [m] (see random_layout)."""
    base = load("paper")
    rng = random.Random(f"random-{count}-{seed}")
    points = base.starts_xy + base.targets_xy
    lead_y = base.starts_xy[0][1]
    for _ in range(1000):
        cyl: list[tuple[float, float, float]] = []
        for _ in range(200 * count):  # draws for this layout
            if len(cyl) == count:
                break
            r = rng.uniform(*RANDOM_RADIUS_M)
            x = rng.uniform(*RANDOM_X_M)
            # the first one stands on the leader's line (its footprint crosses it)
            y = lead_y + rng.uniform(-r * 0.9, r * 0.9) if not cyl else rng.uniform(*RANDOM_Y_M)
            if any(math.dist((x, y), p) - r < RANDOM_CLEAR_M for p in points):
                continue
            if any(math.dist((x, y), (cx, cy)) - r - cr < RANDOM_GAP_M for cx, cy, cr in cyl):
                continue
            cyl.append((x, y, r))
        if len(cyl) == count and all(_solvable(s, t, cyl) for s, t in zip(base.starts_xy, base.targets_xy)):
            return tuple(cyl)
    raise ScenarioError(f"random-{count} with seed {seed}: no valid layout in 1000 tries; try another seed")


def _solvable(start: tuple[float, float], goal: tuple[float, float], cyl: list[tuple[float, float, float]]) -> bool:
    """Breadth-first search on a GRID_M grid around start and goal, cells inside a cylinder
    inflated by r_uav blocked."""
    x0 = min(start[0], goal[0], RANDOM_X_M[0]) - 5.0
    y0 = min(start[1], goal[1], RANDOM_Y_M[0]) - 5.0
    nx = int((max(start[0], goal[0], RANDOM_X_M[1]) + 5.0 - x0) / GRID_M) + 1
    ny = int((max(start[1], goal[1], RANDOM_Y_M[1]) + 5.0 - y0) / GRID_M) + 1

    def free(i: int, j: int) -> bool:
        x, y = x0 + i * GRID_M, y0 + j * GRID_M
        return all(math.hypot(x - cx, y - cy) > cr + R_UAV_M for cx, cy, cr in cyl)

    cell = lambda p: (round((p[0] - x0) / GRID_M), round((p[1] - y0) / GRID_M))  # noqa: E731
    s, g = cell(start), cell(goal)
    seen = {s}
    todo = deque([s])
    while todo:
        i, j = todo.popleft()
        if (i, j) == g:
            return True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            q = (i + di, j + dj)
            if 0 <= q[0] < nx and 0 <= q[1] < ny and q not in seen and free(*q):
                seen.add(q)
                todo.append(q)
    return False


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

    if n is not None:
        if not 1 <= n <= MAX_UAVS:
            raise ScenarioError(f"--n {n} is out of range; choose 1 to {MAX_UAVS}")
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
