"""What one in-process Monte Carlo run costs: CPU time of `tools.bench_mc.run_task` (random-6
seed 3, the filter on, after a warm-up run; `time.process_time`, so the machine's load does not
count) for O-APF and ORCA at n = 1, 3, 5, and where the time of one n = 5 O-APF run goes under
cProfile. docs/safety.md, "What one run costs, and the full grid", quotes both tables.

    python docs/scripts/run_cost.py          # from the repository root
"""

from __future__ import annotations

import cProfile
import pstats
import time

from tools.bench_mc import Task, run_task

SCENARIO, SEED, SAFETY = "random-6", 3, "cbf"
DT_S = 0.1  # the control period the runs fly at [s]


def task(planner: str, n: int) -> Task:
    return Task(planner=planner, safety=SAFETY, n=n, scenario=SCENARIO, seed=SEED)


def cost_table() -> None:
    run_task(task("oapf", 1))  # warm-up: imports, the numba and renderer start-up
    print(f"{SCENARIO} seed {SEED}, --safety {SAFETY}\n")
    print("| planner | n | ticks | CPU [s] | CPU per UAV-tick [ms] |\n|---|---|---|---|---|")
    for planner in ("oapf", "orca"):
        for n in (1, 3, 5):
            c0 = time.process_time()
            rec = run_task(task(planner, n))
            cpu = time.process_time() - c0
            ticks = round(rec["sim_time_s"] / DT_S)
            print(f"| {planner} | {n} | {ticks} | {cpu:.2f} | {cpu / (n * ticks) * 1e3:.2f} |")


# where the time goes: the cumulative time of these functions (by name and file), the rest apart
PARTS = (
    ("PyBullet's `getCameraImage` (TinyRenderer, one per UAV per tick; C code)", ("getCameraImage",)),
    ("`WorldSim.render` around it (depth conversion, masks, the segmentation table)", ("render",)),
    ("perception (`perceive`, back-projection, circle fits) and memory", ("perceive", "merge_memory")),
    ("planning and the filter (`AgentCore.plan`)", ("plan",)),
)
FILES = {"getCameraImage": "", "render": "world/sim.py", "perceive": "agents/perception.py",
         "merge_memory": "agents/perception.py", "plan": "agents/core.py"}


def profile_table() -> None:
    prof = cProfile.Profile()
    prof.runcall(run_task, task("oapf", 5))
    stats = pstats.Stats(prof)
    total = max(ct for (_, _, _, ct, _) in stats.stats.values())

    def cumulative(name: str) -> float:
        return sum(ct for (file, _, func), (_, _, _, ct, _) in stats.stats.items()
                   if (func == name or name in func and func.startswith("<built-in"))
                   and file.endswith(FILES[name]))

    camera = cumulative("getCameraImage")
    shares = {PARTS[0][0]: camera, PARTS[1][0]: cumulative("render") - camera,
              PARTS[2][0]: sum(cumulative(f) for f in PARTS[2][1]), PARTS[3][0]: cumulative("plan")}
    shares["the rest (evaluator loop, collision queries, metrics)"] = total - sum(shares.values())
    print(f"\n| where the time goes (n = 5 O-APF run, {total:.1f} s under cProfile) | share |\n|---|---|")
    for what, t in shares.items():
        print(f"| {what} | {t / total:.0%} |")


if __name__ == "__main__":
    cost_table()
    profile_table()
