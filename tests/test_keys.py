"""The key registry."""

import pytest

from swarm import keys
from swarm.errors import ConfigError


def test_every_key_carries_the_run_id_and_is_unique():
    templates = [t.template for t in keys.TOPICS]
    assert len(set(templates)) == len(templates)
    for topic in keys.TOPICS:
        values = {f: 3 for f in topic.fields}
        k = keys.key(topic, "runA", **values)
        assert k.startswith("swarm/runA/")
        assert keys.topic_of(k) is topic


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
    from swarm import bus

    assert {t.prio for t in keys.TOPICS} == set(keys.Prio) == set(bus._PRIORITY) == set(bus._CONGESTION)
