"""PNG figures like the paper's Fig. 8 (swarm trajectories among the obstacles) and Fig. 9 (each
UAV's heading angle over time), drawn from a run record. The only user of matplotlib (Agg)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Circle, Polygon  # noqa: E402

from swarm.analysis import metrics  # noqa: E402
from swarm.core.record import TickRow  # noqa: E402
from swarm.core.scenario import Obstacle, Scenario  # noqa: E402

DPI = 100


def _obstacle_patch(ob: Obstacle):
    style = {"facecolor": "0.6", "edgecolor": "0.25", "linewidth": 0.8, "zorder": 1}
    if ob.shape == "cylinder":
        return Circle((ob.x_m, ob.y_m), ob.radius_m, **style)
    c, s = math.cos(ob.yaw_rad), math.sin(ob.yaw_rad)
    hx, hy = ob.size_m[0] / 2, ob.size_m[1] / 2
    corners = [(ob.x_m + c * x - s * y, ob.y_m + s * x + c * y)
               for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]
    return Polygon(corners, closed=True, **style)


def plot_trajectories(rows: Sequence[TickRow], scenario: Scenario, title: str, path: Path) -> Path:
    """Fig. 8 style: every UAV's ground-truth path, starts (circles), slots (crosses), obstacles."""
    traj = metrics.trajectories(rows)
    fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=DPI)
    for ob in scenario.obstacles:
        ax.add_patch(_obstacle_patch(ob))
    colours = plt.get_cmap("tab10")
    for i, p in traj.items():
        col = colours(i % 10)
        ax.plot(p[:, 0], p[:, 1], color=col, linewidth=1.2, label=f"UAV {i}", zorder=2)
        ax.plot(*scenario.starts_xy[i], "o", color=col, markersize=4, zorder=3)
        ax.plot(*scenario.targets_xy[i], "x", color=col, markersize=6, zorder=3)
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(title, fontsize=10)
    ax.grid(True, linewidth=0.3)
    ax.legend(fontsize=7, loc="upper center", ncol=len(traj), frameon=False,
              bbox_to_anchor=(0.5, -0.3))
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_headings(rows: Sequence[TickRow], title: str, path: Path,
                  threshold_deg: float = metrics.HEADING_CHANGE_DEG) -> Path:
    """Fig. 9 style: each UAV's heading psi = atan2(dy, dx) per moving control step [deg], with
    the steps counted as heading changes (> threshold) marked."""
    traj = metrics.trajectories(rows)
    t_s = np.array([r.t_sim for r in rows])
    n = max(len(traj), 1)
    fig, axes = plt.subplots(n, 1, figsize=(7.0, 1.0 + 0.9 * n), dpi=DPI, sharex=True, squeeze=False)
    colours = plt.get_cmap("tab10")
    for ax, (i, p) in zip(axes[:, 0], traj.items()):
        d = np.diff(p, axis=0)
        moving = np.hypot(d[:, 0], d[:, 1]) > metrics.MIN_STEP_M
        psi = np.degrees(np.arctan2(d[moving, 1], d[moving, 0]))
        t = t_s[:-1][moving]
        change = np.abs(np.degrees(metrics.wrap_rad(np.radians(np.diff(psi))))) > threshold_deg
        ax.plot(t, psi, color=colours(i % 10), linewidth=1.0)
        ax.plot(t[1:][change], psi[1:][change], ".", color="k", markersize=3)
        ax.set_ylabel(f"UAV {i}\n[deg]", fontsize=7)
        ax.tick_params(labelsize=7)
        ax.grid(True, linewidth=0.3)
        ax.text(0.995, 0.92, f"{int(change.sum())} changes > {threshold_deg:g} deg",
                transform=ax.transAxes, ha="right", va="top", fontsize=7)
    axes[-1, 0].set_xlabel("t [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def plot_scale(records: Sequence[dict], path: Path) -> Path:
    """`swarm bench scale`: each figure against the swarm size n, one panel per figure."""
    panels = [("tick p50 [ms]", lambda r: r["tick_ms"]["p50"]),
              ("loop real-time factor", lambda r: r["loop_rtf"]),
              ("agent CPU per tick, mean [ms]", lambda r: r["agent_cpu_ms_per_tick"]["mean"]),
              ("router CPU per tick [ms]", lambda r: r["router_cpu_ms_per_tick"]),
              ("world + render CPU per tick [ms]", lambda r: r["world_cpu_ms_per_tick"] + r["render_cpu_ms_per_tick"]),
              ("neighbour samples per agent per tick", lambda r: r["nbr_msgs_per_agent_per_tick"]["mean"]),
              ("agent RSS max [MB]", lambda r: r["agent_rss_mb"]["max"])]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.0 * len(panels), 2.8), dpi=DPI)
    ns = [r["n"] for r in records]
    for ax, (label, get) in zip(axes, panels):
        ys = [get(r) for r in records]
        ax.plot(ns, [np.nan if y is None else y for y in ys], "o-", color="tab:blue")
        ax.set_xlabel("n (UAVs)")
        ax.set_title(label, fontsize=9)
        ax.grid(True, linewidth=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def _method(planner: str, safety: str) -> str:
    return f"{planner}/{safety}"


def plot_mc_counts(cells: Sequence[dict], path: Path) -> Path:
    """`swarm bench mc`: successful and collided runs of every cell (planner/safety, n, scenario)."""
    labels = [f"{_method(c['planner'], c['safety'])} n={c['n']} {c['scenario']}" for c in cells]
    y = np.arange(len(cells))
    fig, ax = plt.subplots(figsize=(8, 1.5 + 0.3 * len(cells)))
    ax.barh(y - 0.2, [c["success"] for c in cells], 0.4, label="success", color="tab:green")
    ax.barh(y + 0.2, [c["collision_runs"] for c in cells], 0.4, label="runs with a collision", color="tab:red")
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("runs")
    ax.set_title("swarm bench mc: success and collision runs per cell")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path


def plot_mc_separation(runs: Sequence[dict], path: Path) -> Path:
    """`swarm bench mc`: distribution of each run's minimum UAV separation per method (n >= 2)."""
    by: dict[str, list[float]] = {}
    for r in runs:
        if r["min_separation_m"] is not None:
            by.setdefault(_method(r["planner"], r["safety"]), []).append(r["min_separation_m"])
    fig, ax = plt.subplots(figsize=(8, 4))
    if by:
        names = sorted(by)
        ax.boxplot([by[k] for k in names], vert=False, whis=(0, 100))
        ax.set_yticks(range(1, len(names) + 1), names)
    ax.axvline(2 * 0.3, color="tab:red", linestyle="--", linewidth=1, label="contact: 2 r_uav = 0.6 m")
    ax.set_xlabel("minimum separation of a run [m]")
    ax.set_title("swarm bench mc: minimum UAV separation per method (whiskers: min and max)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return path
