"""Planners and safety filters as plugins: found by entry point or as package.module:function,
refused in one line when missing or misshapen, held (not crashed) when they raise; a planner's
own parameters set with --set and checked like the built-ins'; an external package
(examples/plugins/swarm-boids), installed for real, flies through `swarm up` and `swarm bench mc`
beside the built-ins."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from agents import checkpoint
from agents.core import AgentCore
from agents.planners import PlannerState, PlanOutput, straight
from agents.plugins import (
    FilterResult,
    PlannerParams,
    cbf_filter,
    check_filter,
    check_planner,
    filter_names,
    load_filter,
    load_planner,
    params_type,
    planner_names,
)
from swarm.core import run_config, scenario
from swarm.core.errors import ConfigError, SwarmError
from swarm.runtime.evaluator import evaluate, of_config, options

BOIDS = ROOT / "examples" / "plugins" / "swarm-boids"
NOT_A_FUNCTION = 42


def raises_for_uav_1(own, neighbours, memory, state, params):
    """A plugin with a bug: UAV 1's every step raises; the others fly straight."""
    if own.uav_id == 1:
        raise RuntimeError("plugin bug")
    return straight(own, neighbours, memory, state, params)


def returns_nan(own, neighbours, memory, state, params):
    return PlanOutput(np.array([np.nan, 0.0]), state)


def three_arguments(own, neighbours, memory):
    return None


@dataclass(frozen=True)
class SlowParams(PlannerParams):
    speed_share: float = 1.0  # of straight's command [1]


def slow(own, neighbours, memory, state, params):
    """straight's command times the planner's own parameter (and it checks it got its class)."""
    assert isinstance(params, SlowParams)
    out = straight(own, neighbours, memory, state, params)
    return dataclasses.replace(out, vel_cmd_xy=params.speed_share * out.vel_cmd_xy)


slow.params = SlowParams


def with_params(kind):
    def planner(own, neighbours, memory, state, params):
        return straight(own, neighbours, memory, state, params)
    planner.params = kind
    return planner


@dataclass(frozen=True)
class ListParams(PlannerParams):
    gains: tuple = (1.0, 2.0)


@dataclass(frozen=True)
class WorldNameParams(PlannerParams):
    cam_width_px: int = 64


params_int = with_params(3)
params_list = with_params(ListParams)
params_world_name = with_params(WorldNameParams)


def counts_its_steps(own, neighbours, memory, state, params):
    """Keeps its own memory in PlannerState.memo (its steps so far, the last command as an
    array): it holds for its first 10 steps, then flies straight."""
    steps = state.memo[0] + 1 if state.memo else 1
    out = straight(own, neighbours, memory, state, params)
    v = out.vel_cmd_xy if steps > 10 else np.zeros(2)
    return PlanOutput(v, dataclasses.replace(state, memo=(steps, v)))


def keeps_an_object(own, neighbours, memory, state, params):
    return dataclasses.replace(straight(own, neighbours, memory, state, params),
                               state=PlannerState(memo=(object(),)))


def filter_raises_for_uav_1(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy):
    """A filter with a bug for UAV 1 (in `open` with n = 3 the only one at y = 2 m)."""
    if float(pos_xy[1]) > 1.0:
        raise RuntimeError("filter bug")
    return cbf_filter(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy)


def filter_like_cbf(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy):
    return cbf_filter(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy)


def filter_holds(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy):
    return FilterResult((0.0, 0.0), 0, 0)


def filter_returns_tuple(pos_xy, vel_xy, v_nom, neighbours, memory, params, hold_ticks, lead_xy):
    return (0.0, 0.0)


def test_the_built_ins_register_through_the_entry_point_group():
    assert {"straight", "tapf", "iapf", "oapf", "orca"} <= set(planner_names())
    assert load_planner("straight") is straight
    assert load_planner("test_plugins:raises_for_uav_1") is raises_for_uav_1


@pytest.mark.parametrize("name, match", [
    ("apf", r"unknown planner 'apf'; choose one of .*oapf.*, or give package.module:function"),
    ("no_such_module:plan", r"--planner no_such_module:plan: cannot load it \(ModuleNotFoundError"),
    ("test_plugins:missing", r"cannot load it \(AttributeError"),
    ("test_plugins:NOT_A_FUNCTION", r"planner 'test_plugins:NOT_A_FUNCTION' is a int, not a function"),
    ("test_plugins:three_arguments", r"does not take 5 arguments"),
])
def test_a_missing_or_misshapen_planner_is_one_line(name, match):
    with pytest.raises(ConfigError, match=match):
        check_planner(name)


@pytest.mark.parametrize("planner", ["test_plugins:raises_for_uav_1", "test_plugins:returns_nan"])
def test_a_planner_that_fails_holds_its_uav_and_the_others_fly_on(planner):
    sc = scenario.load("open", 3)
    ev = evaluate(sc, options(sc, planner=planner, safety="cbf", max_ticks=120))
    failures = ev.summary["planner_failures"]
    if planner.endswith("nan"):  # every UAV's every step: all hold where they started
        assert failures["total"] == 3 * 120 and ev.summary["arrived"] == []
        assert ev.summary["path_length_m"]["total"] < 1e-9
        return
    assert failures["per_uav"] == {"0": 0, "1": 120, "2": 0} and failures["total"] == 120
    assert ev.summary["path_length_m"]["per_uav"]["1"] < 1e-9  # held where it started
    assert ev.summary["path_length_m"]["per_uav"]["0"] > 20.0  # the others flew on


def test_a_planner_declares_its_own_parameters_and_sets_them_like_the_built_ins():
    name = "test_plugins:slow"
    assert params_type(name) is SlowParams and params_type("oapf") is PlannerParams
    cfg, sc, _ = run_config.build("open", 3, planner=name, sets=["speed_share=0.5", "k_rep=300"],
                                  planner_kind=SlowParams)
    assert cfg.planner_params.speed_share == 0.5 and cfg.planner_params.k_rep == 300.0
    payload = json.dumps(cfg.to_json()).encode()
    assert run_config.decode(payload, "meta", params_type) == cfg
    with pytest.raises(SwarmError, match=r"planner parameters speed_share are not PlannerParams's"):
        run_config.decode(payload, "meta")  # read without its class: refused, not read without them
    with pytest.raises(ConfigError, match=r"--set speed_share='fast': expected a float"):
        run_config.build("open", 3, planner=name, sets=["speed_share=fast"], planner_kind=SlowParams)
    with pytest.raises(ConfigError, match=r"--set speed: no such parameter; choose one of .*speed_share"):
        run_config.build("open", 3, planner=name, sets=["speed=1"], planner_kind=SlowParams)
    with pytest.raises(ConfigError, match=r"--set speed_share: no such parameter"):
        run_config.build("open", 3, sets=["speed_share=0.5"])  # oapf has no such parameter
    # the planner flies with it: at half the speed, half the path in the same time
    half, full = (evaluate(*of_config(run_config.build("open", 3, planner=name, sets=[f"speed_share={k}"],
                                                       planner_kind=SlowParams)[0], max_ticks=60)).summary
                  for k in (0.5, 1.0))
    assert half["path_length_m"]["total"] == pytest.approx(0.5 * full["path_length_m"]["total"], rel=0.05)
    assert half["planner_failures"]["total"] == 0


def test_a_planner_keeps_its_own_memory_across_steps_and_checkpoints():
    sc = scenario.load("open", 3)
    ev = evaluate(sc, options(sc, planner="test_plugins:counts_its_steps", max_ticks=40)).summary
    late = evaluate(sc, options(sc, planner="straight", max_ticks=30)).summary  # 10 steps less
    assert ev["planner_failures"]["total"] == 0 and ev["path_length_m"]["total"] > 10.0
    assert ev["path_length_m"]["per_uav"] == pytest.approx(late["path_length_m"]["per_uav"], rel=1e-9)
    core = AgentCore(0, "test_plugins:counts_its_steps", PlannerParams(), "off")
    core.pstate = PlannerState(memo=(7, np.array([0.5, -0.25])))
    back = checkpoint._dec(checkpoint._enc(core.state()))["pstate"]  # what a restarted agent reads back
    assert back.memo[0] == 7 and back.memo[1].tolist() == [0.5, -0.25] and back.memo[1].dtype == np.float64
    # a memo a checkpoint cannot keep is the planner's failure: its UAV holds, the agent flies on
    held = evaluate(sc, options(sc, planner="test_plugins:keeps_an_object", max_ticks=20)).summary
    assert held["planner_failures"]["total"] == 3 * 20 and held["path_length_m"]["total"] < 1e-9


@pytest.mark.parametrize("name, match", [
    ("test_plugins:params_int", r"its params is 3, not a frozen dataclass that extends PlannerParams"),
    ("test_plugins:params_list", r"parameter gains defaults to a tuple; a parameter is a float, int, str or bool"),
    ("test_plugins:params_world_name", r"parameter cam_width_px has the name of a world parameter"),
])
def test_misshapen_planner_parameters_are_one_line(name, match):
    with pytest.raises(ConfigError, match=match):
        check_planner(name)


def test_the_built_in_filters_register_and_a_wrong_one_is_one_line():
    assert {"cbf", "off"} <= set(filter_names())
    assert load_filter("cbf") is cbf_filter and load_filter("off") is None
    with pytest.raises(ConfigError, match=r"--safety 'qp'; choose one of cbf, off, or give package.module:function"):
        check_filter("qp")
    with pytest.raises(ConfigError, match=r"filter 'test_plugins:three_arguments' does not take 8 arguments"):
        check_filter("test_plugins:three_arguments")


def test_a_filter_plugin_decides_the_command():
    sc = scenario.load("circle-6", 6)
    held = evaluate(sc, options(sc, safety="test_plugins:filter_holds", max_ticks=50)).summary
    assert held["path_length_m"]["total"] == 0.0 and held["filter_failures"]["total"] == 0
    s = evaluate(sc, options(sc, safety="test_plugins:filter_like_cbf")).summary  # the swap through the centre
    assert s["success"] and s["collisions"] == {"obstacle": 0, "uav": 0} and s["filter_interventions"]["total"] > 0
    assert s["filter_failures"]["total"] == 0


@pytest.mark.parametrize("name", ["test_plugins:filter_raises_for_uav_1", "test_plugins:filter_returns_tuple"])
def test_a_filter_that_fails_holds_its_uav_through_cbf(name):
    sc = scenario.load("open", 3)
    s = evaluate(sc, options(sc, safety=name, max_ticks=120)).summary
    failures = s["filter_failures"]
    assert s["collisions"] == {"obstacle": 0, "uav": 0} and s["planner_failures"]["total"] == 0
    if name.endswith("tuple"):  # every UAV's every step: all hold where they started
        assert failures["total"] == 3 * 120 and s["path_length_m"]["total"] < 1e-9
        return
    assert failures["per_uav"]["1"] > 0 and failures["per_uav"]["0"] == failures["per_uav"]["2"] == 0
    assert s["path_length_m"]["per_uav"]["1"] < 1e-9 and s["path_length_m"]["per_uav"]["0"] > 20.0


@pytest.fixture(scope="module")
def boids_site(tmp_path_factory) -> Path:
    """The example plugin installed for real (pip, its own pyproject) into a folder of its own."""
    site = tmp_path_factory.mktemp("site")
    out = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(BOIDS)],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stdout + out.stderr
    return site


def _env(site: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(site), os.environ.get("PYTHONPATH")]))}


@pytest.mark.slow
def test_an_external_planner_package_flies_beside_the_built_ins(boids_site, procs, tmp_path, endpoint):
    env = _env(boids_site)
    listed = subprocess.run([sys.executable, "-c", "from agents.plugins import filter_names, planner_names; "
                             "print(planner_names(), filter_names())"], capture_output=True, text=True, env=env, timeout=60)
    assert listed.stdout.strip() == ("['boids', 'iapf', 'oapf', 'orca', 'straight', 'tapf'] "
                                     "['cautious', 'cbf', 'off']"), listed.stderr
    # swarm up: a world and one agent process per UAV, each loading the planner and the filter by
    # name, with a parameter of the planner's own
    run = procs.start([sys.executable, "-m", "swarm", "up", "--n", "3", "--planner", "boids", "--safety", "cautious",
                       "--set", "k_separation=3", "--scenario", "open", "--run-dir", str(tmp_path / "run"),
                       "--listen", endpoint], log=tmp_path / "up.log", env=env)
    assert run.wait(300) == 0, (tmp_path / "up.log").read_text()[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["planner"] == "boids" and s["arrived"] == [0, 1, 2] and s["planner_failures"]["total"] == 0
    assert s["filter_failures"]["total"] == 0
    meta = json.loads((tmp_path / "run" / "meta.json").read_text())
    assert meta["safety"] == "cautious" and meta["planner_params"]["k_separation"] == 3.0
    assert "planner boids, safety cautious" in (tmp_path / "run" / "logs" / "uav-2.log").read_text()
    # a value of the wrong type for the planner's own parameter: one line, nothing starts
    bad = subprocess.run([sys.executable, "-m", "swarm", "up", "--planner", "boids", "--set", "k_separation=lots"],
                         capture_output=True, text=True, env=env, timeout=60, cwd=tmp_path)
    assert bad.returncode == 1 and bad.stderr == "error: --set k_separation='lots': expected a float\n", bad.stderr
    # bench mc: the plugins and the built-ins side by side, each cell named
    mc = subprocess.run([sys.executable, "-m", "swarm", "bench", "mc", "--planner", "boids,oapf", "--safety", "cbf,cautious",
                         "--scenario", "random-4", "--seed", "0:1", "--n", "3", "--workers", "1", "--set", "k_separation=3",
                         "--json", str(tmp_path / "mc.json")], capture_output=True, text=True, env=env, timeout=600,
                        cwd=tmp_path)
    assert mc.returncode == 0, mc.stdout[-3000:] + mc.stderr[-3000:]
    runs = json.loads((tmp_path / "mc.json").read_text())["runs"]
    assert {(r["planner"], r["safety"]) for r in runs} == {(p, f) for p in ("boids", "oapf") for f in ("cbf", "cautious")}
    # without the package, the name is refused in one line before anything starts
    gone = subprocess.run([sys.executable, "-m", "swarm", "up", "--planner", "boids"], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert gone.returncode == 1 and gone.stderr.startswith("error: unknown planner 'boids'"), gone.stderr
