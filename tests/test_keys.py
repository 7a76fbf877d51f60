"""The key registry and the spatial-cell scheme."""

import math

import pytest

from swarm import bus, keys
from swarm.errors import ConfigError


def test_every_key_carries_the_run_id_and_is_unique():
    templates = [t.template for t in keys.TOPICS]
    assert len(set(templates)) == len(templates)
    for topic in keys.TOPICS:
        values = {f: 3 for f in topic.fields}
        k = keys.key(topic, "runA", **values)
        assert k.startswith("swarm/runA/")
        assert keys.topic_of(k) is topic


def test_observers_read_only_lanes_that_drop_and_that_nothing_blocking_shares():
    """Zenoh queues each priority apart, and a blocking message holds up the dropping ones of its
    priority: every lane an observer reads drops, and no blocking lane has its priority."""
    read = {t.prio for t in keys.OBSERVER_TOPICS}
    assert all(bus._CONGESTION[p] is bus.zenoh.CongestionControl.DROP for p in read)
    blocking = {p for p, c in bus._CONGESTION.items() if c is not bus.zenoh.CongestionControl.DROP}
    assert not {int(bus._PRIORITY[p]) for p in read} & {int(bus._PRIORITY[p]) for p in blocking}
    assert keys.CAMERA not in keys.OBSERVER_TOPICS and keys.STATE not in keys.OBSERVER_TOPICS
    assert [t.msg for t in (keys.OBS_TICK, keys.OBS_STATE, keys.OBS_CAMERA)] == \
        [keys.TICK.msg, keys.STATE.msg, keys.CAMERA.msg]


def test_pattern_wildcards_missing_placeholders():
    assert keys.pattern(keys.CMD, "r") == "swarm/r/uav/*/cmd"
    assert keys.pattern(keys.NBR, "r", cx=-1, cy=2) == "swarm/r/nbr/-1/2/*"


def test_key_requires_every_placeholder():
    with pytest.raises(ValueError):
        keys.key(keys.CMD, "r")


@pytest.mark.parametrize("bad", ["", "a/b", "a*", "x" * 65, "white space"])
def test_bad_run_ids_are_refused(bad):
    with pytest.raises(ConfigError):
        keys.check_run_id(bad)


def test_alive_keys_parse_back():
    k = keys.alive_key("r", keys.Role.UAV, 4)
    assert keys.parse_alive(k) == (keys.Role.UAV, "4")
    assert keys.parse_alive("swarm/r/alive/pilot/4") is None
    assert keys.parse_alive("swarm/r/uav/4/state") is None


def test_cells_floor_negative_coordinates():
    assert keys.cell_of(0.0, 0.0, 6.2) == (0, 0)
    assert keys.cell_of(-0.01, 6.2, 6.2) == (-1, 1)
    assert len(set(keys.cells_around((0, 0)))) == (2 * keys.CELL_SPLIT + 1) ** 2


def test_block_of_the_older_position_covers_the_heard_radius():
    """States of tick k-1 are used from UAVs within the heard radius of the agent's k-1 position;
    the block of its k-2 position (still subscribed then) holds all of them."""
    r, step = 6.0, 0.2
    heard = keys.heard_radius_m(r, step)
    side = keys.cell_side_m(heard, step)
    assert heard >= r + 2 * step
    for px, py in [(0.01, 0.01), (side - 0.01, side - 0.01), (3.0, side - 1e-3), (-0.1, 0.1)]:
        block = set(keys.cells_around(keys.cell_of(px, py, side)))
        for a in range(0, 360, 15):
            qx, qy = px + step * math.cos(math.radians(a)), py + step * math.sin(math.radians(a))
            for b in range(0, 360, 10):
                nx = qx + (heard - 1e-9) * math.cos(math.radians(b))
                ny = qy + (heard - 1e-9) * math.sin(math.radians(b))
                assert keys.cell_of(nx, ny, side) in block


def test_plain_side_r_would_miss_some():
    r, step = 6.0, 0.2
    side = r / keys.CELL_SPLIT
    block = set(keys.cells_around(keys.cell_of(side - 0.01, 0.5, side)))
    assert keys.cell_of(side - 0.01 + step + r - 0.05, 0.5, side) not in block
