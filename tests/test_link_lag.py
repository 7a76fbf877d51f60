"""Realtime over bad links, with real processes: one router and the world, some agents on a
good link and the others behind a slow, lossy or cut one. What is asserted comes from the run's
summary (collisions, arrivals), never from wall-clock budgets.

* upstream delay (100 ms, 300 ms) for half the agents: one host, their router link through
  `tools/relay.py` (it delays what they send, not what they receive);
* 10 % loss and a 2 s partition: the far agents in a second network namespace, a `tc` BPF
  filter on both ends of the veth link (this kernel has no netem); skipped with the reason where
  namespaces cannot be made (they need root).

`fly` is also what docs/safety.md's lag table was measured with; it starts the router again
whenever it exits, as `swarm up` does."""

from __future__ import annotations

import contextlib
import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import Procs, free_port, netns_pair, wait_until

from swarm.core.record import read_ticks

pytestmark = pytest.mark.slow

N = 6
FAR = (3, 4, 5)  # the agents behind the bad link
SCENARIO = "circle-6"  # every UAV flies through the centre: the filter must act on stale neighbours
SETS = ("time_limit_factor=6",)  # circle-6's nominal 8 s is short; a braked run still ends
DROP_10_PERCENT = "5,32 0 0 4294963256,148 0 0 10,21 0 1 0,6 0 0 2,6 0 0 0"  # random u32 % 10 == 0: drop
DROP_ALL = "1,6 0 0 2"


def fly(procs: Procs, d: Path, up_ms: float = 0.0, down_ms: float = 0.0, *, scenario: str = SCENARIO,
        n: int = N, far: tuple[int, ...] = FAR, sets: tuple[str, ...] = SETS, ns: dict | None = None,
        addr: dict | None = None, during=None, timeout_s: float = 300.0, seed: int = 0,
        noise: str = "off") -> dict:
    """One realtime run: router, world and the near agents side `r`, the far agents side `a`
    dialling the router through a relay adding `up_ms` to what they send and `down_ms` to what
    they receive. Sides are network namespaces `ns` (addresses `addr`) or, without them, this
    host's loopback. `during(world_process)` runs once the world has recorded its first tick.
    Returns summary.json."""
    d.mkdir(parents=True, exist_ok=True)
    run = f"lag{free_port()}"
    host = addr["r"] if addr else "127.0.0.1"
    router = f"tcp/{host}:{free_port() if not addr else 7447}"
    relay_port = free_port()
    py = sys.executable

    def on(side: str, *cmd: str) -> list[str]:
        return (["ip", "netns", "exec", ns[side]] if ns else []) + [py, "-m", *cmd]

    stop_keeping = threading.Event()
    keeper = _keep_running(procs, on("r", "swarm", "router", "--run", run, "--listen", router), d / "router", stop_keeping)
    try:
        procs.start(on("a", "tools.relay", "--listen", f"127.0.0.1:{relay_port}", "--to", router.removeprefix("tcp/"),
                       "--delay-ms", str(up_ms), "--down-delay-ms", str(down_ms)), log=d / "relay.log")
        assert wait_until(lambda: "relaying" in (d / "relay.log").read_text(), 30), (d / "relay.log").read_text()
        time.sleep(1.0)  # the router listens before anyone dials
        world = procs.start(on("r", "swarm", "world", "--run", run, "--connect", router, "--scenario", scenario,
                               "--n", str(n), "--clock", "realtime", "--run-dir", str(d / "run"),
                               "--seed", str(seed), "--noise", noise,
                               *[a for s in sets for a in ("--set", s)]), log=d / "world.log")
        for i in range(n):
            side, ep = ("a", f"tcp/127.0.0.1:{relay_port}") if i in far else ("r", router)
            procs.start(on(side, "swarm", "agent", "--run", run, "--id", str(i), "--connect", ep), log=d / f"uav-{i}.log")
        if during is not None:
            assert wait_until(lambda: (d / "run" / "ticks.jsonl").exists() or world.poll() is not None, 120)
            during(world)
        code = world.wait(timeout_s)
    finally:  # before the processes are stopped, or the keeper would start the router again
        stop_keeping.set()
        keeper.join()
    assert code == 0, (d / "world.log").read_text()[-3000:]
    return json.loads((d / "run" / "summary.json").read_text())


def _keep_running(procs: Procs, cmd: list[str], log: Path, stop: threading.Event) -> threading.Thread:
    """Start `cmd` (log LOG.log, then LOG-1.log, ...) and again each time it exits, as `swarm up`
    does for its router, until `stop`."""

    def keep() -> None:
        p, k = procs.start(cmd, log=log.with_suffix(".log")), 0
        while not stop.wait(0.5):
            if p.poll() is not None:
                k += 1
                p = procs.start(cmd, log=log.with_name(f"{log.name}-{k}.log"))

    t = threading.Thread(target=keep, name="router-keeper", daemon=True)
    t.start()
    return t


def _safe(s: dict, run_dir: Path) -> None:
    """No contact. On one the message also holds the first collision's last ten ticks (the
    record goes with the test's temporary folder, and a realtime run is not flown again alike)."""
    # the message is built only when the assertion fails
    assert s["collisions"] == {"obstacle": 0, "uav": 0}, f"{s}\n{_collision_trace(run_dir)}"


def _collision_trace(run_dir: Path, before: int = 10) -> str:
    rows = read_ticks(run_dir)
    at = next((k for k, r in enumerate(rows) if any(e.kind == "collision" for e in r.events)), None)
    if at is None:
        return "no collision event in the record"
    hits = [e for e in rows[at].events if e.kind == "collision"]
    ids = {e.uav_id for e in hits} | {e.other_id for e in hits if e.other is not None and e.other.value == "uav"}
    what = [f"uav {e.uav_id} with {e.other.value if e.other else 'something'} {e.other_id} ({e.detail})" for e in hits]
    lines = [f"collision at tick {rows[at].tick}: {', '.join(what)}"]
    for r in rows[max(0, at - before):at + 1]:
        for u in r.uav:
            if u.id in ids:
                cmd = "none" if u.cmd is None else f"({u.cmd[0]:.2f}, {u.cmd[1]:.2f})"
                lines.append(f"  tick {r.tick} uav {u.id}: pos ({u.pos[0]:.2f}, {u.pos[1]:.2f}) vel ({u.vel[0]:.2f}, "
                             f"{u.vel[1]:.2f}) cmd {cmd} filter {u.filter} mode {u.mode}")
    return "\n".join(lines)


@pytest.mark.parametrize("up_ms", [100, 300])
def test_realtime_flies_safely_with_one_hosts_uplink_delayed(procs, tmp_path, up_ms):
    s = fly(procs, tmp_path, up_ms)
    _safe(s, tmp_path / "run")
    assert s["arrived"] == list(range(N)), s["reason"]


# --- loss and partition: the far agents in a second network namespace -----------------------


def _tc(ns: str, veth: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", "netns", "exec", ns, "tc", *args], capture_output=True, text=True, timeout=30)


@contextlib.contextmanager
def lossy_link():
    """Namespaces `r` (router, world, near agents) and `a` (far agents), a clsact qdisc on each
    end of the veth link; yields (ns, addr, veth) and deletes both namespaces after."""
    veths: dict[str, str] = {}

    def steps(side, ns, veth):
        veths[side] = veth
        return (("ip", "netns", "exec", ns, "tc", "qdisc", "add", "dev", veth, "clsact"),)

    pair = netns_pair(("r", "a"), "lg", 233, steps)
    ns, addr = next(pair)
    try:
        yield ns, addr, veths
    finally:
        pair.close()


@pytest.fixture
def link():
    if shutil.which("tc") is None:
        pytest.skip("needs `tc` for a lossy link")
    with lossy_link() as ends:
        yield ends


def _drop(ns: dict, veth: dict, bytecode: str | None) -> None:
    """Every packet arriving on either end of the link goes through `bytecode` (None: none)."""
    for side in ("r", "a"):
        _tc(ns[side], veth[side], "filter", "del", "dev", veth[side], "ingress")
        if bytecode is not None:
            res = _tc(ns[side], veth[side], "filter", "add", "dev", veth[side], "ingress", "bpf", "da",
                      "bytecode", bytecode)
            assert res.returncode == 0, res.stderr


@pytest.mark.netns
def test_realtime_flies_safely_with_10_percent_loss(procs, tmp_path, link):
    ns, addr, veth = link
    _drop(ns, veth, DROP_10_PERCENT)
    s = fly(procs, tmp_path, ns=ns, addr=addr)
    _safe(s, tmp_path / "run")


@pytest.mark.netns
def test_realtime_flies_safely_through_a_2_s_partition_of_one_agent(procs, tmp_path, link):
    ns, addr, veth = link

    def cut(world):
        time.sleep(2.0)  # the swarm is flying towards the centre
        _drop(ns, veth, DROP_ALL)
        time.sleep(2.0)
        _drop(ns, veth, None)

    s = fly(procs, tmp_path, far=(0,), ns=ns, addr=addr, during=cut)
    _safe(s, tmp_path / "run")
    cut_off = [e.kind for r in read_ticks(tmp_path / "run") for e in r.events if e.uav_id == 0]
    assert {"silent", "lost"} & set(cut_off), cut_off  # the partition was real


def fly_every_fault(procs: Procs, d: Path, ns: dict, addr: dict, veth: dict, seed: int) -> dict:
    """The far agents 100 ms behind on what they send, 10 % of the link's packets lost both ways,
    and the link cut for 2 s while the swarm flies to the centre; noisy sensing drawn from `seed`.
    The loss begins with the first tick, once every agent has joined."""

    def cut(world):
        _drop(ns, veth, DROP_10_PERCENT)
        time.sleep(2.0)
        _drop(ns, veth, DROP_ALL)
        time.sleep(2.0)
        _drop(ns, veth, DROP_10_PERCENT)

    return fly(procs, d, 100, ns=ns, addr=addr, during=cut, seed=seed, noise="on")


@pytest.mark.netns
def test_realtime_flies_safely_through_delay_loss_and_a_partition_at_once(procs, tmp_path, link):
    s = fly_every_fault(procs, tmp_path, *link, seed=0)
    _safe(s, tmp_path / "run")
    cut_off = [e.kind for r in read_ticks(tmp_path / "run") for e in r.events if e.uav_id in FAR]
    assert {"silent", "lost"} & set(cut_off), cut_off
    # realtime lanes drop, so the cut link held back no one else: with blocking lanes the router
    # stalled for everyone, and in 3 of 8 runs the near agents starved and hovered to the time limit
    assert s["arrived"] == list(range(N)), s["reason"]


def _every_fault_runs(out: Path, seeds: range) -> None:
    """One run of `fly_every_fault` per seed, each in fresh namespaces (needs root)."""
    import tempfile

    for seed in seeds:
        procs = Procs()
        t0 = time.monotonic()
        with lossy_link() as (ns, addr, veth):
            try:
                s = fly_every_fault(procs, Path(tempfile.mkdtemp(dir=out)), ns, addr, veth, seed)
            finally:
                procs.stop_all()
        print(json.dumps({"faults": "100 ms up, 10 % loss, 2 s partition", "seed": seed, "dynamics": s["dynamics"],
                          "noise": s["noise"], "arrived": s["arrived"], "lost": s["lost"],
                          "collisions": s["collisions"], "min_separation_m": s["min_separation_m"],
                          "min_clearance_m": s["min_clearance_m"], "infeasible": s["filter_infeasible"]["total"],
                          "sim_time_s": s["sim_time_s"], "wall_s": round(time.monotonic() - t0, 1),
                          "reason": s["reason"]}), flush=True)


def main() -> None:
    """`python tests/test_link_lag.py OUT SCENARIO DELAY_MS...`: one run per upstream delay,
    one JSON line each (what docs/safety.md's lag table holds). `python tests/test_link_lag.py
    OUT every-fault A:B`: `fly_every_fault` for seeds A to B-1 (as root)."""
    import tempfile

    if sys.argv[2] == "every-fault":
        a, b = sys.argv[3].split(":")
        _every_fault_runs(Path(sys.argv[1]), range(int(a), int(b)))
        return
    out, scenario, delays = Path(sys.argv[1]), sys.argv[2], [float(a) for a in sys.argv[3:]]
    for ms in delays:
        procs = Procs()
        t0 = time.monotonic()
        try:
            s = fly(procs, Path(tempfile.mkdtemp(dir=out)), ms, scenario=scenario,
                    sets=SETS if scenario == SCENARIO else ())
        finally:
            procs.stop_all()
        print(json.dumps({"scenario": scenario, "up_delay_ms": ms, "arrived": s["arrived"],
                          "collisions": s["collisions"], "sim_time_s": s["sim_time_s"],
                          "min_separation_m": s["min_separation_m"], "infeasible": s["filter_infeasible"]["total"],
                          "wall_s": round(time.monotonic() - t0, 1), "reason": s["reason"]}), flush=True)


if __name__ == "__main__":
    main()
