"""The key registry."""

import pytest

from swarm.core import bus, keys
from swarm.core.errors import ConfigError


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


def test_a_realtime_run_drops_on_every_lane_and_lockstep_blocks_on_control_and_frames():
    """Realtime: a late message is superseded, so nothing may hold the router back for everyone;
    lockstep needs every state and frame."""
    drop = bus.zenoh.CongestionControl.DROP
    assert all(bus.congestion(p, realtime=True) is drop for p in keys.Prio)
    assert {p for p in keys.Prio if bus.congestion(p, realtime=False) is not drop} == {keys.Prio.CONTROL, keys.Prio.FRAME}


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


def test_every_topic_s_lane_is_one_the_bus_maps():
    from swarm.core import bus

    assert {t.prio for t in keys.TOPICS} == set(keys.Prio) == set(bus._PRIORITY) == set(bus._CONGESTION)
