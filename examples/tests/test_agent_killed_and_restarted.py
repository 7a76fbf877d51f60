"""Kill a UAV agent mid-flight in a lockstep run: the world waits for it (a `lost` event says its
agent is gone), the supervisor restarts it, the new process takes back the old one's state from
its checkpoint, and the run goes on as if nothing had happened: the trajectory equals the
evaluator's to the last bit."""

import pytest

pytestmark = pytest.mark.slow


def test_a_killed_agent_is_restarted_and_the_run_is_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="paper", planner="oapf", restart="on-failure")
    s.wait_tick(30, timeout=120)
    old_pid = s.kill("uav-1")                          # SIGKILL
    # both are recorded once the world goes on, when the restarted agent has answered
    lost = s.wait_event("lost", uav=1, timeout=120)
    s.wait_event("restarted", uav=1, timeout=120, after_tick=lost.tick)
    assert s.pid("uav-1") != old_pid

    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    assert summary["collisions"] == {"obstacle": 0, "uav": 0}
    assert next(p for p in summary["processes"] if p["name"] == "uav-1")["restarts"] == 1
    untouched = swarm_evaluator(s)
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
