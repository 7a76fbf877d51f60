"""One swarm across hosts: `swarm up --agents` on one, `swarm join` on the other, one Zenoh router
per host. For real: two network namespaces joined by a veth pair, a relay adding 10 ms each way
on the link, authentication and access control on; the lockstep record equals the in-process
evaluator's. The agents of both hosts fly the host's configuration (here `--safety off` and a
margin of its own), which its world serves; a joining host that says otherwise is refused."""

from __future__ import annotations

import json
import math
import sys

import pytest
from conftest import ROOT, free_port, wait_until
from test_remote_attach import in_ns, two_hosts  # noqa: F401  (a fixture)

from swarm.core import run_config
from swarm.core.errors import ConfigError
from swarm.core.record import read_ticks
from swarm.runtime.evaluator import of_config, simulate
from swarm.runtime.join import format_ids, parse_ids


def test_agent_ids_take_ranges_and_lists():
    assert parse_ids("0-2,7") == (0, 1, 2, 7)
    assert parse_ids("5, 3-4,3") == (3, 4, 5)
    assert format_ids((0, 1, 2, 7, 9, 10)) == "0-2,7,9-10"
    for bad in ("", "a", "3-1", "0-50", "-1", "2-x"):
        with pytest.raises(ConfigError, match="--agents"):
            parse_ids(bad)


def test_join_without_a_router_fails_with_one_line(procs):
    out = procs.run("join", "--connect", f"tcp/127.0.0.1:{free_port()}", "--run", "nobody", "--agents", "0-1",
                    "--join-timeout", "2", timeout=60)
    assert out.returncode == 1
    assert out.stdout.startswith("error: cannot join run nobody") and "Traceback" not in out.stdout
    assert len(out.stdout.strip().splitlines()) <= 3  # one line, wrapped at most


def test_up_refuses_agents_beyond_n(procs):
    out = procs.run("up", "--n", "3", "--agents", "0-3", timeout=60)
    assert out.returncode == 1 and "--agents 0-3: UAV 3 does not exist with --n 3" in out.stdout


N, HERE, THERE = 6, "0-2", "3-5"
PLANNER = "oapf"
M_SAFE_M = 0.9  # neither safety mode's default
DELAY_MS = 10.0


@pytest.mark.slow
@pytest.mark.netns
def test_two_hosts_fly_one_swarm_bit_exact(procs, tmp_path, two_hosts):  # noqa: F811
    ns, addr = two_hosts
    run = "twohosts"
    py = sys.executable
    home = tmp_path / "home"
    home.mkdir()
    env = {"HOME": str(home)}
    router = f"tcp/{addr['r']}:7447"
    # host B reaches A's router only through the relay, which delays both directions
    relay_port = free_port()
    relay = procs.start(in_ns(ns["o"], py, str(ROOT / "tests" / "tcp_delay.py"), "127.0.0.1", str(relay_port),
                              addr["r"], "7447", str(DELAY_MS)), log=tmp_path / "relay.log")
    assert wait_until(lambda: "ready" in (tmp_path / "relay.log").read_text() or relay.poll() is not None, 30)

    up = procs.start(in_ns(ns["r"], py, "-m", "swarm", "up", "--n", str(N), "--agents", HERE, "--until-done",
                           "--planner", PLANNER, "--safety", "off", "--set", f"m_safe_m={M_SAFE_M}",
                           "--scenario", "open", "--run", run, "--listen", router,
                           "--run-dir", str(tmp_path / "a"), "--join-timeout", "120"),
                     log=tmp_path / "a.log", env=env)
    cred = tmp_path / "a" / "auth" / "join-remote.cred"  # the one slot of --agents without --hosts
    assert wait_until(lambda: "swarm join" in (tmp_path / "a.log").read_text() or up.poll() is not None, 120), \
        (tmp_path / "a.log").read_text()
    assert up.poll() is None and cred.exists(), (tmp_path / "a.log").read_text()[-3000:]
    a_log = (tmp_path / "a.log").read_text()
    assert f"swarm join --connect {router} --run {run} --agents {THERE} --auth-file join-remote.cred" in a_log

    # a wrong login is refused with one line; the right one joins and ends with the run
    bad = tmp_path / "bad.cred"
    bad.write_text("agent:wrong\n")
    refused = procs.start(in_ns(ns["o"], py, "-m", "swarm", "join", "--connect", f"tcp/127.0.0.1:{relay_port}",
                                "--run", run, "--agents", THERE, "--auth-file", str(bad), "--join-timeout", "5",
                                "--run-dir", str(tmp_path / "refused")), log=tmp_path / "refused.log", env=env)
    assert refused.wait(60) == 1
    assert "error: cannot join run twohosts" in (tmp_path / "refused.log").read_text()
    beyond = procs.start(in_ns(ns["o"], py, "-m", "swarm", "join", "--connect", f"tcp/127.0.0.1:{relay_port}",
                               "--run", run, "--agents", "3-6", "--auth-file", str(cred), "--join-timeout", "20",
                               "--run-dir", str(tmp_path / "beyond")), log=tmp_path / "beyond.log", env=env)
    assert beyond.wait(60) == 1
    assert f"error: --agents 3-6: run {run} has {N} UAVs" in (tmp_path / "beyond.log").read_text()
    mine = procs.start(in_ns(ns["o"], py, "-m", "swarm", "join", "--connect", f"tcp/127.0.0.1:{relay_port}",
                             "--run", run, "--agents", "2-3", "--auth-file", str(cred), "--join-timeout", "20",
                             "--run-dir", str(tmp_path / "mine")), log=tmp_path / "mine.log", env=env)
    assert mine.wait(60) == 1  # UAV 2 is host A's: this host's login may not fly it
    assert "error: --agents 2-3: host remote's login" in (tmp_path / "mine.log").read_text()
    clash = procs.start(in_ns(ns["o"], py, "-m", "swarm", "join", "--connect", f"tcp/127.0.0.1:{relay_port}",
                              "--run", run, "--agents", THERE, "--auth-file", str(cred), "--safety", "cbf",
                              "--join-timeout", "20", "--run-dir", str(tmp_path / "clash")),
                        log=tmp_path / "clash.log", env=env)
    assert clash.wait(60) == 1
    clash_log = (tmp_path / "clash.log").read_text()
    assert f"error: --safety cbf (the run's: off): run {run} flies its own configuration" in clash_log, clash_log
    assert not (tmp_path / "clash" / "logs" / "uav-3.log").exists()  # refused before any agent started
    join = procs.start(in_ns(ns["o"], py, "-m", "swarm", "join", "--connect", f"tcp/127.0.0.1:{relay_port}",
                             "--run", run, "--agents", THERE, "--auth-file", str(cred),
                             "--run-dir", str(tmp_path / "b"), private_shm=True),
                       log=tmp_path / "b.log", env=env)
    assert up.wait(300) == 0, (tmp_path / "a.log").read_text()[-3000:]
    assert join.wait(60) == 0, (tmp_path / "b.log").read_text()[-3000:]
    assert "is done" in (tmp_path / "b.log").read_text()

    summary = json.loads((tmp_path / "a" / "summary.json").read_text())
    assert summary["success"] is True and summary["arrived"] == list(range(N))  # every agent, both hosts
    assert summary["rejected_messages"] == 0
    dist = read_ticks(tmp_path / "a")
    cfg = run_config.decode((tmp_path / "a" / "meta.json").read_bytes(), "meta.json")
    assert (cfg.safety, cfg.planner_params.m_safe_m) == ("off", M_SAFE_M)
    ours = simulate(*of_config(cfg))
    assert len(dist) == len(ours)
    worst = max(math.dist(ud.pos, uo.pos) for rd, ro in zip(dist, ours) for ud, uo in zip(rd.uav, ro.uav))
    assert worst <= 1e-9, f"the two-host run deviates from the evaluator by {worst:.3g} m"
    # host B's agents really were on the far side of the delayed link
    rtt = json.loads((tmp_path / "a" / "world_timing.json").read_text())["cmd_rtt_ms"]
    assert sorted(rtt)[len(rtt) // 2] > 0 and max(rtt) >= 2 * DELAY_MS
    flown = f"run configuration from the world: planner {PLANNER}, safety off, m_safe_m {M_SAFE_M}"
    for i in range(N):  # every agent, on either host, flew the host's safety mode and margin
        log = tmp_path / ("a" if i < 3 else "b") / "logs" / f"uav-{i}.log"
        assert flown in log.read_text(), log.read_text()[-2000:]
