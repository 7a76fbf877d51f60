"""summary.json: a run's metrics (from its record), its outcome and its exit code.

Written by `swarm up` at the end of a run and by a world server started by hand, so every run
folder with a record ends with one. `outcome` is one of "success", "no_success", "interrupted";
`exit_code` is what `swarm up` exits with (swarm.core.errors.ExitCode); `reason` says why in words.
"""

from __future__ import annotations

import json
from pathlib import Path

from swarm.analysis import metrics
from swarm.core.errors import ExitCode
from swarm.core.provenance import provenance
from swarm.core.record import read_ticks
from swarm.core.scenario import Scenario
from swarm.core.vehicle import VehicleParams

WORLD_FILE = "world.json"  # the world server's counters (rejections, lost UAVs, clearance)
OUTCOMES = {ExitCode.SUCCESS: "success", ExitCode.NO_SUCCESS: "no_success",
            ExitCode.INTERRUPTED: "interrupted"}


def outcome(m: dict, n: int, *, interrupted: bool = False, timed_out_s: float | None = None,
            failure: str | None = None) -> tuple[ExitCode, str]:
    """The exit code and the reason of a run, from its metrics (`metrics.summarise`)."""
    if interrupted:
        return ExitCode.INTERRUPTED, "interrupted before the run ended"
    if failure is not None:
        return ExitCode.NO_SUCCESS, failure
    if m["success"]:
        return ExitCode.SUCCESS, "every UAV arrived without a collision"
    reasons = []
    c = m["collisions"]
    if c["obstacle"] or c["uav"]:
        reasons.append(f"collided ({c['obstacle']} with obstacles, {c['uav']} between UAVs)")
    if m["lost"]:
        reasons.append(f"lost UAVs {m['lost']}")
    missing = sorted(set(range(n)) - set(m["arrived"]) - set(m["lost"]))
    if missing:
        reasons.append(f"UAVs {missing} did not arrive")
    if timed_out_s is not None:
        reasons.append(f"timed out after {timed_out_s:.0f} s of wall time")
    elif missing:
        reasons.append("the run reached its time limit (time_limit_factor x nominal time)")
    return ExitCode.NO_SUCCESS, "; ".join(reasons) or "no record"


def build(run_dir: Path, scenario: Scenario, dt_s: float, head: dict, *, d_m: float = metrics.D_M,
          phi_tol_m: float = metrics.PHI_TOL_M, avoid_range_m: float = metrics.AVOID_RANGE_M,
          wall_s: float | None = None, interrupted: bool = False, timed_out_s: float | None = None,
          failure: str | None = None, vehicle: VehicleParams | None = None) -> dict:
    """`head` (run id, scenario, planner, ...) + the record's metrics + outcome + counters."""
    try:
        rows = read_ticks(run_dir)
    except FileNotFoundError:
        rows = []
    v = vehicle or VehicleParams()
    m = metrics.summarise(rows, scenario, dt_s, d_m=d_m, phi_tol_m=phi_tol_m, avoid_range_m=avoid_range_m,
                          a_max_mps2=v.a_max_mps2, v_max_mps=v.v_max_mps)
    code, reason = outcome(m, scenario.n, interrupted=interrupted, timed_out_s=timed_out_s, failure=failure)
    world_info = _read_json(run_dir / WORLD_FILE)
    out = {**head, **m, "outcome": OUTCOMES[code], "exit_code": int(code), "reason": reason,
           "interrupted": interrupted, "provenance": provenance()}
    if wall_s is not None:
        out["wall_time_s"] = wall_s
        out["real_time_factor"] = m["sim_time_s"] / wall_s if wall_s > 0 else None
    out["rejected_messages"] = world_info.get("rejected_messages", 0)
    out["rejected_by_reason"] = world_info.get("rejected_by_reason", {})
    return out


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
