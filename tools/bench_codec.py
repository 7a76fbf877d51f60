"""The codec's cost per message: encode, and decode with every check, in microseconds.

`python -m tools.bench_codec` times `swarm.core.codec` on the messages an agent takes in every
tick (the tick with its directory of n = 10, the world's state of its UAV, its 128 x 128 camera
frame, a neighbour state: an agent at n = 10 hears about 8 of those a tick) and the command it
sends back. `--against FILE` loads another codec module from FILE (`git show
REV:swarm/core/codec.py > FILE` gives the codec of any commit) beside this one, and runs the two
interleaved, A (FILE) then B (this tree), `--rounds` times: on a shared machine only the ratios
of a pair mean anything. Each figure is the CPU time of this thread (time.thread_time) over a
batch of about `--batch-ms`, per message; it prints the median of the rounds for each codec, the
B / A ratio of each round, and their median.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from swarm.core import codec
from swarm.core.messages import Camera, Command, Header, NeighbourState, Tick, UavState

NBR_PER_TICK = 8  # neighbour states an agent hears a tick at n = 10 (docs/scale.md: fan-in)


def messages() -> dict[str, object]:
    """One message of each kind an agent handles every tick, of a realistic size and content."""
    rng = np.random.default_rng(1)
    hdr = Header("bench-run", "world", 123457, 4321, 432.1)
    depth = rng.integers(0, 30000, (128, 128), dtype=np.uint16)
    seg = rng.integers(0, 12, (128, 128), dtype=np.uint16)
    return {
        "Tick": Tick(hdr, 0.1, tuple(range(10)), tuple((i, 3 + i % 4, -2 + i % 3) for i in range(10))),
        "UavState": UavState(hdr, 3, (12.3456789, -4.56789012, 3.0), (1.23456, -0.345678, 0.0), 0.123456,
                             (-2.0, 1.5), (45.0, 1.5), "flying", tilt_rad=0.0456, wind_world=(0.31, -0.12),
                             vel_ref_xy=(1.25, -0.3)),
        "Camera": Camera(hdr, 3, (12.3456789, -4.56789012, 3.0), 0.123456, 110.85, 110.85, 63.5, 63.5,
                         0.1, 30.0, depth, seg),
        "NeighbourState": NeighbourState(Header("bench-run", "uav-7", 4322, 4321, 432.1), 7,
                                         (14.1234567, -3.9876543, 3.0), (1.1234, -0.2345, 0.0)),
        "Command": Command(Header("bench-run", "uav-3", 4322, 4321, 432.1), 3, (1.2345678, -0.3456789),
                           0.456, 0, (4, -1), 1, 3),
    }


def per_message_us(fn: Callable[[], object], batch_ms: float) -> float:
    """CPU time of one call of `fn` [us]: the mean over a batch of about `batch_ms`."""
    n = 1
    while True:
        t0 = time.thread_time()
        for _ in range(n):
            fn()
        dt = time.thread_time() - t0
        if dt * 1e3 >= batch_ms:
            return dt / n * 1e6
        n *= 2 if dt * 1e3 < batch_ms / 4 else 1 + int(batch_ms / max(dt * 1e3, 1e-3))


def measure(mod: ModuleType, msgs: dict[str, object], batch_ms: float) -> dict[str, float]:
    """{"<Kind> encode" / "<Kind> decode": us per message} of codec module `mod`, and the decode
    cost of one tick's intake ("tick intake decode": tick, state, frame, NBR_PER_TICK neighbours)."""
    out = {}
    for kind, msg in msgs.items():
        data, cls = codec.encode(msg), type(msg)
        out[f"{kind} encode"] = per_message_us(lambda m=msg: mod.encode(m), batch_ms)
        out[f"{kind} decode"] = per_message_us(lambda d=data, c=cls: mod.decode(d, c), batch_ms)
    out["tick intake decode"] = (out["Tick decode"] + out["UavState decode"] + out["Camera decode"]
                                 + NBR_PER_TICK * out["NeighbourState decode"])
    return out


def load_codec(path: Path) -> ModuleType:
    """The codec module in file `path`, imported under a name of its own beside swarm.core.codec
    (it uses this tree's messages and DecodeError)."""
    spec = importlib.util.spec_from_file_location("bench_codec_against", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def check_same_wire(a: ModuleType, msgs: dict[str, object]) -> None:
    """Both codecs write the same bytes for every message and read each other's."""
    for kind, msg in msgs.items():
        if a.encode(msg) != codec.encode(msg):
            raise SystemExit(f"the two codecs write different bytes for {kind}")
        for dec in (a.decode, codec.decode):
            dec(codec.encode(msg), type(msg))


def run(against: Path | None, rounds: int, batch_ms: float, json_path: Path | None) -> dict:
    msgs = messages()
    sizes = {kind: len(codec.encode(m)) for kind, m in msgs.items()}
    print(f"message sizes [bytes]: {sizes}; load average {os.getloadavg()[0]:.2f} at the start")
    a = None if against is None else load_codec(against)
    if a is not None:
        check_same_wire(a, msgs)
    rows: dict[str, list[dict[str, float]]] = {"A": [], "B": []}
    for r in range(rounds):
        if a is not None:
            rows["A"].append(measure(a, msgs, batch_ms))
        rows["B"].append(measure(codec, msgs, batch_ms))
        print(f"round {r + 1}/{rounds} done, load average {os.getloadavg()[0]:.2f}")
    figures = {}
    print(f"\n{'us per message (CPU)':<24}" + ("  A median  B median  B/A per round  B/A median" if a else "  median"))
    for name in rows["B"][0]:
        b = [row[name] for row in rows["B"]]
        fig = {"B_median_us": float(np.median(b)), "B_us": b}
        line = f"{name:<24}"
        if a is not None:
            av = [row[name] for row in rows["A"]]
            ratios = [y / x for x, y in zip(av, b)]
            fig.update(A_median_us=float(np.median(av)), A_us=av, ratios=ratios, ratio_median=float(np.median(ratios)))
            line += (f"  {fig['A_median_us']:8.2f}  {fig['B_median_us']:8.2f}  "
                     f"{' '.join(f'{x:.2f}' for x in ratios)}  {fig['ratio_median']:.2f}")
        else:
            line += f"  {fig['B_median_us']:8.2f}"
        figures[name] = fig
        print(line)
    print(f"load average {os.getloadavg()[0]:.2f} at the end")
    out = {"sizes_bytes": sizes, "rounds": rounds, "against": str(against) if against else None,
           "figures": figures, "loadavg_end": os.getloadavg()}
    if json_path is not None:
        json_path.write_text(json.dumps(out, indent=1))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--against", type=Path, help="another codec module's file, measured as A")
    ap.add_argument("--rounds", type=int, default=7, help="rounds (interleaved A, B with --against)")
    ap.add_argument("--batch-ms", type=float, default=50.0, help="CPU time per figure [ms]")
    ap.add_argument("--json", type=Path, help="also write the figures as JSON to this file")
    a = ap.parse_args()
    if a.rounds < 1 or a.batch_ms <= 0:
        ap.error("--rounds must be at least 1 and --batch-ms positive")
    run(a.against, a.rounds, a.batch_ms, a.json)


if __name__ == "__main__":
    main()
