"""`swarm bench faults`: how fast the runtime notices and survives each fault, measured on real
swarms (3 UAVs, open scenario, lockstep) with real signals.

Each figure is the wall time from the signal to what a user sees in the run record or the
process table: the `lost` event of a SIGKILLed or SIGSTOPped agent, the first new tick of a
world resumed from its checkpoint, every child gone after the supervisor is SIGKILLed. Stalls
(the world frozen 2 s, the router frozen 3 s, the world or the router frozen for good) are timed from the
SIGCONT (or the SIGSTOP) to the first new tick in the record; an agent SIGKILLed under
`--restart on-failure` from the signal to the second new tick (its restarted process has
answered); a recording observer frozen for 3 s by the longest wait for a new tick during the
freeze. Each such run is flown to its end and compared with the in-process evaluator:
`identical` counts records equal to the last bit.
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

from swarm.core import scenario
from swarm.core.config import DEFAULT_SAFETY
from swarm.core.errors import SwarmError
from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port
from swarm.core.provenance import provenance
from swarm.core.record import read_ticks, write_json
from swarm.runtime.evaluator import EvalOptions, simulate
from swarm.runtime.runs import proc_state
from tools.common import stats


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


def _start(work: Path, name: str, *extra: str, safety: str = DEFAULT_SAFETY) -> tuple[subprocess.Popen, Path]:
    run_dir = work / name
    p = subprocess.Popen([sys.executable, "-m", "swarm", "up", "--n", "3", "--scenario", "open",
                          "--planner", "straight", "--safety", safety, "--run-dir", str(run_dir), "--listen",
                          f"tcp/127.0.0.1:{free_port()}", "--run", name, *extra],
                         stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
    if _until(lambda: _rows(run_dir) > 20, 60) is None:
        stop_groups([p])
        raise SwarmError(f"swarm for {name} did not start; see {run_dir / 'logs'}")
    return p, run_dir


def _pid(run_dir: Path, name: str) -> int:
    table = json.loads((run_dir / "processes.json").read_text())
    return next(p["pid"] for p in table["processes"] if p["name"] == name)


STALLS = ("world_sigstop_2s_to_next_tick_s", "router_sigstop_3s_to_next_tick_s", "world_frozen_to_resumed_tick_s",
          "router_frozen_to_next_tick_s", "agent_sigkill_restarted_to_next_tick_s", "observer_sigstop_3s_longest_tick_gap_s")


def _identical(run_dir: Path) -> bool:
    """The record equals the in-process evaluator's (3 UAVs, open, straight), position for position."""
    untouched = simulate(scenario.load("open", 3), EvalOptions(planner="straight", safety="cbf"))  # swarm up's default
    return [[u.pos for u in r.uav] for r in read_ticks(run_dir)] == [[u.pos for u in r.uav] for r in untouched]


def _longest_gap(run_dir: Path, seconds: float, p: subprocess.Popen) -> float:
    """The longest wait for a new record row within the next `seconds` (or until `p` ends) [s]."""
    t0 = last = time.monotonic()
    rows, gap = _rows(run_dir), 0.0
    while time.monotonic() - t0 < seconds and p.poll() is None:
        now, n = time.monotonic(), _rows(run_dir)
        if n > rows:
            rows, last = n, now
        gap = max(gap, now - last)
        time.sleep(0.005)
    return gap


def _stall(work: Path, name: str, target: str, stop_s: float | None) -> tuple[float | None, bool]:
    """Freeze `target` (world, router or observer) for `stop_s` seconds (None: for good; for an
    agent, SIGKILL it); seconds from the SIGCONT (or the SIGSTOP or SIGKILL) to the next new tick
    (an agent: the second; an observer: the longest wait for a tick during its freeze), and
    whether the run, flown to its end, equals the untouched one."""
    extra = ("--record", str(work / f"{name}.rrd")) if target == "observer" else ()
    p, d = _start(work, name, "--until-done", "--restart", "on-failure", *extra)
    try:
        pid = _pid(d, target)
        rows = _rows(d)
        if target.startswith("uav-"):
            os.killpg(pid, signal.SIGKILL)
            took = _until(lambda: _rows(d) > rows + 2, 120)
        elif target == "observer":
            os.killpg(pid, signal.SIGSTOP)
            took = _longest_gap(d, stop_s, p)
            os.killpg(pid, signal.SIGCONT)
        else:
            os.killpg(pid, signal.SIGSTOP)
            if stop_s is not None:
                time.sleep(stop_s)
                rows = max(rows, _rows(d))
                os.killpg(pid, signal.SIGCONT)
            took = _until(lambda: _rows(d) > rows + 1, 60)
        p.wait(300)
        return took, p.returncode == 0 and _identical(d)
    finally:
        stop_groups([p])


def measure(work: Path, trials: int, safety: str = DEFAULT_SAFETY) -> tuple[dict, dict]:
    out: dict[str, list[float]] = {"agent_sigkill_to_lost_s": [], "agent_sigstop_to_lost_s": [],
                                   "world_sigkill_to_resumed_tick_s": [], "supervisor_sigkill_to_no_child_s": [],
                                   **{k: [] for k in STALLS}}
    identical = {k: 0 for k in STALLS}
    for k in range(trials):
        for key, target, stop_s in zip(STALLS, ("world", "router", "world", "router", "uav-1", "observer"),
                                       (2.0, 3.0, None, None, None, 3.0)):
            took, same = _stall(work, f"{key.split('_')[0]}{k}{stop_s}", target, stop_s)
            out[key].append(took)
            identical[key] += same
        p, d = _start(work, f"kill{k}", "--until-done", safety=safety)
        try:
            os.killpg(_pid(d, "uav-1"), signal.SIGKILL)
            out["agent_sigkill_to_lost_s"].append(_until(lambda d=d: _has_event(d, "lost", 1), 10))
        finally:
            stop_groups([p])
        p, d = _start(work, f"stop{k}", "--until-done", safety=safety)
        try:
            pid = _pid(d, "uav-1")
            os.killpg(pid, signal.SIGSTOP)
            out["agent_sigstop_to_lost_s"].append(_until(lambda d=d: _has_event(d, "lost", 1), 10))
            os.killpg(pid, signal.SIGCONT)
        finally:
            stop_groups([p])
        p, d = _start(work, f"world{k}", "--until-done", "--restart", "on-failure", safety=safety)
        try:
            os.killpg(_pid(d, "world"), signal.SIGKILL)
            rows = _rows(d)
            out["world_sigkill_to_resumed_tick_s"].append(_until(lambda d=d, rows=rows: _rows(d) > rows + 1, 60))
        finally:
            stop_groups([p])
        p, d = _start(work, f"sup{k}", safety=safety)
        try:
            children = [_pid(d, n) for n in ("world", "uav-0", "uav-1", "uav-2")]
            os.kill(p.pid, signal.SIGKILL)
            out["supervisor_sigkill_to_no_child_s"].append(
                _until(lambda cs=children: all(proc_state(c) in ("gone", "zombie") for c in cs), 20, 0.02))
        finally:
            stop_groups([p])
    return out, identical


def run(json_path: Path | None, trials: int = 3, safety: str = DEFAULT_SAFETY) -> dict:
    console = Console()
    with tempfile.TemporaryDirectory(prefix="swarm-faults-") as tmp:
        raw, identical = measure(Path(tmp), trials, safety)
    r = {k: {**stats([x * 1e3 for x in v if x is not None]), "missed": sum(x is None for x in v)}
         for k, v in raw.items()}
    for k, same in identical.items():
        r[k]["identical"] = same
    t = Table(title=f"swarm bench faults: 3 UAVs, lockstep, {trials} trials each [ms]")
    for col in ("fault -> what the user sees", "p50 [ms]", "max [ms]", "missed [trials]", "identical [trials]"):
        t.add_column(col)
    labels = {"agent_sigkill_to_lost_s": "agent SIGKILL -> lost event",
              "agent_sigstop_to_lost_s": "agent SIGSTOP -> lost event (lease 1 s)",
              "world_sigkill_to_resumed_tick_s": "world SIGKILL -> resumed world's tick",
              "supervisor_sigkill_to_no_child_s": "supervisor SIGKILL -> no child left",
              "world_sigstop_2s_to_next_tick_s": "world SIGSTOP 2 s, SIGCONT -> next tick",
              "router_sigstop_3s_to_next_tick_s": "router SIGSTOP 3 s, SIGCONT -> next tick",
              "world_frozen_to_resumed_tick_s": "world SIGSTOP for good -> resumed world's tick",
              "router_frozen_to_next_tick_s": "router SIGSTOP for good -> tick via the restarted router",
              "agent_sigkill_restarted_to_next_tick_s": "agent SIGKILL, --restart -> tick its restart answered",
              "observer_sigstop_3s_longest_tick_gap_s": "recording observer SIGSTOP 3 s -> longest tick gap"}
    for key, label in labels.items():
        vals = [x * 1e3 for x in raw[key] if x is not None]
        t.add_row(label, f"{r[key]['p50']:.0f}" if vals else "-", f"{max(vals):.0f}" if vals else "-",
                  str(r[key]["missed"]), str(identical[key]) if key in identical else "-")
    console.print(t)
    if json_path is not None:
        write_json(json_path, {**r, "provenance": provenance()})
    return r
