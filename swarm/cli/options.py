"""Options and option parsers that several commands share."""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Annotated

import typer

from swarm.core.bus import DEFAULT_ENDPOINT
from swarm.core.config import filter_names
from swarm.core.errors import ConfigError
from swarm.core.flight import Dynamics
from swarm.core.run_config import ClockMode

MAX_RENDER_WORKERS = 8


def render_workers_of(value: str | int) -> int:
    """`--render-workers`: auto (one per core this process may use, at most 8) or 0 to 8."""
    if value == "auto":
        return max(1, min(MAX_RENDER_WORKERS, len(os.sched_getaffinity(0))))
    try:
        count = int(value)
    except ValueError:
        count = -1
    if not 0 <= count <= MAX_RENDER_WORKERS:
        raise ConfigError(f"--render-workers {value}; choose auto (one per core), 0 (render in the "
                          f"world's main thread) or up to {MAX_RENDER_WORKERS}")
    return count



def tls_files(listen: tuple[str, ...], cert: Path | None, key: Path | None):
    """The router's TLS listener files; required with a tls/ endpoint, refused without one."""
    from swarm.core.security import TlsFiles

    wants = any(ep.startswith("tls/") for ep in listen)
    if (cert is None) != (key is None):
        raise ConfigError("give both --tls-cert and --tls-key, or neither")
    if cert is None:
        if wants:
            raise ConfigError("a tls/ --listen endpoint needs --tls-cert FILE.pem and --tls-key FILE.pem")
        return None
    if not wants:
        raise ConfigError("--tls-cert/--tls-key given but no --listen tls/HOST:PORT endpoint uses them")
    for what, path in (("--tls-cert", cert), ("--tls-key", key)):
        if not path.is_file():
            raise ConfigError(f"{what} {str(path)!r} is not a readable file")
    return TlsFiles(cert.resolve(), key.resolve())


STDOUT = Path("-")  # `--json -`


def json_option(help_: str):
    """`--json PATH` of every command that writes JSON: PATH, or `-` for standard output."""
    return typer.Option("--json", metavar="PATH", allow_dash=True, help=help_)


def check_json_path(path: Path | None) -> None:
    """Refuse a --json file in a missing folder before the command runs, not after."""
    if path is not None and path != STDOUT and not path.parent.is_dir():
        raise ConfigError(f"--json {path}: there is no folder {str(path.parent)!r}; "
                          "create it, or give - for standard output")


def write_json_to(path: Path, data: object) -> None:
    """`--json PATH`: the JSON to PATH (whole or not at all), or to standard output for `-`."""
    from swarm.core.record import write_json

    if path == STDOUT:
        sys.stdout.write(json.dumps(data, indent=2) + "\n")
        sys.stdout.flush()
    else:
        write_json(path, data)


SetOpt = Annotated[list[str] | None, typer.Option("--set", help="name=value parameter override (repeatable)")]
RunOpt = Annotated[str, typer.Option("--run", help="run id (the second chunk of every key)")]
ConnectOpt = Annotated[list[str] | None, typer.Option("--connect", help=f"router endpoint (default {DEFAULT_ENDPOINT})")]
DynamicsOpt = Annotated[Dynamics, typer.Option(help="how the UAVs fly: kinematic (ideal points) or quadrotor (rigid bodies under a flight controller)")]
VehicleOpt = Annotated[str, typer.Option(help="vehicle preset (x500, cf2x) or a vehicle .toml: body, rotors, controller and the planner's v_max, a_max, r_uav")]
WindOpt = Annotated[str, typer.Option(help="calm, light, moderate, severe, or a SPEC such as speed=6,dir=90,turbulence=moderate,gusts=on (quadrotor only)")]
NoiseOpt = Annotated[str, typer.Option(help="sensing noise: off, on (GNSS/VIO-grade state estimate, noisy depth) or a SPEC such as pos=0.05,bias=0.1")]


ScenarioOpt = Annotated[str, typer.Option(help="built-in name (paper, open), a seeded family (random-K, random-boxes-K, crossing-G, circle-N; see README), or a .toml path")]
SeedOpt = Annotated[int, typer.Option(help="layout seed of a seeded family (random-K, random-boxes-K, crossing-G, circle-N); also draws the wind and the noise")]
ClockOpt = Annotated[ClockMode, typer.Option(help="lockstep (the world waits for every agent: reproducible) or realtime (it steps every dt_s)")]
PLANNER_HELP = ("straight, tapf, iapf, oapf, orca, a planner a package registers (swarm.planners entry points), "
                "or package.module:function (docs/plugins.md)")
PlannerOpt = Annotated[str, typer.Option(help=PLANNER_HELP)]


def config_of(scenario: str, n: int | None, seed: int, clock: str, planner: str, safety: str,
              sets: list[str] | None, dynamics: str, vehicle: str, wind: str, noise: str):
    """(RunConfig, Scenario, Flight) of a run's options, checked: one line for a bad one."""
    from agents.plugins import check_filter, params_type
    from swarm.core import run_config

    check_filter(safety)
    return run_config.build(scenario, n, seed, clock, planner, safety, tuple(sets or ()), dynamics, vehicle,
                            wind, noise, params_type(planner))


SAFETY_HELP = ("off, cbf, a filter a package registers (swarm.filters entry points), or package.module:function "
               "(docs/plugins.md); with a filter on the sub-goal margin m_safe_m defaults to 0.3 m, not 1.5 (docs/safety.md)")
SafetyOpt = Annotated[str, typer.Option(help=f"safety filter after the planner: {SAFETY_HELP}",
                                        autocompletion=filter_names)]



OverridePlannerOpt = Annotated[str | None, typer.Option(
    "--planner", help="refuse to start unless the run flies this planner (default: the run's)")]
OverrideSafetyOpt = Annotated[str | None, typer.Option(
    "--safety", help="refuse to start unless the run flies this safety mode (default: the run's)")]
OverrideSetOpt = Annotated[list[str] | None, typer.Option(
    "--set", help="name=value: refuse to start unless the run's parameter has this value (repeatable)")]


def overrides_of(planner: str | None, safety: str | None, sets: list[str] | None):
    """An agent's own --planner, --safety, --set, each checked for form now; whether they agree
    with the run's configuration is checked once the world serves it."""
    from agents.plugins import check_filter, params_type
    from swarm.core.config import set_name, split_sets
    from swarm.core.run_config import Overrides

    if safety is not None:
        check_filter(safety)
    if planner is not None:
        split_sets(list(sets or ()), (params_type(planner),))
    for item in sets or ():  # without --planner the names are checked against the run's planner's
        set_name(item)  # parameters once the world serves them (run_config.differences)
    return Overrides(planner, safety, tuple(sets or ()))
