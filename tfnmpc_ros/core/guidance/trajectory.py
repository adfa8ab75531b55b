"""The closed-loop trajectory record shared by the whole-path optimum and the closed loop, and the
paper's initial state.

Math names: x = [p_x, h, V_T, gamma] (guidance state), u = [u1, u2] (N), K ticks.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..params import Config


@dataclass
class RunLog:
    """Closed-loop trajectory sampled at the guidance interval."""

    t: np.ndarray                 # (K+1,) s
    x: np.ndarray                 # (K+1, 4) guidance state [p_x, h, V_T, gamma]
    u: np.ndarray                 # (K, 2) applied commands, N
    solve_time_s: np.ndarray      # (K,)
    iterations: np.ndarray        # (K,)
    success: np.ndarray           # (K,) bool
    floor_slack_m: np.ndarray = None  # (K,) largest floor slack of each solve (0 without a floor)
    status: list = field(default_factory=list)
    reached_end: bool = False
    extra: np.ndarray | None = None   # (K+1, n) model.extra_state per tick, if the model has one
    modes: list = field(default_factory=list)  # (K,) fallback mode flown (nmpc/plan/shifted/safe; "" unknown)
    adjusted: np.ndarray | None = None  # (K,) bool: a good solve flown with another u0 (fallback.ADJUST_TOL_N)
    pitch_offset_rad: np.ndarray | None = None  # (K,) dtheta flown with u (the attitude reference - theta_hold)
    work_s: np.ndarray | None = None  # (K,) emulated work time of each solve under an emulated tick budget (s)
    thrust_n: np.ndarray | None = None  # (K, 2) [T_R, T_F] the guidance commanded (exact_limits.commanded_thrusts)



def initial_guidance_state(config: Config, terrain) -> np.ndarray:
    """Paper section 4: x_0 = [0, h_0, V_bar, 0] with h_0 = h_t(0) + h_c."""
    h0 = float(terrain.h_t(0.0)) + config.guidance.clearance_m + config.sim.initial_altitude_offset_m
    return np.array([0.0, h0, config.sim.initial_speed_mps, config.sim.initial_flight_path_rad])
