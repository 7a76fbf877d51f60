"""`swarm bench scale`: how the per-process cost grows with the swarm.

Per n, one real lockstep `swarm up --until-done` with every camera every tick. While it runs,
every process of the run is sampled from /proc (utime + stime, resident memory): the
supervisor, the Zenoh router (its own process), the world, its render workers and each agent. CPU per
tick is the CPU used between the first sampled tick past the warm-up and the last sampled one,
divided by the ticks between them, so process start-up is not counted. Fan-in is what each
agent logs at its end: neighbour-state samples it received, per step.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from agents.uav import STATS_PREFIX
from swarm.core.errors import SwarmError
from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port
from swarm.core.provenance import provenance
from swarm.core.record import write_json
from swarm.runtime.runs import PROCESSES_FILE
from tools.common import stats

WARMUP_TICKS = 5  # ticks after which CPU counting starts (caches, first subscriptions)
POLL_S = 0.25
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int, main_thread: bool = False) -> float | None:
    """utime + stime of `pid` [s] (`main_thread`: of its main thread alone), None once it is gone."""
    try:
        with open(f"/proc/{pid}/task/{pid}/stat" if main_thread else f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(") ", 1)[1].split()
    except (OSError, IndexError):
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def render_workers_of(pid: int) -> list[int]:
    """The world's render workers: its children, less multiprocessing's resource tracker."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    if int(f.read().rsplit(") ", 1)[1].split()[1]) != pid:
                        continue
                with open(f"/proc/{entry}/cmdline", "rb") as f:
                    if b"resource_tracker" not in f.read():
                        out.append(int(entry))
            except (OSError, IndexError, ValueError):
                continue
    return out


@dataclass
class _Sampler:
    """CPU of each role's processes at the first counted tick and at the last one seen."""

    run_dir: Path
    sup_pid: int
    pids: dict[str, int] = field(default_factory=dict)  # name -> pid (world, uav-i, render-k)
    start: dict[str, float] = field(default_factory=dict)
    last: dict[str, float] = field(default_factory=dict)
    rss_max: dict[str, float] = field(default_factory=dict)
    tick_start: int | None = None
    tick_last: int = 0
    _offset: int = 0
    _lines: int = 0

    def ticks(self) -> int:
        try:
            with open(self.run_dir / "ticks.jsonl", "rb") as f:
                f.seek(self._offset)
                chunk = f.read()
        except OSError:
            return self._lines
        end = chunk.rfind(b"\n") + 1  # only whole rows
        self._lines += chunk[:end].count(b"\n")
        self._offset += end
        return self._lines

    def _find(self) -> None:
        try:
            table = json.loads((self.run_dir / PROCESSES_FILE).read_text())
        except (OSError, ValueError):
            return
        for p in table["processes"]:
            if p["name"] != "supervisor" and p["name"] != "observer":
                self.pids[p["name"]] = p["pid"]
        self.pids["supervisor"] = self.sup_pid  # the router is a row of its own
        if "world" in self.pids:  # looked up again until counting starts: workers start one by one
            for name in [k for k in self.pids if k.startswith("render-")]:
                del self.pids[name]
            for k, child in enumerate(render_workers_of(self.pids["world"])):
                self.pids[f"render-{k}"] = child

    def sample(self) -> None:
        if self.tick_start is None:
            self._find()
        ticks = self.ticks()
        if ticks < WARMUP_TICKS or ticks == self.tick_last:
            return
        now = {name: cpu_s(pid) for name, pid in self.pids.items()}
        # an agent's own thread apart from Zenoh's (and its two sleeping helpers)
        now.update({f"main:{name}": cpu_s(pid, main_thread=True) for name, pid in self.pids.items()
                    if name.startswith("uav-")})
        if any(v is None for v in now.values()):
            return  # a process is ending: the run is over, keep the last full sample
        if self.tick_start is None:
            self.tick_start, self.start = ticks, dict(now)
        self.tick_last, self.last = ticks, dict(now)
        for name, pid in self.pids.items():
            if name.startswith("uav-"):
                m = rss_mb(pid)
                if m is not None:
                    self.rss_max[name] = max(self.rss_max.get(name, 0.0), m)

    def per_tick_ms(self, prefix: str) -> list[float]:
        ticks = self.tick_last - (self.tick_start or 0)
        if ticks <= 0:
            return []
        return [(self.last[k] - self.start[k]) * 1e3 / ticks for k in self.last if k.startswith(prefix)]


def fan_in(run_dir: Path) -> list[float]:
    """Neighbour states each agent received per step, from its last stats line."""
    out = []
    for log_path in sorted((run_dir / "logs").glob("uav-*.log")):
        for line in reversed(log_path.read_text(errors="replace").splitlines()):
            if STATS_PREFIX in line:
                s = json.loads(line.split(STATS_PREFIX, 1)[1])
                if s["steps"] > 0:
                    out.append(s["nbr_samples"] / s["steps"])
                break
    return out


def measure(n: int, scenario: str, planner: str, render_workers: str, work_dir: Path, console: Console,
            dynamics: str = "kinematic") -> dict:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    run_id = f"scale-{n}-{os.getpid()}"
    run_dir = work_dir / run_id
    t0 = time.monotonic()
    up = subprocess.Popen(
        [sys.executable, "-m", "swarm", "up", "--n", str(n), "--until-done", "--planner", planner,
         "--scenario", scenario, "--run-dir", str(run_dir), "--listen", endpoint, "--run", run_id,
         "--render-workers", render_workers, "--timeout", "1800", "--dynamics", dynamics],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    sampler = _Sampler(run_dir, up.pid)
    try:
        while up.poll() is None:
            sampler.sample()
            time.sleep(POLL_S)
        out = up.stdout.read().decode(errors="replace")
        if up.returncode != 0:
            raise SwarmError(f"swarm up --n {n} failed (exit {up.returncode}): {out[-800:]}")
    finally:
        stop_groups([up])
    wall_s = time.monotonic() - t0
    timing = json.loads((run_dir / "world_timing.json").read_text())
    summary = json.loads((run_dir / "summary.json").read_text())
    loop_s = sum(timing["tick_ms"]) / 1e3
    agent = sampler.per_tick_ms("uav-")
    main = sampler.per_tick_ms("main:uav-")
    nbr = fan_in(run_dir)
    tick = stats(timing["tick_ms"])
    all_ms = sum(agent) + sum(sum(sampler.per_tick_ms(k)) for k in ("router", "supervisor", "world", "render-"))
    rec = {
        "n": n, "success": summary["success"],
        "tick_ms": {"p50": tick["p50"], "p99": tick["p99"]},
        "loop_rtf": summary["sim_time_s"] / loop_s if loop_s > 0 else None,
        "agent_cpu_ms_per_tick": {"mean": float(np.mean(agent)) if agent else None,
                                  "max": float(np.max(agent)) if agent else None},
        # of which the agent's main thread (decoding, perception, planning, sending); the rest is
        # Zenoh's receiving and sending thread, and the waker's and orphan watch's wake-ups
        "agent_main_thread_cpu_ms_per_tick": {"mean": float(np.mean(main)) if main else None},
        "router_cpu_ms_per_tick": sum(sampler.per_tick_ms("router")),
        "supervisor_cpu_ms_per_tick": sum(sampler.per_tick_ms("supervisor")),
        "world_cpu_ms_per_tick": sum(sampler.per_tick_ms("world")),
        "render_cpu_ms_per_tick": sum(sampler.per_tick_ms("render-")),
        "nbr_msgs_per_agent_per_tick": {"mean": float(np.mean(nbr)) if nbr else None,
                                        "max": float(np.max(nbr)) if nbr else None},
        "agent_rss_mb": {"max": max(sampler.rss_max.values(), default=None)},
        # every process of the run together, and the loop RTF no scheduling can beat at that
        # cost: the cores busy all the time, dt_s of simulated time a tick
        "all_cpu_ms_per_tick": all_ms,
        "loop_rtf_bound": (os.cpu_count() or 1) * summary["dt_s"] * 1e3 / all_ms if all_ms > 0 else None,
        # context, beside the figures the issue asks for
        "ticks": len(timing["tick_ms"]), "ticks_counted": sampler.tick_last - (sampler.tick_start or 0),
        "sim_time_s": summary["sim_time_s"], "wall_s": wall_s, "scenario": scenario, "planner": planner,
        "render_workers": sum(1 for k in sampler.pids if k.startswith("render-")),
    }
    console.print(f"n = {n}: success {rec['success']}, {rec['ticks']} ticks, tick p50 {tick['p50']:.1f} ms, "
                  f"loop RTF {rec['loop_rtf']:.2f}, wall {wall_s:.0f} s")
    return rec


def run(json_path: Path | None, ns: list[int], scenario: str = "open", planner: str = "oapf",
        render_workers: str = "auto", plots_dir: Path | None = None, dynamics: str = "kinematic") -> dict:
    console = Console()
    records = []
    with tempfile.TemporaryDirectory(prefix="swarm-scale-") as tmp:
        for n in ns:
            records.append(measure(n, scenario, planner, render_workers, Path(tmp), console, dynamics))
    result = {"scenario": scenario, "planner": planner, "dynamics": dynamics, "cpus": os.cpu_count(),
              "load_avg_1m_at_end": os.getloadavg()[0], "records": records}
    t = Table(title=f"swarm bench scale: {scenario}, {planner}, {dynamics}, lockstep, every camera every tick")
    cols = ["n", "success", "tick p50 / p99 [ms]", "loop RTF", "agent CPU/tick mean / max [ms]",
            "of it, agent main thread [ms]",
            "router CPU/tick [ms]", "world CPU/tick [ms]", "render CPU/tick [ms]",
            "all processes CPU/tick [ms]", "loop RTF bound",
            "nbr msgs/agent/tick mean / max", "agent RSS max [MB]"]
    for c in cols:
        t.add_column(c, justify="right")
    f = lambda v, d=2: "-" if v is None else f"{v:.{d}f}"  # noqa: E731
    for r in records:
        t.add_row(str(r["n"]), str(r["success"]), f"{f(r['tick_ms']['p50'], 1)} / {f(r['tick_ms']['p99'], 1)}",
                  f(r["loop_rtf"]), f"{f(r['agent_cpu_ms_per_tick']['mean'])} / {f(r['agent_cpu_ms_per_tick']['max'])}",
                  f(r["agent_main_thread_cpu_ms_per_tick"]["mean"]),
                  f(r["router_cpu_ms_per_tick"]), f(r["world_cpu_ms_per_tick"]), f(r["render_cpu_ms_per_tick"]),
                  f(r["all_cpu_ms_per_tick"], 1), f(r["loop_rtf_bound"]),
                  f"{f(r['nbr_msgs_per_agent_per_tick']['mean'], 1)} / {f(r['nbr_msgs_per_agent_per_tick']['max'], 1)}",
                  f(r["agent_rss_mb"]["max"], 0))
    console.print(t)
    console.print(f"load average at the end: {result['load_avg_1m_at_end']:.1f} on {result['cpus']} CPUs")
    if json_path is not None:
        write_json(json_path, {**result, "provenance": provenance()})
    if plots_dir is not None:
        from tools.plots import plot_scale

        console.print(f"plot: {plot_scale(records, plots_dir / 'scale.png')}")
    return result
