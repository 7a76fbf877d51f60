"""The planner plugin API: what a planner receives and returns, and how one is found by name.

A planner is a pure function, called once per control period by the agent (agents/core.py)
and by the in-process evaluator alike:

    def my_planner(own: Own, neighbours: tuple[Neighbour, ...], memory: tuple[MemObstacle, ...],
                   state: PlannerState, params: PlannerParams) -> PlanOutput: ...

- `own`: this UAV's position, velocity, start and target (its formation slot) [m, m/s, world ENU];
- `neighbours`: the heard neighbours within `params.r_comm_m`, predicted to the period the
  command is flown in, nearest first;
- `memory`: the obstacles perception has seen, as footprints (circle or polygon);
- `state`: what this planner returned as `PlanOutput.state` one period earlier (PlannerState()
  at the start); a planner that keeps nothing returns it as it came;
- `params`: the run's planner parameters (every `--set` applied; the vehicle's v_max_mps,
  a_max_mps2, dt_s come from the world).

It returns a `PlanOutput`: the horizontal velocity command [m/s] and the state for the next
period (the force fields are for the observer and may stay zero). The safety filter
(`--safety cbf`) then corrects the command, as it does the built-ins'. A planner that raises
does not stop the agent: the UAV holds (a zero command, through the filter), the agent logs it
once, and the run's summary counts the periods (`planner_failures`).

Planners are found by name in the entry-point group `swarm.planners` (the built-ins register
there too, pyproject.toml), or given directly as `--planner package.module:attr`.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import inspect
from collections.abc import Callable

from agents.planners import PlannerState, PlanOutput
from agents.types import MemObstacle, Neighbour, Own
from swarm.core.config import PlannerParams
from swarm.core.errors import ConfigError

__all__ = ["MemObstacle", "Neighbour", "Own", "PlanOutput", "Planner", "PlannerParams", "PlannerState",
           "PLANNER_GROUP", "load_planner", "planner_names", "check_planner"]

Planner = Callable[[Own, tuple[Neighbour, ...], tuple[MemObstacle, ...], PlannerState, PlannerParams], PlanOutput]
PLANNER_GROUP = "swarm.planners"
_SHAPE = "a function (own, neighbours, memory, state, params) -> PlanOutput (agents/plugins.py)"


@functools.cache
def _registered() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=PLANNER_GROUP)}


def planner_names() -> list[str]:
    """Every planner registered in the `swarm.planners` entry-point group, sorted."""
    return sorted(_registered())


@functools.cache
def load_planner(name: str) -> Planner:
    """The planner `name` (a registered name or `package.module:attr`); ConfigError in one line
    for one that is missing or has the wrong shape."""
    if ":" in name:
        module, _, attr = name.partition(":")
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"--planner {name}: cannot load it ({type(exc).__name__}: {exc}); give "
                              "package.module:function of an importable module") from None
    else:
        ep = _registered().get(name)
        if ep is None:
            raise ConfigError(f"unknown planner {name!r}; choose one of {', '.join(planner_names())}, "
                              "or give package.module:function")
        try:
            obj = ep.load()
        except (ImportError, AttributeError) as exc:
            raise ConfigError(f"planner {name!r} ({ep.value}) cannot be loaded ({type(exc).__name__}: {exc}); "
                              "reinstall the package that registers it") from None
    if not callable(obj):
        raise ConfigError(f"planner {name!r} is a {type(obj).__name__}, not {_SHAPE}")
    try:
        inspect.signature(obj).bind(*range(5))
    except TypeError:
        raise ConfigError(f"planner {name!r} does not take five arguments; a planner is {_SHAPE}") from None
    except ValueError:  # no signature to read (a builtin): called as it is
        pass
    return obj


def check_planner(name: str) -> str:
    """`--planner NAME` checked now, before anything starts."""
    load_planner(name)
    return name
