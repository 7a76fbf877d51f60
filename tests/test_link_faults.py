"""Delay and loss between hosts. The router and the world in one network namespace, the agents
in another, joined by a veth link that drops about 2 % of the packets each way (a `tc` BPF
filter: this kernel has no netem) and, through a TCP relay, adds 20 ms each way. Lockstep stays
bit-exact; realtime stays collision-free. Skips with the reason where namespaces or the filter
cannot be made (they need root)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest
from conftest import free_port

from swarm import scenario
from swarm.evaluator import EvalOptions, simulate
from swarm.record import read_ticks

pytestmark = [pytest.mark.slow, pytest.mark.netns]

DELAY_MS = 20
# classic BPF, direct action: drop (TC_ACT_SHOT) when a random u32 % 50 == 0, i.e. 2 %
DROP_2_PERCENT = "5,32 0 0 4294963256,148 0 0 50,21 0 1 0,6 0 0 2,6 0 0 0"


def _sh(*cmd: str) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.fixture
def lossy_link():
    """Namespaces `r` (router, world) and `a` (agents), 10.232.X.1/30 <-> .2, 2 % loss each way."""
    if os.geteuid() != 0 or shutil.which("ip") is None or shutil.which("tc") is None:
        pytest.skip("needs root, `ip` and `tc` for network namespaces and a lossy link")
    tag = f"{os.getpid() % 100000}"
    ns = {"r": f"lkr{tag}", "a": f"lka{tag}"}
    x = os.getpid() % 250
    addr = {"r": f"10.232.{x}.1", "a": f"10.232.{x}.2"}
    made = []
    try:
        for side in ns:
            res = _sh("ip", "netns", "add", ns[side])
            if res.returncode != 0:
                pytest.skip(f"cannot create a network namespace here: {res.stderr.strip()}")
            made.append(ns[side])
        veth = {"r": f"lr{tag}", "a": f"la{tag}"}
        steps = [("ip", "link", "add", veth["r"], "type", "veth", "peer", "name", veth["a"])]
        for side in ns:
            steps += [("ip", "link", "set", veth[side], "netns", ns[side]),
                      ("ip", "-n", ns[side], "addr", "add", f"{addr[side]}/30", "dev", veth[side]),
                      ("ip", "-n", ns[side], "link", "set", veth[side], "up"),
                      ("ip", "-n", ns[side], "link", "set", "lo", "up"),
                      ("ip", "netns", "exec", ns[side], "tc", "qdisc", "add", "dev", veth[side], "clsact"),
                      ("ip", "netns", "exec", ns[side], "tc", "filter", "add", "dev", veth[side], "ingress",
                       "bpf", "da", "bytecode", DROP_2_PERCENT)]
        for step in steps:
            res = _sh(*step)
            if res.returncode != 0:
                pytest.skip(f"cannot set up the lossy link ({' '.join(step)}): {res.stderr.strip()}")
        yield ns, addr
    finally:
        for name in made:
            _sh("ip", "netns", "del", name)


def _fly(procs, tmp_path, ns, addr, clock: str) -> tuple[int, str]:
    """Router and world in `r`; a 20 ms relay and three agents in `a`; returns the world's exit
    code and its log."""
    run = f"link-{clock}"
    router = f"tcp/{addr['r']}:7447"
    relay_port = free_port()
    py = sys.executable
    d = tmp_path / clock

    def ns_exec(side, *cmd):
        return ["ip", "netns", "exec", ns[side], py, "-m", *cmd]

    procs.start(ns_exec("r", "swarm.router", "--run", run, "--listen", router), log=tmp_path / f"router-{clock}.log")
    procs.start(ns_exec("a", "tools.relay", "--listen", f"127.0.0.1:{relay_port}", "--to", f"{addr['r']}:7447",
                        "--delay-ms", str(DELAY_MS)), log=tmp_path / f"relay-{clock}.log")
    time.sleep(2.0)  # the router listens and the relay accepts before anyone dials
    world = procs.start(ns_exec("r", "world.server", "--run", run, "--connect", router, "--scenario", "open",
                                "--n", "3", "--clock", clock, "--run-dir", str(d)), log=tmp_path / f"world-{clock}.log")
    for i in range(3):
        procs.start(ns_exec("a", "agents.uav", "--run", run, "--id", str(i), "--connect", f"tcp/127.0.0.1:{relay_port}",
                            "--planner", "oapf"), log=tmp_path / f"uav-{i}-{clock}.log")
    code = world.wait(400)
    return code, (tmp_path / f"world-{clock}.log").read_text()


def test_lockstep_is_bit_exact_over_a_lossy_delayed_link(procs, tmp_path, lossy_link):
    ns, addr = lossy_link
    code, log = _fly(procs, tmp_path, ns, addr, "lockstep")
    assert code == 0, log[-3000:]
    rows = read_ticks(tmp_path / "lockstep")
    untouched = simulate(scenario.load("open", 3), EvalOptions(planner="oapf"))
    assert [[u.pos for u in r.uav] for r in rows] == [[u.pos for u in r.uav] for r in untouched]
    assert not [e for r in rows for e in r.events if e.kind in ("lost", "restarted")]


def test_realtime_is_collision_free_over_a_lossy_delayed_link(procs, tmp_path, lossy_link):
    ns, addr = lossy_link
    code, log = _fly(procs, tmp_path, ns, addr, "realtime")
    assert code == 0, log[-3000:]
    s = json.loads((tmp_path / "realtime" / "summary.json").read_text())
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["arrived"] == [0, 1, 2], s["reason"]
