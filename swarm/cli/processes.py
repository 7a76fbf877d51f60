"""The processes of a swarm, each also started alone (`python -m swarm world ...`): world, router, agent, observe."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from swarm.cli.app import app, user_errors, watch_parent
from swarm.cli.options import (
    ConnectOpt,
    OverridePlannerOpt,
    OverrideSafetyOpt,
    OverrideSetOpt,
    RunOpt,
    SetOpt,
    config_of,
    overrides_of,
    render_workers_of,
    tls_files,
)
from swarm.core.airframe import DEFAULT_VEHICLE
from swarm.core.bus import DEFAULT_ENDPOINT
from swarm.core.config import DEFAULT_SAFETY
from swarm.core.errors import ConfigError
from swarm.core.flight import DEFAULT_DYNAMICS, Dynamics
from swarm.core.lifecycle import setup_logging
from swarm.core.ports import RERUN_GRPC_PORT
from swarm.core.run_config import DEFAULT_PLANNER, ClockMode


@app.command()
@user_errors
def world(
    run: RunOpt,
    config: Annotated[Path | None, typer.Option(
        help="the run's configuration, a meta.json that swarm up wrote (then no scenario, planner, "
        "flight or --set option here)")] = None,
    scenario: Annotated[str | None, typer.Option(help="as swarm up's (default paper)")] = None,
    n: Annotated[int | None, typer.Option(help="number of UAVs (default: the scenario's)")] = None,
    seed: Annotated[int | None, typer.Option(help="as swarm up's (default 0)")] = None,
    clock: Annotated[ClockMode | None, typer.Option(help="lockstep (default) or realtime")] = None,
    planner: Annotated[str | None, typer.Option(help=f"the planner the agents fly (default {DEFAULT_PLANNER})")] = None,
    safety: Annotated[str | None, typer.Option(help=f"the agents' safety filter (default {DEFAULT_SAFETY.value})")] = None,
    set_: SetOpt = None,
    dynamics: Annotated[Dynamics | None, typer.Option(help=f"how the UAVs fly (default {DEFAULT_DYNAMICS})")] = None,
    vehicle: Annotated[str | None, typer.Option(help=f"vehicle preset or .toml (default {DEFAULT_VEHICLE})")] = None,
    wind: Annotated[str | None, typer.Option(help="as swarm up's (default calm)")] = None,
    noise: Annotated[str | None, typer.Option(help="as swarm up's (default off)")] = None,
    run_dir: Annotated[Path | None, typer.Option(help="run record folder (default runs/<run-id>)")] = None,
    connect: ConnectOpt = None,
    until_done: Annotated[bool, typer.Option(help="end when every live UAV has arrived")] = True,
    barrier_timeout: Annotated[float, typer.Option(help="lockstep wait for missing commands [s]")] = 2.0,
    join_timeout: Annotated[float, typer.Option(help="how long to wait for every agent to join before tick 0 [s]")] = 60.0,
    resume: Annotated[bool, typer.Option(help="continue from the run folder's checkpoint")] = False,
    restart_wait: Annotated[float, typer.Option(
        help="lockstep: wait this long for a UAV whose agent died to be restarted before it is lost [s]")] = 0.0,
    render_workers: Annotated[str, typer.Option(help="processes drawing the cameras: auto (one per core), 0 (in the main thread) to 8")] = "auto",
    exit_with_parent: Annotated[bool, typer.Option(hidden=True, help="stop when the parent process dies (the supervisor starts its children so)")] = False,
) -> None:
    """The world server alone (python -m swarm world).

    PyBullet world, cameras, clock and run record; serves the run's configuration to the agents;
    writes summary.json at the end."""
    from agents.plugins import params_type
    from swarm.core import run_config
    from swarm.core.record import SUMMARY_FILE, TICKS_FILE, prepare_run_dir
    from world.barrier import BarrierTimes
    from world.server import WorldOptions, serve

    setup_logging()
    workers = render_workers_of(render_workers)
    watch_parent(exit_with_parent)
    given = {"--scenario": scenario, "--n": n, "--seed": seed, "--clock": clock, "--planner": planner,
             "--safety": safety, "--set": set_, "--dynamics": dynamics, "--vehicle": vehicle, "--wind": wind,
             "--noise": noise}
    if config is not None:
        clash = [flag for flag, value in given.items() if value is not None]
        if clash:
            raise ConfigError(f"--config {config} holds the run's configuration; drop {', '.join(clash)}")
        try:
            cfg = run_config.decode(config.read_bytes(), str(config), params_type)
        except OSError as exc:
            raise ConfigError(f"--config {str(config)!r} cannot be read ({exc.strerror})") from None
        sc = cfg.scenario()
        fl = cfg.flight(sc.altitude_m)
    else:
        cfg, sc, fl = config_of(scenario or "paper", n, seed or 0, clock or "lockstep", planner or DEFAULT_PLANNER,
                                safety or DEFAULT_SAFETY.value, set_, dynamics or DEFAULT_DYNAMICS,
                                vehicle or DEFAULT_VEHICLE, wind or "calm", noise or "off")
    folder = run_dir or Path("runs") / run
    if not resume:  # a world started by `swarm up` finds only the supervisor's meta.json and logs
        prepare_run_dir(folder, flag="--run-dir" if run_dir else "--run",
                        record_files=(TICKS_FILE, SUMMARY_FILE), only_runs=False)
    opts = WorldOptions(
        run=run, config=cfg, scenario=sc, flight=fl, run_dir=folder,
        connect=tuple(connect or [DEFAULT_ENDPOINT]), until_done=until_done,
        barrier=BarrierTimes(barrier_timeout_s=barrier_timeout, restart_wait_s=restart_wait),
        start_timeout_s=join_timeout, resume=resume, render_workers=workers,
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
    exit_with_parent: Annotated[bool, typer.Option(hidden=True, help="stop when the parent process dies (the supervisor starts its children so)")] = False,
) -> None:
    """The swarm's Zenoh router alone (python -m swarm router); `swarm up` starts one."""
    from swarm.runtime.router import RouterOptions, serve

    setup_logging()
    watch_parent(exit_with_parent)
    endpoints = tuple(listen or [DEFAULT_ENDPOINT])
    raise typer.Exit(serve(RouterOptions(run, endpoints, auth_dir, tls_files(endpoints, tls_cert, tls_key))))


@app.command()
@user_errors
def agent(
    run: RunOpt,
    id_: Annotated[int, typer.Option("--id", help="UAV id (0-based slot in the scenario)")],
    connect: ConnectOpt = None,
    exit_with_parent: Annotated[bool, typer.Option(hidden=True, help="stop when the parent process dies (the supervisor starts its children so)")] = False,
    checkpoint: Annotated[Path | None, typer.Option(
        help="lockstep: save this agent's state here every tick (swarm up --restart does)")] = None,
    resume: Annotated[bool, typer.Option(help="continue from --checkpoint if it is there")] = False,
    planner: OverridePlannerOpt = None,
    safety: OverrideSafetyOpt = None,
    set_: OverrideSetOpt = None,
) -> None:
    """One UAV agent alone (python -m swarm agent).

    Perception, neighbours, planner and safety filter; exits when its run ends. It flies with
    the run's configuration, which the world serves (planner, safety mode, every parameter): a
    --planner, --safety or --set here must agree with it."""
    from agents.uav import AgentOptions, serve

    setup_logging()
    watch_parent(exit_with_parent)
    opts = AgentOptions(run=run, uav_id=id_, connect=tuple(connect or [DEFAULT_ENDPOINT]),
                        overrides=overrides_of(planner, safety, set_), checkpoint=checkpoint, resume=resume)
    raise typer.Exit(serve(opts))


@app.command()
@user_errors
def observe(
    connect: ConnectOpt = None,
    run: Annotated[str | None, typer.Option("--run", help="run id (default: the only run with a live world)")] = None,
    record: Annotated[Path | None, typer.Option(help="write the recording to this .rrd file")] = None,
    serve: Annotated[bool, typer.Option(
        help="serve Rerun's gRPC endpoint; a viewer connects with rerun rerun+http://HOST:PORT/proxy")] = False,
    bind: Annotated[str, typer.Option(help="address --serve listens on (0.0.0.0: every interface)")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="port of the served endpoint (--serve, --spawn)")] = RERUN_GRPC_PORT,
    spawn: Annotated[bool, typer.Option(help="open a local Rerun viewer (a client of the served endpoint)")] = False,
    memory_limit: Annotated[str, typer.Option(
        help="memory for the served recording (late viewers) and the spawned viewer, e.g. 512MiB or 25%")] = "512MiB",
    image_hz: Annotated[float, typer.Option(help="camera frames per UAV per simulated second (0: no images)")] = 5.0,
    trail_hz: Annotated[float, typer.Option(help="trail samples per simulated second")] = 1.0,
    auth_file: Annotated[Path | None, typer.Option(
        help="Zenoh credentials (user:password), e.g. the observer.cred `swarm up` wrote (default: that file, for a run on this machine)")] = None,
    tls_ca: Annotated[Path | None, typer.Option(help="CA certificate (PEM) that signed a tls/ router's")] = None,
    exit_with_run: Annotated[bool, typer.Option(
        help="exit when the run is over: its final event, or its world gone (swarm up's observer does)")] = False,
    wait: Annotated[float, typer.Option(help="how long to wait for the router and a live run [s]")] = 30.0,
    ident: Annotated[str, typer.Option(hidden=True, help="liveliness id (default: the pid)")] = "",
    exit_with_parent: Annotated[bool, typer.Option(hidden=True, help="stop when the parent process dies (the supervisor starts its children so)")] = False,
) -> None:
    """Stream a run to Rerun, read-only.

    A local viewer, an .rrd file and/or a served gRPC endpoint."""
    from swarm.core.security import client_tls_json5, read_credentials
    from swarm.observer import ObserveOptions
    from swarm.observer import observe as run_observer

    setup_logging("WARNING")
    watch_parent(exit_with_parent)
    if auth_file is None:  # a run on this machine: its own observer login
        from swarm.core.security import OBSERVER_USER
        from swarm.runtime.runs import local_credentials

        auth_file = local_credentials(run, OBSERVER_USER)
    cred = read_credentials(auth_file) if auth_file is not None else None
    if tls_ca is not None and not tls_ca.is_file():
        raise ConfigError(f"--tls-ca {str(tls_ca)!r} is not a readable file")
    opts = ObserveOptions(
        run=run, connect=tuple(connect or [DEFAULT_ENDPOINT]), record=record, serve=serve, serve_bind=bind,
        serve_port=port, spawn=spawn, memory_limit=memory_limit,
        image_hz=image_hz, trail_hz=trail_hz, exit_with_run=exit_with_run, wait_s=wait,
        user=cred.user if cred else None, password=cred.password if cred else None,
        extra_json5=client_tls_json5(tls_ca) if tls_ca else (), ident=ident,
    )
    raise typer.Exit(run_observer(opts))

