"""The bus: the only module that imports zenoh.

A `Bus` is one Zenoh session bound to one run. It publishes registry topics as encoded
messages, decodes and validates what it receives (a malformed sample is counted by reason,
logged once per key and reason with a rate limit, and never reaches the application), and
holds liveliness tokens. A subscription delivers either to a callback, which runs on Zenoh's
thread (keep it short: decode and store, never block), or to an inlet its owner reads on its
own thread (`Bus.inlet`: what agents use, so Zenoh's thread runs no Python per sample).
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import zenoh

from swarm.core import codec, keys, security
from swarm.core.errors import BusError, DecodeError, SwarmError
from swarm.core.keys import Prio, Role, Topic

log = logging.getLogger(__name__)

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"

_PRIORITY = {
    Prio.CONTROL: zenoh.Priority.INTERACTIVE_HIGH,
    Prio.FRAME: zenoh.Priority.DATA,
    Prio.INFO: zenoh.Priority.DATA_LOW,
    Prio.OBSERVER: zenoh.Priority.BACKGROUND,
}
# Control and frames block rather than drop: agents get every frame (with DROP a loaded machine
# lost 64 KB frames). A subscriber that stops reading holds back a blocking sender (the router
# forwarding to it) until its lease runs out, so observers read only dropping lanes: info and
# the observer copies. Zenoh queues each priority apart, and a blocking message would stall the
# dropping ones of its priority, so no blocking message uses those two priorities.
# A realtime run's buses drop on every lane (`Bus.realtime`): there a late state or frame is
# superseded by the next, and one cut link must not hold back the router for everyone (with
# BLOCK, a 2 s cut of one host stalled the router's forwarding of the world's messages until the
# world's own link to it lapsed).
_CONGESTION = {
    Prio.CONTROL: zenoh.CongestionControl.BLOCK,
    Prio.FRAME: zenoh.CongestionControl.BLOCK,
    Prio.INFO: zenoh.CongestionControl.DROP,
    Prio.OBSERVER: zenoh.CongestionControl.DROP,
}


def congestion(prio: Prio, realtime: bool) -> zenoh.CongestionControl:
    """The congestion control of lane `prio` on a bus of a realtime run or not."""
    return zenoh.CongestionControl.DROP if realtime else _CONGESTION[prio]


_RECONNECT = {"period_init_ms": 100, "period_max_ms": 1000, "period_increase_factor": 2}
# Zenoh runs five tokio pools (rx, tx, net, acc, app) of one or two worker threads each. An agent
# moves a few dozen samples a tick: one worker for all of them is enough (docs/scale.md, "Levers").
# Zenoh reads the variable once, when the process opens its first session: set it in the
# environment the process starts with (the supervisor's process table does, for agents).
ONE_WORKER_ENV = (("ZENOH_RUNTIME", "(app: (worker_threads: 1), rx: (handover: app), tx: (handover: app), "
                                    "net: (handover: app), acc: (handover: app))"),)


@dataclass(frozen=True)
class SessionConfig:
    mode: str  # "router" or "client"
    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    lease_ms: int | None = None  # transport lease; a frozen peer is dropped after about 3/4 of it
    extra_json5: tuple[tuple[str, str], ...] = ()  # (config key, JSON5 value) pairs
    # usrpwd authentication; a client without a user reads $SWARM_AUTH_FILE if that is set
    user: str | None = None
    password: str | None = field(default=None, repr=False)


def _zenoh_config(cfg: SessionConfig) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if cfg.lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", str(int(cfg.lease_ms)))
    if cfg.mode == "client":  # a lost router link is retried every 0.1-1 s, not 1-4 s
        conf.insert_json5("connect/retry", json.dumps(_RECONNECT))
    # the observer lane queues 16 batches (not 2) per link: a busy machine drops fewer copies
    conf.insert_json5("transport/link/tx/queue/size/background", "16")
    cred = _credentials(cfg)
    if cred is not None:
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(cred.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(cred.password))
    # Zenoh puts messages over 3 KB (camera frames) into a 16 MB shared-memory pool by default;
    # every agent maps the world's pool: +16-38 MB RSS per agent and no CPU gained at 64 KB
    # frames (docs/scale.md), so frames travel as ordinary messages.
    conf.insert_json5("transport/shared_memory/enabled", "false")
    for k, v in cfg.extra_json5:
        conf.insert_json5(k, v)
    return conf


def _credentials(cfg: SessionConfig) -> security.Credentials | None:
    if cfg.user is not None:
        return security.Credentials(cfg.user, cfg.password or "")
    path = os.environ.get(security.AUTH_FILE_ENV)
    if cfg.mode == "client" and path:
        return security.read_credentials(path)
    return None


def open_session(cfg: SessionConfig) -> zenoh.Session:
    try:
        conf = _zenoh_config(cfg)
    except SwarmError:
        raise
    except Exception as exc:  # zenoh raises ZError for any bad config value
        raise BusError(f"Zenoh configuration rejected ({_short(exc)}); check the endpoint syntax, e.g. tcp/127.0.0.1:7447") from None
    try:
        return zenoh.open(conf)
    except Exception as exc:
        text = str(exc)
        if "Address already in use" in text:
            raise BusError(
                f"cannot listen on {', '.join(cfg.listen)}: the port is in use; "
                "stop the other swarm or pass --listen tcp/127.0.0.1:PORT with a free port"
            ) from None
        if "Unable to connect" in text and _credentials(cfg) is not None:
            raise BusError(
                f"no Zenoh router at {', '.join(cfg.connect)} accepted this session: none answers, "
                "or it refused the credentials (user or password wrong) or the TLS certificate; "
                "check --connect, --auth-file and --tls-ca"
            ) from None
        if "Unable to connect" in text:
            raise BusError(
                f"no Zenoh router answers at {', '.join(cfg.connect)}; start `swarm up` first "
                "or pass --connect with the router's endpoint (a `swarm up` router also wants the "
                "run's credentials: --auth-file runs/<run>/auth/observer.cred, or $SWARM_AUTH_FILE)"
            ) from None
        raise BusError(f"cannot open a Zenoh session ({_short(exc)})") from None


def _short(exc: BaseException) -> str:
    return str(exc).split(" at /")[0]


def live_runs(cfg: SessionConfig, role: Role = Role.WORLD, timeout_s: float = 1.0) -> set[str]:
    """Run ids that have a liveliness token of `role` on the router `cfg` connects to."""
    session = open_session(cfg)
    try:
        replies = session.liveliness().get(keys.alive_pattern("*", role), timeout=timeout_s)
        return {str(r.ok.key_expr).split("/")[1] for r in replies if r.ok is not None}
    finally:
        session.close()


class Rejections:
    """Counts malformed or refused input by reason. Logs the first of each (key, reason), at
    most LOG_BURST lines per LOG_WINDOW_S (a flood of hostile keys cannot flood the log); the
    next line that is logged says how many were left out."""

    LOG_BURST = 5
    LOG_WINDOW_S = 10.0
    MAX_KEYS = 1024  # (key, reason) pairs remembered; beyond, refusals are only counted

    def __init__(self, now_s: Callable[[], float] = time.monotonic) -> None:
        self._lock = threading.Lock()
        self._now_s = now_s
        self.by_reason: Counter[str] = Counter()
        self._logged: set[tuple[str, str]] = set()
        self._window_start = -math.inf
        self._window_lines = 0
        self.unlogged = 0  # first refusals of a (key, reason) held back by the limit, not yet reported

    def add(self, key_expr: str, reason: str, detail: str) -> None:
        with self._lock:
            self.by_reason[reason] += 1
            if (key_expr, reason) in self._logged:
                return
            now = self._now_s()
            if now - self._window_start >= self.LOG_WINDOW_S:
                self._window_start, self._window_lines = now, 0
            emit = self._window_lines < self.LOG_BURST and len(self._logged) < self.MAX_KEYS
            if emit:
                self._logged.add((key_expr, reason))
                self._window_lines += 1
                left_out, self.unlogged = self.unlogged, 0
            else:
                self.unlogged += 1
        if emit:
            log.warning("rejected message on %s: %s (%s); further ones from there are only counted%s",
                        key_expr, reason, detail[:200],
                        f"; {left_out} refusals on keys not yet logged were held back (rate limit)" if left_out else "")

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.by_reason.values())

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.by_reason)


class Publisher:
    def __init__(self, bus: Bus, topic: Topic, key_expr: str, remote_only: bool = False):
        self.topic = topic
        self.key_expr = key_expr
        self._pub = bus.session.declare_publisher(
            key_expr, encoding=zenoh.Encoding(codec.content_type(topic.msg)), priority=_PRIORITY[topic.prio],
            congestion_control=bus.congestion(topic.prio),
            allowed_destination=zenoh.Locality.REMOTE if remote_only else None,
        )

    def put(self, msg: Any) -> bytes:
        """Publish `msg`; returns its encoding (for `put_encoded` on a copy's publisher)."""
        data = codec.encode(msg)
        self._pub.put(data)
        return data

    def put_encoded(self, data: bytes) -> None:
        self._pub.put(data)

    @property
    def has_subscribers(self) -> bool:
        """Whether anyone subscribes to this key now (lets optional messages be skipped)."""
        return self._pub.matching_status.matching

    def close(self) -> None:
        self._pub.undeclare()


WAKE_CHUNK = "wake"  # last key chunk of the empty samples a bus's waker queues (they never leave the process)


class Inlet:
    """A subscription its owner reads (`Bus.inlet`). Zenoh's receiving thread only queues each
    sample in a ring (no Python, no GIL; with `capacity` samples waiting, the oldest is dropped);
    `take` and `wait` decode and check them on the caller's thread, as `Bus.subscribe` does, and
    return (topic, message) pairs in arrival order."""

    def __init__(self, sub: Any, single: tuple[Topic | None, Callable[[str, bytes], Any]] | None = None,
                 by_chunk: dict[str, tuple[Topic, Callable[[str, bytes], Any]]] | None = None):
        self._sub = sub
        self._single = single
        self._by_chunk = by_chunk or {}
        self._put = zenoh.SampleKind.PUT

    def take(self) -> list[tuple[Topic | None, Any]]:
        """Every message queued now, less the refused ones; never blocks."""
        out: list[tuple[Topic | None, Any]] = []
        while (sample := self._sub.try_recv()) is not None:
            self._add(sample, out)
        return out

    def wait(self) -> list[tuple[Topic | None, Any]]:
        """Block until a sample is queued (a waker's empty one too), then `take`. Without a
        waker it may block for ever: Python's signals are handled only once it returns."""
        out: list[tuple[Topic | None, Any]] = []
        self._add(self._sub.recv(), out)
        out += self.take()
        return out

    def _add(self, sample: zenoh.Sample, out: list[tuple[Topic | None, Any]]) -> None:
        if sample.kind != self._put:
            return
        key = str(sample.key_expr)
        # a waker's sample, or another topic under the shared keys (this UAV's command): not asked for
        entry = self._single or self._by_chunk.get(key.rsplit("/", 1)[1])
        if entry is not None:
            msg = entry[1](key, sample.payload.to_bytes())
            if msg is not None:
                out.append((entry[0], msg))

    def undeclare(self) -> None:
        self._sub.undeclare()


class Bus:
    """One Zenoh session bound to run `run`, speaking as `sender`."""

    def __init__(self, cfg: SessionConfig, run: str, sender: str, realtime: bool = False):
        self.run = keys.check_run_id(run)
        self.sender = sender
        # every lane drops (see _CONGESTION); set before declaring publishers, it applies to those after
        self.realtime = realtime
        self.rejections = Rejections()
        self.session = open_session(cfg)
        self._closables: list[Any] = []
        self._seq = 0
        self._seq_lock = threading.Lock()
        self._closed = False
        self._stop_wakers = threading.Event()
        self._wakers: list[threading.Thread] = []

    def congestion(self, prio: Prio) -> zenoh.CongestionControl:
        return congestion(prio, self.realtime)

    # --- headers -------------------------------------------------------------------------
    def next_seq(self) -> int:
        with self._seq_lock:
            self._seq += 1
            return self._seq

    # --- publish -------------------------------------------------------------------------
    def publisher(self, topic: Topic, remote_only: bool = False, **fields: object) -> Publisher:
        """`remote_only`: not heard by this session's own subscribers (an agent's command is not
        queued in its own woken inlet)."""
        pub = Publisher(self, topic, keys.key(topic, self.run, **fields), remote_only)
        self._closables.append(pub)
        return pub

    def put(self, topic: Topic, msg: Any, **fields: object) -> None:
        """One sample on `topic` without a declared publisher (a re-send on a key left behind)."""
        self.session.put(keys.key(topic, self.run, **fields), codec.encode(msg),
                         encoding=zenoh.Encoding(codec.content_type(topic.msg)),
                         priority=_PRIORITY[topic.prio], congestion_control=self.congestion(topic.prio))

    def raw_publisher(self, key_expr: str) -> Any:
        """A publisher of undecoded bytes on the control lane (benchmarks, fault injection)."""
        pub = self.session.declare_publisher(key_expr, priority=_PRIORITY[Prio.CONTROL],
                                             congestion_control=self.congestion(Prio.CONTROL))
        self._closables.append(pub)
        return pub

    def drop(self, handle: Any) -> None:
        """Undeclare one publisher, subscription or token early (e.g. a neighbour cell left behind)."""
        if handle in self._closables:
            self._closables.remove(handle)
        handle.close() if isinstance(handle, Publisher) else handle.undeclare()

    # --- subscribe -----------------------------------------------------------------------
    def subscribe(self, topic: Topic, on_msg: Callable[[Any], None], check: Callable[[str, Any], str | None] | None = None,
                  remote_only: bool = False, **fields: object) -> Any:
        """Decode every sample on `topic` (placeholders not given are `*`) and pass the message
        to `on_msg`. `check(key, msg)` may return a rejection reason. Malformed samples and
        samples of another run are counted in `rejections` and dropped. `remote_only`: not the
        samples this session publishes itself (an agent does not hear its own neighbour state)."""
        accept = self._acceptor(topic, check)
        put = zenoh.SampleKind.PUT

        def callback(sample: zenoh.Sample) -> None:
            if sample.kind == put:
                msg = accept(str(sample.key_expr), sample.payload.to_bytes())
                if msg is not None:
                    on_msg(msg)

        sub = self.session.declare_subscriber(keys.pattern(topic, self.run, **fields), _direct(callback),
                                              allowed_origin=zenoh.Locality.REMOTE if remote_only else None)
        self._closables.append(sub)
        return sub

    def inlet(self, topics: tuple[Topic, ...], check: Callable[[str, Any], str | None] | None = None,
              remote_only: bool = False, capacity: int = 64, wake_every_s: float | None = None,
              **fields: object) -> Inlet:
        """Like `subscribe`, but read by the caller (`Inlet.take`, `Inlet.wait`) instead of a
        callback; `topics` share one subscription when their keys differ only in the last chunk
        (an agent's state and camera). `wake_every_s`: a thread of this bus queues an empty
        sample that often, so a `wait` ends at least that often (then the inlet hears this
        session too: its other publishers on these keys must be `remote_only`)."""
        key_expr, by_chunk = keys.shared_pattern(topics, self.run, **fields)
        if wake_every_s is not None and (remote_only or by_chunk is None):
            raise ValueError("a woken inlet hears this session (not remote_only) and shares its keys among topics")
        sub = self.session.declare_subscriber(
            key_expr, zenoh.handlers.RingChannel(capacity),
            allowed_origin=zenoh.Locality.REMOTE if remote_only else None)
        if by_chunk is None:
            inlet = Inlet(sub, single=(topics[0], self._acceptor(topics[0], check)))
        else:
            inlet = Inlet(sub, by_chunk={c: (t, self._acceptor(t, check)) for c, t in by_chunk.items()})
        self._closables.append(inlet)
        if wake_every_s is not None:
            self._start_waker(key_expr.rsplit("/", 1)[0] + "/" + WAKE_CHUNK, wake_every_s)
        return inlet

    def raw_inlet(self, key_expr: str, capacity: int = 64) -> Inlet:
        """Every sample under `key_expr` as (None, (key, bytes)), undecoded, read by the caller."""
        inlet = Inlet(self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity)),
                      single=(None, lambda k, data: (k, data)))
        self._closables.append(inlet)
        return inlet

    def _start_waker(self, wake_key: str, every_s: float) -> None:
        def wake() -> None:
            while not self._stop_wakers.wait(every_s):
                self.session.put(wake_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

        t = threading.Thread(target=wake, name="inlet-wake", daemon=True)
        t.start()
        self._wakers.append(t)

    def _acceptor(self, topic: Topic, check: Callable[[str, Any], str | None] | None) -> Callable[[str, bytes], Any | None]:
        """The message a sample of `topic` holds, or None (counted in `rejections`): undecodable,
        another run's, keyed by another UAV id than it names, or refused by `check(key, msg)`."""
        run, cls = self.run, topic.msg
        id_at = _id_position(topic)
        decode, reject = codec.decode, self.rejections.add

        def accept(key_expr: str, data: bytes) -> Any | None:
            try:
                msg = decode(data, cls)
            except DecodeError as exc:
                reject(key_expr, exc.reason, exc.detail)
                return None
            if msg.header.run != run:
                reject(key_expr, "wrong_run", f"header run {msg.header.run!r}")
                return None
            if id_at is not None or check is not None:
                reason = _key_mismatch(id_at, key_expr, msg) or (check(key_expr, msg) if check else None)
                if reason:
                    reject(key_expr, reason, f"from {msg.header.sender!r}")
                    return None
            return msg

        return accept

    def subscribe_raw(self, key_expr: str, on_sample: Callable[[str, bytes], None], direct: bool = False) -> Any:
        """Every sample under `key_expr` as (key, bytes), undecoded (observers, recorders), on a
        Python thread of its own or (`direct`) on Zenoh's receiving thread, as `subscribe`."""

        def callback(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.PUT:
                on_sample(str(sample.key_expr), sample.payload.to_bytes())

        sub = self.session.declare_subscriber(key_expr, _direct(callback) if direct else callback)
        self._closables.append(sub)
        return sub

    # --- liveliness ----------------------------------------------------------------------
    def declare_alive(self, role: Role, ident: object) -> Any:
        token = self.session.liveliness().declare_token(keys.alive_key(self.run, role, ident))
        self._closables.append(token)
        return token

    def watch_alive(self, on_change: Callable[[Role, str, bool], None], role: Role | None = None) -> Any:
        """Call `on_change(role, id, alive)` for present tokens and every later change."""

        def callback(sample: zenoh.Sample) -> None:
            parsed = keys.parse_alive(str(sample.key_expr))
            if parsed is not None:
                on_change(parsed[0], parsed[1], sample.kind == zenoh.SampleKind.PUT)

        # liveliness changes are rare and their handlers may query the session: default thread
        sub = self.session.liveliness().declare_subscriber(
            keys.alive_pattern(self.run, role), callback, history=True
        )
        self._closables.append(sub)
        return sub

    def alive_now(self, role: Role | None = None, timeout_s: float = 1.0) -> set[tuple[Role, str]]:
        found = set()
        for reply in self.session.liveliness().get(keys.alive_pattern(self.run, role), timeout=timeout_s):
            if reply.ok is not None:
                parsed = keys.parse_alive(str(reply.ok.key_expr))
                if parsed is not None:
                    found.add(parsed)
        return found

    # --- queryables (the scenario as loaded) -------------------------------------------
    def serve(self, key_expr: str, payload: bytes, encoding: str = "application/json") -> Any:
        """Answer every query on `key_expr` with `payload` (the run's meta, hosts, scenario)."""
        enc = zenoh.Encoding(encoding)

        def callback(query: zenoh.Query) -> None:
            query.reply(key_expr, payload, encoding=enc)

        q = self.session.declare_queryable(key_expr, callback)
        self._closables.append(q)
        return q

    def fetch(self, key_expr: str, timeout_s: float = 2.0) -> bytes | None:
        for reply in self.session.get(key_expr, timeout=timeout_s):
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
        return None

    def connected_to_router(self) -> bool:
        """Whether this client still has a router; a client that lost it sees every token go."""
        return bool(list(self.session.info.routers_zid()))

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop_wakers.set()
        for t in self._wakers:
            t.join()
        for handle in reversed(self._closables):
            try:
                handle.close() if isinstance(handle, Publisher) else handle.undeclare()
            except zenoh.ZError as exc:  # already gone with a dead session: nothing to release
                log.debug("undeclare failed: %s", _short(exc))
        self._closables.clear()
        self.session.close()

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _direct(fn: Callable[[Any], None]) -> zenoh.handlers.Callback:
    """Run a callback on Zenoh's receiving thread itself. zenoh-python's default hands each
    subscriber's samples to a Python thread of its own, which costs a thread switch per sample
    and loses the order between subscribers (a neighbour state sent before a command was seen
    after the next tick's state). Our callbacks only decode and store, so they may run there."""
    return zenoh.handlers.Callback(fn, indirect=False)


def sent_by(sender: str) -> Callable[[str, Any], str | None]:
    """A `check` for `Bus.subscribe`: refuse messages whose header names another sender."""
    return lambda _key, msg: None if msg.header.sender == sender else "wrong_sender"


def _id_position(topic: Topic) -> int | None:
    """Which chunk of a concrete key of `topic` holds the UAV id (None: not keyed by id)."""
    if "id" not in topic.fields:
        return None
    return 2 + topic.template.split("/").index("{id}")  # after swarm/{run}/


def _key_mismatch(id_at: int | None, key_expr: str, msg: Any) -> str | None:
    """A message keyed by UAV id must carry that id: a command for another UAV is refused."""
    if id_at is None:
        return None
    parts = key_expr.split("/")
    if id_at >= len(parts) or parts[id_at] != str(msg.uav_id):
        return "id_mismatch"
    return None
