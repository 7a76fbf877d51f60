"""The world's barrier (world/barrier.py) on a fake clock, without Zenoh: the cases the slow
multi-process tests (test_faults, test_stalls, test_link_faults) exercise through real runs."""

from __future__ import annotations

import dataclasses

import pytest
from conftest import FakeClock

from swarm.core.errors import ConfigError
from swarm.core.messages import Command, EventKind, Header
from world.barrier import SLICE_S, Barrier, BarrierTimes

T = BarrierTimes()  # barrier_timeout 2 s, confirm 0.5 s, settle 3 s, rejoin 10 s, republish delay 0.3 s



def cmd(uav: int, tick: int, vx: float = 1.0, sender: str | None = None) -> Command:
    return Command(Header("r", sender or f"uav-{uav}", tick + 1, tick, tick * 0.1), uav, (vx, 0.0))


def barrier(n: int = 3, lockstep: bool = True, accepted: list | None = None):
    clock = FakeClock(100.0)
    b = Barrier(range(n), clock, T, lockstep,
                on_accept=None if accepted is None else (lambda c, tick: accepted.append((c.uav_id, tick))))
    for i in range(n):
        b.on_token(i, True)
    return b, clock


def answer_all(b: Barrier, tick: int, uavs) -> None:
    for i in uavs:
        assert b.offer(cmd(i, tick)) is None


def kinds(events) -> list[tuple[EventKind, int]]:
    return [(e.kind, e.uav_id) for e in events]


# --- admission ---------------------------------------------------------------------------

def test_admission_refuses_unknown_spoofed_future_stale_and_conflicting_commands():
    accepted: list = []
    b, _ = barrier(accepted=accepted)
    b.open_tick(0)
    answer_all(b, 0, [0, 1, 2])
    b.open_tick(1)
    assert b.offer(cmd(7, 1)) == "unknown_uav"
    assert b.offer(cmd(0, 1, sender="uav-1")) == "wrong_sender"
    assert b.offer(cmd(0, 2)) == "future_tick"
    assert b.offer(cmd(0, 0)) is None  # the agent's re-send of its tick-0 command: no fault
    assert b.offer(cmd(0, 0, vx=0.5)) == "stale_tick"  # tick 0, but not what was admitted
    assert b.offer(cmd(1, 1)) is None
    assert b.offer(cmd(1, 1)) is None  # the same command again (a re-send): no fault
    assert b.offer(cmd(1, 1, vx=-1.0)) == "duplicate"
    assert accepted == [(0, 0), (1, 0), (2, 0), (1, 1)]  # each admitted once, with the open tick
    assert b.poll().commands is None  # refused commands do not count: UAVs 0 and 2 still awaited


def test_realtime_keeps_the_newest_command_and_drops_stale_ones():
    b, _ = barrier(2, lockstep=False)
    b.open_tick(5)
    assert b.offer(cmd(0, 5, vx=1.0)) is None
    assert b.offer(cmd(0, 3, vx=2.0)) is None  # older than the one kept: ignored, not a fault
    assert b.offer(cmd(1, 2)) is None
    assert b.offer(cmd(1, 6)) == "future_tick"
    fly, newest = b.latest(5)
    assert {i: c.vel_cmd_xy for i, c in fly.items()} == {0: (1.0, 0.0), 1: (1.0, 0.0)}
    assert newest == {0: 5, 1: 2}
    fly, newest = b.latest(6)
    assert set(fly) == {0} and newest == {0: 5, 1: 2}  # UAV 1's tick-2 command is 4 ticks old: it brakes


def test_realtime_flies_a_command_as_long_as_it_was_planned_for():
    b, _ = barrier(2, lockstep=False)
    b.open_tick(10)
    planned = dataclasses.replace(cmd(0, 2), horizon_ticks=8)  # planned for ticks 2 to 10
    assert b.offer(planned) is None
    assert b.offer(dataclasses.replace(cmd(1, 2), horizon_ticks=500)) is None  # claims too much
    assert set(b.latest(10)[0]) == {0, 1}
    assert set(b.latest(11)[0]) == {1}  # UAV 0's is older than planned: it brakes
    assert set(b.latest(22)[0]) == {1}
    assert set(b.latest(23)[0]) == set()  # nothing is flown past max_horizon_ticks (20)


# --- waiting and silence -----------------------------------------------------------------

def test_a_live_but_slow_agent_is_waited_for_however_long_reported_silent_once():
    b, clock = barrier()
    b.open_tick(0)
    answer_all(b, 0, [0, 2])
    first = b.poll()
    assert first.commands is None and not first.silent and not first.again
    clock.t += T.barrier_timeout_s - 0.01
    assert b.poll() == first  # just before the timeout: nothing to do yet
    clock.t += 0.02
    loud = b.poll()
    assert kinds(loud.silent) == [(EventKind.SILENT, 1)] and loud.again
    republished = 0
    for _ in range(300):  # 10 minutes later, still waited for; the tick re-sent every timeout
        clock.t += 2.0
        res = b.poll()
        assert res.commands is None and not res.silent
        republished += res.again
    assert republished == 300
    assert b.offer(cmd(1, 0)) is None
    assert sorted(b.poll().commands) == [0, 1, 2]


def test_silence_is_counted_from_the_first_wait_not_while_the_link_is_down():
    b, clock = barrier(2)
    b.open_tick(0)
    assert b.poll().commands is None  # the wait starts here
    b.on_link(False)
    clock.t += 30.0
    res = b.poll()
    assert not res.silent and not res.again  # the link is down: nobody is silent, nothing is sent
    assert b.on_link(True)
    clock.t += T.republish_delay_s
    res = b.poll()
    assert res.again and not res.silent  # the tick again once the link is back
    clock.t += T.barrier_timeout_s
    assert kinds(b.poll().silent) == [(EventKind.SILENT, 0), (EventKind.SILENT, 1)]


def test_after_the_link_returns_the_tick_is_sent_again_twice_before_anyone_is_silent():
    """Once the returning clients may have declared their subscriptions again, and once more for
    one slower to (a busy machine); a sample re-sent at the first may go unheard."""
    b, clock = barrier(2)
    b.open_tick(0)
    b.poll()
    b.on_link(False)
    clock.t += 5.0
    b.on_link(True)
    sent = []
    for _ in range(15):  # up to 1.875 s after the return, every 1/8 s (exact in binary)
        clock.t += 0.125
        res = b.poll()
        assert not res.silent and res.commands is None
        sent.append(res.again)
    # the first looks at or after 0.3 s and 0.3 + 1.0 s
    assert [0.125 * (k + 1) for k, again in enumerate(sent) if again] == [0.375, 1.375]
    clock.t += 0.25  # past the timeout from the return: silent, the tick sent once more
    res = b.poll()
    assert kinds(res.silent) == [(EventKind.SILENT, 0), (EventKind.SILENT, 1)] and res.again


def test_a_waited_stall_of_this_process_republishes_the_tick(monkeypatch):
    b, clock = barrier(1)
    b.open_tick(0)
    monkeypatch.setattr(b._cv, "wait", lambda timeout=None: setattr(clock, "t", clock.t + 5.0))
    res = b.wait()  # the process is frozen for 5 s inside this wait
    assert res.commands is None and not res.again
    clock.t += T.republish_delay_s
    res = b.poll()
    assert res.again and not res.silent  # a stall is a link event: silence counts from it


def test_wait_returns_at_once_when_every_command_is_in():
    b, _ = barrier(2)
    b.open_tick(0)
    answer_all(b, 0, [0, 1])
    res = b.wait()
    assert sorted(res.commands) == [0, 1] and res.commands[0] == cmd(0, 0)


def test_a_wait_with_nothing_to_do_lasts_at_most_a_slice(monkeypatch):
    b, _ = barrier(1)
    b.open_tick(0)
    asked: list[float] = []
    monkeypatch.setattr(b._cv, "wait", lambda timeout=None: asked.append(timeout))
    b.wait()
    assert asked == [SLICE_S]


# --- vanished tokens ---------------------------------------------------------------------

def test_a_vanished_token_is_lost_after_confirm_and_not_waited_for():
    b, clock = barrier()
    b.open_tick(0)
    answer_all(b, 0, [0, 2])
    clock.t += 5.0  # the link was fine for the settle time before
    b.on_token(1, False)
    clock.t += T.confirm_s - 0.01
    assert b.poll().commands is None  # not judged yet
    clock.t += 0.02
    res = b.poll()
    assert sorted(res.commands) == [0, 2]  # dropped: the tick goes on without it
    assert b.lost() == {1} and b.live() == (0, 2)
    assert kinds(b.open_tick(1)) == [(EventKind.LOST, 1)]
    answer_all(b, 1, [0, 2])
    assert sorted(b.poll().commands) == [0, 2]


def test_a_realtime_run_ends_without_a_lost_uav_only_rejoin_s_after_its_loss():
    for lockstep in (True, False):
        b, clock = barrier(lockstep=lockstep)
        b.open_tick(0)
        clock.t += 5.0  # the link was fine for the settle time before
        b.on_token(1, False)
        clock.t += T.confirm_s
        b.poll()
        assert b.lost() == {1}
        # lockstep ends without it at once (the record equals the evaluator's); realtime waits
        assert b.settled_lost() == ({1} if lockstep else frozenset())
        clock.t += T.rejoin_s
        assert b.settled_lost() == {1}
    b, clock = barrier(lockstep=False)
    b.open_tick(0)
    clock.t += 5.0
    b.on_token(2, False)
    clock.t += T.confirm_s
    b.poll()
    clock.t += T.rejoin_s / 2
    b.on_token(2, True)  # its link came back: it flies on
    assert b.lost() == frozenset() and b.settled_lost() == frozenset()
    b.on_token(2, False)  # and lapsed again: the wait starts anew
    clock.t += T.confirm_s
    b.poll()
    clock.t += T.rejoin_s - 0.1
    assert b.lost() == {2} and b.settled_lost() == frozenset()
    clock.t += 0.2
    assert b.settled_lost() == {2}


def test_a_token_gone_with_the_link_is_awaited_until_rejoin_s_after_the_link_returns():
    b, clock = barrier(2)
    b.open_tick(0)
    answer_all(b, 0, [0])
    clock.t += 5.0
    b.on_link(False)
    b.on_token(1, False)
    clock.t += 60.0  # the link is down for a minute: UAV 1 is not judged lost
    assert b.poll().commands is None and b.lost() == frozenset()
    b.on_link(True)
    clock.t += T.rejoin_s - 0.1
    assert b.poll().commands is None and b.lost() == frozenset()
    clock.t += 0.2  # not back within rejoin_s of the link's return: lost
    assert sorted(b.poll().commands) == [0]
    assert b.lost() == {1}
    ev = b.open_tick(1)
    assert kinds(ev) == [(EventKind.LOST, 1)] and "link's return" in ev[0].detail


def test_a_token_back_after_the_link_is_not_lost_and_the_tick_is_sent_again():
    b, clock = barrier(2)
    b.open_tick(0)
    answer_all(b, 0, [0])
    clock.t += 5.0
    b.on_token(1, False)
    b.on_link(False)  # its token went with the link (within settle_s)
    clock.t += 1.0
    b.poll()
    b.on_link(True)
    clock.t += 1.0
    b.on_token(1, True)
    clock.t += T.rejoin_s  # past the rejoin time: it is back, so it is waited for, not lost
    res = b.poll()
    assert res.commands is None and res.again and b.lost() == frozenset()
    assert b.offer(cmd(1, 0)) is None
    assert sorted(b.poll().commands) == [0, 1]


def test_a_lost_agent_that_comes_back_rejoins_once_it_answers():
    b, clock = barrier(2)
    b.open_tick(0)
    clock.t += 5.0
    b.on_token(1, False)
    clock.t += T.confirm_s
    answer_all(b, 0, [0])
    assert sorted(b.poll().commands) == [0]
    b.open_tick(1)
    b.on_token(1, True)  # restarted during tick 1: it missed the tick's state
    assert b.lost() == frozenset() and b.live() == (0, 1)
    answer_all(b, 1, [0])
    assert sorted(b.poll().commands) == [0]  # not waited for in the tick it came back in
    assert kinds(b.open_tick(2)) == [(EventKind.RESTARTED, 1)]
    answer_all(b, 2, [0])
    assert sorted(b.poll().commands) == [0]  # still joining: it has not answered a tick yet
    assert b.offer(cmd(1, 2)) is None
    b.open_tick(3)
    answer_all(b, 3, [0])
    assert b.poll().commands is None  # it answered once: waited for from now on
    answer_all(b, 3, [1])
    assert sorted(b.poll().commands) == [0, 1]


def test_a_resumed_run_keeps_its_lost_uavs_unless_their_agents_are_back():
    b = Barrier(range(3), FakeClock(100.0), T)
    b.on_token(0, True)
    b.on_token(1, True)  # UAV 2's agent has not come back
    b.restore_lost([1, 2])
    assert b.lost() == {2}  # UAV 1's token is alive: it is back
    b.wait_for_agents(0.0)  # a lost UAV is not waited for at the start


# --- start and realtime silence ----------------------------------------------------------

def test_missing_agents_at_the_start_are_named():
    b = Barrier(range(3), FakeClock(100.0), T)
    b.on_token(1, True)
    with pytest.raises(ConfigError, match=r"agents \[0, 2\] did not come alive"):
        b.wait_for_agents(0.0)
    b.on_token(0, True)
    b.on_token(2, True)
    b.wait_for_agents(0.0)  # all there: returns at once


def test_realtime_silence_is_reported_once_per_episode():
    b, _ = barrier(2, lockstep=False)
    b.open_tick(0)
    answer_all(b, 0, [0, 1])
    for tick in range(1, 12):
        b.open_tick(tick)
        assert b.offer(cmd(0, tick)) is None
        out = b.silence(tick, after_ticks=10)
        assert kinds(out) == ([(EventKind.SILENT, 1)] if tick == 10 else []), tick
    assert b.offer(cmd(1, 11)) is None
    b.open_tick(12)
    assert b.silence(12, after_ticks=10) == []  # it answered: the episode is over
    for tick in range(13, 23):
        b.open_tick(tick)
    assert kinds(b.silence(22, after_ticks=10)) == [(EventKind.SILENT, 0), (EventKind.SILENT, 1)]


# --- a restart the supervisor announces (lockstep under --restart) -------------------------

RW = BarrierTimes(restart_wait_s=30.0)  # restart notice 2 s


def restart_barrier():
    clock = FakeClock(100.0)
    b = Barrier(range(2), clock, RW, lockstep=True)
    for i in range(2):
        b.on_token(i, True)
    b.open_tick(0)
    answer_all(b, 0, [0, 1])
    b.open_tick(1)
    assert b.offer(cmd(0, 1)) is None
    return b, clock


def test_an_announced_restart_is_waited_for_and_the_run_goes_on_without_a_loss():
    b, clock = restart_barrier()
    b.on_token(1, False)  # UAV 1's agent died ...
    b.on_restart_notice(1, True)  # ... and the supervisor restarts it
    clock.t += T.confirm_s + 0.1
    res = b.poll()
    assert kinds(res.events) == [(EventKind.LOST, 1)] and res.commands is None
    clock.t += 25.0  # far past the barrier timeout: still waited for, never reported silent
    assert b.poll().silent == () and b.poll().commands is None
    b.on_token(1, True)  # the new agent is up
    b.on_restart_notice(1, False)
    assert b.offer(cmd(1, 1)) is None
    assert set(b.poll().commands) == {0, 1}
    assert b.lost() == frozenset()
    assert kinds(b.open_tick(2)) == [(EventKind.RESTARTED, 1)]


def test_a_vanished_agent_without_an_announced_restart_is_lost_after_the_notice_window():
    b, clock = restart_barrier()
    b.on_token(1, False)  # frozen past its lease: the supervisor restarts nothing
    clock.t += T.confirm_s + 1.0
    assert b.poll().events == () and b.lost() == frozenset()  # a notice may still come
    clock.t += RW.restart_notice_s
    assert set(b.poll().commands) == {0}  # lost: the tick goes on without it
    assert b.lost() == {1}
    assert kinds(b.open_tick(2)) == [(EventKind.LOST, 1)]


def test_a_restart_that_does_not_come_back_in_time_is_lost_with_one_event():
    b, clock = restart_barrier()
    b.on_token(1, False)
    b.on_restart_notice(1, True)
    clock.t += T.confirm_s + 0.1
    assert kinds(b.poll().events) == [(EventKind.LOST, 1)]
    clock.t += RW.restart_wait_s
    assert set(b.poll().commands) == {0} and b.lost() == {1}
    assert b.open_tick(2) == []  # its `lost` event went out when its token vanished


def test_a_restart_the_supervisor_gives_up_is_lost_at_once_not_after_the_whole_wait():
    b, clock = restart_barrier()
    clock.t += T.settle_s + 1.0  # a steady link
    b.on_token(1, False)
    b.on_restart_notice(1, True)
    clock.t += T.confirm_s + 0.1
    assert kinds(b.poll().events) == [(EventKind.LOST, 1)]
    b.on_restart_notice(1, False)  # its restarts are used up: the supervisor drops the notice
    clock.t += T.confirm_s / 2
    assert b.poll().commands is None  # a returning token would still be in time
    clock.t += T.confirm_s
    assert set(b.poll().commands) == {0} and b.lost() == {1}  # far inside restart_wait_s (30 s)


def test_a_restart_notice_dropped_because_the_new_agent_is_up_loses_nothing():
    b, clock = restart_barrier()
    clock.t += T.settle_s + 1.0
    b.on_token(1, False)
    b.on_restart_notice(1, True)
    clock.t += T.confirm_s + 0.1
    b.poll()
    b.on_token(1, True)  # the new agent's token, then the supervisor drops its notice
    b.on_restart_notice(1, False)
    clock.t += 5.0
    assert b.offer(cmd(1, 1)) is None
    assert set(b.poll().commands) == {0, 1} and b.lost() == frozenset()
