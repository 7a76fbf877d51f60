"""What the observer takes from Zenoh: the run to observe (`find_run`) and what the callbacks
store for the logging thread (`Inbox`): a bounded FIFO for small messages, a byte-bounded
buffer for the camera frames the image rate picks. Callbacks never block; when the logging
thread falls behind, the oldest waiting messages are dropped and counted."""

from __future__ import annotations

import math
import threading
from collections import deque

from swarm.core import keys
from swarm.core.bus import SessionConfig, live_runs
from swarm.core.clock import Clock, WallClock
from swarm.core.errors import BusError, ConfigError
from swarm.core.messages import Camera
from swarm.observer.options import ObserveOptions

FIFO_LEN = 10_000  # small messages waiting for the logging thread (about 1-2 KiB each decoded)
_FRAME_BYTES = 32 * 1024 * 1024  # picked camera frames waiting (64 KiB each at 128 x 128)


class Inbox:
    """What the Zenoh callbacks store for the logging thread. Callbacks never block."""

    def __init__(self, image_hz: float, clock: Clock) -> None:
        self.clock = clock
        self.cv = threading.Condition()
        self.fifo: deque = deque(maxlen=FIFO_LEN)
        self.frames: deque = deque()  # frames picked by the image rate, at most _FRAME_BYTES
        self._frame_bytes = 0
        self.dropped = 0
        self._image_hz = image_hz
        self._next_frame_t: dict[int, float] = {}
        self.world_gone_at: float | None = None  # when the world's token went (None: there or never seen)

    def put(self, msg: object) -> None:
        with self.cv:
            if len(self.fifo) == self.fifo.maxlen:
                self.dropped += 1
            self.fifo.append(msg)
            self.cv.notify()

    def on_camera(self, msg: Camera) -> None:
        t = msg.header.t_sim
        with self.cv:
            if t + 1e-9 < self._next_frame_t.get(msg.uav_id, -math.inf):
                return
            self._next_frame_t[msg.uav_id] = next_sample_t(t, self._image_hz)
            self.frames.append(msg)
            self._frame_bytes += msg.depth_mm.nbytes + msg.seg.nbytes
            while self._frame_bytes > _FRAME_BYTES:  # the logging thread fell behind: oldest go
                old = self.frames.popleft()
                self._frame_bytes -= old.depth_mm.nbytes + old.seg.nbytes
                self.dropped += 1
            self.cv.notify()

    def on_alive(self, role: keys.Role, ident: str, alive: bool) -> None:
        if role is keys.Role.WORLD:
            with self.cv:
                self.world_gone_at = None if alive else self.clock.now_s()
                self.cv.notify()

    def take(self, timeout_s: float) -> tuple[list, list[Camera]]:
        with self.cv:
            if not self.fifo and not self.frames:
                self.cv.wait(timeout_s)
            msgs = list(self.fifo)
            self.fifo.clear()
            frames = list(self.frames)
            self.frames.clear()
            self._frame_bytes = 0
        return msgs, frames


def next_sample_t(t_sim: float, hz: float) -> float:
    """The first time on the 1/hz grid strictly after `t_sim` [s] (so picks are deterministic)."""
    return (math.floor(t_sim * hz + 1e-6) + 1) / hz


def find_run(opts: ObserveOptions, clock: Clock | None = None, stop: threading.Event | None = None) -> str | None:
    """The run to observe: the one given (once the router answers), or the only run with a live
    world, waiting up to `wait_s` for the router and for that world. None if `stop` is set first."""
    clock = clock or WallClock()
    stop = stop or threading.Event()
    cfg = SessionConfig("client", connect=opts.connect, extra_json5=opts.extra_json5,
                        user=opts.user, password=opts.password)
    deadline = clock.now_s() + opts.wait_s
    while not stop.is_set():
        try:
            runs = sorted(live_runs(cfg, timeout_s=0.5))
        except BusError:
            if clock.now_s() > deadline:
                raise
            clock.sleep_s(0.5)
            continue
        if opts.run is not None:
            return keys.check_run_id(opts.run)
        if len(runs) == 1:
            return runs[0]
        if len(runs) > 1:
            raise ConfigError(f"several runs are live ({', '.join(runs)}); pick one with --run")
        if clock.now_s() > deadline:
            raise ConfigError(f"no run has a live world at {', '.join(opts.connect)} after {opts.wait_s:.0f} s; "
                              "start `swarm up` or pass --run")
        clock.sleep_s(0.5)
    return None
