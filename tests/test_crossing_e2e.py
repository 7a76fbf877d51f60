"""RVO2's Blocks crossing flown by the real runtime: `swarm up --n 16 --scenario crossing-4`
(a Zenoh router, the world server rendering 16 cameras, 16 agent processes), lockstep, the
default x500 quadrotors, the filter on as by default. Four groups of four swap corners through
a 4 m cross between four 6 m boxes: the layout where the filter used to go infeasible and push
UAVs into the boxes, and where two quadrotors touched while the filter took a neighbour's
braking to begin at once (docs/safety.md, "Real flight: what the filter adds")."""

from __future__ import annotations

import pytest

pytestmark = pytest.mark.slow


@pytest.mark.timeout(1500)
def test_sixteen_uavs_cross_between_the_boxes_without_contact(swarm):
    s = swarm(n=16, planner="oapf", scenario="crossing-4", seed=0).wait_done(timeout=1200.0)
    assert s["safety"] == "cbf" and s["dynamics"] == "quadrotor"
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["success"] is True and s["exit_code"] == 0, s["reason"]
    assert s["arrived"] == list(range(16))
    assert s["min_clearance_m"] > 0.3  # r_uav: no UAV centre came within its radius of a box
    assert s["min_separation_m"] > 0.6  # 2 r_uav
