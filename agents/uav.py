"""One UAV agent process: receive -> perceive -> neighbours -> plan -> filter -> publish.

At start it takes the run's configuration the world serves (planner, safety mode, every
parameter; swarm/core/run_config.py), then declares itself alive. Per tick k, on its own state and camera of tick k:
1. re-declare its neighbour-cell subscriptions if it crossed a cell border;
2. publish its own neighbour state for tick k on its cell's key;
3. take the neighbour states of tick k-1 (every live agent published them before its command
   for k-1, so they are here before the world released tick k), predict them one period ahead,
   keep the k nearest within r;
4. perceive obstacles, merge them into memory, run the planner and the safety filter
   (agents/safety.py, `--safety`), publish the command for k.

Realtime (the state says so): step 3 takes each neighbour's newest state instead, without
waiting (one silent past its command's horizon is taken for braked where it went silent,
agents.core.braked_neighbour), and the command is planned for when the world will fly it
(`_lead`; docs/safety.md, "Late neighbour states and late commands").

Its waits (for the frame, the tick, the neighbour states it must have) have no time limit: in
lockstep a partial input would change the trajectory. They end when the input comes, a newer
state supersedes it, or the run ends; the limits below only log. A state for a tick it already
answered (the world published the tick again: something was lost in flight, or a resumed world
replays it) is answered with the cached neighbour states and command, never re-planned.

With `checkpoint` (lockstep under `swarm up --restart`) it saves its state each tick before
sending the command (agents/checkpoint.py); started again with `resume`, it takes that state back
and answers the tick the world waits at as the process before it would have.

It never reads another UAV's ground truth from the world. `swarm agent --help` lists the
options (the supervisor starts it as `python -m agents`, agents/__main__.py).
"""

from __future__ import annotations

import gc
import json
import logging
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

from agents import checkpoint
from agents.core import MAX_NEIGHBOUR_AGE_S, AgentCore, Lead, neighbour_msg, neighbour_reach_m
from agents.neighbours import cell_of, cell_side_m, cells_around, heard_radius_m
from agents.plugins import params_type
from swarm.core import keys, run_config
from swarm.core.bus import DEFAULT_ENDPOINT, Bus, Inlet, SessionConfig, sent_by
from swarm.core.clock import Clock, Stopwatch, WallClock
from swarm.core.errors import SwarmError
from swarm.core.lifecycle import run_until_stopped
from swarm.core.messages import (
    FILTER_FAILED,
    PLANNER_FAILED,
    Camera,
    Command,
    Header,
    NeighbourState,
    Status,
    Tick,
    UavMode,
    UavState,
)
from swarm.core.run_config import ClockMode, Overrides, RunConfig

log = logging.getLogger("agent")


@dataclass(frozen=True)
class AgentOptions:
    run: str
    uav_id: int
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    overrides: Overrides = field(default_factory=Overrides)  # its own options: must agree with the run's
    config_wait_log_s: float = 5.0  # still no run configuration from the world after this long is logged
    lease_ms: int = 1000  # a frozen agent is declared dead after about 0.75 s
    frame_wait_s: float = 1.0  # a state still without its camera frame after this long is logged
    nbr_wait_s: float = 0.5  # a tick still without the neighbour states it must have is logged
    idle_exit_s: float | None = None  # exit after this long without any state (None: never)
    checkpoint: Path | None = None  # lockstep: rewritten each tick (agents/checkpoint.py)
    resume: bool = False  # continue from `checkpoint` if it is there


LAG_WINDOW = 20  # realtime: the command lag planned for is the longest of this many states' [ticks]
MAX_LEAD_TICKS = 15  # realtime: the longest lag planned for; later commands are braked by the world [ticks]
HOLD_SPARE_TICKS = 2  # realtime: a command stays safe this many periods later than the lag planned for
STATS_PREFIX = "agent stats"  # the log line `swarm bench scale` reads at the end of a run
MAX_TICK_JUMP = 50  # a state further ahead of the last one than this is refused as from the future
WAKE_S = 0.2  # the longest an agent's wait for its inputs blocks before it looks at the run's end and its logs [s]
NBR_POLL_S = 0.001  # a neighbour state not yet here when its tick's state came is looked for this often [s]
# Samples queued per inlet between two reads; beyond, the oldest are dropped. While the agent
# blocks on its own inlet the others fill for up to WAKE_S: room for a flood of a few hundred
# samples a second (a good sample lost to a bigger one costs a re-published tick, not a divergence).
OWN_QUEUE, TICK_QUEUE, STATUS_QUEUE, CELL_QUEUE = 64, 256, 64, 256


class _Inbox:
    """What this agent has heard: latest own state and camera, the tick, the last two neighbour
    states per sender. It is read on the agent's own thread (`pump`): Zenoh's thread only queues
    samples (`Bus.inlet`), so nothing of the agent runs there and nothing needs a lock. `version`
    counts accepted states, so a world resumed at an earlier tick is still heard."""

    def __init__(self, bus: Bus, uav_id: int) -> None:
        self._bus = bus
        # state and camera share one queue: the one the agent blocks on; the waker ends each wait
        # within WAKE_S, so the run's end, a signal and the wait logs are seen
        self._own = bus.inlet((keys.STATE, keys.CAMERA), self.check_world, capacity=OWN_QUEUE,
                              wake_every_s=WAKE_S, id=uav_id)
        self._world = (bus.inlet((keys.TICK,), self.check_world, capacity=TICK_QUEUE),
                       bus.inlet((keys.STATUS,), sent_by("world"), capacity=STATUS_QUEUE))
        self._cells: dict[tuple[int, int], Inlet] = {}
        self._on = {keys.STATE: self._on_state, keys.CAMERA: self._on_camera, keys.TICK: self._on_tick,
                    keys.STATUS: self._on_status, keys.NBR: self._on_nbr}
        self.state: UavState | None = None
        self.version = 0
        self.camera: Camera | None = None
        self.tick: Tick | None = None
        self.nbr: dict[int, dict[int, NeighbourState]] = {}
        self.over = False  # the world said the run has ended
        self.nbr_samples = 0  # distinct neighbour states received, re-sends not counted (fan-in, `swarm bench scale`)
        self._jumps: dict[type, int] = {}  # last far-ahead tick refused, per message kind

    def pump(self, block: bool) -> None:
        """Take in what is queued; with `block`, first wait for a sample of this UAV's own
        (state, camera, or the waker's): at most WAKE_S."""
        self._take(self._own.wait() if block else self._own.take())
        for inlet in (*self._world, *self._cells.values()):
            self._take(inlet.take())

    def _take(self, got: list) -> None:
        for topic, msg in got:
            self._on[topic](msg)

    def listen_cell(self, c: tuple[int, int]) -> None:
        self._cells[c] = self._bus.inlet((keys.NBR,), self.check_neighbour, remote_only=True,
                                         capacity=CELL_QUEUE, cx=c[0], cy=c[1])

    def drop_cell(self, c: tuple[int, int]) -> None:
        inlet = self._cells.pop(c)
        self._take(inlet.take())  # what came before the drop counts, as it did when it came
        self._bus.drop(inlet)

    def _own_tick(self) -> int | None:
        return None if self.state is None else self.state.header.tick

    def check_world(self, key: str, msg: UavState | Camera | Tick) -> str | None:
        """State, camera and tick: from the world, and not far ahead of the last state. A jump
        further than MAX_TICK_JUMP (a world that ran on while this agent was stopped) is taken
        once the next message of the same kind continues it; a lone far-future stamp is not (nor
        one repeated: the world does not wait for a rejoining agent until it has answered)."""
        if msg.header.sender != "world":
            return "wrong_sender"
        own = self._own_tick()
        if own is None or msg.header.tick <= own + MAX_TICK_JUMP:
            return None
        kind = type(msg)
        pending = self._jumps.get(kind)
        self._jumps[kind] = msg.header.tick
        if pending is not None and msg.header.tick == pending + 1:
            return None
        return "future_tick"

    def check_neighbour(self, key: str, msg: NeighbourState) -> str | None:
        if msg.header.sender != f"uav-{msg.uav_id}":
            return "wrong_sender"
        own = self._own_tick()
        if own is not None and msg.header.tick > own + MAX_TICK_JUMP:
            return "future_tick"
        return None

    def _on_state(self, msg: UavState) -> None:
        self.state = msg
        self.version += 1

    def _on_camera(self, msg: Camera) -> None:
        self.camera = msg

    def _on_status(self, msg: Status) -> None:
        self.over = self.over or msg.done

    def _on_tick(self, msg: Tick) -> None:
        self.tick = msg

    def _on_nbr(self, msg: NeighbourState) -> None:
        per = self.nbr.setdefault(msg.uav_id, {})
        self.nbr_samples += msg.header.tick not in per
        per[msg.header.tick] = msg
        own = self._own_tick()
        newest = max(per)  # kept however old: realtime uses it while it is young enough
        for old in [t for t in per if own is not None and t < own - 2 and t != newest]:
            del per[old]


class Agent:
    def __init__(self, opts: AgentOptions, clock: Clock):
        self.o = opts
        self.cfg = RunConfig()  # the run's, once the world serves it (_take_config)
        self.p = self.cfg.planner_params
        self.core: AgentCore | None = None
        self.clock = clock
        self.bus = Bus(SessionConfig("client", connect=opts.connect, lease_ms=opts.lease_ms),
                       opts.run, f"uav-{opts.uav_id}")
        self.inbox = _Inbox(self.bus, opts.uav_id)
        self._pub_cmd = self._pub_debug = None  # with the run's configuration (its clock sets their lanes)
        self._cell_side = 0.0  # set with the run's configuration
        self._cell: tuple[int, int] | None = None
        self._prev_cell: tuple[int, int] | None = None
        self._cell_since: dict[tuple[int, int], int] = {}  # step in which each cell was subscribed
        self._steps = 0
        self._nbr_polls = 0  # lockstep: polls for neighbour states not yet here when the state came (stats line)
        self._pub_nbr = None
        # what was sent for the last two ticks: (neighbour state, its cell, command)
        self._sent: dict[int, tuple[NeighbourState, tuple[int, int], Command | None]] = {}
        # realtime: the commands of the last MAX_LEAD_TICKS ticks, and the lags of the last LAG_WINDOW states
        self._cmds: dict[int, tuple[float, float]] = {}
        self._lags: deque[int] = deque(maxlen=LAG_WINDOW)

    def _take_config(self) -> bool:
        """Wait for the run's configuration the world serves, fly with it, then declare this agent
        alive (the world and the supervisor wait for that). False: the run ended first, or
        idle_exit_s passed. Raises ConfigError if this agent's own options say otherwise."""
        where = keys.meta_key(self.o.run)
        t0 = self.clock.now_s()
        logged = False
        while (payload := self.bus.fetch(where, timeout_s=1.0)) is None:
            self.inbox.pump(block=False)
            waited_s = self.clock.now_s() - t0
            if self.inbox.over or (self.o.idle_exit_s is not None and waited_s > self.o.idle_exit_s):
                return False
            if not logged and waited_s > self.o.config_wait_log_s:
                log.warning("no run configuration on %s after %.0f s; is the world up? waiting", where, waited_s)
                logged = True
            self.clock.sleep_s(0.2)
        self.cfg = run_config.decode(payload, where, params_type)
        run_config.check_agrees(self.cfg, self.o.overrides, self.o.run)
        self.p = self.cfg.planner_params
        self.bus.realtime = self.cfg.clock == ClockMode.REALTIME.value
        # not heard by this agent's own inlet of state and camera, which shares their keys
        self._pub_cmd = self.bus.publisher(keys.CMD, remote_only=True, id=self.o.uav_id)
        self._pub_debug = self.bus.publisher(keys.DEBUG, remote_only=True, id=self.o.uav_id)
        self.core = AgentCore(self.o.uav_id, self.cfg.planner, self.p, self.cfg.safety)
        step_m = self.p.v_max_mps * self.p.dt_s
        self._cell_side = cell_side_m(heard_radius_m(neighbour_reach_m(self.p), step_m), step_m)
        log.info("run configuration from the world: planner %s, safety %s, m_safe_m %r, v_max_mps %r",
                 self.cfg.planner, self.cfg.safety, self.p.m_safe_m, self.p.v_max_mps)
        if self.o.resume and self.o.checkpoint is not None:
            self._resume(self.o.checkpoint)
        self.bus.declare_alive(keys.Role.UAV, self.o.uav_id)
        return True

    def _resume(self, path: Path) -> None:
        """Take back the state of the process before this one (its checkpoint, if it wrote one):
        the core's memory, the neighbour cells it had subscribed, what it sent for the last two
        ticks. A file that is not a checkpoint of this UAV is logged and ignored."""
        try:
            ckpt = checkpoint.load(path)
        except (OSError, ValueError, KeyError, TypeError, SwarmError) as exc:
            log.warning("cannot resume from %s (%s); starting afresh", path, exc)
            return
        if ckpt is None:
            log.info("no checkpoint at %s yet; starting afresh", path)
            return
        if (ckpt.uav_id, ckpt.planner) != (self.o.uav_id, self.cfg.planner):
            log.warning("%s holds UAV %d's %s state, not UAV %d's %s; starting afresh", path, ckpt.uav_id,
                        ckpt.planner, self.o.uav_id, self.cfg.planner)
            return
        self.core.restore(ckpt.core)
        self._steps, self._cell, self._prev_cell, self._sent = ckpt.steps, ckpt.cell, ckpt.prev_cell, ckpt.sent
        for c, since in sorted(ckpt.cell_since.items()):
            self._subscribe_cell(c, since)
        if self._cell is not None:
            self._pub_nbr = self.bus.publisher(keys.NBR, cx=self._cell[0], cy=self._cell[1], id=self.o.uav_id)
        log.info("resumed from %s after step %d (ticks %s sent)", path, self._steps, sorted(self._sent))

    def _save(self) -> None:
        checkpoint.save(self.o.checkpoint, checkpoint.AgentCheckpoint(
            self.o.uav_id, self.cfg.planner, self.core.state(), self._steps, self._cell, self._prev_cell,
            dict(self._cell_since), dict(self._sent)))

    def _subscribe_cell(self, c: tuple[int, int], since: int) -> None:
        """Subscribe to neighbour cell `c`, noting the step it was subscribed in."""
        self.inbox.listen_cell(c)
        self._cell_since[c] = since

    def _update_cells(self, x: float, y: float) -> None:
        """Subscribe the 3 x 3 blocks of this tick's and the last tick's cells (see
        agents.neighbours.cell_side_m); publish on this tick's cell."""
        cell = cell_of(x, y, self._cell_side)
        prev, self._prev_cell = self._prev_cell, cell
        if cell == self._cell and prev == cell:
            return
        wanted = set(cells_around(cell)) | set(cells_around(prev or cell))
        for c in sorted(wanted - set(self._cell_since)):  # declare the new ones before dropping the old
            self._subscribe_cell(c, self._steps)
        for c in sorted(set(self._cell_since) - wanted):
            self.inbox.drop_cell(c)
            del self._cell_since[c]
        if cell != self._cell:
            if self._pub_nbr is not None:
                self.bus.drop(self._pub_nbr)
            self._pub_nbr = self.bus.publisher(keys.NBR, cx=cell[0], cy=cell[1], id=self.o.uav_id)
            self._cell = cell

    def _wait_inputs(self, seen_version: int) -> tuple[UavState, Camera | None, int] | None:
        """Block until a state newer than `seen_version` is here, then for its frame (none for a
        lost UAV or a tick already answered); a newer state arriving meanwhile replaces it."""
        ib = self.inbox
        t0 = self.clock.now_s()
        ib.pump(block=False)
        while ib.version <= seen_version:
            if ib.over:
                return None
            if self.o.idle_exit_s is not None and self.clock.now_s() - t0 > self.o.idle_exit_s:
                return None
            ib.pump(block=True)
        logged = False
        t0 = self.clock.now_s()
        while True:
            state, version = ib.state, ib.version
            tick = state.header.tick
            if state.mode == UavMode.LOST.value or tick in self._sent:
                return state, None, version
            if ib.camera is not None and ib.camera.header.tick == tick:
                return state, ib.camera, version
            if ib.over:
                return None
            if not logged and self.clock.now_s() - t0 > self.o.frame_wait_s:
                log.warning("tick %d: no camera frame after %.1f s; waiting for it", tick, self.o.frame_wait_s)
                logged = True
            ib.pump(block=True)

    def _wait_neighbours(self, tick: int, version: int) -> None:
        """Wait for the neighbour states of tick-1 that must come: those of live UAVs (the tick's
        `live`) whose cell (the tick's directory) this agent has subscribed since before tick-1.
        On one router they are queued before the state of `tick` (one lane: the world sent that
        state after their senders' commands), so they are taken in with it; the wait keeps the
        guarantee where order is not kept (several routers, other transports) or a sample was
        lost (the world then publishes the tick again, and each agent re-sends its neighbour
        state), polling every NBR_POLL_S. A newer state ends the wait (realtime: this tick is
        late already)."""
        if self._steps < 2:
            return
        settled = {c for c, since in self._cell_since.items() if since <= self._steps - 1}
        ib = self.inbox
        t0 = self.clock.now_s()
        logged = False
        while not ib.over and ib.state.header.tick == tick:
            if ib.version != version:  # the tick again: others may miss our last neighbour state
                version = ib.version
                self._resend(tick - 1, command=False)
                continue
            missing = None
            if ib.tick is not None and ib.tick.header.tick == tick:
                live = set(ib.tick.live)
                missing = sorted(j for j, cx, cy in ib.tick.nbr_cells if j != self.o.uav_id and j in live
                                 and (cx, cy) in settled and tick - 1 not in ib.nbr.get(j, {}))
                if not missing:
                    return
            elif ib.tick is not None and ib.tick.header.tick > tick:
                return
            if not logged and self.clock.now_s() - t0 > self.o.nbr_wait_s:
                log.warning("tick %d: %s after %.1f s; waiting", tick,
                            f"no neighbour state from {missing}" if missing else "no tick message", self.o.nbr_wait_s)
                logged = True
            self._nbr_polls += 1
            self.clock.sleep_s(NBR_POLL_S)
            ib.pump(block=False)

    def _resend(self, tick: int, command: bool = True) -> None:
        """Publish again what was sent for `tick` (and the neighbour state of the tick before),
        exactly as first sent."""
        for t in (tick - 1, tick) if command else (tick,):
            if t not in self._sent:
                continue
            nbr, cell, cmd = self._sent[t]
            self.bus.put(keys.NBR, nbr, cx=cell[0], cy=cell[1], id=self.o.uav_id)
            if command and t == tick and cmd is not None:
                self._pub_cmd.put(cmd)

    def _received(self, tick: int, realtime: bool = False) -> dict[int, NeighbourState]:
        """Neighbour states by sender: stamped tick-1 (lockstep), or (realtime) the newest one
        stamped at most `tick`: however old where it states its command's horizon (past that the
        core takes the neighbour for braked, agents.core.braked_neighbour), else at most
        MAX_NEIGHBOUR_AGE_S old."""
        if not realtime:
            return {j: per[tick - 1] for j, per in self.inbox.nbr.items()
                    if j != self.o.uav_id and (tick - 1) in per}
        self.inbox.pump(block=False)  # the newest there is
        oldest = tick - MAX_NEIGHBOUR_AGE_S / self.p.dt_s
        out = {}
        for j, per in self.inbox.nbr.items():
            newest = max((t for t in per if t <= tick), default=None)
            if j != self.o.uav_id and newest is not None and (per[newest].horizon_ticks or newest >= oldest):
                out[j] = per[newest]
        return out

    def _lead(self, state: UavState) -> Lead:
        """Realtime: when the world will fly the command for `state`. Its `cmd_tick` is the stamp
        of the newest command the world held when it stepped to this tick, so that command was
        (tick - 1 - cmd_tick) periods old when flown: the lag. The commands sent after it are
        still to be flown, one a period, before this one (`Lead.pending`); the command must stay
        safe if flown as late as the longest lag of the last LAG_WINDOW states, plus HOLD_SPARE_TICKS."""
        tick, flown = state.header.tick, state.cmd_tick
        if flown >= 0:
            self._lags.append(tick - 1 - flown)
        pending = tuple(u for t, u in sorted(self._cmds.items()) if flown < t < tick)[-MAX_LEAD_TICKS:]
        lag = min(max(self._lags, default=0), MAX_LEAD_TICKS)
        return Lead(pending, 1 + HOLD_SPARE_TICKS + max(0, lag - len(pending)))

    def step(self, state: UavState, cam: Camera | None) -> Command:
        sw = Stopwatch()
        self._steps += 1
        self._update_cells(state.pos_world[0], state.pos_world[1])
        tick = state.header.tick
        hdr = Header(self.o.run, self.bus.sender, self.bus.next_seq(), tick, state.header.t_sim)
        lead = self._lead(state) if state.realtime else None
        nbr = neighbour_msg(hdr, state, 0 if lead is None else lead.horizon_ticks)
        self._pub_nbr.put(nbr)
        self._sent[tick] = (nbr, self._cell, None)
        res = self.core.step(state, cam, self._received(tick, state.realtime), lead)
        if res.filter_flags & PLANNER_FAILED and self.core.planner_failures == 1:
            log.error("planner %s failed at tick %d (%s); UAV %d holds while it fails (counted in the summary "
                      "as planner_failures)", self.cfg.planner, tick, self.core.planner_error, self.o.uav_id)
        if res.filter_flags & FILTER_FAILED and self.core.filter_failures == 1:
            log.error("filter %s failed at tick %d (%s); UAV %d holds, through cbf, while it fails (counted in "
                      "the summary as filter_failures)", self.cfg.safety, tick, self.core.filter_error, self.o.uav_id)
        cmd = Command(hdr, self.o.uav_id, res.vel_cmd_xy, compute_ms=sw.ms(),
                      rejected=self.bus.rejections.total, nbr_cell=self._cell, filter_flags=res.filter_flags,
                      horizon_ticks=0 if lead is None else lead.horizon_ticks)
        self._sent[tick] = (nbr, self._cell, cmd)
        for old in [t for t in self._sent if t < tick - 1]:
            del self._sent[old]
        if lead is not None:
            self._cmds[tick] = res.vel_cmd_xy
            for old in [t for t in self._cmds if t <= tick - MAX_LEAD_TICKS]:
                del self._cmds[old]
        if self.o.checkpoint is not None:  # before sending: a restart never misses a command that left
            self._save()
        self._pub_cmd.put(cmd)
        if self._pub_debug.has_subscribers:  # an observer: building the message costs per tick
            self._pub_debug.put(self.core.debug(hdr, res))
        return cmd

    def run(self) -> int:
        if not self._take_config():
            log.info("no vehicle parameters from the world before the run ended (or idle_exit_s); exiting")
            return 0
        seen = 0
        while True:
            got = self._wait_inputs(seen)
            if got is None:
                if self.inbox.over:
                    log.info("the run has ended; exiting")
                else:
                    log.info("no state for %.0f s; exiting", self.o.idle_exit_s)
                return 0
            state, cam, seen = got
            if state.mode == UavMode.LOST.value:
                continue  # the world holds this body; a restarted agent gets a fresh token
            if state.header.tick in self._sent:  # answered already: the same answer, not a new plan
                self._resend(state.header.tick)
                continue
            if not state.realtime:  # realtime plans on what it has heard, however old (agents.core.predict)
                self._wait_neighbours(state.header.tick, seen)
            self.step(state, cam)

    def close(self) -> None:
        log.info("%s %s", STATS_PREFIX, json.dumps({"steps": self._steps, "nbr_samples": self.inbox.nbr_samples,
                                                  "nbr_polls": self._nbr_polls}))
        if self.bus.rejections.total:
            log.info("refused %d messages: %s", self.bus.rejections.total, self.bus.rejections.snapshot())
        self.bus.close()


# Python's collector, for a process that allocates thousands of short-lived objects a tick
# (messages, arrays, perception's pieces): at its default threshold (700 allocations) the young
# generation is collected several times a tick while that tick's objects are still alive, and
# each survivor is traversed again as it is promoted. Collecting every 20000 allocations, with
# what start-up loaded frozen out of every collection, costs less (docs/scale.md, "An agent's
# memory and its collector").
GC_THRESHOLD = (20_000, 10, 10)


def serve(opts: AgentOptions, clock: Clock | None = None) -> int:
    """Run one agent process to its end (the process's own: it sets the collector)."""
    gc.freeze()
    gc.set_threshold(*GC_THRESHOLD)
    return run_until_stopped(Agent(opts, clock or WallClock()))

