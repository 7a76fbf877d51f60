"""The `swarm` command line: the app (app.py), the run commands (run.py), the processes
(processes.py) and the benchmarks (bench.py). Each module registers its commands on import, in
the order `swarm --help` lists them."""

from swarm.cli.app import app, main

from swarm.cli import run  # noqa: F401  isort: skip
from swarm.cli import processes  # noqa: F401  isort: skip
from swarm.cli import bench  # noqa: F401  isort: skip

__all__ = ["app", "main"]
