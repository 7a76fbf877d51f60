"""The world's barrier: which commands it admits, whom a tick waits for, and what it decides about
a UAV that is silent, whose liveliness token vanished, or whose router link went away.

Lockstep: tick k waits for a command stamped k from every UAV that was live when k was opened
(its token alive, not lost, not rejoining), however long. A UAV without a command for
`barrier_timeout_s` is reported silent once and the tick is to be published again, every
`barrier_timeout_s`; silence is counted from the tick's first wait or the last link event, not at
all while the world's own link is down. Realtime: each UAV's newest command is used as long as it
is not older than the command says it was planned for (`horizon_ticks`; `stale_ticks` for a
command that says nothing), then the UAV brakes; a live UAV without a command for a while is reported silent once per episode.

A vanished token is judged `confirm_s` later: lost if the link was fine around then, else "away"
and waited for until `rejoin_s` after the link returns. A wait that overslept by `stall_s` means
this process was frozen (a stall counts as a link event). A lost UAV whose token comes back rejoins:
it is waited for again once it has answered a tick. In lockstep under a restart policy
(`restart_wait_s` > 0), a UAV whose agent died and whose restart the supervisor announces (its
RESTARTING token, within `restart_notice_s`) is away too, for up to `restart_wait_s` (a `lost`
event says so at once): the tick waits for its restarted agent, which resumes from its own
checkpoint, so the run goes on as if nothing had happened. A frozen agent is not restarted: it
is lost as before.

No messaging here: the world server (world/server.py) feeds it commands, tokens and link changes
from its bus callbacks, and publishes what `wait` asks for. Time comes from the injected clock.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from swarm.core.clock import Clock
from swarm.core.errors import ConfigError
from swarm.core.messages import Command, EventKind
from swarm.core.record import EventRow

log = logging.getLogger("world")

SLICE_S = 0.1  # the longest single wait: tokens and stalls are looked at this often [s]


@dataclass(frozen=True)
class BarrierTimes:
    barrier_timeout_s: float = 2.0  # lockstep: a UAV without a command this long is silent; tick re-sent
    confirm_s: float = 0.5  # a vanished token is judged this long after, with the link events around it
    settle_s: float = 3.0  # a token vanishing this close to a link loss, return or stall went with the link
    rejoin_s: float = 10.0  # how long after the link's return a UAV that went with it is waited for
    stall_s: float = 0.5  # a wait that overslept by this much means this process was frozen
    republish_delay_s: float = 0.3  # after a link or token returns, before the tick is sent again
    # and once more this long after that, for a client slower to declare its subscriptions again
    # (seen on a busy machine: a neighbour state re-sent at the first went unheard) [s]
    republish_again_s: float = 1.0
    stale_ticks: int = 3  # realtime: a command older than this many ticks is not used (one without a horizon)
    max_horizon_ticks: int = 20  # realtime: no command is flown older than this, whatever it states
    # lockstep under a restart policy: a UAV whose token vanished (its agent died) is waited for
    # this long, not lost, so its restarted agent answers the tick the run stopped at [s]
    restart_wait_s: float = 0.0
    restart_notice_s: float = 2.0  # how long after a token vanished such an announcement may come


@dataclass(frozen=True)
class Poll:
    """What the lockstep barrier says at one look."""

    commands: dict[int, Command] | None = None  # every awaited UAV answered: the tick's commands
    silent: tuple[EventRow, ...] = ()  # UAVs silent from now on: report them
    events: tuple[EventRow, ...] = ()  # other events of the tick waited at (an agent awaited back)
    again: bool = False  # publish the tick again


class Barrier:
    """Thread-safe: the bus callbacks call `offer`, `on_token` and `on_link`; the world's loop
    the rest. `on_accept(cmd, tick)` is called (with the lock held) for each admitted command."""

    def __init__(self, ids: Iterable[int], clock: Clock, times: BarrierTimes = BarrierTimes(),
                 lockstep: bool = True, on_accept: Callable[[Command, int], None] | None = None):
        self.ids = frozenset(ids)
        self.clock = clock
        self.t = times
        self.lockstep = lockstep
        self._on_accept = on_accept
        self._cv = threading.Condition()
        self.tick = -1  # the tick open now
        self._cmds: dict[int, Command] = {}  # lockstep: commands stamped with the open tick
        self._prev_cmds: dict[int, Command] = {}  # the last tick's admitted commands
        self._latest: dict[int, Command] = {}  # realtime: newest command per UAV
        self._alive: set[int] = set()
        self._gone: dict[int, float] = {}  # UAV tokens that vanished [s], not yet judged
        self._away: dict[int, float] = {}  # gone with a link loss or restarting: waited for until this time [s]
        self._restarting: set[int] = set()  # away because its agent died: its restart is awaited
        self._back_s = -math.inf  # when an away UAV's token last came back [s]
        self._restart_pending: set[int] = set()  # UAVs whose agent the supervisor is restarting
        self._wait_events: list[EventRow] = []  # lockstep: for the record of the tick waited at
        self._link_down = False
        self._link_event_s = -math.inf  # last loss or return of the router link, or own stall [s]
        # a link or token came back: publish the open tick again at these times [s], once the
        # returning clients have declared their subscriptions again
        self._republish_at: list[float] = []
        self._joining: set[int] = set()  # back after being lost: not waited for until it answers once
        self._lost: set[int] = set()
        self._lost_s: dict[int, float] = {}  # when each lost UAV was marked lost [s]
        self._pending: list[EventRow] = []  # lost / restarted events, for the next tick's record
        self._last_answer: dict[int, int] = {}  # last tick each UAV commanded (or joined at)
        self._expected: set[int] = set()  # the UAVs the open tick waits for: live when it opened
        self._silent: set[int] = set()
        self._t_mark: float | None = None  # lockstep: silence is counted from here [s]

    # --- admission (bus threads) ---------------------------------------------------------
    def offer(self, cmd: Command) -> str | None:
        """Admit `cmd`, or return why not (the rejection reason). An agent's re-send of a command
        already admitted is no fault (admitted once, no reason)."""
        with self._cv:
            if cmd.uav_id not in self.ids:
                return "unknown_uav"
            if cmd.header.sender != f"uav-{cmd.uav_id}":
                return "wrong_sender"
            if cmd.header.tick > self.tick:
                return "future_tick"
            uav = cmd.uav_id
            if not self.lockstep:
                if uav not in self._latest or cmd.header.tick > self._latest[uav].header.tick:
                    self._latest[uav] = cmd
                    self._accepted(cmd)
                return None
            if cmd.header.tick < self.tick:
                return None if self._prev_cmds.get(uav) == cmd else "stale_tick"
            if uav in self._cmds:
                return None if self._cmds[uav] == cmd else "duplicate"
            self._cmds[uav] = cmd
            self._joining.discard(uav)
            self._accepted(cmd)
            self._cv.notify_all()
            return None

    def _accepted(self, cmd: Command) -> None:
        self._last_answer[cmd.uav_id] = cmd.header.tick
        if self._on_accept is not None:
            self._on_accept(cmd, self.tick)

    # --- liveliness (bus threads) --------------------------------------------------------
    def on_token(self, uav: int, alive: bool) -> None:
        """A UAV's liveliness token appeared or vanished."""
        with self._cv:
            if alive:
                self._gone.pop(uav, None)
                if uav in self._restarting:
                    self._restarting.discard(uav)
                    self._pending.append(EventRow(EventKind.RESTARTED, uav, "agent back; the world waited"))
                if self._away.pop(uav, None) is not None or uav in self._alive:
                    self._republish_soon()  # back after a link loss or a restart: it may have missed the tick
                    self._back_s = self.clock.now_s()  # its silence counts from now
                else:
                    self._alive.add(uav)
                    self._last_answer[uav] = self.tick  # it answers from the next tick on
                    if uav in self._lost:
                        # a woken agent takes the world's far-ahead ticks only once they move on
                        self._joining.add(uav)
                        self._lost.discard(uav)
                        self._lost_s.pop(uav, None)
                        self._pending.append(EventRow(EventKind.RESTARTED, uav, "agent back"))
            elif uav in self._alive and uav not in self._away:
                self._gone.setdefault(uav, self.clock.now_s())
            self._cv.notify_all()

    def on_restart_notice(self, uav: int, pending: bool) -> None:
        """The supervisor's RESTARTING token for `uav` appeared (its agent is being restarted) or
        vanished (the new agent is up, or the supervisor gave up). Gone while the UAV is still
        awaited and the link is steady, it gave up (restarts used up): the UAV is lost
        `confirm_s` later unless its token is back by then, not after all of `restart_wait_s`."""
        with self._cv:
            (self._restart_pending.add if pending else self._restart_pending.discard)(uav)
            now = self.clock.now_s()
            steady = not self._link_down and now - self._link_event_s > self.t.settle_s
            if not pending and uav in self._restarting and steady:
                self._away[uav] = min(self._away.get(uav, math.inf), now + self.t.confirm_s)
            self._cv.notify_all()

    def on_link(self, up: bool) -> bool:
        """The world's own router link went down or came back; False if that is no change."""
        with self._cv:
            if up != self._link_down:  # not a change (the token's first sighting)
                return False
            now = self.clock.now_s()
            self._link_down = not up
            self._link_event_s = now
            for uav in self._away:  # waited for from the link's return on
                self._away[uav] = now + self.t.rejoin_s if up else math.inf
            if up:
                self._republish_soon()
            self._cv.notify_all()
            return True

    def _republish_soon(self) -> None:
        """(With the lock held.) Publish the tick again `republish_delay_s` from now, and
        `republish_again_s` after that."""
        first_s = self.clock.now_s() + self.t.republish_delay_s
        self._republish_at = [first_s, first_s + self.t.republish_again_s]

    def _judge_tokens(self) -> None:
        """(With the lock held.) A token gone without a link event around it is a lost UAV; one
        gone with the link is away until `rejoin_s` after its return; with `restart_wait_s`, one
        whose restart the supervisor announces within `restart_notice_s` is away until
        `restart_wait_s` later."""
        now = self.clock.now_s()
        waits = self.t.restart_wait_s > 0 and self.lockstep and self.tick >= 0
        for uav, t_gone in list(self._gone.items()):
            if now - t_gone < self.t.confirm_s:
                continue
            with_link = self._link_down or self._link_event_s >= t_gone - self.t.settle_s
            if (waits and not with_link and uav not in self._restart_pending
                    and now - t_gone < self.t.confirm_s + self.t.restart_notice_s):
                continue  # its restart may yet be announced
            del self._gone[uav]
            if with_link:
                self._away[uav] = math.inf if self._link_down else max(now, self._link_event_s) + self.t.rejoin_s
                log.info("UAV %d's token went with the router link; waiting for it", uav)
            elif waits and uav in self._restart_pending:
                self._away[uav] = now + self.t.restart_wait_s
                self._restarting.add(uav)
                why = f"liveliness token gone; waiting up to {self.t.restart_wait_s:.0f} s for its restart"
                log.warning("UAV %d: %s", uav, why)
                self._wait_events.append(EventRow(EventKind.LOST, uav, why))
            else:
                self._mark_lost(uav, "liveliness token gone")
        for uav, until in list(self._away.items()):
            if now >= until:
                del self._away[uav]
                if uav in self._restarting:  # its `lost` event was sent when its token went
                    self._restarting.discard(uav)
                    log.warning("UAV %d was not restarted (restarts used up, or not within %.0f s); lost",
                                uav, self.t.restart_wait_s)
                    self._mark_lost(uav, "not restarted", event=False)
                else:
                    self._mark_lost(uav, f"token not back within {self.t.rejoin_s:.0f} s of the link's return")

    def _mark_lost(self, uav: int, why: str, event: bool = True) -> None:
        self._alive.discard(uav)
        if self.tick >= 0 and uav not in self._lost:
            self._lost.add(uav)
            self._lost_s[uav] = self.clock.now_s()
            if event:
                self._pending.append(EventRow(EventKind.LOST, uav, why))

    # --- the world's loop ----------------------------------------------------------------
    def lost(self) -> frozenset[int]:
        with self._cv:
            return frozenset(self._lost)

    def settled_lost(self) -> frozenset[int]:
        """The lost UAVs a run may end without: in lockstep every lost one; in realtime those lost
        `rejoin_s` ago or longer, so that a UAV whose link only lapsed (a Zenoh lease that ran out
        under packet loss) can come back and fly on while the others hover at their slots. Ending
        at once lost a UAV that was still flying to its slot (every-fault seed 7, 10 % loss)."""
        with self._cv:
            if self.lockstep:
                return frozenset(self._lost)
            now = self.clock.now_s()
            return frozenset(u for u in self._lost if now - self._lost_s.get(u, -math.inf) >= self.t.rejoin_s)

    def live(self) -> tuple[int, ...]:
        """The UAVs whose token lives and that are not lost, sorted."""
        with self._cv:
            return tuple(sorted(self._alive - self._lost))

    def restore_lost(self, lost: Iterable[int]) -> None:
        """A resumed run's lost UAVs, less those whose agent is back already."""
        with self._cv:
            self._lost = set(lost) - self._alive

    def wait_for_agents(self, timeout_s: float) -> None:
        """Block until every UAV not lost has a live token; ConfigError after `timeout_s`."""
        deadline = self.clock.now_s() + timeout_s
        with self._cv:
            while self.ids - self._lost - self._alive:
                left = deadline - self.clock.now_s()
                if left <= 0:
                    missing = sorted(self.ids - self._lost - self._alive)
                    raise ConfigError(f"agents {missing} did not come alive within {timeout_s:.0f} s; "
                                      "start them (swarm agent --id K) or check their logs")
                self._cv.wait(min(left, 0.2))

    def open_tick(self, tick: int) -> list[EventRow]:
        """Open `tick` (about to be published): judge tokens, fix whom it waits for; returns the
        lost / restarted events since the last tick."""
        with self._cv:
            self._judge_tokens()
            self._republish_at = []  # the tick is published now
            self.tick = tick
            self._prev_cmds, self._cmds = self._cmds, {}
            # a UAV (re)joining during this tick missed its state: it answers from the next
            self._expected = self._alive - self._lost - self._joining
            for i in self._expected:
                self._last_answer.setdefault(i, tick - 1)
            self._t_mark = None
            events, self._pending = self._pending, []
            return events

    def poll(self) -> Poll:
        """Lockstep, one look without waiting."""
        with self._cv:
            return self._poll()[0]

    def wait(self) -> Poll:
        """Lockstep: one look; with nothing to do, wait until a command or token may have changed
        it (at most SLICE_S). Call again until `commands` is set."""
        with self._cv:
            res, wait_s = self._poll()
            if res.commands is None and not res.again:
                t0 = self.clock.now_s()
                self._cv.wait(wait_s)
                slept_s = self.clock.now_s() - t0
                if slept_s > SLICE_S + self.t.stall_s:  # this process was frozen
                    log.warning("tick %d: this world was stalled for %.1f s", self.tick, slept_s)
                    self._link_event_s = self.clock.now_s()
                    self._republish_soon()
            return res

    def _poll(self) -> tuple[Poll, float]:
        """(With the lock held.) The look, and how long to wait if there is nothing to do [s]."""
        self._judge_tokens()
        events, self._wait_events = tuple(self._wait_events), []
        now = self.clock.now_s()
        if self._t_mark is None:
            self._t_mark = now
        waiting = [i for i in sorted(self._expected)
                   if i in self._alive and i not in self._lost and i not in self._cmds]
        if not waiting:
            self._silent -= set(self._cmds)
            return Poll(commands=dict(self._cmds), events=events), 0.0
        timeout_s = self.t.barrier_timeout_s
        self._t_mark = now if self._link_down else max(self._t_mark, self._link_event_s, self._back_s)
        again = not self._link_down and bool(self._republish_at) and now >= self._republish_at[0]
        loud: list[int] = []
        if now - self._t_mark >= timeout_s:
            loud = [i for i in waiting if i not in self._away and i not in self._gone and i not in self._silent]
            self._silent.update(loud)
            again, self._t_mark = True, now
        if again:
            self._republish_at = [t for t in self._republish_at if t > now]
        silent = tuple(EventRow(EventKind.SILENT, i, f"no command for tick {self.tick} within {timeout_s:.1f} s")
                       for i in loud)
        return Poll(silent=silent, events=events, again=again), min(SLICE_S, max(0.0, self._t_mark + timeout_s - now))

    def latest(self, tick: int) -> tuple[dict[int, Command], dict[int, int]]:
        """Realtime: each UAV's newest command where it is not older than it was planned for
        (its `horizon_ticks`, at most `max_horizon_ticks`; without one, `stale_ticks`), and
        the stamp of each UAV's newest command, used or not (the agent measures its lag by it)."""
        with self._cv:
            self._judge_tokens()
            fly = {i: c for i, c in self._latest.items()
                   if tick - c.header.tick <= min(c.horizon_ticks or self.t.stale_ticks, self.t.max_horizon_ticks)}
            return fly, {i: c.header.tick for i, c in self._latest.items()}

    def silence(self, tick: int, after_ticks: int) -> list[EventRow]:
        """Realtime: flag, once per episode, live UAVs that sent no command for `after_ticks`."""
        out = []
        with self._cv:
            for i in sorted(self._expected & (self._alive - self._lost)):
                missed = tick - self._last_answer.get(i, tick)
                if missed >= after_ticks and i not in self._silent:
                    self._silent.add(i)
                    out.append(EventRow(EventKind.SILENT, i, f"no command for {missed} ticks"))
                elif missed < after_ticks:
                    self._silent.discard(i)
        return out
