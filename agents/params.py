"""Every planner and perception parameter in one frozen object, with units.

Paper, Table 1: r, d, phi_tol, alpha, beta, k_att, k_rep, d_pre, gamma, delta, dis_threshold.
The rest are added by ALGORITHM.md (not in the paper) and documented in docs/algorithm.md.
"""

from __future__ import annotations

from dataclasses import dataclass

from swarm.errors import ConfigError


@dataclass(frozen=True)
class PlannerParams:
    # --- Table 1 of the paper ---
    r_comm_m: float = 6.0  # r: communication radius [m]
    d_m: float = 4.0  # d: ideal inter-UAV spacing [m]
    phi_tol_m: float = 0.7  # the paper's phi in eq 3: formation tolerance [m]
    alpha: float = 0.1  # eq 5 attraction gain between UAVs
    beta: float = 10.0  # eq 5 repulsion gain between UAVs
    k_att: float = 1.0  # target attraction gain
    k_rep: float = 500.0  # obstacle repulsion gain
    d_pre_m: float = 6.0  # obstacle "in view" range for risk and sub-goals [m]
    gamma: float = 1.2  # eq 16 exponent
    delta: float = 16.0  # eq 15 sub-goal attraction scale [m]
    dis_threshold_m: float = 6.0  # perception keeps obstacles nearer than this [m]
    # --- added by ALGORITHM.md ---
    d_o_m: float = 6.0  # repulsion radius [m]
    r_uav_m: float = 0.3  # UAV body radius [m]
    m_safe_m: float = 1.5  # safety margin: d_safe = R_obs + r_uav + m_safe [m]
    r_on: float = 0.0  # sub-goal trigger: risk must exceed this
    eps_goal_m: float = 0.5  # arrival radius [m]
    eps_aux_m: float = 0.5  # sub-goal reached radius [m]
    v_max_mps: float = 2.0  # speed limit [m/s]
    dt_s: float = 0.1  # control period [s]
    k_nn: int = 3  # nearest neighbours kept
    e_cap: float = 50.0  # exponent cap in eq 15 (float overflow guard)
    tau_s: float = 1.0  # final-approach time constant: v_lim = min(v_max, |t - p| / tau) [s]

    def __post_init__(self) -> None:
        for name in ("r_comm_m", "d_m", "d_o_m", "r_uav_m", "v_max_mps", "dt_s", "tau_s", "k_nn"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"planner parameter {name}={getattr(self, name)!r} must be > 0")
