"""`swarm bench frames`: the CPU cost of one UAV camera frame (128 x 128), each way of drawing it.

A real scenario world of n UAVs, every UAV flown `advance_s` straight towards its goal (at
v_max, stopping there; 0: the start poses), then every UAV's frame drawn once per round by each
way in turn, the order rotated every round (A B C, B C A, ...), so a load that changes during
the run weighs on every way alike. Per way: the process CPU time per frame (time.process_time,
so the threads of a threaded ray cast count), median and minimum over the rounds, and the ratio
of the medians to `render`'s with every body drawn (the code before culling). The ray camera's
frames are also compared with `render`'s, pixel by pixel.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from swarm.core import scenario as scenarios
from swarm.core.config import WorldParams
from swarm.core.provenance import provenance
from swarm.core.record import write_json
from world.frame_variants import MASK_OBJECT_AND_LINK, NO_MASK, camera_image, ray_frame
from world.kinematics import Kin
from world.sim import WorldSim

BASE = "render, every body drawn"


def _advance(sc: scenarios.Scenario, wp: WorldParams, advance_s: float) -> list[Kin]:
    """Each UAV `advance_s` along the straight line to its goal at v_max, facing it."""
    out = []
    for (x0, y0), (x1, y1) in zip(sc.starts_xy, sc.targets_xy):
        yaw = math.atan2(y1 - y0, x1 - x0)
        run_m = min(math.hypot(x1 - x0, y1 - y0), wp.v_max_mps * advance_s)
        out.append(Kin((x0 + run_m * math.cos(yaw), y0 + run_m * math.sin(yaw)), (0.0, 0.0), yaw))
    return out


def _ways(culled: WorldSim, full: WorldSim) -> dict[str, Callable[[int], object]]:
    return {
        "render (bodies out of view hidden)": culled.render,
        BASE: full.render,
        "getCameraImage alone, every body drawn": lambda i: camera_image(full, i),
        "getCameraImage, lighting off (ambient 1, diffuse 0, specular 0)": lambda i: camera_image(
            full, i, lightAmbientCoeff=1.0, lightDiffuseCoeff=0.0, lightSpecularCoeff=0.0),
        "getCameraImage, flags ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX": lambda i: camera_image(
            full, i, flags=MASK_OBJECT_AND_LINK),
        "getCameraImage, flags ER_NO_SEGMENTATION_MASK (no mask: unusable)": lambda i: camera_image(
            full, i, flags=NO_MASK),
        "getCameraImage, shadow 1": lambda i: camera_image(full, i, shadow=1),
        "rayTestBatch, numThreads 1": lambda i: ray_frame(full, i, threads=1),
        "rayTestBatch, numThreads 0 (Bullet decides)": lambda i: ray_frame(full, i, threads=0),
    }


def _ray_agreement(sim: WorldSim) -> dict:
    """How the ray camera's frames differ from `render`'s, over every UAV's frame."""
    seg_differs = depth_px = 0
    depth_err_mm: list[np.ndarray] = []
    for i in sim.uav_ids:
        f = sim.render(i)
        depth_mm, seg = ray_frame(sim, i)
        seg_differs += int(np.count_nonzero(seg != f.seg))
        both = (seg == f.seg) & (depth_mm > 0) & (f.depth_mm > 0)
        depth_px += int(np.count_nonzero(both))
        depth_err_mm.append(np.abs(depth_mm[both].astype(np.int64) - f.depth_mm[both]))
    err = np.concatenate(depth_err_mm) if depth_err_mm else np.zeros(0)
    return {"pixels": len(sim.uav_ids) * sim._w * sim._h, "seg_differs_px": seg_differs,
            "depth_compared_px": depth_px,
            "depth_abs_diff_mm": {"p50": float(np.median(err)) if err.size else None,
                                  "p99": float(np.percentile(err, 99)) if err.size else None,
                                  "max": float(err.max()) if err.size else None}}


def run(json_path: Path | None, scenario: str = "open", n: int = 50, rounds: int = 5,
        advance_s: float = 0.0) -> dict:
    console = Console()
    sc = scenarios.load(scenario, n)
    wp = WorldParams()
    with WorldSim(sc, wp) as culled, WorldSim(sc, wp, cull=False) as full:
        for sim in (culled, full):
            for i, kin in enumerate(_advance(sc, wp, advance_s)):
                sim.set_kin(i, kin)
        ways = _ways(culled, full)
        names = list(ways)
        cpu_ms: dict[str, list[float]] = {name: [] for name in names}
        for r in range(rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:
                t0 = time.process_time()
                for i in culled.uav_ids:
                    ways[name](i)
                cpu_ms[name].append((time.process_time() - t0) * 1e3 / sc.n)
        agreement = _ray_agreement(full)
    base = float(np.median(cpu_ms[BASE]))
    res = {"scenario": scenario, "n": sc.n, "rounds": rounds, "advance_s": advance_s,
           "width_px": wp.cam_width_px, "height_px": wp.cam_height_px,
           "ways": {name: {"cpu_ms_per_frame": {"median": float(np.median(v)), "min": float(np.min(v))},
                           "vs_base": float(np.median(v)) / base} for name, v in cpu_ms.items()},
           "rays_vs_render": agreement}
    t = Table(title=f"swarm bench frames: {scenario}, n = {sc.n}, {wp.cam_width_px} x {wp.cam_height_px}, "
                    f"poses {advance_s:g} s into the flight, {rounds} rounds")
    t.add_column("way")
    t.add_column("CPU/frame median [ms]", justify="right")
    t.add_column("min [ms]", justify="right")
    t.add_column(f"vs {BASE}", justify="right")
    for name, w in res["ways"].items():
        t.add_row(name, f"{w['cpu_ms_per_frame']['median']:.3f}", f"{w['cpu_ms_per_frame']['min']:.3f}",
                  f"{w['vs_base']:.2f}")
    console.print(t)
    d = agreement["depth_abs_diff_mm"]
    console.print(f"ray camera against render: {agreement['seg_differs_px']} of {agreement['pixels']} pixels "
                  f"have another label; where both hit the same body, |depth difference| p50 {d['p50']} mm, "
                  f"p99 {d['p99']} mm, max {d['max']} mm")
    if json_path is not None:
        write_json(json_path, {**res, "provenance": provenance()})
    return res
