"""`swarm bench agent`: the per-step cost of one agent at 128 x 128, split into decoding the
camera and state messages, perception (with memory merge) and planning.

Frames are real PyBullet renders of the paper scenario along the lead UAV's straight line, so
obstacles enter and leave the view as they do in flight. `neighbours` heard UAVs fly beside it
(`_crowd`: 0.9 to 4.9 m away, closing at 0.5 m/s), so every one of them is a barrier the filter
weighs each step. Beside the wall-clock split, the whole
step's CPU time of this thread (time.thread_time): on a shared machine the wall-clock p99 is
mostly time spent waiting for a core, which the CPU time leaves out.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from agents.core import AgentCore
from agents.plugins import check_planner, params_type
from swarm.core import codec, scenario
from swarm.core.config import DEFAULT_SAFETY, WorldParams, planner_params
from swarm.core.messages import Camera, Header, NeighbourState, UavMode, UavState
from swarm.core.provenance import provenance
from swarm.core.record import write_json
from tools.common import stats
from world.frames import camera_msg, state_msg
from world.kinematics import Kin
from world.sim import WorldSim


def _frames(count: int) -> list[tuple[bytes, bytes]]:
    """Encoded (state, camera) pairs of UAV 0 flying from its start towards x = 40 m."""
    sc = scenario.load("paper", 1)
    wp = WorldParams()
    out = []
    with WorldSim(sc, wp) as sim:
        for k in range(count):
            x = -2.0 + 40.0 * k / max(1, count - 1)
            y = 0.6 * np.sin(k / 15.0)
            kin = Kin((x, y), (2.0, 0.0), 0.2 * np.sin(k / 20.0))
            sim.set_kin(0, kin)
            hdr = Header("bench", "world", k + 1, k, k * wp.dt_s)
            out.append((codec.encode(state_msg(hdr, 0, kin, UavMode.FLYING, sc)),
                        codec.encode(camera_msg(hdr, 0, sim.render(0)))))
    return out


GOLDEN_RAD = math.pi * (3.0 - math.sqrt(5.0))  # spreads the crowd's bearings evenly


def _crowd(state: UavState, count: int, hdr: Header) -> dict[int, NeighbourState]:
    """`count` neighbour states around the UAV of `state`: neighbour j at 0.9 + 4 j / count m,
    bearing j times the golden angle, flying the UAV's velocity plus 0.5 m/s towards it."""
    x, y, z = state.pos_world
    out = {}
    for j in range(count):
        r, a = 0.9 + 4.0 * j / count, GOLDEN_RAD * j
        ux, uy = math.cos(a), math.sin(a)
        vx, vy = state.vel_world[0] - 0.5 * ux, state.vel_world[1] - 0.5 * uy
        out[j + 1] = NeighbourState(hdr, j + 1, (x + r * ux, y + r * uy, z), (vx, vy, 0.0))
    return out


def run(json_path: Path | None, planner: str = "oapf", frames: int = 300, safety: str = DEFAULT_SAFETY,
        neighbours: int = 0) -> dict:
    check_planner(planner)
    console = Console()
    params = planner_params(safety, (), params_type(planner))
    data = _frames(frames)
    core = AgentCore(0, planner, params, safety)
    dec, per, pla, step, cpu = [], [], [], [], []
    for state_b, cam_b in data:
        c0 = time.thread_time()
        t0 = time.perf_counter()
        state = codec.decode(state_b, UavState)
        cam = codec.decode(cam_b, Camera)
        t1 = time.perf_counter()
        core.remember(cam, frozenset())
        t2 = time.perf_counter()
        last = dataclasses.replace(state.header, tick=state.header.tick - 1)  # the neighbours' tick, as in lockstep
        core.plan(state, _crowd(state, neighbours, last))  # planner, then the safety filter when it is on
        t3 = time.perf_counter()
        cpu.append((time.thread_time() - c0) * 1e3)
        dec.append((t1 - t0) * 1e3)
        per.append((t2 - t1) * 1e3)
        pla.append((t3 - t2) * 1e3)
        step.append((t3 - t0) * 1e3)
    r = {"planner": planner, "safety": safety, "frames": frames, "neighbours": neighbours, "step_ms": stats(step), "decode_ms": stats(dec),
         "perception_ms": stats(per), "planning_ms": stats(pla),
         "step_cpu_ms": stats(cpu), "obstacles_in_memory_at_end": len(core.memory)}
    t = Table(title=f"swarm bench agent: {planner}, safety {safety}, 128 x 128, {frames} real frames, {neighbours} neighbours")
    t.add_column("part")
    t.add_column("p50 [ms]", justify="right")
    t.add_column("p99 [ms]", justify="right")
    for label, key in (("decode state + camera", "decode_ms"), ("perception + memory", "perception_ms"),
                       ("planning + safety filter" if safety != "off" else "planning", "planning_ms"), ("whole step", "step_ms"),
                       ("whole step, this thread's CPU time (no waiting for a core)", "step_cpu_ms")):
        t.add_row(label, f"{r[key]['p50']:.3f}", f"{r[key]['p99']:.3f}")
    console.print(t)
    console.print(f"target: perception + planning p50 < 1 ms, p99 < 3 ms; "
                  f"{len(core.memory)} obstacles in memory at the end")
    if json_path is not None:
        write_json(json_path, {**r, "provenance": provenance()})
    return r
