"""The observer: the whole swarm in Rerun, live, saved to an .rrd, or served to a viewer elsewhere.

`swarm observe --help` lists the options; `observe(opts)` is the
typed entry. The only module that imports Rerun.

It only reads: Zenoh callbacks decode (`Bus.subscribe`) and store (a bounded FIFO for small
messages, a byte-bounded buffer for the camera frames the image rate picks) and never block, so
a late, departing or killed observer changes nothing for the swarm. It reads only lanes that
Zenoh drops for a slow reader (keys.OBSERVER_TOPICS), so a frozen or slow one loses samples
and never holds the router, the world or the agents back. One logging thread turns
what is stored into Rerun rows, each stamped with the message's own `header.tick` ("tick") and
`header.t_sim` ("sim_time"); Rerun's wall-clock `log_time` / `log_tick` timelines are off. It
subscribes to the world's observer copies of ticks, states and (unless `image_hz` is 0) camera
frames, and to status, debug and events; not to commands or neighbour states. Each UAV's state
of a tick is logged once (a resumed world publishes its first tick again).

Entity paths (mirroring the key expressions):

    world/obstacles                    static: cylinders and boxes of the scenario as loaded
    world/uav/{id}                     position and label, every state
    world/uav/{id}/body                transform (position, yaw_rad) of a small box and heading arrow
    world/uav/{id}/target              static: the UAV's formation slot
    world/uav/{id}/trail               the last `trail_points` positions sampled at `trail_hz`
    world/uav/{id}/forces              arrows f_att, f_rep, f_int, v_cmd (length clamped), every debug
    world/uav/{id}/sub_goal            the planner's sub-goal (cleared when it has none)
    world/uav/{id}/links               lines to the neighbours the planner used
    world/uav/{id}/riskiest            ring around the remembered obstacle of highest risk
    world/uav/{id}/camera              pinhole (static) and pose, at `image_hz`
    world/uav/{id}/camera/depth        depth image [mm], at `image_hz`
    world/uav/{id}/camera/seg          segmentation image (annotation context on `world`)
    metrics/min_separation_m           smallest UAV-UAV distance of the tick
    metrics/min_clearance_m            smallest UAV-to-obstacle-surface distance of the tick
    metrics/formation_error_m          largest design-edge error ||p_i - p_j| - d| of the tick
    metrics/limits/...                 collision limits 2 r_uav, r_uav and eq 3's tolerance phi
    metrics/speed_mps                  speed, one series per UAV
    metrics/path_length_m              path flown so far, one series per UAV
    metrics/heading_changes            heading changes (> 5 degrees) so far, one series per UAV
    metrics/risk/{id}                  risk of the riskiest remembered obstacle (DEBUG_SERIES)
    summary                            Markdown: setup (the run meta swarm up serves), result, colours
    events                             start, collision, arrival, near miss, lost, mode, ... text rows

Each UAV has one colour (`uav_colour`) in the 3-D view, the plots and the segmentation.
`default_blueprint` lays the views out; docs/observer.md shows it and says what each is for.

Rates are in simulated time, so a recording does not depend on the machine's speed. Memory is
bounded: the FIFO, the frame buffer, the recent ticks and the trails have fixed sizes, rows
are sent to the sinks as they are made, and a served recording keeps at most `memory_limit` for
late viewers (Rerun drops the oldest data, never the static data). If the logging thread falls
behind, the oldest waiting messages are dropped and counted.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# Rerun's analytics pipeline (re_analytics, 0.41) does not start where `CI` is set: it has no
# RERUN_* switch, and `rerun analytics disable` would change the user's global configuration.
# `TELEMETRY_ENABLED=false` keeps its OpenTelemetry exporter off. Set before Rerun is imported,
# inherited by the viewer this process spawns. The SDK itself opens no connection to any host.
RERUN_PRIVACY_ENV = {"CI": "1", "TELEMETRY_ENABLED": "false"}
for _k, _v in RERUN_PRIVACY_ENV.items():
    os.environ.setdefault(_k, _v)
# The live .rrd is written without a footer on purpose (see compact_rrd): no warning for that.
os.environ.setdefault("RUST_LOG", "warn,re_log_encoding::rrd::file_sink=error")

import rerun as rr  # noqa: E402
import rerun.blueprint as rrb  # noqa: E402

from swarm.analysis import metrics  # noqa: E402
from swarm.core import keys, scenario  # noqa: E402
from swarm.core.bus import DEFAULT_ENDPOINT, Bus, SessionConfig, live_runs  # noqa: E402
from swarm.core.clock import Clock, WallClock  # noqa: E402
from swarm.core.config import WorldParams  # noqa: E402
from swarm.core.errors import BusError, ConfigError, ScenarioError  # noqa: E402
from swarm.core.messages import (  # noqa: E402
    SEG_OBSTACLE_BASE,
    Camera,
    Debug,
    Event,
    EventKind,
    Status,
    Tick,
    UavMode,
    UavState,
)

log = logging.getLogger("observer")

APP_ID = "swarm"
DEFAULT_GRPC_PORT = 9876
_FIFO_LEN = 10_000  # small messages waiting for the logging thread (about 1-2 KiB each decoded)
_ARROW_MAX_M = 4.0  # force arrows are drawn |f| long, clamped to this [m]
_TICKS_KEPT = 100  # debug (lowest priority) may arrive many ticks after its states when busy
DRAIN_S = 5.0  # asked to stop before the run's end (until_done): how long to wait for it
WORLD_GONE_S = 10.0  # without its final event, a world whose token is gone this long has ended
_FRAME_BYTES = 32 * 1024 * 1024  # picked camera frames waiting (64 KiB each at 128 x 128)


@dataclass(frozen=True)
class ObserveOptions:
    run: str | None = None  # None: the one run with a live world on the router
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    save: Path | None = None  # write an .rrd
    serve: bool = False  # serve Rerun's gRPC endpoint for viewers elsewhere
    serve_bind: str = "127.0.0.1"
    serve_port: int = DEFAULT_GRPC_PORT
    spawn: bool = False  # open a local viewer, a client of the served endpoint (loopback unless --serve)
    memory_limit: str = "512MiB"  # the served recording's buffer and the spawned viewer's memory
    image_hz: float = 5.0  # camera frames per UAV per simulated second; 0: no images at all
    trail_hz: float = 1.0  # trail samples per simulated second
    trail_points: int = 300  # samples a trail keeps
    until_done: bool = False  # exit once the run is over (final status, or the world is gone)
    wait_s: float = 30.0  # how long to wait for the router and for a live run
    user: str | None = None  # Zenoh credentials (a router reachable from elsewhere needs them)
    password: str | None = None
    extra_json5: tuple[tuple[str, str], ...] = ()  # e.g. the TLS root CA
    ident: str = ""  # liveliness id (default: the pid)
    lease_ms: int = 1000  # a frozen observer is dropped by the router after about 0.75 s
    nice: int = 10  # niceness added to this process once its viewer runs: the swarm has the CPU first

    def __post_init__(self) -> None:
        if not (self.save or self.serve or self.spawn):
            raise ConfigError("the observer needs a sink: pass --save FILE.rrd, --serve and/or --spawn")
        if self.image_hz < 0 or self.trail_hz <= 0 or self.trail_points < 2:
            raise ConfigError(f"rates must be positive (image_hz {self.image_hz} >= 0, trail_hz "
                              f"{self.trail_hz} > 0, trail_points {self.trail_points} >= 2)")


# --- pure helpers (no I/O) ------------------------------------------------------------------

_PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                     [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]],
                    dtype=np.uint8)
_PALETTE_NAMES = ("blue", "orange", "green", "red", "purple", "brown", "pink", "grey", "olive", "cyan")
_OBSTACLE_COLOUR = (150, 110, 80)  # segmentation, 3-D and the legend alike
_GROUND_COLOUR = (40, 40, 40)
_LIMIT_COLOUR = (230, 40, 40)  # threshold lines
_SEPARATION_COLOUR = (240, 240, 240)
_CLEARANCE_COLOUR = (0, 200, 220)
_FORMATION_COLOUR = (250, 200, 40)
_DEPTH_COLORMAP = "viridis"  # fixed range 0 .. far [mm]: near is dark, far is yellow, 0 (nothing hit) dark
NEAR_MISS_MARGIN_M = 0.5  # a near miss: within this of a collision (separation or clearance)
# Per-UAV series taken from Debug: (series name under metrics/, Debug field, view title), the
# first one shown. A field the Debug message lacks (the safety filter's, before it is merged)
# has neither series nor view.
WIND_ARROW_S = 0.2  # a wind arrow is this long per m/s of wind [m / (m/s)]
_WIND_COLOUR = (120, 200, 255)
DEBUG_SERIES = tuple(row for row in (
    ("filter_interventions", "filter_interventions", "safety filter interventions (ticks so far)"),
    ("risk", "risk_max", "risk of the riskiest obstacle"),
) if row[1] in Debug.__dataclass_fields__)
_STEP_EVENTS = {EventKind.COLLISION.value, EventKind.ARRIVAL.value}  # outcomes of a physics step
_EVENT_LEVEL = {EventKind.COLLISION.value: "ERROR", EventKind.LOST.value: "WARN",
                EventKind.REJECTED.value: "WARN", EventKind.RESTARTED.value: "INFO",
                EventKind.ARRIVAL.value: "INFO", EventKind.STARTED.value: "INFO",
                EventKind.FINISHED.value: "INFO"}


def uav_colour(uav_id: int) -> tuple[int, int, int]:
    return tuple(int(c) for c in _PALETTE[uav_id % len(_PALETTE)])


def colour_name(uav_id: int) -> str:
    return _PALETTE_NAMES[uav_id % len(_PALETTE_NAMES)]


def scene_bounds(points_xy: list[tuple[float, float]],
                 obstacles: tuple[scenario.Obstacle, ...] = ()) -> tuple[float, float, float, float]:
    """(x_min, y_min, x_max, y_max) [m] around the points (starts, targets) and obstacle footprints."""
    xs = [p[0] for p in points_xy]
    ys = [p[1] for p in points_xy]
    for ob in obstacles:
        r = ob.footprint_radius_m
        xs += [ob.x_m - r, ob.x_m + r]
        ys += [ob.y_m - r, ob.y_m + r]
    return min(xs), min(ys), max(xs), max(ys)


def eye_for(bounds: tuple[float, float, float, float], altitude_m: float) -> tuple[tuple, tuple]:
    """(eye position, look target) [m] that frame `bounds` from the south, above and behind the
    start (the swarm flies along +x in the built-in scenarios; any layout stays in view)."""
    x0, y0, x1, y1 = bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    span = max(x1 - x0, y1 - y0, 10.0)
    return (cx - 0.05 * span, y0 - 0.45 * span, altitude_m + 0.32 * span), (cx, cy, 0.0)


@dataclass
class RunInfo:
    """What the summary panel says; `meta` is the run's meta.json as `swarm up` serves it."""

    run: str
    scenario: str = "?"
    n_obstacles: int = 0
    planner: str = "?"
    ids: tuple[int, ...] = ()
    meta: dict = field(default_factory=dict)
    result: dict | None = None  # the world's final status, once the run is over


def summary_markdown(info: RunInfo) -> str:
    """The summary panel: the result (once over), the run's setup and the colour key."""
    m = info.meta
    r = info.result
    if r is None:
        result = "running"
    else:
        n = max(len(info.ids), 1)
        ok = len(r["arrived"]) == n and not r["lost"] and not r["collisions"]
        result = (f"{'success' if ok else 'failure'} at tick {r['tick']} ({r['t_sim']:.1f} s): arrived "
                  f"{len(r['arrived'])}/{n}, lost {len(r['lost'])}, collisions {r['collisions']}, min separation "
                  f"{r['min_separation_m']:.2f} m, min clearance {r['min_clearance_m']:.2f} m")
    sets = ", ".join(f"`{a}`" for a in dict.fromkeys([*m.get("planner_sets", []), *m.get("world_sets", [])]))
    key = ", ".join(f"uav {i} {colour_name(i)}" for i in info.ids)
    safety = f" · **safety** {m['safety']}" if "safety" in m else ""  # a run's meta without it: not shown
    return "\n\n".join([
        f"**run** `{info.run}`",
        f"**result:** {result}",
        f"**scenario** {m.get('scenario', info.scenario)} ({info.n_obstacles} obstacles) · **planner** "
        f"{m.get('planner', info.planner)}{safety} · **UAVs** "
        f"{m.get('n', len(info.ids))} · **clock** {m.get('clock', '?')} · **seed** {m.get('seed', '?')}",
        f"**--set** {sets or 'none'}",
        f"**colours** (3-D, plots, segmentation): {key}; obstacles brown; ground and sky dark grey",
    ])


def next_sample_t(t_sim: float, hz: float) -> float:
    """The first time on the 1/hz grid strictly after `t_sim` [s] (so picks are deterministic)."""
    return (math.floor(t_sim * hz + 1e-6) + 1) / hz


def clamp_arrow(v: tuple[float, float], max_m: float = _ARROW_MAX_M) -> tuple[float, float, float]:
    n = math.hypot(v[0], v[1])
    s = 1.0 if n <= max_m else max_m / n
    return (v[0] * s, v[1] * s, 0.0)


def ring(x_m: float, y_m: float, z_m: float, r_m: float, segments: int = 32) -> np.ndarray:
    """A closed horizontal circle of radius `r_m` around (x, y) at height `z_m` [m]: (segments + 1, 3)."""
    a = np.linspace(0.0, 2 * math.pi, segments + 1)
    return np.stack([x_m + r_m * np.cos(a), y_m + r_m * np.sin(a), np.full_like(a, z_m)], axis=1)


def camera_rotation(yaw_rad: float) -> np.ndarray:
    """Columns: the camera's right, down and forward axes in the world (Rerun's RDF frame)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[s, 0.0, c], [-c, 0.0, s], [0.0, -1.0, 0.0]])


# --- the observer ---------------------------------------------------------------------------

class _Inbox:
    """What the Zenoh callbacks store for the logging thread. Callbacks never block."""

    def __init__(self, image_hz: float, clock: Clock) -> None:
        self.clock = clock
        self.cv = threading.Condition()
        self.fifo: deque = deque(maxlen=_FIFO_LEN)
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


class Observer:
    """Streams one run to Rerun: `step()` logs what arrived, `finish()` the rest; `observe()`
    is the loop around it."""

    def __init__(self, opts: ObserveOptions, run: str, clock: Clock | None = None, sinks: Sinks | None = None):
        self.o = opts
        self.run_id = run
        self.clock = clock or WallClock()
        self.sinks = sinks or Sinks(opts, run)
        self.rec = self.sinks.rec
        self.served_url = self.sinks.served_url
        self.rec.send_recording_name(f"swarm run {run}")
        self.inbox = _Inbox(opts.image_hz, self.clock)
        self.metrics = metrics.TickMetrics()
        self.ticks: dict[int, dict[int, UavState]] = {}  # the last few ticks' states, by uav id
        self.state_tick: dict[int, int] = {}  # the newest tick whose state was logged, by uav id
        self.duplicates = 0  # states of a tick already logged, left out
        self.scenario_tried = False
        self.metrics_done_tick: int | None = None
        self.ids: set[int] = set()
        self.trails: dict[int, deque] = {}
        self.next_trail_t: dict[int, float] = {}
        self.pinholes: set[int] = set()
        self.styled: set[int] = set()
        self.modes: dict[int, str] = {}
        self.sub_goals: dict[int, tuple | None] = {}
        self.last_cmd: dict[int, tuple[int, tuple[float, float]]] = {}  # uav -> (tick, command sent)
        self.had_links: dict[int, bool] = {}
        self.had_risky: dict[int, bool] = {}
        self.series_ids: tuple[int, ...] = ()
        self.debug_unanchored = 0
        self.pending_debug: deque = deque(maxlen=_FIFO_LEN)
        self.obstacles: tuple[scenario.Obstacle, ...] | None = None
        self.blueprint_ids: tuple[int, ...] = ()
        self.bounds: tuple[float, float, float, float] | None = None
        self.altitude_m = 3.0
        self.info = RunInfo(run)
        self.dt_s = WorldParams().dt_s  # from the ticks; step events are stamped a tick later
        self.r_uav_m = WorldParams().r_uav_m  # collision limits: separation 2 r, clearance r
        self.near_miss: dict[str, bool] = {}
        self.started = False
        self.finished = False
        self.bus = Bus(SessionConfig("client", connect=opts.connect, lease_ms=opts.lease_ms,
                                     extra_json5=opts.extra_json5, user=opts.user,
                                     password=opts.password), run, f"observer-{opts.ident or os.getpid()}")
        try:
            ib = self.inbox
            for topic in keys.OBSERVER_TOPICS:  # lanes that drop for a slow reader, never block
                if topic is keys.OBS_CAMERA:
                    if opts.image_hz > 0:
                        self.bus.subscribe(topic, ib.on_camera)
                else:
                    self.bus.subscribe(topic, ib.put)
            self.bus.watch_alive(ib.on_alive, keys.Role.WORLD)
            self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            self.bus.declare_alive(keys.Role.OBSERVER, opts.ident or os.getpid())
        except BaseException:
            self.close()
            raise

    # --- static things -------------------------------------------------------------------
    def _log_scenario(self) -> None:
        """Obstacles from the world's scenario queryable (asked once, when its first tick is here)."""
        self.scenario_tried = True
        payload = self.bus.fetch(keys.scenario_key(self.run_id), timeout_s=2.0)
        if payload is None:
            log.warning("no scenario on %s: obstacles are not shown", keys.scenario_key(self.run_id))
            return
        try:
            sc = scenario.parse(payload.decode("utf-8", errors="replace"), f"run {self.run_id}'s scenario")
        except ScenarioError as exc:
            log.warning("the world's scenario is not a TOML scenario (%s): obstacles are not shown", exc)
            return
        self.obstacles = sc.obstacles
        self.metrics.obstacles = sc.obstacles
        self.info.scenario, self.info.n_obstacles = sc.name, len(sc.obstacles)
        self.altitude_m = sc.altitude_m
        self.bounds = scene_bounds([*sc.starts_xy, *sc.targets_xy], sc.obstacles)
        cyl = [ob for ob in sc.obstacles if ob.shape == "cylinder"]
        box = [ob for ob in sc.obstacles if ob.shape == "box"]
        idx = {id(ob): j for j, ob in enumerate(sc.obstacles)}
        if cyl:
            self.rec.log("world/obstacles/cylinders", rr.Cylinders3D(
                lengths=[ob.height_m for ob in cyl], radii=[ob.radius_m for ob in cyl],
                centers=[(ob.x_m, ob.y_m, ob.height_m / 2) for ob in cyl], colors=[_OBSTACLE_COLOUR],
                labels=[f"obstacle {idx[id(ob)]}" for ob in cyl], show_labels=False,
                class_ids=[SEG_OBSTACLE_BASE + idx[id(ob)] for ob in cyl]), static=True)
        if box:
            self.rec.log("world/obstacles/boxes", rr.Boxes3D(
                sizes=[ob.size_m for ob in box], centers=[(ob.x_m, ob.y_m, ob.size_m[2] / 2) for ob in box],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=ob.yaw_rad) for ob in box],
                colors=[_OBSTACLE_COLOUR], labels=[f"obstacle {idx[id(ob)]}" for ob in box], show_labels=False,
                fill_mode="solid"), static=True)
        self._log_annotations()
        self._send_blueprint()

    def _log_meta(self) -> None:
        """The run's setup as `swarm up` serves it (absent for a world started by hand)."""
        payload = self.bus.fetch(keys.meta_key(self.run_id), timeout_s=1.0)
        if payload is None:
            log.info("no run meta on %s: the summary shows what the messages say", keys.meta_key(self.run_id))
            return
        try:
            self.info.meta = json.loads(payload)
        except ValueError as exc:
            log.warning("the run's meta is not JSON (%s): the summary shows what the messages say", exc)
            return
        self.r_uav_m = float(self.info.meta.get("world_params", {}).get("r_uav_m", self.r_uav_m))
        planner = self.info.meta.get("planner_params", {})
        self.metrics.set_formation(float(planner.get("d_m", self.metrics.d_m)),
                                   float(planner.get("phi_tol_m", self.metrics.phi_tol_m)))

    def _log_summary(self) -> None:
        self.info.ids = tuple(sorted(self.ids))
        self.rec.log("summary", rr.TextDocument(summary_markdown(self.info), media_type=rr.MediaType.MARKDOWN))

    def _send_blueprint(self) -> None:
        eye = eye_for(self.bounds, self.altitude_m) if self.bounds is not None else None
        self.rec.send_blueprint(default_blueprint(self.blueprint_ids, eye, self.metrics.d_m),
                                make_active=True, make_default=True)

    def _log_annotations(self) -> None:
        """Segmentation labels: 0 ground/sky, 1 + uav id, SEG_OBSTACLE_BASE + obstacle index."""
        infos = [rr.AnnotationInfo(id=0, label="ground / sky", color=_GROUND_COLOUR)]
        infos += [rr.AnnotationInfo(id=1 + i, label=f"uav {i}", color=uav_colour(i)) for i in sorted(self.ids)]
        infos += [rr.AnnotationInfo(id=SEG_OBSTACLE_BASE + j, label=f"obstacle {j}", color=_OBSTACLE_COLOUR)
                  for j in range(len(self.obstacles or ()))]
        self.rec.log("world", rr.AnnotationContext(infos), static=True)

    def _new_uavs(self, ids: set[int]) -> None:
        new = ids - self.ids
        if not new:
            return
        self.ids |= new
        self._log_annotations()
        self.blueprint_ids = tuple(sorted(self.ids))
        self._send_blueprint()
        for i in sorted(new):  # each UAV's series in its colour, named
            for name, _, _ in DEBUG_SERIES:
                self.rec.log(f"metrics/{name}/{i}", rr.SeriesLines(names=[f"uav {i}"], colors=[uav_colour(i)]),
                             static=True)

    # --- the loop --------------------------------------------------------------------------
    def _time(self, tick: int, t_sim: float) -> None:
        self.rec.set_time("tick", sequence=tick)
        self.rec.set_time("sim_time", duration=t_sim)

    def step(self, timeout_s: float = 0.1) -> int:
        """Log what arrived (waiting up to `timeout_s` for something); returns messages handled."""
        msgs, frames = self.inbox.take(timeout_s)
        for m in msgs:
            if isinstance(m, UavState):
                self._on_state(m)
            elif isinstance(m, Debug):
                self.pending_debug.append(m)
            elif isinstance(m, Tick):
                self.dt_s = m.dt_s
                self._new_uavs(set(m.live) | set(self.ticks.get(m.header.tick, {})))
                if not self.scenario_tried:
                    self._log_meta()
                    self._log_scenario()
                if not self.started:
                    self.started = True
                    self._time(m.header.tick, m.header.t_sim)
                    self._log_summary()
                    self.rec.log("events", rr.TextLog(f"start: {len(m.live)} UAVs live, observed from tick "
                                                      f"{m.header.tick}", level="INFO"))
            elif isinstance(m, Event):
                self._on_event(m)
            elif isinstance(m, Status):
                self._on_status(m)
        for f in frames:
            self._on_camera(f)
        self._flush_debug()
        return len(msgs) + len(frames)

    def _flush_debug(self, force: bool = False) -> None:
        """Log the debug messages whose tick's states are all here. Zenoh keeps no order across
        keys: an agent's debug of tick k can arrive before the world's states of tick k (which
        give its position and its neighbours'), or many ticks later (lowest priority). States of
        tick k all arrive before any of tick k+1 (one publisher session, one priority)."""
        newest = max(self.ticks) if self.ticks else None
        waiting: deque = deque(maxlen=self.pending_debug.maxlen)
        for d in self.pending_debug:
            states = self.ticks.get(d.header.tick, {})
            complete = bool(self.ids) and self.ids <= set(states)
            if force or complete or (newest is not None and d.header.tick < newest):
                self._on_debug(d)
            else:
                waiting.append(d)
        self.pending_debug = waiting

    def _style(self, i: int) -> None:
        """Static look of UAV `i`'s entities, logged once: the rows per tick then carry only what
        changes (a Rerun row costs about 20 us per component in Python)."""
        c = uav_colour(i)
        static = [
            (f"world/uav/{i}", rr.Points3D.from_fields(radii=[0.2], colors=[c], class_ids=[1 + i])),
            # the body in its own frame (x forward): a flat box and a heading arrow, turned by yaw_rad
            (f"world/uav/{i}/body", rr.Boxes3D.from_fields(half_sizes=[(0.45, 0.3, 0.08)], colors=[c],
                                                          fill_mode="solid")),
            (f"world/uav/{i}/body", rr.Arrows3D.from_fields(origins=[(0.0, 0.0, 0.0)], vectors=[(1.6, 0.0, 0.0)],
                                                           colors=[c], radii=[0.08])),
            (f"world/uav/{i}/trail", rr.LineStrips3D.from_fields(radii=[0.05], colors=[c])),
            (f"world/uav/{i}/forces", rr.Arrows3D.from_fields(
                colors=[(40, 160, 40), (220, 50, 50), (60, 120, 230), (240, 240, 240)], radii=[0.04],
                labels=["f_att", "f_rep", "f_int", "v_cmd"], show_labels=False)),
            (f"world/uav/{i}/links", rr.LineStrips3D.from_fields(radii=[0.03], colors=[c])),
            (f"world/uav/{i}/wind", rr.Arrows3D.from_fields(colors=[_WIND_COLOUR], radii=[0.05], labels=["wind"],
                                                           show_labels=False)),
            (f"world/uav/{i}/sub_goal", rr.Points3D.from_fields(radii=[0.2], colors=[(255, 200, 0)],
                                                                labels=[f"sub-goal {i}"], show_labels=False)),
            (f"world/uav/{i}/riskiest", rr.LineStrips3D.from_fields(colors=[c], radii=[0.04], show_labels=False)),
        ]
        for path, arch in static:
            self.rec.log(path, arch, static=True)

    def _on_state(self, s: UavState) -> None:
        h = s.header
        if h.tick <= self.state_tick.get(s.uav_id, -1):  # one sender, in order: an older tick is a repeat
            self.duplicates += 1
            return
        self.state_tick[s.uav_id] = h.tick
        if h.tick not in self.ticks:
            self._finish_tick()
            self.ticks[h.tick] = {}
            while len(self.ticks) > _TICKS_KEPT:
                del self.ticks[min(self.ticks)]
        self.ticks[h.tick][s.uav_id] = s
        i = s.uav_id
        if i not in self.styled:
            self.styled.add(i)
            self._style(i)
            self.rec.log(f"world/uav/{i}/target", rr.Points3D([(*s.target_xy, s.pos_world[2])], radii=[0.25],
                                                               colors=[uav_colour(i)], labels=[f"t{i}"],
                                                               show_labels=False), static=True)
        self._time(h.tick, h.t_sim)
        pos = np.array([s.pos_world])
        self.rec.log(f"world/uav/{i}/body", rr.Transform3D(
            translation=s.pos_world, rotation_axis_angle=rr.RotationAxisAngle(axis=(0, 0, 1), radians=s.yaw_rad)))
        if self.modes.get(i) != s.mode:  # the label says the mode; it is sent when it changes
            if i in self.modes:
                self.rec.log("events", rr.TextLog(f"uav {i}: mode {self.modes[i]} -> {s.mode}", level="DEBUG"))
            self.modes[i] = s.mode
            label = f"uav {i}" + ("" if s.mode == UavMode.FLYING.value else f" ({s.mode})")
            self.rec.log(f"world/uav/{i}", rr.Points3D.from_fields(positions=pos, labels=[label]))
        else:
            self.rec.log(f"world/uav/{i}", rr.Points3D.from_fields(positions=pos))
        # flight: the tilt, the wind at the UAV (an arrow WIND_ARROW_S long per m/s) and the
        # command of the previous tick against the velocity flown since
        self.rec.log(f"metrics/tilt_deg/{i}", rr.Scalars(math.degrees(s.tilt_rad)))
        wx, wy = s.wind_world
        self.rec.log(f"world/uav/{i}/wind", rr.Arrows3D.from_fields(
            origins=pos, vectors=np.array([(WIND_ARROW_S * wx, WIND_ARROW_S * wy, 0.0)])))
        cmd = self.last_cmd.get(i)
        if cmd is not None and cmd[0] == h.tick - 1:
            self.rec.log(f"metrics/tracking_error_mps/{i}", rr.Scalars(math.dist(cmd[1], s.vel_world[:2])))
        if h.t_sim + 1e-9 >= self.next_trail_t.get(i, -math.inf):
            self.next_trail_t[i] = next_sample_t(h.t_sim, self.o.trail_hz)
            trail = self.trails.setdefault(i, deque(maxlen=self.o.trail_points))
            trail.append(s.pos_world)
            if len(trail) >= 2:
                self.rec.log(f"world/uav/{i}/trail", rr.LineStrips3D.from_fields(strips=[np.array(trail)]))

    def _finish_tick(self) -> None:
        """Metrics of the newest tick whose states are here (called when a newer one begins)."""
        if not self.ticks or self.metrics_done_tick == max(self.ticks):
            return
        self.metrics_done_tick = max(self.ticks)
        states = self.ticks[self.metrics_done_tick]
        if not states:
            return
        any_state = next(iter(states.values()))
        self._time(any_state.header.tick, any_state.header.t_sim)
        m = self.metrics.update(states)
        if not self.series_ids:
            self._style_series()
        for name, value in m.items():
            self.rec.log(f"metrics/{name}", rr.Scalars(value))
        limits = {"separation_m": 2 * self.r_uav_m, "clearance_m": self.r_uav_m,
                  "formation_tolerance_m": self.metrics.phi_tol_m}
        for name, value in limits.items():  # drawn as lines beside the series they bound
            self.rec.log(f"metrics/limits/{name}", rr.Scalars(value))
        self._near_misses(m, limits)
        ids = sorted(self.metrics.path_m)
        if tuple(ids) != self.series_ids:  # one series per UAV, named once
            self.series_ids = tuple(ids)
            names = [f"uav {i}" for i in ids]
            colours = [uav_colour(i) for i in ids]
            for path in ("metrics/path_length_m", "metrics/heading_changes", "metrics/speed_mps"):
                self.rec.log(path, rr.SeriesLines(names=names, colors=colours), static=True)
        self.rec.log("metrics/path_length_m", rr.Scalars([self.metrics.path_m[i] for i in ids]))
        self.rec.log("metrics/heading_changes", rr.Scalars([float(self.metrics.heading_changes[i]) for i in ids]))
        self.rec.log("metrics/speed_mps", rr.Scalars([self.metrics.speed_mps[i] for i in ids]))

    def _style_series(self) -> None:
        """Names and colours of the swarm-wide series and their limit lines, logged once."""
        styles = {"min_separation_m": ("min separation", _SEPARATION_COLOUR),
                  "min_clearance_m": ("min clearance", _CLEARANCE_COLOUR),
                  "formation_error_m": ("formation error", _FORMATION_COLOUR),
                  "limits/separation_m": ("collision: separation 2 r_uav", _LIMIT_COLOUR),
                  "limits/clearance_m": ("collision: clearance r_uav", _LIMIT_COLOUR),
                  "limits/formation_tolerance_m": ("eq 3 tolerance phi", _LIMIT_COLOUR)}
        for path, (name, colour) in styles.items():
            width = 1.0 if path.startswith("limits/") else 2.0
            self.rec.log(f"metrics/{path}", rr.SeriesLines(names=[name], colors=[colour], widths=[width]),
                         static=True)

    def _near_misses(self, m: dict[str, float], limits: dict[str, float]) -> None:
        """An event when separation or clearance comes within NEAR_MISS_MARGIN_M of a collision
        (once, until it is clear again)."""
        for name, key in (("separation", "min_separation_m"), ("clearance", "min_clearance_m")):
            if key not in m:
                continue
            near = m[key] < limits[f"{name}_m"] + NEAR_MISS_MARGIN_M
            if near and not self.near_miss.get(name):
                self.rec.log("events", rr.TextLog(f"near miss: {name} {m[key]:.2f} m "
                                                  f"(collision below {limits[f'{name}_m']:.2f} m)", level="WARN"))
            self.near_miss[name] = near

    def _on_debug(self, d: Debug) -> None:
        i = d.uav_id
        states = self.ticks.get(d.header.tick, {})
        own = states.get(i)
        if own is None:
            self.debug_unanchored += 1
            return  # its state is not here (late join or dropped): nothing to anchor the arrows to
        self._time(d.header.tick, d.header.t_sim)
        self.last_cmd[i] = (d.header.tick, d.vel_cmd_xy)
        p = own.pos_world
        vectors = [clamp_arrow(d.f_att), clamp_arrow(d.f_rep), clamp_arrow(d.f_int), clamp_arrow(d.vel_cmd_xy)]
        self.rec.log(f"world/uav/{i}/forces", rr.Arrows3D.from_fields(origins=np.array([p] * 4),
                                                                      vectors=np.array(vectors)))
        sub = None if d.sub_goal_xy is None else (d.sub_goal_xy[0], d.sub_goal_xy[1], p[2])
        if sub != self.sub_goals.get(i, "unset"):  # a sub-goal holds still: sent when it changes
            self.sub_goals[i] = sub
            self.rec.log(f"world/uav/{i}/sub_goal", rr.Points3D.cleared() if sub is None
                         else rr.Points3D.from_fields(positions=np.array([sub])))
        strips = [np.array([p, (states[j].pos_world[0], states[j].pos_world[1], p[2])])
                  for j in d.neighbours if j in states]
        if strips or self.had_links.get(i):
            self.had_links[i] = bool(strips)
            self.rec.log(f"world/uav/{i}/links", rr.LineStrips3D.from_fields(strips=strips) if strips
                         else rr.LineStrips3D.cleared())
        if len(d.obstacles):
            k = int(np.argmax(d.obstacles[:, 3]))
            x, y, r, risk = d.obstacles[k]
            self.rec.log(f"world/uav/{i}/riskiest", rr.LineStrips3D.from_fields(
                strips=[ring(x, y, p[2], max(0.1, float(r)))], labels=[f"risk {risk:.2f}"]))
            self.had_risky[i] = True
        elif self.had_risky.get(i):
            self.had_risky[i] = False
            self.rec.log(f"world/uav/{i}/riskiest", rr.LineStrips3D.cleared())
        for name, attr, _ in DEBUG_SERIES:
            self.rec.log(f"metrics/{name}/{i}", rr.Scalars(float(getattr(d, attr))))
        if self.info.planner == "?":
            self.info.planner = d.planner

    def _on_camera(self, c: Camera) -> None:
        i = c.uav_id
        self._time(c.header.tick, c.header.t_sim)
        h, w = c.depth_mm.shape
        if i not in self.pinholes:
            self.pinholes.add(i)
            self.rec.log(f"world/uav/{i}/camera", rr.Pinhole(
                focal_length=[c.fx_px, c.fy_px], principal_point=[c.cx_px, c.cy_px], width=w, height=h,
                camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=1.0), static=True)
            self.rec.log(f"world/uav/{i}/camera/depth", rr.DepthImage.from_fields(
                meter=1000.0, depth_range=(0.0, c.far_m * 1000.0), colormap=_DEPTH_COLORMAP), static=True)
            self.rec.log(f"world/uav/{i}/camera/seg", rr.SegmentationImage.from_fields(opacity=1.0), static=True)
        self.rec.log(f"world/uav/{i}/camera", rr.Transform3D(translation=c.cam_pos_world,
                                                             mat3x3=camera_rotation(c.cam_yaw_rad)))
        self.rec.log(f"world/uav/{i}/camera/depth", rr.DepthImage(c.depth_mm))
        self.rec.log(f"world/uav/{i}/camera/seg", rr.SegmentationImage(c.seg))

    def _on_event(self, e: Event) -> None:
        if e.kind == EventKind.FINISHED.value:
            self.finished = True
        if e.kind in _STEP_EVENTS:  # the world's step from tick k to k + 1 caused it: seen at k + 1
            self._time(e.header.tick + 1, e.header.t_sim + self.dt_s)
        else:
            self._time(e.header.tick, e.header.t_sim)
        who = f"uav {e.uav_id}: " if e.uav_id >= 0 else ""
        self.rec.log("events", rr.TextLog(f"{who}{e.kind}" + (f" ({e.detail})" if e.detail else ""),
                                          level=_EVENT_LEVEL.get(e.kind, "INFO")))

    def _on_status(self, st: Status) -> None:
        if st.done:
            self._finish_tick()
            if self.info.result is None:
                h = st.header
                self.info.result = {"tick": h.tick, "t_sim": h.t_sim, "arrived": st.arrived, "lost": st.lost,
                                    "collisions": st.collisions_obstacle + st.collisions_uav,
                                    "min_separation_m": st.min_separation_m, "min_clearance_m": st.min_clearance_m}
                self._time(h.tick, h.t_sim)
                self._log_summary()

    # --- lifetime ----------------------------------------------------------------------------
    def over(self) -> bool:
        """The run ended: the world said so (its final event), or its process has been gone for
        `WORLD_GONE_S` (a restarted world comes back sooner)."""
        gone = self.inbox.world_gone_at
        return self.finished or (gone is not None and self.clock.now_s() - gone > WORLD_GONE_S)

    def finish(self) -> None:
        """Log what is still stored, then flush every sink."""
        while self.step(timeout_s=0.0):
            pass
        self._flush_debug(force=True)
        self._finish_tick()
        self.rec.flush()

    def close(self) -> None:
        if getattr(self, "bus", None) is not None:
            self.bus.close()
        self.sinks.close()


class Sinks:
    """The recording stream and where it goes: the file, the served endpoint, a spawned viewer.
    Opened before the run is found, so a viewer that connects early waits for the run."""

    def __init__(self, opts: ObserveOptions, run: str | None):
        self.o = opts
        self.rec = rr.RecordingStream(APP_ID, recording_id=run)  # None: a fresh id
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.viewer: subprocess.Popen | None = None
        self.served_url: str | None = None
        self.rec.set_sinks(*self._sinks())
        if opts.spawn:
            self.viewer = start_viewer(self._local_url(), opts.memory_limit)

    def _sinks(self) -> list:
        o = self.o
        sinks: list = []
        if o.save is not None:
            o.save.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(o.save), write_footer=False))  # compact_rrd adds it at the end
        if o.serve or o.spawn:
            # A local viewer too is a client of this server: whatever happens to the viewer, what
            # waits for it is bounded by memory_limit (a push sink to a closed viewer would buffer
            # without limit).
            bind = o.serve_bind if o.serve else "127.0.0.1"
            _check_port_free(bind, o.serve_port)  # Rerun's server thread would fail later, quietly
            sinks.append(rr.GrpcServerSink(bind_ip=bind, port=o.serve_port, server_memory_limit=o.memory_limit))
            host = socket.gethostname() if bind in ("0.0.0.0", "::") else bind
            self.served_url = f"rerun+http://{host if ':' not in host else f'[{host}]'}:{o.serve_port}/proxy"
        return sinks

    def _local_url(self) -> str:
        bind = self.o.serve_bind if self.o.serve else "127.0.0.1"
        host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
        return f"rerun+http://{host if ':' not in host else f'[{host}]'}:{self.o.serve_port}/proxy"

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def _plot(name: str, contents: list[str], y_range: tuple[float, float] | None = None) -> rrb.TimeSeriesView:
    """A plot without legend: its title names the colours, or each UAV has its colour."""
    return rrb.TimeSeriesView(name=name, origin="/metrics", contents=contents,
                              axis_y=rrb.ScalarAxis(range=y_range, zoom_lock=False) if y_range else None,
                              plot_legend=rrb.PlotLegend(visible=False))


def default_blueprint(ids: tuple[int, ...], eye: tuple[tuple, tuple] | None = None,
                      d_m: float = metrics.D_M) -> rrb.Blueprint:
    """The 3-D scene (no camera images in it, the eye on the scenario), summary and events under
    it; on the right each UAV's depth and segmentation side by side (a tab per UAV) and the plots
    that say whether the swarm is safe, in formation and moving. No plot has a legend (they
    covered the data): titles name the colours, each UAV has its colour everywhere, and the
    summary lists them; a series' name shows on hover. The formation plot spans 0 to the run's
    spacing `d_m`."""
    hide = [f"- /world/uav/{i}/camera/**" for i in ids]  # images, as point clouds, would swamp it
    eye_controls = rrb.EyeControls3D(position=eye[0], look_target=eye[1], eye_up=(0.0, 0.0, 1.0)) if eye else None
    world = rrb.Spatial3DView(origin="/world", name="swarm", contents=["+ /world/**", *hide],
                              eye_controls=eye_controls)
    cams = [rrb.Horizontal(
        rrb.Spatial2DView(origin=f"/world/uav/{i}/camera", contents=["$origin/depth"], name=f"uav {i} depth"),
        rrb.Spatial2DView(origin=f"/world/uav/{i}/camera", contents=["$origin/seg"], name=f"uav {i} classes"),
        name=f"uav {i} camera") for i in ids]
    plots = [
        _plot("safety [m]: min separation (white), min clearance (cyan), collision below red",
              ["/metrics/min_separation_m", "/metrics/min_clearance_m", "/metrics/limits/separation_m",
               "/metrics/limits/clearance_m"]),
        _plot("formation error [m] (yellow), eq 3 tolerance (red)",
              ["/metrics/formation_error_m", "/metrics/limits/formation_tolerance_m"], (0.0, d_m)),
        _plot("speed [m/s]", ["/metrics/speed_mps"]),
    ]
    more = [_plot(title, [f"/metrics/{name}/**"]) for name, _, title in DEBUG_SERIES]
    more += [_plot("path length [m]", ["/metrics/path_length_m"]),
             _plot("heading changes", ["/metrics/heading_changes"]),
             _plot("tilt [deg]", ["/metrics/tilt_deg/**"]),
             _plot("tracking error: last command - flown velocity [m/s]", ["/metrics/tracking_error_mps/**"])]
    series = rrb.Vertical(*plots, rrb.Tabs(*more, name="more plots"))
    under = rrb.Horizontal(rrb.TextDocumentView(origin="/summary", name="summary"),
                           rrb.TextLogView(origin="/events", name="events"), column_shares=[1, 1])
    left = rrb.Vertical(world, under, row_shares=[3, 1])
    right = rrb.Vertical(rrb.Tabs(*cams, name="cameras"), series, row_shares=[1, 3]) if cams else series
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                         rrb.TimePanel(timeline="sim_time", state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"),
                         rrb.SelectionPanel(state="collapsed"), collapse_panels=False)


# --- the local viewer -----------------------------------------------------------------------

def rerun_executable() -> str:
    found = shutil.which("rerun")
    if found:
        return found
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


def _check_port_free(host: str, port: int) -> None:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise ConfigError(f"cannot serve the recording on {host}:{port} ({exc.strerror}); "
                              "pass --port with a free port, or --bind with an address of this machine") from None


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def start_viewer(url: str, memory_limit: str, settle_s: float = 3.0) -> subprocess.Popen:
    """Start a native viewer that connects to `url` (its own server on a free loopback port). It
    runs in its own session, so it stays open after the observer ends; one that exits within
    `settle_s` (no display, say) is an error."""
    cmd = [rerun_executable(), url, "--bind", "127.0.0.1", "--port", str(_free_port()),
           "--memory-limit", memory_limit]
    errors = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errors,
                            start_new_session=True, env={**os.environ, **RERUN_PRIVACY_ENV})
    try:
        code = proc.wait(settle_s)
    except subprocess.TimeoutExpired:
        return proc
    errors.seek(0)
    lines = [ln.split(" at /")[0].strip() for ln in errors.read().decode(errors="replace").splitlines()
             if "Error" in ln or "error" in ln]
    raise ConfigError(f"the Rerun viewer exited with {code} ({lines[-1][:160] if lines else 'no output'}); "
                      "a viewer needs a display: serve instead (swarm observe --serve, swarm up --observe-serve) "
                      "and run `rerun URL` where there is one")


# --- entry -----------------------------------------------------------------------------------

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


def observe(opts: ObserveOptions, on_started=None, clock: Clock | None = None) -> int:
    """Observe one run until SIGINT/SIGTERM (or its end with `until_done`); returns the exit code.

    A stop request, at any moment from here on, only sets a flag: the observer logs what it
    holds, closes the file and compacts it, then returns 0. On return SIGINT and SIGTERM stay
    ignored, as this is the process's last act: a late signal (the supervisor stops the
    observer as the run ends) would otherwise kill it during its exit, since Python's
    finalisation resets the handlers it set to the default (but leaves SIG_IGN)."""
    clock = clock or WallClock()
    stop = threading.Event()
    main = threading.current_thread() is threading.main_thread()
    if main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    try:
        return _observe(opts, on_started, clock, stop)
    finally:
        if main:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)


def _observe(opts: ObserveOptions, on_started, clock: Clock, stop: threading.Event) -> int:
    sinks = Sinks(opts, opts.run)
    if sinks.served_url:
        print(f"serving run {opts.run or '(the one found)'}: rerun {sinks.served_url}", file=sys.stderr, flush=True)
    try:
        run = find_run(opts, clock, stop)
    except BaseException:
        sinks.close()
        raise
    if run is None:
        log.warning("asked to stop before a run was found: nothing recorded")
        sinks.close()
        if opts.save is not None:
            compact_rrd(opts.save)
        return 0
    obs = Observer(opts, run, clock, sinks)
    try:
        if opts.nice:
            os.nice(opts.nice)
        if on_started is not None:
            on_started(obs)
        stop_by: float | None = None
        while True:
            obs.step(timeout_s=0.1)
            if opts.until_done and obs.over():
                break
            if stop.is_set():  # with until_done, what is still on its way may finish the run first
                stop_by = stop_by if stop_by is not None else clock.now_s() + (DRAIN_S if opts.until_done else 0.0)
                if clock.now_s() >= stop_by:
                    break
        obs.finish()
        if obs.inbox.dropped or obs.debug_unanchored:
            log.warning("dropped %d messages the logging thread could not keep up with; %d debug messages "
                        "had no state of their tick", obs.inbox.dropped, obs.debug_unanchored)
        if obs.duplicates:
            log.info("left out %d states of ticks already logged (a tick published again)", obs.duplicates)
    finally:
        obs.close()
    if opts.save is not None:
        compact_rrd(opts.save)
        print(f"saved run {run}: rerun {opts.save}", file=sys.stderr, flush=True)
    return 0


def compact_rrd(path: Path) -> bool:
    """Rewrite the recording at `path` with merged chunks and its footer (`rerun rrd optimize`).

    The live file is written without the footer: a file sink keeps the footer's chunk manifest
    in memory for the whole run, a few KiB per chunk, which outgrew the data itself here (35 MB
    of memory for a 17 MB file in a 3-minute run). The rewrite merges the many small chunks
    (6300 -> 241, 12 MB -> 3 MB) and adds the footer. It replaces the file only once complete;
    if it fails, the footer-less file stays, which every Rerun tool reads."""
    tmp = path.with_name(path.name + ".compacting")
    try:
        res = subprocess.run([rerun_executable(), "rrd", "optimize", str(path), "-o", str(tmp)],
                             stdin=subprocess.DEVNULL, capture_output=True, start_new_session=True,
                             env={**os.environ, **RERUN_PRIVACY_ENV})
    except OSError as exc:
        log.warning("could not compact %s (%s); it stays as written, without a footer", path, exc)
        return False
    if res.returncode != 0 or not tmp.exists():
        tail = res.stderr.decode(errors="replace").strip().splitlines()
        log.warning("could not compact %s (%s); it stays as written, without a footer", path,
                    tail[-1][:200] if tail else f"exit {res.returncode}")
        tmp.unlink(missing_ok=True)
        return False
    os.replace(tmp, path)
    return True

