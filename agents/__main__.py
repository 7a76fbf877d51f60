"""`python -m agents ARGS`: an agent process as a process table starts it (`swarm up`, `swarm
join`), without the command line interface.

A run starts one agent per UAV, so what an agent imports it pays n times: typer 0.29 checks
every option through pydantic, and the CLI brings rich and every command's module: through
`python -m swarm agent` an agent holds about 11 MB more (docs/scale.md). So a table row runs
this module, which takes only the options a row gives
(--run, --id, --connect, --exit-with-parent, --checkpoint, --resume) and runs the same
`agents.uav.serve`. A person runs `swarm agent`, which also takes --planner, --safety and --set.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from agents.uav import AgentOptions, serve
from swarm.core.bus import DEFAULT_ENDPOINT
from swarm.core.errors import SwarmError
from swarm.core.lifecycle import exit_when_orphaned, setup_logging


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, as every user error (argparse's own: usage and exit 2)
        sys.stderr.write(f"error: {message} (python -m agents takes a process table's options; "
                         "to run an agent yourself, see `swarm agent --help`)\n")
        sys.exit(1)


def parse(argv: list[str] | None = None) -> tuple[AgentOptions, bool]:
    """The agent's options and whether it stops with its parent."""
    p = _Parser(prog="python -m agents", add_help=False)
    p.add_argument("--run", required=True)
    p.add_argument("--id", type=int, required=True, dest="uav_id")
    p.add_argument("--connect", action="append")
    p.add_argument("--exit-with-parent", action="store_true")
    p.add_argument("--checkpoint", type=Path)
    p.add_argument("--resume", action="store_true")
    a = p.parse_args(argv)
    return AgentOptions(run=a.run, uav_id=a.uav_id, connect=tuple(a.connect or [DEFAULT_ENDPOINT]),
                        checkpoint=a.checkpoint, resume=a.resume), a.exit_with_parent


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as swarm/__main__.py, and for the same reason
    opts, with_parent = parse(argv)
    setup_logging()
    if with_parent:
        exit_when_orphaned()
    try:
        return serve(opts)
    except SwarmError as exc:
        sys.stderr.write(f"error: {exc}\n")
        return 1


if __name__ == "__main__":
    sys.exit(main())
