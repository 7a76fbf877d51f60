"""Planners as plugins: found by entry point or as package.module:function, refused in one line
when missing or misshapen, held (not crashed) when they raise; an external package
(examples/plugins/swarm-boids), installed for real, flies through `swarm up` and `swarm bench mc`
beside the built-ins."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT

from agents.planners import PlanOutput, straight
from agents.plugins import check_planner, load_planner, planner_names
from swarm.core import scenario
from swarm.core.errors import ConfigError
from swarm.runtime.evaluator import evaluate, options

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


def test_the_built_ins_register_through_the_entry_point_group():
    assert {"straight", "tapf", "iapf", "oapf", "orca"} <= set(planner_names())
    assert load_planner("straight") is straight
    assert load_planner("test_plugins:raises_for_uav_1") is raises_for_uav_1


@pytest.mark.parametrize("name, match", [
    ("apf", r"unknown planner 'apf'; choose one of .*oapf.*, or give package.module:function"),
    ("no_such_module:plan", r"--planner no_such_module:plan: cannot load it \(ModuleNotFoundError"),
    ("test_plugins:missing", r"cannot load it \(AttributeError"),
    ("test_plugins:NOT_A_FUNCTION", r"planner 'test_plugins:NOT_A_FUNCTION' is a int, not a function"),
    ("test_plugins:three_arguments", r"does not take five arguments"),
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
    listed = subprocess.run([sys.executable, "-c", "from agents.plugins import planner_names; print(planner_names())"],
                            capture_output=True, text=True, env=env, timeout=60)
    assert listed.stdout.strip() == "['boids', 'iapf', 'oapf', 'orca', 'straight', 'tapf']", listed.stderr
    # swarm up: a world and one agent process per UAV, each loading the plugin by name
    run = procs.start([sys.executable, "-m", "swarm", "up", "--n", "3", "--planner", "boids", "--scenario", "open",
                       "--run-dir", str(tmp_path / "run"), "--listen", endpoint], log=tmp_path / "up.log", env=env)
    assert run.wait(300) == 0, (tmp_path / "up.log").read_text()[-3000:]
    s = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert s["planner"] == "boids" and s["arrived"] == [0, 1, 2] and s["planner_failures"]["total"] == 0
    # bench mc: the plugin and a built-in side by side, each cell named
    mc = subprocess.run([sys.executable, "-m", "swarm", "bench", "mc", "--planner", "boids,oapf", "--scenario", "random-4",
                         "--seed", "0:2", "--n", "3", "--workers", "1", "--json", str(tmp_path / "mc.json")],
                        capture_output=True, text=True, env=env, timeout=600, cwd=tmp_path)
    assert mc.returncode == 0, mc.stdout[-3000:] + mc.stderr[-3000:]
    runs = json.loads((tmp_path / "mc.json").read_text())["runs"]
    assert sorted({r["planner"] for r in runs}) == ["boids", "oapf"] and len(runs) == 4
    # without the package, the name is refused in one line before anything starts
    gone = subprocess.run([sys.executable, "-m", "swarm", "up", "--planner", "boids"], capture_output=True, text=True,
                          timeout=60, cwd=tmp_path)
    assert gone.returncode == 1 and gone.stderr.startswith("error: unknown planner 'boids'"), gone.stderr
