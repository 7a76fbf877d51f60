"""Faults with real processes and real signals: killed and frozen agents, a killed world, a
killed supervisor, and bad input on every key the runtime listens to."""

from __future__ import annotations

import json
import math
import os
import signal
import sys
import time
from pathlib import Path

import pytest
from conftest import pid_alive, wait_until

from agents.plugins import params_type
from swarm.core import run_config
from swarm.core.record import META_FILE, read_ticks
from swarm.runtime.evaluator import of_config, simulate
from swarm.runtime.runs import proc_state

pytestmark = pytest.mark.slow


def _summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def _events(run_dir: Path, kind: str) -> list[tuple[int, int]]:
    return [(r.tick, e.uav_id) for r in read_ticks(run_dir) for e in r.events if e.kind == kind]


def _rows_so_far(run_dir: Path) -> int:
    try:
        with open(run_dir / "ticks.jsonl") as f:
            return sum(1 for _ in f)
    except OSError:
        return 0


def test_killed_agent_without_restart_is_lost_and_the_others_arrive(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    out = procs.run("up", "--n", "5", "--until-done", "--run-dir", str(d), "--listen", endpoint,
                    "--chaos", "kill uav-1:at=3s", "--restart", "never")
    assert out.returncode == 2, out.stdout  # ended, without success
    s = _summary(d)
    assert s["outcome"] == "no_success" and "lost UAVs [1]" in s["reason"]
    assert s["lost"] == [1]
    assert s["arrived"] == [0, 2, 3, 4]
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["success"] is False  # not every UAV arrived: reported, not hidden
    lost = _events(d, "lost")
    assert [u for _, u in lost] == [1]
    # the dead body brakes to a hover where it was and stays in the record
    rows = read_ticks(d)
    held = [r.uav[1].pos for r in rows if r.tick > lost[0][0]]
    settled = held[30:]  # 3 s: braked from cruise to a hover
    assert settled and max(math.dist(p, settled[0]) for p in settled) < 0.05, settled
    assert math.dist(held[0], settled[0]) < 2.0  # braked where it was, not flown on
    # the others never came nearer the held body than two radii
    for r in rows[lost[0][0]:]:
        for u in r.uav:
            if u.id != 1:
                assert math.dist(u.pos, r.uav[1].pos) > 0.6
    uav1 = next(p for p in s["processes"] if p["name"] == "uav-1")
    assert uav1["exit_code"] == -signal.SIGKILL and uav1["restarts"] == 0


def test_killed_agent_with_on_failure_restarts_and_all_arrive(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    out = procs.run("up", "--n", "5", "--until-done", "--run-dir", str(d), "--listen", endpoint,
                    "--chaos", "kill uav-3:at=3s", "--restart", "on-failure")
    assert out.returncode == 0, out.stdout
    s = _summary(d)
    assert s["success"] is True, s
    assert s["arrived"] == [0, 1, 2, 3, 4] and s["lost"] == []
    assert [u for _, u in _events(d, "lost")] == [3]
    assert [u for _, u in _events(d, "restarted")] == [3]
    uav3 = next(p for p in s["processes"] if p["name"] == "uav-3")
    assert uav3["restarts"] == 1
    assert "exited with -9, restarts so far 0, now restarting" in out.stdout
    assert "uav-3: restarted as pid" in out.stdout and "restarts so far 1" in out.stdout


def test_a_frozen_agent_is_detected_after_its_lease_and_rejoins_when_woken(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    # 200 m: the others are still flying after the freeze and the 80 ticks below however busy the
    # machine (the paper's 45 m ended first under load)
    scenario = tmp_path / "long.toml"
    scenario.write_text('name = "long"\naltitude = 3.0\nstarts = [[0.0, 0.0], [-3.4641016151377544, 2.0], '
                        '[-3.4641016151377544, -2.0]]\ngoal_offset = [200.0, 0.0]\n')
    up = procs.swarm("up", "--n", "3", "--scenario", str(scenario), "--planner", "straight",
                     "--run-dir", str(d), "--listen", endpoint, "--run", "frozen", log=tmp_path / "up.log")
    assert wait_until(lambda: _rows_so_far(d) > 20, 120), (tmp_path / "up.log").read_text()
    pid = next(p["pid"] for p in json.loads((d / "processes.json").read_text())["processes"] if p["name"] == "uav-2")
    assert procs.run("kill", "uav-2", "--signal", "STOP", "--run", "frozen", timeout=60).returncode == 0
    assert wait_until(lambda: proc_state(pid) == "stopped", 10)
    t0 = time.monotonic()  # at most the few ms since the signal landed
    seen = wait_until(lambda: any(e.kind == "lost" and e.uav_id == 2
                                  for r in read_ticks(d) for e in r.events), 30, step_s=0.02)
    detect_s = time.monotonic() - t0
    assert seen, (tmp_path / "up.log").read_text()
    # the lease is 1 s (declared dead after about 0.75 s quiet); 5x that is the loaded-machine bound
    assert detect_s < 5.0, detect_s
    ps = procs.run("ps", "--run", "frozen", "--json", "-", timeout=60)
    assert {p["name"]: p for p in json.loads(ps.stdout)["processes"]}["uav-2"]["state"] == "stopped"
    # let the world run far ahead of the frozen agent (more than its future-tick limit), then wake it
    lost_tick = next(t for t, u in _events(d, "lost") if u == 2)
    assert wait_until(lambda: _rows_so_far(d) > lost_tick + 80, 120)
    assert not _events(d, "arrival"), "the run must outlast the freeze"
    os.killpg(pid, signal.SIGCONT)
    assert up.wait(300) == 0, (tmp_path / "up.log").read_text()[-3000:]
    s = _summary(d)
    assert s["success"] is True and s["arrived"] == [0, 1, 2], s  # it rejoined and flew on
    assert [u for _, u in _events(d, "restarted")] == [2]


def test_a_killed_world_resumes_from_its_checkpoint_without_gap_or_duplicate(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    out = procs.run("up", "--n", "3", "--until-done", "--run-dir", str(d), "--listen", endpoint,
                    "--chaos", "kill world:at=5s", "--restart", "on-failure")
    assert out.returncode == 0, out.stdout
    s = _summary(d)
    world = next(p for p in s["processes"] if p["name"] == "world")
    assert world["restarts"] == 1
    ticks = [r.tick for r in read_ticks(d)]
    assert ticks == list(range(len(ticks))), "the record has a gap or a duplicated tick"
    assert s["success"] is True and s["arrived"] == [0, 1, 2]
    assert "resumed from checkpoint" in (d / "logs" / "world.log").read_text()


def test_children_exit_by_themselves_when_the_supervisor_is_killed(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    up = procs.swarm("up", "--n", "3", "--run-dir", str(d), "--listen", endpoint, log=tmp_path / "up.log")
    assert wait_until(lambda: _rows_so_far(d) > 5, 60), (tmp_path / "up.log").read_text()
    children = [p["pid"] for p in json.loads((d / "processes.json").read_text())["processes"][1:]]
    assert len(children) == 5  # the router, the world and three agents
    os.kill(up.pid, signal.SIGKILL)  # the supervisor alone, not its group
    t0 = time.monotonic()
    gone = wait_until(lambda: not any(pid_alive(p) for p in children), 15)
    assert gone, [p for p in children if pid_alive(p)]
    assert time.monotonic() - t0 < 10


def _inject(procs, run: str, endpoint: str, key: str, uav: int, rate: float, duration: float, cred: Path):
    """An injector logged in with the run's own credentials: the worst case, past the router's
    access control (without them it is refused, tests/test_auth.py)."""
    return procs.start([sys.executable, "-m", "tools.inject", "--run", run, "--connect", endpoint,
                        "--key", key, "--id", str(uav), "--rate", str(rate), "--duration", str(duration)],
                       env={"SWARM_AUTH_FILE": str(cred)})


def test_bad_input_on_every_key_is_refused_counted_and_never_applied(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    up = procs.swarm("up", "--n", "3", "--until-done", "--run-dir", str(d), "--listen", endpoint,
                     "--run", "fuzzed", log=tmp_path / "up.log")
    assert wait_until(lambda: _rows_so_far(d) > 3, 60), (tmp_path / "up.log").read_text()
    cred = d / "auth" / "swarm.cred"
    injectors = [_inject(procs, "fuzzed", endpoint, "cmd", 0, 10000, 2.0, cred)]  # a 10 kHz flood
    injectors += [_inject(procs, "fuzzed", endpoint, key, 1, 300, 2.0, cred) for key in ("state", "camera", "nbr", "tick")]
    for p in injectors:
        assert p.wait(60) == 0, p.stdout.read().decode()
    assert up.wait(180) == 0, (tmp_path / "up.log").read_text()
    s = _summary(d)
    assert s["success"] is True and s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["rejected_messages"] > 1000
    world = json.loads((d / "world.json").read_text())
    for reason in ("not_msgpack", "wrong_type", "non_finite", "too_large", "id_mismatch", "wrong_run", "wrong_sender"):
        assert world["rejected_by_reason"].get(reason, 0) > 0, (reason, world["rejected_by_reason"])
    assert sum(world["rejected_by_agents"].values()) > 0
    # never applied: every command the world applied came from the agent's own stream
    for r in read_ticks(d):
        for u in r.uav:
            assert u.cmd != (2.0, 2.0) or u.id != 0
    # lockstep stays exact under the flood: the record is the untouched run's to the last bit
    untouched = simulate(*of_config(run_config.decode((d / META_FILE).read_bytes(), "meta.json", params_type)))
    assert [[u.pos for u in r.uav] for r in read_ticks(d)] == [[u.pos for u in r.uav] for r in untouched]
    # logged once per key and reason, not per sample
    log = (d / "logs" / "world.log").read_text()
    assert log.count("rejected message on swarm/fuzzed/uav/0/cmd: not_msgpack") == 1
