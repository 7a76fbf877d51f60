"""The commands a user runs a swarm with: up, join, revoke, ps, kill, ls, logs, stop."""

from __future__ import annotations

import signal
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

from swarm.cli.app import app, user_errors
from swarm.cli.options import (
    STDOUT,
    ClockOpt,
    DynamicsOpt,
    NoiseOpt,
    OverridePlannerOpt,
    OverrideSafetyOpt,
    OverrideSetOpt,
    PlannerOpt,
    RunOpt,
    SafetyOpt,
    ScenarioOpt,
    SetOpt,
    VehicleOpt,
    WindOpt,
    check_json_path,
    config_of,
    json_option,
    overrides_of,
    render_workers_of,
    tls_files,
    write_json_to,
)
from swarm.core.airframe import DEFAULT_VEHICLE
from swarm.core.bus import DEFAULT_ENDPOINT
from swarm.core.config import DEFAULT_SAFETY
from swarm.core.errors import ConfigError
from swarm.core.flight import DEFAULT_DYNAMICS
from swarm.core.lifecycle import Restart, setup_logging
from swarm.core.ports import RERUN_GRPC_PORT
from swarm.core.run_config import DEFAULT_PLANNER, ClockMode

TableJsonOpt = Annotated[Path | None, json_option(
    "also write the table as JSON to PATH (-: to standard output, instead of the table)")]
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
    scenario: ScenarioOpt = "paper",
    planner: PlannerOpt = DEFAULT_PLANNER,
    clock: ClockOpt = ClockMode.LOCKSTEP,
    seed: Annotated[int, typer.Option(help="layout seed of a seeded family (random-K, random-boxes-K, crossing-G, circle-N); also draws the wind, the noise and the chaos targets")] = 0,
    run_dir: Annotated[Path | None, typer.Option(help="run record folder (default runs/<run-id>)")] = None,
    run_id: Annotated[str | None, typer.Option("--run", help="run id (default: generated)")] = None,
    until_done: Annotated[bool, typer.Option(
        help="end when every live UAV has arrived; --no-until-done flies on to the time limit, "
        "time_limit_factor (3) x the nominal flight time")] = True,
    overwrite: Annotated[bool, typer.Option(help="replace a run record already in the run folder")] = False,
    timeout: Annotated[float, typer.Option(help="wall-clock limit of the whole run [s]")] = 600.0,
    listen: Annotated[list[str] | None, typer.Option(help=f"router endpoint (default {DEFAULT_ENDPOINT})")] = None,
    set_: SetOpt = None,
    restart: Annotated[Restart, typer.Option(help="restart policy of the world and the agents")] = Restart.NEVER,
    max_restarts: Annotated[int, typer.Option(help="restarts allowed per process (the router: at least 3)")] = 3,
    chaos: Annotated[str | None, typer.Option(
        help="scheduled faults, e.g. 'kill uav-2:at=4s' or 'kill uav-*:every=5s,count=2' (simulated time)")] = None,
    render_workers: Annotated[str, typer.Option(help="the world's camera-drawing processes: auto (one per core), 0 (its main thread) to 8")] = "auto",
    record: Annotated[Path | None, typer.Option(
        help="start an observer that records the run to this .rrd (as swarm observe --record)")] = None,
    serve: Annotated[bool, typer.Option(
        help=f"start an observer serving Rerun's gRPC endpoint on 127.0.0.1:{RERUN_GRPC_PORT} (as swarm observe --serve)")] = False,
    spawn: Annotated[bool, typer.Option(
        help="start an observer with a local Rerun viewer (as swarm observe --spawn)")] = False,
    auth: Annotated[bool | None, typer.Option(
        "--auth/--no-auth", help="Zenoh user/password and access control, per-run credentials in "
        "<run dir>/auth (default: on, on loopback too; --no-auth warns)")] = None,
    auth_dir: Annotated[Path | None, typer.Option(
        help="credentials folder, reused if present (default <run dir>/auth)")] = None,
    tls_cert: Annotated[Path | None, typer.Option(help="PEM certificate of tls/ listen endpoints")] = None,
    tls_key: Annotated[Path | None, typer.Option(help="PEM private key of tls/ listen endpoints")] = None,
    agents: Annotated[str | None, typer.Option(
        help="UAV ids whose agents run here, e.g. 0-2,7 (default: all, or all not in --hosts); other hosts run the rest with swarm join")] = None,
    hosts: Annotated[str | None, typer.Option(
        help="join slots, one login each that may fly only its own UAVs, e.g. B=3-5,C=6-8 (default: one slot, 'remote', for every id not in --agents)")] = None,
    join_timeout: Annotated[float, typer.Option(help="how long the world waits for every agent to join [s]")] = 60.0,
    safety: SafetyOpt = DEFAULT_SAFETY,
    dynamics: DynamicsOpt = DEFAULT_DYNAMICS,
    vehicle: VehicleOpt = DEFAULT_VEHICLE,
    wind: WindOpt = "calm",
    noise: NoiseOpt = "off",
) -> None:
    """Fly a swarm: a world server and one agent process per UAV.

    Prints progress and a summary table, and writes the run folder (ticks.jsonl, summary.json,
    logs)."""
    from swarm.core import scenario as scenarios
    from swarm.runtime import chaos as chaos_rules
    from swarm.runtime.join import plan_slots
    from swarm.runtime.launch import UpOptions, new_run_id, run_swarm

    setup_logging("WARNING")
    if not 1 <= n <= scenarios.MAX_UAVS:
        raise ConfigError(f"--n {n} is out of range; choose 1 to {scenarios.MAX_UAVS}")
    cfg, sc, fl = config_of(scenario, n, seed, clock, planner, safety, set_, dynamics, vehicle, wind, noise)
    local, slots = plan_slots(agents, hosts, n)
    endpoints = tuple(listen or [DEFAULT_ENDPOINT])
    if endpoints[0].startswith("tls/"):
        raise ConfigError(f"--listen {endpoints[0]}: the processes on this machine dial the first "
                          "endpoint; pass --listen tcp/127.0.0.1:PORT first, then the tls/ one")
    opts = UpOptions(
        config=cfg, scenario=sc, flight=fl,
        run_id=run_id or new_run_id(sc.name), run_dir=run_dir, until_done=until_done, overwrite=overwrite,
        timeout_s=timeout, listen=endpoints, restart=restart, max_restarts=max_restarts,
        chaos=tuple(chaos_rules.parse(chaos or "")), render_workers=render_workers_of(render_workers),
        spawn=spawn, serve=serve, record=record, auth=auth, auth_dir=auth_dir,
        tls=tls_files(endpoints, tls_cert, tls_key),
        local_agents=local, slots=tuple(slots.items()), join_timeout_s=join_timeout,
    )
    from swarm.core import keys

    keys.check_run_id(opts.run_id)
    _stop_on_sigterm()
    raise typer.Exit(run_swarm(opts, Console())["exit_code"])


@app.command()
@user_errors
def join(
    run: RunOpt,
    connect: Annotated[list[str], typer.Option(help="the world host's router, e.g. tcp/HOST:7447")],
    agents: Annotated[str | None, typer.Option(
        help="UAV ids whose agents run on this host, e.g. 3-5 or 3,4,9 (default: every UAV of this host's join slot)")] = None,
    auth_file: Annotated[Path | None, typer.Option(help="this host's join-NAME.cred, which `swarm up` wrote in its run's auth folder")] = None,
    listen: Annotated[str | None, typer.Option(
        help="this host's router endpoint for its agents (default: a free loopback port)")] = None,
    tls_ca: Annotated[Path | None, typer.Option(help="CA certificate (PEM) of a tls/ router")] = None,
    run_dir: Annotated[Path | None, typer.Option(help="logs folder (default runs/<run>/join-<host>)")] = None,
    join_timeout: Annotated[float, typer.Option(help="how long to try to reach the router and the world [s]")] = 60.0,
    planner: OverridePlannerOpt = None,
    safety: OverrideSafetyOpt = None,
    set_: OverrideSetOpt = None,
) -> None:
    """Run some agents of a swarm whose world runs on another host (one router per host).

    They fly the run's configuration (planner, safety filter, parameters, vehicle), which the
    world serves: nothing of it is given here."""
    from swarm.runtime.join import JoinOptions, parse_ids
    from swarm.runtime.join import join as run_join

    setup_logging("WARNING")
    if tls_ca is not None and not tls_ca.is_file():
        raise ConfigError(f"--tls-ca {str(tls_ca)!r} is not a readable file")
    opts = JoinOptions(run=run, connect=tuple(connect), agents=parse_ids(agents) if agents is not None else None,
                       overrides=overrides_of(planner, safety, set_), auth_file=auth_file, tls_ca=tls_ca,
                       listen=listen or "", run_dir=run_dir, join_timeout_s=join_timeout)
    raise typer.Exit(run_join(opts, Console()))


@app.command()
@user_errors
def revoke(
    run: Annotated[str, typer.Argument(help="run id of a running swarm (see `swarm ps`)")],
    host: Annotated[str, typer.Argument(help="the join slot to revoke, as named in swarm up --hosts (default slot: remote)")],
    auth_dir: Annotated[Path | None, typer.Option(help="the run's credentials folder (default <run dir>/auth)")] = None,
) -> None:
    """Take a joined host's login away from a live run: its UAVs are lost, the others fly on."""
    import os
    import signal as signals

    from swarm.core import security
    from swarm.runtime import runs

    run_dir = runs.find_run_dir(run)
    folder = auth_dir or run_dir / "auth"
    if not (folder / security.DICTIONARY_FILE).is_file():
        raise ConfigError(f"run {run} has no credentials in {folder} (started with --no-auth, or give --auth-dir)")
    router = next((p for p in runs.read_processes(run_dir)["processes"] if p["name"] == "router"), None)
    if router is None or runs.proc_state(router["pid"]) in ("gone", "zombie"):
        raise ConfigError(f"run {run} has no running router; see `swarm ps --run {run}`")
    ids = security.revoke(folder, host)
    os.kill(router["pid"], signals.SIGHUP)  # it reloads the dictionary and access control
    Console().print(f"revoked host {host}: its login is gone and the router (pid {router['pid']}) reloads; "
                    f"UAVs {', '.join(map(str, ids))} are lost once their link is", highlight=False)


@app.command()
@user_errors
def ps(
    run: Annotated[str | None, typer.Option(help="run id (default: the newest running swarm)")] = None,
    json_: TableJsonOpt = None,
) -> None:
    """List a running swarm's processes: name, pid, state, restarts."""
    from rich.table import Table

    from swarm.runtime import runs

    check_json_path(json_)
    run_dir = runs.find_run_dir(run)
    table = runs.read_processes(run_dir)
    rows = []
    for p in table["processes"]:
        state = p["state"]
        if state == "running":
            state = runs.proc_state(p["pid"])
        rows.append({**p, "state": state})
    if json_ is not None:
        write_json_to(json_, {"run_id": table["run_id"], "run_dir": str(run_dir), "processes": rows})
        if json_ == STDOUT:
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



@app.command("ls")
@user_errors
def ls(
    runs_dir: Annotated[Path, typer.Option(help="the folder of run folders")] = Path("runs"),
    json_: TableJsonOpt = None,
) -> None:
    """List the runs under runs/, live or ended, with their outcome."""
    from rich.table import Table

    from swarm.runtime import runs

    check_json_path(json_)
    rows = runs.list_runs(runs_dir)
    if json_ is not None:
        write_json_to(json_, rows)
        if json_ == STDOUT:
            return
    t = Table(title=f"runs in {runs_dir}")
    for col in ("run", "scenario", "planner", "n", "clock", "state", "outcome", "ticks"):
        t.add_column(col)
    for r in rows:
        t.add_row(r["run_id"], str(r["scenario"]), str(r["planner"]), str(r["n"]), str(r["clock"]), r["state"],
                  str(r["outcome"] or "-"), "-" if r["ticks"] is None else str(r["ticks"]))
    Console().print(t)


@app.command()
@user_errors
def logs(
    run: Annotated[str, typer.Argument(help="run id (a folder under --runs-dir, or a running swarm)")],
    process: Annotated[str | None, typer.Argument(help="world, router, uav-3, observer, ... (default: list them)")] = None,
    follow: Annotated[bool, typer.Option("--follow", "-f", help="keep printing what the process writes")] = False,
    runs_dir: Annotated[Path, typer.Option(help="the folder of run folders")] = Path("runs"),
) -> None:
    """Print a process's log of a run (or list the run's logs)."""
    import time

    from swarm.runtime import runs

    folder = runs.run_folder(run, runs_dir) / "logs"
    names = sorted(p.stem for p in folder.glob("*.log"))
    if process is None:
        for name in names:
            print(f"{name}\t{(folder / f'{name}.log').stat().st_size} bytes")
        return
    if process not in names:
        raise ConfigError(f"run {run} has no log of {process!r}; choose one of {', '.join(names) or '(none)'}")
    with open(folder / f"{process}.log", encoding="utf-8", errors="replace") as f:
        sys.stdout.write(f.read())
        sys.stdout.flush()
        while follow:  # until Ctrl-C
            line = f.readline()
            if line:
                sys.stdout.write(line)
                sys.stdout.flush()
            else:
                time.sleep(0.2)


@app.command()
@user_errors
def stop(
    run: Annotated[str | None, typer.Argument(help="run id (default: the newest running swarm)")] = None,
    timeout: Annotated[float, typer.Option(help="how long to wait for it to stop [s]")] = 120.0,
) -> None:
    """Stop a running swarm as Ctrl-C would: every process stopped, the summary written (exit 130)."""
    import os
    import signal as signals
    import time

    from swarm.runtime import runs

    run_dir = runs.find_run_dir(run)
    pid = runs.read_processes(run_dir)["supervisor_pid"]
    try:
        os.kill(pid, signals.SIGINT)
    except ProcessLookupError:
        raise ConfigError(f"the run's supervisor (pid {pid}) is not running any more; see `swarm ls`") from None
    deadline = time.monotonic() + timeout
    while runs.proc_state(pid) not in ("gone", "zombie"):
        if time.monotonic() > deadline:
            raise ConfigError(f"run in {run_dir} did not stop within {timeout:.0f} s; `swarm kill` its processes")
        time.sleep(0.2)
    Console().print(f"stopped the run in {run_dir} (summary: {run_dir / 'summary.json'})", highlight=False)
