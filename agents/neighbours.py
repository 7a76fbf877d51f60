"""Neighbour selection: eq 2 (within the communication radius) plus the paper's k-NN; and the
spatial cells through which agents discover each other (the NBR keys are keyed by cell)."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from agents.types import Neighbour


def select_neighbours(own_pos_xy: np.ndarray, candidates: Iterable[Neighbour], r_comm_m: float,
                      k_nn: int) -> tuple[Neighbour, ...]:
    """The `k_nn` nearest candidates with |p_j - p_i| < r_comm_m (eq 2), nearest first.

    Sorted by (distance, uav_id), so the result does not depend on the candidates' order.
    The caller excludes its own id.
    """
    x0, y0 = float(own_pos_xy[0]), float(own_pos_xy[1])
    ranked = []
    for nb in candidates:
        dist_m = math.hypot(float(nb.pos_xy[0]) - x0, float(nb.pos_xy[1]) - y0)
        if dist_m < r_comm_m:
            ranked.append((dist_m, nb.uav_id, nb))
    ranked.sort(key=lambda item: (item[0], item[1]))
    return tuple(nb for _, _, nb in ranked[:k_nn])


# --- spatial cells for k-NN neighbour discovery -------------------------------------------

def heard_radius_m(reach_m: float, max_step_m: float) -> float:
    """Neighbour states of tick k-1 are used at tick k only from UAVs this near to the agent's
    own tick k-1 position: `reach_m` (how far a neighbour can matter) + 2 steps covers every UAV
    that can be within reach one step later (both may move one step), and the cells below
    guarantee every such state is received."""
    return reach_m + 2.0 * max_step_m


CELL_SPLIT = 3  # cells per heard radius + step: finer cells, fewer far neighbours heard


def cell_side_m(heard_m: float, max_step_m: float) -> float:
    """Side of a discovery cell.

    The block `cells_around` a cell (CELL_SPLIT cells each way) covers everything within
    CELL_SPLIT sides of any point of that cell. An agent keeps the blocks of its last two
    positions subscribed, so when the states of tick k-1 arrive, the block of its tick k-2
    position is certainly declared; the heard radius around its tick k-1 position (at most one
    step further) then lies inside it: CELL_SPLIT sides = heard radius + one step. Filtering by
    that radius (not by which cells happened to be declared) makes discovery deterministic.
    Finer cells (a larger CELL_SPLIT) fit the block closer to that disc, so fewer states from
    beyond it arrive in a dense swarm, for more subscriptions per agent ((2 CELL_SPLIT + 1)^2).
    """
    return (heard_m + max_step_m) / CELL_SPLIT


def cell_of(x_m: float, y_m: float, side_m: float) -> tuple[int, int]:
    return math.floor(x_m / side_m), math.floor(y_m / side_m)


def cells_around(cell: tuple[int, int]) -> list[tuple[int, int]]:
    cx, cy = cell
    span = range(-CELL_SPLIT, CELL_SPLIT + 1)
    return [(cx + dx, cy + dy) for dx in span for dy in span]
