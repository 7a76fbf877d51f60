"""`swarm bench mc`: the cross product, its JSON schema, bad input, and a Dask cluster."""

from __future__ import annotations

import json

import pytest

from swarm.core.errors import ConfigError
from tools import bench_mc, common

RUN_KEYS = {"planner", "safety", "n", "scenario", "seed", "success", "arrived", "collisions",
            "min_separation_m", "min_clearance_m", "path_length_m", "heading_changes",
            "formation_hold_share", "filter_interventions", "filter_infeasible", "sim_time_s",
            "wall_time_s", "dynamics", "wind", "noise", "filter_backup", "tracking_error_mps",
            "tilt_max_deg", "estimate_error_m"}
SHORT = ("time_limit_factor=0.2",)  # a fifth of the tick limit: the schema, not the outcome


def test_the_grid_is_the_cross_product_and_a_fixed_scenario_runs_once():
    tasks = bench_mc.grid(["oapf", "orca"], ["off", "cbf"], [1, 3], ["random-4", "paper"], range(3, 6))
    assert len(tasks) == 2 * 2 * 2 * (3 + 1)
    keys = {(t.planner, t.safety, t.n, t.scenario, t.seed) for t in tasks}
    assert len(keys) == len(tasks)
    assert {t.seed for t in tasks if t.scenario == "random-4"} == {3, 4, 5}
    assert {t.seed for t in tasks if t.scenario == "paper"} == {3}
    assert common.parse_seeds("0:100") == range(0, 100) and common.parse_seeds("7") == range(7, 8)


@pytest.mark.parametrize("call,match", [
    (lambda: common.parse_seeds("5:2"), "--seed"),
    (lambda: common.parse_seeds("a:b"), "--seed"),
    (lambda: common.parse_ns("1,x"), "--n"),
    (lambda: bench_mc.grid(["apf"], ["off"], [1], ["open"], range(1)), "unknown planner"),
    (lambda: bench_mc.grid(["oapf"], ["on"], [1], ["open"], range(1)), "--safety"),
    (lambda: bench_mc.grid(["oapf"], ["off"], [1], ["random-5"], range(1)), "random-5"),
])
def test_bad_input_is_one_clear_error(call, match):
    with pytest.raises(ConfigError, match=match):
        call()


def test_bench_mc_runs_the_grid_and_writes_runs_cells_and_plots(procs, tmp_path):
    out = procs.run("bench", "mc", "--scenario", "open,random-4", "--seed", "0:2", "--n", "1,2",
                    "--planner", "straight,orca", "--safety", "off,cbf", "--workers", "2",
                    "--json", str(tmp_path / "mc.json"), "--plots", str(tmp_path / "plots"),
                    *(a for s in SHORT for a in ("--set", s)), timeout=400)
    assert out.returncode == 0, out.stdout[-3000:]
    r = json.loads((tmp_path / "mc.json").read_text())
    assert len(r["runs"]) == 2 * 2 * 2 * 3
    for run in r["runs"]:
        assert set(run) == RUN_KEYS
        assert set(run["collisions"]) == {"obstacle", "uav"}
        assert set(run["path_length_m"]) == {"total", "per_uav"} == set(run["heading_changes"])
        assert len(run["path_length_m"]["per_uav"]) == run["n"]
        assert isinstance(run["filter_interventions"], int) and isinstance(run["filter_infeasible"], int)
        if run["safety"] == "off":
            assert run["filter_interventions"] == 0 == run["filter_infeasible"]
    assert len(r["cells"]) == 2 * 2 * 2 * 2
    for cell in r["cells"]:
        runs = [x for x in r["runs"] if all(x[k] == cell[k] for k in bench_mc.CELL_KEYS)]
        assert cell["runs"] == len(runs) == (2 if cell["scenario"] == "random-4" else 1)
        assert cell["success"] == sum(x["success"] for x in runs)
    # the same seed gives the same layout and so the same run, whatever the process
    a = [x for x in r["runs"] if (x["planner"], x["safety"], x["n"], x["scenario"]) == ("orca", "off", 2, "random-4")]
    assert a[0]["path_length_m"] != a[1]["path_length_m"]  # two seeds, two layouts
    assert (tmp_path / "plots" / "mc_success_collisions.png").stat().st_size > 0
    assert (tmp_path / "plots" / "mc_min_separation.png").stat().st_size > 0
    assert "ETA" in out.stdout and "orca" in out.stdout


def test_bench_mc_runs_the_seeded_families(tmp_path):
    refs = ["random-boxes-4", "crossing-2", "circle-3"]
    r = bench_mc.run(["straight"], ["off"], [2], refs, range(0, 2), workers=1, world_sets=SHORT,
                     json_path=tmp_path / "mc.json")
    assert sorted((x["scenario"], x["seed"]) for x in r["runs"]) == sorted((s, k) for s in refs for k in (0, 1))
    assert {c["scenario"]: c["runs"] for c in r["cells"]} == dict.fromkeys(refs, 2)


def test_bad_flags_are_one_line_and_exit_1(procs):
    out = procs.run("bench", "mc", "--seed", "9:3", timeout=60)
    assert out.returncode == 1 and "error: --seed '9:3'" in out.stdout and "Traceback" not in out.stdout


def test_bench_mc_sends_the_runs_to_a_dask_scheduler(tmp_path):
    import distributed  # the [cluster] extra; the test extra installs it too

    tasks = bench_mc.grid(["orca"], ["cbf"], [1], ["random-4"], range(0, 2), (), SHORT)
    local = [bench_mc.run_task(t) for t in tasks]
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        r = bench_mc.run(["orca"], ["cbf"], [1], ["random-4"], range(0, 2), dask_address=cluster.scheduler_address,
                         world_sets=SHORT, json_path=tmp_path / "mc.json")
    assert r["grid"]["dask"] == cluster.scheduler_address
    strip = lambda rec: {k: v for k, v in rec.items() if k != "wall_time_s"}  # noqa: E731
    assert [strip(x) for x in r["runs"]] == [strip(x) for x in local]  # same runs as in this process


def _rec(planner, safety, n, seed, *, success=True, path=45.0, form=0.5, uav_hits=0, scenario="random-4"):
    return {"planner": planner, "safety": safety, "n": n, "scenario": scenario, "seed": seed,
            "success": success, "arrived": list(range(n)) if success else [],
            "collisions": {"obstacle": 0, "uav": uav_hits}, "min_separation_m": 1.0, "min_clearance_m": 0.4,
            "path_length_m": {"total": path * n, "per_uav": [path] * n},
            "heading_changes": {"total": 3 * n, "per_uav": [3] * n}, "formation_hold_share": form,
            "filter_interventions": 0, "filter_infeasible": 0, "sim_time_s": 30.0, "wall_time_s": 1.0}


def test_targets_compare_the_same_layouts_and_name_each_miss():
    runs = [_rec("oapf", "cbf", 3, 0, path=46.0, form=0.6), _rec("orca", "off", 3, 0, path=44.0, form=0.5),
            _rec("oapf", "cbf", 3, 1, path=50.0, form=0.1), _rec("orca", "off", 3, 1, success=False),
            _rec("oapf", "cbf", 3, 2)]  # seed 2: no ORCA run, so not compared
    (row,) = bench_mc.targets(runs)
    assert row["layouts"] == 2 and row["paired_layouts"] == 1  # seed 1: ORCA did not arrive
    assert row["success"] == [2, 1] and row["collision_runs"] == 0
    assert row["path_per_uav_m"]["change"] == pytest.approx(46.0 / 44.0 - 1)
    assert row["holds"] == {"no_collision": True, "success": True, "path": True, "formation": True}
    runs[0] = _rec("oapf", "cbf", 3, 0, path=47.0, form=0.4, uav_hits=1, success=False)
    (row,) = bench_mc.targets(runs)
    assert row["success"] == [1, 1]  # a tie holds: at least ORCA's
    assert row["paired_layouts"] == 0  # nothing left to compare path and formation on
    assert row["holds"] == {"no_collision": False, "success": True, "path": None, "formation": None}
    (single,) = bench_mc.targets([_rec("oapf", "cbf", 1, 0), _rec("orca", "off", 1, 0)])
    assert single["holds"]["formation"] is None  # one UAV has no formation


def test_mc_report_merges_parts_of_a_grid_and_refuses_what_cannot_be_merged(procs, tmp_path):
    a = bench_mc.run(["oapf"], ["cbf"], [1], ["random-4"], range(0, 2), workers=1, world_sets=SHORT,
                     json_path=tmp_path / "a.json")
    b = bench_mc.run(["orca"], ["off"], [1], ["random-4"], range(0, 2), workers=1, world_sets=SHORT,
                     json_path=tmp_path / "b.json")
    out = procs.run("bench", "mc-report", str(tmp_path / "a.json"), str(tmp_path / "b.json"),
                    "--json", str(tmp_path / "r.json"), "--plots", str(tmp_path / "plots"),
                    "--markdown", str(tmp_path / "r.md"), timeout=120)
    assert out.returncode == 0, out.stdout[-3000:]
    r = json.loads((tmp_path / "r.json").read_text())
    assert len(r["runs"]) == 4 and {c["planner"] for c in r["cells"]} == {"oapf", "orca"}
    assert {(c["planner"], c["scenario"], c["runs"]) for c in r["pooled"]} == {("oapf", "all", 2), ("orca", "all", 2)}
    (row,) = r["targets"]["oapf/cbf vs orca/off"]
    assert row["layouts"] == 2 and row["success"] == [a["cells"][0]["success"], b["cells"][0]["success"]]
    md = (tmp_path / "r.md").read_text()
    assert "| oapf | cbf | 1 | all | 2 |" in md and "| orca | off | 1 | random-4 | 2 |" in md
    assert "Targets, oapf/cbf vs orca/off" in md and "| 1 | 2 | " in md
    assert "targets: oapf/cbf against orca/off" in out.stdout and (tmp_path / "plots" / "mc_min_separation.png").stat().st_size > 0
    # the same run twice, other --set values, and a file that is no bench mc output: one line each
    (tmp_path / "junk.json").write_text("[1, 2]")
    cut = json.loads((tmp_path / "a.json").read_text())
    del cut["runs"][0]["collisions"]
    (tmp_path / "cut.json").write_text(json.dumps(cut))
    for files, needle in (([tmp_path / "a.json", tmp_path / "a.json"], "both hold the run"),
                          ([tmp_path / "junk.json"], "is not a `swarm bench mc --json` file"),
                          ([tmp_path / "cut.json"], "is not a `swarm bench mc --json` file"),
                          ([tmp_path / "missing.json"], "cannot read it")):
        out = procs.run("bench", "mc-report", *map(str, files), timeout=60)
        assert out.returncode == 1 and needle in out.stdout and "Traceback" not in out.stdout, out.stdout
    other = json.loads((tmp_path / "b.json").read_text())
    other["grid"]["planner_sets"] = ["m_safe_m=0.8"]
    (tmp_path / "c.json").write_text(json.dumps(other))
    with pytest.raises(ConfigError, match="report runs of one parameter set at a time"):
        bench_mc.load_runs([tmp_path / "a.json", tmp_path / "c.json"])


def test_targets_pair_the_formation_over_layouts_that_have_one():
    # a circle swap has no formation edge: its share is None and must not end the report
    runs = [_rec("oapf", "cbf", 5, 0, form=None, scenario="circle-8"), _rec("orca", "off", 5, 0, form=None, scenario="circle-8"),
            _rec("oapf", "cbf", 5, 1, form=0.6), _rec("orca", "off", 5, 1, form=0.4)]
    row = bench_mc.targets(runs)[0]
    assert row["paired_layouts"] == 2 and row["formation_hold_share"] == {"a": 0.6, "b": 0.4}
    assert bench_mc.targets(runs[:2])[0]["formation_hold_share"] is None
