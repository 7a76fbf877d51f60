"""Import boundaries (Zenoh only in swarm/core/bus.py, PyBullet only in world/, Rerun only in
swarm/observer/, msgpack only in the codec) are enforced by ruff's banned-api rule; this runs it."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_finds_no_boundary_or_lint_violation():
    out = subprocess.run([sys.executable, "-m", "ruff", "check", "--output-format", "concise", "."],
                         cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def test_import_linter_keeps_the_layers():
    """The layer contracts in pyproject.toml ([tool.importlinter]): entry points > tools > runtime >
    world and the observer (neither importing the other) > analysis > agents > core, and world
    never importing agents."""
    out = subprocess.run([str(Path(sys.executable).parent / "lint-imports"), "--no-cache"], cwd=ROOT,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "0 broken" in out.stdout


def test_pure_modules_import_no_transport_or_renderer():
    code = ("import sys, agents.planners, agents.perception, agents.neighbours, agents.types, swarm.analysis.metrics, "
            "world.barrier; "
            "bad = {'zenoh', 'pybullet', 'rerun'} & set(sys.modules); print(sorted(bad))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
