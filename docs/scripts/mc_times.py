"""How long the runs of `swarm bench mc --json` files flew, beside their formation share.

`python docs/scripts/mc_times.py FILE.json [MORE.json ...]` prints, per n, wind and planner (the
runs with the filter on, over the layouts where every planner in the files succeeded): the mean
simulated time to the end of the run, the mean formation hold share, and the mean time the
formation held (share x time). The share counts every recorded tick, the hover at the slots
included, so a run that ends later holds formation on more of its ticks; docs/safety.md ("Real
flight, measured") quotes it."""

from __future__ import annotations

import json
import statistics
import sys
from collections import defaultdict


def main() -> None:
    runs = []
    for path in sys.argv[1:]:
        with open(path) as f:
            runs += [r for r in json.load(f)["runs"] if r["safety"] == "cbf"]
    by_layout: dict[tuple, dict[str, dict]] = defaultdict(dict)
    for r in runs:
        by_layout[(r["n"], r["wind"], r["scenario"], r["seed"])][r["planner"]] = r
    planners = sorted({r["planner"] for r in runs})
    paired = {k: v for k, v in by_layout.items() if len(v) == len(planners) and all(r["success"] for r in v.values())}
    print("| n | wind | layouts | " + " | ".join(f"{p}: time [s], formation share, held [s]" for p in planners) + " |")
    print("|---|---|---|" + "---|" * len(planners))
    order = {"calm": 0, "light": 1, "moderate": 2, "severe": 3}  # a SPEC wind after the presets
    for n, wind in sorted({(k[0], k[1]) for k in paired}, key=lambda t: (t[0], order.get(t[1], 4), t[1])):
        rows = [v for k, v in paired.items() if k[:2] == (n, wind)]
        cells = [f"{statistics.fmean(v[p]['sim_time_s'] for v in rows):.1f}, "
                 f"{statistics.fmean(v[p]['formation_hold_share'] for v in rows):.3f}, "
                 f"{statistics.fmean(v[p]['formation_hold_share'] * v[p]['sim_time_s'] for v in rows):.1f}"
                 for p in planners]
        print(f"| {n} | {wind} | {len(rows)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
