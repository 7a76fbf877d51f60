"""The scene: the `Observer` turns what the inbox holds into Rerun rows, and
`default_blueprint` lays out the views (docs/observer.md shows it and says what each is for).

Each row is stamped with the message's own `header.tick` ("tick") and `header.t_sim`
("sim_time"); Rerun's wall-clock `log_time` / `log_tick` timelines are off. Each UAV's state of a
tick is logged once (a resumed world publishes its first tick again). Entity paths (mirroring
the key expressions):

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
    summary                            Markdown: setup (the run meta its world serves), result, colours
    events                             start, collision, arrival, near miss, lost, mode, ... text rows
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections import deque

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from swarm.analysis import metrics
from swarm.core import keys, scenario
from swarm.core.bus import Bus, SessionConfig
from swarm.core.clock import Clock, WallClock
from swarm.core.config import WorldParams
from swarm.core.errors import ScenarioError
from swarm.core.messages import (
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
from swarm.core.scenario import Obstacle
from swarm.observer.inbox import FIFO_LEN, Inbox, next_sample_t
from swarm.observer.options import ObserveOptions
from swarm.observer.sinks import Sinks
from swarm.observer.style import (
    CLEARANCE_COLOUR,
    DEPTH_COLORMAP,
    FORMATION_COLOUR,
    GROUND_COLOUR,
    LIMIT_COLOUR,
    OBSTACLE_COLOUR,
    SEPARATION_COLOUR,
    WIND_COLOUR,
    RunInfo,
    camera_rotation,
    clamp_arrow,
    eye_for,
    ring,
    scene_bounds,
    summary_markdown,
    uav_colour,
)

log = logging.getLogger("observer")

_TICKS_KEPT = 100  # debug (lowest priority) may arrive many ticks after its states when busy
# without its final event, a world whose token is gone this long has ended; a world that `swarm up`
# restarted came back after more than 10 s on a loaded 2-core machine (start, imports, checkpoint)
WORLD_GONE_S = 30.0
NEAR_MISS_MARGIN_M = 0.5  # a near miss: within this of a collision (separation or clearance)
WIND_ARROW_S = 0.2  # a wind arrow is this long per m/s of wind [m / (m/s)]
# Per-UAV series taken from Debug: (series name under metrics/, Debug field, view title), the
# first one shown. A field the Debug message lacks (the safety filter's, before it is merged)
# has neither series nor view.
DEBUG_SERIES = tuple(row for row in (
    ("filter_interventions", "filter_interventions", "safety filter interventions (ticks so far)"),
    ("risk", "risk_max", "risk of the riskiest obstacle"),
) if row[1] in Debug.__dataclass_fields__)
_STEP_EVENTS = {EventKind.COLLISION.value, EventKind.ARRIVAL.value}  # outcomes of a physics step
_EVENT_LEVEL = {EventKind.COLLISION.value: "ERROR", EventKind.LOST.value: "WARN",
                EventKind.REJECTED.value: "WARN", EventKind.RESTARTED.value: "INFO",
                EventKind.ARRIVAL.value: "INFO", EventKind.STARTED.value: "INFO",
                EventKind.FINISHED.value: "INFO"}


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
        self.inbox = Inbox(opts.image_hz, self.clock)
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
        self.pending_debug: deque = deque(maxlen=FIFO_LEN)
        self.obstacles: tuple[Obstacle, ...] | None = None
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
                centers=[(ob.x_m, ob.y_m, ob.height_m / 2) for ob in cyl], colors=[OBSTACLE_COLOUR],
                labels=[f"obstacle {idx[id(ob)]}" for ob in cyl], show_labels=False,
                class_ids=[SEG_OBSTACLE_BASE + idx[id(ob)] for ob in cyl]), static=True)
        if box:
            self.rec.log("world/obstacles/boxes", rr.Boxes3D(
                sizes=[ob.size_m for ob in box], centers=[(ob.x_m, ob.y_m, ob.size_m[2] / 2) for ob in box],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=ob.yaw_rad) for ob in box],
                colors=[OBSTACLE_COLOUR], labels=[f"obstacle {idx[id(ob)]}" for ob in box], show_labels=False,
                fill_mode="solid"), static=True)
        self._log_annotations()
        self._send_blueprint()

    def _log_meta(self) -> None:
        """The run's setup, its configuration as the world serves it (swarm/core/run_config.py)."""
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
        infos = [rr.AnnotationInfo(id=0, label="ground / sky", color=GROUND_COLOUR)]
        infos += [rr.AnnotationInfo(id=1 + i, label=f"uav {i}", color=uav_colour(i)) for i in sorted(self.ids)]
        infos += [rr.AnnotationInfo(id=SEG_OBSTACLE_BASE + j, label=f"obstacle {j}", color=OBSTACLE_COLOUR)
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
            (f"world/uav/{i}/wind", rr.Arrows3D.from_fields(colors=[WIND_COLOUR], radii=[0.05], labels=["wind"],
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
        styles = {"min_separation_m": ("min separation", SEPARATION_COLOUR),
                  "min_clearance_m": ("min clearance", CLEARANCE_COLOUR),
                  "formation_error_m": ("formation error", FORMATION_COLOUR),
                  "limits/separation_m": ("collision: separation 2 r_uav", LIMIT_COLOUR),
                  "limits/clearance_m": ("collision: clearance r_uav", LIMIT_COLOUR),
                  "limits/formation_tolerance_m": ("eq 3 tolerance phi", LIMIT_COLOUR)}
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
                meter=1000.0, depth_range=(0.0, c.far_m * 1000.0), colormap=DEPTH_COLORMAP), static=True)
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
