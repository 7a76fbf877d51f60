"""One set of vehicle parameters: defined once, resolved once into the world's and the planner's."""

from __future__ import annotations

import dataclasses
import json
import math

import pytest

from swarm.core import run_config, scenario, vehicle
from swarm.core.config import PlannerParams, WorldParams, apply_overrides, split_sets
from swarm.core.errors import ConfigError
from swarm.core.record import read_ticks
from swarm.core.vehicle import VEHICLE_FIELDS, VehicleParams
from swarm.runtime.evaluator import EvalOptions, simulate


def test_the_world_and_the_planner_share_exactly_the_vehicle_fields():
    world = {f.name for f in dataclasses.fields(WorldParams)}
    planner = {f.name for f in dataclasses.fields(PlannerParams)}
    assert world & planner == set(VEHICLE_FIELDS) == {"dt_s", "v_max_mps", "a_max_mps2", "r_uav_m", "eps_goal_m",
                                                      "margin_track_m", "margin_est_obs_m", "margin_est_pair_m", "margin_est_own_m",
                                                      "lag_s"}
    assert issubclass(WorldParams, VehicleParams) and issubclass(PlannerParams, VehicleParams)
    for name in VEHICLE_FIELDS:  # one default, not two that happen to agree
        assert getattr(WorldParams(), name) == getattr(PlannerParams(), name) == getattr(VehicleParams(), name)


def test_every_vehicle_field_must_be_positive_in_both():
    for cls in (VehicleParams, WorldParams, PlannerParams):
        with pytest.raises(ConfigError, match="eps_goal_m=0.0 must be > 0"):
            cls(eps_goal_m=0.0)


def test_an_agent_takes_every_vehicle_field_and_keeps_its_own():
    mine = apply_overrides(PlannerParams(), ["k_rep=300", "v_max_mps=3.0"])
    world = VehicleParams(dt_s=0.05, v_max_mps=1.5, a_max_mps2=2.0, r_uav_m=0.25, eps_goal_m=0.4)
    took = vehicle.with_vehicle(mine, world)
    assert vehicle.vehicle_of(took) == world and took.k_rep == 300.0 and isinstance(took, PlannerParams)
    assert vehicle.differences(mine, world) == ["dt_s=0.1", "v_max_mps=3.0", "a_max_mps2=4.0", "r_uav_m=0.3",
                                                "eps_goal_m=0.5"]
    assert vehicle.differences(took, world) == []


def test_one_set_of_the_vehicle_reaches_the_world_and_the_planner():
    psets, wsets = split_sets(["v_max_mps=1.5", "k_rep=300", "cam_width_px=64", "r_uav_m=0.25"])
    assert psets == ("v_max_mps=1.5", "k_rep=300", "r_uav_m=0.25")
    assert wsets == ("v_max_mps=1.5", "cam_width_px=64", "r_uav_m=0.25")
    cfg, _, _ = run_config.build("open", 2, sets=["v_max_mps=1.5", "k_rep=300", "cam_width_px=64", "r_uav_m=0.25"])
    assert vehicle.vehicle_of(cfg.planner_params) == vehicle.vehicle_of(cfg.world_params)
    assert (cfg.world_params.v_max_mps, cfg.world_params.r_uav_m, cfg.world_params.cam_width_px) == (1.5, 0.25, 64)
    assert cfg.planner_params.k_rep == 300.0


def test_the_evaluator_refuses_a_planner_that_flies_another_vehicle():
    opts = EvalOptions(planner="straight", planner_params=PlannerParams(r_uav_m=0.25), max_ticks=2)
    with pytest.raises(ConfigError, match=r"world r_uav_m=0.3 differ from the planner's r_uav_m=0.25"):
        simulate(scenario.load("open", 1), opts)


# --- real processes ------------------------------------------------------------------------

@pytest.mark.slow
def test_one_set_v_max_flies_world_and_agents_at_that_speed(procs, endpoint, tmp_path):
    """`swarm up --set v_max_mps=1.5`: the world limits the bodies to it and the agents, which
    are not given it, plan with it (straight flight commands exactly v_max while far out). The
    ideal point, which flies its limit exactly (a quadrotor's flown speed overshoots its
    set-point: tests/test_quadrotor.py)."""
    d = tmp_path / "run"
    out = procs.run("up", "--n", "2", "--planner", "straight", "--safety", "off", "--scenario", "open", "--dynamics", "kinematic",
                    "--run-dir", str(d), "--listen", endpoint, "--set", "v_max_mps=1.5")
    assert out.returncode == 0, out.stdout[-3000:]
    rows = read_ticks(d)
    cmds = [math.hypot(*u.cmd) for r in rows for u in r.uav if u.cmd is not None]
    speeds = [math.hypot(*u.vel) for r in rows for u in r.uav]
    assert max(cmds) == pytest.approx(1.5, abs=1e-9)  # 2.0 if an agent planned with its own default
    assert max(speeds) == pytest.approx(1.5, abs=1e-9)
    s = json.loads((d / "summary.json").read_text())
    assert s["arrived"] == [0, 1]
    assert s["sim_time_s"] > 45.0 / 1.5  # 45 m at 1.5 m/s, not at 2
    for name in ("uav-0", "uav-1"):
        log = (d / "logs" / f"{name}.log").read_text()
        assert "v_max_mps 1.5" in log, log[-2000:]
