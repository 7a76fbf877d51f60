"""The supervisor: starts the Zenoh router (`swarm router`, for `swarm up`; `swarm join` hosts
its router in this process instead) and then children from a process table, watches them,
restarts them by policy and stops them all (SIGINT, grace, SIGTERM, SIGKILL, by process group).
With a router process its own session is a client of that router, like every child's.

Children are subprocesses (`python -m module args`), each in its own process group with its
own log file; the supervisor never forks after opening Zenoh.
"""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import threading
from dataclasses import dataclass, field
from enum import StrEnum
from pathlib import Path

from swarm.core import keys
from swarm.core.bus import Bus, SessionConfig
from swarm.core.clock import Clock
from swarm.core.errors import RecordError, SwarmError
from swarm.core.lifecycle import Restart, stop_groups
from swarm.core.record import write_json
from swarm.runtime.runs import PROCESSES_FILE

log = logging.getLogger("supervisor")

ROUTER_START_S = 60.0  # how long the router gets to accept the supervisor's session
ROUTER_LEASE_MS = 1000  # announced by a router in this process: clients notice its freeze within a second


@dataclass(frozen=True)
class ProcSpec:
    """One row of the process table."""

    name: str
    command: str  # the `swarm` command it is: python -m swarm COMMAND ARGS (an agent: python -m agents ARGS)
    args: tuple[str, ...]
    role: keys.Role
    ident: str  # its liveliness id
    restart: Restart = Restart.NEVER
    max_restarts: int = 3
    backoff_s: float = 0.5  # doubled after each restart
    restart_args: tuple[str, ...] = ()  # appended when restarted (the world's --resume)
    env: tuple[tuple[str, str], ...] = ()  # (name, value) added to the child's environment


def child_argv(command: str, args: tuple[str, ...]) -> list[str]:
    """How a row starts: an agent, of which a run starts one per UAV, without the command line
    interface (agents/__main__.py), every other process through it."""
    if command == "agent":
        return [sys.executable, "-m", "agents", *args]
    return [sys.executable, "-m", "swarm", command, *args]


class ChildState(StrEnum):
    """A child's state, as processes.json and `swarm ps` write it."""

    RUNNING = "running"
    EXITED = "exited"  # ended, and not to be restarted
    RESTARTING = "restarting"  # ended; a restart is scheduled
    STOPPED = "stopped"  # stopped by the supervisor


def after_exit(spec: ProcSpec, code: int, restarts: int, restarts_enabled: bool,
               now_s: float) -> tuple[ChildState, float | None]:
    """What follows a child's exit with `code` after `restarts` restarts: RESTARTING and when
    the restart is due (backoff_s, doubled for each restart so far), or EXITED. `always`
    restarts after any exit, `on-failure` after a non-zero one, each at most max_restarts
    times, and nothing is restarted once the run is over (`restarts_enabled` False)."""
    policy = spec.restart
    wants = policy is Restart.ALWAYS or (policy is Restart.ON_FAILURE and code != 0)
    if wants and restarts_enabled and restarts < spec.max_restarts:
        return ChildState.RESTARTING, now_s + spec.backoff_s * (2 ** restarts)
    return ChildState.EXITED, None


@dataclass
class Child:
    spec: ProcSpec
    proc: subprocess.Popen
    log_path: Path
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)
    restart_at: float | None = None  # when a scheduled restart is due
    state: ChildState = ChildState.RUNNING

    @property
    def pid(self) -> int:
        return self.proc.pid


class Supervisor:
    def __init__(self, run: str, run_dir: Path, listen: tuple[str, ...], clock: Clock,
                 router_json5: tuple[tuple[str, str], ...] = (), router: ProcSpec | None = None):
        """With `router`, start the router from that row, then open this supervisor's session
        as its client on `listen[0]` (raises, naming the router's last log line, if it never
        accepts it); without, open a router session here on `listen` with `router_json5`."""
        self.run = run
        self.run_dir = run_dir
        self.clock = clock
        self.children: dict[str, Child] = {}
        self.restarts_enabled = True  # False once the run is over: nothing is restarted then
        self.record_error: RecordError | None = None  # the run folder refused a write: the run must end
        self._alive: set[tuple[keys.Role, str]] = set()
        # an agent's restart is pending: a RESTARTING token with its UAV id tells the world to
        # wait for it; held from its exit until the new process's token is seen
        self._restart_tokens: dict[str, object] = {}
        self._cv = threading.Condition()
        self.router = router.name if router is not None else None
        if router is None:
            self.bus = Bus(SessionConfig("router", listen=listen, lease_ms=ROUTER_LEASE_MS,
                                         extra_json5=router_json5), run, "supervisor")
        else:
            self.spawn(router)
            try:
                self.bus = self._connect(listen[0])
            except BaseException:
                self.stop()
                raise
        self.bus.declare_alive(keys.Role.SUPERVISOR, os.getpid())
        self.bus.watch_alive(self._on_alive)

    def _connect(self, connect: str) -> Bus:
        deadline = self.clock.now_s() + ROUTER_START_S
        while True:
            try:
                return Bus(SessionConfig("client", connect=(connect,), lease_ms=1000), self.run, "supervisor")
            except SwarmError:
                child = self.children[self.router]
                if child.proc.poll() is not None:  # it said why (a port in use, a bad endpoint)
                    raise SwarmError(self.log_tail(self.router).removeprefix("error: ")) from None
                if self.clock.now_s() > deadline:
                    raise
                self.clock.sleep_s(0.1)

    def _on_alive(self, role: keys.Role, ident: str, alive: bool) -> None:
        with self._cv:
            (self._alive.add if alive else self._alive.discard)((role, ident))
            self._cv.notify_all()

    def is_alive(self, role: keys.Role, ident: str) -> bool:
        with self._cv:
            return (role, ident) in self._alive

    # --- processes -----------------------------------------------------------------------
    def spawn(self, spec: ProcSpec, restarted: bool = False) -> Child:
        log_path = self.run_dir / "logs" / f"{spec.name}.log"
        log_path.parent.mkdir(parents=True, exist_ok=True)
        args = (*spec.args, *spec.restart_args) if restarted else spec.args
        with open(log_path, "ab") as logf:
            proc = subprocess.Popen(
                child_argv(spec.command, args),
                stdin=subprocess.DEVNULL, stdout=logf, stderr=subprocess.STDOUT,
                start_new_session=True, env={**os.environ, "PYTHONUNBUFFERED": "1", **dict(spec.env)},
            )
        old = self.children.get(spec.name)
        child = Child(spec, proc, log_path)
        if old is not None:
            child.restarts, child.exit_codes = old.restarts, old.exit_codes
        self.children[spec.name] = child
        log.info("started %s pid %d", spec.name, proc.pid)
        self._write_table()
        return child

    def wait_alive(self, specs: list[ProcSpec], timeout_s: float) -> None:
        """Block until every spec's liveliness token is seen; raise naming the missing ones."""
        deadline = self.clock.now_s() + timeout_s
        with self._cv:
            while True:
                missing = [s for s in specs if (s.role, s.ident) not in self._alive]
                if not missing:
                    return
                dead = [s.name for s in missing if self.children[s.name].proc.poll() is not None]
                if dead or self.clock.now_s() > deadline:
                    names = dead or [s.name for s in missing]
                    tail = self.log_tail(names[0])
                    why = "exited" if dead else f"did not come alive within {timeout_s:.0f} s"
                    raise SwarmError(f"{', '.join(names)} {why}; see {self.children[names[0]].log_path}"
                                     + (f" (last line: {tail})" if tail else ""))
                self._cv.wait(0.1)

    def log_tail(self, name: str) -> str:
        try:
            lines = self.children[name].log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1][:300] if lines else ""

    def poll(self) -> list[str]:
        """Reap exited children and apply restart policies; returns one line per transition
        (name, pid, exit code, restarts so far, new state), also logged."""
        lines = []
        now = self.clock.now_s()
        for name, token in list(self._restart_tokens.items()):
            child = self.children[name]
            back = child.state is ChildState.RUNNING and self.is_alive(child.spec.role, child.spec.ident)
            if back or child.state in (ChildState.EXITED, ChildState.STOPPED):
                del self._restart_tokens[name]
                self.bus.drop(token)
        for child in list(self.children.values()):
            if child.state is ChildState.RESTARTING and child.restart_at is not None and now >= child.restart_at:
                child.restarts += 1
                new = self.spawn(child.spec, restarted=True)
                lines.append(f"{child.spec.name}: restarted as pid {new.pid}, restarts so far {new.restarts}")
                log.info(lines[-1])
                continue
            if child.state is not ChildState.RUNNING:
                continue
            code = child.proc.poll()
            if code is None:
                continue
            child.exit_codes.append(code)
            child.state, child.restart_at = after_exit(child.spec, code, child.restarts, self.restarts_enabled, now)
            if (child.state is ChildState.RESTARTING and child.spec.role is keys.Role.UAV
                    and child.spec.name not in self._restart_tokens):
                self._restart_tokens[child.spec.name] = self.bus.declare_alive(keys.Role.RESTARTING, child.spec.ident)
            lines.append(f"{child.spec.name} (pid {child.pid}) exited with {code}, "
                         f"restarts so far {child.restarts}, now {child.state}")
            log.info(lines[-1])
            self._write_table()
        return lines

    def signal(self, name: str, sig: signal.Signals) -> None:
        child = self.children[name]
        if child.proc.poll() is None:
            os.killpg(child.pid, sig)

    def wait_exited(self, names: list[str], timeout_s: float) -> None:
        """Wait, at most `timeout_s` in all, for these children to end by themselves."""
        deadline = self.clock.now_s() + timeout_s
        for name in names:
            try:
                self.children[name].proc.wait(max(0.0, deadline - self.clock.now_s()))
            except subprocess.TimeoutExpired:
                return

    def stop(self, names: list[str] | None = None, grace_s: float = 3.0) -> None:
        """SIGINT, then SIGTERM, then SIGKILL to each child's process group (lifecycle.stop_groups)."""
        targets = [self.children[n] for n in (names or list(self.children))]
        for child in targets:
            if child.state is ChildState.RESTARTING:
                child.state = ChildState.STOPPED
        stop_groups([c.proc for c in targets], grace_s, self.clock)  # a child's own children too
        for c in targets:
            if c.state is ChildState.RUNNING:
                c.exit_codes.append(c.proc.returncode)
                c.state = ChildState.STOPPED
        self._write_table()

    def processes(self) -> list[dict]:
        rows = [{"name": "supervisor", "pid": os.getpid(), "exit_code": None, "state": ChildState.RUNNING.value,
                 "restarts": 0}]
        for c in self.children.values():
            rows.append({"name": c.spec.name, "pid": c.pid,
                         "exit_code": c.exit_codes[-1] if c.exit_codes else None,
                         "state": c.state.value, "restarts": c.restarts})
        return rows

    def _write_table(self) -> None:
        try:
            write_json(self.run_dir / PROCESSES_FILE, {"run_id": self.run, "supervisor_pid": os.getpid(),
                                                       "processes": self.processes()})
        except RecordError as exc:  # the caller ends the run and reports it; stopping goes on
            self.record_error = self.record_error or exc

    def router_up(self) -> bool:
        """Whether this supervisor's session has the router now."""
        return self.bus.connected_to_router()

    def close(self) -> None:
        """Close this session, then stop the router process: last, so the others could still talk."""
        self.bus.close()
        if self.router is not None:
            self.stop([self.router])
