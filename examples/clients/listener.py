"""A third-party client of a running swarm: prints every UAV's state, as an observer sees it.

It uses nothing of the swarm's package: only `eclipse-zenoh` and `msgpack`, and what
docs/protocol.md says (the keys, the message fields, the msgpack layout, the schema rule, the
observer login). Run it against a swarm:

    python examples/clients/listener.py --connect tcp/127.0.0.1:7447 --run R \
        --auth-file runs/R/auth/observer.cred [--count 100]

Each line: `uav ID tick K t T pos X Y Z vel VX VY VZ mode M`. It exits after --count lines, or
at the end of the run (a Status with done true), or on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading

import msgpack
import zenoh

SCHEMA_VERSION = 1  # the version this client reads (docs/protocol.md: the schema rule)


def config(connect: str, user: str | None, password: str | None) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if user is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    return conf


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--connect", required=True, help="the swarm's router, e.g. tcp/HOST:7447")
    ap.add_argument("--run", required=True, help="the run id")
    ap.add_argument("--auth-file", default=None, help="a credentials file holding user:password")
    ap.add_argument("--count", type=int, default=None, help="exit after this many states")
    a = ap.parse_args()
    user = password = None
    if a.auth_file is not None:
        with open(a.auth_file, encoding="utf-8") as f:
            user, _, password = f.read().strip().partition(":")
    printed, done, lock = [0], threading.Event(), threading.Lock()
    skipped: set[str] = set()

    def on_state(sample: zenoh.Sample) -> None:
        msg = msgpack.unpackb(sample.payload.to_bytes(), raw=False)
        header = msg["header"]
        if header.get("schema", 1) != SCHEMA_VERSION:  # another version: not read, said once
            if str(sample.encoding) not in skipped:
                skipped.add(str(sample.encoding))
                print(f"skipping schema {header.get('schema')} ({sample.encoding})", file=sys.stderr)
            return
        x, y, z = msg["pos_world"]
        vx, vy, vz = msg["vel_world"]
        with lock:
            if done.is_set():
                return
            print(f"uav {msg['uav_id']} tick {header['tick']} t {header['t_sim']:.1f} pos {x:.3f} {y:.3f} {z:.3f} "
                  f"vel {vx:.3f} {vy:.3f} {vz:.3f} mode {msg.get('mode', 'flying')}", flush=True)
            printed[0] += 1
            if a.count is not None and printed[0] >= a.count:
                done.set()

    def on_status(sample: zenoh.Sample) -> None:
        if msgpack.unpackb(sample.payload.to_bytes(), raw=False).get("done"):
            done.set()

    with zenoh.open(config(a.connect, user, password)) as session:
        session.declare_subscriber(f"swarm/{a.run}/obs/uav/*/state", on_state)
        session.declare_subscriber(f"swarm/{a.run}/world/status", on_status)
        try:
            done.wait()
        except KeyboardInterrupt:
            pass


if __name__ == "__main__":
    main()
