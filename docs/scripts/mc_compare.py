"""Compare the runs of `swarm bench mc --json` files field by field, `wall_time_s` left out.
docs/safety.md ("The grid") uses it to show that reruns on later code gave the same records.

    python docs/scripts/mc_compare.py OLD.json NEW.json [MORE.json ...]

Runs are matched by planner, safety, n, scenario, seed, dynamics, wind and noise (records
written before the flight options existed count as kinematic, calm, no noise). Every file after
the first is compared with the first; each run of it that the first lacks, or whose record
differs, is listed. Exit status 0 when every run compared is equal, 1 otherwise.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

KEY = ("planner", "safety", "n", "scenario", "seed", "dynamics", "wind", "noise")
OLD_RECORD = {"dynamics": "kinematic", "wind": "calm", "noise": "off"}  # what records without them flew
IGNORED = {"wall_time_s"}


def runs(path: Path) -> dict[tuple, dict]:
    out = {}
    for r in json.loads(path.read_text())["runs"]:
        r = {**OLD_RECORD, **r}
        out[tuple(r[k] for k in KEY)] = {k: v for k, v in r.items() if k not in IGNORED}
    return out


def main(argv: list[str]) -> int:
    if len(argv) < 2:
        print("usage: " + next(ln.strip() for ln in __doc__.splitlines() if ln.strip().startswith("python")))
        return 2
    base = runs(Path(argv[0]))
    same = True
    for other in argv[1:]:
        equal, differ, missing = 0, [], []
        for key, rec in runs(Path(other)).items():
            if key not in base:
                missing.append(key)
            elif rec == base[key]:
                equal += 1
            else:
                fields = sorted(k for k in rec.keys() | base[key].keys() if rec.get(k) != base[key].get(k))
                differ.append((key, fields))
        print(f"{other}: {equal} runs equal to {argv[0]}'s, {len(differ)} differ, {len(missing)} not in it")
        for key, fields in differ:
            print(f"  differs: {dict(zip(KEY, key))}: {', '.join(fields)}")
        for key in missing:
            print(f"  not in {argv[0]}: {dict(zip(KEY, key))}")
        same = same and not differ and not missing
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
