"""Raw Zenoh ping-pong through a swarm's router: the transport's own round trip, to set beside
the runtime's command round trip. `python -m tools.pingpong --connect EP --run RUN` echoes
every ping as a pong until stopped; `ping()` measures from another process."""

from __future__ import annotations

import argparse
import threading
import time

from swarm.core import keys
from swarm.core.bus import DEFAULT_ENDPOINT, Bus, SessionConfig

PAYLOAD_BYTES = 256  # about one state message


def pong(run: str, connect: tuple[str, ...]) -> None:
    with Bus(SessionConfig("client", connect=connect), run, "pong") as bus:
        pub = bus.raw_publisher(keys.bench_key(run, "pong"))
        bus.subscribe_raw(keys.bench_key(run, "ping"), lambda _k, data: pub.put(data))
        bus.declare_alive(keys.Role.OBSERVER, "pong")
        threading.Event().wait()


def ping(run: str, connect: tuple[str, ...], stop: threading.Event, period_s: float = 0.005,
         timeout_s: float = 0.5) -> list[float]:
    """Round trips [ms] of pings sent every `period_s` until `stop` is set or a pong fails to
    come back within `timeout_s` (the router or the pong process is gone)."""
    got = threading.Event()
    out: list[float] = []
    with Bus(SessionConfig("client", connect=connect), run, "ping") as bus:
        bus.subscribe_raw(keys.bench_key(run, "pong"), lambda _k, _d: got.set())
        pub = bus.raw_publisher(keys.bench_key(run, "ping"))
        while (keys.Role.OBSERVER, "pong") not in bus.alive_now(keys.Role.OBSERVER, timeout_s=0.5):
            if stop.wait(0.05):
                return out
        payload = bytes(PAYLOAD_BYTES)
        while not stop.is_set():
            got.clear()
            t0 = time.perf_counter()
            pub.put(payload)
            if not got.wait(timeout_s):
                break
            out.append((time.perf_counter() - t0) * 1e3)
            stop.wait(period_s)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--run", required=True)
    ap.add_argument("--connect", action="append", default=None)
    a = ap.parse_args()
    try:
        pong(a.run, tuple(a.connect or [DEFAULT_ENDPOINT]))
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
