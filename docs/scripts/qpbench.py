"""One safety-filter QP (one binding barrier and both 32-gons, 66 rows) solved 2000 times as a
fresh problem, by quadprog (the filter's solver) and, if it is installed, by OSQP (setup + solve,
eps 1e-9, polished): wall time and this process's CPU time per solve (the CPU time does not count
waiting for a core on a loaded machine). docs/safety.md, "Solver choice", quotes its output.

    python docs/scripts/qpbench.py          # from the repository root; OSQP: pip install osqp
"""

from __future__ import annotations

import time

import numpy as np

from agents import safety
from agents.types import MemObstacle, Neighbour
from swarm.core.config import PlannerParams

SOLVES = 2000


def main() -> None:
    p = PlannerParams()
    obstacle = MemObstacle(0, np.array([2.2, 0.9]), 1.0, np.zeros(2), np.zeros(2), 2)
    neighbours = (Neighbour(1, np.array([1.0, -1.4]), np.array([0.0, 0.5])),)
    v_now, v_nom = np.array([1.8, 0.2]), np.array([2.0, 0.0])
    bs = safety.barriers(np.zeros(2), neighbours, (obstacle,), p)
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(SOLVES):
        safety.solve_qp(v_nom, v_now, bs, p)
    _report("quadprog", t0, c0)
    try:
        import osqp
        import scipy.sparse as sp
    except ImportError:
        print("osqp: not installed (pip install osqp)")
        return
    rows = np.vstack([np.array([b.normal_xy for b in bs]), -safety._DIRS, -safety._DIRS])
    lower = np.concatenate([[-b.allowed_mps for b in bs],
                            np.full(len(safety._DIRS), -p.v_max_mps * safety._INSCRIBED),
                            -p.a_max_mps2 * p.dt_s * safety._INSCRIBED - safety._DIRS @ v_now])
    a, identity = sp.csc_matrix(rows), sp.csc_matrix(np.eye(2))
    t0, c0 = time.perf_counter(), time.process_time()
    for _ in range(SOLVES):
        m = osqp.OSQP()
        m.setup(identity, -v_nom, a, lower, np.full(len(lower), np.inf), verbose=False,
                eps_abs=1e-9, eps_rel=1e-9, polishing=True)
        m.solve()
    _report("osqp", t0, c0)


def _report(solver: str, t0: float, c0: float) -> None:
    wall = (time.perf_counter() - t0) / SOLVES * 1e6
    cpu = (time.process_time() - c0) / SOLVES * 1e6
    print(f"{solver}: {wall:.0f} us wall, {cpu:.0f} us CPU per solve")


if __name__ == "__main__":
    main()
