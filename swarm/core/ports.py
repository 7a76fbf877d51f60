"""Ports: a free loopback port for a process this one starts, and the project's fixed ones."""

from __future__ import annotations

import socket

RERUN_GRPC_PORT = 9876  # Rerun's own default: an observer's --serve endpoint (rerun+http://HOST:9876/proxy)


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port on `host` that is free now (the OS picks it; another process may take it later)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def free_endpoint(host: str = "127.0.0.1") -> str:
    """A Zenoh TCP endpoint on `host` at a port free now."""
    return f"tcp/{host}:{free_port(host)}"
