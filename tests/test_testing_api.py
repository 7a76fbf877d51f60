"""swarm.testing and its pytest plugin, used as a user would: from a test file outside the
project's tree, against real swarms."""

from __future__ import annotations

import socket
import statistics
import subprocess
import sys
import textwrap
import time

import pytest
from conftest import pid_alive

from swarm.core.errors import ConfigError, RunError, WaitTimeout
from swarm.testing import Swarm, up_args

pytestmark = pytest.mark.slow


def test_keywords_become_swarm_up_flags_and_unknown_ones_are_named():
    assert up_args({"restart": "on-failure", "until_done": False, "set": {"k_rep": 300}, "listen": ["a", "b"]}) == [
        "--restart", "on-failure", "--no-until-done", "--set", "k_rep=300", "--listen", "a", "--listen", "b"]
    with pytest.raises(ConfigError, match="warp_speed"):
        up_args({"warp_speed": 9})


def _port_free(endpoint: str) -> bool:
    """Whether a new router could listen there (as servers do, past closed connections' TIME_WAIT)."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, int(port)))
        except OSError:
            return False
    return True


def test_leaving_the_block_by_an_exception_stops_every_process_and_frees_the_port(tmp_path):
    s = Swarm(n=2, scenario="open", planner="straight", until_done=False, run_dir=tmp_path / "run")
    with pytest.raises(KeyError), s:
        s.wait_tick(5, timeout=120)
        table = s.ps()
        assert [p["name"] for p in table] == ["supervisor", "router", "world", "uav-0", "uav-1"]
        assert all(p["state"] == "running" for p in table)
        pids = [p["pid"] for p in table]
        raise KeyError("the test failed here")
    assert not any(pid_alive(p) for p in pids)
    assert _port_free(s.endpoint)
    assert s.returncode == 130 and s.summary()["outcome"] == "interrupted"
    assert "supervisor.log" in {p.name for p in (tmp_path / "run" / "logs").iterdir()}


def test_waits_that_cannot_be_met_are_one_line_errors(tmp_path):
    with Swarm(n=1, scenario="open", planner="straight", run_dir=tmp_path / "run") as s:
        with pytest.raises(WaitTimeout, match="no a 'collision' event"):
            s.wait_event("collision", timeout=1.0)
        with pytest.raises(ConfigError, match="no process 'uav-7'"):
            s.kill("uav-7")
        with pytest.raises(RunError, match="ended"):
            s.wait_tick(10**6, timeout=300)  # the run ends first
        assert s.wait_done(timeout=60)["success"] is True
    with pytest.raises(RunError, match="out of range"):
        with Swarm(n=99, run_dir=tmp_path / "bad"):
            pass


def test_runtime_chaos_kills_by_simulated_time(tmp_path):
    long = tmp_path / "long.toml"
    long.write_text('name = "long"\naltitude = 3.0\nstarts = [[0.0, 0.0], [-3.4641016151377544, 2.0]]\n'
                    'goal_offset = [150.0, 0.0]\n')
    with Swarm(n=2, scenario=long, planner="straight", run_dir=tmp_path / "run") as s:
        at = s.wait_tick(20, timeout=120)
        s.chaos("kill uav-*:at=2s", seed=1)
        lost = s.wait_event("lost", timeout=60)
        assert lost.tick >= at.tick + 20  # 2 s of simulated time after the rule was given
        s.stop()
    assert len([e for e in s.events() if e.kind == "lost"]) == 1


@pytest.mark.slow
def test_fifty_injections_fit_in_one_lockstep_run_and_an_ended_run_says_so(tmp_path):
    """One injector per swarm: a user's loop of 50 calls after tick 20 all land inside the run
    (each refused by the world and counted); once the run has ended, a call says so."""
    with Swarm(n=5, scenario="paper", run_dir=tmp_path / "run") as s:
        s.wait_tick(20, timeout=120)
        took = []
        for _ in range(50):
            t0 = time.monotonic()
            assert s.inject("cmd", uav=0, payload=b"\x00garbage") == 1
            took.append(time.monotonic() - t0)
        at = len(s.ticks())
        print(f"inject: first call {took[0] * 1e3:.0f} ms, then median {statistics.median(took[1:]) * 1e3:.1f} ms, "
              f"max {max(took[1:]) * 1e3:.1f} ms; the run was at tick {at}")
        summary = s.wait_done(timeout=300)
        assert summary["success"] and summary["rejected_by_reason"]["not_msgpack"] == 50
        with pytest.raises(RunError, match=rf"^run {s.run_id} ended at tick \d+: success \(.*\); cannot inject now"):
            s.inject("cmd", uav=0, payload=b"x")
        with pytest.raises(RunError, match="ended at tick"):
            s.kill("uav-1")


@pytest.mark.slow
def test_hold_stops_a_lockstep_run_at_an_exact_tick_and_resume_goes_on(tmp_path):
    with Swarm(n=3, scenario="open", planner="straight", run_dir=tmp_path / "run") as s:
        s.wait_tick(5, timeout=120)
        s.resume()  # nothing is held: this only starts the injector
        at = len(s.ticks()) + 40  # far enough ahead for the request to get there first
        last = s.hold(at)
        assert last.tick == at - 1 and len(s.ticks()) == at
        time.sleep(12.0)  # longer than the supervisor's frozen-world limit: a held world is alive
        assert len(s.ticks()) == at and s.returncode is None
        s.kill("uav-2")  # acting at the exact tick
        time.sleep(3.0)  # 6 x the world's confirm_s: its token's loss is judged before the tick
        with pytest.raises(RunError, match=rf"cannot be held before tick 3: too late: at tick {at}"):
            s.hold(3)
        assert len(s.ticks()) == at  # still held
        s.resume()
        lost = s.wait_event("lost", uav=2, timeout=60)
        assert lost.tick == at  # the world saw it at once on resuming
        summary = s.wait_done(timeout=300)
    assert summary["lost"] == [2] and summary["arrived"] == [0, 1]


USER_TEST = '''
from swarm.core.messages import Command, Header


def test_kill_freeze_and_flood(swarm, swarm_evaluator, tmp_path):
    s = swarm(n=2, scenario="open", planner="straight", restart="on-failure", until_done=False)
    s.wait_tick(10, timeout=120)
    s.inject("cmd", uav=0, payload=b"garbage", count=20)
    s.kill("uav-1", signal="STOP")
    s.wait_event("lost", uav=1, timeout=30)
    s.kill("uav-1", signal="CONT")
    s.wait_event("restarted", uav=1, timeout=60)
    s.kill("uav-0")
    s.wait_event("restarted", uav=0, timeout=120)
    summary = s.stop()
    assert summary["rejected_by_reason"]["not_msgpack"] >= 20
    assert summary["collisions"] == {"obstacle": 0, "uav": 0}
    first = s.ticks()[:8]
    assert [[u.pos for u in r.uav] for r in first] == [[u.pos for u in r.uav] for r in swarm_evaluator(s).rows[:8]]


def test_a_failing_test_reports_its_run(swarm):
    s = swarm(n=1, scenario="open", planner="straight")
    s.wait_done(timeout=120)
    assert False, "deliberately"
'''


def test_a_test_file_outside_the_project_uses_the_plugin(tmp_path):
    (tmp_path / "test_user.py").write_text(textwrap.dedent(USER_TEST))
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_user.py"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=900)
    text = out.stdout + out.stderr
    assert "1 failed, 1 passed" in text, text[-4000:]
    report = text[text.index("swarm runs"):]
    assert "run0" in report and '"outcome": "success"' in report and "--- world" in report
    assert "deliberately" in text
