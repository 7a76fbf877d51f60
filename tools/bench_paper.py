"""`swarm bench paper`: T-APF, I-APF and O-APF for n = 1, 3, 5 on the paper-like scenario,
printed in the format of the paper's Table 2 beside the paper's own figures, with Fig. 8 / Fig. 9
style plots.

By default every run is the in-process evaluator (swarm.runtime.evaluator: the same world model,
perception and planner functions, no Zenoh). `distributed=True` runs each one through the real
multi-process system (`swarm up --until-done` as a subprocess) and reads its run record. Either
way the metrics are swarm.analysis.metrics.summarise of the run record, as in summary.json.

Rates: the paper's Table 2 prints (T - X) / X in every "Rate" cell (98 / 18 - 1 = 444 %, printed
440 %); its prose reads them as reductions, which are (T - X) / T. Both are printed.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from swarm.analysis import metrics
from swarm.core import scenario as scenarios
from swarm.core.config import PlannerParams, WorldParams
from swarm.core.errors import SwarmError
from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port
from swarm.core.provenance import provenance
from swarm.core.record import TickRow, read_ticks, write_json
from swarm.runtime.evaluator import EvalOptions, max_ticks_for, simulate

SCENARIO = "paper"
METHODS = ("tapf", "iapf", "oapf")
LABELS = {"tapf": "T-APF", "iapf": "I-APF", "oapf": "O-APF"}
NS = (1, 3, 5)
PLOT_N = 5  # the paper's Fig. 8 and 9 show its 5-UAV swarm
FIG_LETTER = {"tapf": "a", "iapf": "b", "oapf": "c"}

# The paper's Table 2, per method, for 1 / 3 / 5 UAVs.
PAPER_PATH_M = {"tapf": (49.26, 307.27, 805.56), "iapf": (47.58, 302.61, 786.36),
                "oapf": (46.18, 300.31, 774.53)}
PAPER_HEADING = {"tapf": (98, 214, 290), "iapf": (60, 162, 219), "oapf": (18, 82, 157)}
# ... and its printed "Rate" cells, which are (T - X) / X [%].
PAPER_PATH_RATE_PCT = {"iapf": (3.5, 1.5, 2.4), "oapf": (6.6, 2.3, 4.0)}
PAPER_HEADING_RATE_PCT = {"iapf": (63, 32, 32), "oapf": (440, 160, 84)}
CLAIM_N5_HEADING_REDUCTION = (290 - 157) / 290  # O-APF vs T-APF at n = 5, (T - X) / T = 45.9 %

DISTRIBUTED_TIMEOUT_S = 600.0


def rate_over_x(t: float, x: float) -> float | None:
    """(T - X) / X, the form the paper's Table 2 prints."""
    return None if x == 0 else (t - x) / x


def rate_over_t(t: float, x: float) -> float | None:
    """(T - X) / T: the reduction relative to T-APF."""
    return None if t == 0 else (t - x) / t


# --- running -------------------------------------------------------------------------------

Tick = Callable[[int, int], None]  # (ticks done, tick limit)


def run_in_process(method: str, n: int, on_tick: Tick, safety: str = "off") -> list[TickRow]:
    return simulate(scenarios.load(SCENARIO, n), EvalOptions(planner=method, safety=safety, planner_params=PlannerParams()), progress=on_tick)


def _free_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def run_distributed(method: str, n: int, run_dir: Path, on_tick: Tick,
                    timeout_s: float = DISTRIBUTED_TIMEOUT_S, safety: str = "off") -> list[TickRow]:
    """`swarm up --until-done` as a subprocess in its own process group (always killed at the
    end); returns its run record."""
    sc = scenarios.load(SCENARIO, n)
    limit = max_ticks_for(sc, WorldParams())
    args = [sys.executable, "-m", "swarm", "up", "--n", str(n), "--until-done", "--dynamics", "kinematic",
            "--planner", method, "--safety", safety, "--scenario", SCENARIO, "--run-dir", str(run_dir),
            "--listen", _free_endpoint(), "--timeout", str(timeout_s),
            "--set", f"m_safe_m={PlannerParams().m_safe_m}"]  # the paper's margin, also under the filter
    log_path = run_dir.parent / f"{run_dir.name}.log"
    run_dir.mkdir(parents=True, exist_ok=True)
    ticks_file = run_dir / "ticks.jsonl"
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
        try:
            deadline = time.monotonic() + timeout_s + 60.0
            while proc.poll() is None:
                if time.monotonic() > deadline:
                    raise SwarmError(f"swarm up {method} n={n} ran past {timeout_s + 60:.0f} s; see {log_path}")
                if ticks_file.exists():
                    with open(ticks_file, "rb") as f:
                        on_tick(sum(1 for _ in f), limit)
                time.sleep(0.2)
        finally:
            stop_groups([proc])
    if proc.returncode != 0:
        tail = log_path.read_text(encoding="utf-8", errors="replace")[-2000:]
        raise SwarmError(f"swarm up {method} n={n} exited with {proc.returncode}; see {log_path}:\n{tail}")
    return read_ticks(run_dir)


def record(method: str, n: int, rows: list[TickRow], source: str, wall_s: float) -> dict:
    """One JSON record: every metric under summary.json's field names."""
    sc = scenarios.load(SCENARIO, n)
    pp, wp = PlannerParams(), WorldParams()
    summary = metrics.summarise(rows, sc, wp.dt_s, d_m=pp.d_m, phi_tol_m=pp.phi_tol_m,
                                avoid_range_m=pp.d_o_m)
    return {"method": method, "n": n, "scenario": SCENARIO, "planner": method, "source": source,
            **summary, "wall_time_s": wall_s}


# --- the table -----------------------------------------------------------------------------

def table2(records: list[dict]) -> dict:
    """Our Table 2 (per method, n = 1 / 3 / 5) and its rates against T-APF, both forms."""
    by = {(r["method"], r["n"]): r for r in records}
    out: dict = {}
    for m in METHODS:
        path = [by[(m, n)]["path_length_m"]["total"] for n in NS]
        hc = [by[(m, n)]["heading_changes"]["total"] for n in NS]
        hc_arc = [by[(m, n)]["heading_changes"]["resampled_0_5m_total"] for n in NS]
        out[m] = {"path_length_m": path, "heading_changes": hc, "heading_changes_resampled_0_5m": hc_arc}
    for m in METHODS:
        for key in ("path_length_m", "heading_changes", "heading_changes_resampled_0_5m"):
            t, x = out["tapf"][key], out[m][key]
            out[m][f"{key}_rate_over_x"] = [rate_over_x(a, b) for a, b in zip(t, x)]
            out[m][f"{key}_rate_over_t"] = [rate_over_t(a, b) for a, b in zip(t, x)]
    return out


def paper_table2() -> dict:
    out: dict = {}
    for m in METHODS:
        t_p, x_p = PAPER_PATH_M["tapf"], PAPER_PATH_M[m]
        t_h, x_h = PAPER_HEADING["tapf"], PAPER_HEADING[m]
        out[m] = {"path_length_m": list(x_p), "heading_changes": list(x_h),
                  "path_length_m_rate_over_x": [rate_over_x(a, b) for a, b in zip(t_p, x_p)],
                  "path_length_m_rate_over_t": [rate_over_t(a, b) for a, b in zip(t_p, x_p)],
                  "heading_changes_rate_over_x": [rate_over_x(a, b) for a, b in zip(t_h, x_h)],
                  "heading_changes_rate_over_t": [rate_over_t(a, b) for a, b in zip(t_h, x_h)],
                  "printed_path_rate_pct": list(PAPER_PATH_RATE_PCT.get(m, ())),
                  "printed_heading_rate_pct": list(PAPER_HEADING_RATE_PCT.get(m, ()))}
    return out


def checks(ours: dict) -> dict[str, bool]:
    """The paper's claims, tested on our numbers: heading changes counted per control tick (the
    paper's way) and, labelled, on the path resampled every 0.5 m."""
    out: dict[str, bool] = {}
    for k, n in enumerate(NS):
        out[f"n={n}: O-APF path < T-APF path"] = ours["oapf"]["path_length_m"][k] < ours["tapf"]["path_length_m"][k]
        for key, label in (("heading_changes", "per tick"), ("heading_changes_resampled_0_5m", "0.5 m arc")):
            h = {m: ours[m][key][k] for m in METHODS}
            out[f"n={n}: heading changes ({label}) O < I < T"] = h["oapf"] < h["iapf"] < h["tapf"]
    for key, label in (("heading_changes", "per tick"), ("heading_changes_resampled_0_5m", "0.5 m arc")):
        red = ours["oapf"][f"{key}_rate_over_t"][NS.index(5)]
        out[f"n=5: O-APF heading-change reduction ({label}) (T-X)/T >= {CLAIM_N5_HEADING_REDUCTION:.1%}"] = (
            red is not None and red >= CLAIM_N5_HEADING_REDUCTION)
    return out


def _join(values, fmt: str) -> str:
    return "/".join("-" if v is None else format(v, fmt) for v in values)


def _pct(values) -> str:
    """Rates as percentages: one decimal below 10 %, whole percent above."""
    return "/".join("-" if v is None else f"{100 * v:.1f}%" if abs(v) < 0.1 else f"{100 * v:.0f}%"
                    for v in values)


def print_table2(console: Console, ours: dict, paper: dict, source: str) -> None:
    """Table 2 in the paper's layout (values for n = 1/3/5 in one cell), in two parts so it fits
    80 columns: path length, then heading changes."""
    ns = "/".join(map(str, NS))
    parts = (("path_length_m", "Path length [m]", ".2f", (("ours", "path_length_m"),)),
             ("heading_changes", "Angle change [N]", "d",
              (("ours, per tick", "heading_changes"), ("ours, 0.5 m arc", "heading_changes_resampled_0_5m"))))
    for paper_key, title, fmt, our_rows in parts:
        t = Table(title=escape(f"Table 2, {title}, n = {ns} UAVs: the paper's and ours ({source})"),
                  title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False)
        t.add_column("Algorithm")
        t.add_column("source")
        t.add_column(escape(f"{title.split(' [')[0]} ({ns})"), justify="right")
        t.add_column("Rate (T-X)/X", justify="right")
        t.add_column("Rate (T-X)/T", justify="right")
        for m in METHODS:
            base = m == "tapf"
            p = paper[m]
            t.add_row(LABELS[m], "paper", _join(p[paper_key], fmt),
                      "" if base else _pct(p[f"{paper_key}_rate_over_x"]),
                      "" if base else _pct(p[f"{paper_key}_rate_over_t"]))
            for k, (label, key) in enumerate(our_rows):
                o = ours[m]
                t.add_row("", label, _join(o[key], fmt),
                          "" if base else _pct(o[f"{key}_rate_over_x"]),
                          "" if base else _pct(o[f"{key}_rate_over_t"]),
                          end_section=k == len(our_rows) - 1)
        console.print(t)
    console.print("The paper's printed Rate cells, all (T-X)/X: path I-APF 3.5%/1.5%/2.4%, "
                  "O-APF 6.6%/2.3%/4.0%; angle I-APF 63%/32%/32%, O-APF 440%/160%/84%.",
                  highlight=False)


def print_details(console: Console, records: list[dict]) -> None:
    t = Table(title=escape("Every metric, from the ground truth of each run record (sep, clear: "
                           "minima [m]; edge error [m]; re-form [s] after the last avoidance)"),
              title_justify="left", box=box.SIMPLE_HEAD, pad_edge=False, padding=(0, 1),
              collapse_padding=True)
    for name in ("method", "n", "suc-\ncess", "coll.\no/u", "sep\n[m]", "clear\n[m]", "turn\n[rad]",
                 "form\nholds", "edge err\nmean/max [m]", "re-form\n[s]", "sim\n[s]"):
        t.add_column(escape(name), justify="left" if name == "method" else "right")
    fmt = lambda v, f=".2f": "-" if v is None else format(v, f)  # noqa: E731
    for r in records:
        err = r["formation_edge_error_m"]
        t.add_row(LABELS[r["method"]], str(r["n"]), "yes" if r["success"] else "[red]no[/]",
                  f"{r['collisions']['obstacle']}/{r['collisions']['uav']}",
                  fmt(r["min_separation_m"]), fmt(r["min_clearance_m"]),
                  fmt(r["total_turning_rad"]["total"], ".1f"),
                  "-" if r["formation_hold_share"] is None else f"{100 * r['formation_hold_share']:.0f}%",
                  "-" if err is None else f"{err['mean']:.2f}/{err['max']:.2f}",
                  fmt(r["reform_time_s"], ".1f"), f"{r['sim_time_s']:.1f}")
    console.print(t)


def plot(rows_n5: dict[str, list[TickRow]], plots_dir: Path) -> list[Path]:
    from tools.plots import plot_headings, plot_trajectories

    sc = scenarios.load(SCENARIO, PLOT_N)
    out = []
    for m, rows in rows_n5.items():
        letter = FIG_LETTER[m]
        s = metrics.summarise(rows, sc, WorldParams().dt_s)
        out.append(plot_trajectories(
            rows, sc, f"Fig. 8.{letter}: {PLOT_N}-UAV trajectories ({LABELS[m]}), "
                      f"path {s['path_length_m']['total']:.1f} m",
            plots_dir / f"fig8{letter}_{m}_trajectories.png"))
        out.append(plot_headings(
            rows, f"Fig. 9.{letter}: heading angle ({LABELS[m]}), "
                  f"{s['heading_changes']['total']} changes > 5 deg per tick",
            plots_dir / f"fig9{letter}_{m}_heading.png"))
    return out


# --- entry point ---------------------------------------------------------------------------

def run(json_path: Path | None = None, plots_dir: Path | None = None, distributed: bool = False,
        console: Console | None = None, runs_dir: Path | None = None, safety: str = "off") -> dict:
    """Run the 9 (method, n) cases, print Table 2 beside the paper's, write JSON and plots.
    `runs_dir` keeps the distributed runs' records (default: a temporary folder). `safety`
    "off" (the default) keeps Table 2 the literal method; "cbf" adds the safety filter."""
    console = console or Console()
    source = "distributed" if distributed else "in-process"
    t0 = time.monotonic()
    records: list[dict] = []
    rows_n5: dict[str, list[TickRow]] = {}
    cases = [(m, n) for n in NS for m in METHODS]
    with tempfile.TemporaryDirectory(prefix="bench-paper-") as tmp:
        base = Path(runs_dir) if runs_dir is not None else Path(tmp)
        columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
        with Progress(*columns, console=console) as bar:
            overall = bar.add_task(f"bench paper ({source})", total=len(cases))
            current = bar.add_task("", total=1)
            for m, n in cases:
                bar.reset(current, total=max_ticks_for(scenarios.load(SCENARIO, n), WorldParams()),
                          description=f"  {LABELS[m]} n={n} ticks")

                def on_tick(done: int, limit: int) -> None:
                    bar.update(current, completed=done, total=limit)  # noqa: B023

                t_run = time.monotonic()
                if distributed:
                    rows = run_distributed(m, n, base / f"{m}-n{n}", on_tick, safety=safety)
                else:
                    rows = run_in_process(m, n, on_tick, safety)
                records.append(record(m, n, rows, source, time.monotonic() - t_run))
                if n == PLOT_N:
                    rows_n5[m] = rows
                bar.update(current, completed=bar.tasks[current].total)
                bar.advance(overall)

    ours, paper = table2(records), paper_table2()
    print_table2(console, ours, paper, source)
    print_details(console, records)
    verdicts = checks(ours)
    for claim, ok in verdicts.items():
        console.print(f"  {'[green]holds[/]' if ok else '[red]does not hold[/]'}  {claim}", highlight=False)
    plots: list[Path] = []
    if plots_dir is not None:
        plots = plot(rows_n5, Path(plots_dir))
        console.print(f"plots: {', '.join(str(p) for p in plots)}", highlight=False)
    wall_s = time.monotonic() - t0
    console.print(f"bench wall time {wall_s:.1f} s ({source})", highlight=False)
    result = {"scenario": SCENARIO, "source": source, "safety": safety, "records": records, "table2": ours,
              "paper_table2": paper, "checks": verdicts, "plots": [str(p) for p in plots],
              "wall_time_s": wall_s}
    if json_path is not None:
        write_json(Path(json_path), {**result, "provenance": provenance()})
    return result


if __name__ == "__main__":
    run(json_path=Path(sys.argv[1]) if len(sys.argv) > 1 else None)
