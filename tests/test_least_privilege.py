"""Least privilege across hosts: each join slot has its own login, and the router lets it put only
the agent keys of its own UAV ids and hold only their tokens; the world still checks what it can
(sender, tick, bounds); `swarm revoke` takes a slot away from a live run; TLS takes effect with or
without authentication."""

from __future__ import annotations

import json
import math
import os
import shutil
import sys
import time
from pathlib import Path

import pytest
from conftest import free_port, wait_until
from test_remote_attach import LOGIN, _certificates, in_ns, two_hosts  # noqa: F401  (a fixture)

from swarm.core import keys, security
from swarm.core.bus import Bus, SessionConfig
from swarm.core.errors import BusError, ConfigError
from swarm.core.record import read_ticks
from swarm.runtime.join import join_instructions, parse_hosts, plan_slots

# --- plain data ------------------------------------------------------------------------------

def test_hosts_plan_one_slot_per_host_and_every_id_once():
    assert parse_hosts("B=3-5,C=6,7") == {"B": (3, 4, 5), "C": (6, 7)}
    assert plan_slots("0-2", "B=3-5,C=6-8", 9) == ((0, 1, 2), {"B": (3, 4, 5), "C": (6, 7, 8)})
    assert plan_slots(None, "B=3-4", 5) == ((0, 1, 2), {"B": (3, 4)})  # the rest fly here
    assert plan_slots("0-2", None, 5) == ((0, 1, 2), {"remote": (3, 4)})  # one slot for the rest
    assert plan_slots(None, None, 5) == (None, {})
    for agents, hosts, match in (("0-2", "B=2-4", "share UAV 2"), ("0-1", "B=3-4", "UAVs 2 are neither"),
                                 (None, "B=3,C=3", "in both B and C"), (None, "B=3-7", "does not exist"),
                                 (None, "3-4", "NAME=IDS"), (None, "B=3,B=4", "named twice"),
                                 (None, "a.b=3", "host name")):
        with pytest.raises(ConfigError, match=match):
            plan_slots(agents, hosts, 5)
    lines = join_instructions(("tcp/10.0.0.1:7447",), "R", {"B": (3, 4)}, True, "h")
    assert lines[-1] == "  swarm join --connect tcp/10.0.0.1:7447 --run R --agents 3-4 --auth-file join-B.cred"


def test_each_slot_has_its_own_login_and_only_its_own_keys(tmp_path):
    files = security.ensure_credentials(tmp_path / "auth", {"B": (3, 4), "C": (5,)})
    users = [ln.split(":")[0] for ln in files.dictionary.read_text().splitlines()]
    assert users == ["swarm", "observer", "join-B", "join-C"]
    assert security.read_slots(files.folder) == {"B": (3, 4), "C": (5,)}
    for p in (files.credentials("join-B"), files.folder / security.SLOTS_FILE):
        assert p.stat().st_mode & 0o777 == 0o600
    acl = security.access_control(security.read_slots(files.folder))
    rules = {r["id"]: r for r in acl["rules"]}
    policy = next(p for p in acl["policies"] if p["subjects"] == ["join-B"])
    ingress = [rules[r] for r in policy["rules"] if "ingress" in rules[r]["flows"]]
    puts = sorted(k for r in ingress if "put" in r["messages"] for k in r["key_exprs"])
    assert puts == sorted(f"swarm/*/{k}" for i in (3, 4) for k in (f"uav/{i}/cmd", f"nbr/*/*/{i}", f"uav/{i}/debug"))
    tokens = [k for r in ingress if "liveliness_token" in r["messages"] for k in r["key_exprs"]]
    assert tokens == ["swarm/*/alive/uav/3", "swarm/*/alive/uav/4"]
    # revoked: the login, its dictionary line and its rules go; the other slot keeps its own
    assert security.revoke(files.folder, "B") == (3, 4)
    assert not files.credentials("join-B").exists()
    assert [ln.split(":")[0] for ln in files.dictionary.read_text().splitlines()] == ["swarm", "observer", "join-C"]
    assert [p["id"] for p in security.access_control(security.read_slots(files.folder))["policies"]] == \
        ["swarm", "observer", "join-C"]
    with pytest.raises(ConfigError, match="no host 'B' in this run's join slots; choose one of C"):
        security.revoke(files.folder, "B")


def test_tls_takes_effect_without_authentication_too():
    tls = security.TlsFiles(Path("/c.pem"), Path("/k.pem"))
    entries = dict(security.router_json5(None, tls))
    assert json.loads(entries["transport/link/tls/listen_certificate"]) == "/c.pem"
    assert "access_control" not in entries


# --- a real router ---------------------------------------------------------------------------

def test_the_router_lets_a_slot_act_only_for_its_own_uavs(tmp_path):
    """Real router, real access control, two slots: what B may publish for its UAV 3 reaches the
    world's side; its commands, neighbour states, debug and tokens for A's UAV 0 or C's UAV 5 do
    not, and C cannot act for B either."""
    files = security.ensure_credentials(tmp_path / "auth", {"B": (3,), "C": (5,)})
    ep = f"tcp/127.0.0.1:{free_port()}"
    run = "acl"
    cred = {u: security.read_credentials(files.credentials(u)) for u in ("swarm", "join-B", "join-C")}
    login = lambda u: SessionConfig("client", connect=(ep,), user=cred[u].user, password=cred[u].password)  # noqa: E731
    router = Bus(SessionConfig("router", listen=(ep,), extra_json5=security.router_json5(files)), run, "supervisor")
    world = Bus(login("swarm"), run, "world")
    joined = {"B": Bus(login("join-B"), run, "uav-3"), "C": Bus(login("join-C"), run, "uav-5")}
    try:
        got: list[tuple[str, bytes]] = []  # (key, the host that put it)
        alive: list[tuple[str, str, bool]] = []
        world.subscribe_raw(f"{keys.ROOT}/{run}/**", lambda k, b: got.append((k, b)))
        world.watch_alive(lambda role, i, up: alive.append((role.value, i, up)))
        time.sleep(0.5)

        def agent_keys(i: int) -> list[str]:
            return [keys.key(keys.CMD, run, id=i), keys.key(keys.NBR, run, cx=1, cy=-2, id=i),
                    keys.key(keys.DEBUG, run, id=i)]

        own = {"B": agent_keys(3), "C": agent_keys(5)}
        forged = {"B": agent_keys(0) + agent_keys(5) + [keys.key(keys.TICK, run), keys.key(keys.STATE, run, id=3)],
                  "C": agent_keys(0) + agent_keys(3)}
        for host, bus in joined.items():
            for k in own[host] + forged[host]:
                bus.raw_publisher(k).put(host.encode())
        joined["B"].declare_alive(keys.Role.UAV, 3)
        joined["B"].declare_alive(keys.Role.UAV, 0)  # "reviving" A's UAV: dropped
        joined["C"].declare_alive(keys.Role.UAV, 3)  # acting for B: dropped
        mine = {(k, h.encode()) for h in own for k in own[h]}
        assert wait_until(lambda: mine <= set(got), 10), got
        assert wait_until(lambda: ("uav", "3", True) in alive, 10), alive
        time.sleep(1.0)
        assert not {(k, h.encode()) for h in forged for k in forged[h]} & set(got), got
        assert ("uav", "0", True) not in alive and alive.count(("uav", "3", True)) == 1, alive
    finally:
        for b in (*joined.values(), world, router):
            b.close()


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is not installed")
def test_a_tls_listener_without_authentication_refuses_plain_tcp(procs, tmp_path):
    ca, cert, key = _certificates(tmp_path / "tls")
    port = free_port()
    procs.swarm("router", "--run", "tlsonly", "--listen", f"tls/127.0.0.1:{port}", "--tls-cert", str(cert),
                "--tls-key", str(key), log=tmp_path / "router.log")
    tls_client = SessionConfig("client", connect=(f"tls/127.0.0.1:{port}",),
                               extra_json5=security.client_tls_json5(ca))
    bus = None
    deadline = time.monotonic() + 60
    while bus is None:  # the router process takes a moment to listen
        try:
            bus = Bus(tls_client, "tlsonly", "probe")
        except BusError:
            assert time.monotonic() < deadline, (tmp_path / "router.log").read_text()
            time.sleep(0.2)
    bus.close()
    with pytest.raises(BusError):
        Bus(SessionConfig("client", connect=(f"tcp/127.0.0.1:{port}",)), "tlsonly", "plain").close()


# --- real swarms across two network namespaces -----------------------------------------------

# Logs in with a join slot's credentials and, for every state of UAV 0 it sees (on the observer
# lane: a join login reads what an observer reads), puts well-formed commands stamped with that
# tick: for A's UAV 0 and C's UAV 4 as their agents would, and for its own UAV 3 with a wrong
# sender, a future tick, another UAV's id in the payload and an out-of-bounds velocity. Runs
# until SIGINT; keeps how many it sent in OUT, rewritten every 0.2 s.
FORGER = LOGIN + r"""
pubs = {i: bus.raw_publisher(keys.key(keys.CMD, run, id=i)) for i in (0, 3, 4)}


def put(i, sender, tick, t, uav, vel):
    h = Header(run, sender, bus.next_seq(), tick, t)
    pubs[i].put(codec.encode(Command(h, uav, vel)))
    sent[0] += 1


def bad_velocity(i, tick, t):
    wire = codec.to_wire(Command(Header(run, "uav-3", bus.next_seq(), tick, t), 3, (0.0, 0.0)))
    wire["vel_cmd_xy"] = [1e9, 0.0]
    pubs[i].put(codec.pack_wire(wire))
    sent[0] += 1


def on_state(s):
    k, t = s.header.tick, s.header.t_sim
    put(0, "uav-0", k, t, 0, (0.0, 2.0))  # A's UAV: the router drops it
    put(4, "uav-4", k, t, 4, (0.0, 2.0))  # C's UAV: the router drops it
    put(3, "uav-0", k, t, 3, (0.0, 2.0))  # its own key, another sender: wrong_sender
    put(3, "uav-3", k + 1000, t, 3, (0.0, 2.0))  # its own UAV, far ahead: future_tick
    put(3, "uav-0", k, t, 0, (0.0, 2.0))  # its own key, UAV 0 in the payload: refused
    bad_velocity(3, k, t)  # out of bounds: refused by the codec


bus.subscribe(keys.OBS_STATE, on_state, id=0)
try:
    while True:
        record()  # as it goes: the count is there however the forger is stopped
        time.sleep(0.2)
except KeyboardInterrupt:
    pass
finally:
    record()
    bus.close()
"""

N, HERE = 5, "0-2"
RUN_ARGS = ("--n", str(N), "--agents", HERE, "--hosts", "B=3,C=4", "--scenario", "open", "--planner", "oapf",
            "--until-done", "--join-timeout", "120")


def _path_m(rows, uav: int) -> float:
    pts = [r.uav[uav].pos for r in rows]
    return sum(math.dist(a[:2], b[:2]) for a, b in zip(pts, pts[1:]))


def _fly(procs, tmp_path, ns, addr, name: str, *extra: str, during=None) -> tuple[int, Path]:
    """Host A (namespace r) flies UAVs 0-2; hosts B and C (namespace o) join with their own
    logins; `during(run_dir, run)` runs once the run has started. Returns up's exit code and its folder."""
    # the pid: two suites at once must not register the same run id on one machine
    run, py, d = f"lp-{name}-{os.getpid()}", sys.executable, tmp_path / name
    router = f"tcp/{addr['r']}:7447"
    env = {"HOME": str(tmp_path / "home")}
    up = procs.start(in_ns(ns["r"], py, "-m", "swarm", "up", *RUN_ARGS, *extra, "--run", run, "--listen", router,
                           "--run-dir", str(d / "a")), log=d.with_suffix(".a.log"), env=env)
    auth = d / "a" / "auth"
    assert wait_until(lambda: (auth / "join-C.cred").exists() or up.poll() is not None, 120), \
        d.with_suffix(".a.log").read_text()
    a_log = d.with_suffix(".a.log")
    assert wait_until(lambda: "swarm join" in a_log.read_text() or up.poll() is not None, 120), a_log.read_text()
    assert f"swarm join --connect {router} --run {run} --agents 3 --auth-file join-B.cred" in a_log.read_text()
    joins = {h: procs.start(in_ns(ns["o"], py, "-m", "swarm", "join", "--connect", router, "--run", run,
                                  "--auth-file", str(auth / f"join-{h}.cred"), "--run-dir", str(d / h)),
                            log=d.with_suffix(f".{h}.log"), env=env) for h in ("B", "C")}
    if during is not None:
        assert wait_until(lambda: (d / "a" / "ticks.jsonl").exists() or up.poll() is not None, 180), a_log.read_text()
        during(d, run, joins)
    code = up.wait(400)
    return code, d


@pytest.mark.slow
@pytest.mark.netns
def test_a_forger_with_a_joined_hosts_login_steers_nothing_but_its_own(procs, tmp_path, two_hosts):  # noqa: F811
    """Realtime, two joined hosts each with their own login, a forger holding B's: the run ends in
    success, UAVs 0 and 4 fly the path of the untouched run within 3 %, the forged commands for B's
    own UAV are refused by the world and counted, and each host's agents flew."""
    ns, addr = two_hosts
    router = f"tcp/{addr['r']}:7447"
    code, clean = _fly(procs, tmp_path, ns, addr, "clean", "--clock", "realtime")
    assert code == 0, clean.with_suffix(".a.log").read_text()[-3000:]
    forger: list = []

    def forge(d, run, joins):
        script = tmp_path / "forger.py"
        script.write_text(FORGER)
        forger.append(procs.start(in_ns(ns["o"], sys.executable, str(script), router, run,
                                        str(d / "a" / "auth" / "join-B.cred"), str(tmp_path / "sent")),
                                  log=tmp_path / "forger.log"))

    code, forged = _fly(procs, tmp_path, ns, addr, "forged", "--clock", "realtime", during=forge)
    procs.stop(forger[0])
    assert code == 0, forged.with_suffix(".a.log").read_text()[-3000:]
    sent = int((tmp_path / "sent").read_text())
    assert sent > 200, (tmp_path / "forger.log").read_text()
    s = json.loads((forged / "a" / "summary.json").read_text())
    assert s["success"] is True and s["arrived"] == list(range(N))
    reasons = s["rejected_by_reason"]
    for reason in ("wrong_sender", "future_tick", "id_mismatch", "out_of_range"):
        assert reasons.get(reason, 0) > 0, reasons  # B's own UAV: the world's checks still hold
    for uav in (0, 4):
        ours, theirs = _path_m(read_ticks(forged / "a"), uav), _path_m(read_ticks(clean / "a"), uav)
        print(f"UAV {uav}: {ours:.6f} m forged, {theirs:.6f} m untouched")  # docs/security.md quotes these
        # realtime paths vary with the load (1.6 % with two suites and a grid beside it); a
        # forged 2 m/s sideways command flown would add metres
        assert abs(ours - theirs) <= 0.03 * theirs, f"UAV {uav} flew {ours:.2f} m, untouched {theirs:.2f} m"
    print(f"forger sent {sent}; the world refused {reasons}")
    for host, uav in (("B", 3), ("C", 4)):
        assert (forged / host / "logs" / f"uav-{uav}.log").exists()


@pytest.mark.slow
@pytest.mark.netns
def test_revoking_a_host_mid_run_loses_exactly_its_uavs(procs, tmp_path, two_hosts):  # noqa: F811
    ns, addr = two_hosts
    revoked: list[str] = []

    def revoke(d, run, joins):
        assert wait_until(lambda: len(read_ticks(d / "a")) > 40, 120)
        bad = procs.run("revoke", run, "D", "--auth-dir", str(d / "a" / "auth"), timeout=60)
        assert bad.returncode == 1 and "error: no host 'D' in this run's join slots; choose one of B, C" in bad.stdout
        out = procs.run("revoke", run, "B", "--auth-dir", str(d / "a" / "auth"), timeout=60)
        assert out.returncode == 0, out.stdout
        revoked.append(out.stdout)
        assert joins["B"].wait(120) != 0  # its router's login is refused from now on

    # the run's folder is found by `swarm revoke` through the state folder both share
    code, d = _fly(procs, tmp_path, ns, addr, "revoked", during=revoke)
    assert "revoked host B" in revoked[0], revoked
    s = json.loads((d / "a" / "summary.json").read_text())
    assert s["lost"] == [3], s
    assert s["arrived"] == [0, 1, 2, 4] and s["collisions"] == {"obstacle": 0, "uav": 0}, s
    assert code == 2  # a lost UAV: the run did not succeed
    assert not (d / "a" / "auth" / "join-B.cred").exists()
