"""Flood the command key of a UAV with malformed and forged samples while the swarm flies: every
one is refused and counted, none is applied: the commands are those of an untouched run."""

import pytest

from swarm.core.messages import Command, Header

pytestmark = pytest.mark.slow


def test_a_flood_of_bad_commands_is_refused_counted_and_never_applied(swarm, swarm_evaluator):
    # flies to the time limit (3 x 22.5 s simulated): the test ends the run itself, no race
    s = swarm(n=3, scenario="open", planner="straight", until_done=False)
    s.wait_tick(10, timeout=120)
    sent = s.inject("cmd", uav=0, kind="garbage", rate_hz=2000, duration_s=1.0)
    forged = Command(Header(s.run_id, "uav-0", 1, 10**6, 0.0), 0, (2.0, 2.0))   # stamped far ahead
    s.inject("cmd", uav=0, payload=forged, count=50)
    s.wait_tick(s.ticks()[-1].tick + 10, timeout=120)  # what was sent is counted, not still queued
    summary = s.stop()                                 # as Ctrl-C: exit code 130

    assert summary["outcome"] == "interrupted" and summary["collisions"] == {"obstacle": 0, "uav": 0}
    assert summary["rejected_messages"] >= sent + 50
    assert summary["rejected_by_reason"]["not_msgpack"] > 0
    assert summary["rejected_by_reason"]["future_tick"] >= 50
    rows = s.ticks()
    untouched = swarm_evaluator(s).rows[:len(rows)]
    assert [[u.cmd for u in r.uav] for r in rows] == [[u.cmd for u in r.uav] for r in untouched]
