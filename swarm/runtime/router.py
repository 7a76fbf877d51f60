"""`swarm router`: the Zenoh router of one swarm, a process of its own.

`swarm up` starts it first and restarts it when it fails; every other process (the supervisor
included) is a client that reconnects to it and declares again what it had. It announces a 1 s
lease, so its clients notice a frozen router within about a second. On SIGHUP it reloads its
credentials and access control (`swarm revoke` sends it after taking a join slot's login away):
it closes its session and opens a new one on the same endpoints, so every link is made again and
a revoked login is refused. `swarm router --help` lists the options.
"""

from __future__ import annotations

import logging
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

    def close(self) -> None:
        self.bus.close()


def serve(opts: RouterOptions) -> int:
    return run_until_stopped(Router(opts))

