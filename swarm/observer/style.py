"""How the observer draws: the colours and the pure geometry and text it logs (no Rerun, no I/O).

Each UAV has one colour (`uav_colour`) in the 3-D view, the plots and the segmentation."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm.core.scenario import Obstacle

_PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                     [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]],
                    dtype=np.uint8)
_PALETTE_NAMES = ("blue", "orange", "green", "red", "purple", "brown", "pink", "grey", "olive", "cyan")
OBSTACLE_COLOUR = (150, 110, 80)  # segmentation, 3-D and the legend alike
GROUND_COLOUR = (40, 40, 40)
LIMIT_COLOUR = (230, 40, 40)  # threshold lines
SEPARATION_COLOUR = (240, 240, 240)
CLEARANCE_COLOUR = (0, 200, 220)
FORMATION_COLOUR = (250, 200, 40)
DEPTH_COLORMAP = "viridis"  # fixed range 0 .. far [mm]: near is dark, far is yellow, 0 (nothing hit) dark
WIND_COLOUR = (120, 200, 255)
_ARROW_MAX_M = 4.0  # force arrows are drawn |f| long, clamped to this [m]


def uav_colour(uav_id: int) -> tuple[int, int, int]:
    return tuple(int(c) for c in _PALETTE[uav_id % len(_PALETTE)])


def colour_name(uav_id: int) -> str:
    return _PALETTE_NAMES[uav_id % len(_PALETTE_NAMES)]


def scene_bounds(points_xy: list[tuple[float, float]],
                 obstacles: tuple[Obstacle, ...] = ()) -> tuple[float, float, float, float]:
    """(x_min, y_min, x_max, y_max) [m] around the points (starts, targets) and obstacle footprints."""
    xs = [p[0] for p in points_xy]
    ys = [p[1] for p in points_xy]
    for ob in obstacles:
        r = ob.footprint_radius_m
        xs += [ob.x_m - r, ob.x_m + r]
        ys += [ob.y_m - r, ob.y_m + r]
    return min(xs), min(ys), max(xs), max(ys)


def eye_for(bounds: tuple[float, float, float, float], altitude_m: float) -> tuple[tuple, tuple]:
    """(eye position, look target) [m] that frame `bounds` from the south, above and behind the
    start (the swarm flies along +x in the built-in scenarios; any layout stays in view)."""
    x0, y0, x1, y1 = bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    span = max(x1 - x0, y1 - y0, 10.0)
    return (cx - 0.05 * span, y0 - 0.45 * span, altitude_m + 0.32 * span), (cx, cy, 0.0)


@dataclass
class RunInfo:
    """What the summary panel says; `meta` is the run's meta.json, as its world serves it."""

    run: str
    scenario: str = "?"
    n_obstacles: int = 0
    planner: str = "?"
    ids: tuple[int, ...] = ()
    meta: dict = field(default_factory=dict)
    result: dict | None = None  # the world's final status, once the run is over


def summary_markdown(info: RunInfo) -> str:
    """The summary panel: the result (once over), the run's setup and the colour key."""
    m = info.meta
    r = info.result
    if r is None:
        result = "running"
    else:
        n = max(len(info.ids), 1)
        ok = len(r["arrived"]) == n and not r["lost"] and not r["collisions"]
        result = (f"{'success' if ok else 'failure'} at tick {r['tick']} ({r['t_sim']:.1f} s): arrived "
                  f"{len(r['arrived'])}/{n}, lost {len(r['lost'])}, collisions {r['collisions']}, min separation "
                  f"{r['min_separation_m']:.2f} m, min clearance {r['min_clearance_m']:.2f} m")
    sets = ", ".join(f"`{a}`" for a in dict.fromkeys([*m.get("planner_sets", []), *m.get("world_sets", [])]))
    key = ", ".join(f"uav {i} {colour_name(i)}" for i in info.ids)
    safety = f" · **safety** {m['safety']}" if "safety" in m else ""  # a run's meta without it: not shown
    return "\n\n".join([
        f"**run** `{info.run}`",
        f"**result:** {result}",
        f"**scenario** {m.get('scenario', info.scenario)} ({info.n_obstacles} obstacles) · **planner** "
        f"{m.get('planner', info.planner)}{safety} · **UAVs** "
        f"{m.get('n', len(info.ids))} · **clock** {m.get('clock', '?')} · **seed** {m.get('seed', '?')}",
        f"**--set** {sets or 'none'}",
        f"**colours** (3-D, plots, segmentation): {key}; obstacles brown; ground and sky dark grey",
    ])

def clamp_arrow(v: tuple[float, float], max_m: float = _ARROW_MAX_M) -> tuple[float, float, float]:
    n = math.hypot(v[0], v[1])
    s = 1.0 if n <= max_m else max_m / n
    return (v[0] * s, v[1] * s, 0.0)


def ring(x_m: float, y_m: float, z_m: float, r_m: float, segments: int = 32) -> np.ndarray:
    """A closed horizontal circle of radius `r_m` around (x, y) at height `z_m` [m]: (segments + 1, 3)."""
    a = np.linspace(0.0, 2 * math.pi, segments + 1)
    return np.stack([x_m + r_m * np.cos(a), y_m + r_m * np.sin(a), np.full_like(a, z_m)], axis=1)


def camera_rotation(yaw_rad: float) -> np.ndarray:
    """Columns: the camera's right, down and forward axes in the world (Rerun's RDF frame)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[s, 0.0, c], [-c, 0.0, s], [0.0, -1.0, 0.0]])
