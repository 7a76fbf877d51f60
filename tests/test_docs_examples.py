"""The docs' `swarm` examples work as shown.

Every `swarm ...` command in the shell blocks of README.md and docs/*.md (test_docs.py's
extractor) is either run here or listed in NOT_RUN with the reason; a new example that is
neither, or a listed one that is gone from the docs, fails `test_every_docs_example_is_run_or_listed`.

The examples run against one default swarm, README's `swarm up --n 5` (paper, O-APF, lockstep,
authentication on), held at a tick while the examples act on it. They run as shown, with these
rewrites only (`here`): the run id `R` is the test's run; `HOST`, `HOST_A` and the router's
port are the test's private loopback router (another swarm on the machine may hold 7447), and an
observer or `swarm up` without `--connect` / `--listen` is given it; a served Rerun endpoint gets
a free port on 127.0.0.1; each runs in a folder of its own (the swarm's under `runs/`, as
`swarm up` would make it), so `R.rrd` and `observer.cred` are that folder's files.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import free_port, wait_until
from test_docs import DOC_FILES, shown_commands

SHARED = "up --n 5"  # the default swarm the other examples act on
OBSERVERS = (  # attached while the run is held, then recording while it flies on
    "observe --record run.rrd",
    "observe --connect tcp/HOST:7447 --run R --record R.rrd",
    "observe --connect tcp/HOST:7447 --run R --auth-file observer.cred --record R.rrd",
    "observe --connect tcp/HOST:7447 --run R --auth-file observer.cred --serve",
    "observe --serve --bind 0.0.0.0 --port 9876",
)
SMALL_FLIGHT = "up --n 3 --planner tapf --scenario open"  # flown beside the shared swarm, to its end
QUICK = ("--version", "ls", "ps", "ps --json -", "logs R uav-2 -f", "kill uav-2 --signal STOP", "stop R")
RUN = frozenset((SHARED, SMALL_FLIGHT, *OBSERVERS, *QUICK))

FLIGHT = "a whole flight of its own, like the shared one but for the flag (test_docs.py checks the flag)"
BENCH = "a benchmark of minutes on 2 cores (tests/test_bench*.py run smaller ones)"
GRID = "a Monte Carlo grid: minutes to hours of runs (tests/test_bench_mc.py runs a small one)"
REPORT = "merges the JSON files of bench mc runs that are not made here (tests/test_bench_mc.py runs mc-report)"
HAND = ("one process of a swarm started by hand: router, world and agents make a second swarm "
        "(tests/test_runtime.py starts them so)")
OTHER_HOST = "needs a second machine: a run with --hosts and another host to join it (tests/test_multihost.py)"
DISPLAY = "opens a Rerun viewer window, which needs a display"
TLS = "needs a TLS certificate, key and CA (router.pem, ca.pem; tests/test_remote_attach.py makes them)"
NOT_RUN = {
    "up --n 5 supervisor": "a line of a process diagram (docs/architecture.md), not a command",
    "up --n 5 --dynamics kinematic": FLIGHT,
    "up --n 5 --wind light --noise on": FLIGHT,
    "up --n 5 --vehicle cf2x": FLIGHT,
    "up --n 5 --no-until-done": FLIGHT + "; to the time limit, 3 x the flight time",
    "up --n 5 --safety off": FLIGHT,
    "up --n 5 --scenario random-6 --seed 3": FLIGHT,
    "up --n 12 --scenario my.toml --set k_rep=300 --set v_max_mps=1.5": "my.toml is the reader's own scenario file",
    "up --clock realtime": FLIGHT,
    "up --restart on-failure --chaos kill uav-*:every=5s,count=2": FLIGHT + " (tests/test_chaos.py)",
    "up --listen tcp/0.0.0.0:7447": "opens the router on every interface, for other machines",
    "up --n 5 --listen tcp/0.0.0.0:7447": "opens the router on every interface, for other machines",
    "up --no-auth": FLIGHT + " (tests/test_auth.py)",
    "up --record run.rrd": FLIGHT + " (tests/test_observer.py records one)",
    "up --n 5 --until-done --record run.rrd": FLIGHT + " (tests/test_observer.py records one)",
    "up --serve": FLIGHT + " (tests/test_observer_view.py serves one)",
    "up --n 5 --serve": FLIGHT + " (tests/test_observer_view.py serves one)",
    "up --n 5 --spawn": DISPLAY,
    "up --n 5 --planner boids --safety cautious --set k_separation=3 --scenario random-4":
        "needs the boids example package installed (tests/test_plugins.py flies it with n = 3)",
    "up --n 9 --agents 0-2 --hosts B=3-5,C=6-8 --listen tcp/0.0.0.0:7447 --until-done --run R": OTHER_HOST,
    "up --listen tcp/127.0.0.1:7447 --listen tls/0.0.0.0:7448 --tls-cert router.pem --tls-key router.key": TLS,
    "join --connect tcp/HOST_A:7447 --run R --auth-file join-B.cred": OTHER_HOST,
    "revoke R B": OTHER_HOST + "; tests/test_least_privilege.py revokes one",
    "router --run R --listen tcp/0.0.0.0:7447": HAND,
    "world --run R --connect tcp/HOST:7447 --scenario paper --n 3 --planner oapf --safety cbf": HAND,
    "agent --run R --connect tcp/HOST:7447 --id 0": HAND,
    "observe --connect tcp/HOST:7447 --run R --auth-file observer.cred --spawn": DISPLAY,
    "observe --connect tcp/HOST:7447 --run R --spawn --record R.rrd": DISPLAY,
    "observe --connect tls/HOST:7448 --run R --auth-file observer.cred --tls-ca ca.pem --spawn": TLS,
    "bench runtime --json runtime.json": BENCH,
    "bench agent --neighbours 20 --json agent.json": BENCH,
    "bench faults --json faults.json": BENCH,
    "bench paper --json paper.json --plots out/": BENCH,
    "bench paper --json results.json --plots docs/img": BENCH + "; it also rewrites docs/img",
    "bench paper --distributed --json results-dist.json": BENCH,
    "bench step --json step.json": BENCH,
    "bench codec --json codec.json": BENCH,
    "bench frames --json frames.json": BENCH,
    "bench scale --n 5,10,20,50 --json scale.json --plots out/": BENCH,
    "bench mc --scenario random-4,random-6,random-10 --seed 0:100 --n 1,3,5 --planner tapf,iapf,oapf,orca "
    "--safety off,cbf --workers 2 --json mc.json --plots mc/": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --n 5 --planner oapf --json q.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:100 --n 5 --planner oapf,orca --safety cbf --workers 2 --json q5.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:20 --n 10 --planner oapf,orca --safety cbf --workers 2 --json q10.json": GRID,
    "bench mc-report q5.json q10.json --markdown mc_flight.md": REPORT,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:20 --n 10 --planner oapf --safety cbf --workers 2 --json q10_oapf.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:20 --n 10 --planner orca --safety cbf --workers 2 --json q10_orca.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:100 --n 5 --planner oapf --safety cbf --workers 2 --json q5_oapf.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:100 --n 5 --planner orca --safety cbf --workers 2 --json q5_orca.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:30 --n 5 --planner oapf --safety cbf --workers 2 --json q5_oapf.json": GRID,
    "bench mc --dynamics quadrotor --wind calm,light,moderate --noise on --scenario random-4,random-6,random-10 "
    "--seed 0:30 --n 5 --planner orca --safety off --workers 2 --json q5_orca.json": GRID,
    "bench mc --dynamics kinematic --scenario random-4,random-6,random-10 --seed 0:30 --n 1,3,5 --planner oapf "
    "--safety cbf --workers 1 --json reg_oapf.json": GRID,
    "bench mc --dynamics kinematic --scenario random-4,random-6,random-10 --seed 0:30 --n 1,3,5 --planner orca "
    "--safety off --workers 1 --json reg_orca.json": GRID,
    "bench mc --dynamics kinematic --scenario circle-8 --seed 0:50 --n 5,10,20 --planner oapf,orca "
    "--safety cbf,off --workers 1": GRID,
    "bench mc --dynamics kinematic --scenario $SC --seed 0:5 --n 5 --planner oapf --safety cbf --workers 2 "
    "--json f_oapf_5.json": GRID,
    "bench mc --dynamics kinematic --scenario $SC --seed 0:5 --n 5 --planner orca --safety off --workers 2 "
    "--json f_orca_5.json": GRID,
    "bench mc --dynamics kinematic --scenario $SC --seed 0:5 --n 10 --planner oapf --safety cbf --workers 2 "
    "--json f_oapf_10.json": GRID,
    "bench mc --dynamics kinematic --scenario $SC --seed 0:2 --n 20 --planner oapf --safety cbf --workers 1 "
    "--json f_oapf_20.json": GRID,
    "bench mc --dynamics kinematic --scenario random-4,random-6,random-10 --seed $r --n 1,3,5 --planner oapf,orca "
    "--safety off --workers 2 --json a_off_${r/:/-}.json": GRID,
    "bench mc --dynamics kinematic --scenario random-4,random-6,random-10 --seed $r --n 1,3,5 --planner orca "
    "--safety cbf --workers 2 --json a_orca_cbf_${r/:/-}.json": GRID,
    "bench mc --dynamics kinematic --scenario random-4,random-6,random-10 --seed $r --n 1,3,5 --planner oapf "
    "--safety cbf --workers 1 --json b_oapf_cbf_${r/:/-}.json": GRID,
    "bench mc --dynamics kinematic --scenario random-4,random-6,random-10 --seed $a:$ (( a+5 )) --n 1,3,5 "
    "--planner tapf,iapf --safety off,cbf --workers 1 --json c_ti_$a-$ (( a+5 )) .json": GRID,
    "bench mc --planner boids,oapf --safety cbf,cautious --scenario random-4 --seed 0:5 --n 3":
        GRID + "; it needs the boids package (tests/test_plugins.py runs it on one seed)",
    "bench mc-report part1.json part2.json --markdown mc.md --plots mc/": REPORT,
    "bench mc-report q5_oapf.json q5_orca.json q10_oapf.json q10_orca.json --markdown mc_flight.md": REPORT,
    "bench mc-report reg_oapf.json reg_orca.json --markdown reg.md": REPORT,
    "bench mc-report f_oapf_5.json f_orca_5.json f_oapf_10.json f_oapf_20.json --markdown mc_families.md": REPORT,
    "bench mc-report a_*.json b_*.json c_*.json --markdown mc_grid.md --plots docs/img": REPORT,
}
DOCS_ENDPOINT = re.compile(r"^tcp/(HOST|HOST_A|127\.0\.0\.1|0\.0\.0\.0):7447$")


@functools.cache
def docs_examples() -> dict[str, list]:
    """Each docs example by its words after `swarm`, with where the docs show it."""
    found: dict[str, list] = {}
    for path in DOC_FILES:
        for shown in shown_commands(path):
            found.setdefault(" ".join(shown.argv), []).append(shown)
    return found


def test_every_docs_example_is_run_or_listed():
    shown = docs_examples()
    assert not RUN & NOT_RUN.keys(), "both run and listed as not run"
    new = [f"{s[0].file}:{s[0].line}: swarm {text}" for text, s in shown.items() if text not in RUN | NOT_RUN.keys()]
    assert not new, ("docs examples neither run by this test nor listed in NOT_RUN with a reason:\n"
                     + "\n".join(new))
    gone = sorted((RUN | NOT_RUN.keys()) - shown.keys())
    assert not gone, "examples this test runs or lists that the docs no longer show:\n" + "\n".join(gone)


def here(text: str, run_id: str, endpoint: str) -> list[str]:
    """A docs example's argv as it runs here (the module docstring's rewrites)."""
    argv = list(docs_examples()[text][0].argv)
    argv = [run_id if w == "R" else endpoint if DOCS_ENDPOINT.match(w) else w for w in argv]
    if argv[0] == "observe" and "--connect" not in argv:
        argv += ["--connect", endpoint]
    if argv[0] == "up" and "--listen" not in argv:
        argv += ["--listen", endpoint]
    if "--serve" in argv:
        argv = [w for k, w in enumerate(argv) if w != "--port" and argv[k - 1:k] != ["--port"]]
        argv = ["127.0.0.1" if argv[k - 1:k] == ["--bind"] else w for k, w in enumerate(argv)]
        argv += ["--port", str(free_port())]
    return argv


def test_here_rewrites_only_the_run_the_router_and_the_served_port():
    ep = "tcp/127.0.0.1:4000"
    assert here("observe --record run.rrd", "t1", ep) == ["observe", "--record", "run.rrd", "--connect", ep]
    assert here("logs R uav-2 -f", "t1", ep) == ["logs", "t1", "uav-2", "-f"]
    served = here("observe --serve --bind 0.0.0.0 --port 9876", "t1", ep)
    assert served[:4] == ["observe", "--serve", "--bind", "127.0.0.1"] and served[4] == "--connect"
    assert served[6] == "--port" and served[7] != "9876" and len(served) == 8


def _listening(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def _recording(rrd: Path):
    """Whether an observer's file holds the scene, more than the header its sink opens with."""
    return lambda: rrd.exists() and rrd.stat().st_size > 2048


def _serving(cwd: Path):
    return lambda: "serving run" in (cwd / "observer.log").read_text()


def _log(text: str, cwd: Path) -> str:
    return f"swarm {text}:\n{(cwd / 'observer.log').read_text()}"


def _rows(rrd: Path) -> dict[str, int]:
    from rerun.chunk import RrdReader

    rows: dict[str, int] = {}
    for chunk in RrdReader(str(rrd)).stream():
        if not chunk.is_static:
            rows[chunk.entity_path] = rows.get(chunk.entity_path, 0) + chunk.num_rows
    return rows


@pytest.mark.slow
def test_the_docs_examples_work_as_shown_against_a_default_swarm(procs, tmp_path, monkeypatch):
    from swarm.testing import Swarm

    root = str(Path(__file__).resolve().parents[1])  # `python -m swarm` from folders outside the checkout
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))
    state = {"SWARM_STATE_DIR": os.environ["SWARM_STATE_DIR"]}  # conftest's, which `swarm ps` reads

    def run(text: str, timeout: float = 60.0) -> subprocess.CompletedProcess:
        out = procs.run(*here(text, s.run_id, s.endpoint), timeout=timeout, stderr=subprocess.PIPE, cwd=tmp_path)
        assert out.returncode == 0 and "Traceback" not in out.stderr, f"swarm {text}:\n{out.stdout}\n{out.stderr}"
        return out

    def folder(k: int) -> Path:
        (tmp_path / f"example-{k}").mkdir()
        return tmp_path / f"example-{k}"

    assert docs_examples()[SHARED][0].argv == ("up", "--n", "5")
    small_dir = folder(99)
    with Swarm(n=5, run_id="docs", run_dir=tmp_path / "runs" / "docs", env=state) as s:
        # README's small flight to its end beside the shared run, on a router of its own and as if
        # on a machine of its own (its own state folder: `swarm ps` shows the newest run here)
        small = procs.start([sys.executable, "-m", "swarm", *here(SMALL_FLIGHT, "", f"tcp/127.0.0.1:{free_port()}")],
                            log=small_dir / "up.log", cwd=small_dir, env={"SWARM_STATE_DIR": str(small_dir / "state")})
        held = s.hold(s.ticks()[-1].tick + 100)  # room for a busy machine before the hold lands
        observers = {}
        for k, text in enumerate(OBSERVERS):
            cwd = folder(k)
            if "observer.cred" in text:  # "copy that file to the other machine"
                shutil.copy(s.run_dir / "auth" / "observer.cred", cwd / "observer.cred")
            argv = here(text, s.run_id, s.endpoint)
            observers[text] = (procs.start([sys.executable, "-m", "swarm", *argv], log=cwd / "observer.log", cwd=cwd),
                               cwd, argv)

        assert run("--version").stdout.startswith("swarm ")
        listed = run("ls").stdout
        assert s.run_id in listed and "running" in listed, listed
        shown = run("ps").stdout
        assert s.run_id in shown and "uav-4" in shown, shown
        table = json.loads(run("ps --json -").stdout)
        assert table["run_id"] == s.run_id
        assert {p["name"] for p in table["processes"]} >= {"router", "world", *(f"uav-{i}" for i in range(5))}
        assert {p["state"] for p in table["processes"] if p["name"] != "supervisor"} == {"running"}

        printed, agent_log = tmp_path / "follow.out", s.run_dir / "logs" / "uav-2.log"
        follow = procs.start([sys.executable, "-m", "swarm", *here("logs R uav-2 -f", s.run_id, s.endpoint)],
                             log=printed, cwd=tmp_path)
        first = agent_log.read_text().splitlines()[0]
        assert wait_until(lambda: first in printed.read_text() or follow.poll() is not None, 60), printed.read_text()
        follow.send_signal(signal.SIGINT)  # Ctrl-C
        assert follow.wait(30) == 130 and "Traceback" not in printed.read_text(), printed.read_text()
        assert agent_log.read_text().startswith(printed.read_text().rstrip()), printed.read_text()

        # before the run flies on, each recording observer holds the scene (it has found the run);
        # a serving one says it serves (it may still be looking for the run)
        for text, (obs, cwd, argv) in observers.items():
            ready = _recording(cwd / argv[argv.index("--record") + 1]) if "--record" in argv else _serving(cwd)
            assert wait_until(lambda: obs.poll() is not None or ready(), 90), _log(text, cwd)  # noqa: B023
            assert obs.poll() is None, _log(text, cwd)
        s.resume()
        s.wait_tick(held.tick + 20, timeout=120)
        held = s.hold(held.tick + 70)
        for text, (obs, _, argv) in observers.items():
            if "--serve" in argv:
                port = int(argv[argv.index("--port") + 1])
                assert _listening(port), f"swarm {text}: nothing listens on {port}"
            obs.send_signal(signal.SIGINT)
        for text, (obs, cwd, argv) in observers.items():
            obs.wait(90)
            log = (cwd / "observer.log").read_text()
            assert obs.returncode == 0 and "Traceback" not in log, f"swarm {text}:\n{log}"
            if "--serve" in argv:
                assert f"serving run {s.run_id if '--run' in argv else '(the one found)'}: rerun rerun+http://127.0.0.1:" \
                       f"{argv[argv.index('--port') + 1]}/proxy" in log, log
            if "--record" in argv:
                rrd = cwd / argv[argv.index("--record") + 1]
                assert f"saved run {s.run_id}: rerun {rrd.name}" in log, log
                rows = _rows(rrd)
                assert all(0 < rows.get(f"/world/uav/{i}", 0) <= held.tick + 1 for i in range(5)), (text, rows)

        assert run("kill uav-2 --signal STOP").stdout.startswith("sent SIGSTOP to uav-2 (pid ")
        table = json.loads(run("ps --json -").stdout)
        assert {p["name"]: p["state"] for p in table["processes"]}["uav-2"] == "stopped"
        os.killpg(s.pid("uav-2"), signal.SIGCONT)  # so the stop below finds it awake
        assert run("stop R", timeout=120).stdout.startswith("stopped the run in ")
        assert s.returncode == 130 and s.summary()["outcome"] == "interrupted"

        assert small.wait(240) == 0, (small_dir / "up.log").read_text()[-3000:]
        (summary,) = small_dir.glob("runs/*/summary.json")
        flown = json.loads(summary.read_text())
        assert flown["success"] and (flown["n"], flown["planner"], flown["scenario"]) == (3, "tapf", "open"), flown
