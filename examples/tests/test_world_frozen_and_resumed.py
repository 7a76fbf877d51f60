"""Freeze the world server (SIGSTOP) for half a second, then let it go on (SIGCONT): the run ends
as it would have, with every UAV at its slot and the same trajectory as an untouched run, to
the last bit. (Half a second stays inside the Zenoh lease of 1 s; docs/testing.md says what a
longer freeze does today.)"""

import time

import pytest

pytestmark = pytest.mark.slow


def test_a_frozen_world_resumes_and_the_run_is_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    s.kill("world", signal="STOP")
    time.sleep(0.5)
    s.kill("world", signal="CONT")

    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    untouched = swarm_evaluator(s)                     # the same run, in process, no fault
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
