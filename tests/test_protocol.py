"""The wire protocol as a contract: docs/protocol.md holds the registry's and the message
classes' tables as they are, and a third-party client written from it alone
(examples/clients/listener.py: eclipse-zenoh and msgpack, nothing of this package) decodes a
live swarm, as an observer, exactly as the world recorded it."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest
from conftest import ROOT

from swarm.core.record import read_ticks
from swarm.testing import Swarm

DOC = ROOT / "docs" / "protocol.md"
LISTENER = ROOT / "examples" / "clients" / "listener.py"


def test_the_doc_holds_the_tables_the_code_has():
    out = subprocess.run([sys.executable, str(ROOT / "docs" / "scripts" / "protocol_tables.py")],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    text = DOC.read_text()
    generated = text.split("-->\n\n", 1)[1].split("\n<!-- end of the generated part -->", 1)[0]
    assert generated.strip() == out.strip(), "docs/protocol.md is stale: run docs/scripts/protocol_tables.py"


def test_the_client_imports_nothing_of_the_package():
    imports = re.findall(r"^(?:import|from) (\w+)", LISTENER.read_text(), re.M)
    assert set(imports) <= {"__future__", "argparse", "json", "sys", "threading", "msgpack", "zenoh"}, imports


@pytest.mark.slow
def test_a_third_party_client_reads_a_live_swarm_as_the_world_recorded_it(tmp_path):
    with Swarm(n=3, scenario="open", planner="straight", run_dir=tmp_path / "run") as s:
        listener = subprocess.Popen([sys.executable, str(LISTENER), "--connect", s.endpoint, "--run", s.run_id,
                                     "--auth-file", str(s.run_dir / "auth" / "observer.cred")],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                    start_new_session=True)
        try:
            out, err = listener.communicate(timeout=300)  # it ends with the run
        finally:
            if listener.poll() is None:
                listener.kill()
        summary = s.wait_done(timeout=300)
    assert listener.returncode == 0, err[-2000:]
    assert summary["success"]
    rows = {r.tick: r for r in read_ticks(tmp_path / "run")}
    lines = [ln for ln in out.splitlines() if ln.startswith("uav ")]
    assert len(lines) > 3 * 50, out[-2000:]  # most of the flight, for all three UAVs
    seen = set()
    for ln in lines:
        f = ln.split()
        uav, tick, pos = int(f[1]), int(f[3]), tuple(float(v) for v in f[7:10])
        truth = rows[tick].uav[uav].pos
        assert all(abs(a - b) <= 5e-4 for a, b in zip(pos, truth)), (ln, truth)
        seen.add(uav)
    assert seen == {0, 1, 2}
