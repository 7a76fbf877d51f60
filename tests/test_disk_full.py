"""A run folder on a disk that fills up mid-run (a real 64 KiB tmpfs): `swarm up` prints one
`error:` line naming the folder and the fix, stops every child and exits 2 within seconds; the
rows written before stay readable. Needs root for the mount; skips with the reason otherwise."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest
from conftest import pid_alive

from swarm.core.record import read_ticks

pytestmark = pytest.mark.slow


@pytest.fixture
def small_disk(tmp_path):
    mnt = tmp_path / "small"
    mnt.mkdir()
    res = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({res.stderr.strip() or res.returncode}); needs root")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], check=False)


def _run_pids(run_id: str) -> list[int]:
    """Processes whose command line names this run (the supervisor's children)."""
    found = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if run_id.encode() in (d / "cmdline").read_bytes():
                    found.append(int(d.name))
            except OSError:
                continue
    return found


def test_a_full_disk_ends_the_run_with_one_error_line_and_nothing_left_running(procs, endpoint, small_disk):
    run_dir = small_disk / "run"
    # the open scenario's 232 rows of 3 UAVs need about 125 KB: the disk fills mid-flight
    out = procs.run("up", "--n", "3", "--scenario", "open", "--run", "diskfull", "--run-dir", str(run_dir),
                    "--listen", endpoint, timeout=180)
    assert out.returncode == 2, out.stdout
    errors = [line for line in out.stdout.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, out.stdout
    assert "No space left on device" in errors[0] and str(run_dir) in errors[0] and "--run-dir" in errors[0]
    assert "Traceback" not in out.stdout
    assert [p for p in _run_pids("diskfull") if pid_alive(p)] == []
    rows = read_ticks(run_dir)                         # what was written stays readable
    assert 0 < len(rows) < 232 and [r.tick for r in rows] == list(range(len(rows)))
