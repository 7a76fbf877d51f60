"""Where a live agent's CPU goes: Linux `perf` on one agent process of a real run.

`python -m tools.perf_agent --n 1 --seconds 6` starts `swarm up --n N --scenario open
--dynamics kinematic --no-until-done` (no auth, loopback), waits for tick 20, samples agent 0 with
`perf record -F 2000 -g` for `--seconds`, stops the run and prints the share of the samples per
shared object (the interpreter, Zenoh, the kernel, numpy, ...), per thread, and the share of
Python's cyclic collector (gc_collect_main and the traversals it calls). Needs `perf` and the
right to trace the process (root, or kernel.perf_event_paranoid <= 1).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port
from swarm.runtime.runs import PROCESSES_FILE

START_S = 120.0  # how long the run may take to reach tick 20 on a busy machine
GC_SYMBOLS = re.compile(r"^(gc_collect_main|visit_decref|visit_reachable|move_unreachable|\w+_traverse)$")


def _agent_pid(run_dir: Path) -> int | None:
    """Agent 0's pid, from the run's process table."""
    try:
        table = json.loads((run_dir / PROCESSES_FILE).read_text())
    except (OSError, ValueError):
        return None
    return next((p["pid"] for p in table["processes"] if p["name"] == "uav-0"), None)


def _shares(data: Path, sort: str) -> list[tuple[float, str]]:
    out = subprocess.run(["perf", "report", "-i", str(data), "--no-children", "--sort", sort, "--stdio", "-g", "none"],
                         capture_output=True, text=True, check=True).stdout
    rows = []
    for line in out.splitlines():
        m = re.match(r"\s*([\d.]+)%\s+(?:\[[.k]\]\s+)?(.+?)\s*$", line)
        if m and not line.lstrip().startswith("#"):
            rows.append((float(m.group(1)), m.group(2)))
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1, help="UAVs of the run")
    ap.add_argument("--seconds", type=float, default=6.0, help="how long to sample agent 0")
    a = ap.parse_args()
    if shutil.which("perf") is None:
        sys.exit("error: perf is not installed (Debian: apt install linux-perf)")
    with tempfile.TemporaryDirectory(prefix="swarm-perf-") as tmp:
        run_id = f"perf-{os.getpid()}"
        run_dir = Path(tmp) / run_id
        up = subprocess.Popen([sys.executable, "-m", "swarm", "up", "--n", str(a.n), "--scenario", "open",
                               "--dynamics", "kinematic", "--no-until-done", "--no-auth", "--run", run_id,
                               "--run-dir", str(run_dir), "--listen", f"tcp/127.0.0.1:{free_port()}"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + START_S
            ticks = run_dir / "ticks.jsonl"
            while not (ticks.exists() and ticks.read_bytes().count(b"\n") >= 20):
                if up.poll() is not None or time.monotonic() > deadline:
                    sys.exit(f"error: the run did not reach tick 20 (swarm up exit {up.poll()})")
                time.sleep(0.2)
            pid = _agent_pid(run_dir)
            if pid is None:
                sys.exit("error: agent 0 of the run is not running")
            data = Path(tmp) / "perf.data"
            rec = subprocess.run(["perf", "record", "-F", "2000", "-g", "-p", str(pid), "-o", str(data), "--",
                                  "sleep", str(a.seconds)], capture_output=True, text=True)
            if "Captured and wrote" not in rec.stderr or not data.exists():  # its exit status is not its own
                sys.exit(f"error: perf record failed: {rec.stderr.strip()[-300:]}")
        finally:
            stop_groups([up])
        print(f"agent 0 of a {a.n}-UAV run, {a.seconds:.0f} s sampled; share of its samples [%]:")
        print("by shared object:")
        for pct, name in _shares(data, "dso")[:8]:
            print(f"  {pct:6.2f}  {name}")
        print("by thread:")
        for pct, name in _shares(data, "comm"):
            print(f"  {pct:6.2f}  {name}")
        gc = sum(pct for pct, name in _shares(data, "sym") if GC_SYMBOLS.match(name))
        print(f"Python's cyclic collector (gc_collect_main and its traversals): {gc:.2f}")


if __name__ == "__main__":
    main()
