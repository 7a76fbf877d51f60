"""Fault-injection tests against a real swarm: `Swarm`, a context manager over `swarm up`.

    from swarm.testing import Swarm

    with Swarm(n=5, scenario="paper", restart="on-failure", run_dir=tmp_path / "run") as s:
        s.wait_tick(50, timeout=60)           # simulated tick 50 is in the record
        s.kill("uav-1")                       # SIGKILL its process group
        s.wait_event("lost", uav=1, timeout=10)
        summary = s.wait_done(timeout=300)    # summary.json, once the run has ended
    assert summary["success"]

The supervisor is a subprocess (`python -m swarm up ...`), never a fork; every keyword is a
`swarm up` option (`set={"k_rep": 300}` for `--set`). Everything the test sees comes from the
run folder the world writes (ticks.jsonl, processes.json, summary.json) and from signals: the
test process never opens Zenoh (`inject` publishes from one injector subprocess per swarm). Leaving the
block, however it is left, stops the supervisor and every process of the run by process group.

Times: `timeout` arguments are wall-clock seconds; chaos rules are in simulated seconds.
"""

from __future__ import annotations

import dataclasses
import inspect
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from swarm.core import codec
from swarm.core.errors import ConfigError, RunError, WaitTimeout
from swarm.core.lifecycle import stop_groups
from swarm.core.ports import free_endpoint
from swarm.core.record import SUMMARY_FILE, TICKS_FILE, TickRow, iter_ticks
from swarm.runtime import chaos as chaos_rules
from swarm.runtime.runs import PROCESSES_FILE, proc_state

SIGNALS = {"KILL": signal.SIGKILL, "TERM": signal.SIGTERM, "INT": signal.SIGINT,
           "STOP": signal.SIGSTOP, "CONT": signal.SIGCONT}
POLL_S = 0.05  # how often waits look at the run folder [s]
STOP_GRACE_S = 90.0  # a stopping supervisor waits for its children and the observer's file [s]
INJECT_KEYS = ("cmd", "state", "camera", "nbr", "tick")


@dataclasses.dataclass(frozen=True)
class Event:
    """An event of the run as the world recorded it (`tick` is the row that holds it)."""

    tick: int
    kind: str  # collision, arrival, lost, restarted, silent, finished, ...
    uav_id: int
    detail: str


def up_options() -> frozenset[str]:
    """The keyword names `Swarm` takes: the parameters of `swarm up`."""
    from swarm.cli.run import up

    return frozenset(inspect.signature(up).parameters) | {"set", "run_id"}


def up_args(options: Mapping[str, Any]) -> list[str]:
    """`swarm up` flags for keyword options: `restart="on-failure"` -> `--restart on-failure`,
    `until_done=False` -> `--no-until-done`, `set={"k_rep": 300}` -> `--set k_rep=300`, a list
    repeats its flag."""
    known = up_options()
    args: list[str] = []
    for name, value in options.items():
        if name not in known:
            raise ConfigError(f"Swarm({name}=...): not a `swarm up` option; choose one of "
                              f"{', '.join(sorted(known - {'set_', 'run_id'}))}")
        if value is None:
            continue
        flag = {"set_": "set", "run_id": "run"}.get(name, name).replace("_", "-")
        if name in ("set", "set_"):
            items = value.items() if isinstance(value, Mapping) else (s.split("=", 1) for s in value)
            args += [a for k, v in items for a in ("--set", f"{k}={v}")]
        elif isinstance(value, bool):
            args.append(f"--{flag}" if value else f"--no-{flag}")
        elif isinstance(value, (list, tuple)):
            args += [a for v in value for a in (f"--{flag}", str(v))]
        else:
            args += [f"--{flag}", str(value)]
    return args


class Swarm:
    """A real swarm for a test: `swarm up` with these options, in its own run folder."""

    def __init__(self, *, n: int = 5, scenario: str | os.PathLike = "paper", planner: str = "oapf",
                 run_dir: str | os.PathLike | None = None, listen: str | None = None,
                 startup_timeout: float = 120.0, env: Mapping[str, str] | None = None, **options: Any):
        self.run_id = str(options.pop("run_id", None) or options.pop("run", None) or f"t{uuid.uuid4().hex[:8]}")
        self._tmp = Path(tempfile.mkdtemp(prefix="swarm-testing-"))
        self.run_dir = Path(run_dir) if run_dir is not None else self._tmp / "run"
        self.endpoint = listen or free_endpoint()
        self.n = n
        self.options = {"n": n, "scenario": str(scenario), "planner": planner, **options}
        self._args = [sys.executable, "-m", "swarm", "up", *up_args(self.options),
                      "--run", self.run_id, "--run-dir", str(self.run_dir), "--listen", self.endpoint]
        self._env = {**os.environ, "PYTHONUNBUFFERED": "1",
                     "SWARM_STATE_DIR": str(self._tmp / "state"), **(env or {})}
        self.startup_timeout_s = startup_timeout
        self.supervisor_log = self._tmp / "supervisor.log"
        self._proc: subprocess.Popen | None = None
        self._pids: set[int] = set()  # every child pid seen, to stop restarted ones too
        self._chaos_stop = threading.Event()
        self._chaos_threads: list[threading.Thread] = []
        self._summary: dict | None = None
        self._injector: subprocess.Popen | None = None  # tools.inject --serve, started by the first inject

    # --- lifetime ------------------------------------------------------------------------
    def __enter__(self) -> Swarm:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Start `swarm up` and wait until the world has recorded its first tick."""
        if self._proc is not None:
            raise RunError(f"swarm {self.run_id} is started already")
        log = open(self.supervisor_log, "wb")
        try:
            self._proc = subprocess.Popen(self._args, stdin=subprocess.DEVNULL, stdout=log,
                                          stderr=subprocess.STDOUT, start_new_session=True, env=self._env)
        finally:
            log.close()
        try:
            self._wait(lambda: self._rows() > 0, self.startup_timeout_s, "the world's first tick",
                       allow_exit=False)
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        """Stop the run if it is still going (SIGINT, then SIGTERM, then SIGKILL) and every
        process it started; idempotent."""
        self._chaos_stop.set()
        for t in self._chaos_threads:
            t.join(5.0)
        if self._injector is not None:
            self._injector.stdin.close()  # it ends at the end of its input
            stop_groups([self._injector], 2.0)
        p = self._proc
        if p is not None:
            stop_groups([p], STOP_GRACE_S)
        self.ps()  # notes every child pid
        for pid in sorted(self._pids):  # children live in process groups of their own
            if self._ours(pid):
                try:
                    os.killpg(pid, signal.SIGKILL)
                except (ProcessLookupError, PermissionError):
                    pass
        self._keep_supervisor_log()

    def _keep_supervisor_log(self) -> None:
        """Move the supervisor's log into the run's logs and drop the private folder (unless the
        run folder lives in it)."""
        logs = self.run_dir / "logs"
        if self.supervisor_log.parent == self._tmp and self.supervisor_log.exists() and logs.is_dir():
            kept = logs / "supervisor.log"
            shutil.copyfile(self.supervisor_log, kept)
            self.supervisor_log = kept
        if self._tmp not in self.run_dir.resolve().parents and self.supervisor_log.parent != self._tmp:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def _ours(self, pid: int) -> bool:
        """Whether `pid` still runs a process of this run (pids are reused)."""
        try:
            return self.run_id.encode() in Path(f"/proc/{pid}/cmdline").read_bytes()
        except OSError:
            return False

    # --- what the run shows --------------------------------------------------------------
    @property
    def returncode(self) -> int | None:
        """The supervisor's exit code once it has ended (swarm.core.errors.ExitCode), else None."""
        return None if self._proc is None else self._proc.poll()

    def ps(self) -> list[dict]:
        """The process table: name, pid, state (running, stopped, exited, ...), restarts,
        exit_code; the live state of running processes read from /proc."""
        try:
            table = json.loads((self.run_dir / PROCESSES_FILE).read_text())
        except (OSError, ValueError):
            return []
        rows = []
        for p in table["processes"]:
            state = proc_state(p["pid"]) if p["state"] == "running" else p["state"]
            rows.append({**p, "state": state})
        self._pids.update(p["pid"] for p in rows if p["name"] != "supervisor")
        return rows

    def pid(self, name: str) -> int:
        """The pid of a process of the run now (world, uav-K, observer, supervisor)."""
        table = {p["name"]: p for p in self.ps()}
        if name not in table:
            raise ConfigError(f"no process {name!r} in run {self.run_id}; choose one of {', '.join(table)}")
        return table[name]["pid"]

    def ticks(self) -> list[TickRow]:
        """The record rows so far (a row being written is left out)."""
        try:
            return list(iter_ticks(self.run_dir))
        except FileNotFoundError:
            return []

    def events(self) -> list[Event]:
        return [Event(r.tick, e.kind.value, e.uav_id, e.detail) for r in self.ticks() for e in r.events]

    def log(self, name: str) -> str:
        """The log of one process (supervisor, world, uav-K, observer)."""
        path = self.supervisor_log if name == "supervisor" else self.run_dir / "logs" / f"{name}.log"
        try:
            return path.read_text(errors="replace")
        except OSError:
            return ""

    def summary(self) -> dict | None:
        """summary.json if the run has written it."""
        try:
            return json.loads((self.run_dir / SUMMARY_FILE).read_text())
        except (OSError, ValueError):
            return None

    # --- waiting -------------------------------------------------------------------------
    def wait_tick(self, tick: int, timeout: float = 60.0) -> TickRow:
        """Wait until the record holds simulated tick `tick`; returns that row."""
        self._wait(lambda: self._rows() > tick, timeout, f"tick {tick}")
        return self.ticks()[tick]

    def wait_event(self, kind: str, uav: int | None = None, timeout: float = 30.0,
                   after_tick: int = -1) -> Event:
        """Wait for an event of this kind (for this UAV), recorded after `after_tick`."""
        def found() -> Event | None:
            return next((e for e in self.events() if e.kind == kind and e.tick > after_tick
                         and (uav is None or e.uav_id == uav)), None)

        self._wait(lambda: found() is not None, timeout,
                   f"a {kind!r} event" + (f" of UAV {uav}" if uav is not None else ""))
        return found()

    def wait_done(self, timeout: float = 300.0) -> dict:
        """Wait for the run to end by itself (every UAV arrived, or the time limit) and the
        supervisor to exit; returns summary.json as a dict (its exit_code says how it ended)."""
        p = self._started()
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            raise WaitTimeout(f"run {self.run_id} did not end within {timeout:.0f} s (at tick "
                              f"{self._rows() - 1}); see {self.run_dir / 'logs'}") from None
        return self._final_summary()

    def stop(self, timeout: float = STOP_GRACE_S) -> dict:
        """End the run now as Ctrl-C would (exit code 130); returns summary.json."""
        p = self._started()
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
            try:
                p.wait(timeout)
            except subprocess.TimeoutExpired:
                raise WaitTimeout(f"run {self.run_id} did not stop within {timeout:.0f} s of SIGINT") from None
        return self._final_summary()

    def _final_summary(self) -> dict:
        self.ps()  # notes every child pid
        s = self.summary()
        if s is None:
            raise RunError(f"run {self.run_id} ended with exit code {self.returncode} and no summary: "
                           f"{self._last_line()}")
        self._summary = s
        return s

    # --- faults --------------------------------------------------------------------------
    def kill(self, name: str, signal: str = "KILL") -> int:
        """Send a signal (KILL, TERM, INT, STOP, CONT) to a process's group; returns its pid."""
        sig = SIGNALS.get(signal.upper().removeprefix("SIG"))
        if sig is None:
            raise ConfigError(f"signal {signal!r}; choose one of {', '.join(SIGNALS)}")
        self._check_running(f"signal {name}")
        pid = self.pid(name)
        try:
            os.killpg(pid, sig)
        except ProcessLookupError:
            raise RunError(f"{name} (pid {pid}) is not running any more") from None
        return pid

    def inject(self, key: str, uav: int = 0, payload: bytes | object = b"", *, kind: str | None = None,
               count: int = 1, rate_hz: float = 1000.0, duration_s: float = 10.0) -> int:
        """Publish on a swarm key (cmd, state, camera, nbr, tick): `payload` raw bytes or a
        message object (encoded by the codec), `count` times; or, with `kind`, tools.inject's
        bad samples (garbage, nan, spoofed, ...) at `rate_hz` for `duration_s`. Returns how many
        samples were sent. The samples go out from one injector process per swarm (this one
        never opens Zenoh), started at the first call: later calls cost a pipe round trip."""
        if key not in INJECT_KEYS:
            raise ConfigError(f"inject key {key!r}; choose one of {', '.join(INJECT_KEYS)}")
        self._check_running("inject")
        request: dict[str, Any] = {"key": key, "id": uav, "rate": rate_hz, "duration": duration_s}
        if kind is not None:
            request["kinds"] = [kind]
        else:
            data = payload if isinstance(payload, bytes) else codec.encode(payload)
            request.update(payload_hex=data.hex(), count=count)
        return int(self._ask(request, f"inject on {key}")["sent"])

    def hold(self, tick: int, timeout: float = 120.0) -> TickRow | None:
        """Hold a lockstep run before it flies `tick` (the record then holds ticks up to
        tick - 1), so the test acts there with no race against the run's end; `resume()` lets it
        go on. RunError if the run is past `tick` already, is realtime, or does not hold within
        `timeout` [s]. Returns the last recorded row."""
        self._check_running("hold")
        answer = self._ask({"hold": tick, "timeout": timeout}, "hold")
        word = answer["held"]
        if word != f"tick {tick}":
            raise RunError(f"run {self.run_id} cannot be held before tick {tick}: {word}")
        rows = self.ticks()
        return rows[-1] if rows else None

    def resume(self) -> None:
        """Let a held run go on."""
        self._check_running("resume")
        self._ask({"resume": True}, "resume")

    def _ask(self, request: dict, what: str) -> dict:
        """One request to the injector and its answer."""
        inj = self._injector_process()
        try:
            inj.stdin.write(json.dumps(request) + "\n")
            inj.stdin.flush()
            answer = inj.stdout.readline()
        except (BrokenPipeError, OSError):
            answer = ""
        if not answer:
            self._check_running(what)
            raise RunError(f"the injector of run {self.run_id} stopped: {self._injector_tail()}")
        reply = json.loads(answer)
        if "error" in reply:
            self._check_running(what)
            raise RunError(f"{what} in run {self.run_id}: {reply['error']}")
        return reply

    def _injector_process(self) -> subprocess.Popen:
        """The run's injector, started on first use, logged in as the swarm's own processes are."""
        if self._injector is not None and self._injector.poll() is None:
            return self._injector
        from tools import inject as injector  # its own process: this one never opens Zenoh

        env = dict(self._env)
        cred = self.run_dir / "auth" / "swarm.cred"
        if cred.exists():
            env["SWARM_AUTH_FILE"] = str(cred)
        with open(self._tmp / "injector.log", "ab") as log:
            self._injector = subprocess.Popen(
                [sys.executable, "-m", injector.__name__, "--run", self.run_id, "--connect", self.endpoint, "--serve"],
                stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=log, text=True, env=env, start_new_session=True)
        if not self._injector.stdout.readline():  # {"ready": true} once its session is open
            self._check_running("inject")
            raise RunError(f"the injector of run {self.run_id} could not start: {self._injector_tail()}")
        return self._injector

    def _injector_tail(self) -> str:
        lines = (self._tmp / "injector.log").read_text(errors="replace").strip().splitlines()
        return lines[-1][:300] if lines else "(no output)"

    def _check_running(self, what: str) -> None:
        """RunError naming the tick and outcome if the run has ended: nothing can act on it now."""
        p = self._started()
        if p.poll() is None:
            return
        s = self.summary() or {}
        raise RunError(f"run {self.run_id} ended at tick {max(0, self._rows() - 1)}: "
                       f"{s.get('outcome', f'exit code {p.returncode}')} ({s.get('reason', 'no summary')}); "
                       f"cannot {what} now")

    def chaos(self, rules: str, seed: int = 0) -> None:
        """Apply `swarm up --chaos` rules from now on (times counted from the current simulated
        time), in a background thread that ends with the run."""
        parsed = chaos_rules.parse(rules)
        rows = self.ticks()
        t0 = rows[-1].t_sim if rows else 0.0
        schedule = chaos_rules.ChaosSchedule(
            [dataclasses.replace(r, first_s=r.first_s + t0) for r in parsed], seed)

        def loop() -> None:
            while not self._chaos_stop.wait(POLL_S) and self.returncode is None:
                rows = self.ticks()
                if not rows:
                    continue
                running = [p["name"] for p in self.ps() if p["state"] == "running" and p["name"] != "supervisor"]
                for name, rule in schedule.due(rows[-1].t_sim, running):
                    try:
                        os.killpg(self.pid(name), rule.sig)
                    except ProcessLookupError:
                        continue  # it ended meanwhile: nothing to signal

        t = threading.Thread(target=loop, name=f"chaos-{self.run_id}", daemon=True)
        t.start()
        self._chaos_threads.append(t)

    # --- helpers -------------------------------------------------------------------------
    def _started(self) -> subprocess.Popen:
        if self._proc is None:
            raise RunError(f"swarm {self.run_id} is not started; use it as `with Swarm(...) as s:`")
        return self._proc

    def _rows(self) -> int:
        try:
            with open(self.run_dir / TICKS_FILE, "rb") as f:
                return sum(1 for line in f if line.endswith(b"\n"))
        except OSError:
            return 0

    def _last_line(self) -> str:
        lines = [line for line in self.log("supervisor").splitlines() if line.strip()]
        return lines[-1][:300] if lines else "(no output)"

    def _wait(self, pred: Callable[[], bool], timeout: float, what: str, allow_exit: bool = True) -> None:
        p = self._started()
        deadline = time.monotonic() + timeout
        while not pred():
            if p.poll() is not None and not pred():
                if allow_exit and self.summary() is not None:
                    raise RunError(f"run {self.run_id} ended (exit code {p.returncode}) before {what}")
                raise RunError(f"swarm up for {self.run_id} exited with {p.returncode} before {what}: "
                               f"{self._last_line()}")
            if time.monotonic() > deadline:
                raise WaitTimeout(f"no {what} in run {self.run_id} within {timeout:.0f} s (at tick "
                                  f"{self._rows() - 1}); see {self.run_dir / 'logs'}")
            self.ps()  # notes every child pid
            time.sleep(POLL_S)


def describe(swarms: Iterable[Swarm], log_lines: int = 15) -> str:
    """For a failed test's report: each run's folder, summary and the last lines of each log."""
    parts = []
    for s in swarms:
        parts.append(f"run {s.run_id}: {s.run_dir} (supervisor exit {s.returncode})")
        summary = s.summary()
        if summary is not None:
            keep = ("outcome", "exit_code", "reason", "arrived", "lost", "collisions", "ticks")
            parts.append("summary: " + json.dumps({k: summary.get(k) for k in keep}))
        names = ["supervisor"] + sorted(p.stem for p in (s.run_dir / "logs").glob("*.log") if p.stem != "supervisor")
        for name in names:
            tail = s.log(name).rstrip().splitlines()[-log_lines:]
            parts.append(f"--- {name} (last {len(tail)} lines)\n" + "\n".join(tail))
    return "\n".join(parts)
