"""What the benchmark tools share: loopback ports, stopping process groups, percentiles."""

from __future__ import annotations

import os
import signal
import socket
import subprocess

import numpy as np


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_group(proc: subprocess.Popen) -> None:
    """SIGINT, SIGTERM, then SIGKILL to the process group `proc` leads, until it is gone."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            break
        try:
            proc.wait(5)
            break
        except subprocess.TimeoutExpired:
            continue
    try:  # anything left behind in the group
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def stats(values) -> dict:
    """{"p50", "p99", "n"} of a sample (None for an empty one)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {"p50": None, "p99": None, "n": 0}
    return {"p50": float(np.median(v)), "p99": float(np.percentile(v, 99)), "n": int(v.size)}
