"""How early and how far O-APF and ORCA leave the formation: random-6 seeds 0-7, n = 5, the
filter off (m_safe 1.5 m), both methods on the same layouts, through the in-process evaluator
(the code path of a lockstep `swarm up`). docs/safety.md, "Why the margin is 0.3 m with the
filter", quotes its table.

    python docs/scripts/formation_break.py [--seed 0:8]     # from the repository root

Per run, from the record and the metric's own functions (`swarm.analysis.metrics`): the
formation hold share; the first tick any UAV is within 3 m of a footprint; the first tick the
formation breaks (some design edge outside eq 3); the share of the ticks from that one on that
hold; the largest edge error of the run. Each is averaged over the runs (a run that never comes
within 3 m, or never breaks, leaves that average).
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np

from swarm.analysis import metrics
from swarm.core import scenario as scenarios
from swarm.runtime.evaluator import evaluate, options

NEAR_M = 3.0  # "near an obstacle": within this of a footprint's surface [m]


def one_run(planner: str, seed: int, n: int) -> dict[str, float | None]:
    sc = scenarios.load("random-6", n, seed)
    opts = options(sc, planner=planner, safety="off")
    rows = evaluate(sc, opts).rows
    pp = opts.planner_params
    pos = metrics.positions(rows, list(range(sc.n)))
    edges = metrics.design_edges(sc.starts_xy, pp.d_m, pp.phi_tol_m)
    holds = metrics.formation_holds(pos, edges, pp.d_m, pp.phi_tol_m)
    near = np.flatnonzero(metrics.clearance_per_tick_m(pos, sc.obstacles) < NEAR_M)
    broken = np.flatnonzero(~holds)
    error = np.abs(metrics.edge_lengths_m(pos, edges) - pp.d_m)
    return {
        "formation hold share": float(holds.mean()),
        f"first tick any UAV is within {NEAR_M:g} m of a footprint": float(near[0]) if len(near) else None,
        "first tick the formation breaks": float(broken[0]) if len(broken) else None,
        "share of the ticks after that first break": float(holds[broken[0]:].mean()) if len(broken) else None,
        "largest edge error in the run (mean over runs) [m]": float(error.max()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seed", default="0:8", help="half-open range A:B of random-6 seeds")
    ap.add_argument("--n", type=int, default=5)
    a = ap.parse_args()
    first, last = (int(x) for x in a.seeds.split(":"))
    table = {}
    for planner in ("oapf", "orca"):
        runs = [one_run(planner, seed, a.n) for seed in range(first, last)]
        table[planner] = {k: statistics.fmean(r[k] for r in runs if r[k] is not None)
                          if any(r[k] is not None for r in runs) else None for k in runs[0]}
    print(f"random-6 seeds {first}-{last - 1}, n = {a.n}, filter off\n")
    print("| | O-APF | ORCA |\n|---|---|---|")
    for k in table["oapf"]:
        cells = ["-" if table[p][k] is None else f"{table[p][k]:.3f}" if "share" in k else f"{table[p][k]:.1f}"
                 if "tick" in k else f"{table[p][k]:.2f}" for p in ("oapf", "orca")]
        print(f"| {k} | {cells[0]} | {cells[1]} |")


if __name__ == "__main__":
    main()
