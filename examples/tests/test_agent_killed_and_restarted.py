"""Kill a UAV agent mid-flight: the world marks it lost, the supervisor restarts it, it rejoins
and the whole swarm still arrives without a collision."""

import pytest

pytestmark = pytest.mark.slow

# 150 m east: long enough for a restarted agent (a new Python process, a few seconds) to rejoin
# before the others arrive, however busy the machine
LONG_FLIGHT = """
name = "long"
altitude = 3.0
starts = [[0.0, 0.0], [-3.4641016151377544, 2.0], [-3.4641016151377544, -2.0]]
goal_offset = [150.0, 0.0]
"""


def test_a_killed_agent_is_restarted_and_the_swarm_arrives(swarm, tmp_path):
    (tmp_path / "long.toml").write_text(LONG_FLIGHT)
    s = swarm(n=3, scenario=tmp_path / "long.toml", planner="oapf", restart="on-failure")
    s.wait_tick(30, timeout=120)
    old_pid = s.kill("uav-1")                          # SIGKILL
    lost = s.wait_event("lost", uav=1, timeout=30)
    s.wait_event("restarted", uav=1, timeout=120, after_tick=lost.tick)
    assert s.pid("uav-1") != old_pid

    summary = s.wait_done(timeout=600)
    assert summary["success"], summary["reason"]
    assert summary["collisions"] == {"obstacle": 0, "uav": 0}
    assert next(p for p in summary["processes"] if p["name"] == "uav-1")["restarts"] == 1
