"""The transport's floor: what receiving an agent's samples costs with nothing else around.

`python -m tools.zenoh_floor --nbr 8 --ticks 400` starts a Zenoh router, a publisher and a
subscriber, three processes on loopback. Each tick the publisher sends what the world and the
neighbours send an agent (a tick, a state, a camera frame and `--nbr` neighbour states, of the
sizes the codec writes for them) and waits for the subscriber's reply (a command-sized sample);
the subscriber only copies each payload out (no decoding, no planning). Per way of receiving
(`callback`: a direct callback per sample that stores it and wakes the main thread, as
`Bus.subscribe`; `pull`: rings that the main thread drains, as `Bus.inlet`; `bundled`: as
`pull`, but the world's tick, state and frame travel as one sample of their three sizes, one
world message per agent per tick; `ping`: only a tick-sized sample each way, the raw ping the
others' round trip is compared with), with Zenoh's
default runtime and with the agents' one worker (`ONE_WORKER_ENV`), it prints the subscriber's
CPU per tick and per sample, and the round trip. The variants run interleaved, `--rounds` times.
`--idle-subs K` has the subscriber hold K more subscriptions that nothing is sent to, as an
agent holds one per cell of its block (49) of which most are empty.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import threading
import time

import numpy as np

from swarm.core import keys
from swarm.core.bus import ONE_WORKER_ENV, Bus, SessionConfig
from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_port
from tools.common import stats, wait_port

RUN = "floor"
SIZES_BYTES = {"tick": 250, "state": 316, "camera": 65836, "nbr": 158, "cmd": 172}  # codec sizes at n = 10
WARMUP_TICKS = 20
START_S = 60.0  # how long a process of it may take to start on a busy machine
MODES = ("callback", "pull", "bundled", "ping")
WORLD_LEGS = ("tick", "state", "camera")


def _key(leg: str) -> str:
    return keys.bench_key(RUN, f"floor/{leg}")


def _client(endpoint: str) -> Bus:
    return Bus(SessionConfig("client", connect=(endpoint,)), RUN, "floor")


def router(endpoint: str) -> None:
    with Bus(SessionConfig("router", listen=(endpoint,)), RUN, "router"):
        threading.Event().wait()


def _sent(mode: str, n_nbr: int) -> tuple[dict[str, int], int]:
    """What a tick of `mode` sends: the world's samples (leg -> bytes) and the neighbour states."""
    if mode == "ping":
        return {"tick": SIZES_BYTES["tick"]}, 0
    if mode == "bundled":
        return {"world": sum(SIZES_BYTES[leg] for leg in WORLD_LEGS)}, n_nbr
    return {leg: SIZES_BYTES[leg] for leg in WORLD_LEGS}, n_nbr


def publish(endpoint: str, n_nbr: int, ticks: int, mode: str) -> None:
    """Send `ticks` ticks, each answered before the next; print the round trips [ms] as JSON."""
    sizes, n_nbr = _sent(mode, n_nbr)
    with _client(endpoint) as bus:
        pubs = {leg: bus.raw_publisher(_key(leg)) for leg in sizes}
        nbr = [bus.raw_publisher(_key(f"nbr/{j}")) for j in range(n_nbr)]
        answered = threading.Event()
        bus.subscribe_raw(_key("cmd"), lambda _k, _d: answered.set())
        deadline = time.monotonic() + START_S
        while (keys.Role.OBSERVER, "floor-sub") not in bus.alive_now(keys.Role.OBSERVER, timeout_s=0.5):
            if time.monotonic() > deadline:
                raise SystemExit(f"no subscriber within {START_S:.0f} s")
            time.sleep(0.05)
        time.sleep(0.5)  # its subscriptions are declared before its token
        rtt_ms = []
        for k in range(ticks):
            stamp = k.to_bytes(4, "little")
            answered.clear()
            t0 = time.perf_counter()
            for p in nbr:  # the neighbours answer tick k-1 before the world starts tick k
                p.put(stamp + bytes(SIZES_BYTES["nbr"] - 4))
            for leg, p in pubs.items():
                p.put(stamp + bytes(sizes[leg] - 4))
            if not answered.wait(5.0):
                raise SystemExit(f"no reply to tick {k}")
            rtt_ms.append((time.perf_counter() - t0) * 1e3)
        print(json.dumps(rtt_ms[WARMUP_TICKS:]))


def subscribe(endpoint: str, mode: str, n_nbr: int, ticks: int, idle_subs: int = 0) -> None:
    """Receive `ticks` ticks and answer each; print the CPU of this process per tick [ms] after the
    warm-up, with the number of samples a tick, as JSON."""
    sizes, n_nbr = _sent(mode, n_nbr)
    world_legs = tuple(sizes)
    want = len(world_legs) + n_nbr
    with _client(endpoint) as bus:
        reply = bus.raw_publisher(_key("cmd"))
        for c in range(idle_subs):
            bus.raw_inlet(_key(f"idle/{c}/*"))
        if mode == "callback":
            cv = threading.Condition()
            got: dict[int, int] = {}

            def on_sample(_key_expr: str, data: bytes) -> None:
                with cv:
                    k = int.from_bytes(data[:4], "little")
                    got[k] = got.get(k, 0) + 1
                    cv.notify_all()

            for leg in ("tick", "state", "camera", "nbr/*"):
                bus.subscribe_raw(_key(leg), on_sample, direct=True)

            def wait_tick(k: int) -> None:
                with cv:
                    while got.get(k, 0) < want:
                        cv.wait(0.2)
                    del got[k]
        else:
            legs = (*world_legs, "nbr/*")  # as sent: one lane, so in this order
            inlets = {leg: bus.raw_inlet(_key(leg)) for leg in legs}
            need = {**dict.fromkeys(world_legs, 1), "nbr/*": n_nbr}
            have: dict[tuple[str, int], int] = {}

            def count(leg: str, got: list) -> None:
                for _, (_key_expr, data) in got:
                    at = (leg, int.from_bytes(data[:4], "little"))
                    have[at] = have.get(at, 0) + 1

            def wait_tick(k: int) -> None:
                for leg in legs:
                    count(leg, inlets[leg].take())
                for leg in legs:  # block on the first that still misses a sample of tick k
                    while have.get((leg, k), 0) < need[leg]:
                        count(leg, inlets[leg].wait())
                for leg in legs:
                    have.pop((leg, k), None)

        bus.declare_alive(keys.Role.OBSERVER, "floor-sub")
        cpu_s = []
        for k in range(ticks):
            wait_tick(k)
            reply.put(bytes(SIZES_BYTES["cmd"]))
            cpu_s.append(time.process_time())
        per_tick_ms = (cpu_s[-1] - cpu_s[WARMUP_TICKS]) * 1e3 / (ticks - 1 - WARMUP_TICKS)
        print(json.dumps({"cpu_ms_per_tick": per_tick_ms, "samples_per_tick": want}))


def _start(role: str, *args: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "tools.zenoh_floor", "--role", role, *args],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
                            env={**os.environ, **(env or {})})


def measure(mode: str, one_worker: bool, n_nbr: int, ticks: int, idle_subs: int = 0) -> dict:
    """One variant: a fresh router, subscriber and publisher (this process opens no session)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    common = ("--connect", endpoint, "--nbr", str(n_nbr), "--ticks", str(ticks))
    procs = [_start("router", "--connect", endpoint)]
    try:
        if not wait_port(int(endpoint.rsplit(":", 1)[1]), START_S):
            raise SystemExit(f"the router never listened on {endpoint}")
        sub = _start("sub", *common, "--mode", mode, "--idle-subs", str(idle_subs),
                     env=dict(ONE_WORKER_ENV) if one_worker else None)
        procs.append(sub)
        pub = _start("pub", *common, "--mode", mode)
        procs.append(pub)
        pub_out, _ = pub.communicate(timeout=600)
        sub_out, _ = sub.communicate(timeout=30)
        if pub.returncode or sub.returncode:
            raise SystemExit(f"{mode}: publisher exit {pub.returncode}, subscriber exit {sub.returncode}: "
                             f"{pub_out.decode()[-400:]} {sub_out.decode()[-400:]}")
    finally:
        stop_groups(procs)
    got = json.loads(sub_out.decode().strip().splitlines()[-1])
    rtt = stats(json.loads(pub_out.decode().strip().splitlines()[-1]))
    return {"mode": mode, "one_worker": one_worker, "idle_subs": idle_subs, **got,
            "us_per_sample": got["cpu_ms_per_tick"] * 1e3 / got["samples_per_tick"],
            "rtt_ms_p50": rtt["p50"], "rtt_ms_p99": rtt["p99"]}


def run(n_nbr: int, ticks: int, rounds: int, modes: tuple[str, ...] = MODES, idle_subs: tuple[int, ...] = (0,)) -> list[dict]:
    rows = []
    variants = [(mode, one_worker, k) for mode in modes for one_worker in (False, True) for k in idle_subs]
    for r in range(rounds):
        for mode, one_worker, k in variants:
            row = measure(mode, one_worker, n_nbr, ticks, k)
            row["round"] = r
            rows.append(row)
            print(json.dumps(row), flush=True)
    print(f"load average: {os.getloadavg()[0]:.1f}")
    for mode, one_worker, k in variants:
        mine = [x for x in rows if (x["mode"], x["one_worker"], x["idle_subs"]) == (mode, one_worker, k)]
        subs = f", {k} idle subscriptions" if len(idle_subs) > 1 or k else ""
        print(f"{mode:8s} {'one worker' if one_worker else 'default   '}{subs}: "
              f"CPU/tick median {np.median([x['cpu_ms_per_tick'] for x in mine]):.3f} ms "
              f"({np.median([x['us_per_sample'] for x in mine]):.0f} us a sample), "
              f"round trip p50 median {np.median([x['rtt_ms_p50'] for x in mine]):.3f} ms")
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--role", choices=("router", "pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--connect", help=argparse.SUPPRESS)
    ap.add_argument("--mode", choices=MODES, help=argparse.SUPPRESS)
    ap.add_argument("--nbr", type=int, default=8, help="neighbour states a tick (fan-in)")
    ap.add_argument("--ticks", type=int, default=400)
    ap.add_argument("--rounds", type=int, default=3, help="interleaved rounds of every variant")
    ap.add_argument("--idle-subs", default="0", help="subscriptions the subscriber holds that nothing is sent to; "
                    "comma-separated counts are measured interleaved")
    ap.add_argument("--modes", default=",".join(MODES), help=f"ways of receiving to measure, comma-separated ({', '.join(MODES)})")
    a = ap.parse_args()
    modes = tuple(m for m in a.modes.split(",") if m)
    try:
        idle = tuple(int(k) for k in a.idle_subs.split(","))
    except ValueError:
        ap.error(f"--idle-subs {a.idle_subs!r}: give counts, e.g. 0,49")
    if any(k < 0 for k in idle):
        ap.error(f"--idle-subs {a.idle_subs!r}: counts are 0 or more")
    if not modes or any(m not in MODES for m in modes):
        ap.error(f"--modes {a.modes!r}: choose from {', '.join(MODES)}")
    try:
        if a.role == "router":
            router(a.connect)
        elif a.role == "pub":
            publish(a.connect, a.nbr, a.ticks, a.mode)
        elif a.role == "sub":
            subscribe(a.connect, a.mode, a.nbr, a.ticks, idle[0])
        else:
            run(a.nbr, a.ticks, a.rounds, modes, idle)
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
