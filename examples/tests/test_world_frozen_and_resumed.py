"""Freeze the world server (SIGSTOP) for two seconds, then let it go on (SIGCONT): the run ends
as it would have, with every UAV at its slot and the same trajectory as an untouched run, to
the last bit. Two seconds is past the Zenoh lease of 1 s: the router drops the world's session
meanwhile, commands in flight are lost, and on waking the world sees every token vanish. It
tells that from the agents' deaths, reconnects, publishes the tick again and the agents re-send
their answers."""

import time

import pytest

pytestmark = pytest.mark.slow


def test_a_frozen_world_resumes_and_the_run_is_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    s.kill("world", signal="STOP")
    time.sleep(2.0)
    s.kill("world", signal="CONT")

    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    untouched = swarm_evaluator(s)                     # the same run, in process, no fault
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
    assert not [e for e in s.events() if e.kind in ("lost", "restarted", "silent")]
