"""Stalls: the router (`swarm router`, a child of `swarm up`) frozen (SIGSTOP) for seconds, past
the Zenoh lease of 1 s, then woken; a router frozen for good, which `swarm up` kills and starts
again (the world's freeze: examples/tests/test_world_frozen_and_resumed.py). The lockstep record
is the untouched run's to the last bit, and no UAV is reported lost, restarted or silent for it."""

from __future__ import annotations

import time

import pytest
import rerun.chunk as rr_chunk

pytestmark = pytest.mark.slow

FALSE_EVENTS = ("lost", "restarted", "silent")


def _freeze(s, name: str, seconds: float) -> None:
    s.kill(name, signal="STOP")
    time.sleep(seconds)
    s.kill(name, signal="CONT")


def _same_as_untouched(s, swarm_evaluator) -> None:
    summary = s.wait_done(timeout=300)
    assert summary["success"], summary["reason"]
    assert summary["rejected_messages"] == 0, summary["rejected_by_reason"]
    untouched = swarm_evaluator(s)
    assert [[u.pos for u in r.uav] for r in s.ticks()] == [[u.pos for u in r.uav] for r in untouched.rows]
    assert [e for e in s.events() if e.kind in FALSE_EVENTS] == []


def test_a_router_frozen_for_three_seconds_leaves_the_run_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    _freeze(s, "router", 3.0)
    _same_as_untouched(s, swarm_evaluator)
    assert "router link lost" in s.log("world") and "router link back" in s.log("world")


def test_a_router_frozen_for_good_is_killed_restarted_and_the_run_unchanged(swarm, swarm_evaluator):
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    old = s.kill("router", signal="STOP")              # never woken: swarm up must notice
    _same_as_untouched(s, swarm_evaluator)
    assert "unreachable for 5 s: frozen; killing it" in s.log("supervisor")
    router = next(p for p in s.summary()["processes"] if p["name"] == "router")
    assert router["restarts"] == 1 and router["pid"] != old


# what Rust's panic hook writes when a thread of Zenoh's router panics (seen under link faults)
ZENOH_PANIC = b"thread 'rx-0' panicked at zenoh/src/net/routing/dispatcher/resource.rs:486:27:\n"


def test_a_router_whose_zenoh_thread_panicked_exits_and_swarm_up_starts_another(swarm, swarm_evaluator):
    """The panic line written to the router's own stderr (/proc/PID/fd/2, as one of its threads
    would): it exits, `swarm up` starts a new router, and the run is the untouched one's."""
    s = swarm(n=3, scenario="open", planner="oapf")
    s.wait_tick(40, timeout=120)
    old = next(p["pid"] for p in s.ps() if p["name"] == "router")
    with open(f"/proc/{old}/fd/2", "wb") as err:
        err.write(ZENOH_PANIC)
    _same_as_untouched(s, swarm_evaluator)
    assert ZENOH_PANIC.decode().strip() in s.log("router")
    assert "a thread of Zenoh's router panicked (above): exiting" in s.log("router")
    router = next(p for p in s.summary()["processes"] if p["name"] == "router")
    assert router["restarts"] == 1 and router["pid"] != old



def _state_ticks(rrd) -> dict[str, list[int]]:
    """The tick of every logged pose row, per UAV entity of a recording."""
    out: dict[str, list[int]] = {}
    for ch in rr_chunk.RrdReader(rrd).stream():
        if not ch.is_static and ch.entity_path.count("/") == 3 and ch.entity_path.startswith("/world/uav/"):
            out.setdefault(ch.entity_path, []).extend(ch.to_record_batch().column("tick").to_pylist())
    return out


def _wait_recorded(rrd, tick: int, timeout: float) -> None:
    """Until every UAV's pose of `tick` or later is in the recording still being written."""
    deadline = time.monotonic() + timeout
    while True:
        poses = _state_ticks(rrd) if rrd.exists() else {}
        if len(poses) == 3 and all(max(t) >= tick for t in poses.values()):
            return
        assert time.monotonic() < deadline, f"the recording never reached tick {tick}: {poses and {e: max(t) for e, t in poses.items()}}"
        time.sleep(0.5)


# 90 m east (about 450 ticks): the run outlasts the observer's freezes however fast the machine
LONG_OPEN = """
name = "long-open"
altitude = 3.0
starts = [[0.0, 0.0], [-3.4641016151377544, 2.0], [-3.4641016151377544, -2.0]]
goal_offset = [90.0, 0.0]
"""


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # the live file, read while it is written
def test_a_frozen_observer_never_holds_the_swarm_back(swarm, swarm_evaluator, tmp_path):
    """A recording observer frozen for 3 s, then (after a killed and resumed world published its
    first tick again) frozen to the world's end: the record is the untouched run's to the last
    bit, and each UAV's pose of a tick is in the recording once."""
    rrd = tmp_path / "run.rrd"
    (tmp_path / "long.toml").write_text(LONG_OPEN)
    s = swarm(n=3, scenario=tmp_path / "long.toml", planner="oapf", restart="on-failure", record=rrd)
    s.wait_tick(20, timeout=120)
    _freeze(s, "observer", 3.0)
    woken = len(s.ticks())
    s.wait_tick(woken + 20, timeout=120)
    s.kill("world")                                    # SIGKILL: the resumed world replays its tick
    killed = len(s.ticks())
    s.wait_tick(killed + 20, timeout=120)
    # the observer, just woken, may lag the world: freeze it again only once its file is past the resume
    _wait_recorded(rrd, killed + 10, timeout=120)
    s.kill("observer", signal="STOP")                  # to the end of the world
    deadline = time.monotonic() + 300
    while not any(p["name"] == "world" and p["state"] == "exited" for p in s.ps()):
        assert time.monotonic() < deadline, "the world did not end"
        time.sleep(0.5)
    s.kill("observer", signal="CONT")                  # so it can finish its file
    _same_as_untouched(s, swarm_evaluator)
    poses = _state_ticks(rrd)
    assert sorted(poses) == [f"/world/uav/{i}" for i in range(3)]
    for entity, ticks in poses.items():
        assert len(ticks) == len(set(ticks)), f"{entity}: a tick logged twice"
        # from the start, after the first freeze and after the resume
        assert min(ticks) < 20 and max(ticks) >= killed + 10, (entity, woken, killed, max(ticks))
