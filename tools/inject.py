"""Bad input for fault-injection tests: publishes malformed or hostile samples on a running
swarm's keys at a given rate, for a given time, then exits.

    python -m tools.inject --connect tcp/127.0.0.1:7447 --run RUN --key cmd --id 0 \
        --kind garbage --rate 10000 --duration 2

    python -m tools.inject --run RUN --key cmd --id 0 --payload-file sample.bin --count 1

    python -m tools.inject --run RUN --serve     # one session, one JSON request a line on stdin

With --serve (how `swarm.testing.Swarm.inject` uses it: one injector per swarm, not a process
per call) each request line is {"key", "id", "kinds" or "payload_hex", "rate", "duration",
"count"} (answered {"sent": N}), {"hold": K} (hold a lockstep world before tick K: answered
{"held": the world's word} once it holds, or why not) or {"resume": true}; an answer that
cannot be given is {"error": "one line"}. It exits at the end of its input.

Kinds: garbage (random bytes), wrong_shape (valid msgpack, not the message), nan, inf, huge
(an oversized array), future_tick (a valid message stamped far ahead), other_id (a valid
command for another UAV's id on this key), wrong_run (a valid message of another run),
spoofed (a valid message claiming another sender).
"""

from __future__ import annotations

import argparse
import json
import queue
import random
import sys
import time

import numpy as np

from swarm.core import codec, keys
from swarm.core.bus import DEFAULT_ENDPOINT, Bus, SessionConfig
from swarm.core.errors import SwarmError
from swarm.core.messages import (
    Camera,
    Command,
    EventKind,
    Header,
    Hold,
    NeighbourState,
    Tick,
    UavState,
)

KINDS = ("garbage", "wrong_shape", "nan", "inf", "huge", "future_tick", "other_id", "wrong_run", "spoofed")
TOPICS = {"cmd": keys.CMD, "state": keys.STATE, "camera": keys.CAMERA, "nbr": keys.NBR, "tick": keys.TICK}


def _valid(topic: keys.Topic, run: str, uav_id: int, tick: int, sender: str):
    h = Header(run, sender, 1, tick, tick * 0.1)
    if topic is keys.CMD:
        return Command(h, uav_id, (2.0, 2.0))
    if topic is keys.STATE:
        return UavState(h, uav_id, (0.0, 0.0, 3.0), (0.0, 0.0, 0.0), 0.0, (0.0, 0.0), (1.0, 1.0))
    if topic is keys.CAMERA:
        img = np.zeros((128, 128), np.uint16)
        return Camera(h, uav_id, (0.0, 0.0, 3.0), 0.0, 64.0, 64.0, 64.0, 63.0, 0.1, 30.0, img, img)
    if topic is keys.NBR:
        return NeighbourState(h, uav_id, (0.0, 0.0, 3.0), (0.0, 0.0, 0.0))
    return Tick(h, 0.1)


def payloads(kind: str, topic: keys.Topic, run: str, uav_id: int, rng: random.Random) -> bytes:
    """One bad sample of `kind` for `topic` (each call may differ)."""
    sender = "world" if topic in (keys.STATE, keys.CAMERA, keys.TICK) else f"uav-{uav_id}"
    if kind == "garbage":
        return rng.randbytes(rng.randint(1, 200))
    if kind == "wrong_shape":
        return codec.pack_wire(rng.choice([[1, 2, 3], {"header": 5}, {"header": {"run": run}, "uav_id": "x"}]))
    wire = codec.to_wire(_valid(topic, run, uav_id, 5, sender))
    if kind in ("nan", "inf"):
        value = float("nan") if kind == "nan" else float("inf")
        wire["header"]["t_sim"] = value
        return codec.pack_wire(wire)
    if kind == "huge":
        wire["header"]["sender"] = "x" * 100_000
        return codec.pack_wire(wire)
    if kind == "future_tick":
        wire["header"]["tick"] = 10**9
        return codec.pack_wire(wire)
    if kind == "other_id":
        wire["uav_id"] = uav_id + 1
        return codec.pack_wire(wire)
    if kind == "wrong_run":
        wire["header"]["run"] = run + "-other"
        return codec.pack_wire(wire)
    if kind == "spoofed":
        wire["header"]["sender"] = "intruder"
        return codec.pack_wire(wire)
    raise ValueError(kind)


def inject(run: str, connect: tuple[str, ...], key: str, uav_id: int, kinds: list[str],
           rate_hz: float, duration_s: float, seed: int = 0, payload: bytes | None = None,
           count: int | None = None) -> int:
    """Publish `kinds` of bad samples (or the given `payload`) at `rate_hz` for `duration_s`, or
    until `count` samples are sent; returns how many were."""
    with Bus(SessionConfig("client", connect=connect), run, "inject") as bus:
        return _publish(bus, run, key, uav_id, kinds, rate_hz, duration_s, random.Random(seed), payload, count)


def _publish(bus: Bus, run: str, key: str, uav_id: int, kinds: list[str], rate_hz: float, duration_s: float,
             rng: random.Random, payload: bytes | None, count: int | None) -> int:
    topic = TOPICS[key]
    values = {"id": uav_id, "cx": 0, "cy": 0}
    pub = bus.raw_publisher(keys.key(topic, run, **{f: values[f] for f in topic.fields}))
    sent = 0
    period = 1.0 / rate_hz
    t_end = time.monotonic() + duration_s
    t_next = time.monotonic()
    while time.monotonic() < t_end and (count is None or sent < count):
        pub.put(payload if payload is not None else payloads(kinds[sent % len(kinds)], topic, run, uav_id, rng))
        sent += 1
        t_next += period
        delay = t_next - time.monotonic()
        if delay > 0:
            time.sleep(delay)
    return sent


HOLD_ANSWER_S = 120.0  # how long a hold waits for the world's answer, unless the request says [s]


def serve(run: str, connect: tuple[str, ...], seed: int = 0) -> None:
    """Answer one JSON request a line from stdin on one session (see the module docstring)."""
    rng = random.Random(seed)
    held: queue.Queue[str] = queue.Queue()
    with Bus(SessionConfig("client", connect=connect), run, "inject") as bus:
        bus.subscribe(keys.EVENTS, lambda e: held.put(e.detail) if e.kind == EventKind.HELD.value else None)
        hold = bus.publisher(keys.HOLD)
        print(json.dumps({"ready": True}), flush=True)
        for line in sys.stdin:
            try:
                r = json.loads(line)
                if "hold" in r or "resume" in r:
                    at = -1 if "resume" in r else int(r["hold"])
                    while not held.empty():
                        held.get_nowait()
                    hold.put(Hold(Header(run, "inject", bus.next_seq(), 0, 0.0), at))
                    wait_s = float(r.get("timeout", HOLD_ANSWER_S))
                    answer = {"resumed": True} if at < 0 else {"held": held.get(timeout=wait_s)}
                    print(json.dumps(answer), flush=True)
                    continue
                if r["key"] not in TOPICS:
                    raise ValueError(f"key {r['key']!r}; choose one of {', '.join(sorted(TOPICS))}")
                kinds = r.get("kinds") or list(KINDS)
                unknown = [k for k in kinds if k not in KINDS]
                if unknown:
                    raise ValueError(f"kind {unknown[0]!r}; choose one of {', '.join(KINDS)}")
                payload = bytes.fromhex(r["payload_hex"]) if r.get("payload_hex") is not None else None
                sent = _publish(bus, run, r["key"], int(r.get("id", 0)), kinds, float(r.get("rate", 1000.0)),
                                float(r.get("duration", 2.0)), rng, payload, r.get("count"))
                print(json.dumps({"sent": sent}), flush=True)
            except queue.Empty:
                print(json.dumps({"error": "the world did not answer the hold in time"}), flush=True)
            except (ValueError, KeyError, TypeError) as exc:  # a bad request: answered, the injector goes on
                print(json.dumps({"error": f"{type(exc).__name__}: {exc}"}), flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--run", required=True)
    ap.add_argument("--connect", action="append", default=None)
    ap.add_argument("--serve", action="store_true", help="answer JSON requests on stdin, one session")
    ap.add_argument("--key", choices=sorted(TOPICS))
    ap.add_argument("--id", type=int, default=0)
    ap.add_argument("--kind", action="append", choices=KINDS, default=None, help="repeatable; default all")
    ap.add_argument("--rate", type=float, default=1000.0, help="samples per second")
    ap.add_argument("--duration", type=float, default=2.0, help="seconds")
    ap.add_argument("--payload-file", default=None, help="send these bytes instead of --kind samples")
    ap.add_argument("--count", type=int, default=None, help="stop after this many samples")
    a = ap.parse_args()
    connect = tuple(a.connect or [DEFAULT_ENDPOINT])
    if a.serve:
        try:
            serve(a.run, connect)
        except SwarmError as exc:
            sys.exit(f"error: {exc}")
        return
    if a.key is None:
        ap.error("--key is required without --serve")
    payload = None
    if a.payload_file is not None:
        with open(a.payload_file, "rb") as f:
            payload = f.read()
    try:
        n = inject(a.run, connect, a.key, a.id, a.kind or list(KINDS), a.rate,
                   a.duration, payload=payload, count=a.count)
    except SwarmError as exc:  # e.g. the router refused this session: one line, no traceback
        sys.exit(f"error: {exc}")
    print(f"sent {n} samples on {a.key}")


if __name__ == "__main__":
    main()
