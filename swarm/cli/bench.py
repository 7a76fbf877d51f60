"""`swarm bench ...`: benchmarks that print figures."""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated

import typer

from swarm.cli.app import app, help_without_command, user_errors
from swarm.cli.options import (
    PLANNER_HELP,
    STDOUT,
    DynamicsOpt,
    PlannerOpt,
    SafetyOpt,
    SetOpt,
    VehicleOpt,
    check_json_path,
    json_option,
    render_workers_of,
)
from swarm.core.config import DEFAULT_SAFETY, split_sets
from swarm.core.errors import ConfigError
from swarm.core.flight import BENCH_DYNAMICS
from swarm.core.run_config import DEFAULT_PLANNER

bench_app = typer.Typer(help="Benchmarks that print figures (median, p99, ratios).")
bench_app.callback(invoke_without_command=True)(help_without_command)
app.add_typer(bench_app, name="bench")

JsonOpt = Annotated[Path | None, json_option(
    "also write the figures as JSON to PATH (-: to standard output, and what the bench prints to stderr)")]


@contextlib.contextmanager
def json_file(path: Path | None) -> Iterator[Path | None]:
    """The file a bench writes its --json to: PATH itself; for `-`, a temporary file copied to
    standard output at the end, while all the bench prints (its child processes too: the file
    descriptor is moved) goes to stderr, so standard output holds the JSON alone."""
    check_json_path(path)
    if path != STDOUT:
        yield path
        return
    with tempfile.TemporaryDirectory(prefix="swarm-json-") as folder:
        out = Path(folder) / "bench.json"
        sys.stdout.flush()
        stdout = os.dup(1)
        os.dup2(2, 1)
        try:
            yield out
        finally:
            sys.stdout.flush()
            os.dup2(stdout, 1)
            os.close(stdout)
            if out.exists():  # also after a failure, where the bench wrote it first (bench mc)
                sys.stdout.write(out.read_text())
                sys.stdout.flush()


@bench_app.command("runtime")
@user_errors
def bench_runtime(
    json_: JsonOpt = None,
    n: Annotated[int, typer.Option(help="number of UAVs")] = 5,
    planner: PlannerOpt = DEFAULT_PLANNER,
    scenario: Annotated[str, typer.Option(help="scenario name or path")] = "paper",
    render_workers: Annotated[str, typer.Option(help="the world's camera-drawing processes (auto: one per core)")] = "auto",
    safety: SafetyOpt = DEFAULT_SAFETY,
    dynamics: Annotated[str, typer.Option(help="comma-separated, one run each: quadrotor,kinematic also prints the ratio of their real-time factors")] = BENCH_DYNAMICS.value,
) -> None:
    """Tick split, round trip and real-time factor of a real run."""
    from agents.plugins import check_filter, check_planner
    from swarm.core.flight import DYNAMICS
    from tools.bench_runtime import run
    from tools.common import parse_list

    check_planner(planner)
    kinds = tuple(parse_list(dynamics, "--dynamics"))
    for d in kinds:
        if d not in DYNAMICS:
            raise ConfigError(f"--dynamics {d!r}; choose from {', '.join(DYNAMICS)}")
    with json_file(json_) as out:
        run(json_path=out, n=n, planner=planner, scenario=scenario, render_workers=render_workers_of(render_workers),
            safety=check_filter(safety), dynamics=kinds)


@bench_app.command("scale")
@user_errors
def bench_scale(
    json_: JsonOpt = None,
    n: Annotated[str, typer.Option(help="swarm sizes, comma-separated")] = "5,10,20,50",
    scenario: Annotated[str, typer.Option(help="scenario name or path")] = "open",
    planner: PlannerOpt = DEFAULT_PLANNER,
    render_workers: Annotated[str, typer.Option(help="the world's camera-drawing processes (auto: one per core)")] = "auto",
    plots: Annotated[Path | None, typer.Option(help="folder for scale.png: each figure against n")] = None,
    dynamics: DynamicsOpt = BENCH_DYNAMICS,
) -> None:
    """Per swarm size: tick time, real-time factor, CPU per tick of each process, fan-in, RSS."""
    from agents.plugins import check_planner
    from swarm.core.flight import DYNAMICS
    from tools.bench_scale import run
    from tools.common import parse_ns

    render_workers_of(render_workers)
    check_planner(planner)
    if dynamics not in DYNAMICS:
        raise ConfigError(f"--dynamics {dynamics!r}; choose from {', '.join(DYNAMICS)}")
    with json_file(json_) as out:
        run(json_path=out, ns=parse_ns(n), scenario=scenario, planner=planner, render_workers=render_workers,
            plots_dir=plots, dynamics=dynamics)


@bench_app.command("frames")
@user_errors
def bench_frames(
    json_: JsonOpt = None,
    scenario: Annotated[str, typer.Option(help="scenario name or path")] = "open",
    n: Annotated[int, typer.Option(min=1, max=50, help="number of UAVs")] = 50,
    rounds: Annotated[int, typer.Option(min=1, help="rounds of every UAV's frame by every way")] = 5,
    advance_s: Annotated[float, typer.Option(min=0.0, help="fly every UAV this long straight to its goal first [s]")] = 0.0,
) -> None:
    """CPU per camera frame of each way to draw it: render with and without culling, renderer options, ray casts."""
    from tools.bench_frames import run

    run(json_path=json_, scenario=scenario, n=n, rounds=rounds, advance_s=advance_s)


@bench_app.command("agent")
@user_errors
def bench_agent(
    json_: JsonOpt = None,
    planner: PlannerOpt = DEFAULT_PLANNER,
    frames: Annotated[int, typer.Option(help="frames to time")] = 300,
    safety: SafetyOpt = DEFAULT_SAFETY,
    neighbours: Annotated[int, typer.Option(min=0, max=49, help="heard neighbours flying around the UAV")] = 0,
) -> None:
    """Per-step cost of one agent: decode, perception, planning, safety filter."""
    from agents.plugins import check_filter
    from tools.bench_agent import run

    with json_file(json_) as out:
        run(json_path=out, planner=planner, frames=frames, safety=check_filter(safety), neighbours=neighbours)


@bench_app.command("codec")
@user_errors
def bench_codec(
    json_: JsonOpt = None,
    against: Annotated[Path | None, typer.Option(
        help="another codec module's file (git show REV:swarm/core/codec.py > FILE), timed as A interleaved with this tree's")] = None,
    rounds: Annotated[int, typer.Option(min=1, help="rounds (A, B interleaved with --against)")] = 7,
    batch_ms: Annotated[float, typer.Option(min=0.1, help="CPU time per figure [ms]")] = 50.0,
) -> None:
    """The codec's CPU time per message an agent handles each tick: encode, decode with every check."""
    from tools.bench_codec import run

    with json_file(json_) as out:
        run(against=against, rounds=rounds, batch_ms=batch_ms, json_path=out)


@bench_app.command("step")
@user_errors
def bench_step(
    json_: JsonOpt = None,
    vehicle: Annotated[str | None, typer.Option(help="comma-separated vehicle presets or files (default every preset)")] = None,
    periods: Annotated[int, typer.Option(min=10, help="control periods timed for the cost")] = 200,
) -> None:
    """Each vehicle's velocity step, hover, wind hold and the cost of its dynamics."""
    from swarm.core.airframe import load_vehicle
    from tools.bench_step import run
    from tools.common import parse_list

    vehicles = None if vehicle is None else parse_list(vehicle, "--vehicle")
    for v in vehicles or []:
        load_vehicle(v)  # a bad name or file: one line, before anything runs
    with json_file(json_) as out:
        run(vehicles=vehicles, periods=periods, json_path=out)


@bench_app.command("faults")
@user_errors
def bench_faults(
    json_: JsonOpt = None,
    trials: Annotated[int, typer.Option(help="repetitions of each fault")] = 3,
    safety: SafetyOpt = DEFAULT_SAFETY,
) -> None:
    """Detection and recovery time of each fault."""
    from agents.plugins import check_filter
    from tools.bench_faults import run

    with json_file(json_) as out:
        run(json_path=out, trials=trials, safety=check_filter(safety))


@bench_app.command("paper")
@user_errors
def bench_paper(
    json_: JsonOpt = None,
    plots: Annotated[Path | None, typer.Option(help="folder for the Fig. 8 / Fig. 9 PNG files")] = None,
    distributed: Annotated[bool, typer.Option(help="run through the real multi-process system")] = False,
    safety: Annotated[str, typer.Option(help="safety filter: off (default: Table 2 is the literal method) or cbf; both with the paper's m_safe_m 1.5 m")] = "off",
) -> None:
    """T-APF, I-APF and O-APF for n = 1, 3, 5 beside Table 2."""
    from agents.plugins import check_filter
    from tools.bench_paper import run

    with json_file(json_) as out:
        run(json_path=out, plots_dir=plots, distributed=distributed, safety=check_filter(safety))


@bench_app.command("mc")
@user_errors
def bench_mc(
    scenarios: Annotated[str, typer.Option("--scenario", help="one or more, comma-separated (swarm up's --scenario takes one): random-K and random-boxes-K (K = 4, 6, 10), crossing-G (G = 2, 3, 4), circle-N (N = 2 to 50; --n overrides N), paper, open, .toml paths")] = "random-4,random-6,random-10",
    seeds: Annotated[str, typer.Option("--seed", help="layout seeds A:B, the half-open range A..B-1, or one seed A")] = "0:100",
    n: Annotated[str, typer.Option("--n", help="comma-separated swarm sizes")] = "1,3,5",
    planners: Annotated[str, typer.Option("--planner", help=f"one or more, comma-separated, each: {PLANNER_HELP}")] = "tapf,iapf,oapf,orca",
    safety: Annotated[str, typer.Option(help="comma-separated safety filter modes: off, cbf (with cbf m_safe_m defaults to 0.3 m)")] = DEFAULT_SAFETY.value,
    workers: Annotated[int | None, typer.Option(help="local worker processes (default: the number of cores)")] = None,
    json_: JsonOpt = None,
    plots: Annotated[Path | None, typer.Option(help="folder for the success / collision and separation PNGs")] = None,
    dask: Annotated[str | None, typer.Option(help="send the runs to this Dask scheduler, e.g. tcp://HOST:8786")] = None,
    set_: SetOpt = None,
    dynamics: Annotated[str, typer.Option(help="comma-separated: kinematic, quadrotor")] = BENCH_DYNAMICS.value,
    wind: Annotated[str, typer.Option(help="comma-separated winds: calm, light, moderate, severe (quadrotor only)")] = "calm",
    noise: Annotated[str, typer.Option(help="comma-separated: off, on")] = "off",
    vehicle: VehicleOpt = "x500",
) -> None:
    """Monte Carlo: dynamics x wind x noise x planners x safety x n x scenarios x seeds through the in-process evaluator."""
    from agents.plugins import params_type
    from tools.bench_mc import run
    from tools.common import parse_list, parse_ns, parse_seeds

    names = parse_list(planners, "--planner")
    psets, wsets = split_sets(set_ or [], tuple(params_type(p) for p in names))
    with json_file(json_) as out:
        run(planners=names, safety=parse_list(safety, "--safety"), ns=parse_ns(n),
            scenario_refs=parse_list(scenarios, "--scenario"), seeds=parse_seeds(seeds), workers=workers,
            json_path=out, plots_dir=plots, dask_address=dask, planner_sets=psets, world_sets=wsets,
            dynamics=parse_list(dynamics, "--dynamics"), winds=parse_list(wind, "--wind"),
            noises=parse_list(noise, "--noise"), vehicle=vehicle)


@bench_app.command("mc-report")
@user_errors
def bench_mc_report(
    files: Annotated[list[Path], typer.Argument(help="JSON files written by swarm bench mc --json")],
    json_: JsonOpt = None,
    plots: Annotated[Path | None, typer.Option(help="folder for the success / collision and separation PNGs")] = None,
    markdown: Annotated[Path | None, typer.Option(help="write the tables as Markdown to this file")] = None,
) -> None:
    """The tables, the safety targets and the plots of several bench mc runs merged (a grid run in parts)."""
    from tools.bench_mc import report

    with json_file(json_) as out:
        report(list(files), json_path=out, plots_dir=plots, markdown_path=markdown)

