"""A world killed mid-run and resumed from its checkpoint replays: the agents answer the ticks
they had answered with the same commands, the checkpoint brings back the neighbour directory,
and the record is the untouched run's to the last bit. An agent killed mid-run and restarted
takes back its own checkpoint while the world waits for it: the record is unchanged too."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.slow


def test_a_killed_and_resumed_world_gives_the_untouched_trajectory(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf", restart="on-failure")
    s.wait_tick(40, timeout=120)
    old = s.kill("world")                              # SIGKILL, mid-tick
    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    assert s.pid("world") != old
    assert next(p for p in summary["processes"] if p["name"] == "world")["restarts"] == 1
    rows = s.ticks()
    assert [r.tick for r in rows] == list(range(len(rows)))
    untouched = swarm_evaluator(s)
    assert [[u.pos for u in r.uav] for r in rows] == [[u.pos for u in r.uav] for r in untouched.rows]
    assert [e for e in s.events() if e.kind in ("lost", "restarted", "silent")] == []


def test_a_world_frozen_for_good_is_detected_killed_and_resumed(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf", restart="on-failure")
    s.wait_tick(40, timeout=120)
    old = s.kill("world", signal="STOP")               # never woken
    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    assert s.pid("world") != old
    assert "sent no tick for 10 s: frozen; killing it" in s.log("supervisor")
    untouched = swarm_evaluator(s)
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
    assert [e for e in s.events() if e.kind in ("lost", "restarted", "silent")] == []


def test_a_killed_and_restarted_agent_gives_the_untouched_trajectory(swarm, swarm_evaluator):
    # the paper's obstacles: the killed agent's memory of them and its sub-goal must come back
    s = swarm(n=3, scenario="paper", planner="oapf", restart="on-failure")
    s.wait_tick(60, timeout=120)
    old = s.kill("uav-1")                              # SIGKILL, mid-flight among the obstacles
    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    assert summary["rejected_messages"] == 0, summary["rejected_by_reason"]
    assert s.pid("uav-1") != old
    assert next(p for p in summary["processes"] if p["name"] == "uav-1")["restarts"] == 1
    assert "resumed from" in s.log("uav-1")
    untouched = swarm_evaluator(s)
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
    kinds = [(e.kind, e.uav_id) for e in s.events() if e.kind in ("lost", "restarted", "silent")]
    assert kinds == [("lost", 1), ("restarted", 1)]
