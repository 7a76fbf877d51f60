"""`python -m agents`: the agent process as a process table starts it, without the CLI."""

import subprocess
import sys
from pathlib import Path

from agents.__main__ import parse
from swarm.runtime.supervisor import child_argv


def test_a_table_row_starts_an_agent_without_the_cli_and_every_other_process_through_it():
    assert child_argv("agent", ("--run", "r", "--id", "2")) == [sys.executable, "-m", "agents", "--run", "r", "--id", "2"]
    assert child_argv("world", ("--run", "r")) == [sys.executable, "-m", "swarm", "world", "--run", "r"]


def test_the_options_a_row_gives_become_the_agents_options():
    opts, with_parent = parse(["--run", "r-1", "--id", "3", "--connect", "tcp/127.0.0.1:1", "--connect",
                               "tcp/127.0.0.1:2", "--exit-with-parent", "--checkpoint", "/tmp/c.json", "--resume"])
    assert (opts.run, opts.uav_id, opts.connect) == ("r-1", 3, ("tcp/127.0.0.1:1", "tcp/127.0.0.1:2"))
    assert (opts.checkpoint, opts.resume, with_parent) == (Path("/tmp/c.json"), True, True)
    opts, with_parent = parse(["--run", "r-1", "--id", "0"])
    assert (opts.connect, opts.checkpoint, opts.resume, with_parent) == (("tcp/127.0.0.1:7447",), None, False, False)


def test_a_bad_option_is_one_line_naming_the_command_a_person_runs(procs):
    p = procs.start([sys.executable, "-m", "agents", "--run", "r", "--id", "three"])
    out, _ = p.communicate(timeout=120)
    text = out.decode()
    assert p.returncode == 1 and "Traceback" not in text
    assert text.strip().splitlines() == [
        "error: argument --id: invalid int value: 'three' (python -m agents takes a process table's options; "
        "to run an agent yourself, see `swarm agent --help`)"]


def test_an_agent_process_loads_neither_the_cli_nor_its_libraries():
    # what keeps an agent about 11 MB smaller than through `python -m swarm agent` (docs/scale.md)
    code = "import sys, agents.__main__; print(sorted(m for m in ('typer', 'pydantic', 'rich', 'swarm.cli') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
