"""What `swarm observe` is asked to do: `ObserveOptions`, checked when made."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from swarm.core.bus import DEFAULT_ENDPOINT
from swarm.core.errors import ConfigError
from swarm.core.ports import RERUN_GRPC_PORT


@dataclass(frozen=True)
class ObserveOptions:
    run: str | None = None  # None: the one run with a live world on the router
    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    record: Path | None = None  # write an .rrd
    serve: bool = False  # serve Rerun's gRPC endpoint for viewers elsewhere
    serve_bind: str = "127.0.0.1"
    serve_port: int = RERUN_GRPC_PORT
    spawn: bool = False  # open a local viewer, a client of the served endpoint (loopback unless --serve)
    memory_limit: str = "512MiB"  # the served recording's buffer and the spawned viewer's memory
    image_hz: float = 5.0  # camera frames per UAV per simulated second; 0: no images at all
    trail_hz: float = 1.0  # trail samples per simulated second
    trail_points: int = 300  # samples a trail keeps
    exit_with_run: bool = False  # exit once the run is over (final status, or the world is gone)
    wait_s: float = 30.0  # how long to wait for the router and for a live run
    user: str | None = None  # Zenoh credentials (a router reachable from elsewhere needs them)
    password: str | None = None
    extra_json5: tuple[tuple[str, str], ...] = ()  # e.g. the TLS root CA
    ident: str = ""  # liveliness id (default: the pid)
    lease_ms: int = 1000  # a frozen observer is dropped by the router after about 0.75 s
    nice: int = 10  # niceness added to this process once its viewer runs: the swarm has the CPU first

    def __post_init__(self) -> None:
        if not (self.record or self.serve or self.spawn):
            raise ConfigError("the observer needs a sink: pass --record FILE.rrd, --serve and/or --spawn")
        if self.image_hz < 0 or self.trail_hz <= 0 or self.trail_points < 2:
            raise ConfigError(f"rates must be positive (image_hz {self.image_hz} >= 0, trail_hz "
                              f"{self.trail_hz} > 0, trail_points {self.trail_points} >= 2)")
