"""The world's tick (world/engine.py) on a real PyBullet world: the events, counts, record row and
checkpoint that the world server and the evaluator both take from it."""

from __future__ import annotations

import math

from swarm.core.config import WorldParams
from swarm.core.messages import EventKind, UavMode
from swarm.core.record import CollisionWith, EventRow, TickRow, UavRow
from swarm.core.scenario import Obstacle, Scenario
from world.engine import WorldEngine, max_ticks_for

P = WorldParams()
R = P.r_uav_m


def engine(starts, targets, obstacles=()) -> WorldEngine:
    return WorldEngine(Scenario("test", 3.0, tuple(starts), tuple(targets), tuple(obstacles), 4.0, "test"), P)


def test_collisions_name_the_other_party_and_are_counted_once():
    wall = Obstacle("cylinder", 3.0, 0.0, 8.0, radius_m=1.0)
    # UAV 0 flies into the cylinder; UAVs 1 and 2 fly into each other
    with engine(((0.0, 0.0), (0.0, 10.0), (4.0, 10.0)), ((50.0, 0.0), (50.0, 10.0), (-50.0, 10.0)), (wall,)) as w:
        events = []
        for tick in range(20):
            events += w.step(tick, {0: (2.0, 0.0), 1: (2.0, 0.0), 2: (-2.0, 0.0)})
    hits = [(e.uav_id, e.other, e.other_id, e.detail) for e in events if e.kind is EventKind.COLLISION]
    assert sorted(hits) == [(0, CollisionWith.OBSTACLE, 0, "obstacle 0"), (1, CollisionWith.UAV, 2, "uav 1-2")]
    assert w.collisions == {"obstacle": 1, "uav": 1}
    assert w.min_sep_m < 2 * R and w.min_clear_m < R


def test_arrived_and_lost_uavs_are_held_and_an_arrival_is_reported_once():
    with engine(((0.0, 0.0), (0.0, 5.0)), ((0.6, 0.0), (40.0, 5.0))) as w:
        events = []
        for tick in range(10):
            events += [(tick, e) for e in w.step(tick, {0: (1.0, 0.0), 1: (1.0, 0.0)}, lost={1})]
        assert [(t, e.kind, e.uav_id) for t, e in events] == [(events[0][0], EventKind.ARRIVAL, 0)]
        assert events[0][1].detail == f"tick {events[0][0] + 1}"
        assert w.sim.kin(1).pos_xy == (0.0, 5.0)  # lost: held where it was
        x_arrived = w.sim.kin(0).pos_xy
        w.step(10, {0: (1.0, 0.0)})
        assert w.sim.kin(0).pos_xy == x_arrived  # arrived: held from then on
        snap = w.snapshot(lost={1})
        assert snap[0][1] is UavMode.ARRIVED and snap[1][1] is UavMode.LOST
        assert w.done(11, 100, until_done=True, lost={1}) and not w.done(11, 100, until_done=True)
        assert not w.done(11, 100, until_done=False, lost={1}) and w.done(100, 100, until_done=False)


def test_the_row_holds_the_snapshot_commands_and_their_filter_flags_only_where_commanded():
    with engine(((0.0, 0.0), (0.0, 5.0)), ((40.0, 0.0), (40.0, 5.0))) as w:
        snap = w.snapshot()
        row = w.row(3, snap, {0: (1.0, 0.5)}, {0: 2, 1: 3}, [EventRow(EventKind.SILENT, 1, "x")])
    assert row.tick == 3 and row.t_sim == 3 * P.dt_s
    assert row.uav[0] == UavRow(0, (0.0, 0.0), (0.0, 0.0), snap[0][0].yaw_rad, (1.0, 0.5), "flying", 2)
    assert row.uav[1].cmd is None and row.uav[1].filter == 0  # flags without a command are not recorded
    assert TickRow.from_json(row.to_json()) == row


def test_a_restored_checkpoint_steps_on_exactly_as_the_untouched_world():
    starts, targets = ((0.0, 0.0), (0.0, 3.0)), ((30.0, 0.0), (30.0, 3.0))
    wall = (Obstacle("cylinder", 3.0, 0.0, 8.0, radius_m=1.0),)
    cmds = {0: (2.0, 0.1), 1: (1.5, -0.2)}
    with engine(starts, targets, wall) as a, engine(starts, targets, wall) as b:
        for tick in range(12):
            a.step(tick, cmds)
        ckpt = a.checkpoint(12, {1}, ((0, 1, 2),))
        assert ckpt.lost == [1] and ckpt.nbr_cells == ((0, 1, 2),) and ckpt.collisions == a.collisions
        b.restore(ckpt)
        assert b.collisions == a.collisions and b.arrived == a.arrived
        for tick in range(12, 30):
            ea, eb = a.step(tick, cmds), b.step(tick, cmds)
            assert ea == eb and a.sim.kin(0) == b.sim.kin(0) and a.sim.kin(1) == b.sim.kin(1)


def test_the_default_tick_limit_is_the_time_limit_factor_times_the_nominal_time():
    sc = Scenario("test", 3.0, ((0.0, 0.0),), ((45.0, 0.0),), (), 4.0, "test")
    assert max_ticks_for(sc, P) == math.ceil(P.time_limit_factor * sc.nominal_time_s(P.v_max_mps) / P.dt_s)


def test_collision_fields_survive_the_record_and_old_records_read_them_from_detail():
    row = TickRow(0, 0.0, (), (EventRow(EventKind.COLLISION, 1, "uav 1-12", CollisionWith.UAV, 12),
                               EventRow(EventKind.ARRIVAL, 2, "tick 1")))
    line = row.to_json()
    assert '"other":"uav","other_id":12' in line and line.count("other") == 2  # only on the collision
    assert TickRow.from_json(line) == row
    old = ('{"tick":0,"t_sim":0.0,"uav":[],"events":[{"kind":"collision","uav_id":3,"detail":"obstacle 4"},'
           '{"kind":"collision","uav_id":1,"detail":"uav 1-12"}]}')
    ev = TickRow.from_json(old).events
    assert [(e.other, e.other_id) for e in ev] == [(CollisionWith.OBSTACLE, 4), (CollisionWith.UAV, 12)]
    assert ev[0].kind is EventKind.COLLISION
