"""`swarm ls`, `swarm logs` and `swarm stop` on a real run: listed live and then ended with its
outcome, its logs printed, stopped as Ctrl-C would stop it."""

from __future__ import annotations

import json

import pytest
from conftest import wait_until

pytestmark = pytest.mark.slow


def test_ls_logs_and_stop_a_live_run(procs, endpoint, tmp_path):
    runs = tmp_path / "runs"
    up = procs.swarm("up", "--n", "2", "--scenario", "open", "--planner", "straight", "--no-until-done",
                     "--run", "lsrun", "--run-dir", str(runs / "lsrun"), "--listen", endpoint, log=tmp_path / "up.log")
    assert wait_until(lambda: (runs / "lsrun" / "ticks.jsonl").exists() or up.poll() is not None, 120), \
        (tmp_path / "up.log").read_text()
    listed = json.loads(procs.run("ls", "--runs-dir", str(runs), "--json").stdout)
    assert [(r["run_id"], r["state"], r["planner"], r["n"]) for r in listed] == [("lsrun", "running", "straight", 2)]
    names = procs.run("logs", "lsrun", "--runs-dir", str(runs)).stdout
    assert {"world", "router", "uav-0", "uav-1"} <= {ln.split("\t")[0] for ln in names.splitlines()}, names
    bad = procs.run("logs", "lsrun", "uav-7", "--runs-dir", str(runs))
    assert bad.returncode == 1 and bad.stdout.startswith("error: run lsrun has no log of 'uav-7'; choose one of")
    stopped = procs.run("stop", "lsrun", timeout=180)
    assert stopped.returncode == 0, stopped.stdout
    assert up.wait(60) == 130
    agent = procs.run("logs", "lsrun", "uav-0", "--runs-dir", str(runs))
    assert agent.returncode == 0 and agent.stdout == (runs / "lsrun" / "logs" / "uav-0.log").read_text()
    assert "run configuration from the world: planner straight" in agent.stdout
    listed = json.loads(procs.run("ls", "--runs-dir", str(runs), "--json").stdout)
    assert [(r["state"], r["outcome"]) for r in listed] == [("ended", "interrupted")]
    again = procs.run("stop", "lsrun")
    assert again.returncode == 1 and again.stdout.startswith("error: no running swarm with run id 'lsrun'")
