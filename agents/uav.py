"""One UAV agent process: receive -> perceive -> neighbours -> plan -> filter -> publish.

Per tick k, on its own state and camera of tick k:
1. re-declare its neighbour-cell subscriptions if it crossed a cell border;
2. publish its own neighbour state for tick k on its cell's key;
3. take the neighbour states of tick k-1 (every live agent published them before its command
   for k-1, so they are here before the world released tick k), predict them one period ahead,
   keep the k nearest within r;
4. perceive obstacles, merge them into memory, run the planner and the safety filter
   (agents/safety.py, `--safety`), publish the command for k.

It never reads another UAV's ground truth from the world. `python -m agents.uav --help`
(or `swarm agent`) lists the options.
"""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass, field

from agents.core import AgentCore, neighbour_msg, neighbour_reach_m
from agents.params import PlannerParams
from swarm import keys
from swarm.bus import DEFAULT_ENDPOINT, Bus, SessionConfig, sent_by
from swarm.clock import Clock, Stopwatch, WallClock
from swarm.lifecycle import run_command, run_until_stopped
from swarm.messages import Camera, Command, Header, NeighbourState, Status, Tick, UavMode, UavState

log = logging.getLogger("agent")


@dataclass(frozen=True)
class AgentOptions:
    run: str
    uav_id: int
    planner: str = "oapf"
    safety: str = "cbf"  # agents.safety SAFETY_MODES: the filter after the planner
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    params: PlannerParams = field(default_factory=PlannerParams)
    lease_ms: int = 1000  # a frozen agent is declared dead after about 0.75 s
    frame_wait_s: float = 1.0  # how long a state waits for its camera frame
    nbr_wait_s: float = 0.5  # how long a tick waits for the neighbour states it must have
    idle_exit_s: float | None = None  # exit after this long without any state (None: never)


STATS_PREFIX = "agent stats"  # the log line `swarm bench scale` reads at the end of a run
MAX_TICK_JUMP = 50  # a state further ahead of the last one than this is refused as from the future


class _Inbox:
    """Latest own state and camera (rings of one), and the last two neighbour states per sender.
    `version` counts accepted states, so a world resumed at an earlier tick is still heard."""

    def __init__(self) -> None:
        lock = threading.Lock()
        self.cv = threading.Condition(lock)  # own state and camera arrived
        self.cv_nbr = threading.Condition(lock)  # a tick or a neighbour state arrived
        self.state: UavState | None = None
        self.version = 0
        self.camera: Camera | None = None
        self.tick: Tick | None = None
        self.nbr: dict[int, dict[int, NeighbourState]] = {}
        self.over = False  # the world said the run has ended
        self.nbr_samples = 0  # neighbour states received (fan-in, for `swarm bench scale`)
        self._jumps: dict[type, int] = {}  # last far-ahead tick refused, per message kind

    def _own_tick(self) -> int | None:
        return None if self.state is None else self.state.header.tick

    def check_world(self, key: str, msg: UavState | Camera | Tick) -> str | None:
        """State, camera and tick: from the world, and not far ahead of the last state. A jump
        further than MAX_TICK_JUMP (a world that ran on while this agent was stopped) is taken
        once the next message of the same kind continues it; a lone far-future stamp is not."""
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

    def on_state(self, msg: UavState) -> None:
        with self.cv:
            self.state = msg
            self.version += 1
            self.cv.notify_all()

    def on_camera(self, msg: Camera) -> None:
        with self.cv:
            self.camera = msg
            self.cv.notify_all()

    def on_status(self, msg: Status) -> None:
        if msg.done:
            with self.cv:
                self.over = True
                self.cv.notify_all()

    def on_tick(self, msg: Tick) -> None:
        with self.cv:
            self.tick = msg
            self.cv_nbr.notify_all()

    def on_nbr(self, msg: NeighbourState) -> None:
        with self.cv:
            self.nbr_samples += 1
            per = self.nbr.setdefault(msg.uav_id, {})
            per[msg.header.tick] = msg
            own = self._own_tick()
            for old in [t for t in per if own is not None and t < own - 2]:
                del per[old]
            self.cv_nbr.notify_all()


class Agent:
    def __init__(self, opts: AgentOptions, clock: Clock):
        self.core = AgentCore(opts.uav_id, opts.planner, opts.params, opts.safety)
        self.o = opts
        self.p = opts.params
        self.clock = clock
        self.inbox = _Inbox()
        self.bus = Bus(SessionConfig("client", connect=opts.connect, lease_ms=opts.lease_ms),
                       opts.run, f"uav-{opts.uav_id}")
        i = opts.uav_id
        self.bus.subscribe(keys.STATE, self.inbox.on_state, self.inbox.check_world, id=i)
        self.bus.subscribe(keys.CAMERA, self.inbox.on_camera, self.inbox.check_world, id=i)
        self.bus.subscribe(keys.TICK, self.inbox.on_tick, self.inbox.check_world)
        self.bus.subscribe(keys.STATUS, self.inbox.on_status, sent_by("world"))
        self._pub_cmd = self.bus.publisher(keys.CMD, id=i)
        self._pub_debug = self.bus.publisher(keys.DEBUG, id=i)
        step_m = self.p.v_max_mps * self.p.dt_s
        self._cell_side = keys.cell_side_m(keys.heard_radius_m(neighbour_reach_m(self.p), step_m), step_m)
        self._cell: tuple[int, int] | None = None
        self._prev_cell: tuple[int, int] | None = None
        self._cell_subs: dict[tuple[int, int], object] = {}
        self._cell_since: dict[tuple[int, int], int] = {}  # step in which each cell was subscribed
        self._steps = 0
        self._pub_nbr = None
        self.bus.declare_alive(keys.Role.UAV, i)

    def _update_cells(self, x: float, y: float) -> None:
        """Subscribe the 3 x 3 blocks of this tick's and the last tick's cells (see
        keys.cell_side_m); publish on this tick's cell."""
        cell = keys.cell_of(x, y, self._cell_side)
        prev, self._prev_cell = self._prev_cell, cell
        if cell == self._cell and prev == cell:
            return
        wanted = set(keys.cells_around(cell)) | set(keys.cells_around(prev or cell))
        for c in sorted(wanted - set(self._cell_subs)):  # declare the new ones before dropping the old
            self._cell_subs[c] = self.bus.subscribe(keys.NBR, self.inbox.on_nbr, self.inbox.check_neighbour,
                                                    remote_only=True, cx=c[0], cy=c[1])
            self._cell_since[c] = self._steps
        for c in sorted(set(self._cell_subs) - wanted):
            self.bus.drop(self._cell_subs.pop(c))
            del self._cell_since[c]
        if cell != self._cell:
            if self._pub_nbr is not None:
                self.bus.drop(self._pub_nbr)
            self._pub_nbr = self.bus.publisher(keys.NBR, cx=cell[0], cy=cell[1], id=self.o.uav_id)
            self._cell = cell

    def _wait_inputs(self, seen_version: int) -> tuple[UavState, Camera | None, int] | None:
        """Block until a state newer than `seen_version` is here, then for its frame."""
        ib = self.inbox
        t0 = self.clock.now_s()
        with ib.cv:
            while ib.version <= seen_version:
                if ib.over:
                    return None
                if self.o.idle_exit_s is not None and self.clock.now_s() - t0 > self.o.idle_exit_s:
                    return None
                ib.cv.wait(0.2)
            state, version = ib.state, ib.version
            if state.mode == UavMode.LOST.value:
                return state, None, version
            deadline = self.clock.now_s() + self.o.frame_wait_s
            while ib.camera is None or ib.camera.header.tick < state.header.tick:
                left = deadline - self.clock.now_s()
                if left <= 0:
                    log.warning("tick %d: no camera frame; planning from memory", state.header.tick)
                    return state, None, version
                ib.cv.wait(left)
            cam = ib.camera if ib.camera.header.tick == state.header.tick else None
            return state, cam, version

    def _wait_neighbours(self, tick: int) -> None:
        """Wait, at most nbr_wait_s, for the neighbour states of tick-1 that must come: those of
        UAVs whose cell (from the tick's directory) this agent has subscribed since before
        tick-1. With direct callbacks they are already here on one router; the wait keeps the
        guarantee where order is not kept (several routers, other transports)."""
        if self._steps < 2:
            return
        settled = {c for c, since in self._cell_since.items() if since <= self._steps - 1}
        ib = self.inbox
        deadline = self.clock.now_s() + self.o.nbr_wait_s
        with ib.cv:
            while ib.tick is None or ib.tick.header.tick < tick:
                left = deadline - self.clock.now_s()
                if left <= 0:
                    log.warning("tick %d: no tick message; planning with the neighbour states at hand", tick)
                    return
                ib.cv_nbr.wait(left)
            if ib.tick.header.tick != tick:
                return
            expected = {j for j, cx, cy in ib.tick.nbr_cells if j != self.o.uav_id and (cx, cy) in settled}
            while missing := sorted(j for j in expected if tick - 1 not in ib.nbr.get(j, {})):
                left = deadline - self.clock.now_s()
                if left <= 0:
                    log.warning("tick %d: no neighbour state from %s within %.1f s", tick, missing, self.o.nbr_wait_s)
                    return
                ib.cv_nbr.wait(left)

    def _received(self, tick: int) -> dict[int, NeighbourState]:
        """Neighbour states stamped tick-1, by sender."""
        with self.inbox.cv:
            return {j: per[tick - 1] for j, per in self.inbox.nbr.items()
                    if j != self.o.uav_id and (tick - 1) in per}

    def step(self, state: UavState, cam: Camera | None) -> Command:
        sw = Stopwatch()
        self._steps += 1
        self._update_cells(state.pos_world[0], state.pos_world[1])
        hdr = Header(self.o.run, self.bus.sender, self.bus.next_seq(), state.header.tick, state.header.t_sim)
        self._pub_nbr.put(neighbour_msg(hdr, state))
        res = self.core.step(state, cam, self._received(state.header.tick))
        cmd = Command(hdr, self.o.uav_id, res.vel_cmd_xy, compute_ms=sw.ms(),
                      rejected=self.bus.rejections.total, nbr_cell=self._cell, filter_flags=res.filter_flags)
        self._pub_cmd.put(cmd)
        if self._pub_debug.has_subscribers:  # an observer: building the message costs per tick
            self._pub_debug.put(self.core.debug(hdr, res))
        return cmd

    def run(self) -> int:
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
            self._wait_neighbours(state.header.tick)
            self.step(state, cam)

    def close(self) -> None:
        log.info("%s %s", STATS_PREFIX, json.dumps({"steps": self._steps, "nbr_samples": self.inbox.nbr_samples}))
        if self.bus.rejections.total:
            log.info("refused %d messages: %s", self.bus.rejections.total, self.bus.rejections.snapshot())
        self.bus.close()


def serve(opts: AgentOptions, clock: Clock | None = None) -> int:
    return run_until_stopped(Agent(opts, clock or WallClock()))


def main(argv: list[str] | None = None) -> None:
    run_command("agent", argv)


if __name__ == "__main__":
    main()
