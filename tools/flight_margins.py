"""The safety filter's flight margins for a vehicle and noise under each wind (docs/safety.md).

    python -m tools.flight_margins [--vehicle x500] [--noise on]
"""

from __future__ import annotations

import argparse

from swarm.core.config import planner_params
from swarm.core.flight import apply, flight

ALTITUDE_M = 3.0  # the built-in scenarios fly at 3 m (the Dryden model clamps below 10 ft = 3.05 m)


def rows(vehicle: str, noise: str, winds: tuple[str, ...] = ("calm", "light", "moderate")) -> list[dict]:
    base = planner_params("cbf")
    out = []
    for wind in winds:
        pp = apply(flight("quadrotor", vehicle, wind, noise), base, ALTITUDE_M)
        obs = pp.r_uav_m + pp.cbf_margin_obs_m + pp.margin_track_m + pp.margin_est_obs_m
        pair = (2 * pp.r_uav_m + pp.cbf_margin_uav_m + pp.a_max_mps2 * pp.dt_s ** 2
                + 2 * pp.margin_track_m + pp.margin_est_pair_m)
        out.append({"wind": wind, "margin_track_m": pp.margin_track_m, "margin_est_obs_m": pp.margin_est_obs_m,
                    "margin_est_pair_m": pp.margin_est_pair_m, "obstacle_from_m": obs, "pair_from_m": pair})
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicle", default="x500")
    ap.add_argument("--noise", default="on")
    a = ap.parse_args()
    print("| wind | m_track | m_est,obs | m_est,pair | an obstacle's barrier starts at | a pair's at |")
    print("|---|---|---|---|---|---|")
    for r in rows(a.vehicle, a.noise):
        print(f"| {r['wind']} | {r['margin_track_m']:.3f} m | {r['margin_est_obs_m']:.3f} m | "
              f"{r['margin_est_pair_m']:.3f} m | {r['obstacle_from_m']:.3f} m | {r['pair_from_m']:.3f} m |")


if __name__ == "__main__":
    main()
