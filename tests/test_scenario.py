"""Scenario files: the shipped ones, wedge generation and every validation error."""

import math

import pytest

from swarm import scenario
from swarm.errors import ScenarioError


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
