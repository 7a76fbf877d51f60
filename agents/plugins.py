"""The plugin API: what a planner and a safety filter receive and return, and how each is
found by name.

A planner is a pure function, called once per control period by the agent (agents/core.py)
and by the in-process evaluator alike:

    def my_planner(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
                   state: PlannerState, params: PlannerParams) -> PlanOutput: ...

- `own`: this UAV's position, velocity, start and target (its formation slot) [m, m/s, world ENU];
- `neighbours`: the heard neighbours within `params.r_comm_m`, predicted to the period the
  command is flown in, nearest first;
- `memory`: the obstacles perception has seen, as footprints (circle or polygon);
- `state`: what this planner returned as `PlanOutput.state` one period earlier (PlannerState()
  at the start); a planner that keeps nothing returns it as it came, one that keeps its own
  memory puts it in `state.memo` (what a checkpoint keeps: agents/planners.py);
- `params`: the run's planner parameters (every `--set` applied; the vehicle's v_max_mps,
  a_max_mps2, dt_s come from the world). A planner may declare parameters of its own: its
  attribute `params` is a frozen dataclass that extends PlannerParams, each new field with a
  default (float, int, str or bool); `--set name=value` sets them as it sets the built-ins',
  checked the same way, and the planner receives an instance of that class.

It returns a `PlanOutput`: the horizontal velocity command [m/s] and the state for the next
period (the force fields are for the observer and may stay zero). The safety filter then
corrects the command. A planner that raises does not stop the agent: the UAV holds (a zero
command, through the filter), the agent logs it once, and the run's summary counts the periods
(`planner_failures`).

A safety filter has the built-in `cbf`'s signature (agents/safety.py, `cbf_filter`):

    def my_filter(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy) -> FilterResult

- `pos_xy`, `vel_xy`: the UAV's position [m] and the velocity it flies from [m/s];
- `v_nom`: the planner's command [m/s]; `neighbours`, `memory`, `params`: as the planner's;
- `hold_ticks`: the periods the world may fly this command (1 in lockstep);
- `lead_xy`: a quadrotor's flown velocity ahead of its lag model [m/s], None for a point.

It returns a `FilterResult` (the command to send, FILTER_* flags, the barriers it counted). A
filter that raises does not stop the agent either: that period the built-in `cbf` filters a
zero command (the UAV holds), the agent logs it once, and the summary counts `filter_failures`.

Both are found by name in the entry-point groups `swarm.planners` and `swarm.filters` (the
built-ins register there too, pyproject.toml), or given directly as `package.module:attr`.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib
import importlib.metadata
import inspect
from collections.abc import Callable

import numpy as np

from agents.planners import PlannerState, PlanOutput
from agents.safety import FilterResult, cbf_filter
from agents.types import MemObstacle, Neighbour, Own
from swarm.core.config import (
    FILTER_GROUP,
    PlannerParams,
    Safety,
    WorldParams,
    filter_names,
    safety_mode,
)
from swarm.core.errors import ConfigError

__all__ = ["FilterResult", "cbf_filter", "MemObstacle", "Neighbour", "Own", "PlanOutput", "Planner", "PlannerParams",
           "PlannerState", "SafetyFilter", "FILTER_GROUP", "PLANNER_GROUP", "check_filter", "check_planner",
           "filter_names", "load_filter", "load_planner", "params_type", "planner_names"]

Planner = Callable[[Own, tuple[Neighbour, ...], tuple[MemObstacle, ...], PlannerState, PlannerParams], PlanOutput]
SafetyFilter = Callable[[np.ndarray, np.ndarray, np.ndarray, tuple[Neighbour, ...], tuple[MemObstacle, ...],
                         PlannerParams, int, "np.ndarray | None"], FilterResult]
PLANNER_GROUP = "swarm.planners"
_PLANNER = ("planner", "--planner", 5,
            "a function (own, neighbours, memory, state, params) -> PlanOutput (agents/plugins.py)")
_FILTER = ("filter", "--safety", 8, "a function (pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, "
           "lead_xy) -> FilterResult (agents/plugins.py)")
_PARAM_TYPES = (float, int, str, bool)


@functools.cache
def _registered(group: str) -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=group)}


def planner_names() -> list[str]:
    """Every planner registered in the `swarm.planners` entry-point group, sorted."""
    return sorted(_registered(PLANNER_GROUP))


def _load(name: str, group: str, what: tuple[str, str, int, str], choices: list[str]) -> Callable:
    """The function `name` of `group` (a registered name or `package.module:attr`), of `what`'s
    arity; ConfigError in one line for one that is missing or has the wrong shape."""
    kind, flag, arity, shape = what
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"{flag} {name}: cannot load it ({type(exc).__name__}: {exc}); give "
                              "package.module:function of an importable module") from None
    else:
        ep = _registered(group).get(name)
        if ep is None:
            raise ConfigError(f"unknown {kind} {name!r}; choose one of {', '.join(choices)}, "
                              "or give package.module:function")
        try:
            obj = ep.load()
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"{kind} {name!r} ({ep.value}) cannot be loaded ({type(exc).__name__}: {exc}); "
                              "reinstall the package that registers it") from None
    if not callable(obj):
        raise ConfigError(f"{kind} {name!r} is a {type(obj).__name__}, not {shape}")
    try:
        inspect.signature(obj).bind(*range(arity))
    except TypeError:
        raise ConfigError(f"{kind} {name!r} does not take {arity} arguments; a {kind} is {shape}") from None
    except ValueError:  # no signature to read (a builtin): called as it is
        pass
    return obj


@functools.cache
def load_planner(name: str) -> Planner:
    """The planner `name` (a registered name or `package.module:attr`); ConfigError in one line
    for one that is missing or has the wrong shape."""
    return _load(name, PLANNER_GROUP, _PLANNER, planner_names())


@functools.cache
def params_type(name: str) -> type[PlannerParams]:
    """The class of planner `name`'s parameters: its `params` attribute (a frozen dataclass that
    extends PlannerParams, each new field a float, int, str or bool with a default), or
    PlannerParams; ConfigError in one line for one of another shape."""
    kind = getattr(load_planner(name), "params", PlannerParams)
    if not (isinstance(kind, type) and issubclass(kind, PlannerParams) and dataclasses.is_dataclass(kind)):
        raise ConfigError(f"planner {name!r}: its params is {kind!r}, not a frozen dataclass that extends "
                          "PlannerParams (agents/plugins.py)")
    try:
        defaults = kind()
    except Exception as exc:  # a plugin's own __post_init__ or a field without a default
        raise ConfigError(f"planner {name!r}: {kind.__name__}() fails ({type(exc).__name__}: {exc}); "
                          "every parameter needs a valid default") from None
    world = set(WorldParams.__dataclass_fields__) - set(PlannerParams.__dataclass_fields__)
    for f in dataclasses.fields(kind):
        if f.name in PlannerParams.__dataclass_fields__:
            continue
        if type(getattr(defaults, f.name)) not in _PARAM_TYPES:
            raise ConfigError(f"planner {name!r}: parameter {f.name} defaults to a "
                              f"{type(getattr(defaults, f.name)).__name__}; a parameter is a float, int, str or bool")
        if f.name in world:
            raise ConfigError(f"planner {name!r}: parameter {f.name} has the name of a world parameter; rename it")
    return kind


def check_planner(name: str) -> str:
    """`--planner NAME` checked now, before anything starts: the function and its parameters."""
    params_type(name)
    return name


@functools.cache
def load_filter(name: str) -> SafetyFilter | None:
    """The safety filter `name` (`off`: None, the planner's command as it is; a registered name;
    or `package.module:attr`); ConfigError in one line for one that is missing or has the wrong shape."""
    if name == Safety.OFF:
        return None
    return _load(name, FILTER_GROUP, _FILTER, filter_names())


def check_filter(name: str) -> str:
    """`--safety NAME` checked now, before anything starts: the name, then the function."""
    load_filter(safety_mode(name))
    return str(name)
