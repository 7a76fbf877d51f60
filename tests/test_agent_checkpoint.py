"""An agent's checkpoint (agents/checkpoint.py): values come back with their exact types, and a
core restored from it computes what the core it was saved from computes, to the last bit. The
real restart (a SIGKILLed agent in a lockstep run): tests/test_faults.py."""

from __future__ import annotations

import numpy as np
import pytest

from agents import checkpoint
from agents.core import AgentCore
from agents.planners import MemObstacle
from swarm.core.config import PlannerParams
from swarm.core.messages import Command, Header, NeighbourState, UavState


def _obstacle(key: int, x: float, y: float, r: float, hull: bool = False) -> MemObstacle:
    """A remembered cylinder, or with `hull` a box: its footprint polygon too."""
    square = np.array([[x - r, y - r], [x + r, y - r], [x + r, y + r], [x - r, y + r]]) if hull else None
    return MemObstacle(key, np.array([x, y]), np.float64(r), np.array([x - r, y - r], dtype=np.float32),
                       np.array([x + r, y + r], dtype=np.float32), 2, 1234, square)


def _state(tick: int, x: float, y: float) -> UavState:
    return UavState(Header("r", "world", tick + 1, tick, tick * 0.1), 0, (x, y, 3.0), (1.5, 0.1, 0.0), 0.0,
                    (0.0, 0.0), (45.0, 0.0))


def _nbr(tick: int, j: int, x: float, y: float) -> NeighbourState:
    return NeighbourState(Header("r", f"uav-{j}", tick + 7, tick, tick * 0.1), j, (x, y, 3.0), (1.4, -0.1, 0.0))


def _round_trip(tmp_path, core: AgentCore, sent=None) -> checkpoint.AgentCheckpoint:
    ckpt = checkpoint.AgentCheckpoint(0, "oapf", core.state(), 7, (1, -2), (1, -1), {(1, -2): 6, (0, 0): 3},
                                      sent or {})
    path = tmp_path / "agents" / "uav-0.json"
    checkpoint.save(path, ckpt)
    back = checkpoint.load(path)
    assert back is not None
    return back


def test_values_come_back_with_their_types(tmp_path):
    core = AgentCore(0, "oapf", PlannerParams(), "cbf")
    core.static_memory = (_obstacle(0, 14.0, 1.2, 1.5), _obstacle(1, 25.0, -2.0, 1.0, hull=True))
    core._bodies = {3: (5, _obstacle(-3, 4.0, 4.0, 0.4))}
    core._prev_xy = (1.25, -0.5)
    hdr = Header("r", "uav-0", 41, 9, 0.9)
    sent = {9: (NeighbourState(hdr, 0, (1.0, 2.0, 3.0), (0.5, 0.0, 0.0)), (1, -2),
                Command(hdr, 0, (1.9, 0.1), compute_ms=3.5, nbr_cell=(1, -2), filter_flags=1)),
            8: (NeighbourState(hdr, 0, (0.9, 2.0, 3.0), (0.5, 0.0, 0.0)), (1, -2), None)}
    back = _round_trip(tmp_path, core, sent)
    assert back.sent == sent and back.cell_since == {(1, -2): 6, (0, 0): 3} and back.cell == (1, -2)
    restored = back.core
    for a, b in zip(core.static_memory + (core._bodies[3][1],),
                    restored["static_memory"] + (restored["_bodies"][3][1],)):
        assert a.key == b.key and type(a.radius_m) is type(b.radius_m) and a.radius_m == b.radius_m
        for name in ("centre_xy", "box_min_xy", "box_max_xy", "hull_xy"):
            x, y = getattr(a, name), getattr(b, name)
            assert (x is None and y is None) or (x.dtype == y.dtype and np.array_equal(x, y)), name
    assert restored["static_memory"][0].hull_xy is None and restored["static_memory"][1].hull_xy.shape == (4, 2)
    assert restored["_bodies"][3][0] == 5 and restored["_prev_xy"] == (1.25, -0.5)


def test_a_restored_core_goes_on_exactly_as_the_saved_one(tmp_path):
    params = PlannerParams()
    a = AgentCore(0, "oapf", params, "cbf")
    a.static_memory = (_obstacle(0, 14.0, 1.2, 1.5),)
    x = 0.0
    for tick in range(30):  # a sub-goal forms in front of the obstacle
        a.step(_state(tick, x, 0.3), None, {1: _nbr(tick - 1, 1, x - 3.4, 2.0)} if tick else {})
        x += 0.2
    b = AgentCore(0, "oapf", params, "cbf")
    b.restore(_round_trip(tmp_path, a).core)
    fresh = AgentCore(0, "oapf", params, "cbf")  # what a restart without the checkpoint would do
    fresh.static_memory = a.static_memory
    differs = 0
    for tick in range(30, 90):
        inputs = (_state(tick, x, 0.3), None, {1: _nbr(tick - 1, 1, x - 3.4, 2.0)})
        ra, rb, rf = a.step(*inputs), b.step(*inputs), fresh.step(*inputs)
        assert ra.vel_cmd_xy == rb.vel_cmd_xy and ra.filter_flags == rb.filter_flags, tick
        differs += rf.vel_cmd_xy != ra.vel_cmd_xy
        x += ra.vel_cmd_xy[0] * params.dt_s
    assert differs > 0, "the state carried nothing: this test checks nothing"


def test_a_file_that_is_not_a_checkpoint_is_refused(tmp_path):
    assert checkpoint.load(tmp_path / "none.json") is None
    (tmp_path / "bad.json").write_text('{"version": 99}')
    with pytest.raises(ValueError, match="version"):
        checkpoint.load(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="fields"):
        AgentCore(0, "oapf", PlannerParams()).restore({"_steps": 3})
