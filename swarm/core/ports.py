"""Ports: a free loopback port for a process this one starts, and the project's fixed ones."""

from __future__ import annotations

import random
import socket
from pathlib import Path

RERUN_GRPC_PORT = 9876  # Rerun's own default: an observer's --serve endpoint (rerun+http://HOST:9876/proxy)
LOWEST_PORT = 10000  # free_port draws from here up to the OS's ephemeral range
_EPHEMERAL_RANGE = Path("/proc/sys/net/ipv4/ip_local_port_range")


def _ephemeral_low() -> int:
    """The lowest port the OS hands out by itself (to bind(0) and to outgoing connections)."""
    try:
        return int(_EPHEMERAL_RANGE.read_text().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768  # Linux's default


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on `host` that is free now. Drawn at random below the OS's ephemeral range,
    which the OS never hands out by itself: between this call and the bind of the process it is
    for, no outgoing connection or bind(0) takes it (two tests drawing the same one is what is
    left, one in tens of thousands). Where that range starts too low, the OS picks one."""
    low = _ephemeral_low()
    for _ in range(50) if low - LOWEST_PORT > 1000 else ():
        port = random.randrange(LOWEST_PORT, low)
        with socket.socket() as s:
            try:
                s.bind((host, port))
            except OSError:
                continue
            return port
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A Zenoh TCP endpoint on `host` at a port free now."""
    return f"tcp/{host}:{free_port(host)}"
