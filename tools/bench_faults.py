"""`swarm bench faults`: how fast the runtime notices and survives each fault, measured on real
swarms (3 UAVs, open scenario, lockstep) with real signals.

Each figure is the wall time from the signal to what a user sees in the run record or the
process table: the `lost` event of a SIGKILLed or SIGSTOPped agent, the first new tick of a
world resumed from its checkpoint, every child gone after the supervisor is SIGKILLed.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from swarm.errors import SwarmError
from swarm.record import read_ticks, write_json
from swarm.runs import proc_state
from tools.common import free_port, stats, stop_group


def _rows(run_dir: Path) -> int:
    try:
        with open(run_dir / "ticks.jsonl") as f:
            return sum(1 for line in f if line.endswith("\n"))
    except OSError:
        return 0


def _until(pred, timeout_s: float, step_s: float = 0.005) -> float | None:
    """Seconds until `pred()` holds, or None."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if pred():
            return time.monotonic() - t0
        time.sleep(step_s)
    return None


def _has_event(run_dir: Path, kind: str, uav: int) -> bool:
    try:
        return any(e.kind == kind and e.uav_id == uav for r in read_ticks(run_dir) for e in r.events)
    except (OSError, ValueError):
        return False


def _start(work: Path, name: str, *extra: str, safety: str = "cbf") -> tuple[subprocess.Popen, Path]:
    run_dir = work / name
    p = subprocess.Popen([sys.executable, "-m", "swarm.cli", "up", "--n", "3", "--scenario", "open",
                          "--planner", "straight", "--safety", safety, "--run-dir", str(run_dir), "--listen",
                          f"tcp/127.0.0.1:{free_port()}", "--run", name, *extra],
                         stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
    if _until(lambda: _rows(run_dir) > 20, 60) is None:
        stop_group(p)
        raise SwarmError(f"swarm for {name} did not start; see {run_dir / 'logs'}")
    return p, run_dir


def _pid(run_dir: Path, name: str) -> int:
    table = json.loads((run_dir / "processes.json").read_text())
    return next(p["pid"] for p in table["processes"] if p["name"] == name)


def measure(work: Path, trials: int, safety: str = "cbf") -> dict:
    out: dict[str, list[float]] = {"agent_sigkill_to_lost_s": [], "agent_sigstop_to_lost_s": [],
                                   "world_sigkill_to_resumed_tick_s": [], "supervisor_sigkill_to_no_child_s": []}
    for k in range(trials):
        p, d = _start(work, f"kill{k}", "--until-done", safety=safety)
        try:
            os.killpg(_pid(d, "uav-1"), signal.SIGKILL)
            out["agent_sigkill_to_lost_s"].append(_until(lambda d=d: _has_event(d, "lost", 1), 10))
        finally:
            stop_group(p)
        p, d = _start(work, f"stop{k}", "--until-done", safety=safety)
        try:
            pid = _pid(d, "uav-1")
            os.killpg(pid, signal.SIGSTOP)
            out["agent_sigstop_to_lost_s"].append(_until(lambda d=d: _has_event(d, "lost", 1), 10))
            os.killpg(pid, signal.SIGCONT)
        finally:
            stop_group(p)
        p, d = _start(work, f"world{k}", "--until-done", "--restart", "on-failure", safety=safety)
        try:
            os.killpg(_pid(d, "world"), signal.SIGKILL)
            rows = _rows(d)
            out["world_sigkill_to_resumed_tick_s"].append(_until(lambda d=d, rows=rows: _rows(d) > rows + 1, 60))
        finally:
            stop_group(p)
        p, d = _start(work, f"sup{k}", safety=safety)
        try:
            children = [_pid(d, n) for n in ("world", "uav-0", "uav-1", "uav-2")]
            os.kill(p.pid, signal.SIGKILL)
            out["supervisor_sigkill_to_no_child_s"].append(
                _until(lambda cs=children: all(proc_state(c) in ("gone", "zombie") for c in cs), 20, 0.02))
        finally:
            stop_group(p)
    return out


def run(json_path: Path | None, trials: int = 3, safety: str = "cbf") -> dict:
    console = Console()
    with tempfile.TemporaryDirectory(prefix="swarm-faults-") as tmp:
        raw = measure(Path(tmp), trials, safety)
    r = {k: {**stats([x * 1e3 for x in v if x is not None]), "missed": sum(x is None for x in v)}
         for k, v in raw.items()}
    t = Table(title=f"swarm bench faults: 3 UAVs, lockstep, {trials} trials each [ms]")
    for col in ("fault -> what the user sees", "p50 [ms]", "max [ms]", "missed [trials]"):
        t.add_column(col)
    labels = {"agent_sigkill_to_lost_s": "agent SIGKILL -> lost event",
              "agent_sigstop_to_lost_s": "agent SIGSTOP -> lost event (lease 1 s)",
              "world_sigkill_to_resumed_tick_s": "world SIGKILL -> resumed world's tick",
              "supervisor_sigkill_to_no_child_s": "supervisor SIGKILL -> no child left"}
    for key, label in labels.items():
        vals = [x * 1e3 for x in raw[key] if x is not None]
        t.add_row(label, f"{r[key]['p50']:.0f}" if vals else "-", f"{max(vals):.0f}" if vals else "-",
                  str(r[key]["missed"]))
    console.print(t)
    if json_path is not None:
        write_json(json_path, r)
    return r
