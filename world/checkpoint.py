"""The world's checkpoint: enough to resume a run where a killed world left it."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from swarm.core.record import write_json
from world.kinematics import Kin

CHECKPOINT_FILE = "checkpoint.json"


@dataclass(frozen=True)
class Checkpoint:
    next_tick: int  # the tick a resumed world publishes first
    kin: dict[int, Kin]  # every UAV's pose at `next_tick`
    arrived: list[int]
    lost: list[int]
    collisions: dict[str, int]
    nbr_cells: tuple[tuple[int, int, int], ...] = ()  # the directory the next tick publishes
    flight_state: dict[str, list] | None = None  # the quadrotors' full state (world/quadrotor.py)


def save_checkpoint(run_dir: Path, ckpt: Checkpoint) -> None:
    write_json(Path(run_dir) / CHECKPOINT_FILE, {
        "next_tick": ckpt.next_tick,
        "kin": {str(i): {"pos": list(k.pos_xy), "vel": list(k.vel_xy), "yaw": k.yaw_rad} for i, k in ckpt.kin.items()},
        "arrived": ckpt.arrived, "lost": ckpt.lost, "collisions": ckpt.collisions,
        "nbr_cells": [list(c) for c in ckpt.nbr_cells],
        **({} if ckpt.flight_state is None else {"flight_state": ckpt.flight_state}),
    })


def load_checkpoint(run_dir: Path) -> Checkpoint | None:
    path = Path(run_dir) / CHECKPOINT_FILE
    if not path.exists():
        return None
    d = json.loads(path.read_text(encoding="utf-8"))
    kin = {int(i): Kin(tuple(k["pos"]), tuple(k["vel"]), k["yaw"]) for i, k in d["kin"].items()}
    return Checkpoint(d["next_tick"], kin, d["arrived"], d["lost"], d["collisions"],
                      tuple(tuple(c) for c in d.get("nbr_cells", ())), d.get("flight_state"))
