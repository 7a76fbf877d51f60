"""`swarm router`: the Zenoh router of one swarm, a process of its own.

`swarm up` starts it first and restarts it when it fails; every other process (the supervisor
included) is a client that reconnects to it and declares again what it had. It announces a 1 s
lease, so its clients notice a frozen router within about a second. `swarm router
--help` lists the options.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

from swarm.core import keys, security
from swarm.core.bus import Bus, SessionConfig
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
    json5: tuple[tuple[str, str], ...] = ()
    if o.auth_dir is not None:
        files = security.AuthFiles(o.auth_dir, o.auth_dir / security.DICTIONARY_FILE)
        json5 = security.router_json5(files, o.tls)
    return SessionConfig("router", listen=o.listen, lease_ms=LEASE_MS, extra_json5=json5)


class Router:
    def __init__(self, opts: RouterOptions):
        self.bus = Bus(router_config(opts), opts.run, "router")
        self.bus.declare_alive(keys.Role.ROUTER, 0)
        log.info("routing on %s", ", ".join(opts.listen))

    def run(self) -> int:
        while True:  # the session's own threads route; the supervisor's SIGINT ends this
            time.sleep(1.0)

    def close(self) -> None:
        self.bus.close()


def serve(opts: RouterOptions) -> int:
    return run_until_stopped(Router(opts))

