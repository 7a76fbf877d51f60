"""The data types the planners, perception, the safety filter and the agent core share: the
UAV's own state, a heard neighbour and a remembered obstacle. World ENU frame, planar (x, y) at
the flight altitude."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Own:
    uav_id: int
    pos_xy: np.ndarray  # [m]
    vel_xy: np.ndarray  # [m/s]
    start_xy: np.ndarray  # mission start s [m]
    target_xy: np.ndarray  # own formation slot t [m]


@dataclass(frozen=True)
class Neighbour:
    uav_id: int
    pos_xy: np.ndarray  # [m], predicted to the period the command is flown in
    vel_xy: np.ndarray  # [m/s], as reported
    # periods from its reported state to the start of that period (agents.core.predict): 1 in
    # lockstep; in realtime its state's age plus the agent's own command lag
    age_ticks: int = 1
    # where set, how far it can be from pos_xy, in place of the uncertainty its age gives: a
    # silent neighbour the world has braked (agents.core.braked_neighbour) [m]
    spread_m: float | None = None


@dataclass(frozen=True)
class MemObstacle:
    """A remembered obstacle: footprint centre and circumradius on the flight plane, and the
    horizontal bounding box of what was seen, all in the world frame [m]. `hull_xy`, where
    perception found flat faces (a box), is the footprint as a convex polygon, (K, 2) vertices
    counter-clockwise [m]; None for a round footprint (the circle is then the footprint)."""

    key: int  # stable identity within one agent's memory
    centre_xy: np.ndarray
    radius_m: float
    box_min_xy: np.ndarray
    box_max_xy: np.ndarray
    # quality of the footprint estimate, used by perception.merge_memory to keep the better one:
    # grade 0 bounding-box fallback, 1 circle fit to a view cut by the image side, 2 circle fit
    estimate_grade: int = 0
    estimate_px: int = 0  # pixels of the observation that gave the footprint
    hull_xy: np.ndarray | None = None
