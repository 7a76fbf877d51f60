"""The world server process: owns simulated time, the PyBullet world and the run record.

Lockstep (default): for tick k it publishes the tick, then every UAV's state and camera, then
waits for a command stamped k from every live UAV (a liveliness token and not lost), however
long, then steps. A UAV that has not answered within the barrier timeout is reported `silent`
and the tick is published again, every barrier timeout (agents that answered re-send their
command), so a sample lost in flight costs time, never a divergence. Realtime: it steps at a fixed rate with each
UAV's newest command; a command older than `stale_ticks` makes that UAV brake and hold.

Its own router link is told from an agent's death: every token vanishes with the link (the
world's own token too), and a process frozen past its lease sees them go and come back at
once on waking. A vanished UAV token is therefore decided only `confirm_s` later: lost if the
link was fine around then, else "away" and waited for until `rejoin_s` after the link returns.
In lockstep under a restart policy (`restart_wait_s`), a UAV whose agent died and whose restart
the supervisor announces (a RESTARTING token) is away too (a `lost` event says so, its mode
stays): the tick waits for its restarted agent, which resumes from its own checkpoint, so the
run goes on as if nothing had happened. A frozen agent is not restarted: it is lost as before.

`python -m world.server --help` (or `swarm world`) lists the options.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from swarm import keys, summary
from swarm.bus import DEFAULT_ENDPOINT, Bus, SessionConfig
from swarm.clock import Clock, WallClock
from swarm.config import WorldParams
from swarm.errors import ConfigError, RecordError
from swarm.lifecycle import run_command, run_until_stopped
from swarm.messages import Command, Event, EventKind, Header, Status, Tick, UavMode
from swarm.record import (
    SUMMARY_FILE,
    EventRow,
    RecordWriter,
    TickRow,
    UavRow,
    truncate_after,
    write_json,
)
from swarm.scenario import Scenario, to_toml
from world.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from world.frames import camera_msg, state_msg
from world.kinematics import Kin
from world.render_pool import RenderPool
from world.sim import Frame, WorldSim

log = logging.getLogger("world")

TIMING_FILE = "world_timing.json"


class ClockMode(str, Enum):
    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


@dataclass(frozen=True)
class WorldOptions:
    run: str
    scenario: Scenario
    run_dir: Path
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    clock: ClockMode = ClockMode.LOCKSTEP
    until_done: bool = True
    params: WorldParams = field(default_factory=WorldParams)
    barrier_timeout_s: float = 2.0  # lockstep: a UAV without a command this long is silent; tick re-sent
    start_timeout_s: float = 60.0  # how long to wait for every agent before tick 0
    stale_ticks: int = 3  # realtime: a command older than this many ticks means brake
    silent_after_s: float = 1.0  # realtime: a live UAV without a command for this long is silent
    confirm_s: float = 0.5  # a vanished token is judged this long after, with the link events around it
    settle_s: float = 3.0  # a token vanishing this close to a link loss, return or stall went with the link
    rejoin_s: float = 10.0  # how long after the link's return a UAV that went with it is waited for
    stall_s: float = 0.5  # a wait that overslept by this much means this process was frozen
    republish_delay_s: float = 0.3  # after a link or token returns, before the tick is sent again
    # lockstep under a restart policy: a UAV whose agent died and whose restart the supervisor
    # announces (a RESTARTING token) is waited for this long, not lost, so its restarted agent
    # answers the tick the run stopped at [s]
    restart_wait_s: float = 0.0
    restart_notice_s: float = 2.0  # how long after a token vanished such an announcement may come
    max_ticks: int | None = None
    resume: bool = False  # continue from the run folder's checkpoint
    lease_ms: int = 1000
    render_workers: int = 1  # processes drawing the cameras; 0 renders in the main thread


class WorldServer:
    def __init__(self, opts: WorldOptions, clock: Clock):
        self.o = opts
        self.clock = clock
        self.p = opts.params
        self.sc = opts.scenario
        self.ids = list(range(self.sc.n))
        self._cv = threading.Condition()
        self._tick = -1
        self._cmds: dict[int, Command] = {}  # lockstep: commands stamped with the current tick
        self._cmd_filter: dict[int, int] = {}  # safety filter flags of the commands _collect returned
        self._latest: dict[int, Command] = {}  # realtime: newest command per UAV
        self._alive: set[int] = set()
        self._gone: dict[int, float] = {}  # UAV tokens that vanished [s], not yet judged
        self._away: dict[int, float] = {}  # gone with a link loss or restarting: waited for until this time [s]
        self._restarting: set[int] = set()  # away because its agent died: its restart is awaited
        self._back_s = -math.inf  # when an away UAV's token last came back [s]
        self._restart_pending: set[int] = set()  # UAVs whose agent the supervisor is restarting
        self._link_down = False
        self._link_event_s = -math.inf  # last loss or return of the router link, or own stall [s]
        # a link or token came back: publish the current tick again at this time [s], once the
        # returning clients have declared their subscriptions again
        self._republish_at: float | None = None
        self._resend: list[tuple[object, object]] = []  # (publisher, message) of the current tick
        self._prev_cmds: dict[int, Command] = {}  # the last tick's accepted commands
        self._joining: set[int] = set()  # back after being lost: not waited for until it answers once
        self.lost: set[int] = set()
        self.arrived: set[int] = set()
        self._pending_events: list[EventRow] = []  # published and recorded with the next tick
        self._wait_events: list[EventRow] = []  # lockstep: published and recorded with the tick waited at
        self.collisions = {"obstacle": 0, "uav": 0}
        self.min_sep = math.inf
        self.min_clear = math.inf
        self._t_state_pub: dict[int, float] = {}
        self._last_answer: dict[int, int] = {}  # last tick each UAV commanded (or joined at)
        self._expected: set[int] = set()  # the UAVs tick k waits for: live when it was published
        self._silent: set[int] = set()
        self._nbr_cells: tuple[tuple[int, int, int], ...] = ()  # from the last tick's commands
        self._agent_rejected: dict[int, int] = {}
        self.rtt_ms: list[float] = []
        self.timing: dict[str, list[float]] = {"render_ms": [], "physics_ms": [], "publish_ms": [], "wait_ms": [], "tick_ms": []}
        self.bus = Bus(SessionConfig("client", connect=opts.connect, lease_ms=opts.lease_ms), opts.run, "world")
        self.sim = WorldSim(self.sc, self.p)
        self.pool = RenderPool(self.sc, self.p, opts.render_workers) if opts.render_workers > 0 else None
        self._pub_state = {i: self.bus.publisher(keys.STATE, id=i) for i in self.ids}
        self._pub_cam = {i: self.bus.publisher(keys.CAMERA, id=i) for i in self.ids}
        self._pub_tick = self.bus.publisher(keys.TICK)
        # observers' copies (keys.OBS_*), sent while one subscribes, once per tick: not re-sent
        self._obs_state = {i: self.bus.publisher(keys.OBS_STATE, id=i) for i in self.ids}
        self._obs_cam = {i: self.bus.publisher(keys.OBS_CAMERA, id=i) for i in self.ids}
        self._obs_tick = self.bus.publisher(keys.OBS_TICK)
        self._pub_status = self.bus.publisher(keys.STATUS)
        self._pub_event = self.bus.publisher(keys.EVENTS)
        self.bus.serve(keys.scenario_key(opts.run), to_toml(self.sc).encode())  # as loaded, for observers
        self.bus.subscribe(keys.CMD, self._on_cmd)
        self.bus.watch_alive(self._on_alive)
        self.bus.declare_alive(keys.Role.WORLD, 0)

    # --- callbacks (Zenoh threads: short) ------------------------------------------------
    def _on_cmd(self, cmd: Command) -> None:
        reason = None
        with self._cv:
            if cmd.uav_id not in self.ids:
                reason = "unknown_uav"
            elif cmd.header.sender != f"uav-{cmd.uav_id}":
                reason = "wrong_sender"
            elif self.o.clock is ClockMode.LOCKSTEP:
                if cmd.header.tick > self._tick:
                    reason = "future_tick"
                elif cmd.header.tick < self._tick:  # an agent's re-send of the last tick is no fault
                    reason = None if self._prev_cmds.get(cmd.uav_id) == cmd else "stale_tick"
                elif cmd.uav_id in self._cmds:
                    reason = None if self._cmds[cmd.uav_id] == cmd else "duplicate"
                else:
                    self._cmds[cmd.uav_id] = cmd
                    self._joining.discard(cmd.uav_id)
                    self._note_rtt(cmd)
                    self._cv.notify_all()
            else:
                if cmd.header.tick > self._tick:
                    reason = "future_tick"
                elif cmd.uav_id not in self._latest or cmd.header.tick > self._latest[cmd.uav_id].header.tick:
                    self._latest[cmd.uav_id] = cmd
                    self._note_rtt(cmd)
        if reason:
            self.bus.rejections.add(keys.key(keys.CMD, self.o.run, id=cmd.uav_id), reason,
                                    f"tick {cmd.header.tick} from {cmd.header.sender!r}")

    def _note_rtt(self, cmd: Command) -> None:
        """Called for each accepted command: round trip, silence tracking, agent's rejections."""
        self._last_answer[cmd.uav_id] = cmd.header.tick
        self._agent_rejected[cmd.uav_id] = cmd.rejected
        t_pub = self._t_state_pub.get(cmd.uav_id)
        if t_pub is not None and cmd.header.tick == self._tick:
            self.rtt_ms.append((self.clock.now_s() - t_pub) * 1e3 - cmd.compute_ms)

    def _on_alive(self, role: keys.Role, ident: str, alive: bool) -> None:
        if role is keys.Role.WORLD:  # our own token (one world per run) goes and comes with the link
            self._on_link(alive)
            return
        if role is keys.Role.RESTARTING and ident.isdigit():
            with self._cv:
                (self._restart_pending.add if alive else self._restart_pending.discard)(int(ident))
                self._cv.notify_all()
            return
        if role is not keys.Role.UAV or not ident.isdigit() or int(ident) not in self.ids:
            return
        uav = int(ident)
        with self._cv:
            if alive:
                self._gone.pop(uav, None)
                if uav in self._restarting:
                    self._restarting.discard(uav)
                    self._pending_events.append(EventRow(EventKind.RESTARTED.value, uav, "agent back; the world waited"))
                if self._away.pop(uav, None) is not None or uav in self._alive:
                    self._republish_soon()  # back after a link loss or a restart: it may have missed the tick
                    self._back_s = self.clock.now_s()  # its silence counts from now
                else:
                    self._alive.add(uav)
                    self._last_answer[uav] = self._tick  # it answers from the next tick on
                    if uav in self.lost:
                        # a woken agent takes the world's far-ahead ticks only once they move on
                        self._joining.add(uav)
                        self.lost.discard(uav)
                        self._pending_events.append(EventRow(EventKind.RESTARTED.value, uav, "agent back"))
            elif uav in self._alive and uav not in self._away:
                self._gone.setdefault(uav, self.clock.now_s())
            self._cv.notify_all()

    def _on_link(self, up: bool) -> None:
        with self._cv:
            if up != self._link_down:  # not a change (the token's first sighting)
                return
            now = self.clock.now_s()
            self._link_down = not up
            self._link_event_s = now
            for uav in self._away:  # waited for from the link's return on
                self._away[uav] = now + self.o.rejoin_s if up else math.inf
            if up:
                self._republish_soon()
            self._cv.notify_all()
        if up:
            log.info("router link back; publishing tick %d again", self._tick)
        else:
            log.warning("router link lost at tick %d; waiting for it (no UAV is marked lost for it)", self._tick)

    def _republish_soon(self) -> None:
        """(With the lock held.) Publish the tick again `republish_delay_s` from now."""
        self._republish_at = self.clock.now_s() + self.o.republish_delay_s

    def _judge_tokens(self) -> None:
        """Decide vanished tokens (call with the lock held): a token gone without a link event
        around it is a lost UAV; one gone with the link is away until `rejoin_s` after its return;
        with `restart_wait_s`, one whose restart the supervisor announces within
        `restart_notice_s` is away until `restart_wait_s` later."""
        now = self.clock.now_s()
        waits = self.o.restart_wait_s > 0 and self.o.clock is ClockMode.LOCKSTEP and self._tick >= 0
        for uav, t_gone in list(self._gone.items()):
            if now - t_gone < self.o.confirm_s:
                continue
            with_link = self._link_down or self._link_event_s >= t_gone - self.o.settle_s
            if (waits and not with_link and uav not in self._restart_pending
                    and now - t_gone < self.o.confirm_s + self.o.restart_notice_s):
                continue  # its restart may yet be announced
            del self._gone[uav]
            if with_link:
                self._away[uav] = math.inf if self._link_down else max(now, self._link_event_s) + self.o.rejoin_s
                log.info("UAV %d's token went with the router link; waiting for it", uav)
            elif waits and uav in self._restart_pending:
                self._away[uav] = now + self.o.restart_wait_s
                self._restarting.add(uav)
                why = f"liveliness token gone; waiting up to {self.o.restart_wait_s:.0f} s for its restart"
                log.warning("UAV %d: %s", uav, why)
                self._wait_events.append(EventRow(EventKind.LOST.value, uav, why))
            else:
                self._mark_lost(uav, "liveliness token gone")
        for uav, until in list(self._away.items()):
            if now >= until:
                del self._away[uav]
                if uav in self._restarting:  # its `lost` event was sent when its token went
                    self._restarting.discard(uav)
                    log.warning("UAV %d was not restarted within %.0f s; lost", uav, self.o.restart_wait_s)
                    self._mark_lost(uav, "not restarted in time", event=False)
                else:
                    self._mark_lost(uav, f"token not back within {self.o.rejoin_s:.0f} s of the link's return")

    def _mark_lost(self, uav: int, why: str, event: bool = True) -> None:
        self._alive.discard(uav)
        if self._tick >= 0 and uav not in self.lost:
            self.lost.add(uav)
            if event:
                self._pending_events.append(EventRow(EventKind.LOST.value, uav, why))

    # --- helpers -------------------------------------------------------------------------
    def _header(self, tick: int) -> Header:
        return Header(self.o.run, "world", self.bus.next_seq(), tick, tick * self.p.dt_s)

    def _mode(self, uav: int) -> UavMode:
        if uav in self.lost:
            return UavMode.LOST
        if uav in self.arrived:
            return UavMode.ARRIVED
        return UavMode.FLYING

    def _publish_event(self, tick: int, ev: EventRow) -> None:
        self._pub_event.put(Event(self._header(tick), ev.kind, ev.uav_id, ev.detail))

    def _status(self, tick: int, done: bool) -> Status:
        with self._cv:
            live = tuple(sorted(self._alive - self.lost))
        return Status(
            self._header(tick), live, tuple(sorted(self.lost)), tuple(sorted(self.arrived)),
            self.collisions["obstacle"], self.collisions["uav"],
            self.min_sep if math.isfinite(self.min_sep) else 0.0,
            self.min_clear if math.isfinite(self.min_clear) else 0.0,
            self.bus.rejections.total + sum(self._agent_rejected.values()), done,
        )

    def wait_for_agents(self) -> None:
        deadline = self.clock.now_s() + self.o.start_timeout_s
        with self._cv:
            while set(self.ids) - self.lost - self._alive:
                left = deadline - self.clock.now_s()
                if left <= 0:
                    missing = sorted(set(self.ids) - self.lost - self._alive)
                    raise ConfigError(f"agents {missing} did not come alive within {self.o.start_timeout_s:.0f} s; "
                                      "start them (swarm agent --id K) or check their logs")
                self._cv.wait(min(left, 0.2))

    # --- the loop ------------------------------------------------------------------------
    def run(self) -> int:
        start_tick = 0
        rec_dir = self.o.run_dir
        if self.o.resume:
            ckpt = load_checkpoint(rec_dir)
            if ckpt is not None:
                start_tick = self._restore(ckpt)
                truncate_after(rec_dir, start_tick - 1)
                log.info("resumed from checkpoint at tick %d", start_tick)
        writer = RecordWriter(rec_dir)
        self.wait_for_agents()
        limit_s = self.p.time_limit_factor * self.sc.nominal_time_s(self.p.v_max_mps)
        max_ticks = self.o.max_ticks if self.o.max_ticks is not None else math.ceil(limit_s / self.p.dt_s)
        tick = start_tick
        t_next = t_start = self.clock.now_s()
        finished = False
        record_ok = True
        try:
            while True:
                t0 = self.clock.now_s()
                with self._cv:
                    self._judge_tokens()
                    self._republish_at = None  # the tick is published now
                    self._tick = tick
                    self._prev_cmds, self._cmds = self._cmds, {}
                    # a UAV (re)joining during this tick missed its state: it answers from the next
                    self._expected = self._alive - self.lost - self._joining
                    for i in self._expected:
                        self._last_answer.setdefault(i, tick - 1)
                    events = self._pending_events
                    self._pending_events = []
                for ev in events:
                    self._publish_event(tick, ev)
                render_ms, publish_ms, snapshot = self._publish_tick(tick)
                t_wait = self.clock.now_s()
                cmds, waited = self._collect(tick, t_next + self.p.dt_s)
                events += waited
                t_phys = self.clock.now_s()
                step_events = self._step(tick, cmds)
                physics_ms = (self.clock.now_s() - t_phys) * 1e3
                writer.append(self._row(tick, snapshot, cmds, events + step_events))
                for ev in step_events:
                    self._publish_event(tick, ev)
                save_checkpoint(rec_dir, self._checkpoint(tick + 1))
                self.timing["render_ms"].append(render_ms)
                self.timing["publish_ms"].append(publish_ms)
                self.timing["physics_ms"].append(physics_ms)
                self.timing["wait_ms"].append((t_phys - t_wait) * 1e3)
                self.timing["tick_ms"].append((self.clock.now_s() - t0) * 1e3)
                tick += 1
                t_next += self.p.dt_s
                flying = [i for i in self.ids if i not in self.lost and i not in self.arrived]
                done = (self.o.until_done and not flying) or tick >= max_ticks
                if tick % 5 == 0 or done:
                    self._pub_status.put(self._status(tick, done))
                if done:
                    break
            # the final state as the last row, so every UAV's last move is in the record
            writer.append(self._row(tick, self._snapshot(), {}, []))
            self._publish_event(tick, EventRow(EventKind.FINISHED.value, -1, f"{tick} ticks"))
            self._pub_status.put(self._status(tick, True))
            finished = True
        except RecordError:
            record_ok = False  # nothing more can be written; the rows and checkpoint so far stay readable
            raise
        finally:
            writer.close()
            if record_ok:
                self._write_files(tick, finished, self.clock.now_s() - t_start)
        return 0

    def _snapshot(self) -> dict[int, tuple[Kin, UavMode]]:
        return {i: (self.sim.kin(i), self._mode(i)) for i in self.ids}

    def _frames(self, snapshot: dict[int, tuple[Kin, UavMode]]) -> Iterator[tuple[int, Frame, float]]:
        ids = [i for i in self.ids if snapshot[i][1] is not UavMode.LOST]
        if self.pool is not None:
            yield from self.pool.render({i: kin for i, (kin, _) in snapshot.items()}, ids)
            return
        for i in ids:
            t0 = self.clock.now_s()
            frame = self.sim.render(i)
            yield i, frame, (self.clock.now_s() - t0) * 1e3

    def _publish_tick(self, tick: int) -> tuple[float, float, dict[int, tuple[Kin, UavMode]]]:
        """Publish the tick (with the neighbour-cell directory of the last commands), then each
        UAV's state and frame as soon as its frame is drawn, so agent i computes while UAV i+1
        is rendered; returns (render ms summed over frames,
        publish ms, snapshot)."""
        t0 = self.clock.now_s()
        self._put(self._pub_tick, self._obs_tick, self._tick_msg(tick))
        self._resend = []
        snapshot = self._snapshot()
        frames = self._frames(snapshot)
        render_ms = 0.0
        for i in self.ids:
            kin, mode = snapshot[i]
            hdr = self._header(tick)
            frame = None
            if mode is not UavMode.LOST:
                _, frame, ms = next(frames)
                render_ms += ms
            with self._cv:
                self._t_state_pub[i] = self.clock.now_s()
            sent = [(self._pub_state[i], self._obs_state[i], state_msg(hdr, i, kin, mode, self.sc))]
            if frame is not None:
                sent.append((self._pub_cam[i], self._obs_cam[i], camera_msg(hdr, i, frame)))
            for pub, obs, msg in sent:
                self._put(pub, obs, msg)
            self._resend += [(pub, msg) for pub, _, msg in sent]
        total_ms = (self.clock.now_s() - t0) * 1e3
        return render_ms, total_ms - render_ms, snapshot

    @staticmethod
    def _put(pub, obs, msg) -> None:
        """Publish `msg` for agents, and its observer copy if an observer listens."""
        data = pub.put(msg)
        if obs.has_subscribers:
            obs.put_encoded(data)

    def _tick_msg(self, tick: int) -> Tick:
        with self._cv:
            live = tuple(sorted(self._alive - self.lost))
        return Tick(self._header(tick), self.p.dt_s, live, self._nbr_cells)

    def _publish_again(self, tick: int) -> None:
        """The current tick once more, as first sent (the tick message with today's live set)."""
        self._pub_tick.put(self._tick_msg(tick))
        for pub, msg in self._resend:
            pub.put(msg)

    def _collect(self, tick: int, realtime_deadline_s: float) -> tuple[dict[int, tuple[float, float]], list[EventRow]]:
        if self.o.clock is ClockMode.REALTIME:
            self.clock.sleep_s(realtime_deadline_s - self.clock.now_s())
            with self._cv:
                self._judge_tokens()
                used = {i: c for i, c in self._latest.items() if tick - c.header.tick <= self.o.stale_ticks}
                self._cmd_filter = {i: c.filter_flags for i, c in used.items()}
            return {i: c.vel_cmd_xy for i, c in used.items()}, self._silence(tick)
        # Wait for every expected UAV whose token lives, however long. Silence is counted from
        # the tick's start, the last link event or the last return of an away UAV; the link
        # down, it is not counted at all.
        events: list[EventRow] = []  # silent UAVs, and lost ones whose restart is awaited
        t_mark = self.clock.now_s()
        slice_s = 0.1
        while True:
            with self._cv:
                fresh, self._wait_events = self._wait_events, []
            for ev in fresh:
                events.append(ev)
                self._publish_event(tick, ev)
            with self._cv:
                self._judge_tokens()
                waiting = [i for i in sorted(self._expected) if i in self._alive and i not in self.lost
                           and i not in self._cmds]
                now = self.clock.now_s()
                if not waiting:
                    self._nbr_cells = tuple(sorted((i, *c.nbr_cell) for i, c in self._cmds.items()
                                                   if c.nbr_cell is not None))
                    self._silent -= set(self._cmds)
                    self._cmd_filter = {i: c.filter_flags for i, c in self._cmds.items()}
                    return {i: c.vel_cmd_xy for i, c in self._cmds.items()}, events
                t_mark = now if self._link_down else max(t_mark, self._link_event_s, self._back_s)
                again = (not self._link_down and self._republish_at is not None
                         and now >= self._republish_at)
                loud: list[int] = []
                if now - t_mark >= self.o.barrier_timeout_s:
                    loud = [i for i in waiting if i not in self._away and i not in self._gone
                            and i not in self._silent]
                    self._silent.update(loud)
                    if loud:
                        log.warning("tick %d: no command from %s within %.1f s; waiting for them and "
                                    "publishing the tick again", tick, loud, self.o.barrier_timeout_s)
                    again, t_mark = True, now
                if again:
                    self._republish_at = None
                else:
                    t0 = self.clock.now_s()
                    self._cv.wait(min(slice_s, max(0.0, t_mark + self.o.barrier_timeout_s - now)))
                    if self.clock.now_s() - t0 > slice_s + self.o.stall_s:  # this process was frozen
                        log.warning("tick %d: this world was stalled for %.1f s", tick, self.clock.now_s() - t0)
                        self._link_event_s = self.clock.now_s()
                        self._republish_soon()
            for i in loud:
                events.append(EventRow(EventKind.SILENT.value, i, f"no command for tick {tick} "
                                       f"within {self.o.barrier_timeout_s:.1f} s"))
                self._publish_event(tick, events[-1])
            if again:
                self._publish_again(tick)

    def _silence(self, tick: int) -> list[EventRow]:
        """Realtime: flag, once per episode, live UAVs that sent no command for `silent_after_s`."""
        ticks = max(1, round(self.o.silent_after_s / self.p.dt_s))
        out = []
        with self._cv:
            for i in sorted(self._expected & (self._alive - self.lost)):
                missed = tick - self._last_answer.get(i, tick)
                if missed >= ticks and i not in self._silent:
                    self._silent.add(i)
                    out.append(EventRow(EventKind.SILENT.value, i, f"no command for {missed} ticks"))
                elif missed < ticks:
                    self._silent.discard(i)
        for ev in out:
            log.warning("UAV %d is silent: %s", ev.uav_id, ev.detail)
            self._publish_event(tick, ev)
        return out

    def _step(self, tick: int, cmds: dict[int, tuple[float, float]]) -> list[EventRow]:
        with self._cv:
            held = frozenset(self.lost | self.arrived)
        report = self.sim.step({i: c for i, c in cmds.items() if i not in held}, held)
        events = []
        for kind, a, b in report.new_collisions:
            self.collisions[kind] += 1
            detail = f"uav {a}-{b}" if kind == "uav" else f"obstacle {b}"
            events.append(EventRow(EventKind.COLLISION.value, a, detail))
        for i in report.arrived:
            if i not in self.arrived and i not in held:
                self.arrived.add(i)
                events.append(EventRow(EventKind.ARRIVAL.value, i, f"tick {tick + 1}"))
        self.min_sep = min(self.min_sep, report.min_separation_m)
        self.min_clear = min(self.min_clear, report.min_clearance_m)
        return events

    def _row(self, tick: int, snapshot: dict[int, tuple[Kin, UavMode]],
             cmds: dict[int, tuple[float, float]], events: list[EventRow]) -> TickRow:
        uavs = tuple(UavRow(i, kin.pos_xy, kin.vel_xy, kin.yaw_rad, cmds.get(i), mode.value,
                            self._cmd_filter.get(i, 0) if i in cmds else 0)
                     for i, (kin, mode) in snapshot.items())
        return TickRow(tick, tick * self.p.dt_s, uavs, tuple(events))

    def _checkpoint(self, next_tick: int) -> Checkpoint:
        return Checkpoint(next_tick, {i: self.sim.kin(i) for i in self.ids}, sorted(self.arrived),
                          sorted(self.lost), dict(self.collisions), self._nbr_cells)

    def _restore(self, ckpt: Checkpoint) -> int:
        for i, kin in ckpt.kin.items():
            self.sim.set_kin(i, kin)
        self.sim.reset_contacts()  # contacts at the checkpoint were counted before the crash
        self.arrived = set(ckpt.arrived)
        with self._cv:  # lost before the crash, unless its agent is back already
            self.lost = set(ckpt.lost) - self._alive
        self.collisions = dict(ckpt.collisions)
        self._nbr_cells = ckpt.nbr_cells  # the resumed tick tells agents whom to wait for, as before
        return ckpt.next_tick

    def _write_files(self, ticks: int, finished: bool, wall_s: float) -> None:
        """Timing, counters and summary.json (which `swarm up` rewrites with its processes)."""
        write_json(self.o.run_dir / TIMING_FILE, {**self.timing, "cmd_rtt_ms": self.rtt_ms})
        write_json(self.o.run_dir / summary.WORLD_FILE, {
            "ticks": ticks, "rejected_messages": self.bus.rejections.total + sum(self._agent_rejected.values()),
            "rejected_by_world": self.bus.rejections.total,
            "rejected_by_agents": {str(k): v for k, v in sorted(self._agent_rejected.items())},
            "rejected_by_reason": self.bus.rejections.snapshot(), "lost": sorted(self.lost),
            "min_clearance_m": self.min_clear if math.isfinite(self.min_clear) else None,
        })
        head = {"run_id": self.o.run, "scenario": self.sc.name, "planner": None,
                "clock": self.o.clock.value, "n": self.sc.n}
        write_json(self.o.run_dir / SUMMARY_FILE, summary.build(
            self.o.run_dir, self.sc, self.p.dt_s, head, wall_s=wall_s, interrupted=not finished))

    def close(self) -> None:
        self.bus.close()
        if self.pool is not None:
            self.pool.close()
        self.sim.close()


def serve(opts: WorldOptions, clock: Clock | None = None) -> int:
    return run_until_stopped(WorldServer(opts, clock or WallClock()))


def main(argv: list[str] | None = None) -> None:
    run_command("world", argv)


if __name__ == "__main__":
    main()
