"""Neighbour selection: eq 2 (within the communication radius) plus the paper's k-NN."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from agents.planners import Neighbour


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
