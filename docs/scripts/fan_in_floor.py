"""Neighbour fan-in of the `open` scenario at n = 10 and 50 under several discovery-cell schemes,
and under none (every UAV within the heard radius, the floor of any scheme that delivers the
states an agent must hear), for docs/scale.md, "Fan-in".

A model, not a run: every UAV flies straight from its start to its goal at v_max (as the open
wedge nearly does), and an agent at tick k receives the state of every other UAV whose cell lies
in the blocks of its tick k and tick k-1 cells (agents/uav.py subscribes both). Trimmed blocks
keep only the cells that come within CELL_SPLIT sides of the agent's own cell, the least a
block may hold and still cover the heard radius and a step around any point of that cell.

    python docs/scripts/fan_in_floor.py          # from the repository root
"""

from __future__ import annotations

import math

import numpy as np

from agents import neighbours as nbrs
from agents.core import neighbour_reach_m
from swarm.core import scenario as scenarios
from swarm.core.config import DEFAULT_SAFETY, planner_params

P = planner_params(DEFAULT_SAFETY)
STEP_M = P.v_max_mps * P.dt_s
HEARD_M = nbrs.heard_radius_m(neighbour_reach_m(P), STEP_M)


def block(split: int, trimmed: bool) -> list[tuple[int, int]]:
    span = range(-split, split + 1)
    return [(dx, dy) for dx in span for dy in span
            if not trimmed or math.hypot(max(abs(dx) - 1, 0), max(abs(dy) - 1, 0)) < split]


def fan_in(n: int, split: int | None, trimmed: bool = False) -> float:
    """Mean states received per agent per tick; `split` None: those within HEARD_M only."""
    sc = scenarios.load("open", n)
    start, goal = np.array(sc.starts_xy), np.array(sc.targets_xy)
    ticks = np.hypot(*(goal - start).T) / STEP_M
    side_m = (HEARD_M + STEP_M) / split if split else 0.0
    offsets = block(split, trimmed) if split else []
    counts, prev = [], None
    for k in range(math.ceil(ticks.max()) + 1):
        pos = start + (goal - start) * np.minimum(1.0, k / ticks)[:, None]
        if split is None:
            d = np.hypot(pos[:, None, 0] - pos[None, :, 0], pos[:, None, 1] - pos[None, :, 1])
            counts += list((d < HEARD_M).sum(axis=1) - 1)
            continue
        cells = [nbrs.cell_of(x, y, side_m) for x, y in pos]
        for i in range(n):
            wanted = {(c[0] + dx, c[1] + dy) for c in (cells[i], (prev or cells)[i]) for dx, dy in offsets}
            counts.append(sum(1 for j in range(n) if j != i and cells[j] in wanted))
        prev = cells
    return float(np.mean(counts))


def main() -> None:
    print(f"heard radius {HEARD_M:.2f} m, step {STEP_M:.2f} m\n")
    print("| discovery | cells subscribed per position | n = 10 | n = 50 | n = 50 / n = 10 |\n|---|---|---|---|---|")
    rows = [(f"{2 * s + 1} x {2 * s + 1} block (CELL_SPLIT = {s})" if not t else f"CELL_SPLIT = {s}, trimmed block",
             s, t) for s, t in ((nbrs.CELL_SPLIT, False), (4, True), (5, True), (6, True), (8, True))]
    for label, split, trimmed in rows:
        a, b = fan_in(10, split, trimmed), fan_in(50, split, trimmed)
        print(f"| {label} | {len(block(split, trimmed))} | {a:.2f} | {b:.2f} | {b / a:.2f} |")
    a, b = fan_in(10, None), fan_in(50, None)
    print(f"| exactly the UAVs within the heard radius | - | {a:.2f} | {b:.2f} | {b / a:.2f} |")


if __name__ == "__main__":
    main()
