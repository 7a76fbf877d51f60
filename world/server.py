"""The world server process: owns simulated time, the PyBullet world and the run record.

Lockstep (default): for tick k it publishes the tick, then every UAV's state and camera, then
waits for a command stamped k from every live UAV (a liveliness token and not lost), however
long, then steps. A UAV that has not answered within the barrier timeout is reported `silent`
and the tick is published again, every barrier timeout (agents that answered re-send their
command), so a sample lost in flight costs time, never a divergence. Realtime: it steps at a fixed rate with each
UAV's newest command while that is no older than the agent planned it for (`horizon_ticks`, or
`stale_ticks` where it states none); past that the UAV brakes. Each state tells the agent the
stamp of its newest command (`cmd_tick`), so it can measure and plan for its lag.

Its own router link is told from an agent's death: every token vanishes with the link (the
world's own token too), and a process frozen past its lease sees them go and come back at
once on waking. A vanished UAV token is therefore decided only `confirm_s` later: lost if the
link was fine around then, else "away" and waited for until `rejoin_s` after the link returns.
In lockstep under a restart policy (`BarrierTimes.restart_wait_s`), a UAV whose agent died and
whose restart the supervisor announces (a RESTARTING token) is away too (a `lost` event says so,
its mode stays): the tick waits for its restarted agent, which resumes from its own checkpoint, so
the run goes on as if nothing had happened. A frozen agent is not restarted: it is lost as before.

The barrier (admission, waiting, silence, vanished tokens) is world/barrier.py, the tick's
logic (step, events, record row, checkpoint) world/engine.py; this module adds the messaging and
the timing. `swarm world --help` lists the options (the supervisor starts it as
`python -m swarm world`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from swarm.analysis import summary
from swarm.core import keys, run_config
from swarm.core.bus import DEFAULT_ENDPOINT, Bus, SessionConfig
from swarm.core.clock import Clock, WallClock
from swarm.core.config import WorldParams
from swarm.core.errors import RecordError
from swarm.core.flight import Flight
from swarm.core.lifecycle import run_until_stopped
from swarm.core.messages import Command, Event, EventKind, Header, Hold, Status, Tick, UavMode
from swarm.core.record import (
    SUMMARY_FILE,
    CollisionWith,
    EventRow,
    RecordWriter,
    truncate_after,
    write_json,
)
from swarm.core.run_config import ClockMode, RunConfig
from swarm.core.scenario import Scenario, to_toml
from world.barrier import Barrier, BarrierTimes
from world.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from world.engine import Snapshot, WorldEngine, max_ticks_for
from world.frames import camera_msg, state_msg
from world.render_pool import RenderPool
from world.sim import Frame

log = logging.getLogger("world")

TIMING_FILE = "world_timing.json"


@dataclass(frozen=True)
class WorldOptions:
    run: str
    config: RunConfig  # served on the run's meta key: the agents fly with it
    scenario: Scenario  # the config's, as loaded (run_config.build)
    run_dir: Path
    flight: Flight = field(default_factory=Flight)  # the config's dynamics, vehicle, wind, noise
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    until_done: bool = True
    barrier: BarrierTimes = field(default_factory=BarrierTimes)  # silence, token and stall timing
    start_timeout_s: float = 60.0  # how long to wait for every agent before tick 0
    silent_after_s: float = 1.0  # realtime: a live UAV without a command for this long is silent
    max_ticks: int | None = None
    resume: bool = False  # continue from the run folder's checkpoint
    lease_ms: int = 1000
    render_workers: int = 1  # processes drawing the cameras; 0 renders in the main thread

    @property
    def params(self) -> WorldParams:
        return self.config.world_params

    @property
    def clock(self) -> ClockMode:
        return ClockMode(self.config.clock)


class WorldServer:
    def __init__(self, opts: WorldOptions, clock: Clock):
        self.o = opts
        self.clock = clock
        self.p = opts.params
        self.sc = opts.scenario
        self.ids = list(range(self.sc.n))
        self._cmd_filter: dict[int, int] = {}  # safety filter flags of the commands _collect returned
        self._resend: list[tuple[object, object]] = []  # (publisher, message) of the current tick
        self._t_state_pub: dict[int, float] = {}
        self._nbr_cells: tuple[tuple[int, int, int], ...] = ()  # from the last tick's commands
        self._cmd_ticks: dict[int, int] = {}  # realtime: stamp of each UAV's newest command at the last step
        self._agent_rejected: dict[int, int] = {}
        self.rtt_ms: list[float] = []
        self.timing: dict[str, list[float]] = {"render_ms": [], "physics_ms": [], "publish_ms": [], "wait_ms": [], "tick_ms": []}
        self.bus = Bus(SessionConfig("client", connect=opts.connect, lease_ms=opts.lease_ms), opts.run, "world",
                       realtime=opts.clock is ClockMode.REALTIME)
        self.barrier = Barrier(self.ids, clock, opts.barrier, opts.clock is ClockMode.LOCKSTEP, self._note_rtt)
        self.world = WorldEngine(self.sc, self.p, opts.flight)  # the tick's logic; this class adds messaging and timing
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
        self.bus.serve(keys.scenario_key(opts.run), to_toml(self.sc).encode(), "application/toml")  # as loaded, for observers
        meta = run_config.meta(opts.config, opts.run, self.sc, opts.flight)
        self.bus.serve(keys.meta_key(opts.run), json.dumps(meta).encode())  # the agents fly with it
        self.bus.subscribe(keys.CMD, self._on_cmd)
        self._hold = _Hold()
        self.bus.subscribe(keys.HOLD, self._hold.on_msg)
        self.bus.watch_alive(self._on_alive)
        self.bus.declare_alive(keys.Role.WORLD, 0)

    # --- callbacks (Zenoh threads: short) ------------------------------------------------
    def _on_cmd(self, cmd: Command) -> None:
        reason = self.barrier.offer(cmd)
        if reason:
            self.bus.rejections.add(keys.key(keys.CMD, self.o.run, id=cmd.uav_id), reason,
                                    f"tick {cmd.header.tick} from {cmd.header.sender!r}")

    def _note_rtt(self, cmd: Command, tick: int) -> None:
        """Called for each admitted command (tick: the open one): round trip, agent's rejections."""
        self._agent_rejected[cmd.uav_id] = cmd.rejected
        t_pub = self._t_state_pub.get(cmd.uav_id)
        if t_pub is not None and cmd.header.tick == tick:
            self.rtt_ms.append((self.clock.now_s() - t_pub) * 1e3 - cmd.compute_ms)

    def _on_alive(self, role: keys.Role, ident: str, alive: bool) -> None:
        if role is keys.Role.WORLD:  # our own token (one world per run) goes and comes with the link
            changed = self.barrier.on_link(alive)
            if changed and alive:
                log.info("router link back; publishing tick %d again", self.barrier.tick)
            elif changed:
                log.warning("router link lost at tick %d; waiting for it (no UAV is marked lost for it)",
                            self.barrier.tick)
            return
        if role is keys.Role.RESTARTING and ident.isdigit():
            self.barrier.on_restart_notice(int(ident), alive)
        elif role is keys.Role.UAV and ident.isdigit() and int(ident) in self.ids:
            self.barrier.on_token(int(ident), alive)

    # --- helpers -------------------------------------------------------------------------
    def _header(self, tick: int) -> Header:
        return Header(self.o.run, "world", self.bus.next_seq(), tick, tick * self.p.dt_s)

    def _publish_event(self, tick: int, ev: EventRow) -> None:
        self._pub_event.put(Event(self._header(tick), ev.kind.value, ev.uav_id, ev.detail))

    def _status(self, tick: int, done: bool) -> Status:
        w = self.world
        return Status(
            self._header(tick), self.barrier.live(), tuple(sorted(self.barrier.lost())), tuple(sorted(w.arrived)),
            w.collisions[CollisionWith.OBSTACLE.value], w.collisions[CollisionWith.UAV.value],
            w.min_sep_m if math.isfinite(w.min_sep_m) else 0.0,
            w.min_clear_m if math.isfinite(w.min_clear_m) else 0.0,
            self.bus.rejections.total + sum(self._agent_rejected.values()), done,
        )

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
        self.barrier.wait_for_agents(self.o.start_timeout_s)
        max_ticks = self.o.max_ticks if self.o.max_ticks is not None else max_ticks_for(self.sc, self.p)
        tick = start_tick
        t_next = t_start = self.clock.now_s()
        finished = False
        record_ok = True
        try:
            while True:
                self._held(tick)
                t0 = self.clock.now_s()
                events = self.barrier.open_tick(tick)
                for ev in events:
                    self._publish_event(tick, ev)
                render_ms, publish_ms, snapshot = self._publish_tick(tick)
                t_wait = self.clock.now_s()
                cmds, waited = self._collect(tick, t_next + self.p.dt_s)
                events += waited
                t_phys = self.clock.now_s()
                step_events = self.world.step(tick, cmds, self.barrier.lost())
                physics_ms = (self.clock.now_s() - t_phys) * 1e3
                writer.append(self.world.row(tick, snapshot, cmds, self._cmd_filter, events + step_events))
                for ev in step_events:
                    self._publish_event(tick, ev)
                save_checkpoint(rec_dir, self.world.checkpoint(tick + 1, self.barrier.lost(), self._nbr_cells))
                self.timing["render_ms"].append(render_ms)
                self.timing["publish_ms"].append(publish_ms)
                self.timing["physics_ms"].append(physics_ms)
                self.timing["wait_ms"].append((t_phys - t_wait) * 1e3)
                self.timing["tick_ms"].append((self.clock.now_s() - t0) * 1e3)
                tick += 1
                t_next += self.p.dt_s
                done = self.world.done(tick, max_ticks, self.o.until_done, self.barrier.settled_lost())
                if tick % 5 == 0 or done:
                    self._pub_status.put(self._status(tick, done))
                if done:
                    break
            writer.append(self.world.final_row(tick, self.barrier.lost()))
            self._publish_event(tick, EventRow(EventKind.FINISHED, -1, f"{tick} ticks"))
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

    def _held(self, tick: int) -> None:
        """A hold that asks for this tick (swarm.testing's `hold`): wait before flying it until
        resumed, telling the supervisor the world lives (a Status a second). A hold asked for a
        tick already flown, or in realtime, is answered and refused (a held world stays held);
        one for a later tick moves the hold there."""
        if self.o.clock is ClockMode.REALTIME:
            if self._hold.take_request() is not None:
                self._publish_event(tick, EventRow(EventKind.HELD, -1, "realtime runs are not held"))
                self._hold.release()
            return
        held = False
        while True:
            at = self._hold.take_request()
            if at is not None and at < tick:
                self._publish_event(tick, EventRow(EventKind.HELD, -1, f"too late: at tick {tick}"))
                self._hold.hold_at(tick if held else None)
            elif at is not None and at > tick:
                return  # a later tick: due there
            if not self._hold.due(tick):
                if held:
                    log.info("resumed at tick %d", tick)
                return
            if not held or at == tick:
                self._publish_event(tick, EventRow(EventKind.HELD, -1, f"tick {tick}"))
                if not held:
                    log.info("held before tick %d", tick)
                held = True
            if not self._hold.wait_change(1.0):
                self._pub_status.put(self._status(tick, False))

    def _frames(self, snapshot: Snapshot) -> Iterator[tuple[int, Frame, float]]:
        ids = [i for i in self.ids if snapshot[i][1] is not UavMode.LOST]
        if self.pool is not None:
            yield from self.pool.render({i: kin for i, (kin, _) in snapshot.items()}, ids)
            return
        for i in ids:
            t0 = self.clock.now_s()
            frame = self.world.sim.render(i)
            yield i, frame, (self.clock.now_s() - t0) * 1e3

    def _publish_tick(self, tick: int) -> tuple[float, float, Snapshot]:
        """Publish the tick (with the neighbour-cell directory of the last commands), then each
        UAV's state and frame as soon as its frame is drawn, so agent i computes while UAV i+1
        is rendered; returns (render ms summed over frames,
        publish ms, snapshot)."""
        t0 = self.clock.now_s()
        self._put(self._pub_tick, self._obs_tick, self._tick_msg(tick))
        self._resend = []
        snapshot = self.world.snapshot(self.barrier.lost())
        est = self.world.estimate(tick, snapshot)
        air = self.world.attitude_and_wind(tick)
        frames = self._frames(snapshot)
        render_ms = 0.0
        for i in self.ids:
            kin, mode = snapshot[i]
            hdr = self._header(tick)
            frame = None
            if mode is not UavMode.LOST:
                _, frame, ms = next(frames)
                render_ms += ms
            self._t_state_pub[i] = self.clock.now_s()
            state = state_msg(hdr, i, est[i], mode, self.sc, *air[i])
            if self.o.clock is ClockMode.REALTIME:  # the agent measures its command lag by it
                state = dataclasses.replace(state, realtime=True, cmd_tick=self._cmd_ticks.get(i, -1))
            sent = [(self._pub_state[i], self._obs_state[i], state)]
            if frame is not None:
                frame = self.world.sense(tick, i, frame)
                sent.append((self._pub_cam[i], self._obs_cam[i], camera_msg(hdr, i, frame, kin, est[i])))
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
        return Tick(self._header(tick), self.p.dt_s, self.barrier.live(), self._nbr_cells)

    def _publish_again(self, tick: int) -> None:
        """The current tick once more, as first sent (the tick message with today's live set)."""
        self._pub_tick.put(self._tick_msg(tick))
        for pub, msg in self._resend:
            pub.put(msg)

    def _collect(self, tick: int, realtime_deadline_s: float) -> tuple[dict[int, tuple[float, float]], list[EventRow]]:
        if self.o.clock is ClockMode.REALTIME:
            self.clock.sleep_s(realtime_deadline_s - self.clock.now_s())
            used, self._cmd_ticks = self.barrier.latest(tick)
            self._cmd_filter = {i: c.filter_flags for i, c in used.items()}
            return {i: c.vel_cmd_xy for i, c in used.items()}, self._silence(tick)
        events: list[EventRow] = []  # silent UAVs, and lost ones whose restart is awaited
        while True:  # the barrier: every live UAV's command for this tick, however long
            res = self.barrier.wait()
            for ev in res.events:
                events.append(ev)
                self._publish_event(tick, ev)
            if res.commands is not None:
                cmds = res.commands
                self._nbr_cells = tuple(sorted((i, *c.nbr_cell) for i, c in cmds.items() if c.nbr_cell is not None))
                self._cmd_filter = {i: c.filter_flags for i, c in cmds.items()}
                return {i: c.vel_cmd_xy for i, c in cmds.items()}, events
            if res.silent:
                log.warning("tick %d: no command from %s within %.1f s; waiting for them and publishing the "
                            "tick again", tick, [e.uav_id for e in res.silent], self.o.barrier.barrier_timeout_s)
            for ev in res.silent:
                events.append(ev)
                self._publish_event(tick, ev)
            if res.again:
                self._publish_again(tick)

    def _silence(self, tick: int) -> list[EventRow]:
        """Realtime: flag, once per episode, live UAVs that sent no command for `silent_after_s`."""
        out = self.barrier.silence(tick, max(1, round(self.o.silent_after_s / self.p.dt_s)))
        for ev in out:
            log.warning("UAV %d is silent: %s", ev.uav_id, ev.detail)
            self._publish_event(tick, ev)
        return out

    def _restore(self, ckpt: Checkpoint) -> int:
        self.world.restore(ckpt)
        self.barrier.restore_lost(ckpt.lost)  # lost before the crash, unless its agent is back already
        self._nbr_cells = ckpt.nbr_cells  # the resumed tick tells agents whom to wait for, as before
        return ckpt.next_tick

    def _write_files(self, ticks: int, finished: bool, wall_s: float) -> None:
        """Timing, counters and summary.json (which `swarm up` rewrites with its processes)."""
        write_json(self.o.run_dir / TIMING_FILE, {**self.timing, "cmd_rtt_ms": self.rtt_ms})
        write_json(self.o.run_dir / summary.WORLD_FILE, {
            "ticks": ticks, "rejected_messages": self.bus.rejections.total + sum(self._agent_rejected.values()),
            "rejected_by_world": self.bus.rejections.total,
            "rejected_by_agents": {str(k): v for k, v in sorted(self._agent_rejected.items())},
            "rejected_by_reason": self.bus.rejections.snapshot(), "lost": sorted(self.barrier.lost()),
            "min_clearance_m": self.world.min_clear_m if math.isfinite(self.world.min_clear_m) else None,
        })
        head = {"run_id": self.o.run, "scenario": self.sc.name, "planner": self.o.config.planner,
                "safety": self.o.config.safety, **self.o.flight.to_json(),
                "clock": self.o.clock.value, "n": self.sc.n}
        write_json(self.o.run_dir / SUMMARY_FILE, summary.build(
            self.o.run_dir, self.sc, self.p.dt_s, head, wall_s=wall_s, interrupted=not finished, vehicle=self.p))

    def close(self) -> None:
        self.bus.close()
        if self.pool is not None:
            self.pool.close()
        self.world.close()


class _Hold:
    """The hold asked for (Hold messages, Zenoh threads) and its release (the world's loop)."""

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._at: int | None = None  # the tick to hold before; None: none asked for
        self._new: int | None = None  # a request the loop has not answered yet

    def on_msg(self, msg: Hold) -> None:
        with self._cv:
            if msg.at_tick < 0:
                self._at = None
            else:
                self._new = self._at = msg.at_tick
            self._cv.notify_all()

    def take_request(self) -> int | None:
        with self._cv:
            new, self._new = self._new, None
            return new

    def due(self, tick: int) -> bool:
        with self._cv:
            return self._at is not None and tick >= self._at

    def hold_at(self, tick: int | None) -> None:
        with self._cv:
            self._at = tick

    def release(self) -> None:
        self.hold_at(None)

    def wait_change(self, timeout_s: float) -> bool:
        """Until resumed or asked again (True), or `timeout_s` passed (False)."""
        with self._cv:
            return self._cv.wait_for(lambda: self._at is None or self._new is not None, timeout_s)


def serve(opts: WorldOptions, clock: Clock | None = None) -> int:
    return run_until_stopped(WorldServer(opts, clock or WallClock()))

