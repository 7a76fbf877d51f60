"""`swarm join`: agents of a run whose world runs on another host, one command per host.

The standard Zenoh deployment for several hosts: one router per host. `swarm up --agents 0-2
--listen tcp/ADDR:7447` runs the first router, the world and its share of the agents;
`swarm join --connect tcp/ADDR:7447 --agents 3-5` starts this host's router, linked to that one
(logged in as the `agent` user of swarm/core/security.py where authentication is on), and the other
agents as clients of it, under the same supervisor code as `swarm up`. It returns when the
world says the run is done; it fails with one line when it cannot join.
"""

from __future__ import annotations

import json
import os
import socket
import threading
from dataclasses import dataclass, field
from pathlib import Path

from rich.console import Console

from agents.plugins import params_type
from swarm.core import keys, run_config, scenario, security
from swarm.core.bus import ONE_WORKER_ENV, sent_by
from swarm.core.clock import Clock, WallClock
from swarm.core.errors import BusError, ConfigError, SwarmError
from swarm.core.messages import Status
from swarm.core.ports import free_endpoint
from swarm.core.run_config import Overrides
from swarm.core.scenario import MAX_UAVS
from swarm.runtime.supervisor import ProcSpec, Supervisor

JOIN_TIMEOUT_S = 60.0


def parse_ids(text: str, what: str = "--agents") -> tuple[int, ...]:
    """`0-2,7` -> (0, 1, 2, 7): ranges and lists of UAV ids, sorted, each once."""
    out: set[int] = set()
    for part in text.split(","):
        lo, dash, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi) if dash else int(lo)
        except ValueError:
            raise ConfigError(f"{what} {text!r}: give UAV ids as ranges and lists, e.g. 0-2,7") from None
        if not 0 <= a <= b < MAX_UAVS:
            raise ConfigError(f"{what} {text!r}: {part.strip()!r} is not a range of ids 0 to {MAX_UAVS - 1}")
        out.update(range(a, b + 1))
    return tuple(sorted(out))


def format_ids(ids: tuple[int, ...]) -> str:
    """(0, 1, 2, 7) -> `0-2,7`, the form --agents takes."""
    parts, start = [], None
    for k, i in enumerate(ids):
        if start is None:
            start = i
        if k + 1 == len(ids) or ids[k + 1] != i + 1:
            parts.append(str(start) if start == i else f"{start}-{i}")
            start = None
    return ",".join(parts)


DEFAULT_SLOT = "remote"  # the one join slot of `swarm up --agents ...` without --hosts


def parse_hosts(text: str) -> dict[str, tuple[int, ...]]:
    """`B=3-5,C=6,7` -> {"B": (3, 4, 5), "C": (6, 7)}: join slots, each a host name and its ids."""
    groups: list[tuple[str, list[str]]] = []
    for part in text.split(","):
        name, eq, ids = part.partition("=")
        if eq:
            groups.append((security.check_slot_name(name.strip()), [ids]))
        elif groups:
            groups[-1][1].append(part)
        else:
            raise ConfigError(f"--hosts {text!r}: give NAME=IDS per host, e.g. --hosts B=3-5,C=6-8")
    out: dict[str, tuple[int, ...]] = {}
    for name, ids in groups:
        if name in out:
            raise ConfigError(f"--hosts {text!r}: host {name} is named twice")
        out[name] = parse_ids(",".join(ids), f"--hosts {name}=")
    return out


def plan_slots(agents: str | None, hosts: str | None, n: int) -> tuple[tuple[int, ...] | None, dict[str, tuple[int, ...]]]:
    """(the UAV ids whose agents run here, None for all; the join slots) of `swarm up --agents
    ... --hosts ...`: every UAV id in exactly one of them."""
    local = parse_ids(agents) if agents is not None else None
    if local is not None and local[-1] >= n:
        raise ConfigError(f"--agents {agents}: UAV {local[-1]} does not exist with --n {n}; use ids 0 to {n - 1}")
    if hosts is None:
        remote = tuple(i for i in range(n) if local is not None and i not in local)
        return local, ({DEFAULT_SLOT: remote} if remote else {})
    slots = parse_hosts(hosts)
    taken: dict[int, str] = {}
    for name, ids in slots.items():
        for i in ids:
            if i >= n:
                raise ConfigError(f"--hosts {name}={format_ids(ids)}: UAV {i} does not exist with --n {n}")
            if i in taken:
                raise ConfigError(f"--hosts: UAV {i} is in both {taken[i]} and {name}; give each id to one host")
            taken[i] = name
    if local is None:
        local = tuple(i for i in range(n) if i not in taken)
    both = [i for i in local if i in taken]
    if both:
        raise ConfigError(f"--agents {format_ids(local)} and --hosts share UAV {both[0]}; give each id to one host")
    missing = [i for i in range(n) if i not in taken and i not in local]
    if missing:
        raise ConfigError(f"UAVs {format_ids(tuple(missing))} are neither in --agents nor in --hosts; "
                          f"give every id 0 to {n - 1} to one host")
    return local, slots


def join_instructions(listen: tuple[str, ...], run: str, slots: dict[str, tuple[int, ...]], auth: bool,
                      host_hint: str) -> list[str]:
    """What `swarm up` prints for the agents other hosts must run: one command per join slot."""
    ep = next((e for e in listen if not security.is_loopback(e)), listen[0])
    proto, _, rest = ep.partition("/")
    host = security.endpoint_host(ep)
    if host in ("0.0.0.0", "::"):
        host = host_hint
    target = f"{proto}/{host}:{rest.rpartition(':')[2]}"
    lines = [f"waiting for agents {format_ids(tuple(sorted(i for ids in slots.values() for i in ids)))} from other hosts:"]
    for name, ids in slots.items():
        user = security.slot_user(name)
        if auth:
            lines.append(f"  host {name}: copy {user}.cred (in the run's auth folder) there, then:")
        cred = f" --auth-file {user}.cred" if auth else ""
        lines.append(f"  swarm join --connect {target} --run {run} --agents {format_ids(ids)}{cred}")
    return lines


@dataclass(frozen=True)
class JoinOptions:
    run: str
    connect: tuple[str, ...]
    agents: tuple[int, ...] | None = None  # None: every UAV of this host's join slot
    overrides: Overrides = field(default_factory=Overrides)  # must agree with the run's configuration
    auth_file: Path | None = None
    tls_ca: Path | None = None
    listen: str = ""  # this host's router endpoint for its agents (default: a free loopback port)
    run_dir: Path | None = None
    join_timeout_s: float = JOIN_TIMEOUT_S


def router_json5(o: JoinOptions, dictionary: Path | None) -> tuple[tuple[str, str], ...]:
    """This host's router: linked to the remote one; opening fails if that link cannot be made
    within the join timeout (a router would otherwise retry for ever). With a login it presents
    it there, and asks the same of this host's agents (`dictionary`): a Zenoh router that logs
    in with a user name also wants one from every session that connects to it."""
    out = [("connect/endpoints", json.dumps(list(o.connect))),
           ("connect/timeout_ms", str(int(o.join_timeout_s * 1000))),
           ("connect/exit_on_failure", "true")]
    if o.auth_file is not None and dictionary is not None:  # both or neither (see join)
        cred = security.read_credentials(o.auth_file)
        out += [("transport/auth/usrpwd/user", json.dumps(cred.user)),
                ("transport/auth/usrpwd/password", json.dumps(cred.password)),
                ("transport/auth/usrpwd/dictionary_file", json.dumps(str(dictionary)))]
    if o.tls_ca is not None:
        out += list(security.client_tls_json5(o.tls_ca))
    return tuple(out)


def _local_dictionary(auth_file: Path, run_dir: Path) -> Path:
    """This host's router's user dictionary: the one login of `auth_file`."""
    cred = security.read_credentials(auth_file)
    folder = run_dir / "auth"
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    path = folder / security.DICTIONARY_FILE
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(f"{cred.user}:{cred.password}\n")
    return path


class _Done:
    def __init__(self) -> None:
        self.event = threading.Event()

    def on_status(self, msg: Status) -> None:
        if msg.done:
            self.event.set()


def join(o: JoinOptions, console: Console, clock: Clock | None = None) -> int:
    clock = clock or WallClock()
    keys.check_run_id(o.run)
    run_dir = o.run_dir or Path("runs") / o.run / f"join-{socket.gethostname()}"
    run_dir.mkdir(parents=True, exist_ok=True)
    listen = o.listen or free_endpoint()
    dictionary = _local_dictionary(o.auth_file, run_dir) if o.auth_file is not None else None
    try:
        sup = Supervisor(o.run, run_dir, (listen,), clock, router_json5(o, dictionary))
    except BusError as exc:
        if "cannot listen" in str(exc):  # this host's own --listen endpoint
            raise
        raise SwarmError(f"cannot join run {o.run}: no router at {', '.join(o.connect)} accepted this host's "
                         f"router within {o.join_timeout_s:.0f} s (none answers, or it refused "
                         f"{'the credentials in ' + str(o.auth_file) if o.auth_file else 'a login without --auth-file'}); "
                         "check --connect and --auth-file") from None
    # this host's agents log in to this host's router as the same user (or not at all)
    if o.auth_file is not None:
        os.environ[security.AUTH_FILE_ENV] = str(Path(o.auth_file).resolve())
    else:
        os.environ.pop(security.AUTH_FILE_ENV, None)
    done = _Done()
    try:
        sup.bus.subscribe(keys.STATUS, done.on_status, sent_by("world"))
        _wait_world(sup, o, clock)
        if o.agents is not None:  # UAVs of the run first, then of this host's slot
            _check_ids(sup, o, o.agents)
        agents = _slot_ids(sup, o)
        _check_config(sup, o)
        taken = sorted(int(i) for _, i in sup.bus.alive_now(keys.Role.UAV) if i.isdigit() and int(i) in agents)
        if taken:
            raise SwarmError(f"UAVs {taken} of run {o.run} are already flown by other agents; "
                             "choose other ids with --agents")
        specs = [ProcSpec(f"uav-{i}", "agent",
                          ("--run", o.run, "--connect", listen, "--exit-with-parent", "--id", str(i)),
                          keys.Role.UAV, str(i), env=ONE_WORKER_ENV) for i in agents]
        for spec in specs:
            sup.spawn(spec)
        sup.wait_alive(specs, timeout_s=o.join_timeout_s)
        console.print(f"[bold]joined run {o.run}[/] at {', '.join(o.connect)}: agents {format_ids(agents)} "
                      f"alive; logs in {run_dir / 'logs'}")
        return _watch(sup, o, done, console, clock)
    except KeyboardInterrupt:
        console.print("interrupted: stopping this host's agents")
        return 130
    finally:
        sup.stop()
        sup.close()


def _wait_world(sup: Supervisor, o: JoinOptions, clock: Clock) -> None:
    deadline = clock.now_s() + o.join_timeout_s
    while not sup.is_alive(keys.Role.WORLD, "0"):
        if clock.now_s() > deadline:
            raise SwarmError(f"cannot join run {o.run}: the router at {', '.join(o.connect)} shows no live world "
                             f"of that run within {o.join_timeout_s:.0f} s; start `swarm up --agents ...` there "
                             "first, or check --run")
        clock.sleep_s(0.1)


def _slot_ids(sup: Supervisor, o: JoinOptions) -> tuple[int, ...]:
    """The UAV ids this host flies: --agents, which must lie in its login's join slot (the
    router refuses the others' keys anyway), or the whole slot."""
    payload = sup.bus.fetch(keys.hosts_key(o.run), timeout_s=o.join_timeout_s)
    slots = {str(n): tuple(int(i) for i in ids) for n, ids in json.loads(payload).items()} if payload else {}
    user = security.read_credentials(o.auth_file).user if o.auth_file is not None else None
    name = user.removeprefix(security.SLOT_PREFIX) if user and user.startswith(security.SLOT_PREFIX) else None
    if name is None:  # no login (a run without authentication): the ids given
        if o.agents is None:
            raise ConfigError(f"run {o.run}: give --agents (without --auth-file no join slot says which UAVs)")
        return o.agents
    if name not in slots:
        raise ConfigError(f"run {o.run} has no join slot {name!r} (it has {', '.join(sorted(slots)) or 'none'}); "
                          "copy the join-NAME.cred of this host's slot from the world's host")
    mine = slots[name]
    agents = o.agents if o.agents is not None else mine
    outside = [i for i in agents if i not in mine]
    if outside:
        raise ConfigError(f"--agents {format_ids(agents)}: host {name}'s login ({o.auth_file}) may fly only UAVs "
                          f"{format_ids(mine)}; UAV {outside[0]} belongs to another host")
    return agents


def _check_ids(sup: Supervisor, o: JoinOptions, agents: tuple[int, ...]) -> None:
    """The ids must be UAVs of the run: the world serves its scenario as loaded."""
    payload = sup.bus.fetch(keys.scenario_key(o.run), timeout_s=o.join_timeout_s)
    if payload is None:
        raise SwarmError(f"cannot join run {o.run}: its world did not send its scenario; check the link")
    n = scenario.parse(payload.decode("utf-8"), f"run {o.run}'s scenario").n
    if agents[-1] >= n:
        raise SwarmError(f"--agents {format_ids(agents)}: run {o.run} has {n} UAVs (ids 0 to {n - 1})")


def _check_config(sup: Supervisor, o: JoinOptions) -> None:
    """This host's own options must agree with the configuration the run's world serves (its
    agents fly that one; they check it again themselves)."""
    where = keys.meta_key(o.run)
    payload = sup.bus.fetch(where, timeout_s=o.join_timeout_s)
    if payload is None:
        raise SwarmError(f"cannot join run {o.run}: its world did not send its configuration; check the link")
    run_config.check_agrees(run_config.decode(payload, where, params_type), o.overrides, o.run)


def _watch(sup: Supervisor, o: JoinOptions, done: _Done, console: Console, clock: Clock) -> int:
    """Until the world says the run is done. A world unseen for the join timeout (the link to
    its host is gone and not made again: its router restarted or reloaded, or refused this host's
    login) ends this host's part."""
    unseen_since: float | None = None
    while not done.event.is_set():
        for line in sup.poll():
            console.print(line, highlight=False)
        if sup.is_alive(keys.Role.WORLD, "0"):
            unseen_since = None
        elif unseen_since is None:
            unseen_since = clock.now_s()
        elif clock.now_s() - unseen_since > o.join_timeout_s and not done.event.is_set():
            raise SwarmError(f"run {o.run}: the world at {', '.join(o.connect)} went away before the run "
                             f"ended and was not back within {o.join_timeout_s:.0f} s (link lost, this host's "
                             "login revoked, or the world failed there)")
        clock.sleep_s(0.1)
    console.print(f"run {o.run} is done; this host's agents stop (the summary is on the world's host)")
    return 0
