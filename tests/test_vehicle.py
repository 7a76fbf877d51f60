"""One set of vehicle parameters: defined once, served by the world, taken by every agent."""

from __future__ import annotations

import dataclasses
import json
import math
import socket
from pathlib import Path

import pytest

from swarm.core.config import split_sets
from swarm.core import scenario, vehicle
from swarm.core.config import PlannerParams, WorldParams, apply_overrides
from swarm.core.errors import ConfigError, SwarmError
from swarm.core.record import read_ticks
from swarm.core.vehicle import VEHICLE_FIELDS, VehicleParams
from swarm.runtime.evaluator import EvalOptions, simulate
from swarm.runtime.launch import UpOptions, process_table


def test_the_world_and_the_planner_share_exactly_the_vehicle_fields():
    world = {f.name for f in dataclasses.fields(WorldParams)}
    planner = {f.name for f in dataclasses.fields(PlannerParams)}
    assert world & planner == set(VEHICLE_FIELDS) == {"dt_s", "v_max_mps", "a_max_mps2", "r_uav_m", "eps_goal_m",
                                                      "margin_track_m", "margin_est_obs_m", "margin_est_pair_m", "lag_s"}
    assert issubclass(WorldParams, VehicleParams) and issubclass(PlannerParams, VehicleParams)
    for name in VEHICLE_FIELDS:  # one default, not two that happen to agree
        assert getattr(WorldParams(), name) == getattr(PlannerParams(), name) == getattr(VehicleParams(), name)


def test_every_vehicle_field_must_be_positive_in_both():
    for cls in (VehicleParams, WorldParams, PlannerParams):
        with pytest.raises(ConfigError, match="eps_goal_m=0.0 must be > 0"):
            cls(eps_goal_m=0.0)


def test_what_the_world_serves_decodes_back_and_anything_else_is_named():
    wp = apply_overrides(WorldParams(), ["v_max_mps=1.5", "cam_width_px=64"])
    payload = vehicle.encode(wp)
    assert json.loads(payload) == {"dt_s": 0.1, "v_max_mps": 1.5, "a_max_mps2": 4.0, "r_uav_m": 0.3, "eps_goal_m": 0.5,
                                   "margin_track_m": 0.0, "margin_est_obs_m": 0.0, "margin_est_pair_m": 0.0, "lag_s": 0.0}
    assert vehicle.decode(payload, "k") == vehicle.vehicle_of(wp) == VehicleParams(v_max_mps=1.5)
    for bad in (b"not json", b"[1, 2]", json.dumps({"dt_s": 0.1}).encode(),
                json.dumps({**json.loads(payload), "v_max_mps": -1.0}).encode(),
                json.dumps({**json.loads(payload), "r_uav_m": "wide"}).encode()):
        with pytest.raises(SwarmError, match="vehicle parameters on swarm/r/world/vehicle are unusable"):
            vehicle.decode(bad, "swarm/r/world/vehicle")


def test_an_agent_takes_every_vehicle_field_and_keeps_its_own():
    mine = apply_overrides(PlannerParams(), ["k_rep=300", "v_max_mps=3.0"])
    world = VehicleParams(dt_s=0.05, v_max_mps=1.5, a_max_mps2=2.0, r_uav_m=0.25, eps_goal_m=0.4)
    took = vehicle.with_vehicle(mine, world)
    assert vehicle.vehicle_of(took) == world and took.k_rep == 300.0 and isinstance(took, PlannerParams)
    assert vehicle.differences(mine, world) == ["dt_s=0.1", "v_max_mps=3.0", "a_max_mps2=4.0", "r_uav_m=0.3",
                                                "eps_goal_m=0.5"]
    assert vehicle.differences(took, world) == []


def test_swarm_up_gives_the_vehicle_to_the_world_only():
    psets, wsets = split_sets(["v_max_mps=1.5", "k_rep=300", "cam_width_px=64", "r_uav_m=0.25"])
    assert psets == ("v_max_mps=1.5", "k_rep=300", "r_uav_m=0.25")  # the summary's and evaluator's view
    assert wsets == ("v_max_mps=1.5", "cam_width_px=64", "r_uav_m=0.25")
    o = UpOptions("open", scenario.load("open", 2), 2, planner_sets=psets, world_sets=wsets)
    table = {spec.name: spec.args for spec in process_table(o, Path("/tmp/run"), "tcp/127.0.0.1:1")}
    world_sets = [table["world"][k + 1] for k, a in enumerate(table["world"]) if a == "--set"]
    agent_sets = [table["uav-1"][k + 1] for k, a in enumerate(table["uav-1"]) if a == "--set"]
    assert world_sets == ["v_max_mps=1.5", "cam_width_px=64", "r_uav_m=0.25"]
    assert agent_sets == ["k_rep=300"]


def test_the_evaluator_refuses_a_planner_that_flies_another_vehicle():
    opts = EvalOptions(planner="straight", planner_params=PlannerParams(r_uav_m=0.25), max_ticks=2)
    with pytest.raises(ConfigError, match=r"world r_uav_m=0.3 differ from the planner's r_uav_m=0.25"):
        simulate(scenario.load("open", 1), opts)


# --- real processes ------------------------------------------------------------------------

@pytest.mark.slow
def test_one_set_v_max_flies_world_and_agents_at_that_speed(procs, endpoint, tmp_path):
    """`swarm up --set v_max_mps=1.5`: the world limits the bodies to it and the agents, which
    are not given it, plan with it (straight flight commands exactly v_max while far out)."""
    d = tmp_path / "run"
    out = procs.run("up", "--n", "2", "--planner", "straight", "--safety", "off", "--scenario", "open",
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
        assert '"v_max_mps": 1.5' in log, log[-2000:]


@pytest.mark.slow
def test_an_agent_whose_set_disagrees_with_the_world_is_refused_in_one_line(procs, endpoint, tmp_path):
    """The agent waits for the world's vehicle parameters, then refuses its own mismatching one."""
    from conftest import wait_until

    run = "vehicle-clash"
    procs.swarm("router", "--run", run, "--listen", endpoint, log=tmp_path / "router.log")
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    assert wait_until(lambda: _accepts(host, int(port)), 60), (tmp_path / "router.log").read_text()
    procs.swarm("world", "--run", run, "--connect", endpoint, "--scenario", "open", "--n", "1",
                "--run-dir", str(tmp_path / "run"), "--render-workers", "0", log=tmp_path / "world.log")
    out = procs.run("agent", "--run", run, "--id", "0", "--connect", endpoint, "--set", "v_max_mps=1.5",
                    timeout=120)
    assert out.returncode == 1, out.stdout[-2000:]
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("error: ")]
    assert lines == ["error: --set v_max_mps=1.5 differs from the world's v_max_mps=2.0; the world serves the "
                     "vehicle parameters: drop the --set from the agent (or give it to the world)"], out.stdout
    assert "Traceback" not in out.stdout


def _accepts(host: str, port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex((host, port)) == 0
