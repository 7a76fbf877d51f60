"""One run configuration: built once, recorded as meta.json, served by the world, flown by every
agent; an agent's own options that disagree are refused in one line."""

from __future__ import annotations

import json
import socket
from pathlib import Path

import pytest

from swarm.core import run_config
from swarm.core.config import M_SAFE_FILTERED_M, PlannerParams, Safety, planner_params, safety_mode
from swarm.core.errors import ConfigError, SwarmError
from swarm.core.run_config import Overrides, RunConfig
from swarm.runtime.evaluator import of_config, options
from swarm.runtime.launch import UpOptions, process_table


def test_safety_names_a_built_in_or_a_plugin_with_one_default_and_a_one_line_error():
    assert safety_mode("off") == Safety.OFF and safety_mode("cbf") == Safety.CBF
    assert safety_mode("mypkg.filters:mine") == "mypkg.filters:mine"  # loaded by agents.plugins
    assert RunConfig().safety == Safety.CBF
    with pytest.raises(ConfigError, match=r"--safety 'on'; choose one of cbf, off, or give package.module:function"):
        safety_mode("on")


def test_build_resolves_the_planner_parameters_once_for_the_safety_mode():
    cfg, sc, fl = run_config.build("random-4", 3, seed=2, safety="cbf", sets=["k_rep=300", "v_max_mps=1.5"])
    assert (cfg.n, sc.n, cfg.seed, fl.seed) == (3, 3, 2, 2)
    assert cfg.planner_params.m_safe_m == M_SAFE_FILTERED_M and cfg.planner_params.k_rep == 300.0
    assert cfg.planner_params.v_max_mps == cfg.world_params.v_max_mps == 1.5
    off, _, _ = run_config.build("random-4", 3, seed=2, safety="off", dynamics="kinematic")
    assert off.planner_params == planner_params("off") == PlannerParams()
    assert cfg.dynamics == "quadrotor" and cfg.planner_params.lag_s > 0  # the default vehicle's tracking lag
    # the evaluator resolves the same way, so it flies what swarm up flies
    ev = options(sc, safety="cbf", fl=fl, planner_sets=cfg.planner_sets, world_sets=cfg.world_sets)
    assert (ev.planner_params, ev.world_params, ev.safety) == (cfg.planner_params, cfg.world_params, Safety.CBF)
    with pytest.raises(ConfigError, match="--clock 'fast'"):
        run_config.build(clock="fast")


def test_meta_round_trips_bit_for_bit_and_anything_else_is_named():
    cfg, sc, fl = run_config.build("paper", 3, sets=["gamma=1.3", "cam_width_px=64"], dynamics="quadrotor",
                                   wind="light", noise="on")
    meta = run_config.meta(cfg, "r1", sc, fl)
    assert meta["run_id"] == "r1" and meta["planner"] == "oapf" and meta["safety"] == "cbf"
    payload = json.dumps(meta).encode()
    assert run_config.decode(payload, "k") == cfg
    for bad in (b"not json", b"[1]", json.dumps({**meta, "safety": "on"}).encode(),
                json.dumps({k: v for k, v in meta.items() if k != "planner_params"}).encode(),
                json.dumps({**meta, "planner_params": {**meta["planner_params"], "k_rep": "big"}}).encode()):
        with pytest.raises(SwarmError, match="the run configuration on swarm/r/run/meta is unusable"):
            run_config.decode(bad, "swarm/r/run/meta")


def test_an_agents_own_options_must_agree_with_the_run():
    cfg, _, _ = run_config.build("open", 2, safety="off", sets=["m_safe_m=0.7"])
    agree = Overrides(planner="oapf", safety="off", sets=("m_safe_m=0.7", "v_max_mps=2.0", "cam_width_px=128"))
    assert run_config.differences(cfg, Overrides()) == [] == run_config.differences(cfg, agree)
    clash = Overrides(planner="orca", safety="cbf", sets=("m_safe_m=0.3", "v_max_mps=1.5"))
    assert run_config.differences(cfg, clash) == [
        "--planner orca (the run's: oapf)", "--safety cbf (the run's: off)",
        "--set m_safe_m=0.3 (the run's: m_safe_m=0.7)", "--set v_max_mps=1.5 (the run's: v_max_mps=2.0)"]
    with pytest.raises(ConfigError, match=r"^--safety cbf \(the run's: off\): run R flies its own configuration"):
        run_config.check_agrees(cfg, Overrides(safety="cbf"), "R")


def test_the_process_table_carries_the_configuration_as_a_file_not_as_flags(tmp_path):
    cfg, sc, fl = run_config.build("open", 2, safety="off", sets=["k_rep=300", "v_max_mps=1.5"])
    o = UpOptions(cfg, sc, fl, run_id="r")
    table = {spec.name: spec.args for spec in process_table(o, tmp_path, "tcp/127.0.0.1:1")}
    world = table["world"]
    assert world[world.index("--config") + 1] == str(tmp_path / "meta.json")
    for flag in ("--set", "--scenario", "--planner", "--safety", "--dynamics", "--seed"):
        assert flag not in world and flag not in table["uav-0"] and flag not in table["uav-1"]
    assert table["uav-1"] == ("--run", "r", "--connect", "tcp/127.0.0.1:1", "--exit-with-parent", "--id", "1")


def test_the_evaluator_of_a_config_flies_it():
    cfg, sc, _ = run_config.build("open", 2, planner="straight", safety="off", sets=["v_max_mps=1.5"])
    sc2, ev = of_config(cfg, max_ticks=3)
    assert sc2 == sc and ev.planner == "straight" and ev.safety == Safety.OFF
    assert ev.planner_params == cfg.planner_params and ev.world_params.v_max_mps == 1.5


# --- real processes ------------------------------------------------------------------------

@pytest.mark.slow
def test_a_standalone_agent_flies_the_worlds_configuration_or_refuses_in_one_line(procs, endpoint, tmp_path):
    """`swarm world --safety off --set m_safe_m=0.7`: an agent given nothing takes both; one whose
    --set says otherwise stops with one error line before it flies."""
    from conftest import wait_until

    run = "cfg-clash"
    procs.swarm("router", "--run", run, "--listen", endpoint, log=tmp_path / "router.log")
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    assert wait_until(lambda: _accepts(host, int(port)), 60), (tmp_path / "router.log").read_text()
    procs.swarm("world", "--run", run, "--connect", endpoint, "--scenario", "open", "--n", "1", "--safety", "off",
                "--set", "m_safe_m=0.7", "--planner", "straight", "--run-dir", str(tmp_path / "run"),
                "--render-workers", "0", log=tmp_path / "world.log")
    out = procs.run("agent", "--run", run, "--id", "0", "--connect", endpoint, "--set", "m_safe_m=0.3",
                    timeout=120)
    assert out.returncode == 1, out.stdout[-2000:]
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("error: ")]
    assert lines == [f"error: --set m_safe_m=0.3 (the run's: m_safe_m=0.7): run {run} flies its own "
                     "configuration, which its world serves; drop these options (or give them to swarm up)"], out.stdout
    assert "Traceback" not in out.stdout
    ok = procs.run("agent", "--run", run, "--id", "0", "--connect", endpoint, "--safety", "off", timeout=240)
    assert ok.returncode == 0, ok.stdout[-3000:]
    assert "run configuration from the world: planner straight, safety off, m_safe_m 0.7" in ok.stdout
    summary = json.loads(Path(tmp_path / "run" / "summary.json").read_text())
    assert summary["arrived"] == [0] and summary["planner"] == "straight" and summary["safety"] == "off"


def _accepts(host: str, port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex((host, port)) == 0
