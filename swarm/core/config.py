"""Frozen parameter objects shared by several processes, and `--set name=value` overrides.

The planner's: paper, Table 1: r, d, phi_tol, alpha, beta, k_att, k_rep, d_pre, gamma, delta,
dis_threshold. The rest are added by the algorithm's specification or by this implementation
(not in the paper); all are listed with their reasons in docs/algorithm.md.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.metadata
from dataclasses import dataclass
from enum import StrEnum
from typing import TypeVar

from swarm.core.errors import ConfigError
from swarm.core.vehicle import VEHICLE_FIELDS, VehicleParams

P = TypeVar("P")


@dataclass(frozen=True)
class WorldParams(VehicleParams):
    """The simulated world: the vehicle (control period, speed, acceleration, body, arrival
    radius; swarm/core/vehicle.py), heading rate, camera and time limit."""

    yaw_rate_max_rps: float = 3.0  # heading rate limit [rad/s]
    cam_width_px: int = 128
    cam_height_px: int = 128
    cam_fov_deg: float = 90.0  # horizontal and vertical field of view
    cam_near_m: float = 0.1
    cam_far_m: float = 30.0
    time_limit_factor: float = 3.0  # a run ends unsuccessful after this x the nominal time

    def __post_init__(self) -> None:
        super().__post_init__()
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name not in VEHICLE_FIELDS and not value > 0:
                raise ConfigError(f"world parameter {f.name}={value!r} must be > 0")


WEIGHTINGS = ("continuous", "binary")


class Safety(StrEnum):
    """The built-in safety filters after the planner (agents/safety.py). A run's `safety` is one
    of these or a filter plugin's name (agents/plugins.py)."""

    OFF = "off"  # the planner's command as it is
    CBF = "cbf"  # the discrete barrier-function filter


DEFAULT_SAFETY = Safety.CBF  # what a run flies unless told otherwise
FILTER_GROUP = "swarm.filters"  # the entry-point group filters register in (the built-ins too)


@functools.cache
def _registered_filters() -> frozenset[str]:
    return frozenset(ep.name for ep in importlib.metadata.entry_points(group=FILTER_GROUP))


def filter_names() -> list[str]:
    """The built-in filters and every filter registered in `swarm.filters`, sorted."""
    return sorted({s.value for s in Safety} | _registered_filters())


def safety_mode(text: str) -> str:
    """`--safety TEXT` checked by name (a built-in, a registered filter, or package.module:attr,
    which agents.plugins.load_filter loads): ConfigError naming the choices."""
    text = str(text)
    if text in {s.value for s in Safety} or ":" in text or text in _registered_filters():
        return text
    raise ConfigError(f"--safety {text!r}; choose one of {', '.join(filter_names())}, "
                      "or give package.module:function")

M_SAFE_FILTERED_M = 0.3  # the sub-goal margin's default with the safety filter on [m] (planner_params)


@dataclass(frozen=True)
class PlannerParams(VehicleParams):
    """The vehicle's fields (dt_s, v_max_mps, a_max_mps2, r_uav_m, eps_goal_m) come from
    VehicleParams (swarm/core/vehicle.py); in a distributed run an agent takes them from the world."""

    # --- Table 1 of the paper ---
    r_comm_m: float = 6.0  # r: communication radius [m]
    d_m: float = 4.0  # d: ideal inter-UAV spacing [m]
    phi_tol_m: float = 0.7  # the paper's phi in eq 3: formation tolerance [m]
    alpha: float = 0.1  # eq 5 attraction gain between UAVs [1/s]
    beta: float = 10.0  # eq 5 repulsion gain between UAVs [m^4/s]
    k_att: float = 1.0  # target attraction gain (eq 7: [1/s]; eqs 14, 16: [m/s])
    k_rep: float = 500.0  # eq 9 obstacle repulsion gain [m^4/s]
    d_pre_m: float = 6.0  # obstacle "in view" range for sub-goals [m]
    gamma: float = 1.2  # eq 15 exponent on |s - t|
    delta: float = 16.0  # eq 16 sub-goal attraction distance scale [m]
    dis_threshold_m: float = 6.0  # perception keeps obstacles nearer than this [m]
    # --- added by ALGORITHM.md ---
    d_o_m: float = 6.0  # eq 9 repulsion radius [m]
    m_safe_m: float = 1.5  # safety margin: d_safe = R_obs + r_uav + m_safe [m]; 0.3 with the filter on
    r_on: float = 0.0  # sub-goal trigger (and binary weighting): risk must exceed this [0..1]
    eps_aux_m: float = 0.5  # sub-goal reached radius [m]
    k_nn: int = 3  # nearest neighbours kept
    e_cap: float = 50.0  # exponent cap in eq 16 (float overflow guard) [1]
    tau_s: float = 1.0  # final-approach time constant: v_lim = min(v_max, |t - p| / tau) [s]
    # --- added by this implementation ---
    weighting: str = "continuous"  # repulsion weight: "continuous" w = R, "binary" w = [R > r_on]
    view_half_angle_deg: float = 45.0  # half-width of the "in view" fan around the heading [deg]
    v_heading_min_mps: float = 1e-6  # below this speed the heading is unit(t - p) [m/s]
    f_stall: float = 1e-6  # |F| below this holds position and counts a stall [m/s]
    rho_min_m: float = 0.01  # eq 9 distance floor: keeps the force finite inside a footprint [m]
    min_component_px: int = 10  # perception ignores connected components with fewer pixels
    ground_z_min_m: float = 0.05  # perception drops points lower than this (ground) [m]
    fit_radius_max_m: float = 5.0  # a fitted footprint circle larger than this is implausible [m]
    flat_rms_max_m: float = 0.02  # a view is flat-faced (a box) within this RMS of two lines, not of a circle [m]
    # a shorter view is never flat-faced: over 0.9 m an arc of radius fit_radius_max_m bulges
    # from its chord by L^2 / (8 R) = 2 cm, no more than flat_rms_max_m [m]
    flat_length_min_m: float = 0.9
    box_unseen_depth_m: float = 1.0  # a flat-faced footprint thinner than this is swept back to it [m]
    body_memory_ticks: int = 15  # an unheard UAV body stays an obstacle this long after last seen [ticks]
    # --- the safety filter and the ORCA baseline (ALGORITHM.md "Beyond the paper", docs/safety.md) ---
    cbf_margin_uav_m: float = 0.1  # filter: D_uu = 2 r_uav + this between UAV centres [m]
    cbf_margin_obs_m: float = 0.1  # filter: keep r_uav + this from an obstacle footprint [m]
    cbf_gain: float = 0.5  # filter: discrete barrier gain inside a margin, h(k+1) >= (1 - gain) h(k) [1]
    cbf_brake_share: float = 0.8  # filter: share of a_max a barrier's braking curve plans with [1]
    # filter: inside a margin the UAV backs off at gain h / dt, but no faster than this (a push of
    # the wind into a wide flight margin, or two margins that overlap, is left slowly) [m/s]
    cbf_backoff_max_mps: float = 0.5
    jam_progress_m: float = 0.5  # filter: coming this much nearer the target resets the jam count [m]
    jam_ticks: int = 30  # filter: this many steps without that progress, target far, start the bias [ticks]
    jam_goal_m: float = 1.0  # filter: the target counts as far beyond this [m]
    jam_turn_deg: float = 30.0  # filter: the jammed command is turned this far to the right [deg]
    jam_hold_ticks: int = 20  # filter: the bias holds this long once started [ticks]
    orca_horizon_s: float = 3.0  # ORCA time horizon against other UAVs [s]
    orca_horizon_obst_s: float = 2.0  # ORCA time horizon against obstacles [s]
    orca_max_neighbours: int = 10  # ORCA neighbours considered

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("r_comm_m", "d_m", "d_o_m", "tau_s", "k_nn",
                     "view_half_angle_deg", "rho_min_m", "min_component_px", "fit_radius_max_m",
                     "flat_rms_max_m", "flat_length_min_m", "box_unseen_depth_m",
                     "e_cap", "cbf_gain", "cbf_backoff_max_mps", "jam_progress_m", "jam_ticks", "jam_goal_m", "jam_hold_ticks",
                     "orca_horizon_s", "orca_horizon_obst_s",
                     "orca_max_neighbours"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"planner parameter {name}={getattr(self, name)!r} must be > 0")
        for name in ("cbf_margin_uav_m", "cbf_margin_obs_m"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"planner parameter {name}={getattr(self, name)!r} must be >= 0")
        for name in ("cbf_gain", "cbf_brake_share"):
            if not 0 < getattr(self, name) <= 1.0:
                raise ConfigError(f"planner parameter {name}={getattr(self, name)!r} must be in (0, 1]")
        if self.weighting not in WEIGHTINGS:
            raise ConfigError(f"planner parameter weighting={self.weighting!r}; "
                              f"choose one of {', '.join(WEIGHTINGS)}")


def planner_params(safety: Safety | str, assignments: list[str] | tuple[str, ...] = (),
                   kind: type[PlannerParams] = PlannerParams) -> PlannerParams:
    """The parameters an agent plans with under `--safety safety`, `--set` assignments applied;
    `kind`: the planner's own parameters (PlannerParams extended by a plugin, agents/plugins.py).

    With a filter on (any but "off") the sub-goal margin m_safe defaults to M_SAFE_FILTERED_M
    instead of ALGORITHM.md's 1.5 m: the filter itself keeps r_uav + cbf_margin_obs_m from every
    footprint, and the wide margin only makes the swarm break formation and fly around gaps
    (docs/safety.md, measured). `--set m_safe_m=...` sets the margin in either mode.
    """
    base = kind() if safety_mode(safety) == Safety.OFF else kind(m_safe_m=M_SAFE_FILTERED_M)
    return apply_overrides(base, assignments)


def set_name(item: str) -> str:
    """The name of a `--set name=value` assignment; ConfigError for one that is not name=value."""
    name, sep, _ = item.partition("=")
    if not sep:
        raise ConfigError(f"--set {item!r} is not name=value; write e.g. --set k_rep=300")
    return name.strip()


def apply_overrides(params: P, assignments: list[str] | tuple[str, ...]) -> P:
    """Return `params` with `name=value` assignments applied, converted to each field's type."""
    types = {f.name: type(getattr(params, f.name)) for f in dataclasses.fields(params)}
    changes: dict[str, object] = {}
    for item in assignments:
        name, text = set_name(item), item.partition("=")[2]
        if name not in types:
            raise ConfigError(
                f"--set {name}: no such parameter of {type(params).__name__}; "
                f"choose one of {', '.join(sorted(types))}"
            )
        kind = types[name]
        text = text.strip()
        try:
            if kind is bool:
                if text.lower() not in ("true", "false", "1", "0"):
                    raise ValueError(text)
                value: object = text.lower() in ("true", "1")
            else:
                value = kind(text)
        except ValueError:
            raise ConfigError(f"--set {name}={text!r}: expected a {kind.__name__}") from None
        changes[name] = value
    try:
        return dataclasses.replace(params, **changes)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"--set: {exc}") from None


def split_sets(assignments: list[str], kinds: tuple[type[PlannerParams], ...] = (PlannerParams,)
               ) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Route `name=value` to the planner, the world, or both (v_max_mps, dt_s, ... are shared);
    `kinds`: the planners' parameters (a plugin's extend PlannerParams): a name one of them
    has is the planner's, checked against each that has it."""
    planner_names = set().union(*(k.__dataclass_fields__ for k in kinds))
    world_names = set(WorldParams.__dataclass_fields__)
    p, w = [], []
    for item in assignments:
        name = set_name(item)
        if name not in planner_names | world_names:
            raise ConfigError(f"--set {name}: no such parameter; choose one of "
                              f"{', '.join(sorted(planner_names | world_names))}")
        if name in planner_names:
            p.append(item)
        if name in world_names:
            w.append(item)
    for kind in kinds:  # validate now, before anything starts
        apply_overrides(kind(), [item for item in p if set_name(item) in kind.__dataclass_fields__])
    apply_overrides(WorldParams(), w)
    return tuple(p), tuple(w)

