"""Router authentication and access control for a swarm that other machines can reach.

Zenoh users, each authenticated by user name and password (`transport/auth/usrpwd`, the router
holds the dictionary file):

- `swarm`: the processes the supervisor starts (world, agents); full access to `swarm/**`.
- `observer`: read-only. It may subscribe, query (the scenario), watch liveliness and hold an
  observer liveliness token; every put, delete, queryable or other token it sends is dropped by
  the router's access control, so commands, ticks and alive keys cannot be forged with it. It
  receives samples only on the observer lanes (`keys.OBSERVER_TOPICS`, which drop for a slow
  reader), so a frozen observer cannot hold the router back.
- `join-NAME`, one per join slot (`swarm up --hosts NAME=3-5,...`): the router of another host
  that runs those agents (`swarm join`). It may read what an observer may, put only the agent
  keys of its own UAV ids (their commands, neighbour states and debug) and hold only their
  liveliness tokens: it cannot steer, impersonate or revive another host's UAVs, nor forge
  ticks, states, camera frames or status. `revoke` takes a slot's login away; the router
  reloads its dictionary and access control on SIGHUP (swarm/runtime/router.py).

A session that authenticates as neither is refused at connection time; access control denies by
default. Peers with direct links would bypass the router's rules: every session except the
router is a client. Everything here is plain data: (config key, JSON5 value) pairs for
`SessionConfig.extra_json5`, credentials files, and the text `swarm up` prints.

Credentials files hold one line `user:password` and are created with mode 0600 in a 0700
folder; the router's dictionary holds one such line per user.
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from swarm.core import keys
from swarm.core.errors import ConfigError
from swarm.core.ports import RERUN_GRPC_PORT

SWARM_USER = "swarm"
OBSERVER_USER = "observer"
SLOT_PREFIX = "join-"  # `swarm join` on another host: its router logs in as join-NAME
USERS = (SWARM_USER, OBSERVER_USER)  # every run has these; join slots add theirs
SLOTS_FILE = "slots.json"  # the join slots' UAV ids, {name: [ids]}: what the router's access control allows
_SLOT_RE = re.compile(r"^[A-Za-z0-9_]{1,32}$")
AUTH_FILE_ENV = "SWARM_AUTH_FILE"  # a client without explicit credentials reads this file
DICTIONARY_FILE = "users.txt"

# Every message kind Zenoh 1.10's access control knows.
_ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                 "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")


@dataclass(frozen=True)
class Credentials:
    user: str
    password: str = field(repr=False)


@dataclass(frozen=True)
class AuthFiles:
    """Where one router's credentials live."""

    folder: Path
    dictionary: Path  # the router's user:password dictionary

    def credentials(self, user: str) -> Path:
        return self.folder / f"{user}.cred"


@dataclass(frozen=True)
class TlsFiles:
    """PEM files of the router's TLS listener (tls/ endpoints)."""

    certificate: Path
    private_key: Path


def read_credentials(path: Path) -> Credentials:
    """The `user:password` line of a credentials file."""
    try:
        line = Path(path).read_text(encoding="utf-8").strip()
    except OSError as exc:
        raise ConfigError(f"credentials file {str(path)!r} cannot be read ({exc.strerror}); "
                          "copy the observer.cred that `swarm up` wrote, or check the path") from None
    user, sep, password = line.partition(":")
    if not sep or not user or not password or "\n" in line:
        raise ConfigError(f"credentials file {str(path)!r} must hold one line user:password")
    return Credentials(user, password)


def slot_user(name: str) -> str:
    """The login of join slot `name`."""
    return f"{SLOT_PREFIX}{name}"


def check_slot_name(name: str) -> str:
    if not _SLOT_RE.match(name):
        raise ConfigError(f"host name {name!r}: use 1-32 letters, digits or '_' (e.g. --hosts B=3-5)")
    return name


def read_slots(folder: Path) -> dict[str, tuple[int, ...]]:
    """The join slots of a credentials folder (none if it has no slots file)."""
    path = Path(folder) / SLOTS_FILE
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return {}
    except (OSError, ValueError) as exc:
        raise ConfigError(f"{str(path)!r} is not a slots file ({exc}); remove it to have it written again") from None
    return {check_slot_name(str(name)): tuple(int(i) for i in ids) for name, ids in raw.items()}


def ensure_credentials(folder: Path, slots: dict[str, tuple[int, ...]] | None = None) -> AuthFiles:
    """Reuse the credentials in `folder`, creating any that are missing (random passwords), one
    per user and per join slot in `slots` (name -> UAV ids; None keeps the folder's own), and
    write the router's dictionary and the slots file from them."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    files = AuthFiles(folder, folder / DICTIONARY_FILE)
    slots = read_slots(folder) if slots is None else {check_slot_name(n): tuple(ids) for n, ids in slots.items()}
    for user in (*USERS, *(slot_user(n) for n in slots)):
        path = files.credentials(user)
        if path.exists():
            cred = read_credentials(path)
            if cred.user != user:
                raise ConfigError(f"{str(path)!r} holds user {cred.user!r}, expected {user!r}; "
                                  "remove the file to have it created again")
        else:
            _write_private(path, f"{user}:{secrets.token_urlsafe(24)}\n")
    _write_private(folder / SLOTS_FILE, json.dumps({n: list(ids) for n, ids in slots.items()}, sort_keys=True) + "\n")
    _write_dictionary(files, slots)
    return files


def revoke(folder: Path, name: str) -> tuple[int, ...]:
    """Take join slot `name`'s login away: its credentials file, its dictionary line and its
    access-control rules go (once the router reloads). Returns the slot's UAV ids."""
    folder = Path(folder)
    slots = read_slots(folder)
    if name not in slots:
        raise ConfigError(f"no host {name!r} in this run's join slots; choose one of "
                          f"{', '.join(sorted(slots)) or '(none: the run has no --hosts)'}")
    ids = slots.pop(name)
    _write_private(folder / SLOTS_FILE, json.dumps({n: list(v) for n, v in slots.items()}, sort_keys=True) + "\n")
    _write_dictionary(AuthFiles(folder, folder / DICTIONARY_FILE), slots)
    (folder / f"{slot_user(name)}.cred").unlink(missing_ok=True)
    return ids


def _write_dictionary(files: AuthFiles, slots: dict[str, tuple[int, ...]]) -> None:
    lines = [f"{c.user}:{c.password}\n" for c in (read_credentials(files.credentials(u))
                                                  for u in (*USERS, *(slot_user(n) for n in sorted(slots))))]
    _write_private(files.dictionary, "".join(lines))


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.chmod(path, 0o600)


def access_control(slots: dict[str, tuple[int, ...]] | None = None) -> dict:
    """Default deny; `swarm` may do anything under swarm/**; `observer` may only read; each join
    slot may read and put the agent keys of its own UAV ids, and hold only their tokens."""
    everything = f"{keys.ROOT}/**"
    observer_token = keys.alive_pattern("*", keys.Role.OBSERVER)
    slots = slots or {}
    rules = [
        {"id": "swarm-all", "messages": list(_ALL_MESSAGES), "flows": ["ingress", "egress"],
         "permission": "allow", "key_exprs": [everything]},
        # flows are seen from the router: ingress = sent by the observer, egress = to it
        {"id": "observer-ask", "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                                            "liveliness_query", "query"],
         "flows": ["ingress"], "permission": "allow", "key_exprs": [everything]},
        # samples reach it only on the lanes that drop for a slow reader: a frozen observer
        # cannot hold the router back, whatever it subscribed to
        {"id": "observer-receive", "messages": ["put"], "flows": ["egress"], "permission": "allow",
         "key_exprs": [keys.pattern(t, "*") for t in keys.OBSERVER_TOPICS]},
        {"id": "observer-answers", "messages": ["delete", "reply", "liveliness_token"],
         "flows": ["egress"], "permission": "allow", "key_exprs": [everything]},
        {"id": "observer-presence", "messages": ["liveliness_token"], "flows": ["ingress"],
         "permission": "allow", "key_exprs": [observer_token]},
        # a joined host's router also forwards its agents' subscriptions and tokens, and needs
        # the world's subscriptions (egress) to route its commands there
        {"id": "join-receive", "messages": list(_ALL_MESSAGES), "flows": ["egress"],
         "permission": "allow", "key_exprs": [everything]},
    ]
    subjects = [{"id": "swarm", "usernames": [SWARM_USER]}, {"id": "observer", "usernames": [OBSERVER_USER]}]
    policies = [{"id": "swarm", "rules": ["swarm-all"], "subjects": ["swarm"]},
                {"id": "observer", "rules": ["observer-ask", "observer-receive", "observer-answers",
                                             "observer-presence"], "subjects": ["observer"]}]
    for name, ids in sorted(slots.items()):
        user = slot_user(name)
        rules += [
            {"id": f"{user}-publish", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": [keys.pattern(t, "*", id=i) for i in ids for t in (keys.CMD, keys.NBR, keys.DEBUG)]},
            {"id": f"{user}-presence", "messages": ["liveliness_token"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [keys.alive_key("*", keys.Role.UAV, i) for i in ids]},
        ]
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"id": user, "rules": ["observer-ask", f"{user}-publish", f"{user}-presence", "join-receive"],
                         "subjects": [user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_json5(files: AuthFiles | None, tls: TlsFiles | None = None) -> tuple[tuple[str, str], ...]:
    """Router config entries: the password dictionary and access control (with `files`), and the
    TLS listener (with `tls`, authentication or not)."""
    out = []
    if files is not None:
        out += [("transport/auth/usrpwd/dictionary_file", json.dumps(str(files.dictionary))),
                ("access_control", json.dumps(access_control(read_slots(files.folder))))]
    if tls is not None:
        out += [("transport/link/tls/listen_certificate", json.dumps(str(tls.certificate))),
                ("transport/link/tls/listen_private_key", json.dumps(str(tls.private_key)))]
    return tuple(out)


def client_tls_json5(root_ca: Path) -> tuple[tuple[str, str], ...]:
    """Client config entries to verify a TLS router against `root_ca` (PEM)."""
    return (("transport/link/tls/root_ca_certificate", json.dumps(str(root_ca))),)


def endpoint_host(endpoint: str) -> str:
    """The host part of `proto/host:port` (brackets of an IPv6 address removed)."""
    _, _, rest = endpoint.partition("/")
    host = rest.rpartition(":")[0] if ":" in rest else rest
    return host.strip("[]")


def is_loopback(endpoint: str) -> bool:
    host = endpoint_host(endpoint)
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: assume it is reachable from elsewhere
        return False


def reachable_from_elsewhere(listen: tuple[str, ...]) -> bool:
    return any(not is_loopback(ep) for ep in listen)


def attach_instructions(listen: tuple[str, ...], run: str, files: AuthFiles | None,
                        host_hint: str) -> list[str]:
    """What `swarm up` prints when its router listens beyond loopback."""
    remote = [ep for ep in listen if not is_loopback(ep)]
    lines = ["attach from another machine (read-only):"]
    if files is None:
        lines.append("  [warning] authentication is off: anyone who reaches the port can send commands")
    else:
        lines.append(f"  1. copy {files.credentials(OBSERVER_USER)} to that machine")
    for ep in remote:
        proto, _, rest = ep.partition("/")
        host = endpoint_host(ep)
        port = rest.rpartition(":")[2]
        if host in ("0.0.0.0", "::"):
            host = host_hint
        target = f"{proto}/{host}:{port}" if ":" not in host else f"{proto}/[{host}]:{port}"
        auth = " --auth-file observer.cred" if files is not None else ""
        tls = " --tls-ca ca.pem" if proto == "tls" else ""
        lines.append(f"  {'2. ' if files else ''}swarm observe --connect {target} --run {run}{auth}{tls} --spawn")
    lines.append(f"  (--serve instead of --spawn serves a viewer: rerun rerun+http://HOST:{RERUN_GRPC_PORT}/proxy)")
    return lines
