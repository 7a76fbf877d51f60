"""`swarm bench step`: each vehicle preset's flight controller and the cost of its dynamics.

Per vehicle (world/quadrotor.py under its vehicle file):
- hover: the thrust the rotors settle on against the weight;
- a 0 -> v_max velocity step along x: rise time (10 % to 90 % of v_max), overshoot, settling time
  (within 5 %), and the largest position error against the reference (the vehicle file's
  track_calm_m is this rounded up);
- a stop from v_max: how much farther the vehicle flies than the kinematic model the filter
  plans with predicts from the same state (the vehicle file's track_calm_m bounds this and the
  step's position error);
- a steady wind with a zero command, started untrimmed (the wind sets in at t = 0): the largest
  drift from the hover point.
Cost: one control period (0.1 s: 24 substeps at 240 Hz) for n = 5 and 50 UAVs, median of
`periods` periods; beside it, PyBullet's own rigid-body engine (its `PYB` way: four rotor forces
and a drag torque applied per UAV, then stepSimulation, 24 times) for the same n, the forces
alone without a controller, as the least that choice would cost.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from swarm.core.airframe import GRAVITY_MPS2, Airframe, load_vehicle, preset_names
from swarm.core.config import WorldParams
from swarm.core.provenance import provenance
from swarm.core.record import write_json
from world.quadrotor import Quadrotors

STEP_S = 6.0  # the step response's length [s]


def params_of(af: Airframe) -> WorldParams:
    return WorldParams(v_max_mps=af.v_max_mps, a_max_mps2=af.a_max_mps2, r_uav_m=af.r_uav_m)


def hover_thrust_ratio(af: Airframe, seconds: float = 3.0) -> float:
    """Total rotor thrust over the weight after `seconds` of hover at a zero command."""
    q = Quadrotors(af, params_of(af), [(0.0, 0.0)], [0.0], 1.5)
    calm = np.zeros((1, 3))
    for _ in range(round(seconds / q.p.dt_s)):
        q.step(np.zeros((1, 2)), np.zeros(1, bool), calm, calm)
    thrust = af.thrust_coeff_n_per_radps2 * float((q.rotor[0] ** 2).sum())
    return thrust / (af.mass_kg * GRAVITY_MPS2)


def step_response(af: Airframe, across_deg: float = 0.0) -> dict:
    """The 0 -> v_max step from hover facing x, commanded `across_deg` off the heading (90: a
    sideways step, which the vehicle flies while its heading turns onto it), sampled once a control
    period; the speed is along the command, and the position error is against the kinematic model
    the filter plans with (the change of velocity clipped to a_max dt a period, the position
    integrating the new velocity), flown from the same start."""
    wp = params_of(af)
    q = Quadrotors(af, wp, [(0.0, 0.0)], [0.0], 1.5)
    calm = np.zeros((1, 3))
    u = np.array([math.cos(math.radians(across_deg)), math.sin(math.radians(across_deg))])
    v, err, tilt = [], [], []
    s_kin = v_kin = 0.0
    for _ in range(round(STEP_S / wp.dt_s)):
        q.step((af.v_max_mps * u)[None, :], np.zeros(1, bool), calm, calm)
        v_kin = min(af.v_max_mps, v_kin + af.a_max_mps2 * wp.dt_s)
        s_kin += v_kin * wp.dt_s
        v.append(float(q.vel[0, :2] @ u))
        err.append(float(np.hypot(*(s_kin * u - q.pos[0, :2]))))
        tilt.append(math.degrees(float(q.tilt_rad()[0])))
    v_arr = np.array(v) / af.v_max_mps
    t = wp.dt_s * np.arange(1, len(v) + 1)
    outside = np.flatnonzero(np.abs(v_arr - 1.0) > 0.05)
    return {"rise_s": float(t[np.argmax(v_arr >= 0.9)] - t[np.argmax(v_arr >= 0.1)]),
            "overshoot": float(max(0.0, v_arr.max() - 1.0)),
            "settle_s": float(t[outside[-1] + 1]) if len(outside) else float(t[0]),
            "track_err_max_m": float(max(err)), "tilt_max_deg": float(max(tilt)),
            "t_s": t.tolist(), "v_mps": v}


def brake_extra_m(af: Airframe, cruise_s: float = 4.0) -> float:
    """How much farther [m] the vehicle flies from v_max to a stop, commanded 0, than the
    kinematic model (v steps down by a_max dt a period, p += v dt) predicts from its state then."""
    wp = params_of(af)
    q = Quadrotors(af, wp, [(0.0, 0.0)], [0.0], 1.5)
    calm = np.zeros((1, 3))
    for _ in range(round(cruise_s / wp.dt_s)):
        q.step(np.array([[af.v_max_mps, 0.0]]), np.zeros(1, bool), calm, calm)
    x0, v = float(q.pos[0, 0]), float(q.vel[0, 0])
    predicted = 0.0
    while v > 0.0:
        v = max(0.0, v - af.a_max_mps2 * wp.dt_s)
        predicted += v * wp.dt_s
    flown = 0.0
    for _ in range(round(cruise_s / wp.dt_s)):
        q.step(np.zeros((1, 2)), np.zeros(1, bool), calm, calm)
        flown = max(flown, float(q.pos[0, 0]) - x0)
    return flown - predicted


def wind_hold(af: Airframe, wind_mps: float = 5.0, seconds: float = 20.0) -> float:
    """Largest horizontal drift [m] from the hover point under a steady wind along +x that sets
    in at t = 0 (the UAV untrimmed), with a zero command."""
    q = Quadrotors(af, params_of(af), [(0.0, 0.0)], [0.0], 1.5)
    wind = np.array([[wind_mps, 0.0, 0.0]])
    drift = 0.0
    for _ in range(round(seconds / q.p.dt_s)):
        q.step(np.zeros((1, 2)), np.zeros(1, bool), wind, wind)
        drift = max(drift, math.hypot(float(q.pos[0, 0]), float(q.pos[0, 1])))
    return drift


def cost_ms(af: Airframe, n: int, periods: int) -> float:
    """Median wall time of one control period for n quadrotors flying a command [ms]."""
    q = Quadrotors(af, params_of(af), [(2.0 * i, 0.0) for i in range(n)], [0.0] * n, 1.5)
    cmd, held, wind = np.tile([1.0, 0.5], (n, 1)), np.zeros(n, bool), np.tile([3.0, 0.0, 0.0], (n, 1))
    q.step(cmd, held, wind, wind)  # compiled or loaded before timing
    times = []
    for _ in range(periods):
        t0 = time.perf_counter()
        q.step(cmd, held, wind, wind)
        times.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(times))


def pybullet_cost_ms(af: Airframe, n: int, periods: int, substeps: int = 24) -> float:
    """Median wall time of one period in PyBullet's engine: per UAV four rotor forces and a
    torque applied, then stepSimulation, `substeps` times; no controller [ms]."""
    from world.sim import p  # PyBullet, imported quietly

    cid = p.connect(p.DIRECT)
    try:
        p.setGravity(0, 0, -GRAVITY_MPS2, physicsClientId=cid)
        p.setTimeStep(0.1 / substeps, physicsClientId=cid)
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=af.r_uav_m, physicsClientId=cid)
        bodies = [p.createMultiBody(af.mass_kg, col, -1, [2.0 * i, 0.0, 1.5], physicsClientId=cid) for i in range(n)]
        f = af.mass_kg * GRAVITY_MPS2 / 4.0
        a = af.arm_m / math.sqrt(2.0)
        arms = [(a, -a, 0.0), (-a, a, 0.0), (a, a, 0.0), (-a, -a, 0.0)]
        times = []
        for _ in range(periods + 1):
            t0 = time.perf_counter()
            for _ in range(substeps):
                for b in bodies:
                    for arm in arms:
                        p.applyExternalForce(b, -1, (0.0, 0.0, f), arm, p.LINK_FRAME, physicsClientId=cid)
                    p.applyExternalTorque(b, -1, (0.0, 0.0, 0.0), p.LINK_FRAME, physicsClientId=cid)
                p.stepSimulation(physicsClientId=cid)
            times.append((time.perf_counter() - t0) * 1e3)
        return float(np.median(times[1:]))
    finally:
        p.disconnect(physicsClientId=cid)


def run(vehicles: list[str] | None = None, periods: int = 200, json_path: Path | None = None,
        console: Console | None = None) -> dict:
    console = console or Console()
    out: dict = {"vehicles": {}}
    for name in vehicles or list(preset_names()):
        af = load_vehicle(name)
        step = step_response(af)
        out["vehicles"][af.name] = {
            "hover_thrust_over_weight": hover_thrust_ratio(af), **step, "brake_extra_m": brake_extra_m(af),
            "sideways": {k: v for k, v in step_response(af, 90.0).items() if k not in ("t_s", "v_mps")},
            "wind_5mps_drift_m": wind_hold(af),
            "cost_ms": {str(n): cost_ms(af, n, periods) for n in (5, 50)},
            "pybullet_cost_ms": {str(n): pybullet_cost_ms(af, n, max(5, periods // 10)) for n in (5, 50)},
            "track_calm_m": af.track_calm_m,
        }
    t = Table(title="velocity step 0 -> v_max, hover, wind hold, cost of one 0.1 s period")
    for col in ("vehicle", "hover T/W", "rise [s]", "overshoot", "sideways overshoot", "settle [s]", "track err [m]", "stop extra [m]", "tilt max",
                "5 m/s drift [m]", "ours n=5/50 [ms]", "PyBullet n=5/50 [ms]"):
        t.add_column(col)
    for name, r in out["vehicles"].items():
        t.add_row(name, f"{r['hover_thrust_over_weight']:.4f}", f"{r['rise_s']:.2f}", f"{100 * r['overshoot']:.1f} %",
                  f"{100 * r['sideways']['overshoot']:.1f} %",
                  f"{r['settle_s']:.1f}", f"{r['track_err_max_m']:.3f}", f"{r['brake_extra_m']:.3f}",
                  f"{r['tilt_max_deg']:.1f} deg",
                  f"{r['wind_5mps_drift_m']:.3f}", f"{r['cost_ms']['5']:.3f} / {r['cost_ms']['50']:.3f}",
                  f"{r['pybullet_cost_ms']['5']:.2f} / {r['pybullet_cost_ms']['50']:.2f}")
    console.print(t)
    if json_path is not None:
        write_json(json_path, {**out, "provenance": provenance()})
    return out
