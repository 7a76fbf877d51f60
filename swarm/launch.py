"""`swarm up`: build the process table, run the swarm under the supervisor, write the summary."""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path

from rich.console import Console
from rich.table import Table

from swarm import keys, metrics
from swarm.bus import DEFAULT_ENDPOINT
from swarm.clock import Clock, WallClock
from swarm.config import WorldParams
from swarm.errors import SwarmError
from swarm.messages import Status
from swarm.record import META_FILE, SUMMARY_FILE, read_ticks, write_json
from swarm.scenario import Scenario
from swarm.supervisor import ProcSpec, Restart, Supervisor

log = logging.getLogger("swarm")


@dataclass(frozen=True)
class UpOptions:
    scenario_ref: str  # the name or path the user gave (children load the same)
    scenario: Scenario
    n: int
    planner: str = "oapf"
    clock: str = "lockstep"
    seed: int = 0
    run_id: str = ""
    run_dir: Path | None = None
    until_done: bool = False
    timeout_s: float = 600.0  # wall-clock limit of the whole run
    listen: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    planner_sets: tuple[str, ...] = ()
    world_sets: tuple[str, ...] = ()
    world_params: WorldParams = field(default_factory=WorldParams)
    restart: Restart = Restart.NEVER
    max_restarts: int = 3
    extra_specs: tuple[ProcSpec, ...] = ()
    router_json5: tuple[tuple[str, str], ...] = ()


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


def process_table(o: UpOptions, run_dir: Path, connect: str) -> list[ProcSpec]:
    """World first, then one agent per UAV: plain data, no per-process branches."""
    common = ("--run", o.run_id, "--connect", connect, "--exit-with-parent")
    world_args = (*common, "--scenario", o.scenario_ref, "--n", str(o.n), "--clock", o.clock,
                  "--run-dir", str(run_dir), "--until-done" if o.until_done else "--no-until-done",
                  *(a for s in o.world_sets for a in ("--set", s)))
    table = [ProcSpec("world", "world.server", world_args, keys.Role.WORLD, "0",
                      restart=o.restart, max_restarts=o.max_restarts)]
    for i in range(o.n):
        args = (*common, "--id", str(i), "--planner", o.planner, *(a for s in o.planner_sets for a in ("--set", s)))
        table.append(ProcSpec(f"uav-{i}", "agents.uav", args, keys.Role.UAV, str(i),
                              restart=o.restart, max_restarts=o.max_restarts))
    table.extend(o.extra_specs)
    return table


class _Progress:
    """The world's latest status, kept by a bus callback."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.status: Status | None = None

    def on_status(self, msg: Status) -> None:
        with self.lock:
            self.status = msg


def run_swarm(o: UpOptions, console: Console, clock: Clock | None = None,
              on_started=None) -> dict:
    """Run the swarm to its end; returns the summary (also written to summary.json)."""
    clock = clock or WallClock()
    run_dir = o.run_dir or Path("runs") / o.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    write_json(run_dir / META_FILE, {
        "run_id": o.run_id, "scenario": o.scenario.name, "scenario_ref": o.scenario_ref,
        "planner": o.planner, "clock": o.clock, "n": o.n, "seed": o.seed,
        "planner_sets": list(o.planner_sets), "world_sets": list(o.world_sets),
        "world_params": dataclasses.asdict(o.world_params),
    })
    t_wall0 = time.monotonic()
    sup = Supervisor(o.run_id, run_dir, o.listen, clock, o.router_json5)
    progress = _Progress()
    sup.bus.subscribe(keys.STATUS, progress.on_status)
    table = process_table(o, run_dir, local_endpoint(o.listen[0]))
    interrupted = False
    try:
        for spec in table:
            sup.spawn(spec)
        sup.wait_alive(table, timeout_s=60.0)
        console.print(f"[bold]run {o.run_id}[/]: world + {o.n} agents alive ({o.planner}, {o.clock}); "
                      f"record in {run_dir}")
        if on_started is not None:
            on_started(sup)
        _watch(sup, o, progress, console, clock, t_wall0)
    except KeyboardInterrupt:
        interrupted = True
        console.print("interrupted: stopping every process")
    finally:
        sup.stop()
        sup.close()
    summary = build_summary(o, run_dir, sup.processes(), time.monotonic() - t_wall0)
    summary["interrupted"] = interrupted
    write_json(run_dir / SUMMARY_FILE, summary)
    print_summary(console, summary, run_dir)
    return summary


def _watch(sup: Supervisor, o: UpOptions, progress: _Progress, console: Console, clock: Clock,
           t0: float) -> None:
    last_print = -1.0
    while True:
        for child in sup.poll():
            console.print(f"{child.spec.name} (pid {child.pid}) exited with {child.exit_codes[-1]}, "
                          f"restarts {child.restarts}, now {child.state}")
        world = sup.children["world"]
        if world.state == "exited":
            if world.exit_codes[-1] != 0:
                raise SwarmError(f"the world server failed (exit {world.exit_codes[-1]}); "
                                 f"see {world.log_path}: {sup.log_tail('world')}")
            return
        elapsed = clock.now_s() - t0
        if elapsed > o.timeout_s:
            console.print(f"timeout: {o.timeout_s:.0f} s of wall time passed; stopping")
            return
        if elapsed - last_print >= 1.0:
            last_print = elapsed
            with progress.lock:
                st = progress.status
            if st is not None:
                console.print(f"tick {st.header.tick:5d}  t_sim {st.header.t_sim:6.1f} s  "
                              f"arrived {len(st.arrived)}/{o.n}  lost {len(st.lost)}  "
                              f"collisions {st.collisions_obstacle + st.collisions_uav}  "
                              f"min sep {st.min_separation_m:.2f} m", highlight=False)
        clock.sleep_s(0.05)


def build_summary(o: UpOptions, run_dir: Path, processes: list[dict], wall_s: float) -> dict:
    try:
        rows = read_ticks(run_dir)
    except FileNotFoundError:
        rows = []
    m = metrics.summarise(rows, o.scenario, o.world_params.dt_s)
    world_info = _read_json(run_dir / "world.json")
    sim_time = m["sim_time_s"]
    summary = {
        "run_id": o.run_id, "scenario": o.scenario.name, "planner": o.planner, "clock": o.clock,
        "n": o.n, "seed": o.seed, **m,
        "wall_time_s": wall_s,
        "real_time_factor": sim_time / wall_s if wall_s > 0 else None,
        "rejected_messages": world_info.get("rejected_messages", 0),
        "rejected_by_reason": world_info.get("rejected_by_reason", {}),
        "processes": [{"name": p["name"], "pid": p["pid"], "exit_code": p["exit_code"],
                       "restarts": p["restarts"]} for p in processes],
    }
    return summary


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


def print_summary(console: Console, s: dict, run_dir: Path) -> None:
    t = Table(title=f"run {s['run_id']}", show_header=False)
    t.add_row("success", "[green]yes[/]" if s["success"] else "[red]no[/]")
    t.add_row("scenario / planner / clock", f"{s['scenario']} / {s['planner']} / {s['clock']}")
    t.add_row("arrived", f"{len(s['arrived'])}/{s['n']} {s['arrived']}")
    t.add_row("lost", str(s["lost"]))
    t.add_row("collisions (obstacle, uav)", f"{s['collisions']['obstacle']}, {s['collisions']['uav']}")
    fmt = lambda v: "-" if v is None else f"{v:.2f} m"  # noqa: E731
    t.add_row("min separation / clearance", f"{fmt(s['min_separation_m'])} / {fmt(s['min_clearance_m'])}")
    t.add_row("path length total", f"{s['path_length_m']['total']:.2f} m")
    t.add_row("heading changes (tick / 0.5 m)", f"{s['heading_changes']['total']} / {s['heading_changes']['resampled_0_5m_total']}")
    t.add_row("ticks / sim time / wall time", f"{s['ticks']} / {s['sim_time_s']:.1f} s / {s['wall_time_s']:.1f} s")
    t.add_row("rejected messages", str(s["rejected_messages"]))
    t.add_row("summary", str(run_dir / SUMMARY_FILE))
    console.print(t)
