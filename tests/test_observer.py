"""The observer: pure helpers, security config, and real runs recorded with `--record` read back
with Rerun's RrdReader (entity paths and row counts for every UAV), a late observer that is
killed mid-run (the swarm's trajectories do not change), and no connection to any other host."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rr_chunk
from conftest import ROOT, free_port, wait_until

from swarm.analysis import metrics
from swarm.core import keys, security
from swarm.core.errors import ConfigError, ExitCode
from swarm.core.record import read_ticks
from swarm.observer import ObserveOptions
from swarm.observer.inbox import next_sample_t
from swarm.observer.rerun_env import RERUN_PRIVACY_ENV
from swarm.observer.scene import Observer, default_blueprint
from swarm.observer.sinks import rerun_executable, start_viewer
from swarm.observer.style import (
    RunInfo,
    camera_rotation,
    clamp_arrow,
    eye_for,
    ring,
    scene_bounds,
    summary_markdown,
)

N = 3
RUN_ARGS = ("--until-done", "--planner", "straight", "--safety", "off", "--scenario", "paper")
COLLIDED = ExitCode.NO_SUCCESS  # straight through the paper's obstacles: `swarm up` says so


# --- reading recordings -------------------------------------------------------------------

def read_rrd(path: Path) -> tuple[Counter, Counter, dict[str, set[str]], dict[str, list[int]]]:
    """(temporal rows, static rows, timelines, ticks) per entity path of the first recording."""
    rows, static, timelines, ticks = Counter(), Counter(), {}, {}
    for ch in rr_chunk.RrdReader(path).stream():
        if ch.is_static:
            static[ch.entity_path] += ch.num_rows
            continue
        rows[ch.entity_path] += ch.num_rows
        timelines.setdefault(ch.entity_path, set()).update(ch.timeline_names)
        batch = ch.to_record_batch()
        if "tick" in batch.schema.names:
            ticks.setdefault(ch.entity_path, []).extend(batch.column("tick").to_pylist())
    return rows, static, timelines, ticks


def text_rows(path: Path, entity: str, column: str) -> list[tuple[int, str]]:
    """(tick, text) of every temporal row of `entity`, in tick order."""
    out = []
    for ch in rr_chunk.RrdReader(path).stream():
        if ch.entity_path == entity and not ch.is_static:
            b = ch.to_record_batch()
            out += zip(b.column("tick").to_pylist(), (t[0] for t in b.column(column).to_pylist()))
    return sorted(out, key=lambda row: row[0])


def scalar_rows(path: Path, entity: str) -> dict[int, float]:
    """tick -> value of every temporal row of the Scalars `entity`."""
    out = {}
    for ch in rr_chunk.RrdReader(path).stream():
        if ch.entity_path == entity and not ch.is_static:
            b = ch.to_record_batch()
            column = next(name for name in b.schema.names if name.startswith("Scalars:"))
            out.update(zip(b.column("tick").to_pylist(), (v[0] for v in b.column(column).to_pylist())))
    return out


def event_rows(path: Path) -> list[tuple[int, str]]:
    return text_rows(path, "/events", "TextLog:text")


def verify_rrd(path: Path) -> subprocess.CompletedProcess:
    """`rerun rrd verify` (footer included) on `path`."""
    return subprocess.run([rerun_executable(), "rrd", "verify", str(path)], capture_output=True,
                          text=True, timeout=60, env={**os.environ, **RERUN_PRIVACY_ENV})


def picks(times: list[float], hz: float) -> int:
    """How many of `times` the observer's rate rule keeps (the first at or after each grid step)."""
    n, nxt = 0, -math.inf
    for t in times:
        if t + 1e-9 >= nxt:
            n += 1
            nxt = next_sample_t(t, hz)
    return n


def trajectories(run_dir: Path) -> dict[int, np.ndarray]:
    return metrics.trajectories(read_ticks(run_dir))


# --- pure helpers ---------------------------------------------------------------------------

def test_sample_grid_is_deterministic_and_capped():
    times = [k * 0.1 for k in range(231)]
    assert picks(times, 5.0) == 116  # every second tick at 10 Hz
    assert picks(times, 1.0) == 24
    assert next_sample_t(0.2, 5.0) == pytest.approx(0.4)


def test_arrows_are_clamped_and_camera_frame_is_rdf():
    assert np.hypot(*clamp_arrow((300.0, 400.0))[:2]) == pytest.approx(4.0)
    assert clamp_arrow((1.0, 0.5)) == (1.0, 0.5, 0.0)
    r = camera_rotation(math.pi / 2)  # looking north
    assert np.allclose(r.T @ r, np.eye(3))
    assert np.allclose(r[:, 2], [0, 1, 0]) and np.allclose(r[:, 0], [1, 0, 0]) and np.allclose(r[:, 1], [0, 0, -1])


def test_summary_says_setup_result_and_colours():
    info = RunInfo("r1", scenario="paper", n_obstacles=5, planner="oapf", ids=(0, 1),
                   meta={"planner": "tapf", "n": 2, "clock": "lockstep", "seed": 3,
                         "planner_sets": ["k_rep=300"], "world_sets": ["v_max_mps=1.5"]})
    text = summary_markdown(info)
    assert "running" in text and "tapf" in text and "`k_rep=300`, `v_max_mps=1.5`" in text
    assert "uav 0 blue, uav 1 orange" in text and "paper (5 obstacles)" in text and "safety" not in text
    info.result = {"tick": 240, "t_sim": 24.0, "arrived": (0, 1), "lost": (), "collisions": 0,
                   "min_separation_m": 2.5, "min_clearance_m": 1.25}
    assert "success at tick 240" in summary_markdown(info)
    info.result = {**info.result, "lost": (1,)}
    assert "failure" in summary_markdown(info)


def test_eye_frames_the_scene_from_above_and_south():
    bounds = scene_bounds([(0.0, 0.0), (45.0, 4.0)])
    assert bounds == (0.0, 0.0, 45.0, 4.0)
    eye, target = eye_for(bounds, 3.0)
    assert target == (22.5, 2.0, 0.0) and eye[1] < 0.0 and eye[2] > 3.0
    r = ring(1.0, 2.0, 3.0, 0.5)
    assert np.allclose(np.hypot(r[:, 0] - 1.0, r[:, 1] - 2.0), 0.5) and np.allclose(r[0], r[-1])


def test_options_need_a_sink():
    with pytest.raises(ConfigError, match="sink"):
        ObserveOptions(run="r")


def _views(node) -> list:
    """Every view under a blueprint container, depth first."""
    if hasattr(node, "kind"):
        return [v for child in node.contents for v in _views(child)]
    return [node]


def test_default_blueprint_shows_the_scene_each_camera_and_the_run_s_formation_range():
    eye = ((0.0, -20.0, 15.0), (20.0, 0.0, 0.0))
    bp = default_blueprint((0, 1, 2), eye, d_m=3.0)
    views = {v.name: v for v in _views(bp.root_container)}
    scene = views["swarm"]
    assert scene.origin == "/world"
    assert scene.contents == ["+ /world/**", *(f"- /world/uav/{i}/camera/**" for i in range(3))]
    for i in range(3):
        assert views[f"uav {i} depth"].contents == ["$origin/depth"]
        assert views[f"uav {i} classes"].contents == ["$origin/seg"]
        assert views[f"uav {i} depth"].origin == f"/world/uav/{i}/camera"
    formation = next(v for name, v in views.items() if name.startswith("formation error"))
    assert formation.contents == ["/metrics/formation_error_m", "/metrics/limits/formation_tolerance_m"]
    assert formation.properties["ScalarAxis"].range.as_arrow_array().to_pylist() == [[0.0, 3.0]]
    assert {"summary", "events"} <= set(views)
    # no UAVs yet: no camera views, the plots fill the right side; the default range is d = 4 m
    bare = {v.name: v for v in _views(default_blueprint(()).root_container)}
    assert not any("depth" in name for name in bare)
    bare_formation = next(v for name, v in bare.items() if name.startswith("formation error"))
    assert bare_formation.properties["ScalarAxis"].range.as_arrow_array().to_pylist() == [[0.0, metrics.D_M]]


# --- security (plain data) ------------------------------------------------------------------

def test_credentials_are_private_and_reused(tmp_path):
    files = security.ensure_credentials(tmp_path / "auth")
    cred = security.read_credentials(files.credentials(security.OBSERVER_USER))
    assert cred.user == "observer" and len(cred.password) >= 24 and "password" not in repr(cred)
    for p in (files.dictionary, files.credentials("swarm"), files.credentials("observer")):
        assert p.stat().st_mode & 0o777 == 0o600
    assert (tmp_path / "auth").stat().st_mode & 0o777 == 0o700
    again = security.ensure_credentials(tmp_path / "auth")
    assert security.read_credentials(again.credentials("observer")) == cred
    assert files.dictionary.read_text().splitlines() == [
        f"swarm:{security.read_credentials(files.credentials('swarm')).password}", f"observer:{cred.password}"]
    (tmp_path / "bad.cred").write_text("no colon here\n")
    with pytest.raises(ConfigError, match="user:password"):
        security.read_credentials(tmp_path / "bad.cred")


def test_access_control_lets_the_observer_read_only():
    acl = security.access_control()
    assert acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    policy = next(p for p in acl["policies"] if p["subjects"] == ["observer"])
    sent_by_observer = {m for rid in policy["rules"] for m in rules[rid]["messages"]
                        if "ingress" in rules[rid]["flows"]}
    assert not {"put", "delete", "declare_queryable", "reply"} & sent_by_observer
    token_rules = [rules[rid] for rid in policy["rules"]
                   if "liveliness_token" in rules[rid]["messages"] and "ingress" in rules[rid]["flows"]]
    assert [r["key_exprs"] for r in token_rules] == [["swarm/*/alive/observer/*"]]
    # samples reach an observer only on the lanes that drop for a slow reader
    received = [rules[rid] for rid in policy["rules"] if "put" in rules[rid]["messages"]]
    assert [r["flows"] for r in received] == [["egress"]]
    assert received[0]["key_exprs"] == [keys.pattern(t, "*") for t in keys.OBSERVER_TOPICS]
    keys_ = dict(security.router_json5(security.AuthFiles(Path("/a"), Path("/a/users.txt"))))
    assert json.loads(keys_["transport/auth/usrpwd/dictionary_file"]) == "/a/users.txt"


@pytest.mark.parametrize("ep, loop", [("tcp/127.0.0.1:7447", True), ("tcp/localhost:7447", True),
                                      ("tcp/[::1]:7447", True), ("tcp/0.0.0.0:7447", False),
                                      ("tls/10.0.0.2:7447", False), ("tcp/myhost:7447", False)])
def test_loopback_endpoints(ep, loop):
    assert security.is_loopback(ep) is loop


# --- real runs ---------------------------------------------------------------------------------

def up(procs, run_dir: Path, endpoint: str, *extra: str, n: int = N, run: str | None = None):
    args = ["up", "--n", str(n), *RUN_ARGS, "--run-dir", str(run_dir), "--listen", endpoint, *extra]
    if run:
        args += ["--run", run]
    out = procs.run(*args)
    assert out.returncode == COLLIDED, out.stdout[-3000:]
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """A run without any observer: the trajectories every other run must reproduce."""
    from conftest import Procs

    ps = Procs()
    try:
        d = tmp_path_factory.mktemp("reference")
        up(ps, d / "run", f"tcp/127.0.0.1:{free_port()}")
        return trajectories(d / "run")
    finally:
        ps.stop_all()


@pytest.mark.slow
def test_recorded_run_holds_every_uav(procs, endpoint, tmp_path, reference):
    """Recorded with the run's own spacing and tolerance (the straight planner ignores both)."""
    rrd = tmp_path / "run.rrd"
    out = up(procs, tmp_path / "run", endpoint, "--record", str(rrd), "--set", "d_m=3.5", "--set", "phi_tol_m=0.8")
    assert f"rerun {rrd.resolve()}" in out.stdout.replace("\n", ""), out.stdout[-2000:]  # how to open it
    ticks = read_ticks(tmp_path / "run")
    published = ticks[:-1]  # the last row is the final state, recorded but not published
    times = [r.t_sim for r in published]
    rows, static, timelines, tick_values = read_rrd(rrd)

    for i in range(N):
        base = f"/world/uav/{i}"
        assert rows[base] == rows[f"{base}/body"] == len(published), base  # one pose per published tick
        assert sorted(tick_values[base]) == [r.tick for r in published]  # stamped with the message's tick
        # debug travels on the info lane, which Zenoh may thin under load: at most one per tick
        assert 0 < rows[f"{base}/forces"] <= len(published)
        assert rows[f"{base}/camera/depth"] == rows[f"{base}/camera/seg"] == picks(times, 5.0)
        assert rows[f"{base}/trail"] == picks(times, 1.0) - 1  # a line needs two samples
        assert static[f"{base}/target"] == 1 and static[f"{base}/camera"] == 1  # slot, pinhole
        assert rows[f"/metrics/risk/{i}"] == rows[f"{base}/forces"]
        # the flight: tilt and wind on every state, the tracking error where the last command is here
        assert rows[f"/metrics/tilt_deg/{i}"] == rows[f"{base}/wind"] == len(published)
        assert 0 < rows[f"/metrics/tracking_error_mps/{i}"] <= len(published)
    for series in ("/metrics/min_separation_m", "/metrics/min_clearance_m", "/metrics/formation_error_m",
                   "/metrics/path_length_m", "/metrics/heading_changes", "/metrics/speed_mps",
                   "/metrics/limits/separation_m"):
        assert rows[series] == len(published), series
    # the formation figures are the run's: errors from d = 3.5 m over the edges eq 3 picks with phi = 0.8 m
    edges = metrics.design_edges([tuple(u.pos) for u in ticks[0].uav], 3.5, 0.8)
    assert len(edges) == 3  # the 4 m triangle of the paper's 3-UAV slots
    error = scalar_rows(rrd, "/metrics/formation_error_m")
    for r in published:
        pos = np.array([[u.pos for u in r.uav]])
        assert error[r.tick] == pytest.approx(np.abs(metrics.edge_lengths_m(pos, edges) - 3.5).max(), abs=1e-9)
    assert set(scalar_rows(rrd, "/metrics/limits/formation_tolerance_m").values()) == {0.8}
    assert static["/world/obstacles/cylinders"] == 1
    assert static["/world"] >= 2  # view coordinates, annotation context
    events = [e for r in ticks for e in r.events]
    assert any(e.kind == "collision" for e in events)  # straight through the paper's obstacles
    summaries = text_rows(rrd, "/summary", "TextDocument:text")
    assert len(summaries) == 2 and "**result:** running" in summaries[0][1]
    last = summaries[-1][1]  # from the run meta swarm up serves, and the world's final status
    assert "**result:** failure" in last and "**planner** straight" in last and f"**UAVs** {N}" in last, last
    logged = event_rows(rrd)
    assert logged[0][1].startswith("start: ")
    collisions = [(t, text) for t, text in logged if ": collision" in text]
    assert 0 < len(collisions) <= len([e for e in events if e.kind == "collision"])
    # a step's outcome is stamped with the tick it leads to: the record's row holding it, + 1
    in_record = {f"uav {e.uav_id}: collision ({e.detail}) @ {r.tick + 1}" for r in ticks for e in r.events
                 if e.kind == "collision"}
    for t, text in collisions:
        assert f"{text} @ {t}" in in_record
    # simulated time only: no wall-clock timeline anywhere
    assert set().union(*timelines.values()) == {"tick", "sim_time"}
    assert rr_chunk.RrdReader(rrd).blueprints(), "the default blueprint is in the file"
    # stopped by the supervisor at the end, the observer still finished its file and exited 0
    res = verify_rrd(rrd)
    assert res.returncode == 0, res.stdout + res.stderr
    assert not rrd.with_name(rrd.name + ".compacting").exists()
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert [p["exit_code"] for p in summary["processes"] if p["name"] == "observer"] == [0]
    # the observer changed nothing: same trajectories as without it
    traj = trajectories(tmp_path / "run")
    assert traj.keys() == reference.keys()
    for i in reference:
        np.testing.assert_array_equal(traj[i], reference[i])


@pytest.mark.slow
def test_late_observer_killed_mid_run_changes_nothing(procs, endpoint, tmp_path, reference):
    run = "late-kill"
    swarm = procs.swarm("up", "--n", str(N), *RUN_ARGS, "--run-dir", str(tmp_path / "run"),
                        "--listen", endpoint, "--run", run, log=tmp_path / "up.log")
    ticks_file = tmp_path / "run" / "ticks.jsonl"
    assert wait_until(lambda: ticks_file.exists() and len(ticks_file.read_text().splitlines()) >= 20, 120), \
        (tmp_path / "up.log").read_text()[-2000:]
    # as the README shows it: no --run and no --auth-file; it finds the run on the router and,
    # since the run is on this machine, its observer login
    obs = procs.start([sys.executable, "-m", "swarm", "observe", "--connect", endpoint, "--record",
                       str(tmp_path / "late.rrd")], log=tmp_path / "observer.log")
    assert wait_until(lambda: (tmp_path / "late.rrd").exists() and (tmp_path / "late.rrd").stat().st_size > 20_000,
                      60), (tmp_path / "observer.log").read_text()
    os.killpg(obs.pid, signal.SIGKILL)
    obs.wait(10)
    assert swarm.wait(240) == COLLIDED, (tmp_path / "up.log").read_text()[-3000:]
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["arrived"] == list(range(N))
    traj = trajectories(tmp_path / "run")
    for i in reference:
        np.testing.assert_array_equal(traj[i], reference[i])


@pytest.mark.slow
def test_a_stopped_observer_finishes_its_file(procs, endpoint, tmp_path):
    """Two observers started before the swarm: one gets SIGTERM while it still waits for the
    router; the other SIGINT once it holds part of the run, then SIGINT and SIGTERM every few
    ms until it exits (through its compaction). Each file passes `rerun rrd verify`, no
    `.compacting` file stays, and both exit 0. (Without --exit-with-run an observer outlives the
    run, so the signals never race with the run's end.)"""
    run = "stop-anytime"
    early, storm = tmp_path / "early.rrd", tmp_path / "storm.rrd"
    obs = {rrd: procs.start([sys.executable, "-m", "swarm", "observe", "--connect", endpoint, "--run", run,
                             "--record", str(rrd), "--wait", "120"], log=rrd.with_suffix(".log"))
           for rrd in (early, storm)}
    assert wait_until(early.exists, 60), early.with_suffix(".log").read_text()  # the sinks open first
    obs[early].send_signal(signal.SIGTERM)
    assert obs[early].wait(60) == 0, early.with_suffix(".log").read_text()
    # observers started before the run have no credentials yet: this run goes without
    swarm = procs.swarm("up", "--n", str(N), *RUN_ARGS, "--run-dir", str(tmp_path / "run"),
                        "--listen", endpoint, "--run", run, "--no-auth", log=tmp_path / "up.log")
    assert wait_until(lambda: storm.exists() and storm.stat().st_size > 100_000, 180), \
        storm.with_suffix(".log").read_text() + (tmp_path / "up.log").read_text()[-2000:]
    p = obs[storm]
    p.send_signal(signal.SIGINT)
    during_compaction = 0
    while p.poll() is None:
        during_compaction += storm.with_name(storm.name + ".compacting").exists()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                p.send_signal(sig)
            except ProcessLookupError:
                break
            wait_until(lambda: p.poll() is not None, 0.003, step_s=0.001)
    for rrd, proc in obs.items():
        assert proc.wait(30) == 0, rrd.with_suffix(".log").read_text()
        res = verify_rrd(rrd)
        assert res.returncode == 0, res.stdout + res.stderr
        assert not rrd.with_name(rrd.name + ".compacting").exists()
    assert during_compaction > 0, "no signal reached the observer while it compacted: the test missed its moment"
    rows = read_rrd(storm)[0]
    assert all(rows[f"/world/uav/{i}"] > 0 for i in range(N)), rows
    assert swarm.wait(240) == COLLIDED, (tmp_path / "up.log").read_text()[-3000:]


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("strace") is None, reason="strace is not installed")
def test_observer_connects_to_no_other_host(procs, endpoint, tmp_path):
    """Rerun's analytics are off and the SDK calls home nowhere: the only inet connections the
    observer (and its Rerun threads) open go to the router on loopback."""
    trace = tmp_path / "connect.trace"
    home = tmp_path / "home"
    home.mkdir()
    obs = procs.start(["strace", "-f", "-qq", "-e", "trace=connect", "-o", str(trace), sys.executable, "-m",
                       "swarm", "observe", "--connect", endpoint, "--run", "nohost", "--record", str(tmp_path / "x.rrd"),
                       "--serve", "--port", str(free_port()), "--exit-with-run", "--wait", "60"],
                      log=tmp_path / "observer.log", env={"HOME": str(home)})
    up(procs, tmp_path / "run", endpoint, "--no-auth", n=1, run="nohost")  # the observer came first: no login
    assert obs.wait(60) == 0, (tmp_path / "observer.log").read_text()
    inet = [ln for ln in trace.read_text().splitlines() if "AF_INET" in ln]
    port = endpoint.rsplit(":", 1)[1]
    assert inet, "strace saw no connection at all: the trace is broken"
    for ln in inet:
        assert 'inet_addr("127.0.0.1")' in ln or "::1" in ln, ln
        assert f"htons({port})" in ln, ln
    assert not list(home.rglob("*")), "Rerun wrote analytics state under HOME"


def test_observer_package_is_the_only_rerun_importer():
    code = ("import sys, swarm.cli, swarm.runtime.launch, swarm.core.security, swarm.core.bus; "
            "print('rerun' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_a_viewer_without_display_is_a_clear_error(monkeypatch):
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"):
        monkeypatch.delenv(var, raising=False)
    with pytest.raises(ConfigError, match="needs a display"):
        start_viewer(f"rerun+http://127.0.0.1:{free_port()}/proxy", "100MiB")


def test_a_taken_serve_port_is_a_clear_error(endpoint):
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(ConfigError, match="in use"):
            Observer(ObserveOptions(run="r", connect=(endpoint,), serve=True, serve_port=port), "r")
