"""The tick on which a run came nearest an obstacle, and the ticks around it: one UAV's
clearance, position, flown velocity, command, filter flags and heading, from the in-process
evaluator's record (the code path of a lockstep `swarm up`), x500 quadrotors, the filter on.
docs/safety.md quotes it for RVO2's Blocks crossing.

    python docs/scripts/closest_pass.py SCENARIO SEED N WIND NOISE [PLANNER]   # default: oapf
"""

from __future__ import annotations

import sys

import numpy as np

from swarm.analysis import metrics
from swarm.core import scenario as scenarios
from swarm.core.flight import flight
from swarm.runtime.evaluator import evaluate, options


def main() -> None:
    name, seed, n, wind, noise = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
    planner = sys.argv[6] if len(sys.argv) > 6 else "oapf"
    sc = scenarios.load(name, n, seed)
    opts = options(sc, planner=planner, safety="cbf", fl=flight("quadrotor", "x500", wind, noise, seed, sc.altitude_m))
    rows = evaluate(sc, opts).rows
    pos = metrics.positions(rows, list(range(sc.n)))
    clear = np.array([[metrics.min_clearance_m({0: pos[k:k + 1, i]}, sc.obstacles) for i in range(sc.n)]
                      for k in range(len(rows))])
    k, i = np.unravel_index(np.argmin(clear), clear.shape)
    print(f"least clearance {clear[k, i]:.3f} m: UAV {i} at tick {k}")
    for t in range(max(0, k - 8), min(len(rows), k + 3)):
        u = rows[t].uav[i]
        cmd = "-" if u.cmd is None else f"({u.cmd[0]:.2f}, {u.cmd[1]:.2f})"
        print(f"tick {t}: clearance {clear[t, i]:.3f} m, pos ({u.pos[0]:.2f}, {u.pos[1]:.2f}), "
              f"vel ({u.vel[0]:.2f}, {u.vel[1]:.2f}) |{np.hypot(*u.vel):.2f}|, cmd {cmd}, "
              f"flags {u.filter}, yaw {u.yaw:.2f} rad")


if __name__ == "__main__":
    main()
