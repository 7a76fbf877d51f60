"""Read-only for others: with authentication and access control on the router, a command put
with the observer's credentials is dropped (the UAV's trajectory is unchanged) while the same
put with the swarm's credentials is not; and an observer in another network namespace attaches
over a veth link, records the run, and serves it to a Rerun viewer in the first namespace."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from conftest import Procs, free_port, netns_pair, wait_until

from swarm.analysis import metrics
from swarm.core import security
from swarm.core.errors import ExitCode
from swarm.core.ports import RERUN_GRPC_PORT
from swarm.core.record import read_ticks

pytestmark = pytest.mark.slow

N = 2
RUN_ARGS = ("--until-done", "--planner", "straight", "--safety", "off", "--scenario", "paper")
COLLIDED = ExitCode.NO_SUCCESS  # straight through the paper's obstacles: `swarm up` says so

# Publishes, for every state of UAV 0 it sees, a command for that tick heading north, stamped
# like the agent's own. Counts what it sent into OUT; stops on SIGINT.
# The start of a forging client: argv ENDPOINT RUN CRED_FILE OUT; logs in with CRED_FILE (the
# router may still be starting) as "uav-0", with `sent` to count what it puts.
LOGIN = r"""
import os, sys, time
from swarm.core import codec, keys, security
from swarm.core.bus import Bus, SessionConfig
from swarm.core.errors import BusError
from swarm.core.messages import Command, Header

endpoint, run, cred_file, out = sys.argv[1:5]
cred = security.read_credentials(cred_file)
cfg = SessionConfig("client", connect=(endpoint,), user=cred.user, password=cred.password)
deadline = time.monotonic() + 60
while True:
    try:
        bus = Bus(cfg, run, "uav-0")
        break
    except BusError:
        if time.monotonic() > deadline:
            raise
        time.sleep(0.1)
sent = [0]


def record():  # whole or not at all: a reader never finds the file truncated and empty
    with open(out + ".tmp", "w") as f:
        f.write(str(sent[0]))
    os.replace(out + ".tmp", out)
"""

ATTACKER = LOGIN + r"""
try:
    pub = bus.publisher(keys.CMD, id=0)

    def on_state(s):
        pub.put(Command(Header(run, "uav-0", bus.next_seq(), s.header.tick, s.header.t_sim), 0, (0.0, 2.0)))
        sent[0] += 1

    bus.subscribe(keys.OBS_STATE, on_state, id=0)  # the observer account receives only the observer lanes
    while True:
        time.sleep(0.1)
        record()
except KeyboardInterrupt:
    pass
finally:
    record()
    bus.close()
"""


def swarm_up(procs: Procs, run_dir: Path, endpoint: str, *extra: str) -> None:
    out = procs.run("up", "--n", str(N), *RUN_ARGS, "--run-dir", str(run_dir), "--listen", endpoint, *extra)
    assert out.returncode == COLLIDED, out.stdout[-3000:]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> dict[int, np.ndarray]:
    ps = Procs()
    try:
        d = tmp_path_factory.mktemp("reference")
        swarm_up(ps, d / "run", f"tcp/127.0.0.1:{free_port()}")
        return metrics.trajectories(read_ticks(d / "run"))
    finally:
        ps.stop_all()


def attacked_run(procs: Procs, tmp: Path, user: str) -> tuple[dict[int, np.ndarray], int, dict]:
    """A run with authentication and access control on (loopback, forced by --auth) while a
    client logged in as `user` forges UAV 0's commands."""
    files = security.ensure_credentials(tmp / "auth")  # swarm up reuses these
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    run = f"attack-{user}"
    count = tmp / "sent.txt"
    attacker = procs.start([sys.executable, "-c", ATTACKER, endpoint, run, str(files.credentials(user)), str(count)],
                           log=tmp / "attacker.log")
    swarm_up(procs, tmp / "run", endpoint, "--auth", "--auth-dir", str(tmp / "auth"), "--run", run)
    procs.stop(attacker)
    sent = int(count.read_text()) if count.exists() else 0
    world = json.loads((tmp / "run" / "world.json").read_text())
    return metrics.trajectories(read_ticks(tmp / "run")), sent, world


def test_observer_credentials_cannot_command(procs, tmp_path, reference):
    traj, sent, world = attacked_run(procs, tmp_path, security.OBSERVER_USER)
    assert sent > 50, f"the attacker sent only {sent} commands: {(tmp_path / 'attacker.log').read_text()}"
    for i in reference:
        np.testing.assert_array_equal(traj[i], reference[i])  # every forged put was dropped
    assert world["rejected_by_reason"].get("duplicate", 0) == 0  # none even reached the world


def test_swarm_credentials_can_command(procs, tmp_path, reference):
    """The control: the same attack with full rights does move UAV 0, so the test above can fail."""
    traj, sent, world = attacked_run(procs, tmp_path, security.SWARM_USER)
    assert sent > 50
    assert not np.array_equal(traj[0], reference[0])


# --- another machine: two network namespaces joined by a veth pair ------------------------------


@pytest.fixture
def two_hosts():
    """Namespaces `r` (router side) and `o` (observer side), 10.231.X.1/30 <-> 10.231.X.2/30."""
    yield from netns_pair(("r", "o"), "sw", 231)


def in_ns(ns: str, *cmd: str, private_shm: bool = False) -> list[str]:
    """`cmd` inside namespace `ns`; with `private_shm` also with its own /dev/shm, so nothing
    can pass through shared memory as it could between processes on one machine."""
    if not private_shm:
        return ["ip", "netns", "exec", ns, *cmd]
    script = 'mount -t tmpfs swarm-shm /dev/shm && exec "$@"'
    return ["ip", "netns", "exec", ns, "unshare", "--mount", "--propagation", "private", "sh", "-c", script, "sh", *cmd]


def rrd_rows(path: Path) -> tuple[Counter, Counter]:
    from rerun.chunk import RrdReader

    rows, static = Counter(), Counter()
    for ch in RrdReader(path).stream():
        (static if ch.is_static else rows)[ch.entity_path] += ch.num_rows
    return rows, static


@pytest.mark.netns
def test_observer_attaches_from_another_namespace(procs, tmp_path, two_hosts):
    ns, addr = two_hosts
    files = security.ensure_credentials(tmp_path / "auth")
    router = f"tcp/{addr['r']}:7447"
    run = "remote"
    py = sys.executable
    home = tmp_path / "home"
    home.mkdir()
    env = {"HOME": str(home)}

    # no credentials: refused at the door (a machine of its own: no local run whose login it could find)
    elsewhere = {**env, "SWARM_STATE_DIR": str(tmp_path / "other-host-state")}
    refused = procs.start(in_ns(ns["o"], py, "-m", "swarm", "observe", "--connect", router, "--run", run,
                                "--record", str(tmp_path / "refused.rrd"), "--wait", "0"), log=tmp_path / "refused.log",
                          env=elsewhere)

    obs = procs.start(in_ns(ns["o"], py, "-m", "swarm", "observe", "--connect", router, "--run", run,
                            "--auth-file", str(files.credentials("observer")), "--record", str(tmp_path / "remote.rrd"),
                            "--serve", "--bind", addr["o"], "--port", str(RERUN_GRPC_PORT), "--exit-with-run", "--wait", "120",
                            private_shm=True), log=tmp_path / "observer.log", env=elsewhere)
    swarm = procs.start(in_ns(ns["r"], py, "-m", "swarm", "up", "--n", str(N), *RUN_ARGS, "--run", run,
                              "--run-dir", str(tmp_path / "run"), "--listen", router,
                              "--auth-dir", str(tmp_path / "auth")), log=tmp_path / "up.log", env=env)
    assert wait_until(lambda: "serving run" in (tmp_path / "observer.log").read_text() or obs.poll() is not None,
                      120), "observer did not start serving"
    assert obs.poll() is None, (tmp_path / "observer.log").read_text()
    # a Rerun viewer on the router's side pulls the served recording across the link
    from swarm.observer.sinks import rerun_executable

    viewer = procs.start(in_ns(ns["r"], rerun_executable(), f"rerun+http://{addr['o']}:{RERUN_GRPC_PORT}/proxy",
                               "--save", str(tmp_path / "pulled.rrd"), "--bind", "127.0.0.1", "--port",
                               str(free_port())), log=tmp_path / "viewer.log", env={**env, "CI": "1"})

    assert swarm.wait(240) == COLLIDED, (tmp_path / "up.log").read_text()[-3000:]
    up_log = (tmp_path / "up.log").read_text()
    assert "attach from another machine" in up_log and "--auth-file observer.cred" in up_log
    assert obs.wait(60) == 0, (tmp_path / "observer.log").read_text()
    procs.stop(viewer)  # SIGINT: it finishes the file
    assert refused.wait(60) == 1
    assert "credentials" in (tmp_path / "refused.log").read_text()

    published = read_ticks(tmp_path / "run")[:-1]
    rows, static = rrd_rows(tmp_path / "remote.rrd")
    for i in range(N):
        assert 0 < rows[f"/world/uav/{i}"] <= len(published)
        assert rows[f"/world/uav/{i}/camera/depth"] > 0
    assert static["/world/obstacles/cylinders"] == 1
    pulled, pulled_static = rrd_rows(tmp_path / "pulled.rrd")
    for i in range(N):
        assert pulled[f"/world/uav/{i}"] > 0, sorted(pulled)
    assert pulled_static["/world/obstacles/cylinders"] == 1
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["arrived"] == list(range(N))


def _certificates(folder: Path) -> tuple[Path, Path, Path]:
    """A throw-away CA and a router certificate for 127.0.0.1 signed by it (openssl CLI)."""
    folder.mkdir()
    ca_key, ca, key, csr, cert, ext = (folder / n for n in ("ca.key", "ca.pem", "router.key", "router.csr",
                                                             "router.pem", "ext.cnf"))
    ext.write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
    for cmd in (["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", ca_key, "-out", ca, "-days", "2",
                 "-subj", "/CN=swarm-test-ca"],
                ["req", "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-out", csr, "-subj", "/CN=localhost"],
                ["x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key, "-CAcreateserial", "-out", cert,
                 "-days", "2", "-extfile", ext]):
        res = subprocess.run(["openssl", *map(str, cmd)], capture_output=True, text=True, timeout=60)
        assert res.returncode == 0, res.stderr
    return ca, cert, key


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")
def test_observer_attaches_over_tls(procs, tmp_path):
    ca, cert, key = _certificates(tmp_path / "tls")
    files = security.ensure_credentials(tmp_path / "auth")
    local, tls = f"tcp/127.0.0.1:{free_port()}", f"tls/127.0.0.1:{free_port()}"
    obs = procs.start([sys.executable, "-m", "swarm", "observe", "--connect", tls, "--run", "tls",
                       "--auth-file", str(files.credentials("observer")), "--tls-ca", str(ca),
                       "--record", str(tmp_path / "tls.rrd"), "--exit-with-run", "--wait", "120"],
                      log=tmp_path / "observer.log")
    swarm_up(procs, tmp_path / "run", local, "--listen", tls, "--tls-cert", str(cert), "--tls-key", str(key),
             "--auth", "--auth-dir", str(tmp_path / "auth"), "--run", "tls")
    assert obs.wait(60) == 0, (tmp_path / "observer.log").read_text()
    rows, _ = rrd_rows(tmp_path / "tls.rrd")
    assert all(rows[f"/world/uav/{i}"] > 0 for i in range(N)), sorted(rows)
