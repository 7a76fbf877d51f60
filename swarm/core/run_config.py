"""A run's configuration, built once and served once.

`swarm up` (or `swarm world` alone, or the evaluator) builds it with `build`: the scenario, the
planner, the safety mode, the clock, the seed, the flight (dynamics, vehicle, wind, noise) and
the `--set` assignments, resolved into the world's and the planner's parameters. It is the run
record's meta.json, and the world serves the same JSON on `keys.meta_key(run)`. Every agent,
local or joined from another host, takes its planner, safety mode and parameters from there;
one whose own options say otherwise refuses to start (`differences`).
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import StrEnum

from swarm.core import scenario as scenarios
from swarm.core.airframe import DEFAULT_VEHICLE
from swarm.core.config import (
    DEFAULT_SAFETY,
    PlannerParams,
    Safety,
    WorldParams,
    apply_overrides,
    planner_params,
    safety_mode,
    set_name,
    split_sets,
)
from swarm.core.errors import ConfigError, SwarmError
from swarm.core.flight import DEFAULT_DYNAMICS, Flight, apply, flight
from swarm.core.scenario import Scenario
from swarm.core.vehicle import with_vehicle


class ClockMode(StrEnum):
    LOCKSTEP = "lockstep"  # the world waits for every agent's command each tick: reproducible
    REALTIME = "realtime"  # the world steps every dt_s with each UAV's newest command


CLOCKS = tuple(m.value for m in ClockMode)
DEFAULT_PLANNER = "oapf"


@dataclass(frozen=True)
class RunConfig:
    """What every process of a run flies with. The `*_ref` fields are what the user gave (a
    name, a family, a path or a SPEC); the parameters are resolved from them once."""

    scenario_ref: str = "paper"
    n: int = 5
    seed: int = 0  # the seeded family's layout, the wind's and the noise's draws
    clock: str = ClockMode.LOCKSTEP.value
    planner: str = DEFAULT_PLANNER
    safety: str = DEFAULT_SAFETY.value  # a Safety or a filter plugin's name
    dynamics: str = DEFAULT_DYNAMICS
    vehicle_ref: str = DEFAULT_VEHICLE
    wind_ref: str = "calm"
    noise_ref: str = "off"
    planner_sets: tuple[str, ...] = ()  # the --set assignments as routed by split_sets
    world_sets: tuple[str, ...] = ()
    world_params: WorldParams = field(default_factory=WorldParams)
    # its vehicle fields: the world's; its class: the planner's (a plugin's extends PlannerParams)
    planner_params: PlannerParams = field(default_factory=PlannerParams)

    def scenario(self) -> Scenario:
        return scenarios.load(self.scenario_ref, self.n, self.seed)

    def flight(self, altitude_m: float) -> Flight:
        return flight(self.dynamics, self.vehicle_ref, self.wind_ref, self.noise_ref, self.seed, altitude_m)

    def to_json(self) -> dict:
        out = dataclasses.asdict(self)
        out["safety"] = str(self.safety)
        out["planner_sets"], out["world_sets"] = list(self.planner_sets), list(self.world_sets)
        return out


_FIELDS = tuple(f.name for f in dataclasses.fields(RunConfig))


def resolve(sc: Scenario, fl: Flight, safety: Safety | str, planner_sets: tuple[str, ...] = (),
            world_sets: tuple[str, ...] = (), kind: type[PlannerParams] = PlannerParams
            ) -> tuple[WorldParams, PlannerParams]:
    """The world's parameters (the flight's vehicle, then the world's --set) and the planner's
    (`kind`, with the safety mode's defaults, its --set, then the world's vehicle fields, as an
    agent flies)."""
    wp = apply(fl, WorldParams(), sc.altitude_m, tuple(world_sets))
    return wp, with_vehicle(planner_params(safety, tuple(planner_sets), kind), wp)


def build(scenario_ref: str = "paper", n: int | None = None, seed: int = 0, clock: str = "lockstep",
          planner: str = DEFAULT_PLANNER, safety: Safety | str = DEFAULT_SAFETY, sets: tuple[str, ...] | list[str] = (),
          dynamics: str = DEFAULT_DYNAMICS, vehicle: str = DEFAULT_VEHICLE, wind: str = "calm",
          noise: str = "off", planner_kind: type[PlannerParams] = PlannerParams
          ) -> tuple[RunConfig, Scenario, Flight]:
    """The configuration of these options, checked (one-line ConfigError), with the scenario and
    the flight it loaded. The planner's name is checked by the caller, which also gives the
    class of its parameters (agents.plugins.params_type)."""
    if clock not in CLOCKS:
        raise ConfigError(f"--clock {clock!r}; choose {' or '.join(CLOCKS)}")
    mode = safety_mode(safety)
    sc = scenarios.load(scenario_ref, n, seed)
    fl = flight(dynamics, vehicle, wind, noise, seed, sc.altitude_m)
    psets, wsets = split_sets(list(sets), (planner_kind,))
    wp, pp = resolve(sc, fl, mode, psets, wsets, planner_kind)
    cfg = RunConfig(scenario_ref=scenario_ref, n=sc.n, seed=seed, clock=str(clock), planner=planner, safety=mode,
                    dynamics=str(dynamics), vehicle_ref=vehicle, wind_ref=wind, noise_ref=noise, planner_sets=psets,
                    world_sets=wsets, world_params=wp, planner_params=pp)
    return cfg, sc, fl


def meta(cfg: RunConfig, run_id: str, sc: Scenario, fl: Flight) -> dict:
    """meta.json, which the world also serves (as JSON): the configuration, and beside it for
    readers the run id, the scenario's name and the flight's labels."""
    return {"run_id": run_id, "scenario": sc.name, **fl.to_json(), "vehicle_params": fl.vehicle.to_json(),
            **cfg.to_json()}


def decode(payload: bytes, where: str, kind_of: Callable[[str], type[PlannerParams]] | None = None) -> RunConfig:
    """The configuration in `meta` JSON (its other fields ignored); SwarmError naming `where`
    otherwise. `kind_of(planner)`: the class of the planner's parameters (a plugin's,
    agents.plugins.params_type); without it PlannerParams, and a configuration with parameters
    of a plugin's own is refused rather than read without them."""
    try:
        values = json.loads(payload)
        if not isinstance(values, dict) or not set(_FIELDS) <= set(values):
            raise ValueError(f"expected the fields {', '.join(_FIELDS)}")
    except ValueError as exc:
        raise _unusable(where, exc) from None
    # a plugin this process cannot load is its own one line (which package to install)
    kind = PlannerParams if kind_of is None else kind_of(str(values["planner"]))
    try:
        mine = {name: values[name] for name in _FIELDS}
        mine["safety"] = safety_mode(mine["safety"])
        mine["planner_sets"], mine["world_sets"] = tuple(mine["planner_sets"]), tuple(mine["world_sets"])
        mine["world_params"] = _params(WorldParams, mine["world_params"])
        extra = set(mine["planner_params"]) - set(kind.__dataclass_fields__)
        if extra:
            raise ValueError(f"planner parameters {', '.join(sorted(extra))} are not {kind.__name__}'s")
        mine["planner_params"] = _params(kind, mine["planner_params"])
        return RunConfig(**mine)
    except (ValueError, TypeError, KeyError, ConfigError) as exc:
        raise _unusable(where, exc) from None


def _unusable(where: str, exc: Exception) -> SwarmError:
    return SwarmError(f"the run configuration on {where} is unusable ({exc}); is the world of this run "
                      "the same version as this process?")


def _params(kind: type, values: dict):
    """A parameter object from its JSON, each field converted to the type of its default."""
    defaults = kind()
    return kind(**{f.name: type(getattr(defaults, f.name))(values[f.name]) for f in dataclasses.fields(kind)})


@dataclass(frozen=True)
class Overrides:
    """An agent's or a joining host's own --planner, --safety and --set: optional, and each
    must agree with the run's configuration (None and () say nothing)."""

    planner: str | None = None
    safety: str | None = None
    sets: tuple[str, ...] = ()


def differences(cfg: RunConfig, mine: Overrides) -> list[str]:
    """What `mine` says otherwise than the run's configuration, as `--option value (the run's:
    value)`; empty when they agree."""
    out = []
    if mine.planner is not None and mine.planner != cfg.planner:
        out.append(f"--planner {mine.planner} (the run's: {cfg.planner})")
    if mine.safety is not None and safety_mode(mine.safety) != cfg.safety:
        out.append(f"--safety {mine.safety} (the run's: {cfg.safety})")
    psets, wsets = split_sets(list(mine.sets), (type(cfg.planner_params),))
    for params, items in ((cfg.planner_params, psets), (cfg.world_params, wsets)):
        for item in items:
            name = set_name(item)
            theirs = getattr(params, name)
            line = f"--set {item} (the run's: {name}={theirs!r})"
            if getattr(apply_overrides(params, [item]), name) != theirs and line not in out:
                out.append(line)
    return out


def check_agrees(cfg: RunConfig, mine: Overrides, run: str) -> None:
    """ConfigError in one line where `mine` disagrees with run `run`'s configuration."""
    clash = differences(cfg, mine)
    if clash:
        raise ConfigError(f"{'; '.join(clash)}: run {run} flies its own configuration, which its world "
                          "serves; drop these options (or give them to swarm up)")
