"""Where in a real-flight run the formation holds, tick by tick, for each planner (the filter
on): x500 quadrotors, `--noise on`, through the in-process evaluator (the code path of a
lockstep `swarm up`). docs/safety.md ("Real flight, measured") quotes it.

    python docs/scripts/formation_ticks.py SCENARIO SEED N WIND [PLANNER ...]   # default: oapf orca

Per planner: the ticks of the run, the formation hold share, the ticks the formation holds from
the start before it first breaks, the ticks it holds after that, and a line with one character
a tick (# holds, . does not), from the metric's own functions (`swarm.analysis.metrics`).
"""

from __future__ import annotations

import sys

from swarm.analysis import metrics
from swarm.core import scenario as scenarios
from swarm.core.flight import flight
from swarm.runtime.evaluator import evaluate, options


def main() -> None:
    scenario, seed, n, wind = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4]
    for planner in sys.argv[5:] or ["oapf", "orca"]:
        sc = scenarios.load(scenario, n, seed)
        opts = options(sc, planner=planner, safety="cbf",
                       fl=flight("quadrotor", "x500", wind, "on", seed, sc.altitude_m))
        rows = evaluate(sc, opts).rows
        pp = opts.planner_params
        pos = metrics.positions(rows, list(range(sc.n)))
        holds = metrics.formation_holds(pos, metrics.design_edges(sc.starts_xy, pp.d_m, pp.phi_tol_m),
                                        pp.d_m, pp.phi_tol_m)
        first = next((k for k, h in enumerate(holds) if not h), len(holds))
        print(f"{planner}: {len(holds)} ticks, share {holds.mean():.3f}, held {first} from the start "
              f"and {int(holds[first:].sum())} after")
        print("".join("#" if h else "." for h in holds))


if __name__ == "__main__":
    main()
