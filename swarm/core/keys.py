"""The one registry of key expressions: template, message class and priority lane of each topic.

No key string is spelled out anywhere else. The run id is the second chunk of every key, so two
runs can share one router without crosstalk.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum

from swarm.core.errors import ConfigError
from swarm.core.messages import (
    Camera,
    Command,
    Debug,
    Event,
    Hold,
    NeighbourState,
    Status,
    Tick,
    UavState,
)

ROOT = "swarm"
_RUN_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


class Prio(str, Enum):
    CONTROL = "control"  # ticks, states, neighbour states, commands: one FIFO lane, so order holds
    FRAME = "frame"  # camera frames: may be overtaken by control traffic
    INFO = "info"  # status, events, debug
    OBSERVER = "observer"  # copies for observers only: dropped for a slow reader, never blocking


@dataclass(frozen=True)
class Topic:
    name: str
    template: str  # relative to swarm/{run}/
    msg: type
    prio: Prio  # the bus's priority and congestion control for it (swarm/core/bus.py)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(re.findall(r"{(\w+)}", self.template))


TICK = Topic("tick", "world/tick", Tick, Prio.CONTROL)
STATUS = Topic("status", "world/status", Status, Prio.INFO)
STATE = Topic("state", "uav/{id}/state", UavState, Prio.CONTROL)
CAMERA = Topic("camera", "uav/{id}/camera", Camera, Prio.FRAME)
CMD = Topic("cmd", "uav/{id}/cmd", Command, Prio.CONTROL)
DEBUG = Topic("debug", "uav/{id}/debug", Debug, Prio.INFO)
NBR = Topic("nbr", "nbr/{cx}/{cy}/{id}", NeighbourState, Prio.CONTROL)
EVENTS = Topic("events", "events", Event, Prio.INFO)
HOLD = Topic("hold", "ctl/hold", Hold, Prio.CONTROL)  # swarm.testing's hold and resume (the swarm login only)
# The world's copies of ticks, states and frames for observers (sent only while one subscribes).
# Observers read these, status, events and debug: nothing of theirs shares a lane with a message
# that blocks, so a frozen or slow observer loses samples instead of holding the router back.
OBS_TICK = Topic("obs_tick", "obs/tick", Tick, Prio.OBSERVER)
OBS_STATE = Topic("obs_state", "obs/uav/{id}/state", UavState, Prio.OBSERVER)
OBS_CAMERA = Topic("obs_camera", "obs/uav/{id}/camera", Camera, Prio.OBSERVER)

TOPICS: tuple[Topic, ...] = (TICK, STATUS, STATE, CAMERA, CMD, DEBUG, NBR, EVENTS, HOLD, OBS_TICK, OBS_STATE, OBS_CAMERA)
OBSERVER_TOPICS: tuple[Topic, ...] = (OBS_TICK, STATUS, OBS_STATE, DEBUG, EVENTS, OBS_CAMERA)  # all it reads

ALIVE_TEMPLATE = "alive/{role}/{id}"
SCENARIO_TEMPLATE = "world/scenario"
META_TEMPLATE = "run/meta"
HOSTS_TEMPLATE = "run/hosts"


class Role(str, Enum):
    SUPERVISOR = "supervisor"
    ROUTER = "router"
    WORLD = "world"
    UAV = "uav"
    OBSERVER = "observer"
    RESTARTING = "restarting"  # held by the supervisor, id = UAV id, while that UAV's agent is being restarted


def check_run_id(run: str) -> str:
    if not _RUN_RE.match(run):
        raise ConfigError(
            f"run id {run!r} is not usable in a key; use 1-64 letters, digits, '.', '_' or '-'"
        )
    return run


def key(topic: Topic, run: str, **values: object) -> str:
    """The concrete key of `topic`; every placeholder must be given."""
    missing = set(topic.fields) - set(values)
    if missing:
        raise ValueError(f"key {topic.name} needs {sorted(missing)}")
    return f"{ROOT}/{run}/" + topic.template.format(**{k: str(v) for k, v in values.items()})


def pattern(topic: Topic, run: str, **values: object) -> str:
    """A key expression for `topic`: placeholders not given become `*`."""
    filled = {f: str(values[f]) if f in values else "*" for f in topic.fields}
    return f"{ROOT}/{run}/" + topic.template.format(**filled)


def shared_pattern(topics: tuple[Topic, ...], run: str, **values: object) -> tuple[str, dict[str, Topic] | None]:
    """One key expression for `topics`: a lone topic's `pattern`, or, for topics whose keys differ
    only in the last chunk (a UAV's state and camera), that chunk as `*`, with each topic by it."""
    if len(topics) == 1:
        return pattern(topics[0], run, **values), None
    heads = {pattern(t, run, **values).rsplit("/", 1)[0] for t in topics}
    by_chunk = {t.template.rsplit("/", 1)[1]: t for t in topics}
    if len(heads) != 1 or len(by_chunk) != len(topics) or any("{" in c for c in by_chunk):
        raise ValueError(f"topics {[t.name for t in topics]} do not differ in their last key chunk only")
    return heads.pop() + "/*", by_chunk


def alive_key(run: str, role: Role, ident: object) -> str:
    return f"{ROOT}/{run}/" + ALIVE_TEMPLATE.format(role=role.value, id=ident)


def alive_pattern(run: str, role: Role | None = None) -> str:
    return f"{ROOT}/{run}/alive/{role.value if role else '*'}/*"


def parse_alive(key_expr: str) -> tuple[Role, str] | None:
    parts = key_expr.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "alive":
        return None
    try:
        return Role(parts[3]), parts[4]
    except ValueError:
        return None


def bench_key(run: str, leg: str) -> str:
    """Raw-bytes keys of the Zenoh ping-pong that benchmarks run beside a swarm ("ping", "pong")."""
    return f"{ROOT}/{run}/bench/{leg}"


def scenario_key(run: str) -> str:
    return f"{ROOT}/{run}/{SCENARIO_TEMPLATE}"


def meta_key(run: str) -> str:
    """The run's configuration as meta.json holds it (swarm/core/run_config.py), served by the
    world: the agents fly with it, observers show it."""
    return f"{ROOT}/{run}/{META_TEMPLATE}"


def hosts_key(run: str) -> str:
    """The run's join slots, {host name: [UAV ids]}, served by `swarm up` for `swarm join`."""
    return f"{ROOT}/{run}/{HOSTS_TEMPLATE}"


def topic_of(key_expr: str) -> Topic | None:
    """Which registry topic a concrete key belongs to (None for alive and unknown keys)."""
    parts = key_expr.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    rest = parts[2:]
    for topic in TOPICS:
        tparts = topic.template.split("/")
        if len(tparts) == len(rest) and all(
            t == r or (t.startswith("{") and t.endswith("}")) for t, r in zip(tparts, rest)
        ):
            return topic
    return None
