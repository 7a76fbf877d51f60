"""Render workers: processes that each hold a copy of the static world and draw the cameras.

PyBullet keeps the GIL while it renders, so a world that renders in its own main thread cannot
take a command off the bus until the frame is done. With workers, the world's main thread waits
on a pipe (GIL free) while frames are drawn beside the agents' computation. Workers render what
the world model would: the same `WorldSim` code, given every UAV's pose each tick.
"""

from __future__ import annotations

import multiprocessing as mp
import time
from collections.abc import Iterator
from multiprocessing.connection import Connection

from swarm.core.config import WorldParams
from swarm.core.scenario import Scenario
from world.kinematics import Kin
from world.sim import Frame, WorldSim


def _work(conn: Connection, scenario: Scenario, params: WorldParams) -> None:
    try:
        with WorldSim(scenario, params) as sim:
            conn.send("ready")
            while True:
                kins, ids = conn.recv()
                for i, k in kins.items():
                    sim.set_kin(i, k)
                for i in ids:
                    t0 = time.perf_counter()
                    frame = sim.render(i)
                    conn.send((i, frame, (time.perf_counter() - t0) * 1e3))
    except (EOFError, KeyboardInterrupt, BrokenPipeError):
        return  # the world is gone or stopping


class RenderPool:
    def __init__(self, scenario: Scenario, params: WorldParams, workers: int):
        ctx = mp.get_context("spawn")  # a fresh interpreter: never fork a process that holds Zenoh
        self._conns: list[Connection] = []
        self._procs = []
        for _ in range(workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_work, args=(child, scenario, params), daemon=True, name="render")
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:
            if conn.recv() != "ready":
                raise RuntimeError("render worker failed to start")

    def render(self, kins: dict[int, Kin], ids: list[int]) -> Iterator[tuple[int, Frame, float]]:
        """Frames of `ids` in order, as (id, frame, render ms); workers render ahead."""
        w = len(self._conns)
        for k, conn in enumerate(self._conns):
            conn.send((kins, ids[k::w]))
        for n, _ in enumerate(ids):
            yield self._conns[n % w].recv()

    def close(self) -> None:
        for conn in self._conns:
            conn.close()
        for proc in self._procs:
            proc.join(2.0)
            if proc.is_alive():
                proc.kill()
                proc.join()
