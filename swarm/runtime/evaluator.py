"""The in-process evaluator: the world model, perception and planner of the distributed system,
stepped in one process without Zenoh, for fast sweeps.

It reproduces the lockstep world server (world/server.py) tick for tick, so a lockstep
distributed run and an in-process run of the same scenario, planner, parameters and n give the
same record. Per tick k:

1. snapshot every UAV's (Kin, mode), mode arrived or flying (lost UAVs cannot occur here);
2. build each UAV's state (world.frames.state_msg, header tick k, t_sim = k dt) and camera
   (WorldSim.render, world.frames.camera_msg);
3. each agent (agents.core.AgentCore) steps on its state, its camera and the neighbour states
   of tick k-1 of every other UAV (agents.core.neighbour_msg; nothing at tick 0), exactly what a
   live agent publishes before its command; arrived agents keep stepping and publishing, as in
   the distributed system, but the world holds them;
4. the commands of the UAVs that are not held are applied with WorldEngine.step (world/engine.py,
   the server's own tick); a UAV within eps_goal of its target becomes arrived and is held from
   then on;
5. row k (WorldEngine.row) holds the snapshot, the commands and the events of the step.

The loop ends when `until_done` and no UAV is flying, or at max_ticks = ceil(time_limit_factor *
nominal time / dt); a final row holds the final state with no commands.

Messages are passed as the same frozen objects the codec would decode (the codec keeps float64
and array bytes exact), so an agent computes the same command from them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from agents.core import AgentCore, neighbour_msg
from agents.plugins import params_type
from swarm.analysis import metrics
from swarm.core import run_config, vehicle
from swarm.core.config import (
    DEFAULT_SAFETY,
    PlannerParams,
    Safety,
    WorldParams,
    planner_params,
    safety_mode,
)
from swarm.core.errors import ConfigError
from swarm.core.flight import Flight
from swarm.core.messages import Header, NeighbourState
from swarm.core.record import TickRow
from swarm.core.run_config import DEFAULT_PLANNER, RunConfig
from swarm.core.scenario import Scenario
from world.engine import WorldEngine, max_ticks_for
from world.frames import camera_msg, state_msg

ProgressFn = Callable[[int, int], None]  # (ticks done, max ticks)


@dataclass(frozen=True)
class EvalOptions:
    planner: str = DEFAULT_PLANNER
    safety: str = Safety.OFF.value  # the filter after the planner; off: the paper's method as it is
    planner_params: PlannerParams | None = None  # None: swarm.core.config.planner_params(safety, kind), as swarm up
    world_params: WorldParams = field(default_factory=WorldParams)
    flight: Flight = field(default_factory=Flight)  # dynamics, vehicle, wind, noise (kinematic: as before)
    until_done: bool = True
    max_ticks: int | None = None  # None: ceil(time_limit_factor * nominal time / dt)
    run: str = "eval"  # run id stamped into the message headers

    def __post_init__(self) -> None:
        object.__setattr__(self, "safety", safety_mode(self.safety))
        if self.planner_params is None:
            object.__setattr__(self, "planner_params", planner_params(self.safety, (), params_type(self.planner)))


def options(scenario: Scenario, *, planner: str = DEFAULT_PLANNER, safety: Safety | str = DEFAULT_SAFETY,
            fl: Flight | None = None, planner_sets: tuple[str, ...] | list[str] = (),
            world_sets: tuple[str, ...] | list[str] = (), **kw) -> EvalOptions:
    """EvalOptions as `swarm up` sets them (swarm.core.run_config.resolve): the world's parameters
    from the flight's vehicle, then the world's --set; the planner's with the world's vehicle
    fields, as an agent flies."""
    fl = fl if fl is not None else Flight()
    wp, pp = run_config.resolve(scenario, fl, safety, tuple(planner_sets), tuple(world_sets), params_type(planner))
    return EvalOptions(planner=planner, safety=safety_mode(safety), planner_params=pp, world_params=wp, flight=fl,
                       **kw)


def of_config(cfg: RunConfig, **kw) -> tuple[Scenario, EvalOptions]:
    """The scenario and EvalOptions of a run's configuration: the run `swarm up` would fly."""
    sc = cfg.scenario()
    return sc, EvalOptions(planner=cfg.planner, safety=cfg.safety, planner_params=cfg.planner_params,
                           world_params=cfg.world_params, flight=cfg.flight(sc.altitude_m), **kw)


@dataclass(frozen=True)
class Evaluation:
    rows: list[TickRow]
    summary: dict  # metrics.summarise of the rows (the metric fields of summary.json)


def simulate(scenario: Scenario, opts: EvalOptions = EvalOptions(),
             progress: ProgressFn | None = None) -> list[TickRow]:
    """Step the whole swarm in this process; returns the run record (as ticks.jsonl would hold it)."""
    wp, pp = opts.world_params, opts.planner_params
    differ = vehicle.differences(wp, pp)
    if differ:
        raise ConfigError(f"world {', '.join(differ)} differ from the planner's "
                          f"{', '.join(vehicle.differences(pp, wp))}; set both (swarm up --set does)")
    ids = list(range(scenario.n))
    cores = {i: AgentCore(i, opts.planner, pp, opts.safety) for i in ids}
    max_ticks = opts.max_ticks if opts.max_ticks is not None else max_ticks_for(scenario, wp)
    heard: dict[int, NeighbourState] = {}  # neighbour states of the previous tick, by sender
    rows: list[TickRow] = []
    seq = 0
    with WorldEngine(scenario, wp, opts.flight) as world:
        tick = 0
        while True:
            t_sim = tick * wp.dt_s
            snapshot = world.snapshot()
            est = world.estimate(tick, snapshot)
            air = world.attitude_and_wind(tick)
            cmds: dict[int, tuple[float, float]] = {}
            flags: dict[int, int] = {}
            published: dict[int, NeighbourState] = {}
            for i in ids:
                kin, mode = snapshot[i]
                seq += 1
                hdr = Header(opts.run, "world", seq, tick, t_sim)
                state = state_msg(hdr, i, est[i], mode, scenario, *air[i])
                cam = camera_msg(hdr, i, world.sense(tick, i, world.sim.render(i)), kin, est[i])
                agent_hdr = Header(opts.run, f"uav-{i}", tick + 1, tick, t_sim)
                published[i] = neighbour_msg(agent_hdr, state)
                received = {j: m for j, m in heard.items() if j != i}
                res = cores[i].step(state, cam, received)
                cmds[i], flags[i] = res.vel_cmd_xy, res.filter_flags
            heard = published

            events = world.step(tick, cmds)
            rows.append(world.row(tick, snapshot, cmds, flags, events))

            tick += 1
            if progress is not None:
                progress(tick, max_ticks)
            if world.done(tick, max_ticks, opts.until_done):
                break
        rows.append(world.final_row(tick))
    return rows


def evaluate(scenario: Scenario, opts: EvalOptions = EvalOptions(),
             progress: ProgressFn | None = None) -> Evaluation:
    """`simulate`, then the metrics of summary.json on its record."""
    rows = simulate(scenario, opts, progress)
    return Evaluation(rows, summarise(rows, scenario, opts))


def summarise(rows: list[TickRow], scenario: Scenario, opts: EvalOptions) -> dict:
    pp = opts.planner_params
    wp = opts.world_params
    return metrics.summarise(rows, scenario, wp.dt_s, a_max_mps2=wp.a_max_mps2, v_max_mps=wp.v_max_mps, d_m=pp.d_m,
                             phi_tol_m=pp.phi_tol_m, avoid_range_m=pp.d_o_m)

