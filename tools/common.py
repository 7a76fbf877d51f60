"""What the benchmark tools share: their list options (--n 1,3,5, --seed A:B, ...) and percentiles."""

from __future__ import annotations

import socket
import time

import numpy as np

from swarm.core import scenario as scenarios
from swarm.core.errors import ConfigError


def stats(values) -> dict:
    """{"p50", "p99", "n"} of a sample (None for an empty one)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"p50": None, "p99": None, "n": 0}
    return {"p50": float(np.median(v)), "p99": float(np.percentile(v, 99)), "n": int(v.size)}


def parse_list(text: str, what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise ConfigError(f"{what} {text!r} is empty; give one or more comma-separated values")
    return items


def parse_seeds(text: str) -> range:
    """`A:B`, the half-open range A, A+1, ..., B-1, or one seed `A`."""
    a, sep, b = text.partition(":")
    try:
        lo = int(a)
        hi = int(b) if sep else lo + 1
    except ValueError:
        raise ConfigError(f"--seed {text!r}; write A:B (seeds A to B-1) or one integer") from None
    if not 0 <= lo < hi:
        raise ConfigError(f"--seed {text!r} is empty or negative; write A:B with 0 <= A < B")
    return range(lo, hi)


def parse_ns(text: str) -> list[int]:
    out = []
    for item in parse_list(text, "--n"):
        try:
            n = int(item)
        except ValueError:
            raise ConfigError(f"--n {item!r} is not an integer; write e.g. --n 1,3,5") from None
        if not 1 <= n <= scenarios.MAX_UAVS:
            raise ConfigError(f"--n {n} is out of range; choose 1 to {scenarios.MAX_UAVS}")
        out.append(n)
    return out


def wait_port(port: int, timeout_s: float) -> bool:
    """Whether something listens on 127.0.0.1:`port` within `timeout_s`."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False
