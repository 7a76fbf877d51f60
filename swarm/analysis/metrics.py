"""Metrics computed from the world's ground truth (the run record), never from agents' beliefs.
Used by `summary.json`, the benchmarks and the observer (`TickMetrics`: tick by tick, from the
world's states) alike. Definitions: ALGORITHM.md "Metrics"; the choices it leaves open are
fixed here:

- A step's heading psi_k = atan2(dy, dx) exists only if the step moves (> 1e-6 m); a hovering or
  held UAV has none, so waiting never counts as a heading change.
- Heading changes on the resampled path: the path is resampled every 0.5 m of arc, and the
  leftover arc shorter than 0.5 m at the end is dropped.
- Design formation: the pairs of slots (starts) whose distance satisfies eq 3 at the design,
  d - phi_tol < |s_i - s_j| < d + phi_tol (in the paper wedge: every 4 m edge, no non-edge).
- Formation share: the fraction of recorded ticks (every row, arrival and hover included) on
  which every design edge satisfies eq 3. Undefined (None) without edges (one UAV).
- Avoidance: a tick on which some UAV's centre is within `avoid_range_m` (default d_o = 6 m,
  the obstacle repulsion radius) of an obstacle's footprint surface. The re-form time is the
  time from the last such tick to the first tick at or after it on which the formation holds;
  None if it never holds again, or if there was no avoidance.
- Collisions: the world's collision events (counted once at onset), obstacle or UAV-UAV.
- Safety filter: ticks on which a UAV's recorded command carries the filter's "changed" or
  "infeasible" flag (reported by the agent in its command, recorded by the world).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from swarm.core.config import PlannerParams
from swarm.core.messages import (
    FILTER_BACKUP,
    FILTER_FAILED,
    FILTER_INFEASIBLE,
    FILTER_INTERVENED,
    PLANNER_FAILED,
    EventKind,
    UavState,
)
from swarm.core.record import CollisionWith, TickRow
from swarm.core.scenario import Obstacle, Scenario
from swarm.core.vehicle import VehicleParams

HEADING_CHANGE_DEG = 5.0
RESAMPLE_STEP_M = 0.5
MIN_STEP_M = 1e-6  # a step shorter than this has no heading [m]
# Defaults of the formation metrics: PlannerParams' d_m, phi_tol_m and d_o_m;
# eq 3 is the metrics' predicate, not a control law.
D_M = PlannerParams.d_m
PHI_TOL_M = PlannerParams.phi_tol_m
AVOID_RANGE_M = PlannerParams.d_o_m


# --- trajectories --------------------------------------------------------------------------

def trajectories(rows: Sequence[TickRow]) -> dict[int, np.ndarray]:
    """uav id -> (T, 2) positions [m], one per recorded tick."""
    out: dict[int, list] = {}
    for row in rows:
        for u in row.uav:
            out.setdefault(u.id, []).append(u.pos)
    return {k: np.asarray(v, dtype=float) for k, v in sorted(out.items())}


def positions(rows: Sequence[TickRow], ids: Sequence[int]) -> np.ndarray:
    """(T, len(ids), 2) positions [m] of the given UAVs on every recorded tick."""
    out = np.empty((len(rows), len(ids), 2))
    for t, row in enumerate(rows):
        by_id = {u.id: u.pos for u in row.uav}
        for c, i in enumerate(ids):
            out[t, c] = by_id[i]
    return out


# --- path length and headings --------------------------------------------------------------

def path_length_m(path: np.ndarray) -> float:
    """sum_k |p(k+1) - p(k)| [m]."""
    if len(path) < 2:
        return 0.0
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def headings_rad(path: np.ndarray, min_step_m: float = MIN_STEP_M) -> np.ndarray:
    """psi_k = atan2(dy, dx) of each step that moves (a hovering step has no heading)."""
    if len(path) < 2:
        return np.zeros(0)
    d = np.diff(path, axis=0)
    moving = np.hypot(d[:, 0], d[:, 1]) > min_step_m
    return np.arctan2(d[moving, 1], d[moving, 0])


def wrap_rad(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def heading_changes(path: np.ndarray, threshold_deg: float = HEADING_CHANGE_DEG) -> int:
    """Steps whose heading differs from the previous step's by more than `threshold_deg`."""
    psi = headings_rad(path)
    if len(psi) < 2:
        return 0
    return int((np.abs(wrap_rad(np.diff(psi))) > math.radians(threshold_deg)).sum())


def resample_by_arc(path: np.ndarray, step_m: float = RESAMPLE_STEP_M) -> np.ndarray:
    """The points at arc length 0, step, 2 step, ... along the path (so counts do not depend on
    dt); a path shorter than one step keeps its two ends."""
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
    """sum_k |wrap(psi_{k+1} - psi_k)| over the moving steps [rad]."""
    psi = headings_rad(path)
    return float(np.abs(wrap_rad(np.diff(psi))).sum()) if len(psi) > 1 else 0.0


# --- separation, clearance, collisions -----------------------------------------------------

def clearance_per_tick_m(pos: np.ndarray, obstacles: Sequence[Obstacle]) -> np.ndarray:
    """(T,) smallest UAV-centre to footprint-surface distance on each tick of `pos` (T, N, 2) [m];
    inf without obstacles."""
    out = np.full(len(pos), math.inf)
    for ob in obstacles:
        if ob.shape == "cylinder":
            d = np.hypot(pos[..., 0] - ob.x_m, pos[..., 1] - ob.y_m) - ob.radius_m
        else:
            d = np.array([[ob.surface_distance_m(p) for p in tick] for tick in pos]).reshape(pos.shape[:2])
        if d.size:
            out = np.minimum(out, d.min(axis=1))
    return out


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
            best = min(best, min(ob.surface_distance_m(p) for p in path))
    return best


def filter_counts(rows: Sequence[TickRow], flag: int) -> dict:
    """{"total", "per_uav"}: recorded commands whose safety filter flags have bit `flag`
    (swarm.core.messages FILTER_* bits), as the agents reported them."""
    per: dict[str, int] = {}
    for row in rows:
        for u in row.uav:
            per[str(u.id)] = per.get(str(u.id), 0) + bool(u.filter & flag)
    return {"total": sum(per.values()), "per_uav": dict(sorted(per.items(), key=lambda kv: int(kv[0])))}


def command_change_mps(rows: Sequence[TickRow]) -> dict:
    """{"p50", "p99", "max"} of |cmd_k - cmd_(k-1)| [m/s] over the ticks a UAV was flying on both
    (a vehicle cannot follow a command that flips from tick to tick); None without such ticks."""
    prev: dict[int, tuple[float, float]] = {}
    changes: list[float] = []
    for row in rows:
        now = {u.id: u.cmd for u in row.uav if u.mode == "flying" and u.cmd is not None}
        changes += [math.dist(c, prev[i]) for i, c in now.items() if i in prev]
        prev = now
    if not changes:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(changes, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": max(changes)}


def _percentiles(values: list[float]) -> dict:
    if not values:
        return {"p50": None, "p99": None, "max": None}
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(max(values))}


def tracking_error_mps(rows: Sequence[TickRow], dt_s: float, a_max_mps2: float, v_max_mps: float) -> dict:
    """{"p50", "p99", "max"} of |v_cmd - v_(k+1)| [m/s] over the ticks a UAV was flying on both:
    the velocity the kinematic model makes of the command (world/kinematics.py: from v_k, the
    change clipped to a_max dt, the speed to v_max) against the velocity flown one period later.
    0 for a kinematic point; a quadrotor's lag, overshoot and wind for a quadrotor."""
    def commanded(v, cmd):
        dx, dy = cmd[0] - v[0], cmd[1] - v[1]
        n = math.hypot(dx, dy)
        s = min(1.0, a_max_mps2 * dt_s / n) if n > 0 else 1.0
        x, y = v[0] + dx * s, v[1] + dy * s
        m = math.hypot(x, y)
        return (x, y) if m <= v_max_mps else (x * v_max_mps / m, y * v_max_mps / m)

    errs: list[float] = []
    for row, nxt in zip(rows, rows[1:]):
        after = {u.id: u.vel for u in nxt.uav if u.mode == "flying"}
        errs += [math.dist(commanded(u.vel, u.cmd), after[u.id]) for u in row.uav
                 if u.mode == "flying" and u.cmd is not None and u.id in after]
    return _percentiles(errs)


def estimate_error_m(rows: Sequence[TickRow]) -> dict:
    """{"p50", "p99", "max"} of |estimated - true position| [m] the agents were told; None
    without noise (records without estimates)."""
    return _percentiles([math.dist(u.est[:2], u.pos) for row in rows for u in row.uav if u.est is not None])


def tilt_max_deg(rows: Sequence[TickRow]) -> float | None:
    """The largest tilt of any quadrotor [deg]; None for kinematic points."""
    tilts = [u.tilt for row in rows for u in row.uav if u.tilt is not None]
    return math.degrees(max(tilts)) if tilts else None


def collision_counts(rows: Sequence[TickRow]) -> dict[str, int]:
    counts = {kind.value: 0 for kind in CollisionWith}
    for row in rows:
        for e in row.events:
            if e.kind == EventKind.COLLISION:
                counts[e.other.value] += 1
    return counts


# --- formation ------------------------------------------------------------------------------

def design_edges(slots_xy: Sequence[tuple[float, float]], d_m: float = D_M,
                 phi_tol_m: float = PHI_TOL_M) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of slots whose design distance satisfies eq 3."""
    return [(i, j) for j in range(len(slots_xy)) for i in range(j)
            if holds_eq3(math.dist(slots_xy[i], slots_xy[j]), d_m, phi_tol_m)]


def holds_eq3(dist_m, d_m: float = D_M, phi_tol_m: float = PHI_TOL_M):
    """Eq 3: d - phi_tol < dist < d + phi_tol (elementwise for arrays)."""
    return (dist_m > d_m - phi_tol_m) & (dist_m < d_m + phi_tol_m)


def edge_lengths_m(pos: np.ndarray, edges: Sequence[tuple[int, int]]) -> np.ndarray:
    """(T, E) edge lengths |p_i - p_j| [m] on every tick of `pos` (T, N, 2), columns = edges."""
    if not edges:
        return np.zeros((len(pos), 0))
    a = np.array([i for i, _ in edges])
    b = np.array([j for _, j in edges])
    diff = pos[:, a] - pos[:, b]
    return np.hypot(diff[..., 0], diff[..., 1])


def formation_holds(pos: np.ndarray, edges: Sequence[tuple[int, int]], d_m: float = D_M,
                    phi_tol_m: float = PHI_TOL_M) -> np.ndarray:
    """(T,) bool: every design edge satisfies eq 3 on that tick (True without edges)."""
    return holds_eq3(edge_lengths_m(pos, edges), d_m, phi_tol_m).all(axis=1)


def reform_time_s(holds: np.ndarray, avoiding: np.ndarray, dt_s: float) -> float | None:
    """Time from the last avoiding tick to the first tick at or after it on which the formation
    holds [s]; None if there was no avoidance or the formation never holds again."""
    av = np.flatnonzero(avoiding)
    if not len(av):
        return None
    last = int(av[-1])
    after = np.flatnonzero(holds[last:])
    return None if not len(after) else float(after[0]) * dt_s


def formation_metrics(rows: Sequence[TickRow], scenario: Scenario, dt_s: float, d_m: float = D_M,
                      phi_tol_m: float = PHI_TOL_M, avoid_range_m: float = AVOID_RANGE_M) -> dict:
    ids = list(range(scenario.n))
    edges = design_edges(scenario.starts_xy, d_m, phi_tol_m)
    pos = positions(rows, ids) if rows else np.zeros((0, len(ids), 2))
    avoiding = clearance_per_tick_m(pos, scenario.obstacles) < avoid_range_m
    last_av = np.flatnonzero(avoiding)
    out = {
        "formation_edges": [list(e) for e in edges],
        "formation_edge_error_m": None,
        "formation_hold_share": None,
        "last_avoidance_s": float(last_av[-1]) * dt_s if len(last_av) else None,
        "reform_time_s": None,
    }
    if edges and len(pos):
        err = np.abs(edge_lengths_m(pos, edges) - d_m)
        holds = formation_holds(pos, edges, d_m, phi_tol_m)
        out["formation_edge_error_m"] = {"mean": float(err.mean()), "max": float(err.max()),
                                         "final_max": float(err[-1].max())}
        out["formation_hold_share"] = float(holds.mean())
        out["reform_time_s"] = reform_time_s(holds, avoiding, dt_s)
    return out


# --- the summary ----------------------------------------------------------------------------

def summarise(rows: Sequence[TickRow], scenario: Scenario, dt_s: float, *, d_m: float = D_M,
              phi_tol_m: float = PHI_TOL_M, avoid_range_m: float = AVOID_RANGE_M,
              a_max_mps2: float = VehicleParams.a_max_mps2, v_max_mps: float = VehicleParams.v_max_mps) -> dict:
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
        **formation_metrics(rows, scenario, dt_s, d_m, phi_tol_m, avoid_range_m),
        "filter_interventions": filter_counts(rows, FILTER_INTERVENED),
        "filter_infeasible": filter_counts(rows, FILTER_INFEASIBLE),
        "filter_backup": filter_counts(rows, FILTER_BACKUP),
        "planner_failures": filter_counts(rows, PLANNER_FAILED),
        "filter_failures": filter_counts(rows, FILTER_FAILED),
        "command_change_mps": command_change_mps(rows),
        "tracking_error_mps": tracking_error_mps(rows, dt_s, a_max_mps2, v_max_mps),
        "tilt_max_deg": tilt_max_deg(rows),
        "estimate_error_m": estimate_error_m(rows),
        "ticks": len(rows),
        "sim_time_s": rows[-1].t_sim if rows else 0.0,
        "dt_s": dt_s,
    }


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


class TickMetrics:
    """The observer's metrics, tick by tick from the world's states, with the functions above.
    `obstacles` (set once the scenario is known) adds the clearance; the formation error is
    measured against the run's spacing `d_m`, its design edges chosen with `phi_tol_m` (eq 3)."""

    def __init__(self, obstacles: tuple[Obstacle, ...] = (), d_m: float = D_M,
                 phi_tol_m: float = PHI_TOL_M) -> None:
        self.obstacles = obstacles
        self.d_m = d_m
        self.phi_tol_m = phi_tol_m
        self.speed_mps: dict[int, float] = {}
        self.prev_xy: dict[int, np.ndarray] = {}
        self.path_m: dict[int, float] = {}
        self.last_heading: dict[int, float] = {}
        self.heading_changes: dict[int, int] = {}
        self._edges: list[tuple[int, int]] | None = None
        self._edge_ids: list[int] = []

    def update(self, states: dict[int, UavState]) -> dict[str, float]:
        """Metrics after the tick whose states are `states` (uav id -> state)."""
        ids = sorted(states)
        xy = {i: np.array(states[i].pos_world[:2]) for i in ids}
        for i in ids:
            self.speed_mps[i] = math.hypot(*states[i].vel_world[:2])
            prev = self.prev_xy.get(i)
            if prev is not None:
                step = np.stack([prev, xy[i]])
                self.path_m[i] = self.path_m.get(i, 0.0) + path_length_m(step)
                psi = headings_rad(step)
                if len(psi):
                    last = self.last_heading.get(i)
                    turn = wrap_rad(np.array([psi[0] - last]))[0] if last is not None else 0.0
                    if abs(turn) > math.radians(HEADING_CHANGE_DEG):
                        self.heading_changes[i] = self.heading_changes.get(i, 0) + 1
                    self.last_heading[i] = float(psi[0])
            self.path_m.setdefault(i, 0.0)
            self.heading_changes.setdefault(i, 0)
            self.prev_xy[i] = xy[i]
        out: dict[str, float] = {}
        if len(ids) >= 2:
            out["min_separation_m"] = min_separation_m({i: xy[i][None] for i in ids})
        if self.obstacles and ids:
            pos = np.stack([xy[i] for i in ids])[None]
            out["min_clearance_m"] = float(clearance_per_tick_m(pos, self.obstacles)[0])
        if self._edges is None or any(i not in states for i in self._edge_ids):
            self._edge_ids = ids
            self._edges = design_edges([states[i].start_xy for i in ids], self.d_m, self.phi_tol_m)
        if self._edges and all(i in states for i in self._edge_ids):
            pos = np.stack([xy[i] for i in self._edge_ids])[None]
            err = np.abs(edge_lengths_m(pos, self._edges) - self.d_m)
            out["formation_error_m"] = float(err.max())
        return out

    def set_formation(self, d_m: float, phi_tol_m: float) -> None:
        """The run's own spacing and tolerance: the design edges are chosen again with them."""
        self.d_m, self.phi_tol_m = d_m, phi_tol_m
        self._edges = None
