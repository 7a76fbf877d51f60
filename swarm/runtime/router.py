"""`swarm router`: the Zenoh router of one swarm, a process of its own.

`swarm up` starts it first and restarts it when it fails; every other process (the supervisor
included) is a client that reconnects to it and declares again what it had. A panic in one of
Zenoh's own threads is a failure too: the process would go on with part of its routing gone (seen
with eclipse-zenoh 1.10.2 under link faults), so the router watches its stderr for Rust's panic
line and exits (`watch_stderr`). It announces a 1 s
lease, so its clients notice a frozen router within about a second. On SIGHUP it reloads its
credentials and access control (`swarm revoke` sends it after taking a join slot's login away):
it closes its session and opens a new one on the same endpoints, so every link is made again and
a revoked login is refused. `swarm router --help` lists the options.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from swarm.core import keys, security
from swarm.core.bus import Bus, SessionConfig
from swarm.core.errors import BusError
from swarm.core.lifecycle import run_until_stopped

log = logging.getLogger("router")

LEASE_MS = 1000  # announced to clients: a frozen router is noticed within about a second
PANIC_MARK = b"panicked at"  # Rust's panic hook writes "thread 'NAME' panicked at FILE:LINE:COL" to stderr


class StderrWatch:
    """This process's stderr (fd 2) through a pipe that a thread copies on to where it went
    before; `panicked` is set once Rust's panic line passes. `close` puts fd 2 back and lets the
    thread copy what is left."""

    def __init__(self) -> None:
        self.panicked = threading.Event()
        self.dropped_bytes = 0  # what the log could not take; a writer to a full pipe would block
        read_fd, write_fd = os.pipe()
        self._out = os.dup(2)
        os.dup2(write_fd, 2)
        os.close(write_fd)
        self._thread = threading.Thread(target=self._copy, args=(read_fd,), name="stderr-watch", daemon=True)
        self._thread.start()

    def _copy(self, read_fd: int) -> None:
        tail = b""
        while chunk := os.read(read_fd, 65536):
            if PANIC_MARK in tail + chunk:
                self.panicked.set()
            tail = chunk[-len(PANIC_MARK):]
            try:
                os.write(self._out, chunk)
            except OSError:  # the log cannot take it (a full disk): counted, and the pipe kept drained
                self.dropped_bytes += len(chunk)
        os.close(read_fd)

    def close(self) -> None:
        os.dup2(self._out, 2)  # the pipe's last writer gone: the thread reads to its end
        self._thread.join(timeout=2.0)


@dataclass(frozen=True)
class RouterOptions:
    run: str
    listen: tuple[str, ...]
    auth_dir: Path | None = None  # credentials folder (swarm/core/security.py); None: no authentication
    tls: security.TlsFiles | None = None


def router_config(o: RouterOptions) -> SessionConfig:
    """The listener's TLS files take effect with or without authentication."""
    files = None if o.auth_dir is None else security.AuthFiles(o.auth_dir, o.auth_dir / security.DICTIONARY_FILE)
    return SessionConfig("router", listen=o.listen, lease_ms=LEASE_MS, extra_json5=security.router_json5(files, o.tls))


class Router:
    def __init__(self, opts: RouterOptions):
        self.o = opts
        self._reload = threading.Event()
        self.bus = self._open()
        self._stderr = StderrWatch()  # after a failed open, the error goes straight to the log
        signal.signal(signal.SIGHUP, lambda signum, frame: self._reload.set())

    def _open(self, retry_s: float = 10.0) -> Bus:
        """The router's session; a port the closed session still holds is tried again for `retry_s`."""
        deadline = time.monotonic() + retry_s
        while True:
            try:
                bus = Bus(router_config(self.o), self.o.run, "router")
                break
            except BusError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        bus.declare_alive(keys.Role.ROUTER, 0)
        log.info("routing on %s", ", ".join(self.o.listen))
        return bus

    def run(self) -> int:
        while True:  # the session's own threads route; the supervisor's SIGINT ends this
            if self._reload.wait(1.0):
                self._reload.clear()
                log.warning("SIGHUP: reloading the credentials and access control; every link is made again")
                self.bus.close()
                self.bus = self._open()
            if self._stderr.panicked.is_set():
                log.error("a thread of Zenoh's router panicked (above): exiting, so that a new router takes over")
                return 1

    def close(self) -> None:
        self.bus.close()
        self._stderr.close()
        if self._stderr.dropped_bytes:
            log.warning("%d bytes of this process's stderr could not be written to its log", self._stderr.dropped_bytes)


def serve(opts: RouterOptions) -> int:
    return run_until_stopped(Router(opts))

