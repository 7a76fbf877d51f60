"""Shared fixtures: free loopback ports and subprocesses that are always stopped."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port  # noqa: F401  the tests import it from here

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(autouse=True)
def _private_state_dir(tmp_path, monkeypatch):
    """Each test's swarms register in their own folder, so `swarm ps` finds only them."""
    monkeypatch.setenv("SWARM_STATE_DIR", str(tmp_path / "state"))


@pytest.fixture
def endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"
    except OSError:
        return False


class FakeClock:
    """A `swarm.core.clock.Clock` that moves only when a test sets `t` or something sleeps."""

    def __init__(self, t: float = 0.0):
        self.t = t

    def now_s(self) -> float:
        return self.t

    def sleep_s(self, seconds: float) -> None:
        self.t += max(0.0, seconds)


class Procs:
    """Starts commands in their own process groups; `stop_all` kills every group it started."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, args: list[str], log: Path | None = None, *, stderr: int = subprocess.STDOUT,
              **kw) -> subprocess.Popen:
        out = open(log, "wb") if log else subprocess.PIPE
        p = subprocess.Popen(args, stdout=out, stderr=stderr, start_new_session=True,
                             cwd=kw.pop("cwd", ROOT), env={**os.environ, "PYTHONUNBUFFERED": "1", **kw.pop("env", {})}, **kw)
        self.procs.append(p)
        return p

    def swarm(self, *args: str, log: Path | None = None) -> subprocess.Popen:
        return self.start([sys.executable, "-m", "swarm", *args], log=log)

    def run(self, *args: str, timeout: float = 240.0, stderr: int = subprocess.STDOUT,
            **kw) -> subprocess.CompletedProcess:
        """Run `swarm ARGS` to its end (stderr in stdout unless `stderr=subprocess.PIPE`; `cwd`,
        `env` as for `start`); stop its whole group if it outlives `timeout`."""
        p = self.start([sys.executable, "-m", "swarm", *args], stderr=stderr, **kw)
        try:
            out, err = p.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop(p)
            out, _ = p.communicate()
            raise AssertionError(f"swarm {' '.join(args)} ran past {timeout} s:\n{out.decode(errors='replace')[-3000:]}") from None
        return subprocess.CompletedProcess(p.args, p.returncode, out.decode(errors="replace"),
                                           (err or b"").decode(errors="replace"))

    @staticmethod
    def stop(p: subprocess.Popen) -> None:
        stop_groups([p], 5.0)

    def stop_all(self) -> None:
        stop_groups(self.procs, 5.0)


@pytest.fixture
def procs():
    ps = Procs()
    try:
        yield ps
    finally:
        ps.stop_all()


def wait_until(pred, timeout_s: float, step_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(step_s)
    return pred()


def _sh(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(args, capture_output=True, text=True, timeout=30)


def netns_pair(sides: tuple[str, str], prefix: str, subnet: int, extra_steps=lambda side, ns, veth: ()):
    """Two network namespaces joined by a veth pair, standing for two hosts: yields ({side: ns},
    {side: address}) with 10.<subnet>.X.1 and .2/30; `extra_steps(side, ns, veth)` adds commands
    per side (a lossy filter). Skips where namespaces cannot be made; deletes both afterwards."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2 (`ip`)")
    tag = f"{os.getpid() % 100000}"
    ns = {s: f"{prefix}{s}{tag}" for s in sides}
    x = os.getpid() % 250
    addr = {s: f"10.{subnet}.{x}.{k + 1}" for k, s in enumerate(sides)}
    veth = {s: f"v{prefix}{s}{tag}"[:15] for s in sides}
    made = []
    try:
        for side in sides:
            res = _sh("ip", "netns", "add", ns[side])
            if res.returncode != 0:
                pytest.skip(f"cannot create a network namespace here: {res.stderr.strip()}")
            made.append(ns[side])
        steps = [("ip", "link", "add", veth[sides[0]], "type", "veth", "peer", "name", veth[sides[1]])]
        for side in sides:
            steps += [("ip", "link", "set", veth[side], "netns", ns[side]),
                      ("ip", "-n", ns[side], "addr", "add", f"{addr[side]}/30", "dev", veth[side]),
                      ("ip", "-n", ns[side], "link", "set", veth[side], "up"),
                      ("ip", "-n", ns[side], "link", "set", "lo", "up"),
                      *extra_steps(side, ns[side], veth[side])]
        for step in steps:
            res = _sh(*step)
            if res.returncode != 0:
                pytest.skip(f"cannot set up the veth link ({' '.join(step)}): {res.stderr.strip()}")
        yield ns, addr
    finally:
        for name in made:  # deleting a namespace deletes its end of the veth pair
            _sh("ip", "netns", "del", name)
