"""`swarm up`: build the process table, run the swarm under the supervisor, write the summary."""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from rich.console import Console
from rich.table import Table

from swarm.analysis import summary
from swarm.core import keys, run_config, security
from swarm.core.bus import DEFAULT_ENDPOINT, ONE_WORKER_ENV, sent_by
from swarm.core.clock import Clock, WallClock
from swarm.core.errors import RecordError
from swarm.core.flight import Flight
from swarm.core.lifecycle import Restart
from swarm.core.messages import Status, Tick
from swarm.core.ports import RERUN_GRPC_PORT
from swarm.core.record import META_FILE, SUMMARY_FILE, prepare_run_dir, write_json
from swarm.core.run_config import RunConfig
from swarm.core.scenario import Scenario
from swarm.runtime import runs
from swarm.runtime.chaos import ChaosRule, ChaosSchedule
from swarm.runtime.supervisor import ChildState, ProcSpec, Supervisor

log = logging.getLogger("swarm")

OBSERVER_GRACE_S = 60.0  # an observer stopped at the end still writes and compacts its .rrd
CHILD_EXIT_S = 10.0  # after the world's end, how long agents get to exit by themselves
# A live world sends a tick message at least every barrier timeout (2 s), waiting or not (a
# held one a status a second): one that sent neither for this long is frozen and is killed (its restart policy may resume it).
FROZEN_WORLD_S = 10.0
OWN_STALL_S = 1.0  # a watch loop that overslept this much was frozen itself: no verdict on the world
# A router process that has run this long, and that the supervisor's session has not reached
# for this long, is frozen and is killed (it is restarted on failure).
FROZEN_ROUTER_S = 5.0


@dataclass(frozen=True)
class UpOptions:
    config: RunConfig  # what every process flies with (swarm/core/run_config.py)
    scenario: Scenario  # the config's, as loaded (run_config.build)
    flight: Flight = field(default_factory=Flight)  # the config's dynamics, vehicle, wind, noise
    run_id: str = ""
    run_dir: Path | None = None
    until_done: bool = True  # False: fly to the time limit (time_limit_factor x nominal time)
    overwrite: bool = False  # replace a run record already in run_dir
    timeout_s: float = 600.0  # wall-clock limit of the whole run
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    restart: Restart = Restart.NEVER
    max_restarts: int = 3
    extra_specs: tuple[ProcSpec, ...] = ()
    chaos: tuple[ChaosRule, ...] = ()  # scheduled fault injection (swarm/runtime/chaos.py)
    render_workers: int = 1  # the world's camera-drawing processes (0: its main thread)
    # an observer started with the swarm (swarm/observer/): local viewer, served, recorded
    spawn: bool = False
    serve: bool = False
    record: Path | None = None
    # router authentication and access control (swarm/core/security.py); None: on (also on loopback:
    # any local process could otherwise publish commands)
    auth: bool | None = None
    auth_dir: Path | None = None  # credentials folder (default <run dir>/auth; reused if present)
    tls: security.TlsFiles | None = None  # certificate and key of tls/ listen endpoints
    local_agents: tuple[int, ...] | None = None  # UAVs whose agents run here (None: all); `swarm join` runs the rest
    slots: tuple[tuple[str, tuple[int, ...]], ...] = ()  # join slots (host name, UAV ids): one login each
    join_timeout_s: float = 60.0  # how long the world waits for every agent before tick 0

    @property
    def n(self) -> int:
        return self.config.n

    @property
    def planner(self) -> str:
        return self.config.planner

    @property
    def clock(self) -> str:
        return self.config.clock

    @property
    def seed(self) -> int:
        return self.config.seed

    @property
    def agent_ids(self) -> tuple[int, ...]:
        return tuple(range(self.n)) if self.local_agents is None else self.local_agents


    @property
    def auth_on(self) -> bool:
        return True if self.auth is None else self.auth


def new_run_id(scenario_name: str) -> str:
    return f"{scenario_name}-{datetime.now().strftime('%Y%m%d-%H%M%S')}-{os.getpid() % 10000:04d}"


def local_endpoint(listen: str) -> str:
    """The endpoint a child on this machine dials for a router listening on `listen`."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", ""):
        host = "127.0.0.1"
    elif host in ("[::]",):
        host = "[::1]"
    return f"{proto}/{host}:{port}"


def router_spec(o: UpOptions, files: security.AuthFiles | None) -> ProcSpec:
    """The router's row: restarted on failure whatever --restart says (nothing works without it)."""
    args = ["--run", o.run_id, "--exit-with-parent", *(a for ep in o.listen for a in ("--listen", ep))]
    args += ["--auth-dir", str(files.folder)] if files is not None else []
    if o.tls is not None:
        args += ["--tls-cert", str(o.tls.certificate), "--tls-key", str(o.tls.private_key)]
    return ProcSpec("router", "router", tuple(args), keys.Role.ROUTER, "0",
                    restart=Restart.ON_FAILURE, max_restarts=max(3, o.max_restarts))


AGENT_CHECKPOINTS = "agents"  # the run folder's subfolder of agents' checkpoints
AGENT_START_S = 60.0  # the longest a restarted agent takes to start on a busy machine


def restart_wait_s(max_restarts: int, backoff_s: float = ProcSpec.backoff_s) -> float:
    """How long the world waits for a dead agent's restart: the longest backoff, then its start."""
    return backoff_s * 2 ** max(0, max_restarts - 1) + AGENT_START_S


def process_table(o: UpOptions, run_dir: Path, connect: str) -> list[ProcSpec]:
    """World first, then one agent per UAV: plain data, no per-process branches. The world reads
    the run's configuration from meta.json and serves it; the agents take it from the world."""
    common = ("--run", o.run_id, "--connect", connect, "--exit-with-parent")
    world_args = (*common, "--config", str(run_dir / META_FILE), "--run-dir", str(run_dir),
                  "--until-done" if o.until_done else "--no-until-done",
                  "--render-workers", str(o.render_workers), "--join-timeout", str(o.join_timeout_s))
    # lockstep under a restart policy: the world waits for a dead agent's restart, and the
    # restarted agent takes back its state (its checkpoint), so the run goes on unchanged
    resumable = o.restart is not Restart.NEVER and o.clock == "lockstep"
    if resumable:
        world_args += ("--restart-wait", str(restart_wait_s(o.max_restarts)))
    table = [ProcSpec("world", "world", world_args, keys.Role.WORLD, "0",
                      restart=o.restart, max_restarts=o.max_restarts, restart_args=("--resume",))]
    for i in o.agent_ids:
        args = (*common, "--id", str(i))
        if resumable:
            args += ("--checkpoint", str(run_dir / AGENT_CHECKPOINTS / f"uav-{i}.json"))
        table.append(ProcSpec(f"uav-{i}", "agent", args, keys.Role.UAV, str(i),
                              restart=o.restart, max_restarts=o.max_restarts,
                              restart_args=("--resume",) if resumable else (), env=ONE_WORKER_ENV))
    table.extend(observer_specs(o, run_dir, connect))
    table.extend(o.extra_specs)
    return table


def auth_files(o: UpOptions, run_dir: Path) -> security.AuthFiles | None:
    if not o.auth_on:
        return None
    folder = o.auth_dir or run_dir / "auth"
    return security.AuthFiles(folder, folder / security.DICTIONARY_FILE)


def observer_specs(o: UpOptions, run_dir: Path, connect: str) -> list[ProcSpec]:
    """The observer row when one was asked for; it reads with the observer credentials."""
    if not (o.spawn or o.serve or o.record):
        return []
    args = ["--run", o.run_id, "--connect", connect, "--exit-with-parent", "--ident", "0", "--exit-with-run"]
    args += ["--spawn"] if o.spawn else []
    args += ["--serve"] if o.serve else []
    args += ["--record", str(o.record.resolve())] if o.record else []
    files = auth_files(o, run_dir)
    if files is not None:
        args += ["--auth-file", str(files.credentials(security.OBSERVER_USER))]
    return [ProcSpec("observer", "observe", tuple(args), keys.Role.OBSERVER, "0")]


class _Progress:
    """The world's latest status and simulated time, kept by bus callbacks."""

    def __init__(self, clock: Clock) -> None:
        self.lock = threading.Lock()
        self.clock = clock
        self.status: Status | None = None
        self.t_sim_s = 0.0
        self.t_tick_s: float | None = None  # when the last tick or status came: the world lives [s, wall]

    def on_status(self, msg: Status) -> None:
        with self.lock:
            self.status = msg
            if self.t_tick_s is not None:  # a held world sends a status a second, no tick
                self.t_tick_s = self.clock.now_s()

    def on_tick(self, msg: Tick) -> None:
        with self.lock:
            self.t_sim_s = msg.header.t_sim
            self.t_tick_s = self.clock.now_s()


def run_swarm(o: UpOptions, console: Console, clock: Clock | None = None,
              on_started=None) -> dict:
    """Run the swarm to its end; returns the summary (also written to summary.json), whose
    `exit_code` is what `swarm up` exits with. A start that fails leaves no run folder behind
    (only the logs of the processes that were started, which the error names)."""
    clock = clock or WallClock()
    run_dir = o.run_dir or Path("runs") / o.run_id
    created = prepare_run_dir(run_dir, o.overwrite, "--run-dir" if o.run_dir else "--run")
    t_wall0 = time.monotonic()
    files = auth_files(o, run_dir)
    saved_env = os.environ.get(security.AUTH_FILE_ENV)
    try:
        if files is not None:
            security.ensure_credentials(files.folder, dict(o.slots))
        elif security.reachable_from_elsewhere(o.listen):
            console.print("[bold red]warning:[/] the router listens beyond loopback without authentication: "
                          "anyone who reaches it can send commands (drop --no-auth)")
        else:
            console.print("[bold yellow]warning:[/] authentication is off (--no-auth): any process on this "
                          "machine can publish on the swarm's keys and steer the UAVs")
        if files is not None:  # the children (world, agents) authenticate as the swarm user
            os.environ[security.AUTH_FILE_ENV] = str(files.credentials(security.SWARM_USER))
        sup = Supervisor(o.run_id, run_dir, (local_endpoint(o.listen[0]),), clock, router=router_spec(o, files))
    except BaseException:
        _restore_env(saved_env)
        _discard(run_dir, created, keep_logs=False)
        raise
    progress = _Progress(clock)
    table = process_table(o, run_dir, local_endpoint(o.listen[0]))
    # an observer subscribes before the world starts, so a recording holds every tick
    first = [s for s in table if s.role is keys.Role.OBSERVER]
    interrupted, started = False, False
    end = _End()
    try:
        write_json(run_dir / META_FILE, run_config.meta(o.config, o.run_id, o.scenario, o.flight))
        # which host may fly which UAVs, for `swarm join` to check its --agents against
        sup.bus.serve(keys.hosts_key(o.run_id), json.dumps({n: list(ids) for n, ids in o.slots}).encode())
        sup.bus.subscribe(keys.STATUS, progress.on_status, sent_by("world"))
        sup.bus.subscribe(keys.TICK, progress.on_tick, sent_by("world"))
        runs.register(o.run_id, run_dir, files.folder if files is not None else None)
        for spec in first:
            sup.spawn(spec)
        sup.wait_alive(first, timeout_s=60.0)
        for spec in table:
            if spec not in first:
                sup.spawn(spec)
        sup.wait_alive(table, timeout_s=60.0)
        started = True
        console.print(f"[bold]run {o.run_id}[/]: world + {len(o.agent_ids)} agents alive ({o.planner}, {o.clock}); "
                      f"record in {run_dir}")
        if o.serve:
            console.print(f"observer: view it live with `rerun rerun+http://127.0.0.1:{RERUN_GRPC_PORT}/proxy`",
                          highlight=False, soft_wrap=True)
        if o.slots:
            from swarm.runtime.join import join_instructions

            for line in join_instructions(o.listen, o.run_id, dict(o.slots), files is not None, socket.gethostname()):
                console.print(line, highlight=False, soft_wrap=True)
        if security.reachable_from_elsewhere(o.listen):
            for line in security.attach_instructions(o.listen, o.run_id, files, socket.gethostname()):
                console.print(line, highlight=False, soft_wrap=True)
        if on_started is not None:
            on_started(sup)
        end = _watch(sup, o, progress, console, clock, t_wall0)
    except KeyboardInterrupt:
        interrupted = True
        console.print("interrupted: stopping every process")
    finally:
        try:
            others = [n for n in sup.children if n not in {s.name for s in first} | {sup.router}]
            if started and not interrupted and end == _End():  # agents end by themselves after the world
                sup.wait_exited(others, CHILD_EXIT_S)
            sup.stop(others)
            observer_codes = _stop_observers(sup, [s.name for s in first], wait=started and not interrupted)
        finally:  # whatever failed above, the session closes (its threads would keep this process
            sup.close()  # alive), then the router stops
            runs.unregister(o.run_id)
            _restore_env(saved_env)
            if not started and not interrupted:
                _discard(run_dir, created, keep_logs=True)
    # a folder that refused a write is the cause, whatever else failed with it
    failure = str(sup.record_error) if sup.record_error is not None else end.failure
    summary = build_summary(o, run_dir, sup.processes(), time.monotonic() - t_wall0,
                            interrupted=interrupted, timed_out_s=end.timed_out_s, failure=failure,
                            rejected=sup.bus.rejections.snapshot())
    try:
        write_json(run_dir / SUMMARY_FILE, summary)
    except RecordError as exc:  # the likely cause of a world that failed too
        failure = str(exc)
        summary = build_summary(o, run_dir, sup.processes(), time.monotonic() - t_wall0,
                                interrupted=interrupted, timed_out_s=end.timed_out_s, failure=failure,
                                rejected=sup.bus.rejections.snapshot())
    if failure is not None:
        console.print(f"[bold red]error:[/] {failure}", highlight=False, soft_wrap=True)
    print_summary(console, summary, run_dir)
    _report_recording(console, o, observer_codes, run_dir)
    return summary


def _discard(run_dir: Path, created: bool, keep_logs: bool) -> None:
    """Undo a failed start: nothing of it stays but, with `keep_logs`, the logs it names."""
    if not run_dir.is_dir():
        return
    for entry in run_dir.iterdir():
        if keep_logs and entry.name == "logs":
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry, ignore_errors=True)
        else:
            entry.unlink(missing_ok=True)
    if created and not any(run_dir.iterdir()):
        run_dir.rmdir()


def _stop_observers(sup: Supervisor, names: list[str], wait: bool) -> dict[str, int | None]:
    """An observer with --until-done ends by itself once it has seen the end and finished its
    recording: wait for that (bounded) before asking it to stop; returns each exit code."""
    if not names:
        return {}
    if wait:
        sup.wait_exited(names, OBSERVER_GRACE_S)
    sup.stop(names, grace_s=OBSERVER_GRACE_S)
    return {n: (sup.children[n].exit_codes or [None])[-1] for n in names}


def _report_recording(console: Console, o: UpOptions, codes: dict[str, int | None], run_dir: Path) -> None:
    if not codes:
        return
    code = next(iter(codes.values()))
    log_path = run_dir / "logs" / "observer.log"
    if code != 0:
        console.print(f"[bold yellow]warning:[/] the observer exited with {code}; see {log_path}",
                      highlight=False, soft_wrap=True)
    if o.record is not None:
        path = o.record.resolve()
        if code == 0 and path.exists():
            console.print(f"recording: {path} (open it with `rerun {path}`)", highlight=False, soft_wrap=True)
        else:
            console.print(f"[bold yellow]warning:[/] the recording {path} may be incomplete; see {log_path}",
                          highlight=False, soft_wrap=True)


def _restore_env(saved: str | None) -> None:
    if saved is None:
        os.environ.pop(security.AUTH_FILE_ENV, None)
    else:
        os.environ[security.AUTH_FILE_ENV] = saved


@dataclass(frozen=True)
class _End:
    """How the watch ended when it was not the world's normal end."""

    timed_out_s: float | None = None  # the wall-clock limit that ran out [s]
    failure: str | None = None  # the world server failed for good


def _watch(sup: Supervisor, o: UpOptions, progress: _Progress, console: Console, clock: Clock,
           t0: float) -> _End:
    last_print = -1.0
    chaos = ChaosSchedule(list(o.chaos), o.seed)
    world_pid, t_loop = None, clock.now_s()
    router_pid, t_link = None, t_loop  # the router process we judge; when our link to it was last up
    while True:
        for line in sup.poll():
            console.print(line, highlight=False)
        now = clock.now_s()
        stalled, linked = now - t_loop > OWN_STALL_S, sup.router_up()
        router = sup.children[sup.router]
        if router.pid != router_pid or linked or stalled:  # a new router is judged from its start
            router_pid, t_link = router.pid, now
        if router.state is ChildState.RUNNING and now - t_link > FROZEN_ROUTER_S:
            console.print(f"router (pid {router.pid}) unreachable for {FROZEN_ROUTER_S:.0f} s: frozen; killing it",
                          highlight=False)
            sup.signal(sup.router, signal.SIGKILL)
            t_link = now
        world = sup.children["world"]
        with progress.lock:
            # a new world, our own stall or no router (no tick can reach us): judged afresh
            if world.pid != world_pid or stalled or not linked:
                world_pid, progress.t_tick_s = world.pid, None  # judged from its next tick on
            t_tick = progress.t_tick_s
        t_loop = now
        if world.state is ChildState.RUNNING and t_tick is not None and now - t_tick > FROZEN_WORLD_S:
            console.print(f"world (pid {world.pid}) sent no tick for {FROZEN_WORLD_S:.0f} s: frozen; killing it",
                          highlight=False)
            sup.signal("world", signal.SIGKILL)
            with progress.lock:
                progress.t_tick_s = None
        if sup.record_error is not None:  # nothing more could be recorded: stop the run now
            return _End(failure=str(sup.record_error))
        with progress.lock:
            t_sim, st = progress.t_sim_s, progress.status
        if st is not None and st.done:
            sup.restarts_enabled = False  # the run is over: children that end now stay ended
        running = [n for n, c in sup.children.items() if c.state is ChildState.RUNNING]
        for name, rule in chaos.due(t_sim, running):
            console.print(f"chaos: {rule.action} {name} (pid {sup.children[name].pid}) at t_sim {t_sim:.1f} s")
            sup.signal(name, rule.sig)
        if world.state is ChildState.EXITED:
            if world.exit_codes[-1] != 0:
                return _End(failure=f"the world server failed (exit {world.exit_codes[-1]}); "
                                    f"see {world.log_path}: {sup.log_tail('world')}")
            return _End()
        elapsed = clock.now_s() - t0
        if elapsed > o.timeout_s:
            console.print(f"timeout: {o.timeout_s:.0f} s of wall time passed; stopping")
            return _End(timed_out_s=o.timeout_s)
        if elapsed - last_print >= 1.0:
            last_print = elapsed
            if st is not None:
                console.print(f"tick {st.header.tick:5d}  t_sim {st.header.t_sim:6.1f} s  "
                              f"arrived {len(st.arrived)}/{o.n}  lost {len(st.lost)}  "
                              f"collisions {st.collisions_obstacle + st.collisions_uav}  "
                              f"min sep {st.min_separation_m:.2f} m", highlight=False)
        clock.sleep_s(0.05)


def build_summary(o: UpOptions, run_dir: Path, processes: list[dict], wall_s: float, *,
                  interrupted: bool = False, timed_out_s: float | None = None,
                  failure: str | None = None, rejected: dict[str, int] | None = None) -> dict:
    """summary.json of a `swarm up` run: formation figures use the run's own --set values;
    `rejected` (by reason) are the supervisor's own refusals, added to the world's and agents'."""
    pp, wp = o.config.planner_params, o.config.world_params
    head = {"run_id": o.run_id, "scenario": o.scenario.name, "planner": o.planner, "safety": o.config.safety,
            "clock": o.clock, "n": o.n, "seed": o.seed, **o.flight.to_json()}
    s = summary.build(run_dir, o.scenario, wp.dt_s, head, d_m=pp.d_m, vehicle=wp,
                      phi_tol_m=pp.phi_tol_m, avoid_range_m=pp.d_o_m, wall_s=wall_s,
                      interrupted=interrupted, timed_out_s=timed_out_s, failure=failure)
    s["processes"] = [{"name": p["name"], "pid": p["pid"], "exit_code": p["exit_code"],
                       "restarts": p["restarts"]} for p in processes]
    s["rejected_by_supervisor"] = dict(rejected or {})
    s["rejected_messages"] += sum(s["rejected_by_supervisor"].values())
    for reason, count in s["rejected_by_supervisor"].items():
        s["rejected_by_reason"][reason] = s["rejected_by_reason"].get(reason, 0) + count
    return s


def print_summary(console: Console, s: dict, run_dir: Path) -> None:
    t = Table(title=f"run {s['run_id']}", show_header=False)
    t.add_row("success", "[green]yes[/]" if s["success"] else "[red]no[/]")
    t.add_row("outcome (exit code)", f"{s['outcome']} ({s['exit_code']}): {s['reason']}")
    t.add_row("scenario / planner / clock", f"{s['scenario']} / {s['planner']} / {s['clock']}")
    t.add_row("dynamics / vehicle / wind / noise", f"{s['dynamics']} / {s['vehicle']} / {s['wind']} / {s['noise']}")
    t.add_row("arrived", f"{len(s['arrived'])}/{s['n']} {s['arrived']}")
    t.add_row("lost", str(s["lost"]))
    t.add_row("collisions (obstacle, uav)", f"{s['collisions']['obstacle']}, {s['collisions']['uav']}")
    fmt = lambda v: "-" if v is None else f"{v:.2f} m"  # noqa: E731
    t.add_row("min separation / clearance", f"{fmt(s['min_separation_m'])} / {fmt(s['min_clearance_m'])}")
    t.add_row("path length total", f"{s['path_length_m']['total']:.2f} m")
    t.add_row("safety filter: interventions / infeasible",
              f"{s['safety']}: {s['filter_interventions']['total']} / {s['filter_infeasible']['total']} ticks")
    t.add_row("heading changes (tick / 0.5 m)", f"{s['heading_changes']['total']} / {s['heading_changes']['resampled_0_5m_total']}")
    t.add_row("ticks / sim time / wall time", f"{s['ticks']} / {s['sim_time_s']:.1f} s / {s['wall_time_s']:.1f} s")
    t.add_row("rejected messages", str(s["rejected_messages"]))
    t.add_row("summary", str(run_dir / SUMMARY_FILE))
    console.print(t)
