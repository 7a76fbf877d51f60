"""Each planner flown by the real runtime (swarm.testing: `swarm up` with a Zenoh router, a world
server and one agent process per UAV on a free loopback port), on the paper scenario."""

from __future__ import annotations

import math

import pytest

pytestmark = pytest.mark.slow

RUN_TIMEOUT_S = 300.0


def _assert_consistent(s: dict, n: int, planner: str) -> None:
    """The summary's fields are present and agree with each other."""
    assert s["planner"] == planner and s["n"] == n
    assert s["arrived"] == sorted(set(s["arrived"])) and set(s["arrived"]) <= set(range(n))
    assert set(s["collisions"]) == {"obstacle", "uav"}
    ids = {str(i) for i in range(n)}
    lengths = s["path_length_m"]
    assert set(lengths["per_uav"]) == ids
    assert all(v >= 0 and math.isfinite(v) for v in lengths["per_uav"].values())
    assert lengths["total"] == pytest.approx(sum(lengths["per_uav"].values()), abs=1e-6)
    changes = s["heading_changes"]
    assert set(changes["per_uav"]) == ids
    assert changes["total"] == sum(changes["per_uav"].values())


def _assert_flew_safely(s: dict, n: int) -> None:
    assert s["success"] is True and s["exit_code"] == 0, s["reason"]
    assert s["arrived"] == list(range(n))
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["min_clearance_m"] is not None and s["min_clearance_m"] > 0
    for length in s["path_length_m"]["per_uav"].values():
        assert length >= 44.4  # each UAV flies at least its 45 m straight line, less eps_goal


@pytest.mark.parametrize("n", [1, 3])
def test_oapf_flies_the_paper_scenario(swarm, n):
    s = swarm(n=n, planner="oapf", scenario="paper").wait_done(timeout=RUN_TIMEOUT_S)
    _assert_consistent(s, n, "oapf")
    _assert_flew_safely(s, n)


@pytest.mark.parametrize("planner", ["tapf", "iapf"])
def test_baseline_planners_reach_their_slots_without_collision(swarm, planner):
    run = swarm(n=3, planner=planner, scenario="paper")
    s = run.wait_done(timeout=RUN_TIMEOUT_S)
    _assert_consistent(s, 3, planner)
    _assert_flew_safely(s, 3)
    assert len(run.ticks()) == s["ticks"] > 0


def test_set_m_safe_reaches_the_agents(swarm):
    """With the filter on (the default) the sub-goal margin is 0.3 m; --set m_safe_m=1.5 gives the
    agents the paper's back. (k_rep, once used here, barely changes this flight at 0.3 m.)"""
    paths = {}
    for name, sets in (("default", {}), ("m_safe_1.5", {"m_safe_m": 1.5})):
        run = swarm(n=1, planner="oapf", scenario="paper", set=sets)
        s = run.wait_done(timeout=RUN_TIMEOUT_S)
        assert s["success"] is True, (name, s["reason"])
        paths[name] = [r.uav[0].pos for r in run.ticks()]
    a, b = paths["default"], paths["m_safe_1.5"]
    # identical until the obstacle is seen, then the wider margin puts the sub-goal further out
    gap = max(math.dist(pa, pb) for pa, pb in zip(a, b))
    assert gap > 0.05, f"--set m_safe_m=1.5 left the trajectory unchanged (max gap {gap} m)"
