"""The pytest plugin installed with the package (entry point `pytest11`): fixtures for tests of
real swarms.

- `swarm`: a factory; `s = swarm(n=5, restart="on-failure")` starts a fresh `swarm.testing.Swarm`
  in the test's tmp_path (keywords as for `Swarm`); every swarm it started is stopped at teardown.
- `swarm_evaluator`: runs a scenario in this process (swarm.runtime.evaluator), for the trajectory of an
  unfaulted run: `swarm_evaluator(n=5, scenario="paper", planner="oapf", safety="cbf", set={...},
  seed=0)` (swarm up's defaults), or `swarm_evaluator(s)` with the options of a `Swarm`.

A failing test's report gets a section per swarm: run folder, summary, last lines of each log.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pytest

_SWARMS = pytest.StashKey[list]()


@pytest.fixture
def swarm(request, tmp_path):
    from swarm.testing import Swarm

    started: list[Swarm] = []
    request.node.stash[_SWARMS] = started

    def start(**options: Any) -> Swarm:
        options.setdefault("run_dir", tmp_path / f"run{len(started)}")
        s = Swarm(**options)
        started.append(s)
        s.start()
        return s

    try:
        yield start
    finally:
        for s in started:
            s.close()


@pytest.fixture
def swarm_evaluator():
    def evaluate(swarm=None, *, n: int = 5, scenario: str = "paper", planner: str = "oapf",
                 safety: str = "cbf", seed: int = 0, set: Mapping[str, Any] | None = None,
                 until_done: bool = True, dynamics: str = "kinematic", vehicle: str = "x500",
                 wind: str = "calm", noise: str = "off"):
        from swarm.core.config import split_sets
        from swarm.core import scenario as scenarios
        from swarm.core.flight import flight
        from swarm.runtime import evaluator

        if swarm is not None:  # swarm up's defaults where the Swarm did not say
            o = swarm.options
            n, scenario, planner = o["n"], o["scenario"], o["planner"]
            seed, set, until_done = o.get("seed", 0), o.get("set"), o.get("until_done", True)
            safety = o.get("safety", "cbf")
            dynamics, vehicle = o.get("dynamics", "kinematic"), o.get("vehicle", "x500")
            wind, noise = o.get("wind", "calm"), o.get("noise", "off")
        items = [f"{k}={v}" for k, v in (set or {}).items()] if isinstance(set, Mapping) else list(set or [])
        psets, wsets = split_sets(items)
        sc = scenarios.load(str(scenario), n, seed)
        fl = flight(dynamics, vehicle, wind, noise, seed, sc.altitude_m)
        return evaluator.evaluate(sc, evaluator.options(sc, planner=planner, safety=safety, fl=fl, planner_sets=psets,
                                                        world_sets=wsets, until_done=until_done))

    return evaluate


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    swarms = item.stash.get(_SWARMS, None)
    if rep.failed and swarms:
        from swarm.testing import describe

        rep.sections.append(("swarm runs", describe(swarms)))
