"""Delay and loss between hosts. The router and the world in one network namespace, the agents
in another, joined by a veth link that drops about 2 % of the packets each way (a `tc` BPF
filter: this kernel has no netem) and, through a TCP relay, adds 20 ms each way. Lockstep stays
bit-exact; realtime stays collision-free. Skips with the reason where namespaces or the filter
cannot be made (they need root)."""

from __future__ import annotations

import json
import shutil
import sys
import time

import pytest
from conftest import free_port, netns_pair

from swarm.core import run_config
from swarm.core.record import read_ticks
from swarm.runtime.evaluator import of_config, simulate

pytestmark = [pytest.mark.slow, pytest.mark.netns]

DELAY_MS = 20
# classic BPF, direct action: drop (TC_ACT_SHOT) when a random u32 % 50 == 0, i.e. 2 %
DROP_2_PERCENT = "5,32 0 0 4294963256,148 0 0 50,21 0 1 0,6 0 0 2,6 0 0 0"



@pytest.fixture
def lossy_link():
    """Namespaces `r` (router, world) and `a` (agents), 10.232.X.1/30 <-> .2, 2 % loss each way."""
    if shutil.which("tc") is None:
        pytest.skip("needs `tc` for a lossy link")
    yield from netns_pair(("r", "a"), "lk", 232, lambda side, ns, veth: (
        ("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", veth, "clsact"),
        ("ip", "netns", "exec", ns, "tc", "filter", "add", "dev", veth, "ingress", "bpf", "da", "bytecode",
         DROP_2_PERCENT)))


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

    procs.start(ns_exec("r", "swarm", "router", "--run", run, "--listen", router), log=tmp_path / f"router-{clock}.log")
    procs.start(ns_exec("a", "tools.relay", "--listen", f"127.0.0.1:{relay_port}", "--to", f"{addr['r']}:7447",
                        "--delay-ms", str(DELAY_MS)), log=tmp_path / f"relay-{clock}.log")
    time.sleep(2.0)  # the router listens and the relay accepts before anyone dials
    world = procs.start(ns_exec("r", "swarm", "world", "--run", run, "--connect", router, "--scenario", "open",
                                "--n", "3", "--clock", clock, "--run-dir", str(d)), log=tmp_path / f"world-{clock}.log")
    for i in range(3):
        procs.start(ns_exec("a", "swarm", "agent", "--run", run, "--id", str(i), "--connect", f"tcp/127.0.0.1:{relay_port}",
                            "--planner", "oapf"), log=tmp_path / f"uav-{i}-{clock}.log")
    code = world.wait(400)
    return code, (tmp_path / f"world-{clock}.log").read_text()


def test_lockstep_is_bit_exact_over_a_lossy_delayed_link(procs, tmp_path, lossy_link):
    ns, addr = lossy_link
    code, log = _fly(procs, tmp_path, ns, addr, "lockstep")
    assert code == 0, log[-3000:]
    rows = read_ticks(tmp_path / "lockstep")
    alone, _, _ = run_config.build("open", 3, planner="oapf")  # the command line's defaults
    untouched = simulate(*of_config(alone))
    assert [[u.pos for u in r.uav] for r in rows] == [[u.pos for u in r.uav] for r in untouched]
    assert not [e for r in rows for e in r.events if e.kind in ("lost", "restarted")]


def test_realtime_is_collision_free_over_a_lossy_delayed_link(procs, tmp_path, lossy_link):
    ns, addr = lossy_link
    code, log = _fly(procs, tmp_path, ns, addr, "realtime")
    assert code == 0, log[-3000:]
    s = json.loads((tmp_path / "realtime" / "summary.json").read_text())
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["arrived"] == [0, 1, 2], s["reason"]
