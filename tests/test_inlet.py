"""`Bus.inlet`: samples read by their owner, with the checks `Bus.subscribe` makes, and a waker.

The sessions live in a child process (a process that opened Zenoh never forks)."""

from __future__ import annotations

import json
import subprocess
import sys

from conftest import ROOT

SCRIPT = r"""
import json, sys, time
from swarm.core import codec, keys
from swarm.core.bus import Bus, SessionConfig
from swarm.core.messages import Command, Header, UavState

ep, run = sys.argv[1], "inlet"
router = Bus(SessionConfig("router", listen=(ep,)), run, "router")
world = Bus(SessionConfig("client", connect=(ep,)), run, "world")
agent = Bus(SessionConfig("client", connect=(ep,)), run, "uav-1")
own = agent.inlet((keys.STATE, keys.CAMERA), capacity=64, wake_every_s=0.1, id=1)
cmd = agent.publisher(keys.CMD, remote_only=True, id=1)
raw = world.raw_publisher(keys.key(keys.STATE, run, id=1))

def state(run_id, uav, tick):
    return UavState(Header(run_id, "world", tick, tick, 0.1 * tick), uav, (0.0, 0.0, 2.0), (0.0, 0.0, 0.0), 0.0,
                    (0.0, 0.0), (0.0, 0.0), "flying")

deadline = time.monotonic() + 30
while not own.take():  # a first state through: the route from the world to the agent stands
    assert time.monotonic() < deadline, "no state reached the agent"
    raw.put(codec.encode(state(run, 1, 0)))
    time.sleep(0.1)

raw.put(b"\xc1")  # a byte msgpack never uses
raw.put(codec.encode(state("other-run", 1, 1)))
raw.put(codec.encode(state(run, 2, 2)))  # keyed for UAV 1, names UAV 2
world.put(keys.STATE, state(run, 1, 3), id=1)
cmd.put(Command(Header(run, "uav-1", 1, 3, 0.3), 1, (0.0, 0.0)))  # its own command: not heard
time.sleep(0.5)
got = [(t.name, m.header.tick) for t, m in own.take() if m.header.tick > 0]  # not a late first state
t0 = time.monotonic()
woken = own.wait()  # nothing queued: the waker's empty sample ends it
out = {"got": got, "woken": [t.name for t, _ in woken], "waited_s": time.monotonic() - t0,
       "rejected": agent.rejections.snapshot()}
for b in (agent, world, router):
    b.close()
print(json.dumps(out))
"""


def test_an_inlet_checks_like_a_subscription_and_its_waker_ends_a_wait(endpoint):
    p = subprocess.run([sys.executable, "-c", SCRIPT, endpoint], cwd=ROOT, capture_output=True, timeout=60,
                       start_new_session=True)
    assert p.returncode == 0, p.stderr.decode()[-2000:]
    out = json.loads(p.stdout.decode().strip().splitlines()[-1])
    assert out["got"] == [["state", 3]]
    assert out["rejected"] == {"not_msgpack": 1, "wrong_run": 1, "id_mismatch": 1}
    assert out["woken"] == [] and out["waited_s"] < 1.0
