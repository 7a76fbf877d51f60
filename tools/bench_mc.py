"""`swarm bench mc`: Monte Carlo over seeded layouts, planners, safety modes and swarm sizes.

The cross product planners x safety x n x scenarios x seeds runs through the in-process
evaluator (swarm.runtime.evaluator: the world model, perception, planners and filter of the distributed
system) on a local process pool, or on a Dask cluster (`dask_address`, the optional extra
`[cluster]`). Every run's metrics are swarm.analysis.metrics.summarise of its record, as in summary.json.

A scenario without a seeded layout (paper, open, a TOML file) is the same for every seed, so it
runs once per (planner, safety, n), with the first seed. Runs with the same seed share a layout
across planners, safety modes and n (ALGORITHM.md's protocol).
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import multiprocessing
import os
import re
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from agents.plugins import check_filter, check_planner, params_type
from swarm.core import scenario as scenarios
from swarm.core.config import set_name
from swarm.core.errors import ConfigError, SwarmError
from swarm.core.flight import flight
from swarm.core.provenance import provenance
from swarm.core.record import write_json
from swarm.runtime.evaluator import evaluate, options

RUN_FIELDS = ("planner", "safety", "n", "scenario", "seed", "dynamics", "wind", "noise", "success", "arrived",
              "collisions", "min_separation_m", "min_clearance_m", "path_length_m", "heading_changes",
              "formation_hold_share", "filter_interventions", "filter_infeasible", "filter_backup",
              "tracking_error_mps", "tilt_max_deg", "estimate_error_m", "sim_time_s", "wall_time_s")
CONDITION_KEYS = ("dynamics", "wind", "noise")
CELL_KEYS = ("planner", "safety", "n", "scenario", *CONDITION_KEYS)
OLD_RECORD = {"dynamics": "kinematic", "wind": "calm", "noise": "off"}  # what records without them flew


@dataclass(frozen=True)
class Task:
    planner: str
    safety: str
    n: int
    scenario: str  # the reference given: a name, random-K or a TOML path
    seed: int
    planner_sets: tuple[str, ...] = ()
    world_sets: tuple[str, ...] = ()
    dynamics: str = "kinematic"
    wind: str = "calm"
    noise: str = "off"
    vehicle: str = "x500"


def grid(planners: list[str], safety: list[str], ns: list[int], scenario_refs: list[str], seeds: range,
         planner_sets: tuple[str, ...] = (), world_sets: tuple[str, ...] = (),
         dynamics: list[str] = ("kinematic",), winds: list[str] = ("calm",), noises: list[str] = ("off",),
         vehicle: str = "x500") -> list[Task]:
    """The cross product, in this order (dynamics, wind, noise, planner, safety, n, scenario, seed);
    a scenario without a seeded layout gets the first seed only. Every name is checked first."""
    for p in planners:
        check_planner(p)
    for s in safety:
        check_filter(s)
    for ref in scenario_refs:  # a broken scenario fails here, before any run starts
        scenarios.load(ref, max(ns), seeds[0])
    for d in dynamics:  # and so does a flight that cannot fly
        for w in winds:
            for nz in noises:
                flight(d, vehicle, w, nz, 0)
    mine = {p: tuple(item for item in planner_sets if set_name(item) in params_type(p).__dataclass_fields__)
            for p in planners}  # each planner gets the --set of its own parameters
    return [Task(p, s, n, ref, seed, mine[p], world_sets, d, w, nz, vehicle)
            for d in dynamics for w in winds for nz in noises
            for p in planners for s in safety for n in ns for ref in scenario_refs
            for seed in (seeds if scenarios.seeded(ref) else seeds[:1])]


def run_task(task: Task) -> dict:
    """One run through the in-process evaluator; its record under RUN_FIELDS."""
    t0 = time.perf_counter()
    sc = scenarios.load(task.scenario, task.n, task.seed)
    fl = flight(task.dynamics, task.vehicle, task.wind, task.noise, task.seed, sc.altitude_m)
    ev = evaluate(sc, options(sc, planner=task.planner, safety=task.safety, fl=fl,
                              planner_sets=task.planner_sets, world_sets=task.world_sets))
    s = ev.summary
    rec = {"planner": task.planner, "safety": task.safety, "n": task.n, "scenario": task.scenario,
           "seed": task.seed, "dynamics": task.dynamics, "wind": task.wind, "noise": task.noise,
           **{k: s[k] for k in RUN_FIELDS[8:-1]}}
    rec["path_length_m"] = {k: s["path_length_m"][k] for k in ("total", "per_uav")}
    rec["heading_changes"] = {k: s["heading_changes"][k] for k in ("total", "per_uav")}
    rec["filter_interventions"] = s["filter_interventions"]["total"]
    rec["filter_infeasible"] = s["filter_infeasible"]["total"]
    rec["filter_backup"] = s["filter_backup"]["total"]
    rec["wall_time_s"] = time.perf_counter() - t0
    return rec


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def _mean(values: list[float]) -> float | None:
    return statistics.fmean(values) if values else None


def cell_summary(runs: list[dict]) -> dict:
    """Aggregates of one (planner, safety, n, scenario) cell. Path and heading changes per UAV
    are over the runs in which every UAV arrived (a swarm stopped short flies less)."""
    first = runs[0]
    n = first["n"]
    collided = [r for r in runs if r["collisions"]["obstacle"] or r["collisions"]["uav"]]
    seps = [r["min_separation_m"] for r in runs if r["min_separation_m"] is not None]
    clears = [r["min_clearance_m"] for r in runs if r["min_clearance_m"] is not None]
    arrived = [r for r in runs if len(r["arrived"]) == n]
    forms = [r["formation_hold_share"] for r in runs if r["formation_hold_share"] is not None]
    return {
        **{k: first[k] for k in CELL_KEYS},
        "runs": len(runs),
        "success": sum(r["success"] for r in runs),
        "all_arrived": len(arrived),
        "collision_runs": len(collided),
        "obstacle_collision_runs": sum(bool(r["collisions"]["obstacle"]) for r in runs),
        "uav_collision_runs": sum(bool(r["collisions"]["uav"]) for r in runs),
        "min_separation_m": {"median": _median(seps), "min": min(seps, default=None)},
        "min_clearance_m": {"median": _median(clears), "min": min(clears, default=None)},
        "path_per_uav_m": {"mean": _mean([r["path_length_m"]["total"] / n for r in arrived]),
                           "median": _median([r["path_length_m"]["total"] / n for r in arrived])},
        "heading_changes_per_uav": {"mean": _mean([r["heading_changes"]["total"] / n for r in arrived]),
                                    "median": _median([r["heading_changes"]["total"] / n for r in arrived])},
        "formation_hold_share": {"mean": _mean(forms), "median": _median(forms)},
        "filter_interventions": {"total": sum(r["filter_interventions"] for r in runs),
                                 "median_per_run": _median([r["filter_interventions"] for r in runs])},
        "filter_infeasible": {"total": sum(r["filter_infeasible"] for r in runs),
                              "runs": sum(r["filter_infeasible"] > 0 for r in runs)},
        "filter_backup": {"runs": sum(r.get("filter_backup", 0) > 0 for r in runs)},
        "tracking_error_p99_mps": {"median": _median([r["tracking_error_mps"]["p99"] for r in runs
                                                      if r.get("tracking_error_mps", {}).get("p99") is not None])},
        "tilt_max_deg": max((r["tilt_max_deg"] for r in runs if r.get("tilt_max_deg") is not None), default=None),
        "estimate_error_p99_m": {"median": _median([r["estimate_error_m"]["p99"] for r in runs
                                                    if r.get("estimate_error_m", {}).get("p99") is not None])},
        "wall_time_s": {"median": _median([r["wall_time_s"] for r in runs])},
    }


def cells(runs: list[dict], tasks: list[Task]) -> list[dict]:
    order: dict[tuple, list[dict]] = {}
    for t in tasks:
        order.setdefault((t.planner, t.safety, t.n, t.scenario, t.dynamics, t.wind, t.noise), [])
    for r in runs:
        order[tuple(r[k] for k in CELL_KEYS)].append(r)
    return [cell_summary(rs) for rs in order.values() if rs]


def _execute(tasks: list[Task], workers: int, dask_address: str | None, on_done) -> list[dict]:
    """Run every task; `on_done(record)` after each. Results in task order."""
    results: dict[int, dict] = {}
    if dask_address is not None:
        try:
            from distributed import Client, as_completed
        except ImportError:
            raise ConfigError("--dask needs dask.distributed: pip install 'uav-swarm-runtime[cluster]'") from None
        try:
            client = Client(dask_address, timeout=30)
        except OSError as exc:
            raise SwarmError(f"--dask {dask_address}: no Dask scheduler answered ({exc}); "
                             "start one (dask scheduler) or check the address") from None
        with client:
            futures = client.map(run_task, tasks, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            for fut in as_completed(futures):
                rec = fut.result()
                results[index[fut.key]] = rec
                on_done(rec)
    else:
        ctx = multiprocessing.get_context("spawn")  # no fork of a process holding PyBullet or Zenoh
        with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            futures = {pool.submit(run_task, t): i for i, t in enumerate(tasks)}
            for fut in cf.as_completed(futures):
                rec = fut.result()
                results[futures[fut]] = rec
                on_done(rec)
    return [results[i] for i in range(len(tasks))]


def pooled(runs: list[dict]) -> list[dict]:
    """cell_summary per (planner, safety, n) over every scenario (scenario "all")."""
    return [{**cell_summary(rs), "scenario": "all"} for rs in _group(runs, ("planner", "safety", "n", *CONDITION_KEYS))]


def _all_arrived(r: dict) -> bool:
    return len(r["arrived"]) == r["n"]


def paired(runs: list[dict], a: tuple[str, str], b: tuple[str, str], n: int) -> dict:
    """Method a = (planner, safety) against b on the layouts (scenario, seed) where both brought
    every one of n UAVs to its slot: mean path per UAV and mean formation hold share of each."""
    def by_layout(method):
        return {(r["scenario"], r["seed"]): r for r in runs
                if (r["planner"], r["safety"]) == method and r["n"] == n and _all_arrived(r)}
    ra, rb = by_layout(a), by_layout(b)
    both = sorted(set(ra) & set(rb))
    out = {"a": list(a), "b": list(b), "n": n, "layouts": len(both), "path_per_uav_m": None,
           "formation_hold_share": None}
    if both:
        pa = statistics.fmean(ra[k]["path_length_m"]["total"] / n for k in both)
        pb = statistics.fmean(rb[k]["path_length_m"]["total"] / n for k in both)
        out["path_per_uav_m"] = {"a": pa, "b": pb, "change": pa / pb - 1.0}
        # a layout whose slots have no formation edge (eq 3) has no share: pair over the others
        shared = [k for k in both if ra[k]["formation_hold_share"] is not None
                  and rb[k]["formation_hold_share"] is not None]
        if n > 1 and shared:
            out["formation_hold_share"] = {"a": statistics.fmean(ra[k]["formation_hold_share"] for k in shared),
                                           "b": statistics.fmean(rb[k]["formation_hold_share"] for k in shared)}
    return out


PATH_TARGET = 0.05  # issue 9: O-APF with the filter flies within 5 % of ORCA's path per UAV


def targets(runs: list[dict], method: tuple[str, str] = ("oapf", "cbf"),
            baseline: tuple[str, str] = ("orca", "off")) -> list[dict]:
    """Issue 9's targets per n, of `method` against `baseline` on the same layouts: no run of
    `method` with a collision, success at least the baseline's, path per UAV within PATH_TARGET,
    formation hold share at least the baseline's (n > 1). Only layouts both methods ran count;
    a target that no layout can judge (no paired layout, or one UAV's formation) is None."""
    rows = []
    def cond_of(r: dict) -> tuple:
        return tuple(r.get(k, OLD_RECORD[k]) for k in CONDITION_KEYS)

    for cond in sorted({cond_of(r) for r in runs}):
        sub = [r for r in runs if cond_of(r) == cond]
        rows += [{**row, "condition": "/".join(cond)} for row in _targets_of(sub, method, baseline)]
    return rows


def _targets_of(runs: list[dict], method: tuple[str, str], baseline: tuple[str, str]) -> list[dict]:
    """targets() of runs under one (dynamics, wind, noise)."""
    rows = []
    for n in sorted({r["n"] for r in runs}):
        ma = {(r["scenario"], r["seed"]): r for r in runs if (r["planner"], r["safety"]) == method and r["n"] == n}
        mb = {(r["scenario"], r["seed"]): r for r in runs if (r["planner"], r["safety"]) == baseline and r["n"] == n}
        common = set(ma) & set(mb)
        if not common:
            continue
        pair = paired(runs, method, baseline, n)  # its layouts are within `common`
        collided = sum(bool(ma[k]["collisions"]["obstacle"] or ma[k]["collisions"]["uav"]) for k in common)
        success = (sum(ma[k]["success"] for k in common), sum(mb[k]["success"] for k in common))
        path, form = pair["path_per_uav_m"], pair["formation_hold_share"]
        rows.append({
            "n": n, "layouts": len(common), "collision_runs": collided, "success": list(success),
            "paired_layouts": pair["layouts"], "path_per_uav_m": path, "formation_hold_share": form,
            "holds": {"no_collision": collided == 0, "success": success[0] >= success[1],
                      "path": None if path is None else path["change"] <= PATH_TARGET,
                      "formation": None if form is None else form["a"] >= form["b"]}})
    return rows


def _target_texts(r: dict, no: str) -> tuple[str, str, str]:
    """(path, formation, holds) of one targets() row as text; `no` is how a miss is written."""
    p, f = r["path_per_uav_m"], r["formation_hold_share"]
    path = "-" if p is None else f"{p['a']:.2f} vs {p['b']:.2f} ({100 * p['change']:+.2f} %)"
    form = "-" if f is None else f"{f['a']:.3f} vs {f['b']:.3f}"
    held = ", ".join(f"{k} {'yes' if v else no}" for k, v in r["holds"].items() if v is not None)
    return path, form, held


def print_targets(console: Console, rows: list[dict], method: str, baseline: str) -> None:
    if not rows:
        return
    t = Table(title=f"targets: {method} against {baseline} on the same layouts")
    for col in ("dynamics/wind/noise", "n", "layouts", "collision runs", "success", "paired", "path/UAV [m]", "formation", "holds"):
        t.add_column(col, justify="right" if col != "holds" else "left")
    for r in rows:
        t.add_row(r["condition"], str(r["n"]), str(r["layouts"]), str(r["collision_runs"]), f"{r['success'][0]} vs {r['success'][1]}",
                  str(r["paired_layouts"]), *_target_texts(r, "NO"))
    console.print(t)


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def print_cells(console: Console, cs: list[dict],
                title: str = "swarm bench mc: per cell (runs with the same seed share a layout)") -> None:
    t = Table(title=title)
    for col in ("dynamics/wind/noise", "planner", "safety", "n", "scenario", "success", "collision runs (obs/uav)",
                "sep med/min [m]", "clear med/min [m]", "path/UAV [m]", "turns/UAV", "formation",
                "interventions", "infeasible"):
        t.add_column(col, justify="right" if col not in ("dynamics/wind/noise", "planner", "safety", "scenario")
                     else "left")
    for c in cs:
        t.add_row("/".join(str(c.get(k, OLD_RECORD[k])) for k in CONDITION_KEYS),
                  c["planner"], c["safety"], str(c["n"]), c["scenario"], f"{c['success']}/{c['runs']}",
                  f"{c['collision_runs']} ({c['obstacle_collision_runs']}/{c['uav_collision_runs']})",
                  f"{_fmt(c['min_separation_m']['median'], '.2f')}/{_fmt(c['min_separation_m']['min'], '.2f')}",
                  f"{_fmt(c['min_clearance_m']['median'], '.2f')}/{_fmt(c['min_clearance_m']['min'], '.2f')}",
                  _fmt(c["path_per_uav_m"]["mean"], ".2f"), _fmt(c["heading_changes_per_uav"]["mean"], ".1f"),
                  _fmt(c["formation_hold_share"]["mean"], ".2f"), str(c["filter_interventions"]["total"]),
                  str(c["filter_infeasible"]["total"]))
    console.print(t)


def run(planners: list[str], safety: list[str], ns: list[int], scenario_refs: list[str], seeds: range,
        workers: int | None = None, json_path: Path | None = None, plots_dir: Path | None = None,
        dask_address: str | None = None, planner_sets: tuple[str, ...] = (),
        world_sets: tuple[str, ...] = (), console: Console | None = None,
        dynamics: list[str] = ("kinematic",), winds: list[str] = ("calm",), noises: list[str] = ("off",),
        vehicle: str = "x500") -> dict:
    console = console or Console(width=None if sys.stdout.isatty() else 200)  # a log keeps whole columns
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise ConfigError(f"--workers {workers}; choose 1 or more")
    tasks = grid(planners, safety, ns, scenario_refs, seeds, planner_sets, world_sets, dynamics, winds, noises, vehicle)
    where = f"Dask scheduler {dask_address}" if dask_address else f"{workers} local worker processes"
    console.print(f"swarm bench mc: {len(tasks)} runs on {where}")
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  TextColumn("ETA"), TimeRemainingColumn(), console=console) as progress:
        bar = progress.add_task("runs", total=len(tasks))
        runs = _execute(tasks, workers, dask_address, lambda rec: progress.advance(bar))
    cs = cells(runs, tasks)
    out = {"grid": {"planners": planners, "safety": safety, "n": ns, "scenarios": scenario_refs,
                    "dynamics": list(dynamics), "wind": list(winds), "noise": list(noises), "vehicle": vehicle,
                    "seeds": [seeds.start, seeds.stop], "planner_sets": list(planner_sets),
                    "world_sets": list(world_sets), "workers": None if dask_address else workers,
                    "dask": dask_address, "wall_time_s": time.perf_counter() - t0},
           "runs": runs, "cells": cs}
    if json_path is not None:  # first: the runs are kept whatever the report below does
        write_json(json_path, {**out, "provenance": provenance()})
    print_cells(console, cs)
    print_targets(console, targets(runs), "oapf/cbf", "orca/off")
    if plots_dir is not None:
        write_plots(console, cs, runs, plots_dir)
    return out


def write_plots(console: Console, cs: list[dict], runs: list[dict], plots_dir: Path) -> None:
    from tools.plots import plot_mc_counts, plot_mc_separation

    plots_dir.mkdir(parents=True, exist_ok=True)
    for p in (plot_mc_counts(cs, plots_dir / "mc_success_collisions.png"),
              plot_mc_separation(runs, plots_dir / "mc_min_separation.png")):
        console.print(f"wrote {p}")


def _run_key(r: dict) -> tuple:
    return (r["planner"], r["safety"], r["n"], r["scenario"], r["seed"], *(r[k] for k in CONDITION_KEYS))


_NO_FLIGHT_METRICS = {"filter_backup": 0, "tilt_max_deg": None,
                      "tracking_error_mps": {"p50": None, "p99": None, "max": None},
                      "estimate_error_m": {"p50": None, "p99": None, "max": None}}  # records from before them


def load_runs(paths: list[Path]) -> list[dict]:
    """The runs of several `swarm bench mc --json` files, for one report. Refused: a file that
    is not such a file, files run with different --set values, and a run that two files hold."""
    runs: list[dict] = []
    sets: tuple | None = None
    seen: dict[tuple, Path] = {}
    for path in paths:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            grid_sets = (tuple(data["grid"]["planner_sets"]), tuple(data["grid"]["world_sets"]))
            file_runs = [{**OLD_RECORD, **_NO_FLIGHT_METRICS, **r} for r in data["runs"]]
            keys = [_run_key(r) for r in file_runs]
            if any(set(RUN_FIELDS) - set(r) for r in file_runs):
                raise KeyError("a run lacks a field")
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read it ({exc.strerror})") from None
        except (ValueError, KeyError, TypeError):
            raise ConfigError(f"{path} is not a `swarm bench mc --json` file; give the files that command wrote") from None
        if sets is not None and grid_sets != sets:
            raise ConfigError(f"{path} was run with --set {' '.join(grid_sets[0] + grid_sets[1]) or '(none)'}, "
                              f"the files before it with {' '.join(sets[0] + sets[1]) or '(none)'}; "
                              "report runs of one parameter set at a time")
        sets = grid_sets
        for key, r in zip(keys, file_runs):
            if key in seen:
                raise ConfigError(f"{path} and {seen[key]} both hold the run {key}; give each run once")
            seen[key] = path
            runs.append(r)
    return runs


def report(paths: list[Path], json_path: Path | None = None, plots_dir: Path | None = None,
           markdown_path: Path | None = None, console: Console | None = None) -> dict:
    """`swarm bench mc-report`: the tables, targets and plots of `bench mc` over merged files."""
    console = console or Console(width=None if sys.stdout.isatty() else 200)
    runs = load_runs(paths)
    runs.sort(key=lambda r: (r["planner"], r["safety"], r["n"], _natural(r["scenario"]), r["seed"]))
    cs = [cell_summary(rs) for rs in _group(runs, CELL_KEYS)]
    pool = pooled(runs)
    console.print(f"swarm bench mc-report: {len(runs)} runs from {len(paths)} files")
    print_cells(console, cs)
    print_cells(console, pool, "swarm bench mc-report: pooled over the scenarios")
    tg = {f"{a[0]}/{a[1]} vs {b[0]}/{b[1]}": targets(runs, a, b)
          for a, b in ((("oapf", "cbf"), ("orca", "off")), (("oapf", "cbf"), ("orca", "cbf")))}
    for name, rows in tg.items():
        method, baseline = name.split(" vs ")
        print_targets(console, rows, method, baseline)
    out = {"files": [str(p) for p in paths], "runs": runs, "cells": cs, "pooled": pool, "targets": tg}
    if json_path is not None:
        write_json(json_path, {**out, "provenance": provenance()})
    if markdown_path is not None:
        markdown_path.write_text(markdown(out), encoding="utf-8")
        console.print(f"wrote {markdown_path}")
    if plots_dir is not None:
        write_plots(console, cs, runs, plots_dir)
    return out


def markdown(rep: dict) -> str:
    """The report's tables as Markdown (for docs/safety.md): pooled cells, every cell, targets."""
    head = ("| dynamics / wind / noise | planner | safety | n | scenario | runs | success "
            "| runs with a collision (obstacle / UAV) "
            "| min separation median / min [m] | min clearance median / min [m] | path per UAV [m] "
            "| heading changes per UAV | formation hold share | interventions (ticks) | infeasible (ticks, runs) "
            "| backup (runs) | tracking error p99, median [m/s] | largest tilt [deg] |")
    rule = "|" + "---|" * head.count(" | ") + "---|"

    def cell_rows(cs: list[dict]) -> list[str]:
        return [f"| {' / '.join(str(c.get(k, OLD_RECORD[k])) for k in CONDITION_KEYS)} "
                f"| {c['planner']} | {c['safety']} | {c['n']} | {c['scenario']} | {c['runs']} | {c['success']} "
                f"| {c['collision_runs']} ({c['obstacle_collision_runs']} / {c['uav_collision_runs']}) "
                f"| {_fmt(c['min_separation_m']['median'], '.2f')} / {_fmt(c['min_separation_m']['min'], '.3f')} "
                f"| {_fmt(c['min_clearance_m']['median'], '.2f')} / {_fmt(c['min_clearance_m']['min'], '.3f')} "
                f"| {_fmt(c['path_per_uav_m']['mean'], '.2f')} | {_fmt(c['heading_changes_per_uav']['mean'], '.1f')} "
                f"| {_fmt(c['formation_hold_share']['mean'], '.3f')} | {c['filter_interventions']['total']} "
                f"| {c['filter_infeasible']['total']} ({c['filter_infeasible']['runs']}) "
                f"| {c.get('filter_backup', {}).get('runs', 0)} "
                f"| {_fmt(c.get('tracking_error_p99_mps', {}).get('median'), '.2f')} "
                f"| {_fmt(c.get('tilt_max_deg'), '.1f')} |" for c in cs]
    out = ["Pooled over the scenarios:", "", head, rule, *cell_rows(rep["pooled"]), "",
           "Per cell:", "", head, rule, *cell_rows(rep["cells"])]
    for name, rows in rep["targets"].items():
        if not rows:
            continue
        out += ["", f"Targets, {name} (the same layouts; path and formation paired over the layouts where "
                "both brought every UAV to its slot):", "",
                "| dynamics / wind / noise | n | layouts | collision runs | success | paired layouts | path per UAV [m] "
                "| formation hold share | holds |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in rows:
            path, form, held = _target_texts(r, "**no**")
            out.append(f"| {r['condition'].replace('/', ' / ')} | {r['n']} | {r['layouts']} | {r['collision_runs']} "
                       f"| {r['success'][0]} vs {r['success'][1]} "
                       f"| {r['paired_layouts']} | {path} | {form} | {held} |")
    return "\n".join(out) + "\n"


def _natural(text: str) -> tuple:
    """random-4 before random-10."""
    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text))


def _group(runs: list[dict], keys: tuple[str, ...]) -> list[list[dict]]:
    by: dict[tuple, list[dict]] = {}
    for r in runs:
        by.setdefault(tuple(r[k] for k in keys), []).append(r)
    return list(by.values())
