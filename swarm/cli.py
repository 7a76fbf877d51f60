"""The `swarm` command line. User errors become one line on stderr and exit code 1."""

from __future__ import annotations

import functools
import logging
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from swarm.bus import DEFAULT_ENDPOINT
from swarm.config import WorldParams, apply_overrides
from swarm.errors import ConfigError, SwarmError

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, no_args_is_help=True,
                  help="A Zenoh-distributed, multi-process UAV swarm runtime.")
err = Console(stderr=True)


def user_errors(fn):
    """Turn the project's errors into one line naming the problem and the fix."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            return fn(*args, **kwargs)
        except SwarmError as exc:
            err.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(1) from None

    return wrapper


def _logging(level: str = "INFO") -> None:
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


def _watch_parent(enabled: bool) -> None:
    if enabled:
        from swarm.lifecycle import exit_when_orphaned

        exit_when_orphaned()


def split_sets(assignments: list[str]) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """Route `name=value` to the planner, the world, or both (v_max_mps, dt_s, ... are shared)."""
    from agents.params import PlannerParams

    planner_names = set(PlannerParams.__dataclass_fields__)
    world_names = set(WorldParams.__dataclass_fields__)
    p, w = [], []
    for item in assignments:
        name = item.partition("=")[0].strip()
        if name not in planner_names | world_names:
            raise ConfigError(f"--set {name}: no such parameter; choose one of "
                              f"{', '.join(sorted(planner_names | world_names))}")
        if name in planner_names:
            p.append(item)
        if name in world_names:
            w.append(item)
    apply_overrides(PlannerParams(), p)  # validate now, before anything starts
    apply_overrides(WorldParams(), w)
    return tuple(p), tuple(w)


SetOpt = Annotated[list[str] | None, typer.Option("--set", help="name=value parameter override (repeatable)")]
RunOpt = Annotated[str, typer.Option("--run", help="run id (the second chunk of every key)")]
ConnectOpt = Annotated[list[str] | None, typer.Option("--connect", help=f"router endpoint (default {DEFAULT_ENDPOINT})")]


@app.command()
@user_errors
def up(
    n: Annotated[int, typer.Option(help="number of UAVs, 1 to 50")] = 5,
    scenario: Annotated[str, typer.Option(help="built-in name (paper, open) or a .toml path")] = "paper",
    planner: Annotated[str, typer.Option(help="straight, tapf, iapf or oapf")] = "oapf",
    clock: Annotated[str, typer.Option(help="lockstep or realtime")] = "lockstep",
    seed: Annotated[int, typer.Option(help="seed for randomised scenarios")] = 0,
    run_dir: Annotated[Path | None, typer.Option(help="run record folder (default runs/<run-id>)")] = None,
    run_id: Annotated[str | None, typer.Option("--run", help="run id (default: generated)")] = None,
    until_done: Annotated[bool, typer.Option(help="end when every live UAV has arrived")] = False,
    timeout: Annotated[float, typer.Option(help="wall-clock limit of the run [s]")] = 600.0,
    listen: Annotated[list[str] | None, typer.Option(help=f"router endpoint (default {DEFAULT_ENDPOINT})")] = None,
    set_: SetOpt = None,
    restart: Annotated[str, typer.Option(help="restart policy: never, on-failure, always")] = "never",
    max_restarts: Annotated[int, typer.Option(help="restarts allowed per process")] = 3,
) -> None:
    """Run a world server and one agent process per UAV over Zenoh; print and write a summary."""
    from agents.planners import PLANNERS
    from swarm import scenario as scenarios
    from swarm.launch import UpOptions, new_run_id, run_swarm
    from swarm.supervisor import Restart

    _logging("WARNING")
    if not 1 <= n <= scenarios.MAX_UAVS:
        raise ConfigError(f"--n {n} is out of range; choose 1 to {scenarios.MAX_UAVS}")
    if planner not in PLANNERS:
        raise ConfigError(f"unknown planner {planner!r}; choose one of {', '.join(sorted(PLANNERS))}")
    if clock not in ("lockstep", "realtime"):
        raise ConfigError(f"--clock {clock!r}; choose lockstep or realtime")
    restarts = {r.value: r for r in Restart}
    if restart not in restarts:
        raise ConfigError(f"--restart {restart!r}; choose one of {', '.join(restarts)}")
    sc = scenarios.load(scenario, n)
    psets, wsets = split_sets(set_ or [])
    opts = UpOptions(
        scenario_ref=scenario, scenario=sc, n=n, planner=planner, clock=clock, seed=seed,
        run_id=run_id or new_run_id(sc.name), run_dir=run_dir, until_done=until_done,
        timeout_s=timeout, listen=tuple(listen or [DEFAULT_ENDPOINT]), planner_sets=psets,
        world_sets=wsets, world_params=apply_overrides(WorldParams(), wsets),
        restart=restarts[restart], max_restarts=max_restarts,
    )
    from swarm import keys

    keys.check_run_id(opts.run_id)
    run_swarm(opts, Console())


@app.command()
@user_errors
def world(
    run: RunOpt,
    scenario: Annotated[str, typer.Option(help="built-in name or .toml path")] = "paper",
    n: Annotated[int | None, typer.Option(help="number of UAVs (default: the scenario's)")] = None,
    clock: Annotated[str, typer.Option(help="lockstep or realtime")] = "lockstep",
    run_dir: Annotated[Path | None, typer.Option(help="run record folder (default runs/<run-id>)")] = None,
    connect: ConnectOpt = None,
    until_done: Annotated[bool, typer.Option(help="end when every live UAV has arrived")] = True,
    set_: SetOpt = None,
    barrier_timeout: Annotated[float, typer.Option(help="lockstep wait for missing commands [s]")] = 2.0,
    start_timeout: Annotated[float, typer.Option(help="wait for all agents before tick 0 [s]")] = 60.0,
    resume: Annotated[bool, typer.Option(help="continue from the run folder's checkpoint")] = False,
    exit_with_parent: Annotated[bool, typer.Option(help="stop when the parent process dies")] = False,
) -> None:
    """The world server: PyBullet world, cameras, clock and run record (python -m world.server)."""
    from swarm import scenario as scenarios
    from world.server import ClockMode, WorldOptions, serve

    _logging()
    _watch_parent(exit_with_parent)
    modes = {m.value: m for m in ClockMode}
    if clock not in modes:
        raise ConfigError(f"--clock {clock!r}; choose lockstep or realtime")
    sc = scenarios.load(scenario, n)
    opts = WorldOptions(
        run=run, scenario=sc, run_dir=run_dir or Path("runs") / run,
        connect=tuple(connect or [DEFAULT_ENDPOINT]), clock=modes[clock], until_done=until_done,
        params=apply_overrides(WorldParams(), set_ or []), barrier_timeout_s=barrier_timeout,
        start_timeout_s=start_timeout, resume=resume,
    )
    raise typer.Exit(serve(opts))


@app.command()
@user_errors
def agent(
    run: RunOpt,
    id_: Annotated[int, typer.Option("--id", help="UAV id (0-based slot in the scenario)")],
    planner: Annotated[str, typer.Option(help="straight, tapf, iapf or oapf")] = "oapf",
    connect: ConnectOpt = None,
    set_: SetOpt = None,
    exit_with_parent: Annotated[bool, typer.Option(help="stop when the parent process dies")] = False,
) -> None:
    """One UAV agent: perception, neighbours, planner (python -m agents.uav)."""
    from agents.params import PlannerParams
    from agents.uav import AgentOptions, serve

    _logging()
    _watch_parent(exit_with_parent)
    opts = AgentOptions(run=run, uav_id=id_, planner=planner, connect=tuple(connect or [DEFAULT_ENDPOINT]),
                        params=apply_overrides(PlannerParams(), set_ or []))
    raise typer.Exit(serve(opts))


bench_app = typer.Typer(no_args_is_help=True, help="Benchmarks that print figures (median, p99, ratios).")
app.add_typer(bench_app, name="bench")

JsonOpt = Annotated[Path | None, typer.Option("--json", help="also write the figures to this JSON file")]


@bench_app.command("runtime")
@user_errors
def bench_runtime(
    json_: JsonOpt = None,
    n: Annotated[int, typer.Option(help="number of UAVs")] = 5,
    planner: Annotated[str, typer.Option(help="planner the run uses")] = "oapf",
    scenario: Annotated[str, typer.Option(help="scenario name or path")] = "paper",
) -> None:
    """World tick split, command round trip and real-time factor of a real lockstep run."""
    from tools.bench_runtime import run

    run(json_path=json_, n=n, planner=planner, scenario=scenario)


@bench_app.command("agent")
@user_errors
def bench_agent(
    json_: JsonOpt = None,
    planner: Annotated[str, typer.Option(help="planner to time")] = "oapf",
    frames: Annotated[int, typer.Option(help="frames to time")] = 300,
) -> None:
    """Per-step cost of one agent at 128 x 128: decode, perception, planning."""
    from tools.bench_agent import run

    run(json_path=json_, planner=planner, frames=frames)


@bench_app.command("paper")
@user_errors
def bench_paper(
    json_: JsonOpt = None,
    plots: Annotated[Path | None, typer.Option(help="folder for the Fig. 8 / Fig. 9 PNG files")] = None,
    distributed: Annotated[bool, typer.Option(help="run through the real multi-process system")] = False,
) -> None:
    """T-APF, I-APF and O-APF for n = 1, 3, 5 beside the paper's Table 2."""
    from tools.bench_paper import run

    run(json_path=json_, plots_dir=plots, distributed=distributed)


def main() -> None:
    app()


if __name__ == "__main__":
    main()
