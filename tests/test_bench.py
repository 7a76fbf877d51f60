"""The benchmarks run for real and write the figures they print (no timing assertions)."""

import json
import re
import shutil
import subprocess
import sys

import pytest
from conftest import ROOT


def test_bench_agent_writes_its_split(procs, tmp_path):
    out = procs.run("bench", "agent", "--frames", "30", "--json", str(tmp_path / "a.json"), timeout=120)
    assert out.returncode == 0, out.stdout
    r = json.loads((tmp_path / "a.json").read_text())
    for key in ("step_ms", "decode_ms", "perception_ms", "planning_ms", "step_cpu_ms"):
        assert r[key]["n"] == 30 and 0 < r[key]["p50"] <= r[key]["p99"]
    assert r["obstacles_in_memory_at_end"] >= 1  # the frames do show the paper's cylinders


def test_bench_json_dash_puts_the_json_alone_on_stdout(procs):
    out = procs.run("bench", "agent", "--frames", "10", "--json", "-", timeout=120, stderr=subprocess.PIPE)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["frames"] == 10
    assert "swarm bench agent: oapf" in out.stderr  # the table, on stderr


def test_bench_frames_times_every_way_and_compares_the_ray_camera(procs, tmp_path):
    out = procs.run("bench", "frames", "--scenario", "paper", "--n", "3", "--rounds", "2",
                    "--json", str(tmp_path / "f.json"), timeout=120)
    assert out.returncode == 0, out.stdout
    r = json.loads((tmp_path / "f.json").read_text())
    assert len(r["ways"]) >= 5 and all(w["cpu_ms_per_frame"]["median"] > 0 for w in r["ways"].values())
    agree = r["rays_vs_render"]
    assert agree["pixels"] == 3 * 128 * 128 and 0 <= agree["seg_differs_px"] < agree["pixels"] / 10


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


@pytest.mark.slow
def test_bench_scale_writes_one_record_per_n_in_the_issue_schema(procs, tmp_path):
    out = procs.run("bench", "scale", "--n", "1,3", "--planner", "straight", "--json", str(tmp_path / "s.json"),
                    "--plots", str(tmp_path), timeout=300)
    assert out.returncode == 0, out.stdout
    r = json.loads((tmp_path / "s.json").read_text())
    assert [rec["n"] for rec in r["records"]] == [1, 3]
    for rec in r["records"]:
        assert rec["success"] is True and rec["ticks_counted"] > 0
        assert 0 < rec["tick_ms"]["p50"] <= rec["tick_ms"]["p99"] and rec["loop_rtf"] > 0
        assert 0 < rec["agent_cpu_ms_per_tick"]["mean"] <= rec["agent_cpu_ms_per_tick"]["max"]
        # the main thread is a part of its process: sampled at the same moments, never more
        assert 0 < rec["agent_main_thread_cpu_ms_per_tick"]["mean"] <= rec["agent_cpu_ms_per_tick"]["mean"]
        for key in ("router_cpu_ms_per_tick", "world_cpu_ms_per_tick", "render_cpu_ms_per_tick"):
            assert rec[key] > 0, key
        parts = (rec["n"] * rec["agent_cpu_ms_per_tick"]["mean"] + rec["router_cpu_ms_per_tick"]
                 + rec["supervisor_cpu_ms_per_tick"] + rec["world_cpu_ms_per_tick"] + rec["render_cpu_ms_per_tick"])
        assert rec["all_cpu_ms_per_tick"] == pytest.approx(parts)
        # no loop runs faster than its processes' CPU allows on the cores there are
        assert rec["loop_rtf"] <= rec["loop_rtf_bound"] * 1.1  # 0.25 s sampling: a little slack
        assert 0 < rec["agent_rss_mb"]["max"] < 1000
    # fan-in: an agent hears every other UAV in reach, never itself
    assert r["records"][0]["nbr_msgs_per_agent_per_tick"] == {"mean": 0.0, "max": 0.0}
    assert 0 < r["records"][1]["nbr_msgs_per_agent_per_tick"]["max"] <= 2.0
    assert (tmp_path / "scale.png").stat().st_size > 1000


def test_bench_scale_refuses_a_bad_size_list(procs):
    out = procs.run("bench", "scale", "--n", "5,x", timeout=60)
    assert out.returncode == 1 and "error: --n 'x' is not an integer" in out.stdout and "Traceback" not in out.stdout


def _bench_codec(*args):
    return subprocess.run([sys.executable, "-m", "tools.bench_codec", "--rounds", "2", "--batch-ms", "1", *args],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)


def test_bench_codec_pairs_two_codecs_and_writes_every_figure(procs, tmp_path):
    out = procs.run("bench", "codec", "--rounds", "2", "--batch-ms", "1", "--against",
                    str(ROOT / "swarm" / "core" / "codec.py"), "--json", str(tmp_path / "c.json"), timeout=120)
    assert out.returncode == 0, out.stdout
    r = json.loads((tmp_path / "c.json").read_text())
    assert r["sizes_bytes"]["Camera"] > 2 * 128 * 128 * 2  # the frame's two 128 x 128 uint16 arrays
    for kind in ("Tick", "UavState", "Camera", "NeighbourState", "Command"):
        for op in ("encode", "decode"):
            fig = r["figures"][f"{kind} {op}"]
            assert len(fig["A_us"]) == len(fig["B_us"]) == len(fig["ratios"]) == 2 and fig["B_median_us"] > 0


def test_bench_codec_refuses_a_codec_that_writes_other_bytes(tmp_path):
    other = tmp_path / "other_codec.py"
    other.write_text("from swarm.core.codec import decode, encode as _encode\n\n\n"
                     "def encode(msg):\n    return _encode(msg) + b'\\x00'\n")
    out = _bench_codec("--against", str(other))
    assert out.returncode != 0 and "the two codecs write different bytes for Tick" in out.stderr


@pytest.mark.slow
def test_perf_agent_profiles_a_live_agent_or_says_perf_is_missing(procs):
    p = procs.start([sys.executable, "-m", "tools.perf_agent", "--n", "1", "--seconds", "2"], stderr=subprocess.PIPE)
    out, err = p.communicate(timeout=240)
    if shutil.which("perf") is None:
        assert p.returncode == 1 and err.decode().strip() == "error: perf is not installed (Debian: apt install linux-perf)"
        return
    text = out.decode()
    assert p.returncode == 0, err.decode()[-2000:]
    shares = [float(m) for m in re.findall(r"^\s+([\d.]+)\s+\S", text, re.M)]
    assert "libpython" in text and "zenoh" in text and shares  # the interpreter and the transport, sampled
    assert all(0 <= v <= 100 for v in shares)
    gc = float(re.search(r"collector .*: ([\d.]+)$", text, re.M).group(1))
    assert 0 <= gc <= 100


@pytest.mark.slow
def test_zenoh_floor_measures_every_way_of_receiving_and_the_idle_subscriptions(procs):
    p = procs.start([sys.executable, "-m", "tools.zenoh_floor", "--nbr", "2", "--ticks", "40", "--rounds", "1",
                     "--modes", "pull,bundled,ping", "--idle-subs", "0,3"])
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out.decode()[-2000:]
    rows = [json.loads(line) for line in out.decode().splitlines() if line.startswith("{")]
    # every mode, with either runtime, with and without the idle subscriptions: 3 x 2 x 2
    assert sorted((r["mode"], r["one_worker"], r["idle_subs"]) for r in rows) == sorted(
        (m, w, k) for m in ("pull", "bundled", "ping") for w in (False, True) for k in (0, 3))
    for r in rows:  # the world's three samples and two neighbour states, the three as one, or a ping
        assert r["samples_per_tick"] == {"pull": 3 + 2, "bundled": 1 + 2, "ping": 1}[r["mode"]]
        assert r["cpu_ms_per_tick"] > 0 and 0 < r["rtt_ms_p50"] <= r["rtt_ms_p99"]
