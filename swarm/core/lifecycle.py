"""Process lifecycle helpers shared by every child process."""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
from typing import Protocol

log = logging.getLogger(__name__)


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

