"""A run a user can trust, with real processes: run folders are never reused by accident, a failed
start leaves nothing, exit codes say how the run ended, and the defaults end runs when done."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from conftest import wait_until

from swarm.core.record import read_ticks

pytestmark = pytest.mark.slow

OPEN_1 = ("--n", "1", "--scenario", "open", "--planner", "straight")


def _summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def _one_line(out) -> str:
    lines = [line for line in out.stdout.strip().splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in out.stdout, out.stdout
    return lines[0]


def test_a_second_run_into_the_same_folder_is_refused_and_overwrite_replaces_it(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    first = procs.run("up", *OPEN_1, "--run-dir", str(d), "--listen", endpoint)
    assert first.returncode == 0, first.stdout
    rows, summary = (d / "ticks.jsonl").read_bytes(), _summary(d)
    again = procs.run("up", *OPEN_1, "--run-dir", str(d), "--listen", endpoint, timeout=60)
    assert again.returncode == 1
    line = _one_line(again)
    assert str(d) in line and "--overwrite" in line
    assert (d / "ticks.jsonl").read_bytes() == rows and _summary(d) == summary  # nothing touched
    (d / "stray.txt").write_text("left by the first run")
    over = procs.run("up", *OPEN_1, "--run-dir", str(d), "--listen", endpoint, "--overwrite")
    assert over.returncode == 0, over.stdout
    s = _summary(d)
    assert not (d / "stray.txt").exists()  # replaced whole, not merged
    assert s["ticks"] == summary["ticks"] == len(read_ticks(d))
    assert s["path_length_m"]["total"] == pytest.approx(summary["path_length_m"]["total"])


def test_a_run_id_used_before_is_refused_too(procs, endpoint, tmp_path):
    (tmp_path / "runs" / "r1").mkdir(parents=True)
    (tmp_path / "runs" / "r1" / "ticks.jsonl").write_text("")
    import sys

    out = procs.start([sys.executable, "-m", "swarm", "up", *OPEN_1, "--run", "r1", "--listen", endpoint],
                      cwd=tmp_path)
    assert out.wait(60) == 1
    assert b"already holds a run record" in out.stdout.read()


@pytest.mark.parametrize("where,needle", [
    ("afile", "is a file"),
    ("afile/below", "cannot create it"),
    ("/proc/swarm-run", "cannot create it"),
])
def test_an_unusable_run_folder_is_one_line(procs, tmp_path, where, needle):
    (tmp_path / "afile").write_text("x")
    path = where if where.startswith("/") else str(tmp_path / where)
    out = procs.run("up", *OPEN_1, "--run-dir", path, timeout=60)
    assert out.returncode == 1
    assert needle in _one_line(out) and path in out.stdout


def test_a_failed_start_leaves_no_run_folder(procs, tmp_path):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = procs.run("up", *OPEN_1, "--listen", f"tcp/127.0.0.1:{port}", "--run-dir", str(tmp_path / "r"),
                        timeout=60)
    assert out.returncode == 1 and "port is in use" in out.stdout
    assert not (tmp_path / "r").exists()


def test_a_run_that_times_out_exits_2_and_says_why(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    out = procs.run("up", *OPEN_1, "--run-dir", str(d), "--listen", endpoint, "--timeout", "1")
    assert out.returncode == 2, out.stdout
    s = _summary(d)
    assert s["success"] is False and s["outcome"] == "no_success" and s["exit_code"] == 2
    assert "timed out" in s["reason"] and "did not arrive" in s["reason"]


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_an_interrupted_run_exits_130_with_every_child_stopped(procs, endpoint, tmp_path, sig):
    d = tmp_path / "run"
    scenario = tmp_path / "long.toml"  # 400 m: far longer than the test waits
    scenario.write_text('name = "long"\naltitude = 3.0\nstarts = [[0.0, 0.0]]\ngoal_offset = [400.0, 0.0]\n')
    up = procs.swarm("up", "--n", "1", "--scenario", str(scenario), "--planner", "straight",
                     "--run-dir", str(d), "--listen", endpoint, log=tmp_path / "up.log")
    assert wait_until(lambda: (d / "ticks.jsonl").exists() and (d / "ticks.jsonl").stat().st_size > 0, 120), \
        (tmp_path / "up.log").read_text()
    children = [p["pid"] for p in json.loads((d / "processes.json").read_text())["processes"][1:]]
    os.kill(up.pid, sig)  # the supervisor alone, as a terminal's Ctrl-C or a service manager would
    assert up.wait(120) == 130, (tmp_path / "up.log").read_text()
    s = _summary(d)
    assert s["outcome"] == "interrupted" and s["exit_code"] == 130 and s["interrupted"] is True
    assert s["ticks"] == len(read_ticks(d)) > 0
    from conftest import pid_alive

    assert not any(pid_alive(p) for p in children)


def test_without_until_done_the_run_flies_to_the_time_limit(procs, endpoint, tmp_path):
    from swarm.core import scenario
    from swarm.core.config import WorldParams
    from swarm.runtime.evaluator import max_ticks_for

    d = tmp_path / "run"
    out = procs.run("up", *OPEN_1, "--run-dir", str(d), "--listen", endpoint, "--no-until-done",
                    "--set", "time_limit_factor=1.5")
    assert out.returncode == 0, out.stdout
    limit = max_ticks_for(scenario.load("open", 1), WorldParams(time_limit_factor=1.5))
    assert _summary(d)["ticks"] == limit + 1  # every tick to the limit, then the final state
    default = tmp_path / "default"
    assert procs.run("up", *OPEN_1, "--run-dir", str(default), "--listen", endpoint).returncode == 0
    assert _summary(default)["ticks"] < limit  # --until-done by default: it ends on arrival
