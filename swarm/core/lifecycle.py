"""Process lifecycle helpers shared by every child process."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from enum import Enum
from typing import Protocol

from swarm.core.clock import Clock, WallClock

log = logging.getLogger(__name__)


def setup_logging(level: str = "INFO") -> None:
    """Every process's log lines: time, logger, level, message, to stderr (its log file)."""
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="%(asctime)s %(name)s %(levelname)s %(message)s")


class Restart(str, Enum):
    """When the supervisor starts a process again after it exited."""

    NEVER = "never"
    ON_FAILURE = "on-failure"
    ALWAYS = "always"


def exit_when_orphaned(poll_s: float = 0.5, grace_s: float = 3.0) -> None:
    """Stop this process if its parent (the supervisor) dies: no orphans survive a killed
    `swarm up`. SIGINT first (a clean stop), then a hard exit after `grace_s`."""
    parent = os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(poll_s)
        log.warning("supervisor (pid %d) is gone; stopping", parent)
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(grace_s)
        os._exit(3)

    threading.Thread(target=watch, name="orphan-watch", daemon=True).start()


class Component(Protocol):
    def run(self) -> int: ...
    def close(self) -> None: ...


def run_until_stopped(component: Component) -> int:
    """Run a process's component to its end; the supervisor's SIGINT is a normal stop (0). Once
    closing, a further SIGINT is ignored: the process is stopping already."""
    try:
        return component.run()
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        component.close()



def stop_groups(procs: Sequence[subprocess.Popen], grace_s: float = 3.0, clock: Clock | None = None) -> None:
    """Stop processes that each lead a process group: SIGINT to every group (a clean stop), up to
    `grace_s` for them to end, then SIGTERM (2 s), then SIGKILL (5 s); last a SIGKILL to each
    group for anything a leader left behind. Every leader is reaped."""
    clock = clock or WallClock()
    for sig, wait_s in ((signal.SIGINT, grace_s), (signal.SIGTERM, 2.0), (signal.SIGKILL, 5.0)):
        running = [p for p in procs if p.poll() is None]
        if not running:
            break
        for p in running:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
        deadline = clock.now_s() + wait_s
        for p in running:
            try:
                p.wait(max(0.0, deadline - clock.now_s()))
            except subprocess.TimeoutExpired:
                pass
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        p.wait()
