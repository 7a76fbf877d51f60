"""The pytest plugin installed with the package (entry point `pytest11`): fixtures for tests of
real swarms.

- `swarm`: a factory; `s = swarm(n=5, restart="on-failure")` starts a fresh `swarm.testing.Swarm`
  in the test's tmp_path (keywords as for `Swarm`); every swarm it started is stopped at teardown.
- `swarm_evaluator`: runs a scenario in this process (swarm.runtime.evaluator), for the trajectory of an
  unfaulted run: `swarm_evaluator(n=5, scenario="paper", planner="oapf", safety="cbf", set={...},
  seed=0)` (swarm up's defaults), or `swarm_evaluator(s)`: the configuration a `Swarm` flies (its
  meta.json).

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
    def evaluate(swarm=None, *, n: int = 5, scenario: str = "paper", planner: str | None = None,
                 safety: str | None = None, seed: int = 0, set: Mapping[str, Any] | None = None,
                 until_done: bool = True, dynamics: str | None = None, vehicle: str | None = None,
                 wind: str = "calm", noise: str = "off"):
        from agents.plugins import params_type
        from swarm.core import run_config
        from swarm.core.record import META_FILE
        from swarm.runtime import evaluator

        if swarm is not None:  # the configuration that run flies, as its world serves it
            path = swarm.run_dir / META_FILE
            cfg = run_config.decode(path.read_bytes(), str(path), params_type)
            until_done = swarm.options.get("until_done", True)
        else:  # None: swarm up's default
            items = [f"{k}={v}" for k, v in (set or {}).items()] if isinstance(set, Mapping) else list(set or [])
            given = {k: v for k, v in (("planner", planner), ("safety", safety), ("dynamics", dynamics),
                                       ("vehicle", vehicle)) if v is not None}
            cfg, _, _ = run_config.build(str(scenario), n, seed, sets=items, wind=wind, noise=noise,
                                         planner_kind=params_type(given.get("planner", run_config.DEFAULT_PLANNER)),
                                         **given)
        sc, opts = evaluator.of_config(cfg, until_done=until_done)
        return evaluator.evaluate(sc, opts)

    return evaluate


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    swarms = item.stash.get(_SWARMS, None)
    if rep.failed and swarms:
        from swarm.testing import describe

        rep.sections.append(("swarm runs", describe(swarms)))
