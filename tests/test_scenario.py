"""Scenario files: the shipped ones, wedge generation and every validation error."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core import scenario
from swarm.core.errors import ScenarioError


def test_paper_scenario_matches_algorithm_md():
    sc = scenario.load("paper")
    assert sc.n == 5 and sc.altitude_m == 3.0
    assert sc.starts_xy[3] == pytest.approx((-4 * math.sqrt(3), 4.0))
    assert sc.targets_xy[0] == (45.0, 0.0)
    assert [(o.x_m, o.y_m, o.radius_m) for o in sc.obstacles][0] == (14.0, 1.2, 1.5)
    for s, t in zip(sc.starts_xy, sc.targets_xy):
        for o in sc.obstacles:
            assert math.dist(s, (o.x_m, o.y_m)) - o.radius_m >= 6.0
            assert math.dist(t, (o.x_m, o.y_m)) - o.radius_m >= 6.0


def test_n_takes_the_first_slots():
    assert scenario.load("paper", 3).starts_xy == scenario.load("paper").starts_xy[:3]


def test_more_uavs_than_listed_generates_a_wedge_with_spacing_d():
    sc = scenario.load("open", 15)
    assert sc.n == 15 and len(set(sc.starts_xy)) == 15
    d = min(math.dist(a, b) for i, a in enumerate(sc.starts_xy) for b in sc.starts_xy[:i])
    assert d == pytest.approx(4.0)
    assert all(t[0] - s[0] == 45.0 for s, t in zip(sc.starts_xy, sc.targets_xy))


@pytest.mark.parametrize("text,needle", [
    ("name = ", "not valid TOML"),
    ("starts = [[0.0, 0.0]]", "targets"),
    ("starts = [[0.0]]\ngoal_offset = [1.0, 0.0]", "pair"),
    ("starts = [[0.0, 0.0]]\ngoal_offset = [1.0, 0.0]\naltitude = -1", "altitude"),
    ("starts = [[0.0, 0.0]]\ntargets = [[1.0, 0.0], [2.0, 0.0]]", "targets for"),
    ("starts = [[0.0, 0.0]]\ngoal_offset = [10.0, 0.0]\n[[obstacles]]\nx = 10.0\ny = 0.0\nradius = 1.0", "inside obstacle"),
    ("starts = [[0.0, 0.0]]\ngoal_offset = [10.0, 0.0]\n[[obstacles]]\nshape = 'cone'\nx = 5.0\ny = 5.0", "shape"),
    ("starts = [[0.0, 0.0]]\ngoal_offset = [10.0, 0.0]\n[[obstacles]]\nx = 5.0\ny = 5.0\nradius = -2", "radius"),
    ("starts = [[0.0, 0.0], [0.0, 0.0]]\ngoal_offset = [10.0, 0.0]", "share the start"),
    ("starts = [[0.0, 'a']]\ngoal_offset = [10.0, 0.0]", "finite number"),
])
def test_invalid_scenarios_name_the_problem(text, needle):
    with pytest.raises(ScenarioError, match=needle):
        scenario.parse(text, "test.toml")


def test_missing_file_and_bad_n():
    with pytest.raises(ScenarioError, match="neither a built-in"):
        scenario.load("/no/such/file.toml")
    with pytest.raises(ScenarioError, match="--n 0"):
        scenario.load("paper", 0)
    with pytest.raises(ScenarioError, match="--n 51"):
        scenario.load("paper", 51)


def test_box_obstacles_have_a_circumscribed_footprint():
    sc = scenario.parse("starts = [[0.0, 0.0]]\ngoal_offset = [20.0, 0.0]\n[[obstacles]]\nshape = 'box'\n"
                        "x = 10.0\ny = 5.0\nsize = [2.0, 4.0, 6.0]\nyaw = 0.5", "t.toml")
    assert sc.obstacles[0].footprint_radius_m == pytest.approx(math.hypot(1, 2))
    assert sc.obstacles[0].height_m == 6.0


def test_to_toml_reads_back_as_the_same_scenario():
    sc = scenario.load("paper", 12)
    back = scenario.parse(scenario.to_toml(sc), "back.toml")
    assert (back.name, back.altitude_m, back.starts_xy, back.targets_xy, back.obstacles) == \
        (sc.name, sc.altitude_m, sc.starts_xy, sc.targets_xy, sc.obstacles)


@pytest.mark.parametrize("count", [4, 6, 10])
@pytest.mark.parametrize("seed", [0, 1, 7])
def test_random_layouts_keep_every_rule_of_the_family(count, seed):
    sc = scenario.load(f"random-{count}", 5, seed)
    paper = scenario.load("paper")
    assert sc.starts_xy == paper.starts_xy and sc.targets_xy == paper.targets_xy
    obs = sc.obstacles
    assert len(obs) == count and sc.name == f"random-{count}-s{seed}"
    for o in obs:
        assert 0.8 <= o.radius_m <= 1.5 and 10.0 <= o.x_m <= 33.0 and -7.0 <= o.y_m <= 7.0
        for p in paper.starts_xy + paper.targets_xy:
            assert math.dist(p, (o.x_m, o.y_m)) - o.radius_m >= 6.0
    for i, a in enumerate(obs):
        for b in obs[:i]:
            assert math.dist((a.x_m, a.y_m), (b.x_m, b.y_m)) - a.radius_m - b.radius_m >= 2 * 0.3 + 1.0
    assert any(abs(o.y_m) < o.radius_m for o in obs)  # one on the leader's straight line
    for s, t in zip(sc.starts_xy, sc.targets_xy):
        assert scenario._solvable(s, t, obs)


def test_random_layouts_depend_on_seed_and_count_only():
    a = scenario.load("random-6", 1, 3)
    assert a.obstacles == scenario.load("random-6", 5, 3).obstacles == scenario.load("random-6", 12, 3).obstacles
    assert a.obstacles != scenario.load("random-6", 1, 4).obstacles


def test_the_solvability_check_sees_a_closed_ring_and_a_gap_in_it():
    ring = [scenario.Obstacle("cylinder", 45.0 + 5 * math.cos(a), 5 * math.sin(a), 8.0, radius_m=0.8)
            for a in (2 * math.pi * k / 40 for k in range(40))]  # 0.79 m apart: closed
    assert not scenario._solvable((0.0, 0.0), (45.0, 0.0), ring)
    assert scenario._solvable((0.0, 0.0), (45.0, 0.0), ring[3:])  # a 0.9 m wide way in
    boxes = [scenario.Obstacle("box", 45.0 + 5 * math.cos(a), 5 * math.sin(a), 8.0, size_m=(1.0, 2.0, 8.0), yaw_rad=a)
             for a in (2 * math.pi * k / 20 for k in range(20))]  # turned boxes, 2 m long on 1.57 m apart
    assert not scenario._solvable((0.0, 0.0), (45.0, 0.0), boxes)
    assert scenario._solvable((0.0, 0.0), (45.0, 0.0), [scenario.Obstacle("cylinder", 20.0, 0.0, 8.0, radius_m=1.5)])


@settings(max_examples=120, deadline=None)
@given(st.sampled_from(scenario.builtin_names() + ["random-4", "random-6", "random-10"]),
       st.integers(1, scenario.MAX_UAVS), st.integers(0, 5))
def test_every_n_up_to_50_keeps_the_scenarios_rules(name, n, seed):
    """Every built-in and random-K layout loads for every n; generated starts and slots keep
    6 m surface clearance from every obstacle, the wedge's spacing and one shared goal offset."""
    sc = scenario.load(name, n, seed)
    listed = scenario.load(name, None, seed)
    assert sc.n == n and len(sc.targets_xy) == n
    assert sc.obstacles == listed.obstacles  # the layout never depends on n
    k = min(n, listed.n)
    assert sc.starts_xy[:k] == listed.starts_xy[:k]
    offsets = {(round(t[0] - s[0], 9), round(t[1] - s[1], 9)) for s, t in zip(sc.starts_xy, sc.targets_xy)}
    assert len(offsets) == 1  # the formation flies as one: every slot is its start plus the same offset
    (dx, dy), = offsets
    assert dx >= 45.0 and dy == 0.0  # the scenario's heading; the goal lies at least as far
    for p in sc.starts_xy + sc.targets_xy:
        for o in sc.obstacles:
            assert math.dist(p, (o.x_m, o.y_m)) - o.footprint_radius_m >= 6.0
    gaps = [math.dist(a, b) for i, a in enumerate(sc.starts_xy) for b in sc.starts_xy[:i]]
    assert min(gaps, default=sc.spacing_m) >= sc.spacing_m - 1e-9


def test_fifty_in_the_paper_scenario_fly_further_not_into_a_cylinder():
    sc = scenario.load("paper", 50)
    assert sc.targets_xy[0][0] - sc.starts_xy[0][0] > 45.0  # the goal moved on, past the field
    assert set(scenario.load("paper", 16).starts_xy) <= set(scenario.wedge(21, 4.0))  # a filled wedge
