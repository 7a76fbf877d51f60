"""Each planner flown by the real runtime: `swarm up` with a Zenoh router, a world server and one
agent process per UAV on a free loopback port, on the paper scenario."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from swarm.record import read_ticks

pytestmark = pytest.mark.slow

RUN_TIMEOUT_S = 180.0


def _summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def _up(procs, endpoint, run_dir: Path, *extra: str, n: int, planner: str):
    out = procs.run("up", "--n", str(n), "--until-done", "--planner", planner, "--scenario", "paper",
                    "--run-dir", str(run_dir), "--listen", endpoint, *extra, timeout=RUN_TIMEOUT_S)
    assert out.returncode == 0, out.stdout[-3000:]
    assert (run_dir / "summary.json").is_file(), out.stdout[-3000:]
    return _summary(run_dir)


def _assert_consistent(s: dict, n: int, planner: str) -> None:
    """The summary's fields are present and agree with each other."""
    assert s["planner"] == planner and s["n"] == n
    assert isinstance(s["success"], bool)
    assert s["arrived"] == sorted(set(s["arrived"])) and set(s["arrived"]) <= set(range(n))
    assert len(s["arrived"]) <= n
    assert set(s["collisions"]) == {"obstacle", "uav"}
    assert all(isinstance(v, int) and v >= 0 for v in s["collisions"].values())
    if s["success"]:
        assert len(s["arrived"]) == n and s["collisions"] == {"obstacle": 0, "uav": 0}
    ids = {str(i) for i in range(n)}
    lengths = s["path_length_m"]
    assert set(lengths["per_uav"]) == ids
    assert all(v >= 0 and math.isfinite(v) for v in lengths["per_uav"].values())
    assert lengths["total"] == pytest.approx(sum(lengths["per_uav"].values()), abs=1e-6)
    changes = s["heading_changes"]
    assert set(changes["per_uav"]) == ids
    assert changes["total"] == sum(changes["per_uav"].values())


@pytest.mark.parametrize("n", [1, 3])
def test_oapf_flies_the_paper_scenario(procs, endpoint, tmp_path, n):
    s = _up(procs, endpoint, tmp_path / "run", n=n, planner="oapf")
    _assert_consistent(s, n, "oapf")
    assert s["success"] is True, s
    assert s["arrived"] == list(range(n))
    assert s["collisions"] == {"obstacle": 0, "uav": 0}
    assert s["min_clearance_m"] is not None and s["min_clearance_m"] > 0
    for length in s["path_length_m"]["per_uav"].values():
        assert length >= 44.4  # each UAV flies at least its 45 m straight line, less eps_goal


@pytest.mark.parametrize("planner", ["tapf", "iapf"])
def test_baseline_planners_complete(procs, endpoint, tmp_path, planner):
    s = _up(procs, endpoint, tmp_path / "run", n=3, planner=planner)
    _assert_consistent(s, 3, planner)
    rows = read_ticks(tmp_path / "run")
    assert len(rows) == s["ticks"] > 0


def test_set_k_rep_reaches_the_agents(procs, tmp_path):
    from conftest import free_port

    paths = {}
    for name, extra in (("default", ()), ("k_rep_300", ("--set", "k_rep=300"))):
        run_dir = tmp_path / name
        s = _up(procs, f"tcp/127.0.0.1:{free_port()}", run_dir, *extra, n=1, planner="oapf")
        assert s["success"] is True, (name, s)
        paths[name] = [r.uav[0].pos for r in read_ticks(run_dir)]
    a, b = paths["default"], paths["k_rep_300"]
    # identical until the obstacle is seen, then a weaker repulsion bends the path less
    gap = max(math.dist(pa, pb) for pa, pb in zip(a, b))
    assert gap > 0.05, f"--set k_rep=300 left the trajectory unchanged (max gap {gap} m)"
