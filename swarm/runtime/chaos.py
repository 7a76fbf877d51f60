"""Scheduled fault injection for `swarm up --chaos`.

Syntax: rules separated by ';', each `ACTION TARGET:WHEN[,count=N]` where ACTION is kill
(SIGKILL), term, stop (SIGSTOP) or cont, TARGET a process name or a glob over names (uav-*,
world), and WHEN `at=Ts` (once, at simulated time T seconds) or `every=Ts` (from T, then every
T seconds). A glob picks one running match, drawn with the run's seed. Examples:
`kill uav-2:at=4s`, `kill uav-*:every=5s,count=2`, `stop uav-1:at=3s; cont uav-1:at=6s`.
"""

from __future__ import annotations

import fnmatch
import random
import re
import signal
from dataclasses import dataclass

from swarm.core.errors import ConfigError

ACTIONS = {"kill": signal.SIGKILL, "term": signal.SIGTERM, "stop": signal.SIGSTOP, "cont": signal.SIGCONT}
_RULE = re.compile(r"^\s*(\w+)\s+([\w.*?\[\]-]+)\s*:\s*(at|every)\s*=\s*([0-9.]+)\s*s?\s*(?:,\s*count\s*=\s*(\d+))?\s*$")


@dataclass(frozen=True)
class ChaosRule:
    action: str
    target: str  # name or glob
    first_s: float  # simulated time of the first shot [s]
    every_s: float | None  # None: once
    count: int  # how many shots at most

    @property
    def sig(self) -> signal.Signals:
        return ACTIONS[self.action]


def parse(text: str) -> list[ChaosRule]:
    rules = []
    for part in (p for p in text.split(";") if p.strip()):
        m = _RULE.match(part)
        if not m or m.group(1) not in ACTIONS:
            raise ConfigError(f"--chaos {part.strip()!r} is not 'ACTION TARGET:at=Ts' or 'ACTION TARGET:every=Ts[,count=N]' "
                              f"with ACTION one of {', '.join(ACTIONS)}; e.g. --chaos 'kill uav-2:at=4s'")
        action, target, when, secs, count = m.groups()
        t = float(secs)
        if when == "every" and t <= 0:
            raise ConfigError(f"--chaos {part.strip()!r}: every= needs a period > 0 s")
        rules.append(ChaosRule(action, target, t, t if when == "every" else None,
                               int(count) if count else (1 if when == "at" else 1_000_000)))
    return rules


class ChaosSchedule:
    """Decides, as simulated time advances, which process gets which signal."""

    def __init__(self, rules: list[ChaosRule], seed: int):
        self.rules = rules
        self._rng = random.Random(seed)
        self._next = [r.first_s for r in rules]
        self._left = [r.count for r in rules]

    def due(self, t_sim_s: float, running: list[str]) -> list[tuple[str, ChaosRule]]:
        """(process name, rule) pairs to fire now; each rule fires at most once per call."""
        out = []
        for k, rule in enumerate(self.rules):
            if self._left[k] <= 0 or t_sim_s < self._next[k]:
                continue
            matches = sorted(n for n in running if fnmatch.fnmatchcase(n, rule.target))
            if not matches:
                continue
            out.append((self._rng.choice(matches), rule))
            self._left[k] -= 1
            self._next[k] = self._next[k] + rule.every_s if rule.every_s else float("inf")
        return out
