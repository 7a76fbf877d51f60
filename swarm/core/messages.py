"""One frozen, typed class per topic. Frames: world ENU (x east, y north, z up), metres,
seconds, radians. The codec (`swarm.core.codec`) is the only place these become bytes.

Validation limits live next to each field as metadata: `lo`/`hi` for numbers, `dtype`, `ndim`
and `max_elems` for arrays, `max_len` for strings and lists. Schema evolution: append fields
with defaults; never retype or reuse a field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np

SCHEMA_VERSION = 1

# Generous physical bounds: anything outside is a corrupt or hostile message.
POS_LIMIT_M = 1.0e4
VEL_LIMIT_MPS = 100.0
MAX_UAVS = 1000


def _num(lo: float, hi: float) -> dict:
    return {"lo": lo, "hi": hi}


def _pos() -> dict:
    return _num(-POS_LIMIT_M, POS_LIMIT_M)


def _vel() -> dict:
    return _num(-VEL_LIMIT_MPS, VEL_LIMIT_MPS)


@dataclass(frozen=True, slots=True)
class Header:
    run: str = field(metadata={"max_len": 64})
    sender: str = field(metadata={"max_len": 64})
    seq: int = field(metadata=_num(0, 2**63 - 1))
    tick: int = field(metadata=_num(0, 2**40))
    t_sim: float = field(metadata=_num(0.0, 1.0e9))  # [s]
    schema: int = field(default=SCHEMA_VERSION, metadata=_num(1, 1000))


@dataclass(frozen=True, slots=True)
class Tick:
    """World -> all: tick `header.tick` begins; its states and cameras follow.

    `nbr_cells` is a directory, not ground truth: (uav_id, cx, cy) of the cell each agent said,
    in its command for the previous tick, that it published its neighbour state on. An agent
    uses it to wait for exactly the neighbour states of the previous tick that it must have,
    so it never plans on a partial set even where sample order is not kept.
    """

    header: Header
    dt_s: float = field(metadata=_num(1e-4, 10.0))  # control period [s]
    live: tuple[int, ...] = field(default=(), metadata={"max_len": MAX_UAVS, **_num(0, MAX_UAVS)})
    nbr_cells: tuple[tuple[int, int, int], ...] = field(
        default=(), metadata={"max_len": MAX_UAVS, **_num(-2**31, 2**31)})


class UavMode(str, Enum):
    FLYING = "flying"
    ARRIVED = "arrived"
    LOST = "lost"


@dataclass(frozen=True, slots=True)
class UavState:
    """World -> agent: the pose of one UAV as the agent knows it (its state estimate: the truth
    where the sensing noise is off)."""

    header: Header
    uav_id: int = field(metadata=_num(0, MAX_UAVS))
    pos_world: tuple[float, float, float] = field(metadata=_pos())  # [m]
    vel_world: tuple[float, float, float] = field(metadata=_vel())  # [m/s]
    yaw_rad: float = field(metadata=_num(-10.0, 10.0))
    start_xy: tuple[float, float] = field(metadata=_pos())  # mission start s [m]
    target_xy: tuple[float, float] = field(metadata=_pos())  # own formation slot t [m]
    mode: str = field(default=UavMode.FLYING.value, metadata={"max_len": 16, "choices": tuple(m.value for m in UavMode)})
    # realtime clock only (lockstep leaves the defaults): the world steps on the newest command it
    # holds, and `cmd_tick` is the stamp of the newest one it held for this UAV when it stepped to
    # this tick (-1: none), so the agent measures its command lag (agents/uav.py, docs/safety.md)
    realtime: bool = False
    cmd_tick: int = field(default=-1, metadata=_num(-1, 2**40))
    # a quadrotor's angle from the vertical (its attitude estimate; 0 for a kinematic point), and
    # the world's wind at the UAV, for observers (no agent plans with it) [rad], [m/s]
    tilt_rad: float = field(default=0.0, metadata=_num(0.0, 4.0))
    wind_world: tuple[float, float] = field(default=(0.0, 0.0), metadata=_vel())
    # a quadrotor's velocity set-point: the agent's command as its flight controller shapes it
    # (the kinematic model, from the last set-point), which the flown velocity trails [m/s];
    # None for a kinematic point, whose set-point is the velocity it flies
    vel_ref_xy: tuple[float, float] | None = field(default=None, metadata=_vel())


@dataclass(frozen=True, slots=True)
class Camera:
    """World -> agent: one forward camera frame.

    `depth_mm` is metric z-depth along the optical axis (linearised z-buffer) in millimetres,
    0 where nothing was hit within `far_m`. `seg` labels: 0 ground or sky, 1 + uav_id for a UAV
    body, `SEG_OBSTACLE_BASE` + obstacle index for an obstacle. The camera looks along
    `cam_yaw_rad` in the horizontal plane from `cam_pos_world`; pixel (u, v) has u to the right,
    v downwards, and intrinsics `fx_px, fy_px, cx_px, cy_px`.
    """

    header: Header
    uav_id: int = field(metadata=_num(0, MAX_UAVS))
    cam_pos_world: tuple[float, float, float] = field(metadata=_pos())  # [m]
    cam_yaw_rad: float = field(metadata=_num(-10.0, 10.0))
    fx_px: float = field(metadata=_num(1e-3, 1e5))
    fy_px: float = field(metadata=_num(1e-3, 1e5))
    cx_px: float = field(metadata=_num(-1e5, 1e5))
    cy_px: float = field(metadata=_num(-1e5, 1e5))
    near_m: float = field(metadata=_num(1e-4, 1e4))
    far_m: float = field(metadata=_num(1e-3, 1e5))
    depth_mm: np.ndarray = field(metadata={"dtype": "uint16", "ndim": 2, "max_elems": 1024 * 1024})
    seg: np.ndarray = field(metadata={"dtype": "uint16", "ndim": 2, "max_elems": 1024 * 1024})


SEG_OBSTACLE_BASE = 1000

# Command.filter_flags bits, set by the agent's core (agents/core.py) and the safety filter
# (agents/safety.py), counted from the record
FILTER_INTERVENED = 1  # it changed the planner's command by more than 1 cm/s
FILTER_INFEASIBLE = 2  # no command kept every barrier: neighbour barriers were relaxed
FILTER_BACKUP = 4  # not even the obstacle barriers alone could be kept: the braking backup was sent
PLANNER_FAILED = 8  # the planner raised or returned no usable command: the UAV held (agents/plugins.py)
FILTER_FAILED = 16  # a filter plugin raised or returned no usable command: the UAV held, through cbf


@dataclass(frozen=True, slots=True)
class Command:
    """Agent -> world: planar velocity command answering tick `header.tick`."""

    header: Header
    uav_id: int = field(metadata=_num(0, MAX_UAVS))
    vel_cmd_xy: tuple[float, float] = field(metadata=_vel())  # [m/s], world frame
    compute_ms: float = field(default=0.0, metadata=_num(0.0, 1e6))  # agent's own step time
    rejected: int = field(default=0, metadata=_num(0, 2**62))  # messages this agent refused so far
    nbr_cell: tuple[int, int] | None = field(default=None, metadata=_num(-2**31, 2**31))  # where its neighbour state went
    # what the planner and the safety filter did for this command: FILTER_* and PLANNER_FAILED bits
    filter_flags: int = field(default=0, metadata=_num(0, FILTER_INTERVENED | FILTER_INFEASIBLE | FILTER_BACKUP
                                                       | PLANNER_FAILED | FILTER_FAILED))
    # realtime: the filter planned this command to be flown while the world's tick is at most
    # header.tick + horizon_ticks; the world brakes the UAV past that (world/barrier.py). 0: not
    # stated (lockstep, or an older agent): the world's `stale_ticks` applies
    horizon_ticks: int = field(default=0, metadata=_num(0, 1000))


@dataclass(frozen=True, slots=True)
class NeighbourState:
    """Agent -> agents, on its spatial cell's key: its own pose as the world told it."""

    header: Header
    uav_id: int = field(metadata=_num(0, MAX_UAVS))
    pos_world: tuple[float, float, float] = field(metadata=_pos())  # [m]
    vel_world: tuple[float, float, float] = field(metadata=_vel())  # [m/s]
    arrived: bool = False
    # realtime: the horizon_ticks of the command it sends for this tick (the world flies that
    # command at most so many ticks after it, then brakes the UAV); 0 in lockstep
    horizon_ticks: int = field(default=0, metadata=_num(0, 1000))


@dataclass(frozen=True, slots=True)
class Status:
    """World -> all: progress of the run."""

    header: Header
    live: tuple[int, ...] = field(metadata={"max_len": MAX_UAVS, **_num(0, MAX_UAVS)})
    lost: tuple[int, ...] = field(metadata={"max_len": MAX_UAVS, **_num(0, MAX_UAVS)})
    arrived: tuple[int, ...] = field(metadata={"max_len": MAX_UAVS, **_num(0, MAX_UAVS)})
    collisions_obstacle: int = field(metadata=_num(0, 2**40))
    collisions_uav: int = field(metadata=_num(0, 2**40))
    min_separation_m: float = field(metadata=_num(0.0, 1e9))
    min_clearance_m: float = field(metadata=_num(-1e9, 1e9))
    rejected_messages: int = field(default=0, metadata=_num(0, 2**62))
    done: bool = False


class EventKind(str, Enum):
    COLLISION = "collision"
    ARRIVAL = "arrival"
    LOST = "lost"
    RESTARTED = "restarted"
    REJECTED = "rejected"
    STARTED = "started"
    FINISHED = "finished"
    SILENT = "silent"
    HELD = "held"  # the world holds before a tick (Hold); its detail says which, or why not


@dataclass(frozen=True, slots=True)
class Event:
    header: Header
    kind: str = field(metadata={"max_len": 16, "choices": tuple(k.value for k in EventKind)})
    uav_id: int = field(default=-1, metadata=_num(-1, MAX_UAVS))
    detail: str = field(default="", metadata={"max_len": 512})


@dataclass(frozen=True, slots=True)
class Hold:
    """Test -> world (lockstep): hold before flying tick `at_tick` until told otherwise; -1
    resumes. The world answers with a `held` Event (swarm.testing.Swarm.hold)."""

    header: Header
    at_tick: int = field(metadata=_num(-1, 2**40))


@dataclass(frozen=True, slots=True)
class Debug:
    """Agent -> observer: the planner's internals for one tick (forces [N-like units])."""

    header: Header
    uav_id: int = field(metadata=_num(0, MAX_UAVS))
    planner: str = field(metadata={"max_len": 128})  # a name or package.module:attr
    f_att: tuple[float, float] = field(metadata=_num(-1e30, 1e30))
    f_rep: tuple[float, float] = field(metadata=_num(-1e30, 1e30))
    f_int: tuple[float, float] = field(metadata=_num(-1e30, 1e30))
    vel_cmd_xy: tuple[float, float] = field(metadata=_vel())
    sub_goal_xy: tuple[float, float] | None = field(default=None, metadata=_pos())
    risk_max: float = field(default=0.0, metadata=_num(0.0, 1.0))
    neighbours: tuple[int, ...] = field(default=(), metadata={"max_len": MAX_UAVS, **_num(0, MAX_UAVS)})
    # (M, 4) rows of footprint centre x, y [m], radius [m], risk [0..1] of remembered obstacles
    obstacles: np.ndarray = field(
        default_factory=lambda: np.zeros((0, 4)),
        metadata={"dtype": "float64", "ndim": 2, "max_elems": 4 * 4096},
    )
    # the safety filter (agents/safety.py): the planner's command before it, and this agent's
    # counts so far of ticks it changed the command (> 1 cm/s) and found no safe command
    safety: str = field(default="off", metadata={"max_len": 128})  # a name or package.module:attr
    vel_plan_xy: tuple[float, float] | None = field(default=None, metadata=_vel())
    filter_interventions: int = field(default=0, metadata=_num(0, 2**40))
    filter_infeasible: int = field(default=0, metadata=_num(0, 2**40))


MESSAGE_TYPES: tuple[type, ...] = (Tick, UavState, Camera, Command, NeighbourState, Status, Event, Hold, Debug)
