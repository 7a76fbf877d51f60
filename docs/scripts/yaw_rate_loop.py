"""The heading's rate loop and braking in the Blocks crossing (docs/dynamics.md, "The flight controller").

Flies crossing-4 at n = 5, seed 4, x500 quadrotors in moderate wind with noise, O-APF with the
filter, through the in-process evaluator, twice: with the x500 as shipped and with its heading
rate gain set to the roll and pitch one (40). Prints, for each, the collisions, the least
clearance (UAV centre to obstacle surface), the largest altitude error, and the share of UAV
control periods that ended with some rotor pinned near zero or at full speed. First it prints
the largest yaw and roll torques the x500's rotors can give, and for each controller the
overshoot and the trail behind the kinematic model of a 0 -> v_max step sideways to the heading
(`tools.bench_step.step_response`).

    python docs/scripts/yaw_rate_loop.py
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import world.quadrotor as wq  # noqa: E402
from swarm.core import scenario as scenarios  # noqa: E402
from swarm.core.airframe import load_vehicle  # noqa: E402
from swarm.core.run_config import flight  # noqa: E402
from swarm.runtime.evaluator import evaluate, options  # noqa: E402
from tools.bench_step import step_response  # noqa: E402

SEED = 4


def fly(vehicle_ref: str) -> dict:
    dz, pinned, periods = [0.0], [0], [0]
    step = wq.Quadrotors.step

    def watched(self, cmd_xy, held, wind_start, wind_end):
        step(self, cmd_xy, held, wind_start, wind_end)
        dz[0] = max(dz[0], float(np.abs(self.pos[:, 2] - self.z_ref).max()))
        w_max = self.af.max_speed_radps
        pinned[0] += int(((self.rotor < 0.05 * w_max) | (self.rotor > 0.99 * w_max)).any(axis=1).sum())
        periods[0] += self.n

    wq.Quadrotors.step = watched
    try:
        sc = scenarios.load("crossing-4", 5, SEED)
        fl = flight("quadrotor", vehicle_ref, "moderate", "on", SEED, sc.altitude_m)
        s = evaluate(sc, options(sc, planner="oapf", safety="cbf", fl=fl)).summary
    finally:
        wq.Quadrotors.step = step
    return {"collisions": s["collisions"], "min_clearance_m": s["min_clearance_m"],
            "altitude_error_max_m": dz[0], "pinned_share": pinned[0] / periods[0]}


def main() -> None:
    shipped = load_vehicle("x500")
    f_max = shipped.thrust_coeff_n_per_radps2 * shipped.max_speed_radps ** 2  # one rotor's [N]
    print(f"largest torque: yaw {2 * f_max * shipped.torque_per_thrust_m:.2f} N m (rotor drag), "
          f"roll {2 * f_max * shipped.arm_m / 2 ** 0.5:.2f} N m")
    text = (Path(wq.__file__).resolve().parents[1] / "swarm/core/vehicles/x500.toml").read_text()
    fast = text.replace(f"yaw_rate_gain_per_s = {shipped.yaw_rate_gain_per_s}",
                        f"yaw_rate_gain_per_s = {shipped.rate_gain_per_s}")
    assert fast != text
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "x500-fast-yaw.toml"
        path.write_text(fast)
        for label, ref in ((f"yaw_rate_gain_per_s {shipped.rate_gain_per_s:g}", str(path)),
                           (f"yaw_rate_gain_per_s {shipped.yaw_rate_gain_per_s:g} (shipped)", "x500")):
            side = step_response(load_vehicle(ref), 90.0)
            print(f"{label:36s} sideways step: overshoot {100 * side['overshoot']:.1f} %, "
                  f"trail {side['track_err_max_m']:.3f} m")
            r = fly(ref)
            print(f"{'':36s} collisions {r['collisions']}, least clearance {r['min_clearance_m']:.3f} m, "
                  f"largest altitude error {r['altitude_error_max_m']:.2f} m, "
                  f"UAV-periods with a rotor pinned at 0 or full speed {100 * r['pinned_share']:.1f} %")


if __name__ == "__main__":
    main()
