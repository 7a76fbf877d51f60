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


def register(run_id: str, run_dir: Path, auth_dir: Path | None = None) -> Path:
    """Note a running swarm for `swarm ps`, `kill`, `revoke` and `observe` on this machine."""
    d = state_dir()
    d.mkdir(parents=True, exist_ok=True)
    path = d / f"{run_id}.json"
    write_json(path, {"run_id": run_id, "run_dir": str(run_dir.resolve()), "supervisor_pid": os.getpid(),
                      "auth_dir": None if auth_dir is None else str(Path(auth_dir).resolve())})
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


def local_credentials(run: str | None, user: str) -> Path | None:
    """`user`'s credentials file of a swarm running on this machine (run `run`, or the newest),
    if it has one: how `swarm observe` finds the observer login of a local run by itself."""
    for info in active_runs():
        if (run is None or info["run_id"] == run) and info.get("auth_dir"):
            path = Path(info["auth_dir"]) / f"{user}.cred"
            return path if path.is_file() else None
    return None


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


def run_folder(run: str, runs_dir: Path) -> Path:
    """The folder of run `run`: a running swarm's (wherever it writes), else `runs_dir/run`."""
    for info in active_runs():
        if info["run_id"] == run:
            return Path(info["run_dir"])
    folder = Path(runs_dir) / run
    if not folder.is_dir():
        raise ConfigError(f"no run {run!r} in {runs_dir} and none running by that id; `swarm ls` lists them")
    return folder


def list_runs(runs_dir: Path) -> list[dict]:
    """Every run folder under `runs_dir` (one with a meta.json), newest first: its setup from
    meta.json, its outcome from summary.json, and whether its supervisor still runs."""
    live = {Path(info["run_dir"]).resolve(): info for info in active_runs()}
    out = []
    folders = [p for p in Path(runs_dir).glob("*") if (p / "meta.json").is_file()] if Path(runs_dir).is_dir() else []
    for folder in sorted(folders, key=lambda p: (p / "meta.json").stat().st_mtime, reverse=True):
        meta = _json(folder / "meta.json")
        summary = _json(folder / "summary.json")
        out.append({"run_id": meta.get("run_id", folder.name), "folder": str(folder), "scenario": meta.get("scenario"),
                    "planner": meta.get("planner"), "n": meta.get("n"), "clock": meta.get("clock"),
                    "state": "running" if folder.resolve() in live else "ended",
                    "outcome": summary.get("outcome"), "ticks": summary.get("ticks")})
    return out


def _json(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # absent (a run still starting or killed early) or torn: shown as unknown
        return {}
