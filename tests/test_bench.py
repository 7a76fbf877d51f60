"""The benchmarks run for real and write the figures they print (no timing assertions)."""

import json

import pytest


def test_bench_agent_writes_its_split(procs, tmp_path):
    out = procs.run("bench", "agent", "--frames", "30", "--json", str(tmp_path / "a.json"), timeout=120)
    assert out.returncode == 0, out.stdout
    r = json.loads((tmp_path / "a.json").read_text())
    for key in ("step_ms", "decode_ms", "perception_ms", "planning_ms"):
        assert r[key]["n"] == 30 and 0 < r[key]["p50"] <= r[key]["p99"]
    assert r["obstacles_in_memory_at_end"] >= 1  # the frames do show the paper's cylinders


@pytest.mark.slow
def test_bench_runtime_measures_a_real_run(procs, tmp_path):
    out = procs.run("bench", "runtime", "--n", "2", "--planner", "straight", "--scenario", "open",
                    "--json", str(tmp_path / "r.json"), timeout=240)
    assert out.returncode == 0, out.stdout
    r = json.loads((tmp_path / "r.json").read_text())
    assert r["success"] is True
    for key in ("render_ms_per_frame", "round_trip_ms", "zenoh_ping_ms", "tick_ms"):
        assert r[key]["n"] > 0 and r[key]["p50"] <= r[key]["p99"]
    assert r["round_trip_ms"]["n"] == 2 * r["ticks"]  # one command per UAV per tick
    assert r["real_time_factor"] > 0
