"""Two `swarm bench mc --json` files of the same grid, before and after a change, run by run.

`python docs/scripts/mc_diff.py BEFORE.json AFTER.json` prints, per planner and wind: runs,
success, collision runs, least separation and infeasible ticks before -> after, and how many
runs changed at all (success, arrival time or least separation); then per wind, after: O-APF's
and ORCA's formation share and path, paired over the layouts where both succeeded. Outcomes are
deterministic, so the same seeds on two commits differ only where the change acted.
docs/safety.md ("After the grids") quotes it."""

from __future__ import annotations

import json
import statistics
import sys


def _runs(path: str) -> dict[tuple, dict]:
    return {(r["planner"], r["wind"], r["scenario"], r["n"], r["seed"]): r for r in json.load(open(path))["runs"]}


def _collided(r: dict) -> bool:
    return r["collisions"]["obstacle"] + r["collisions"]["uav"] > 0


def _figures(rs: list[dict]) -> tuple[str, ...]:
    """Success, collision runs, least separation [m] and infeasible ticks of some runs."""
    return (str(sum(r["success"] for r in rs)), str(sum(map(_collided, rs))),
            f"{min(r['min_separation_m'] for r in rs):.3f}", str(sum(r["filter_infeasible"] for r in rs)))


def main() -> None:
    if len(sys.argv) != 3:
        sys.exit("usage: python docs/scripts/mc_diff.py BEFORE.json AFTER.json (swarm bench mc --json files)")
    try:
        before, after = _runs(sys.argv[1]), _runs(sys.argv[2])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        sys.exit(f"error: cannot read a swarm bench mc --json file ({exc!r}); pass two files that command wrote")
    if before.keys() != after.keys():
        sys.exit("error: the two files hold different runs; run the same grid on both commits")
    print("| planner | wind | runs | success | collision runs | least separation [m] | infeasible ticks | runs changed |")
    print("|---|---|---|---|---|---|---|---|")
    for planner, wind in sorted({(k[0], k[1]) for k in after}):
        ks = [k for k in after if k[:2] == (planner, wind)]
        figures = [_figures([runs[k] for k in ks]) for runs in (before, after)]
        changed = sum(any(before[k][f] != after[k][f] for f in ("success", "sim_time_s", "min_separation_m")) for k in ks)
        print(f"| {planner} | {wind} | {len(ks)} | " + " | ".join(f"{b} -> {a}" for b, a in zip(*figures))
              + f" | {changed} |")
    print("\n| wind (after) | paired layouts | path per run, O-APF vs ORCA | formation share, O-APF vs ORCA |")
    print("|---|---|---|---|")
    for wind in sorted({k[1] for k in after}):
        pairs = [(after[k], after[("orca",) + k[1:]]) for k in after
                 if k[0] == "oapf" and k[1] == wind and ("orca",) + k[1:] in after]
        pairs = [(o, r) for o, r in pairs if o["success"] and r["success"]]
        if not pairs:
            continue
        po = statistics.mean(o["path_length_m"]["total"] for o, _ in pairs)
        pr = statistics.mean(r["path_length_m"]["total"] for _, r in pairs)
        fo = statistics.mean(o["formation_hold_share"] for o, _ in pairs)
        fr = statistics.mean(r["formation_hold_share"] for _, r in pairs)
        print(f"| {wind} | {len(pairs)} | {100 * (po / pr - 1):+.2f} % | {fo:.3f} vs {fr:.3f} |")


if __name__ == "__main__":
    main()
