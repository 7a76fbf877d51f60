"""Stalls: the router (`swarm router`, a child of `swarm up`) frozen (SIGSTOP) for seconds, past
the Zenoh lease of 1 s, then woken; a router frozen for good, which `swarm up` kills and starts
again (the world's freeze: examples/tests/test_world_frozen_and_resumed.py). The lockstep record
is the untouched run's to the last bit, and no UAV is reported lost, restarted or silent for it."""

from __future__ import annotations

import time

import pytest

pytestmark = pytest.mark.slow

FALSE_EVENTS = ("lost", "restarted", "silent")


def _freeze(s, name: str, seconds: float) -> None:
    s.kill(name, signal="STOP")
    time.sleep(seconds)
    s.kill(name, signal="CONT")


def _same_as_untouched(s, swarm_evaluator) -> None:
    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    assert summary["rejected_messages"] == 0, summary["rejected_by_reason"]
    untouched = swarm_evaluator(s)
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
    assert [e for e in s.events() if e.kind in FALSE_EVENTS] == []


def test_a_router_frozen_for_three_seconds_leaves_the_run_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    _freeze(s, "router", 3.0)
    _same_as_untouched(s, swarm_evaluator)
    assert "router link lost" in s.log("world") and "router link back" in s.log("world")


def test_a_router_frozen_for_good_is_killed_restarted_and_the_run_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    old = s.kill("router", signal="STOP")              # never woken: swarm up must notice
    _same_as_untouched(s, swarm_evaluator)
    assert "unreachable for 5 s: frozen; killing it" in s.log("supervisor")
    router = next(p for p in s.summary()["processes"] if p["name"] == "router")
    assert router["restarts"] == 1 and router["pid"] != old

