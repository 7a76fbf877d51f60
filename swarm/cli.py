"""The `swarm` command line. User errors become one line on stderr and exit code 1."""

from __future__ import annotations

import functools
import logging
import os
import signal
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from swarm.core.bus import DEFAULT_ENDPOINT
from swarm.core.config import WorldParams, apply_overrides
from swarm.core.errors import ConfigError, ExitCode, SwarmError

app = typer.Typer(add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None,
                  help="A Zenoh-distributed, multi-process UAV swarm runtime.")
err = Console(stderr=True)


def _help_without_command(ctx: typer.Context) -> None:
    """`swarm` or `swarm bench` alone: the help, exit 0."""
    if ctx.invoked_subcommand is None:
        typer.echo(ctx.get_help())
        raise typer.Exit(0)


app.callback(invoke_without_command=True)(_help_without_command)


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
        from swarm.core.lifecycle import exit_when_orphaned

        exit_when_orphaned()


MAX_RENDER_WORKERS = 8


def _workers(value: str | int) -> int:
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


def _tls_files(listen: tuple[str, ...], cert: Path | None, key: Path | None):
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


SetOpt = Annotated[list[str] | None, typer.Option("--set", help="name=value parameter override (repeatable)")]
RunOpt = Annotated[str, typer.Option("--run", help="run id (the second chunk of every key)")]
ConnectOpt = Annotated[list[str] | None, typer.Option("--connect", help=f"router endpoint (default {DEFAULT_ENDPOINT})")]
DynamicsOpt = Annotated[str, typer.Option(help="how the UAVs fly: kinematic (ideal points) or quadrotor (rigid bodies under a flight controller)")]
VehicleOpt = Annotated[str, typer.Option(help="vehicle preset (x500, cf2x) or a vehicle .toml: body, rotors, controller and the planner's v_max, a_max, r_uav")]
WindOpt = Annotated[str, typer.Option(help="calm, light, moderate, severe, or a SPEC such as speed=6,dir=90,turbulence=moderate,gusts=on (quadrotor only)")]
NoiseOpt = Annotated[str, typer.Option(help="sensing noise: off, on (GNSS/VIO-grade state estimate, noisy depth) or a SPEC such as pos=0.05,bias=0.1")]


def flight_of(dynamics: str, vehicle: str, wind: str, noise: str, seed: int, sc) -> tuple:
    """(Flight, the world's flight arguments) of the flight options; ConfigError for bad ones."""
    from swarm.core.flight import flight

    fl = flight(dynamics, vehicle, wind, noise, seed, sc.altitude_m)
    return fl, ("--dynamics", dynamics, "--vehicle", vehicle, "--wind", wind, "--noise", noise)


def flown_params(fl, sc, wsets: tuple[str, ...]) -> WorldParams:
    """The world parameters of a flight: the vehicle's limits and margins, then --set."""
    from swarm.core import flight

    return flight.apply(fl, WorldParams(), sc.altitude_m, wsets)


SafetyOpt = Annotated[str, typer.Option(help="safety filter after the planner: off or cbf; with cbf the sub-goal margin m_safe_m defaults to 0.3 m, not 1.5 (docs/safety.md)")]


EXIT_CODES = ("Exit codes: 0 every UAV arrived without a collision; 1 a user error (nothing ran); "
              "2 the run ended without success (lost, collided, not arrived, timed out, failed); "
              "130 interrupted (Ctrl-C, SIGTERM). summary.json repeats it as outcome and exit_code.")


def _stop_on_sigterm() -> None:
    """SIGTERM stops `swarm up` like Ctrl-C: every child stopped, the summary written."""
    def handler(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


@app.command(epilog=EXIT_CODES)
@user_errors
def up(
    n: Annotated[int, typer.Option(help="number of UAVs, 1 to 50")] = 5,
    scenario: Annotated[str, typer.Option(help="built-in name (paper, open), a seeded family (random-K, random-boxes-K, crossing-G, circle-N; see README), or a .toml path")] = "paper",
    planner: Annotated[str, typer.Option(help="straight, tapf, iapf, oapf or orca")] = "oapf",
    clock: Annotated[str, typer.Option(help="lockstep or realtime")] = "lockstep",
    seed: Annotated[int, typer.Option(help="layout seed of a seeded family (random-K, random-boxes-K, crossing-G, circle-N); also picks chaos targets")] = 0,
    run_dir: Annotated[Path | None, typer.Option(help="run record folder (default runs/<run-id>)")] = None,
    run_id: Annotated[str | None, typer.Option("--run", help="run id (default: generated)")] = None,
    until_done: Annotated[bool, typer.Option(
        help="end when every live UAV has arrived; --no-until-done flies on to the time limit, "
        "time_limit_factor (3) x the nominal flight time")] = True,
    overwrite: Annotated[bool, typer.Option(help="replace a run record already in the run folder")] = False,
    timeout: Annotated[float, typer.Option(help="wall-clock limit of the whole run [s]")] = 600.0,
    listen: Annotated[list[str] | None, typer.Option(help=f"router endpoint (default {DEFAULT_ENDPOINT})")] = None,
    set_: SetOpt = None,
    restart: Annotated[str, typer.Option(help="restart policy: never, on-failure, always")] = "never",
    max_restarts: Annotated[int, typer.Option(help="restarts allowed per process")] = 3,
    chaos: Annotated[str | None, typer.Option(
        help="scheduled faults, e.g. 'kill uav-2:at=4s' or 'kill uav-*:every=5s,count=2' (simulated time)")] = None,
    render_workers: Annotated[str, typer.Option(help="the world's camera-drawing processes: auto (one per core), 0 (its main thread) to 8")] = "auto",
    observe: Annotated[bool, typer.Option(help="start an observer with a local Rerun viewer")] = False,
    observe_serve: Annotated[bool, typer.Option(
        help="start an observer serving Rerun's gRPC endpoint on 127.0.0.1:9876")] = False,
    record: Annotated[Path | None, typer.Option(help="start an observer that saves the run to this .rrd")] = None,
    auth: Annotated[bool | None, typer.Option(
        "--auth/--no-auth", help="Zenoh user/password and access control, per-run credentials in "
        "<run dir>/auth (default: on, on loopback too; --no-auth warns)")] = None,
    auth_dir: Annotated[Path | None, typer.Option(
        help="credentials folder, reused if present (default <run dir>/auth)")] = None,
    tls_cert: Annotated[Path | None, typer.Option(help="PEM certificate of tls/ listen endpoints")] = None,
    tls_key: Annotated[Path | None, typer.Option(help="PEM private key of tls/ listen endpoints")] = None,
    agents: Annotated[str | None, typer.Option(
        help="UAV ids whose agents run here, e.g. 0-2,7 (default all); other hosts run the rest with swarm join")] = None,
    join_timeout: Annotated[float, typer.Option(help="how long the world waits for every agent to join [s]")] = 60.0,
    safety: SafetyOpt = "cbf",
    dynamics: DynamicsOpt = "kinematic",
    vehicle: VehicleOpt = "x500",
    wind: WindOpt = "calm",
    noise: NoiseOpt = "off",
) -> None:
    """Fly a swarm: a world server and one agent process per UAV.

    Prints progress and a summary table, and writes the run folder (ticks.jsonl, summary.json,
    logs)."""
    from agents.core import check_safety
    from agents.planners import PLANNERS
    from swarm.core import scenario as scenarios
    from swarm.runtime import chaos as chaos_rules
    from swarm.runtime.launch import UpOptions, new_run_id, run_swarm
    from swarm.runtime.supervisor import Restart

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
    sc = scenarios.load(scenario, n, seed)
    psets, wsets = split_sets(set_ or [])
    fl, flight_args = flight_of(dynamics, vehicle, wind, noise, seed, sc)
    endpoints = tuple(listen or [DEFAULT_ENDPOINT])
    if endpoints[0].startswith("tls/"):
        raise ConfigError(f"--listen {endpoints[0]}: the processes on this machine dial the first "
                          "endpoint; pass --listen tcp/127.0.0.1:PORT first, then the tls/ one")
    opts = UpOptions(
        scenario_ref=scenario, scenario=sc, n=n, planner=planner, clock=clock, seed=seed,
        run_id=run_id or new_run_id(sc.name), run_dir=run_dir, until_done=until_done, overwrite=overwrite,
        timeout_s=timeout, listen=tuple(listen or [DEFAULT_ENDPOINT]), planner_sets=psets,
        world_sets=wsets, world_params=flown_params(fl, sc, wsets), flight=fl, flight_args=flight_args,
        restart=restarts[restart], max_restarts=max_restarts,
        chaos=tuple(chaos_rules.parse(chaos or "")), render_workers=_workers(render_workers),
        observe=observe, observe_serve=observe_serve, record=record, auth=auth, auth_dir=auth_dir,
        tls=_tls_files(endpoints, tls_cert, tls_key), safety=check_safety(safety),
        local_agents=_local_agents(agents, n), join_timeout_s=join_timeout,
    )
    from swarm.core import keys

    keys.check_run_id(opts.run_id)
    _stop_on_sigterm()
    raise typer.Exit(run_swarm(opts, Console())["exit_code"])


def _local_agents(agents: str | None, n: int) -> tuple[int, ...] | None:
    if agents is None:
        return None
    from swarm.runtime.join import parse_ids

    ids = parse_ids(agents)
    if ids[-1] >= n:
        raise ConfigError(f"--agents {agents}: UAV {ids[-1]} does not exist with --n {n}; use ids 0 to {n - 1}")
    return ids


@app.command()
@user_errors
def join(
    run: RunOpt,
    agents: Annotated[str, typer.Option(help="UAV ids whose agents run on this host, e.g. 3-5 or 3,4,9")],
    connect: Annotated[list[str], typer.Option(help="the world host's router, e.g. tcp/HOST:7447")],
    auth_file: Annotated[Path | None, typer.Option(help="the agent.cred that `swarm up` wrote there")] = None,
    planner: Annotated[str, typer.Option(help="straight, tapf, iapf or oapf (as on the world's host)")] = "oapf",
    set_: SetOpt = None,
    listen: Annotated[str | None, typer.Option(
        help="this host's router endpoint for its agents (default: a free loopback port)")] = None,
    tls_ca: Annotated[Path | None, typer.Option(help="CA certificate (PEM) of a tls/ router")] = None,
    run_dir: Annotated[Path | None, typer.Option(help="logs folder (default runs/<run>/join-<host>)")] = None,
    join_timeout: Annotated[float, typer.Option(help="how long to try to reach the router and the world [s]")] = 60.0,
) -> None:
    """Run some agents of a swarm whose world runs on another host (one router per host)."""
    from agents.planners import PLANNERS
    from swarm.runtime.join import JoinOptions, parse_ids
    from swarm.runtime.join import join as run_join

    _logging("WARNING")
    if planner not in PLANNERS:
        raise ConfigError(f"unknown planner {planner!r}; choose one of {', '.join(sorted(PLANNERS))}")
    if tls_ca is not None and not tls_ca.is_file():
        raise ConfigError(f"--tls-ca {str(tls_ca)!r} is not a readable file")
    psets, _ = split_sets(set_ or [])
    opts = JoinOptions(run=run, connect=tuple(connect), agents=parse_ids(agents), planner=planner,
                       planner_sets=psets, auth_file=auth_file, tls_ca=tls_ca, listen=listen or "",
                       run_dir=run_dir, join_timeout_s=join_timeout)
    raise typer.Exit(run_join(opts, Console()))


@app.command()
@user_errors
def world(
    run: RunOpt,
    scenario: Annotated[str, typer.Option(help="built-in name (paper, open), a seeded family (random-K, random-boxes-K, crossing-G, circle-N; see README), or a .toml path")] = "paper",
    n: Annotated[int | None, typer.Option(help="number of UAVs (default: the scenario's)")] = None,
    seed: Annotated[int, typer.Option(help="layout seed of a seeded family (random-K, random-boxes-K, crossing-G, circle-N)")] = 0,
    clock: Annotated[str, typer.Option(help="lockstep or realtime")] = "lockstep",
    run_dir: Annotated[Path | None, typer.Option(help="run record folder (default runs/<run-id>)")] = None,
    connect: ConnectOpt = None,
    until_done: Annotated[bool, typer.Option(help="end when every live UAV has arrived")] = True,
    set_: SetOpt = None,
    barrier_timeout: Annotated[float, typer.Option(help="lockstep wait for missing commands [s]")] = 2.0,
    start_timeout: Annotated[float, typer.Option(help="wait for all agents before tick 0 [s]")] = 60.0,
    resume: Annotated[bool, typer.Option(help="continue from the run folder's checkpoint")] = False,
    restart_wait: Annotated[float, typer.Option(
        help="lockstep: wait this long for a UAV whose agent died to be restarted before it is lost [s]")] = 0.0,
    render_workers: Annotated[str, typer.Option(help="processes drawing the cameras: auto (one per core), 0 (in the main thread) to 8")] = "auto",
    exit_with_parent: Annotated[bool, typer.Option(help="stop when the parent process dies")] = False,
    dynamics: DynamicsOpt = "kinematic",
    vehicle: VehicleOpt = "x500",
    wind: WindOpt = "calm",
    noise: NoiseOpt = "off",
) -> None:
    """The world server alone (python -m swarm world).

    PyBullet world, cameras, clock and run record; writes summary.json at the end."""
    from swarm.core import scenario as scenarios
    from swarm.core.record import SUMMARY_FILE, TICKS_FILE, prepare_run_dir
    from world.barrier import BarrierTimes
    from world.server import ClockMode, WorldOptions, serve

    _logging()
    workers = _workers(render_workers)
    _watch_parent(exit_with_parent)
    modes = {m.value: m for m in ClockMode}
    if clock not in modes:
        raise ConfigError(f"--clock {clock!r}; choose lockstep or realtime")
    sc = scenarios.load(scenario, n, seed)
    fl, _ = flight_of(dynamics, vehicle, wind, noise, seed, sc)
    folder = run_dir or Path("runs") / run
    if not resume:  # a world started by `swarm up` finds only the supervisor's meta.json and logs
        prepare_run_dir(folder, flag="--run-dir" if run_dir else "--run",
                        record_files=(TICKS_FILE, SUMMARY_FILE), only_runs=False)
    opts = WorldOptions(
        run=run, scenario=sc, run_dir=folder,
        connect=tuple(connect or [DEFAULT_ENDPOINT]), clock=modes[clock], until_done=until_done,
        params=flown_params(fl, sc, tuple(set_ or [])), flight=fl,
        barrier=BarrierTimes(barrier_timeout_s=barrier_timeout, restart_wait_s=restart_wait),
        start_timeout_s=start_timeout, resume=resume, render_workers=workers,
    )
    raise typer.Exit(serve(opts))


@app.command()
@user_errors
def router(
    run: RunOpt,
    listen: Annotated[list[str] | None, typer.Option(help="endpoint to listen on (repeatable)")] = None,
    auth_dir: Annotated[Path | None, typer.Option(
        help="credentials folder with users.txt: authentication and access control on")] = None,
    tls_cert: Annotated[Path | None, typer.Option(help="PEM certificate of tls/ listen endpoints")] = None,
    tls_key: Annotated[Path | None, typer.Option(help="PEM private key of tls/ listen endpoints")] = None,
    exit_with_parent: Annotated[bool, typer.Option(help="stop when the parent process dies")] = False,
) -> None:
    """The swarm's Zenoh router alone (python -m swarm router); `swarm up` starts one."""
    from swarm.runtime.router import RouterOptions, serve

    _logging()
    _watch_parent(exit_with_parent)
    endpoints = tuple(listen or [DEFAULT_ENDPOINT])
    raise typer.Exit(serve(RouterOptions(run, endpoints, auth_dir, _tls_files(endpoints, tls_cert, tls_key))))


@app.command()
@user_errors
def agent(
    run: RunOpt,
    id_: Annotated[int, typer.Option("--id", help="UAV id (0-based slot in the scenario)")],
    planner: Annotated[str, typer.Option(help="straight, tapf, iapf, oapf or orca")] = "oapf",
    connect: ConnectOpt = None,
    set_: SetOpt = None,
    exit_with_parent: Annotated[bool, typer.Option(help="stop when the parent process dies")] = False,
    safety: SafetyOpt = "cbf",
    checkpoint: Annotated[Path | None, typer.Option(
        help="lockstep: save this agent's state here every tick (swarm up --restart does)")] = None,
    resume: Annotated[bool, typer.Option(help="continue from --checkpoint if it is there")] = False,
) -> None:
    """One UAV agent alone (python -m swarm agent).

    Perception, neighbours, planner and safety filter; exits when its run ends. It flies with
    the vehicle parameters the world serves (dt_s, v_max_mps, a_max_mps2, r_uav_m, eps_goal_m):
    a --set of one of them must agree with the world's."""
    from agents.core import check_safety
    from agents.params import planner_params
    from agents.uav import AgentOptions, serve
    from swarm.core.vehicle import VEHICLE_FIELDS

    _logging()
    _watch_parent(exit_with_parent)
    pinned = tuple(dict.fromkeys(n for n in (s.partition("=")[0].strip() for s in set_ or []) if n in VEHICLE_FIELDS))
    opts = AgentOptions(run=run, uav_id=id_, planner=planner, connect=tuple(connect or [DEFAULT_ENDPOINT]),
                        params=planner_params(check_safety(safety), set_ or []), safety=safety,
                        vehicle_sets=pinned, checkpoint=checkpoint, resume=resume)
    raise typer.Exit(serve(opts))


@app.command()
@user_errors
def ps(
    run: Annotated[str | None, typer.Option(help="run id (default: the newest running swarm)")] = None,
    json_: Annotated[bool, typer.Option("--json", help="print JSON instead of a table")] = False,
) -> None:
    """List a running swarm's processes: name, pid, state, restarts."""
    import json

    from rich.table import Table

    from swarm.runtime import runs

    run_dir = runs.find_run_dir(run)
    table = runs.read_processes(run_dir)
    rows = []
    for p in table["processes"]:
        state = p["state"]
        if state == "running":
            state = runs.proc_state(p["pid"])
        rows.append({**p, "state": state})
    if json_:
        print(json.dumps({"run_id": table["run_id"], "run_dir": str(run_dir), "processes": rows}))
        return
    t = Table(title=f"run {table['run_id']} ({run_dir})")
    for col in ("name", "pid", "state", "restarts", "exit code"):
        t.add_column(col)
    for p in rows:
        t.add_row(p["name"], str(p["pid"]), p["state"], str(p["restarts"]),
                  "-" if p["exit_code"] is None else str(p["exit_code"]))
    Console().print(t)


@app.command()
@user_errors
def kill(
    name: Annotated[str, typer.Argument(help="process name from `swarm ps` (world, uav-3, observer)")],
    signal_: Annotated[str, typer.Option("--signal", help="KILL, TERM, INT, STOP or CONT")] = "KILL",
    run: Annotated[str | None, typer.Option(help="run id (default: the newest running swarm)")] = None,
) -> None:
    """Signal one process of a running swarm (fault injection)."""
    import os
    import signal as signals

    from swarm.runtime import runs

    allowed = {"KILL", "TERM", "INT", "STOP", "CONT"}
    sig_name = signal_.upper().removeprefix("SIG")
    if sig_name not in allowed:
        raise ConfigError(f"--signal {signal_!r}; choose one of {', '.join(sorted(allowed))}")
    table = runs.read_processes(runs.find_run_dir(run))
    procs = {p["name"]: p for p in table["processes"] if p["name"] != "supervisor"}
    if name not in procs:
        raise ConfigError(f"no process {name!r} in run {table['run_id']}; choose one of {', '.join(procs)}")
    pid = procs[name]["pid"]
    try:
        os.killpg(pid, getattr(signals, f"SIG{sig_name}"))
    except ProcessLookupError:
        raise ConfigError(f"{name} (pid {pid}) is not running any more; see `swarm ps`") from None
    Console().print(f"sent SIG{sig_name} to {name} (pid {pid})")


@app.command()
@user_errors
def observe(
    connect: ConnectOpt = None,
    run: Annotated[str | None, typer.Option("--run", help="run id (default: the only run with a live world)")] = None,
    save: Annotated[Path | None, typer.Option(help="write the recording to this .rrd file")] = None,
    serve: Annotated[bool, typer.Option(
        help="serve Rerun's gRPC endpoint; a viewer connects with rerun rerun+http://HOST:PORT/proxy")] = False,
    bind: Annotated[str, typer.Option(help="address --serve listens on (0.0.0.0: every interface)")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="port of the served endpoint (--serve, --spawn)")] = 9876,
    spawn: Annotated[bool, typer.Option(help="open a local Rerun viewer (a client of the served endpoint)")] = False,
    memory_limit: Annotated[str, typer.Option(
        help="memory for the served recording (late viewers) and the spawned viewer, e.g. 512MiB or 25%")] = "512MiB",
    image_hz: Annotated[float, typer.Option(help="camera frames per UAV per simulated second (0: no images)")] = 5.0,
    trail_hz: Annotated[float, typer.Option(help="trail samples per simulated second")] = 1.0,
    auth_file: Annotated[Path | None, typer.Option(
        help="Zenoh credentials (user:password), e.g. the observer.cred `swarm up` wrote")] = None,
    tls_ca: Annotated[Path | None, typer.Option(help="CA certificate (PEM) that signed a tls/ router's")] = None,
    until_done: Annotated[bool, typer.Option(help="exit when the run is over")] = False,
    wait: Annotated[float, typer.Option(help="how long to wait for the router and a live run [s]")] = 30.0,
    ident: Annotated[str, typer.Option(hidden=True, help="liveliness id (default: the pid)")] = "",
    exit_with_parent: Annotated[bool, typer.Option(help="stop when the parent process dies")] = False,
) -> None:
    """Stream a run to Rerun, read-only.

    A local viewer, an .rrd file and/or a served gRPC endpoint."""
    from swarm.analysis.observer import ObserveOptions
    from swarm.analysis.observer import observe as run_observer
    from swarm.core.security import client_tls_json5, read_credentials

    _logging("WARNING")
    _watch_parent(exit_with_parent)
    cred = read_credentials(auth_file) if auth_file is not None else None
    if tls_ca is not None and not tls_ca.is_file():
        raise ConfigError(f"--tls-ca {str(tls_ca)!r} is not a readable file")
    opts = ObserveOptions(
        run=run, connect=tuple(connect or [DEFAULT_ENDPOINT]), save=save, serve=serve, serve_bind=bind,
        serve_port=port, spawn=spawn, memory_limit=memory_limit,
        image_hz=image_hz, trail_hz=trail_hz, until_done=until_done, wait_s=wait,
        user=cred.user if cred else None, password=cred.password if cred else None,
        extra_json5=client_tls_json5(tls_ca) if tls_ca else (), ident=ident,
    )
    raise typer.Exit(run_observer(opts))


bench_app = typer.Typer(help="Benchmarks that print figures (median, p99, ratios).")
bench_app.callback(invoke_without_command=True)(_help_without_command)
app.add_typer(bench_app, name="bench")

JsonOpt = Annotated[Path | None, typer.Option("--json", help="also write the figures to this JSON file")]


@bench_app.command("runtime")
@user_errors
def bench_runtime(
    json_: JsonOpt = None,
    n: Annotated[int, typer.Option(help="number of UAVs")] = 5,
    planner: Annotated[str, typer.Option(help="planner the run uses")] = "oapf",
    scenario: Annotated[str, typer.Option(help="scenario name or path")] = "paper",
    render_workers: Annotated[str, typer.Option(help="the world's camera-drawing processes (auto: one per core)")] = "auto",
    safety: SafetyOpt = "cbf",
    dynamics: Annotated[str, typer.Option(help="comma-separated, one run each: quadrotor,kinematic also prints the ratio of their real-time factors")] = "kinematic",
) -> None:
    """Tick split, round trip and real-time factor of a real run."""
    from agents.core import check_safety
    from swarm.core.flight import DYNAMICS
    from tools.bench_mc import parse_list
    from tools.bench_runtime import run

    kinds = tuple(parse_list(dynamics, "--dynamics"))
    for d in kinds:
        if d not in DYNAMICS:
            raise ConfigError(f"--dynamics {d!r}; choose from {', '.join(DYNAMICS)}")
    run(json_path=json_, n=n, planner=planner, scenario=scenario, render_workers=_workers(render_workers),
        safety=check_safety(safety), dynamics=kinds)


@bench_app.command("scale")
@user_errors
def bench_scale(
    json_: JsonOpt = None,
    n: Annotated[str, typer.Option(help="swarm sizes, comma-separated")] = "5,10,20,50",
    scenario: Annotated[str, typer.Option(help="scenario name or path")] = "open",
    planner: Annotated[str, typer.Option(help="planner the runs use")] = "oapf",
    render_workers: Annotated[str, typer.Option(help="the world's camera-drawing processes (auto: one per core)")] = "auto",
    plots: Annotated[Path | None, typer.Option(help="folder for scale.png: each figure against n")] = None,
    dynamics: DynamicsOpt = "kinematic",
) -> None:
    """Per swarm size: tick time, real-time factor, CPU per tick of each process, fan-in, RSS."""
    from swarm.core.flight import DYNAMICS
    from tools.bench_scale import parse_ns, run

    _workers(render_workers)
    if dynamics not in DYNAMICS:
        raise ConfigError(f"--dynamics {dynamics!r}; choose from {', '.join(DYNAMICS)}")
    run(json_path=json_, ns=parse_ns(n), scenario=scenario, planner=planner, render_workers=render_workers,
        plots_dir=plots, dynamics=dynamics)


@bench_app.command("agent")
@user_errors
def bench_agent(
    json_: JsonOpt = None,
    planner: Annotated[str, typer.Option(help="planner to time")] = "oapf",
    frames: Annotated[int, typer.Option(help="frames to time")] = 300,
    safety: SafetyOpt = "cbf",
    neighbours: Annotated[int, typer.Option(min=0, max=49, help="heard neighbours flying around the UAV")] = 0,
) -> None:
    """Per-step cost of one agent: decode, perception, planning, safety filter."""
    from agents.core import check_safety
    from tools.bench_agent import run

    run(json_path=json_, planner=planner, frames=frames, safety=check_safety(safety), neighbours=neighbours)


@bench_app.command("step")
@user_errors
def bench_step(
    json_: JsonOpt = None,
    vehicle: Annotated[list[str] | None, typer.Option(help="vehicle preset or file (repeatable; default every preset)")] = None,
    periods: Annotated[int, typer.Option(min=10, help="control periods timed for the cost")] = 200,
) -> None:
    """Each vehicle's velocity step, hover, wind hold and the cost of its dynamics."""
    from swarm.core.airframe import load_vehicle
    from tools.bench_step import run

    for v in vehicle or []:
        load_vehicle(v)  # a bad name or file: one line, before anything runs
    run(vehicles=vehicle, periods=periods, json_path=json_)


@bench_app.command("faults")
@user_errors
def bench_faults(
    json_: JsonOpt = None,
    trials: Annotated[int, typer.Option(help="repetitions of each fault")] = 3,
    safety: SafetyOpt = "cbf",
) -> None:
    """Detection and recovery time of each fault."""
    from agents.core import check_safety
    from tools.bench_faults import run

    run(json_path=json_, trials=trials, safety=check_safety(safety))


@bench_app.command("paper")
@user_errors
def bench_paper(
    json_: JsonOpt = None,
    plots: Annotated[Path | None, typer.Option(help="folder for the Fig. 8 / Fig. 9 PNG files")] = None,
    distributed: Annotated[bool, typer.Option(help="run through the real multi-process system")] = False,
    safety: Annotated[str, typer.Option(help="safety filter: off (default: Table 2 is the literal method) or cbf; both with the paper's m_safe_m 1.5 m")] = "off",
) -> None:
    """T-APF, I-APF and O-APF for n = 1, 3, 5 beside Table 2."""
    from agents.core import check_safety
    from tools.bench_paper import run

    run(json_path=json_, plots_dir=plots, distributed=distributed, safety=check_safety(safety))


@bench_app.command("mc")
@user_errors
def bench_mc(
    scenarios: Annotated[str, typer.Option(help="comma-separated: random-K and random-boxes-K (K = 4, 6, 10), crossing-G (G = 2, 3, 4), circle-N (N = 2 to 50; --n overrides N), paper, open, .toml paths")] = "random-4,random-6,random-10",
    seeds: Annotated[str, typer.Option(help="layout seeds A:B, the half-open range A..B-1")] = "0:100",
    n: Annotated[str, typer.Option("--n", help="comma-separated swarm sizes")] = "1,3,5",
    planners: Annotated[str, typer.Option(help="comma-separated planners")] = "tapf,iapf,oapf,orca",
    safety: Annotated[str, typer.Option(help="comma-separated safety filter modes: off, cbf (with cbf m_safe_m defaults to 0.3 m)")] = "cbf",
    workers: Annotated[int | None, typer.Option(help="local worker processes (default: the number of cores)")] = None,
    json_: JsonOpt = None,
    plots: Annotated[Path | None, typer.Option(help="folder for the success / collision and separation PNGs")] = None,
    dask: Annotated[str | None, typer.Option(help="send the runs to this Dask scheduler, e.g. tcp://HOST:8786")] = None,
    set_: SetOpt = None,
    dynamics: Annotated[str, typer.Option(help="comma-separated: kinematic, quadrotor")] = "kinematic",
    wind: Annotated[str, typer.Option(help="comma-separated winds: calm, light, moderate, severe (quadrotor only)")] = "calm",
    noise: Annotated[str, typer.Option(help="comma-separated: off, on")] = "off",
    vehicle: VehicleOpt = "x500",
) -> None:
    """Monte Carlo: dynamics x wind x noise x planners x safety x n x scenarios x seeds through the in-process evaluator."""
    from tools.bench_mc import parse_list, parse_ns, parse_seeds, run

    psets, wsets = split_sets(set_ or [])
    run(planners=parse_list(planners, "--planners"), safety=parse_list(safety, "--safety"), ns=parse_ns(n),
        scenario_refs=parse_list(scenarios, "--scenarios"), seeds=parse_seeds(seeds), workers=workers,
        json_path=json_, plots_dir=plots, dask_address=dask, planner_sets=psets, world_sets=wsets,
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
    """The tables, issue 9's targets and the plots of several bench mc runs merged (a grid run in parts)."""
    from tools.bench_mc import report

    report(list(files), json_path=json_, plots_dir=plots, markdown_path=markdown)


def main(argv: list[str] | None = None) -> None:
    """The console script: a usage error (unknown flag, bad value) is one line and exit 1, like
    every other user error (click's own exit 2 would read as "ran without success")."""
    try:
        code = app(args=argv, prog_name="swarm", standalone_mode=False)
    except typer.Abort:  # end of input at a prompt
        sys.exit(ExitCode.INTERRUPTED)
    except typer.TyperException as exc:  # typer's click errors: usage, bad parameter
        ctx = getattr(exc, "ctx", None)
        hint = f" (see `{ctx.command_path} --help`)" if ctx is not None else ""
        err.print(f"[bold red]error:[/] {exc.format_message()}{hint}", highlight=False, soft_wrap=True)
        sys.exit(ExitCode.USER_ERROR)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()
