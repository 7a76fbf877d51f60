"""k-NN neighbour selection (eq 2 plus the paper's k nearest)."""

from __future__ import annotations

import itertools

import numpy as np

from agents.neighbours import select_neighbours
from agents.planners import Neighbour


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
