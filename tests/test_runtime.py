"""The real runtime end to end: a Zenoh router in the supervisor, a world server and agent
processes on a free loopback port."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest
from conftest import pid_alive

from swarm.core.record import read_ticks

pytestmark = pytest.mark.slow


def _summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def _up(procs, endpoint, run_dir, *extra, n=3, planner="straight", scenario="open"):
    return procs.run("up", "--n", str(n), "--until-done", "--planner", planner, "--scenario", scenario,
                     "--run-dir", str(run_dir), "--listen", endpoint, *extra)


def test_swarm_up_flies_the_open_scenario_with_real_processes(procs, endpoint, tmp_path):
    out = _up(procs, endpoint, tmp_path / "run", n=5)
    assert out.returncode == 0, out.stdout
    s = _summary(tmp_path / "run")
    assert s["success"] is True
    assert s["arrived"] == [0, 1, 2, 3, 4]
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    names = [p["name"] for p in s["processes"]]
    assert names == ["supervisor", "router", "world", "uav-0", "uav-1", "uav-2", "uav-3", "uav-4"]
    pids = [p["pid"] for p in s["processes"]]
    assert len(set(pids)) == 8
    assert all(not pid_alive(p) for p in pids[1:]), "a child outlived swarm up"
    assert all(p["exit_code"] == 0 for p in s["processes"][1:]), s["processes"]
    for key in ("run_id", "scenario", "planner", "clock", "n", "min_separation_m", "min_clearance_m",
                "path_length_m", "heading_changes", "ticks", "sim_time_s", "wall_time_s", "rejected_messages"):
        assert key in s
    # every tick is in the record, in order, and the per-process logs exist
    rows = read_ticks(tmp_path / "run")
    assert [r.tick for r in rows] == list(range(len(rows)))
    assert len(rows) == s["ticks"]
    assert {p.name for p in (tmp_path / "run" / "logs").iterdir()} == {f"{n}.log" for n in names[1:]}
    # path length: each UAV flies its 45 m
    for length in s["path_length_m"]["per_uav"].values():
        assert 44.4 < length < 45.1


def test_two_lockstep_runs_with_the_same_seed_give_identical_trajectories(procs, tmp_path):
    from conftest import free_port

    runs = []
    for k in range(2):
        d = tmp_path / f"run{k}"
        out = _up(procs, f"tcp/127.0.0.1:{free_port()}", d, "--seed", "7", n=3, planner="oapf", scenario="paper")
        assert out.returncode == 0, out.stdout
        runs.append(read_ticks(d))
    a, b = runs
    assert len(a) == len(b) > 100
    for ra, rb in zip(a, b):
        assert [(u.pos, u.vel, u.cmd) for u in ra.uav] == [(u.pos, u.vel, u.cmd) for u in rb.uav], ra.tick


def test_two_runs_sharing_one_router_do_not_cross(procs, endpoint, tmp_path):
    """The run id is in every key: a second run, started by hand on the first run's router,
    changes nothing in the first, and each run's record is what the evaluator computes alone."""
    import sys

    from conftest import wait_until

    from swarm.core import run_config
    from swarm.runtime.evaluator import of_config, simulate

    alpha, beta = tmp_path / "alpha", tmp_path / "beta"
    up = procs.swarm("up", "--n", "2", "--planner", "straight", "--scenario", "open", "--run", "alpha",
                     "--run-dir", str(alpha), "--listen", endpoint, "--set", "time_limit_factor=6", "--no-until-done",
                     log=tmp_path / "alpha.log")
    assert wait_until(lambda: (alpha / "ticks.jsonl").exists(), 60), (tmp_path / "alpha.log").read_text()
    cli = [sys.executable, "-m", "swarm"]
    login = {"SWARM_AUTH_FILE": str(alpha / "auth" / "swarm.cred")}  # the router wants alpha's credentials
    world = procs.start([*cli, "world", "--run", "beta", "--connect", endpoint, "--scenario", "open", "--n", "1",
                         "--planner", "straight", "--run-dir", str(beta)], log=tmp_path / "beta-world.log", env=login)
    agent = procs.start([*cli, "agent", "--run", "beta", "--id", "0", "--connect", endpoint],
                        log=tmp_path / "beta-agent.log", env=login)
    assert world.wait(120) == 0, (tmp_path / "beta-world.log").read_text()
    assert agent.wait(60) == 0, (tmp_path / "beta-agent.log").read_text()  # it ends with its run
    assert up.poll() is None, "alpha ended before beta: the runs did not overlap"
    assert up.wait(120) == 0, (tmp_path / "alpha.log").read_text()
    # a world started by hand writes the summary too
    beta_summary = _summary(beta)
    assert beta_summary["success"] is True and beta_summary["outcome"] == "success"
    assert beta_summary["run_id"] == "beta" and beta_summary["ticks"] == len(read_ticks(beta))

    def positions(rows):
        return [[u.pos for u in r.uav] for r in rows]

    # each alone, with the command line's defaults
    alone_alpha, _, _ = run_config.build("open", 2, planner="straight", sets=["time_limit_factor=6"])
    alone_beta, _, _ = run_config.build("open", 1, planner="straight")
    solo_alpha = simulate(*of_config(alone_alpha, until_done=False))
    solo_beta = simulate(*of_config(alone_beta))
    assert positions(read_ticks(alpha)) == positions(solo_alpha)
    assert positions(read_ticks(beta)) == positions(solo_beta)
    assert _summary(alpha)["rejected_messages"] == 0  # beta's samples never reached alpha's subscribers


@pytest.mark.parametrize("args,needle", [
    (["--n", "0"], "--n 0 is out of range"),
    (["--n", "51"], "--n 51 is out of range"),
    (["--planner", "warp"], "unknown planner 'warp'"),
    (["--scenario", "/no/such.toml"], "neither a built-in"),
    (["--clock", "sundial"], "'sundial' is not one of 'lockstep', 'realtime'"),
    (["--set", "k_rep"], "name=value"),
    (["--set", "warp=9"], "no such parameter"),
    (["--listen", "tcp/not an endpoint"], "Zenoh"),
])
def test_bad_input_gets_one_line_and_exit_1(procs, tmp_path, args, needle):
    out = procs.run("up", "--run-dir", str(tmp_path / "r"), *args, timeout=60)
    assert out.returncode == 1, out.stdout
    lines = [line for line in out.stdout.strip().splitlines() if line.strip()]
    assert len(lines) == 1, out.stdout
    assert needle in lines[0] and "Traceback" not in out.stdout


def test_invalid_scenario_file_is_named(procs, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\nstarts = [[0.0, 0.0]]\ngoal_offset = [5.0, 0.0]\n[[obstacles]]\nshape = 'cone'\nx = 1.0\ny = 9.0\n")
    out = procs.run("up", "--scenario", str(bad), "--run-dir", str(tmp_path / "r"), timeout=60)
    assert out.returncode == 1
    assert "bad.toml" in out.stdout and "cone" in out.stdout and "Traceback" not in out.stdout


def test_a_port_in_use_is_refused_with_the_fix(procs, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        out = procs.run("up", "--n", "1", "--listen", f"tcp/127.0.0.1:{port}",
                        "--run-dir", str(tmp_path / "r"), timeout=60)
    assert out.returncode == 1, out.stdout
    assert "port is in use" in out.stdout and "Traceback" not in out.stdout
    assert not (tmp_path / "r" / "processes.json").exists() or all(
        not pid_alive(p["pid"]) for p in json.loads((tmp_path / "r" / "processes.json").read_text())["processes"][1:])


def test_realtime_clock_steps_at_the_control_rate_and_a_stale_agent_brakes(procs, endpoint, tmp_path):
    import os
    import signal
    import time

    from conftest import wait_until

    d = tmp_path / "run"
    up = procs.swarm("up", "--n", "2", "--until-done", "--clock", "realtime", "--planner", "straight",
                     "--scenario", "open", "--run-dir", str(d), "--listen", endpoint, log=tmp_path / "up.log")

    def rows() -> int:
        try:
            return len(read_ticks(d))
        except OSError:
            return 0

    assert wait_until(lambda: rows() > 30, 60), (tmp_path / "up.log").read_text()
    t0, r0 = time.monotonic(), rows()
    time.sleep(3.0)
    rate_hz = (rows() - r0) / (time.monotonic() - t0)
    # never faster than 10 Hz of wall time (lockstep runs this scenario at over 50 Hz); on a
    # loaded machine it may fall behind, so the lower bound is loose
    assert 2.0 < rate_hz < 10.5, rate_hz
    pid = next(p["pid"] for p in json.loads((d / "processes.json").read_text())["processes"] if p["name"] == "uav-1")
    os.killpg(pid, signal.SIGSTOP)
    stopped_at = rows()
    assert wait_until(lambda: any(e.kind == "lost" for r in read_ticks(d) for e in r.events), 10)
    os.killpg(pid, signal.SIGCONT)
    code = up.wait(120)
    after = [r for r in read_ticks(d) if r.tick >= stopped_at]
    lost_tick = next(r.tick for r in after if any(e.kind == "lost" for e in r.events))
    speeds = [(r.uav[1].vel[0] ** 2 + r.uav[1].vel[1] ** 2) ** 0.5 for r in after if r.tick <= lost_tick]
    cmds = [r.uav[1].cmd for r in after if r.tick <= lost_tick]
    assert cmds[-1] is None  # stale: no command applied
    assert speeds[0] > 1.5 and min(speeds) < 0.5, speeds  # it braked before it was declared lost
    s = _summary(d)
    assert code == (0 if s["success"] else 2), (code, s["reason"])
    assert s["clock"] == "realtime" and 0 in s["arrived"]
    # resumed by SIGCONT, the agent's session comes back: it rejoins, is commanded again, and
    # flies on to its slot instead of staying lost
    rows_after = read_ticks(d)
    back = [r.tick for r in rows_after if any(e.kind == "restarted" and e.uav_id == 1 for e in r.events)]
    assert back and back[0] > lost_tick, (lost_tick, back)
    assert any(r.uav[1].cmd is not None for r in rows_after if r.tick > back[0])
    assert 1 in s["arrived"] and 1 not in s["lost"], (s["arrived"], s["lost"])


def test_a_seeded_random_layout_reaches_the_world_and_its_observers(procs, endpoint, tmp_path):
    from swarm.core import scenario

    out = _up(procs, endpoint, tmp_path / "run", "--seed", "5", n=3, planner="oapf", scenario="random-4")
    s = _summary(tmp_path / "run")
    assert out.returncode == (0 if s["success"] else 2), out.stdout
    assert s["scenario"] == "random-4-s5" and s["seed"] == 5
    # the world's own PyBullet clearance agrees with the seeded layout's geometry
    from swarm.analysis.metrics import min_clearance_m, trajectories

    world = json.loads((tmp_path / "run" / "world.json").read_text())
    seeded = scenario.load("random-4", 3, 5).obstacles
    other = scenario.load("random-4", 3, 6).obstacles
    traj = trajectories(read_ticks(tmp_path / "run"))
    assert world["min_clearance_m"] == pytest.approx(min_clearance_m(traj, seeded), abs=1e-3)
    assert world["min_clearance_m"] != pytest.approx(min_clearance_m(traj, other), abs=1e-3)
