"""The observer: the whole swarm in Rerun, live, saved to an .rrd, or served to a viewer elsewhere.

`swarm observe --help` lists the options; `observe(opts)` is the typed entry. The only package
that imports Rerun.

It only reads: Zenoh callbacks decode (`Bus.subscribe`) and store (`inbox.Inbox`) and never
block, so a late, departing or killed observer changes nothing for the swarm. It reads only
lanes that Zenoh drops for a slow reader (keys.OBSERVER_TOPICS), so a frozen or slow one loses
samples and never holds the router, the world or the agents back. One logging thread turns what
is stored into Rerun rows (`scene.Observer`). It subscribes to the world's observer copies of
ticks, states and (unless `image_hz` is 0) camera frames, and to status, debug and events; not
to commands or neighbour states.

Rates are in simulated time, so a recording does not depend on the machine's speed. Memory is
bounded: the FIFO, the frame buffer, the recent ticks and the trails have fixed sizes, and rows
are sent to the sinks as they are made (`sinks`).

    options    ObserveOptions
    rerun_env  Rerun's environment, set before Rerun is imported
    style      colours and the pure geometry and text the scene draws
    inbox      the run to observe, and what the Zenoh callbacks store
    scene      Observer (messages to Rerun rows) and default_blueprint
    sinks      file, served endpoint, spawned viewer; compact_rrd
    process    observe(): the process's loop, signals and exit
"""

# Before the modules below import Rerun, which reads its environment then (sorted first, too).
from swarm.observer import rerun_env  # noqa: F401
from swarm.observer.options import ObserveOptions
from swarm.observer.process import observe

__all__ = ["ObserveOptions", "observe"]
