"""The chaos schedule (`swarm up --chaos`) on simulated time: which process gets which signal when."""

from __future__ import annotations

import signal

import pytest

from swarm.core.errors import ConfigError
from swarm.runtime.chaos import ChaosRule, ChaosSchedule, parse

UAVS = ["uav-0", "uav-1", "uav-2", "uav-3"]


def fire(schedule: ChaosSchedule, times_s, running=UAVS) -> list[tuple[float, str, str]]:
    """(time, process, action) of every shot as simulated time steps through `times_s`."""
    return [(t, name, rule.action) for t in times_s for name, rule in schedule.due(t, list(running))]


def ticks(until_s: float, dt_s: float = 0.1) -> list[float]:
    return [round(k * dt_s, 10) for k in range(int(until_s / dt_s) + 1)]


def test_rules_parse_with_their_signals_and_counts():
    rules = parse("kill uav-2:at=4s; stop uav-1:at=3s ;cont uav-1:at=6.5s; term uav-*:every=5s,count=2")
    assert rules == [ChaosRule("kill", "uav-2", 4.0, None, 1), ChaosRule("stop", "uav-1", 3.0, None, 1),
                     ChaosRule("cont", "uav-1", 6.5, None, 1), ChaosRule("term", "uav-*", 5.0, 5.0, 2)]
    assert [r.sig for r in rules] == [signal.SIGKILL, signal.SIGSTOP, signal.SIGCONT, signal.SIGTERM]
    assert parse("kill world:every=2s")[0].count == 1_000_000  # every, without a count: no limit
    assert parse("") == [] and parse(" ; ") == []


@pytest.mark.parametrize("text, needle", [
    ("explode uav-1:at=3s", "ACTION one of kill, term, stop, cont"),
    ("kill uav-1", "is not 'ACTION TARGET:at=Ts'"),
    ("kill uav-1:at=soon", "is not 'ACTION TARGET:at=Ts'"),
    ("kill uav-1:every=0s", "every= needs a period > 0 s"),
])
def test_bad_rules_name_the_problem_and_the_fix(text, needle):
    with pytest.raises(ConfigError, match=needle) as exc:
        parse(text)
    assert "--chaos" in str(exc.value)


def test_at_fires_once_at_its_simulated_time():
    shots = fire(ChaosSchedule(parse("kill uav-2:at=4s; stop uav-1:at=3s; cont uav-1:at=6s"), 0), ticks(20))
    assert shots == [(3.0, "uav-1", "stop"), (4.0, "uav-2", "kill"), (6.0, "uav-1", "cont")]


def test_every_fires_each_period_up_to_its_count():
    shots = fire(ChaosSchedule(parse("kill uav-1:every=5s,count=3"), 0), ticks(40))
    assert shots == [(5.0, "uav-1", "kill"), (10.0, "uav-1", "kill"), (15.0, "uav-1", "kill")]


def test_a_rule_fires_at_most_once_per_call_and_catches_up_on_later_ones():
    schedule = ChaosSchedule(parse("kill uav-1:every=1s,count=3"), 0)
    assert len(schedule.due(10.0, UAVS)) == 1  # a jump past three periods: one shot now
    assert len(schedule.due(10.0, UAVS)) == 1 and len(schedule.due(10.0, UAVS)) == 1
    assert schedule.due(10.0, UAVS) == []  # count spent


def test_a_target_that_is_not_running_waits_for_it():
    schedule = ChaosSchedule(parse("kill uav-3:at=2s"), 0)
    assert schedule.due(2.0, ["uav-0", "uav-1"]) == []
    assert schedule.due(3.0, ["uav-0"]) == []
    (name, rule), = schedule.due(4.0, ["uav-0", "uav-3"])  # restarted: the shot still comes, once
    assert (name, rule.action) == ("uav-3", "kill") and schedule.due(5.0, ["uav-3"]) == []


def test_a_glob_draws_one_running_match_with_the_run_s_seed():
    text = "kill uav-*:every=1s,count=6"
    draws = {seed: [name for _, name, _ in fire(ChaosSchedule(parse(text), seed), ticks(10))] for seed in range(5)}
    assert all(len(d) == 6 and set(d) <= set(UAVS) for d in draws.values())
    again = [name for _, name, _ in fire(ChaosSchedule(parse(text), 3), ticks(10))]
    assert again == draws[3]  # the same seed draws the same processes
    assert len({tuple(d) for d in draws.values()}) > 1  # and the seed matters
    # the order the caller lists the running processes in does not change the draw
    shuffled = [name for _, name, _ in fire(ChaosSchedule(parse(text), 3), ticks(10), UAVS[::-1])]
    assert shuffled == draws[3]
    # only matching, running processes are drawn
    picked = fire(ChaosSchedule(parse("term uav-*:at=1s"), 0), ticks(2), ["world", "router", "uav-7"])
    assert picked == [(1.0, "uav-7", "term")]
