"""A test that looks: a real run recorded with `--record`, opened in Rerun's own headless viewer
with the observer's default blueprint, the time set to mid-run, screenshots of the 3-D view and
of one camera, and assertions on their pixels.

Without a GPU the viewer draws with a software Vulkan driver (Debian: mesa-vulkan-drivers and
libvulkan1); where no viewer can start the test is skipped with the viewer's reason.
`SWARM_DOCS_IMG=1` also writes the screenshots to docs/img/observer_*.png (docs/observer.md).
"""

from __future__ import annotations

import os
import sys
import time

import cv2
import numpy as np
import pytest
import rerun as rr
from conftest import ROOT, free_port, wait_until

from swarm.observer.rerun_env import RERUN_PRIVACY_ENV
from swarm.observer.sinks import rerun_executable
from swarm.observer.style import OBSTACLE_COLOUR, uav_colour

N = 3
WINDOW = "1920x1080"


def colour_mask(img_bgr: np.ndarray, rgb: tuple[int, int, int], tol: int = 25) -> np.ndarray:
    """Pixels within `tol` of `rgb` in every channel."""
    target = np.array(rgb[::-1], dtype=np.int16)
    return (np.abs(img_bgr[..., :3].astype(np.int16) - target) <= tol).all(axis=-1)


def foreign_colour_fraction(img_bgr: np.ndarray, known_rgb: list[tuple[int, int, int]], tol: int = 45) -> float:
    """Share of strongly coloured pixels (max - min channel > 90) near none of `known_rgb`: what
    a depth image drawn as a rainbow point cloud fills."""
    c = img_bgr[..., :3].astype(np.int16)
    strong = (c.max(axis=-1) - c.min(axis=-1)) > 90
    known = np.zeros(strong.shape, dtype=bool)
    for rgb in known_rgb:
        known |= colour_mask(img_bgr, rgb, tol)
    return float((strong & ~known).mean())


def spread(mask: np.ndarray) -> tuple[float, float]:
    """Width and height (5th to 95th percentile) of the pixels in `mask`, as shares of the image."""
    ys, xs = np.nonzero(mask)
    return (float(np.percentile(xs, 95) - np.percentile(xs, 5)) / mask.shape[1],
            float(np.percentile(ys, 95) - np.percentile(ys, 5)) / mask.shape[0])


def decode(png: bytes) -> np.ndarray:
    img = cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR)
    assert img is not None and img.size, "the viewer returned no image"
    return img


@pytest.fixture
def viewer(procs, tmp_path):
    """A headless Rerun viewer in its own process group (stopped by `procs`), or a skip."""
    port = free_port()
    log = tmp_path / "viewer.log"
    p = procs.start([rerun_executable(), "--headless", "--hide-welcome-screen", "--window-size", WINDOW,
                     "--port", str(port), "--bind", "127.0.0.1", "--memory-limit", "1GiB"], log=log,
                    env=RERUN_PRIVACY_ENV)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    client = None

    def ready() -> bool:
        nonlocal client
        if p.poll() is not None:
            return True
        try:
            client = rr.Viewer.connect(url)
            client.get_state()
            return True
        except (ConnectionError, RuntimeError):
            client = None
            return False

    wait_until(ready, 60, step_s=0.3)
    if p.poll() is not None or client is None:
        text = log.read_text(errors="replace")
        reason = next((ln for ln in text.splitlines() if "adapter" in ln or "rror" in ln), text[-200:])
        pytest.skip(f"the Rerun viewer cannot start here: {reason.strip()[:200]}")
    yield client


@pytest.mark.slow
def test_the_default_view_is_readable(procs, endpoint, tmp_path, viewer):
    rrd = tmp_path / "run.rrd"
    out = procs.run("up", "--n", str(N), "--until-done", "--scenario", "paper", "--run-dir", str(tmp_path / "run"),
                    "--listen", endpoint, "--record", str(rrd))
    assert out.returncode == 0, out.stdout[-3000:]

    t0 = time.monotonic()
    viewer.open(str(rrd))
    assert wait_until(lambda: (st := viewer.get_state()).recordings and not st.loading
                      and any(t.name == "sim_time" for t in st.recordings[0].timelines), 60)
    state = viewer.get_state()
    sim = next(t for t in state.recordings[0].timelines if t.name == "sim_time")
    mid_s = (sim.start + sim.end) / 2 / 1e9
    viewer.set_time("sim_time", duration=mid_s, play_state="paused")
    views = {v.name: v for v in state.views}
    assert {"swarm", "uav 0 depth", "uav 0 classes", "summary", "events"} <= set(views), sorted(views)
    assert not views["swarm"].reports, views["swarm"].reports  # nothing it fails to draw

    # chunks load on demand after the index: shoot until two shots in a row agree
    previous = b""
    for _ in range(20):
        shot = viewer.take_screenshot()
        if shot == previous:
            break
        previous = shot
        time.sleep(0.5)
    shots = {"observer_default.png": shot,
             "observer_3d.png": viewer.take_screenshot(views["swarm"].view_id),
             "observer_camera_classes.png": viewer.take_screenshot(views["uav 0 classes"].view_id),
             "observer_camera_depth.png": viewer.take_screenshot(views["uav 0 depth"].view_id)}
    print(f"viewer: loaded and shot in {time.monotonic() - t0:.1f} s at sim_time {mid_s:.1f} s")
    folder = ROOT / "docs" / "img" if os.environ.get("SWARM_DOCS_IMG") == "1" else tmp_path
    for name, png in shots.items():
        (folder / name).write_bytes(png)

    world = decode(shots["observer_3d.png"])
    h, w = world.shape[:2]
    assert w > 600 and h > 300, world.shape  # the 3-D view has most of the window
    centres = []
    for i in range(N):
        ys, xs = np.nonzero(colour_mask(world, uav_colour(i)))
        assert len(xs) > 40, f"uav {i}'s colour {uav_colour(i)} is not in the 3-D view"
        centres.append((float(np.median(xs)), float(np.median(ys))))
    for a in range(N):
        for b in range(a):
            assert np.hypot(centres[a][0] - centres[b][0], centres[a][1] - centres[b][1]) > 10, centres
    # framed on the scenario: the obstacles spread over the view (the old default eye, far back,
    # gave 0.19 x 0.09; this one about 0.31 x 0.27)
    width, height = spread(colour_mask(world, OBSTACLE_COLOUR, tol=40))
    assert width > 0.22 and height > 0.15, (width, height)
    # no rainbow: strong colours other than the UAVs', the obstacles' and the force arrows' are
    # rare (0.010 of the old view, with the depth clouds in it; about 0.0014 here)
    known = [uav_colour(i) for i in range(N)] + [OBSTACLE_COLOUR, (255, 200, 0),
                                                 (40, 160, 40), (220, 50, 50), (60, 120, 230)]
    foreign = foreign_colour_fraction(world, known)
    assert foreign < 0.004, f"{foreign:.4f} of the 3-D view in colours no entity has (depth point clouds?)"

    classes = decode(shots["observer_camera_classes.png"])  # the old tile, tinted by depth: 0.0
    assert colour_mask(classes, OBSTACLE_COLOUR, tol=12).mean() > 0.03, \
        "the segmentation tile does not show the obstacle class colour"
    depth = decode(shots["observer_camera_depth.png"])
    assert colour_mask(depth, OBSTACLE_COLOUR, tol=12).mean() < 0.01  # depth has its own colormap


@pytest.mark.slow
def test_a_viewer_that_connects_before_the_run_waits_for_it(procs, endpoint, tmp_path, viewer):
    """`swarm observe --serve` started before the swarm serves at once: a viewer connected then
    holds the run's recording once the run has flown."""
    port = free_port()
    log = tmp_path / "observer.log"
    obs = procs.start([sys.executable, "-m", "swarm", "observe", "--connect", endpoint, "--run", "early",
                       "--serve", "--port", str(port), "--exit-with-run", "--wait", "120"], log=log)
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    assert wait_until(lambda: f"rerun {url}" in log.read_text() or obs.poll() is not None, 60), log.read_text()
    viewer.open(url)  # no router, no world yet
    out = procs.run("up", "--n", "1", "--until-done", "--run", "early", "--run-dir", str(tmp_path / "run"),
                    "--listen", endpoint, "--no-auth")  # the viewer's observer came first: no login
    assert out.returncode == 0, out.stdout[-3000:]
    assert obs.wait(60) == 0, log.read_text()

    def holds_the_run() -> bool:
        recs = [r for r in viewer.get_state().recordings if r.store_id.endswith(":early")]
        return any(t.name == "tick" and t.end and t.end > 100 for r in recs for t in r.timelines)

    assert wait_until(holds_the_run, 30), viewer.get_state().recordings
