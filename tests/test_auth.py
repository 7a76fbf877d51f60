"""Authentication is on by default, on loopback too: a local process without the run's
credentials cannot even connect to the router, so it cannot publish on swarm keys; the
credentials are per run, in the run folder, mode 0600. `--no-auth` opts out, with a warning."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarm.core import run_config
from swarm.core.messages import Command, Header
from swarm.runtime.launch import UpOptions


def test_auth_is_on_by_default_on_loopback_and_off_only_when_asked():
    cfg, sc, fl = run_config.build("open", 1)
    assert UpOptions(cfg, sc, fl, listen=("tcp/127.0.0.1:7447",)).auth_on is True
    assert UpOptions(cfg, sc, fl, listen=("tcp/127.0.0.1:7447",), auth=False).auth_on is False


def _inject_cmd(s, env: dict[str, str], tmp: Path) -> subprocess.CompletedProcess:
    """A forged command for UAV 0 (2 m/s north-east, stamped far ahead) from a local process."""
    payload = tmp / "forged.bin"
    from swarm.core import codec

    payload.write_bytes(codec.encode(Command(Header(s.run_id, "uav-0", 1, 10**6, 0.0), 0, (2.0, 2.0))))
    return subprocess.run([sys.executable, "-m", "tools.inject", "--run", s.run_id, "--connect", s.endpoint,
                           "--key", "cmd", "--id", "0", "--payload-file", str(payload), "--count", "20"],
                          env={**env, "PYTHONUNBUFFERED": "1"}, capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_a_local_process_without_the_runs_credentials_is_refused(swarm, tmp_path):
    s = swarm(n=1, scenario="open", planner="straight", until_done=False)
    s.wait_tick(5, timeout=120)
    auth = s.run_dir / "auth"
    for name in ("swarm.cred", "observer.cred", "users.txt"):
        assert (auth / name).stat().st_mode & 0o777 == 0o600, name
    assert auth.stat().st_mode & 0o777 == 0o700
    env = {k: v for k, v in os.environ.items() if k != "SWARM_AUTH_FILE"}
    refused = _inject_cmd(s, env, tmp_path)
    assert refused.returncode != 0
    assert "wants the run's credentials" in refused.stderr  # the router refused the session
    # the run's own login still works (swarm.testing's inject reads it from the run folder)
    assert s.inject("cmd", uav=0, kind="garbage", rate_hz=200, duration_s=0.5) > 0
    summary = s.stop()
    assert summary["rejected_by_reason"].get("not_msgpack", 0) > 0


@pytest.mark.slow
def test_no_auth_warns_and_leaves_no_credentials(procs, endpoint, tmp_path):
    d = tmp_path / "run"
    out = procs.run("up", "--n", "1", "--scenario", "open", "--planner", "straight", "--no-auth",
                    "--run-dir", str(d), "--listen", endpoint, timeout=180)
    assert out.returncode == 0, out.stdout
    assert "warning: authentication is off (--no-auth)" in out.stdout
    assert not (d / "auth").exists()
