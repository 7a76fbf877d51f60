"""Where the recording goes: the .rrd file, the served gRPC endpoint and a spawned local
viewer (`Sinks`), and the rewrite of the file at the end (`compact_rrd`).

Rows are sent to the sinks as they are made; a served recording keeps at most `memory_limit`
for late viewers (Rerun drops the oldest data, never the static data)."""

from __future__ import annotations

import logging
import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import rerun as rr

from swarm.core.errors import ConfigError
from swarm.core.ports import free_port
from swarm.observer.options import ObserveOptions
from swarm.observer.rerun_env import RERUN_PRIVACY_ENV

log = logging.getLogger("observer")

APP_ID = "swarm"


class Sinks:
    """The recording stream and where it goes: the file, the served endpoint, a spawned viewer.
    Opened before the run is found, so a viewer that connects early waits for the run."""

    def __init__(self, opts: ObserveOptions, run: str | None):
        self.o = opts
        self.rec = rr.RecordingStream(APP_ID, recording_id=run)  # None: a fresh id
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.viewer: subprocess.Popen | None = None
        self.served_url: str | None = None
        self.rec.set_sinks(*self._sinks())
        if opts.spawn:
            self.viewer = start_viewer(self._local_url(), opts.memory_limit)

    def _sinks(self) -> list:
        o = self.o
        sinks: list = []
        if o.record is not None:
            o.record.parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(o.record), write_footer=False))  # compact_rrd adds it at the end
        if o.serve or o.spawn:
            # A local viewer too is a client of this server: whatever happens to the viewer, what
            # waits for it is bounded by memory_limit (a push sink to a closed viewer would buffer
            # without limit).
            bind = o.serve_bind if o.serve else "127.0.0.1"
            _check_port_free(bind, o.serve_port)  # Rerun's server thread would fail later, quietly
            sinks.append(rr.GrpcServerSink(bind_ip=bind, port=o.serve_port, server_memory_limit=o.memory_limit))
            host = socket.gethostname() if bind in ("0.0.0.0", "::") else bind
            self.served_url = f"rerun+http://{host if ':' not in host else f'[{host}]'}:{o.serve_port}/proxy"
        return sinks

    def _local_url(self) -> str:
        bind = self.o.serve_bind if self.o.serve else "127.0.0.1"
        host = "127.0.0.1" if bind in ("0.0.0.0", "::") else bind
        return f"rerun+http://{host if ':' not in host else f'[{host}]'}:{self.o.serve_port}/proxy"

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()

# --- the local viewer -----------------------------------------------------------------------

def rerun_executable() -> str:
    found = shutil.which("rerun")
    if found:
        return found
    import rerun_cli

    return str(Path(rerun_cli.__file__).parent / "rerun")


def _check_port_free(host: str, port: int) -> None:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as sock:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((host, port))
        except OSError as exc:
            raise ConfigError(f"cannot serve the recording on {host}:{port} ({exc.strerror}); "
                              "pass --port with a free port, or --bind with an address of this machine") from None


def start_viewer(url: str, memory_limit: str, settle_s: float = 3.0) -> subprocess.Popen:
    """Start a native viewer that connects to `url` (its own server on a free loopback port). It
    runs in its own session, so it stays open after the observer ends; one that exits within
    `settle_s` (no display, say) is an error."""
    cmd = [rerun_executable(), url, "--bind", "127.0.0.1", "--port", str(free_port()),
           "--memory-limit", memory_limit]
    errors = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=errors,
                            start_new_session=True, env={**os.environ, **RERUN_PRIVACY_ENV})
    try:
        code = proc.wait(settle_s)
    except subprocess.TimeoutExpired:
        return proc
    errors.seek(0)
    lines = [ln.split(" at /")[0].strip() for ln in errors.read().decode(errors="replace").splitlines()
             if "Error" in ln or "error" in ln]
    raise ConfigError(f"the Rerun viewer exited with {code} ({lines[-1][:160] if lines else 'no output'}); "
                      "a viewer needs a display: serve instead (swarm observe --serve, swarm up --serve) "
                      "and run `rerun URL` where there is one")


def compact_rrd(path: Path) -> bool:
    """Rewrite the recording at `path` with merged chunks and its footer (`rerun rrd optimize`).

    The live file is written without the footer: a file sink keeps the footer's chunk manifest
    in memory for the whole run, a few KiB per chunk, which outgrew the data itself here (35 MB
    of memory for a 17 MB file in a 3-minute run). The rewrite merges the many small chunks
    (6300 -> 241, 12 MB -> 3 MB) and adds the footer. It replaces the file only once complete;
    if it fails, the footer-less file stays, which every Rerun tool reads."""
    tmp = path.with_name(path.name + ".compacting")
    try:
        res = subprocess.run([rerun_executable(), "rrd", "optimize", str(path), "-o", str(tmp)],
                             stdin=subprocess.DEVNULL, capture_output=True, start_new_session=True,
                             env={**os.environ, **RERUN_PRIVACY_ENV})
    except OSError as exc:
        log.warning("could not compact %s (%s); it stays as written, without a footer", path, exc)
        return False
    if res.returncode != 0 or not tmp.exists():
        tail = res.stderr.decode(errors="replace").strip().splitlines()
        log.warning("could not compact %s (%s); it stays as written, without a footer", path,
                    tail[-1][:200] if tail else f"exit {res.returncode}")
        tmp.unlink(missing_ok=True)
        return False
    os.replace(tmp, path)
    return True

