"""`swarm ls`, `swarm logs` and `swarm stop` on a real run: listed live and then ended with its
outcome, its logs printed, stopped as Ctrl-C would stop it; the version and shell completion."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from conftest import wait_until

# two UAVs 300 m from their slots: the run is still flying when the test stops it, however slow
# the CLI calls before are on a loaded machine (open's 23 s of flight once ended first)
LONG_OPEN = """
name = "long-open"
altitude = 3.0
starts = [[0.0, 0.0], [-3.4641016151377544, 2.0]]
goal_offset = [300.0, 0.0]
"""


@pytest.mark.slow
def test_ls_logs_and_stop_a_live_run(procs, endpoint, tmp_path):
    runs = tmp_path / "runs"
    (tmp_path / "long.toml").write_text(LONG_OPEN)
    up = procs.swarm("up", "--n", "2", "--scenario", str(tmp_path / "long.toml"), "--planner", "straight", "--no-until-done",
                     "--run", "lsrun", "--run-dir", str(runs / "lsrun"), "--listen", endpoint, log=tmp_path / "up.log")
    assert wait_until(lambda: (runs / "lsrun" / "ticks.jsonl").exists() or up.poll() is not None, 120), \
        (tmp_path / "up.log").read_text()
    listed = json.loads(procs.run("ls", "--runs-dir", str(runs), "--json", "-").stdout)
    assert [(r["run_id"], r["state"], r["planner"], r["n"]) for r in listed] == [("lsrun", "running", "straight", 2)]
    names = procs.run("logs", "lsrun", "--runs-dir", str(runs)).stdout
    assert {"world", "router", "uav-0", "uav-1"} <= {ln.split("\t")[0] for ln in names.splitlines()}, names
    bad = procs.run("logs", "lsrun", "uav-7", "--runs-dir", str(runs))
    assert bad.returncode == 1 and bad.stdout.startswith("error: run lsrun has no log of 'uav-7'; choose one of")
    stopped = procs.run("stop", "lsrun", timeout=180)
    assert stopped.returncode == 0, stopped.stdout
    assert up.wait(60) == 130
    agent = procs.run("logs", "lsrun", "uav-0", "--runs-dir", str(runs))
    assert agent.returncode == 0 and agent.stdout == (runs / "lsrun" / "logs" / "uav-0.log").read_text()
    assert "run configuration from the world: planner straight" in agent.stdout
    listed = json.loads(procs.run("ls", "--runs-dir", str(runs), "--json", "-").stdout)
    assert [(r["state"], r["outcome"]) for r in listed] == [("ended", "interrupted")]
    table = procs.run("ls", "--runs-dir", str(runs), "--json", str(tmp_path / "ls.json"))  # a file, and the table
    assert json.loads((tmp_path / "ls.json").read_text()) == listed and "interrupted" in table.stdout
    from swarm.core.provenance import provenance

    assert json.loads((runs / "lsrun" / "summary.json").read_text())["provenance"] == provenance()
    again = procs.run("stop", "lsrun")
    assert again.returncode == 1 and again.stdout.startswith("error: no running swarm with run id 'lsrun'")


def _complete(words: str) -> list[str]:
    env = {**os.environ, "_SWARM_COMPLETE": "complete_bash", "COMP_WORDS": words,
           "COMP_CWORD": str(len(words.split()) - (0 if words.endswith(" ") else 1))}
    out = subprocess.run([sys.executable, "-m", "swarm"], env=env, capture_output=True, text=True, timeout=60)
    return out.stdout.split()


def test_shell_completion_offers_commands_flags_and_choices():
    assert "revoke" in _complete("swarm re") and "up" in _complete("swarm u")
    assert _complete("swarm up --saf") == ["--safety"]
    assert _complete("swarm up --safety ") == ["cbf", "off"]  # and any filter a package registers
    assert _complete("swarm up --restart ") == ["never", "on-failure", "always"]


def test_the_version_names_the_commit(procs):
    from swarm.core.provenance import provenance

    out = procs.run("--version").stdout.strip()
    p = provenance()
    assert out.startswith(f"swarm {p['version']}") and (p["commit"] is None or p["commit"][:12] in out), out


@pytest.mark.parametrize(("argv", "line"), [
    (["observe", "--save", "x.rrd"], "error: --save is called --record now (see `swarm observe --help`)"),
    (["up", "--observe-serve"], "error: --observe-serve is called --serve now (see `swarm up --help`)"),
    (["up", "--observe"], "error: --observe is called --spawn now (see `swarm up --help`)"),
    (["observe", "--until-done"], "error: --until-done is called --exit-with-run now (see `swarm observe --help`)"),
    (["world", "--run", "r", "--start-timeout", "5"], "error: --start-timeout is called --join-timeout now (see "
                                                      "`swarm world --help`)"),
    (["ps", "--save", "x"], "error: No such option: --save (see `swarm ps --help`)"),
    (["ps", "--json"], "error: Option '--json' requires an argument. (--json PATH writes to PATH; --json - to "
                       "standard output)"),
    (["ls", "--json", "no/such/folder/runs.json"], "error: --json no/such/folder/runs.json: there is no folder "
                                                   "'no/such/folder'; create it, or give - for standard output"),
])
def test_a_renamed_or_incomplete_flag_gets_one_error_line(argv, line, capsys):
    from swarm.cli import main

    with pytest.raises(SystemExit) as exited:
        main(argv)
    assert exited.value.code == 1
    assert capsys.readouterr().err.strip().splitlines() == [line]


def test_json_means_a_path_everywhere_and_dash_is_stdout():
    """Every --json of every command takes PATH (- for standard output), never a bare flag."""
    import typer

    from swarm.cli import app

    def leaves(command, path):
        subs = getattr(command, "commands", None)
        if isinstance(subs, dict):
            for name, sub in subs.items():
                yield from leaves(sub, f"{path} {name}")
        else:
            yield path, command

    found = []
    for path, command in leaves(typer.main.get_command(app), "swarm"):
        for param in command.params:
            if "--json" in getattr(param, "opts", ()):
                found.append(path)
                assert not param.is_flag and param.metavar == "PATH", path
    assert {"swarm ps", "swarm ls", "swarm bench mc", "swarm bench agent"} <= set(found)
