"""`swarm bench runtime`: a real lockstep run of the multi-process swarm, measured.

Prints the world's tick cost split into render / physics / publish, the command round trip per
UAV (world publishes tick k -> that UAV's command k received, the agent's own compute time
subtracted), the raw Zenoh ping-pong through the same router during the same run, and the
real-time factor of the tick loop.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from swarm.core import security
from swarm.core.config import DEFAULT_SAFETY
from swarm.core.errors import SwarmError
from swarm.core.flight import BENCH_DYNAMICS
from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port
from swarm.core.provenance import provenance
from swarm.core.record import write_json
from tools import pingpong
from tools.common import stats, wait_port


def measure(n: int, planner: str, scenario: str, work_dir: Path, console: Console,
            render_workers: int = 1, safety: str = DEFAULT_SAFETY, dynamics: str = BENCH_DYNAMICS) -> dict:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run_id = f"bench-{os.getpid()}"
    run_dir = work_dir / run_id
    up = subprocess.Popen(
        [sys.executable, "-m", "swarm", "up", "--n", str(n), "--until-done", "--planner", planner,
         "--safety", safety, "--scenario", scenario, "--run-dir", str(run_dir), "--listen", endpoint, "--run", run_id,
         "--render-workers", str(render_workers), "--dynamics", dynamics],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    pong = None
    saved_auth = os.environ.get(security.AUTH_FILE_ENV)
    try:
        if not wait_port(port, 30.0):
            raise SwarmError(f"the swarm's router never listened on {endpoint}: {up.communicate()[0].decode()[-500:]}")
        # the router wants the run's credentials, written before it listens
        os.environ[security.AUTH_FILE_ENV] = str(run_dir / "auth" / f"{security.SWARM_USER}.cred")
        pong = subprocess.Popen([sys.executable, "-m", "tools.pingpong", "--run", run_id, "--connect", endpoint],
                                stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
        console.print(f"swarm up --n {n} --planner {planner} --scenario {scenario}: running, pinging the router")
        stop = threading.Event()
        ping_ms: list[float] = []
        pinger = threading.Thread(target=lambda: ping_ms.extend(pingpong.ping(run_id, (endpoint,), stop, period_s=0.01)))
        pinger.start()
        try:
            out, _ = up.communicate(timeout=600)
        finally:
            stop.set()
            pinger.join()
        if up.returncode != 0:
            raise SwarmError(f"swarm up failed (exit {up.returncode}): {out.decode()[-800:]}")
    finally:
        if saved_auth is None:
            os.environ.pop(security.AUTH_FILE_ENV, None)
        else:
            os.environ[security.AUTH_FILE_ENV] = saved_auth
        if pong is not None:
            stop_groups([pong])
        stop_groups([up])
    timing = json.loads((run_dir / "world_timing.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    frames = [n] * len(timing["render_ms"])
    loop_s = sum(timing["tick_ms"]) / 1e3
    return {
        "n": n, "planner": planner, "scenario": scenario, "render_workers": render_workers,
        "success": summary["success"],
        "ticks": len(timing["tick_ms"]), "sim_time_s": summary["sim_time_s"],
        "render_ms_per_frame": stats(np.asarray(timing["render_ms"]) / np.asarray(frames)),
        "render_ms": stats(timing["render_ms"]),
        "physics_ms": stats(timing["physics_ms"]),
        "publish_ms": stats(timing["publish_ms"]),
        "barrier_wait_ms": stats(timing["wait_ms"]),
        "tick_ms": stats(timing["tick_ms"]),
        "round_trip_ms": stats(timing["cmd_rtt_ms"]),
        "zenoh_ping_ms": stats(ping_ms),
        "real_time_factor": summary["sim_time_s"] / loop_s if loop_s > 0 else None,
        "real_time_factor_with_startup": summary["real_time_factor"],
    }


def run(json_path: Path | None, n: int = 5, planner: str = "oapf", scenario: str = "paper",
        render_workers: int = 1, safety: str = DEFAULT_SAFETY, dynamics: tuple[str, ...] = (BENCH_DYNAMICS,)) -> dict:
    """One run per dynamics, one after the other on this machine; with several, the real-time
    factor of each against the last's (e.g. quadrotor,kinematic: the quadrotor's cost)."""
    results = {d: _one(n, planner, scenario, render_workers, safety, d) for d in dynamics}
    if len(dynamics) > 1:
        base = dynamics[-1]
        for d in dynamics[:-1]:
            ratio = results[d]["real_time_factor"] / results[base]["real_time_factor"]
            results[d][f"real_time_factor_over_{base}"] = ratio
            Console().print(f"loop real-time factor {d} / {base}: {ratio:.2f}")
    out = results[dynamics[0]] if len(dynamics) == 1 else {"by_dynamics": results}
    if json_path is not None:
        write_json(json_path, {**out, "provenance": provenance()})
    return out


def _one(n: int, planner: str, scenario: str, render_workers: int, safety: str, dynamics: str) -> dict:
    console = Console()
    with tempfile.TemporaryDirectory(prefix="swarm-bench-") as tmp:
        r = measure(n, planner, scenario, Path(tmp), console, render_workers, safety, dynamics)
    r["safety"] = safety
    r["dynamics"] = dynamics
    t = Table(title=f"swarm bench runtime: {n} UAVs, 128 x 128 cameras, lockstep, {planner}, safety {safety}, "
                    f"{dynamics}, {render_workers} render worker(s)")
    t.add_column("figure")
    t.add_column("p50", justify="right")
    t.add_column("p99", justify="right")
    t.add_column("target")
    rows = [("render per UAV frame [ms]", "render_ms_per_frame", "< 3"),
            ("world render, all UAVs [ms]", "render_ms", ""),
            ("world physics + collisions [ms]", "physics_ms", ""),
            ("world publish [ms]", "publish_ms", ""),
            ("world waits at the barrier [ms]", "barrier_wait_ms", ""),
            ("whole tick [ms]", "tick_ms", ""),
            ("command round trip - compute [ms]", "round_trip_ms", "p50 < 1, p99 < 3"),
            ("raw Zenoh ping-pong, same router [ms]", "zenoh_ping_ms", "")]
    for label, key, target in rows:
        t.add_row(label, f"{r[key]['p50']:.3f}", f"{r[key]['p99']:.3f}", target)
    console.print(t)
    ratio = r["round_trip_ms"]["p50"] / r["zenoh_ping_ms"]["p50"] if r["zenoh_ping_ms"]["p50"] else float("nan")
    console.print(f"round trip / raw ping (p50): {ratio:.1f}x   "
                  f"real-time factor (tick loop): {r['real_time_factor']:.2f} (target >= 5 at 10 Hz); "
                  f"with process start-up: {r['real_time_factor_with_startup']:.2f}   "
                  f"run success: {r['success']}")
    r["round_trip_over_ping_p50"] = ratio
    return r
