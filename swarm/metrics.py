"""Metrics computed from the world's ground truth (the run record), never from agents' beliefs.
Used by `summary.json`, the benchmarks and the observer alike. Definitions: ALGORITHM.md."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from swarm.record import TickRow
from swarm.scenario import Obstacle, Scenario

HEADING_CHANGE_DEG = 5.0


def trajectories(rows: Sequence[TickRow]) -> dict[int, np.ndarray]:
    """uav id -> (T, 2) positions [m], one per recorded tick."""
    out: dict[int, list] = {}
    for row in rows:
        for u in row.uav:
            out.setdefault(u.id, []).append(u.pos)
    return {k: np.asarray(v, dtype=float) for k, v in sorted(out.items())}


def path_length_m(path: np.ndarray) -> float:
    if len(path) < 2:
        return 0.0
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def headings_rad(path: np.ndarray, min_step_m: float = 1e-6) -> np.ndarray:
    """psi_k = atan2(dy, dx) of each step that moves (a hovering step has no heading)."""
    if len(path) < 2:
        return np.zeros(0)
    d = np.diff(path, axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) > min_step_m
    return np.arctan2(d[moving, 1], d[moving, 0])


def wrap_rad(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def heading_changes(path: np.ndarray, threshold_deg: float = HEADING_CHANGE_DEG) -> int:
    """Steps whose heading differs from the previous step's by more than `threshold_deg`."""
    psi = headings_rad(path)
    if len(psi) < 2:
        return 0
    return int((np.abs(wrap_rad(np.diff(psi))) > math.radians(threshold_deg)).sum())


def resample_by_arc(path: np.ndarray, step_m: float = 0.5) -> np.ndarray:
    """The path resampled every `step_m` of arc length (so counts do not depend on dt)."""
    if len(path) < 2:
        return path
    seg = np.hypot(*np.diff(path, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < step_m:
        return path[[0, -1]]
    grid = np.arange(0.0, s[-1] + 1e-12, step_m)
    keep = np.concatenate([[True], seg > 0])
    s_u, p_u = s[keep], path[keep]
    return np.stack([np.interp(grid, s_u, p_u[:, 0]), np.interp(grid, s_u, p_u[:, 1])], axis=1)


def total_turning_rad(path: np.ndarray) -> float:
    psi = headings_rad(path)
    return float(np.abs(wrap_rad(np.diff(psi))).sum()) if len(psi) > 1 else 0.0


def surface_distance_m(p_xy: np.ndarray, ob: Obstacle) -> float:
    """Signed distance from a point to an obstacle's footprint surface [m] (negative inside)."""
    if ob.shape == "cylinder":
        return math.hypot(p_xy[0] - ob.x_m, p_xy[1] - ob.y_m) - ob.radius_m
    c, s = math.cos(-ob.yaw_rad), math.sin(-ob.yaw_rad)
    dx, dy = p_xy[0] - ob.x_m, p_xy[1] - ob.y_m
    lx, ly = c * dx - s * dy, s * dx + c * dy
    qx, qy = abs(lx) - ob.size_m[0] / 2, abs(ly) - ob.size_m[1] / 2
    outside = math.hypot(max(qx, 0.0), max(qy, 0.0))
    return outside + min(max(qx, qy), 0.0)


def min_separation_m(traj: dict[int, np.ndarray]) -> float:
    ids = sorted(traj)
    best = math.inf
    for a in range(len(ids)):
        for b in range(a):
            pa, pb = traj[ids[a]], traj[ids[b]]
            n = min(len(pa), len(pb))
            if n:
                best = min(best, float(np.hypot(*(pa[:n] - pb[:n]).T).min()))
    return best


def min_clearance_m(traj: dict[int, np.ndarray], obstacles: Sequence[Obstacle]) -> float:
    best = math.inf
    for path in traj.values():
        for ob in obstacles:
            best = min(best, min(surface_distance_m(p, ob) for p in path))
    return best


def collision_counts(rows: Sequence[TickRow]) -> dict[str, int]:
    counts = {"obstacle": 0, "uav": 0}
    for row in rows:
        for e in row.events:
            if e.kind == "collision":
                counts["uav" if e.detail.startswith("uav") else "obstacle"] += 1
    return counts


def summarise(rows: Sequence[TickRow], scenario: Scenario, dt_s: float) -> dict:
    """The metric part of summary.json (field names shared with the benchmarks)."""
    traj = trajectories(rows)
    last = {u.id: u.mode for u in rows[-1].uav} if rows else {}
    arrived = sorted(i for i, m in last.items() if m == "arrived")
    lost = sorted(i for i, m in last.items() if m == "lost")
    collisions = collision_counts(rows)
    per_len = {str(i): path_length_m(p) for i, p in traj.items()}
    per_hc = {str(i): heading_changes(p) for i, p in traj.items()}
    per_hc_arc = {str(i): heading_changes(resample_by_arc(p)) for i, p in traj.items()}
    per_turn = {str(i): total_turning_rad(p) for i, p in traj.items()}
    return {
        "success": bool(rows) and len(arrived) == scenario.n and collisions == {"obstacle": 0, "uav": 0},
        "arrived": arrived,
        "lost": lost,
        "collisions": collisions,
        "min_separation_m": _finite_or_none(min_separation_m(traj)),
        "min_clearance_m": _finite_or_none(min_clearance_m(traj, scenario.obstacles)),
        "path_length_m": {"total": sum(per_len.values()), "per_uav": per_len},
        "heading_changes": {"total": sum(per_hc.values()), "per_uav": per_hc,
                            "resampled_0_5m_total": sum(per_hc_arc.values()),
                            "resampled_0_5m_per_uav": per_hc_arc},
        "total_turning_rad": {"total": sum(per_turn.values()), "per_uav": per_turn},
        "ticks": len(rows),
        "sim_time_s": rows[-1].t_sim if rows else 0.0,
        "dt_s": dt_s,
    }


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None
