"""Metrics on small synthetic paths and records, against values computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.analysis import metrics
from swarm.core.messages import EventKind, Header, UavState
from swarm.core.record import CollisionWith, EventRow, TickRow, UavRow
from swarm.core.scenario import Obstacle, parse

SQ3 = math.sqrt(3.0)


def path(*pts) -> np.ndarray:
    return np.array(pts, dtype=float)


def polar_path(step_m: float, angles_deg: list[float]) -> np.ndarray:
    """A path whose k-th step has length step_m and heading angles_deg[k]."""
    pts = [(0.0, 0.0)]
    for a in angles_deg:
        x, y = pts[-1]
        pts.append((x + step_m * math.cos(math.radians(a)), y + step_m * math.sin(math.radians(a))))
    return np.array(pts)


# --- path length and headings ----------------------------------------------------------------

def test_path_length_sums_the_steps():
    assert metrics.path_length_m(path((0, 0), (3, 0), (3, 4))) == pytest.approx(7.0)
    assert metrics.path_length_m(path((1, 1))) == 0.0


def test_heading_changes_count_turns_over_five_degrees_only():
    # headings 0, 4, 4, 10, 10, 100: changes of 4 (no), 0, 6 (yes), 0, 90 (yes)
    p = polar_path(1.0, [0, 4, 4, 10, 10, 100])
    assert metrics.heading_changes(p) == 2
    assert metrics.heading_changes(p, threshold_deg=3.0) == 3
    assert metrics.total_turning_rad(p) == pytest.approx(math.radians(100))


def test_heading_changes_wrap_across_plus_minus_180_degrees():
    # 178 -> -178 is a 4 degree turn through west, not 356 degrees
    p = polar_path(1.0, [178, -178, -178])
    assert metrics.heading_changes(p) == 0
    assert metrics.total_turning_rad(p) == pytest.approx(math.radians(4))


def test_hovering_steps_have_no_heading():
    # east, hover twice, east again: no change; east, hover, north: one change
    assert metrics.heading_changes(path((0, 0), (1, 0), (1, 0), (1, 0), (2, 0))) == 0
    assert metrics.heading_changes(path((0, 0), (1, 0), (1, 0), (1, 1))) == 1


def test_resample_by_arc_places_points_every_half_metre_of_arc():
    p = path((0, 0), (1.25, 0), (1.25, 1))  # arc length 2.25 m
    r = metrics.resample_by_arc(p, 0.5)
    expected = [(0, 0), (0.5, 0), (1.0, 0), (1.25, 0.25), (1.25, 0.75)]  # the 0.25 m rest is dropped
    assert r == pytest.approx(np.array(expected))
    # headings 0, 0, 45, 90: two changes of 45 degrees
    assert metrics.heading_changes(r) == 2


def test_resampling_removes_the_dependence_on_the_control_period():
    # A 90 degree turn of radius 2 m flown at 1 degree (~3.5 cm) per tick: no single tick turns
    # more than 5 degrees, yet on the 0.5 m grid each 0.5 m of arc turns ~14 degrees.
    fine = polar_path(2.0 * math.radians(1.0), [0.5 + k for k in range(90)])
    assert metrics.heading_changes(fine) == 0
    resampled = metrics.resample_by_arc(fine)
    assert metrics.heading_changes(resampled) == len(resampled) - 2  # every 0.5 m step turns
    # the same turn flown 10 times coarser counts a change per tick, the resampled count is equal
    coarse = polar_path(2.0 * math.radians(10.0), [5.0 + 10 * k for k in range(9)])
    assert metrics.heading_changes(coarse) == 8
    assert metrics.heading_changes(metrics.resample_by_arc(coarse)) == metrics.heading_changes(resampled)


def test_a_path_shorter_than_one_resampling_step_keeps_its_ends():
    r = metrics.resample_by_arc(path((0, 0), (0.1, 0), (0.2, 0.1)), 0.5)
    assert r == pytest.approx(path((0, 0), (0.2, 0.1)))


# --- separation, clearance -------------------------------------------------------------------

def test_separation_and_clearance():
    traj = {0: path((0, 0), (1, 0)), 1: path((0, 3), (1, 1.5))}
    assert metrics.min_separation_m(traj) == pytest.approx(1.5)
    cyl = Obstacle("cylinder", 5.0, 0.0, 8.0, radius_m=1.0)
    box = Obstacle("box", 0.0, 10.0, 8.0, size_m=(2.0, 4.0, 8.0))  # faces at y = 8 and 12
    assert metrics.min_clearance_m(traj, [cyl]) == pytest.approx(3.0)  # (1, 0) to x = 4
    assert metrics.min_clearance_m(traj, [box]) == pytest.approx(5.0)  # (0, 3) to y = 8
    assert box.surface_distance_m((0.0, 10.0)) == pytest.approx(-1.0)  # inside


# --- formation -------------------------------------------------------------------------------

def test_design_edges_of_the_paper_wedge_are_its_4_m_edges():
    wedge = [(0, 0), (-2 * SQ3, 2), (-2 * SQ3, -2), (-4 * SQ3, 4), (-4 * SQ3, -4)]
    assert metrics.design_edges(wedge) == [(0, 1), (0, 2), (1, 2), (1, 3), (2, 4)]
    assert metrics.design_edges(wedge[:1]) == []


def test_eq3_is_strict_on_both_sides():
    d = np.array([3.3, 3.31, 4.0, 4.69, 4.7])
    assert metrics.holds_eq3(d, 4.0, 0.7).tolist() == [False, True, True, True, False]
    # the defaults are Table 1's d = 4 m and phi = 0.7 m
    assert metrics.holds_eq3(4.0) and metrics.holds_eq3(4.69)
    assert not metrics.holds_eq3(4.7) and not metrics.holds_eq3(3.3)


TRIANGLE_TOML = """
name = "tri"
starts = [[0.0, 0.0], [4.0, 0.0], [2.0, 3.4641016151377544]]
goal_offset = [45.0, 0.0]
[[obstacles]]
shape = "cylinder"
x = 20.0
y = 0.0
radius = 1.0
"""


def tri_rows(shifts_and_lift: list[tuple[float, float]], events=()) -> list[TickRow]:
    """The triangle translated by x on each tick, UAV 2 lifted by `lift` metres in y."""
    base = [(0.0, 0.0), (4.0, 0.0), (2.0, 2 * SQ3)]
    rows = []
    for k, (x, lift) in enumerate(shifts_and_lift):
        pos = [(bx + x, by + (lift if i == 2 else 0.0)) for i, (bx, by) in enumerate(base)]
        uavs = tuple(UavRow(i, p, (0.0, 0.0), 0.0, None, "flying") for i, p in enumerate(pos))
        rows.append(TickRow(k, k * 0.1, uavs, tuple(ev for t, ev in events if t == k)))
    return rows


def test_formation_share_edge_error_and_reform_time():
    sc = parse(TRIANGLE_TOML, "test")
    # UAV 1 sits at x = 4 + shift; the obstacle surface is at x = 19: avoidance (< 6 m) when
    # shift > 9, i.e. ticks 2 and 3. The lifted ticks 1-4 break edges 0-2 and 1-2.
    rows = tri_rows([(0, 0), (5, 1), (10, 1), (12, 1), (30, 1), (32, 0), (34, 0)])
    m = metrics.formation_metrics(rows, sc, 0.1)
    assert m["formation_edges"] == [[0, 1], [0, 2], [1, 2]]
    assert m["formation_hold_share"] == pytest.approx(3 / 7)
    assert m["last_avoidance_s"] == pytest.approx(0.3)
    assert m["reform_time_s"] == pytest.approx(0.2)  # ticks 3 -> 5
    lifted = math.hypot(2.0, 2 * SQ3 + 1.0) - 4.0  # error of each of the two stretched edges
    err = m["formation_edge_error_m"]
    assert err["max"] == pytest.approx(lifted)
    assert err["mean"] == pytest.approx(4 * 2 * lifted / (7 * 3))
    assert err["final_max"] == pytest.approx(0.0, abs=1e-12)


def test_reform_time_is_zero_when_the_formation_holds_at_the_last_avoidance():
    sc = parse(TRIANGLE_TOML, "test")
    m = metrics.formation_metrics(tri_rows([(0, 1), (10, 0), (30, 0)]), sc, 0.1)
    assert m["reform_time_s"] == 0.0
    assert m["formation_hold_share"] == pytest.approx(2 / 3)


def test_reform_time_is_none_without_avoidance_or_without_reforming():
    sc = parse(TRIANGLE_TOML, "test")
    assert metrics.formation_metrics(tri_rows([(0, 1), (1, 0)]), sc, 0.1)["reform_time_s"] is None
    never = metrics.formation_metrics(tri_rows([(0, 0), (10, 1), (30, 1)]), sc, 0.1)
    assert never["last_avoidance_s"] == pytest.approx(0.1)
    assert never["reform_time_s"] is None


def test_one_uav_has_no_formation():
    sc = parse(TRIANGLE_TOML, "test", n=1)
    rows = [TickRow(0, 0.0, (UavRow(0, (0.0, 0.0), (0.0, 0.0), 0.0, None, "flying"),), ())]
    m = metrics.formation_metrics(rows, sc, 0.1)
    assert m["formation_edges"] == [] and m["formation_hold_share"] is None
    assert m["formation_edge_error_m"] is None and m["reform_time_s"] is None


# --- the summary -----------------------------------------------------------------------------

def test_summary_counts_collision_events_and_success_needs_no_collision():
    sc = parse(TRIANGLE_TOML, "test")
    rows = tri_rows([(0, 0), (1, 0), (2, 0)], events=[
        (1, EventRow(EventKind.COLLISION, 0, "obstacle 0", CollisionWith.OBSTACLE, 0)),
        (1, EventRow(EventKind.COLLISION, 1, "uav 1-2", CollisionWith.UAV, 2)),
        (2, EventRow(EventKind.COLLISION, 2, "obstacle 0", CollisionWith.OBSTACLE, 0))])
    rows[-1] = TickRow(rows[-1].tick, rows[-1].t_sim,
                       tuple(UavRow(u.id, u.pos, u.vel, u.yaw, None, "arrived") for u in rows[-1].uav), rows[-1].events)
    s = metrics.summarise(rows, sc, 0.1)
    assert s["collisions"] == {"obstacle": 2, "uav": 1}
    assert s["arrived"] == [0, 1, 2] and s["success"] is False
    assert s["path_length_m"]["total"] == pytest.approx(6.0)
    assert s["path_length_m"]["per_uav"] == {"0": pytest.approx(2.0), "1": pytest.approx(2.0), "2": pytest.approx(2.0)}
    assert s["heading_changes"]["total"] == 0
    assert s["min_separation_m"] == pytest.approx(4.0)
    assert s["min_clearance_m"] == pytest.approx(19.0 - 4.0 - 2.0)
    assert s["formation_hold_share"] == 1.0
    assert s["ticks"] == 3 and s["sim_time_s"] == pytest.approx(0.2)
    clean = metrics.summarise(rows[:1] + [TickRow(1, 0.1, rows[-1].uav, ())], sc, 0.1)
    assert clean["success"] is True


def test_command_change_counts_flying_ticks_only():
    def row(k, cmds, modes=("flying", "flying")):
        return TickRow(k, k * 0.1, [UavRow(i, (0.0, 0.0), (0.0, 0.0), 0.0, c, m)
                                    for i, (c, m) in enumerate(zip(cmds, modes))], [])
    rows = [row(0, [(2.0, 0.0), (0.0, 0.0)]), row(1, [(0.0, 0.0), (0.0, 0.5)]),
            row(2, [(2.0, 0.0), (0.0, 0.0)], ("flying", "arrived")), row(3, [None, None])]
    c = metrics.command_change_mps(rows)
    # UAV 0 flips 2 -> 0 -> 2 m/s (two changes of 2.0), UAV 1 changes once by 0.5 before arriving
    assert c["max"] == 2.0 and c["p50"] == 2.0 and 0.5 < c["p99"] <= 2.0
    assert metrics.command_change_mps(rows[:1]) == {"p50": None, "p99": None, "max": None}


# --- tick by tick (the observer's TickMetrics) -----------------------------------------------

def _state(uav: int, tick: int, xy, start) -> UavState:
    return UavState(Header("r", "world", tick, tick, tick * 0.1), uav, (xy[0], xy[1], 3.0), (0.0, 0.0, 0.0),
                    0.0, start, (45.0, 0.0))


def test_tick_metrics_match_the_batch_metrics():
    rng = np.random.default_rng(3)
    starts = [(0.0, 0.0), (-3.4641016151377544, 2.0), (-3.4641016151377544, -2.0)]
    paths = {i: np.array(starts[i]) + np.cumsum(rng.normal(0.2, 0.1, (60, 2)), axis=0) for i in range(3)}
    paths[0][20:25] = paths[0][19]  # a hover: no heading, no change counted
    tm = metrics.TickMetrics()
    for k in range(60):
        out = tm.update({i: _state(i, k, paths[i][k], starts[i]) for i in range(3)})
    for i in range(3):
        assert tm.path_m[i] == pytest.approx(metrics.path_length_m(paths[i]))
        assert tm.heading_changes[i] == metrics.heading_changes(paths[i])
    assert out["min_separation_m"] == pytest.approx(metrics.min_separation_m({i: p[-1:] for i, p in paths.items()}))
    edges = metrics.design_edges(starts)
    last = np.stack([paths[i][-1] for i in range(3)])[None]
    assert out["formation_error_m"] == pytest.approx(np.abs(metrics.edge_lengths_m(last, edges) - metrics.D_M).max())
    # the run's own spacing: edges chosen and errors measured with it, not with the default 4 m
    tm.set_formation(3.0, 1.2)
    wide = metrics.design_edges(starts, 3.0, 1.2)
    assert wide == edges  # the same triangle of 4 m edges, within 3 +- 1.2
    again = tm.update({i: _state(i, 60, paths[i][-1], starts[i]) for i in range(3)})
    assert again["formation_error_m"] == pytest.approx(np.abs(metrics.edge_lengths_m(last, wide) - 3.0).max())
    assert again["formation_error_m"] != pytest.approx(out["formation_error_m"])


def test_clearance_and_speed_per_tick():
    ob = Obstacle("cylinder", 10.0, 0.0, 8.0, radius_m=1.5)
    tm = metrics.TickMetrics((ob,))
    a = UavState(Header("r", "world", 0, 0, 0.0), 0, (6.0, 0.0, 3.0), (1.2, 1.6, 0.0), 0.0, (0.0, 0.0), (45.0, 0.0))
    b = UavState(Header("r", "world", 0, 0, 0.0), 1, (10.0, 4.0, 3.0), (0.0, 0.0, 0.0), 0.0, (0.0, 4.0), (45.0, 4.0))
    out = tm.update({0: a, 1: b})
    assert out["min_clearance_m"] == pytest.approx(2.5)  # uav 1: 4 m from the axis, radius 1.5
    assert tm.speed_mps == {0: pytest.approx(2.0), 1: 0.0}
    assert "min_clearance_m" not in metrics.TickMetrics().update({0: a})  # no obstacles known
