"""The observer process: find the run, stream it until asked to stop (or, with `exit_with_run`,
until it is over), then compact the file."""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading

from swarm.core.clock import Clock, WallClock
from swarm.observer.inbox import find_run
from swarm.observer.options import ObserveOptions
from swarm.observer.scene import Observer
from swarm.observer.sinks import Sinks, compact_rrd

log = logging.getLogger("observer")

# exit_with_run: asked to stop before the run's end, how long to wait for it; after its end, the
# longest to take in what is still on its way [s]
DRAIN_S = 5.0


def observe(opts: ObserveOptions, on_started=None, clock: Clock | None = None) -> int:
    """Observe one run until SIGINT/SIGTERM (or its end with `exit_with_run`); returns the exit code.

    A stop request, at any moment from here on, only sets a flag: the observer logs what it
    holds, closes the file and compacts it, then returns 0. On return SIGINT and SIGTERM stay
    ignored, as this is the process's last act: a late signal (the supervisor stops the
    observer as the run ends) would otherwise kill it during its exit, since Python's
    finalisation resets the handlers it set to the default (but leaves SIG_IGN)."""
    clock = clock or WallClock()
    stop = threading.Event()
    main = threading.current_thread() is threading.main_thread()
    def on_stop(signum, frame) -> None:
        # one request is enough: later ones are ignored first, so a burst of signals cannot
        # re-enter this handler inside Event.set (Python runs handlers between bytecodes)
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)
        stop.set()

    if main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, on_stop)
    try:
        return _observe(opts, on_started, clock, stop)
    finally:
        if main:
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, signal.SIG_IGN)


def _observe(opts: ObserveOptions, on_started, clock: Clock, stop: threading.Event) -> int:
    sinks = Sinks(opts, opts.run)
    if sinks.served_url:
        print(f"serving run {opts.run or '(the one found)'}: rerun {sinks.served_url}", file=sys.stderr, flush=True)
    try:
        run = find_run(opts, clock, stop)
    except BaseException:
        sinks.close()
        raise
    if run is None:
        log.warning("asked to stop before a run was found: nothing recorded")
        sinks.close()
        if opts.record is not None:
            compact_rrd(opts.record)
        return 0
    obs = Observer(opts, run, clock, sinks)
    try:
        if opts.nice:
            os.nice(opts.nice)
        if on_started is not None:
            on_started(obs)
        stop_by: float | None = None
        ended_at: float | None = None
        while True:
            got = obs.step(timeout_s=0.1)
            if opts.exit_with_run and obs.over():
                # the world's last states were sent before its end, on a lane that its final
                # event may overtake: take in what is on its way until a step finds nothing
                ended_at = ended_at if ended_at is not None else clock.now_s()
                if got == 0 or clock.now_s() - ended_at >= DRAIN_S:
                    break
            if stop.is_set():  # with exit_with_run, what is still on its way may finish the run first
                stop_by = stop_by if stop_by is not None else clock.now_s() + (DRAIN_S if opts.exit_with_run else 0.0)
                if clock.now_s() >= stop_by:
                    break
        obs.finish()
        if obs.inbox.dropped or obs.debug_unanchored:
            log.warning("dropped %d messages the logging thread could not keep up with; %d debug messages "
                        "had no state of their tick", obs.inbox.dropped, obs.debug_unanchored)
        if obs.duplicates:
            log.info("left out %d states of ticks already logged (a tick published again)", obs.duplicates)
    finally:
        obs.close()
    if opts.record is not None:
        compact_rrd(opts.record)
        print(f"saved run {run}: rerun {opts.record}", file=sys.stderr, flush=True)
    return 0
