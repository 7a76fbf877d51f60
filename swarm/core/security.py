"""Router authentication and access control for a swarm that other machines can reach.

Two Zenoh users, both authenticated by user name and password (`transport/auth/usrpwd`, the
router holds the dictionary file):

- `swarm`: the processes the supervisor starts (world, agents); full access to `swarm/**`.
- `observer`: read-only. It may subscribe, query (the scenario), watch liveliness and hold an
  observer liveliness token; every put, delete, queryable or other token it sends is dropped by
  the router's access control, so commands, ticks and alive keys cannot be forged with it. It
  receives samples only on the observer lanes (`keys.OBSERVER_TOPICS`, which drop for a slow
  reader), so a frozen observer cannot hold the router back.
- `agent`: the router of another host that runs agents (`swarm join`). It may read what an
  observer may, put only agent keys (commands, neighbour states, debug) and hold UAV liveliness
  tokens; ticks, states, camera frames and status cannot be forged with it.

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
import secrets
from dataclasses import dataclass, field
from pathlib import Path

from swarm.core import keys
from swarm.core.errors import ConfigError
from swarm.core.ports import RERUN_GRPC_PORT

SWARM_USER = "swarm"
OBSERVER_USER = "observer"
AGENT_USER = "agent"  # `swarm join` on another host: its router logs in as this user
USERS = (SWARM_USER, OBSERVER_USER, AGENT_USER)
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


def ensure_credentials(folder: Path) -> AuthFiles:
    """Reuse the credentials in `folder`, creating any that are missing (random passwords), and
    write the router's dictionary from them."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    files = AuthFiles(folder, folder / DICTIONARY_FILE)
    lines = []
    for user in USERS:
        path = files.credentials(user)
        if path.exists():
            cred = read_credentials(path)
            if cred.user != user:
                raise ConfigError(f"{str(path)!r} holds user {cred.user!r}, expected {user!r}; "
                                  "remove the file to have it created again")
        else:
            cred = Credentials(user, secrets.token_urlsafe(24))
            _write_private(path, f"{cred.user}:{cred.password}\n")
        lines.append(f"{cred.user}:{cred.password}\n")
    _write_private(files.dictionary, "".join(lines))
    return files


def _write_private(path: Path, text: str) -> None:
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    os.chmod(path, 0o600)


def access_control() -> dict:
    """Default deny; `swarm` may do anything under swarm/**; `observer` may only read; `agent`
    may read and put agent keys."""
    everything = f"{keys.ROOT}/**"
    observer_token = keys.alive_pattern("*", keys.Role.OBSERVER)
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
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
            # a joined host's router: it also forwards its agents' subscriptions and tokens, and
            # needs the world's subscriptions (egress) to route its commands there
            {"id": "agent-publish", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": [keys.pattern(t, "*") for t in (keys.CMD, keys.NBR, keys.DEBUG)]},
            {"id": "agent-presence", "messages": ["liveliness_token"], "flows": ["ingress"],
             "permission": "allow", "key_exprs": [keys.alive_pattern("*", keys.Role.UAV)]},
            {"id": "agent-receive", "messages": list(_ALL_MESSAGES), "flows": ["egress"],
             "permission": "allow", "key_exprs": [everything]},
        ],
        "subjects": [{"id": "swarm", "usernames": [SWARM_USER]},
                     {"id": "observer", "usernames": [OBSERVER_USER]},
                     {"id": "agent", "usernames": [AGENT_USER]}],
        "policies": [{"id": "swarm", "rules": ["swarm-all"], "subjects": ["swarm"]},
                     {"id": "observer", "rules": ["observer-ask", "observer-receive", "observer-answers", "observer-presence"],
                      "subjects": ["observer"]},
                     {"id": "agent", "rules": ["observer-ask", "agent-publish", "agent-presence", "agent-receive"],
                      "subjects": ["agent"]}],
    }


def router_json5(files: AuthFiles, tls: TlsFiles | None = None) -> tuple[tuple[str, str], ...]:
    """Router config entries: the password dictionary, access control, and the TLS listener."""
    out = [("transport/auth/usrpwd/dictionary_file", json.dumps(str(files.dictionary))),
           ("access_control", json.dumps(access_control()))]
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
