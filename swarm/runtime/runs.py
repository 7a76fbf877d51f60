"""Where running swarms can be found: `swarm up` leaves a pointer per run in a state folder
($SWARM_STATE_DIR, default ~/.local/state/swarm/runtime/runs) so `swarm ps` and `swarm kill` find its
process table without being told the run folder."""

from __future__ import annotations

import json
import os
from pathlib import Path

from swarm.core.errors import ConfigError
from swarm.core.record import write_json

PROCESSES_FILE = "processes.json"


def state_dir() -> Path:
    return Path(os.environ.get("SWARM_STATE_DIR", Path.home() / ".local" / "state" / "swarm" / "runs"))


def register(run_id: str, run_dir: Path) -> Path:
    d = state_dir()
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{run_id}.json"
    write_json(path, {"run_id": run_id, "run_dir": str(run_dir.resolve()), "supervisor_pid": os.getpid()})
    return path


def unregister(run_id: str) -> None:
    (state_dir() / f"{run_id}.json").unlink(missing_ok=True)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except ProcessLookupError:
        return False
    except PermissionError:
        return True


def active_runs() -> list[dict]:
    """Registered runs whose supervisor is alive, newest first; stale pointers are removed."""
    out = []
    d = state_dir()
    if not d.is_dir():
        return out
    for p in sorted(d.glob("*.json"), key=lambda q: q.stat().st_mtime, reverse=True):
        try:
            info = json.loads(p.read_text())
        except (OSError, ValueError):
            continue
        if _pid_alive(info["supervisor_pid"]):
            out.append(info)
        else:
            p.unlink(missing_ok=True)
    return out


def find_run_dir(run: str | None) -> Path:
    runs = active_runs()
    if run is None:
        if not runs:
            raise ConfigError("no running swarm found; start one with `swarm up` or pass --run RUN")
        return Path(runs[0]["run_dir"])
    for info in runs:
        if info["run_id"] == run:
            return Path(info["run_dir"])
    if (Path("runs") / run / PROCESSES_FILE).exists():
        return Path("runs") / run
    raise ConfigError(f"no running swarm with run id {run!r}; `swarm ps` without --run lists the newest")


def read_processes(run_dir: Path) -> dict:
    try:
        return json.loads((run_dir / PROCESSES_FILE).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"cannot read {run_dir / PROCESSES_FILE} ({exc}); is the swarm still running?") from None


def proc_state(pid: int) -> str:
    """running, stopped (SIGSTOP), zombie or gone, from /proc."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            code = f.read().rsplit(") ", 1)[1][0]
    except OSError:
        return "gone"
    return {"T": "stopped", "t": "stopped", "Z": "zombie", "X": "gone"}.get(code, "running")
