"""k-NN neighbour selection (eq 2 plus the paper's k nearest) and the discovery cells."""

from __future__ import annotations

import itertools
import math

import numpy as np

from agents import neighbours as nbrs
from agents.neighbours import select_neighbours
from agents.types import Neighbour


def nb(uav_id: int, x: float, y: float) -> Neighbour:
    return Neighbour(uav_id, np.array([x, y]), np.zeros(2))


def ids(selected) -> tuple[int, ...]:
    return tuple(n.uav_id for n in selected)


def test_k_nearest_within_radius_nearest_first():
    cands = [nb(1, 5.0, 0.0), nb(2, 0.0, 1.0), nb(3, -2.0, 0.0), nb(4, 0.0, -3.0), nb(5, 7.0, 0.0)]
    assert ids(select_neighbours(np.zeros(2), cands, 6.0, 3)) == (2, 3, 4)
    assert ids(select_neighbours(np.zeros(2), cands, 6.0, 10)) == (2, 3, 4, 1)


def test_radius_is_strict():
    cands = [nb(1, 6.0, 0.0), nb(2, 0.0, 5.999)]
    assert ids(select_neighbours(np.zeros(2), cands, 6.0, 3)) == (2,)


def test_ties_broken_by_id_and_order_independent():
    cands = [nb(7, 3.0, 0.0), nb(2, 0.0, 3.0), nb(5, -3.0, 0.0), nb(9, 0.0, -3.0)]
    results = {ids(select_neighbours(np.zeros(2), perm, 6.0, 3)) for perm in itertools.permutations(cands)}
    assert results == {(2, 5, 7)}


def test_relative_to_own_position_and_empty():
    cands = [nb(1, 10.0, 10.0), nb(2, 12.0, 10.0)]
    assert ids(select_neighbours(np.array([11.0, 10.5]), cands, 2.0, 3)) == (1, 2)
    assert select_neighbours(np.zeros(2), [], 6.0, 3) == ()
    assert select_neighbours(np.zeros(2), iter(cands), 6.0, 3) == ()


def test_cells_floor_negative_coordinates():
    assert nbrs.cell_of(0.0, 0.0, 6.2) == (0, 0)
    assert nbrs.cell_of(-0.01, 6.2, 6.2) == (-1, 1)
    assert len(set(nbrs.cells_around((0, 0)))) == (2 * nbrs.CELL_SPLIT + 1) ** 2


def test_block_of_the_older_position_covers_the_heard_radius():
    """States of tick k-1 are used from UAVs within the heard radius of the agent's k-1 position;
    the block of its k-2 position (still subscribed then) holds all of them."""
    r, step = 6.0, 0.2
    heard = nbrs.heard_radius_m(r, step)
    side = nbrs.cell_side_m(heard, step)
    assert heard >= r + 2 * step
    for px, py in [(0.01, 0.01), (side - 0.01, side - 0.01), (3.0, side - 1e-3), (-0.1, 0.1)]:
        block = set(nbrs.cells_around(nbrs.cell_of(px, py, side)))
        for a in range(0, 360, 15):
            qx, qy = px + step * math.cos(math.radians(a)), py + step * math.sin(math.radians(a))
            for b in range(0, 360, 10):
                nx = qx + (heard - 1e-9) * math.cos(math.radians(b))
                ny = qy + (heard - 1e-9) * math.sin(math.radians(b))
                assert nbrs.cell_of(nx, ny, side) in block


def test_plain_side_r_would_miss_some():
    r, step = 6.0, 0.2
    side = r / nbrs.CELL_SPLIT
    block = set(nbrs.cells_around(nbrs.cell_of(side - 0.01, 0.5, side)))
    assert nbrs.cell_of(side - 0.01 + step + r - 0.05, 0.5, side) not in block
