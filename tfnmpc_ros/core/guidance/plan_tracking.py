"""Flying the path plan with feedback, and which of two open-loop fallbacks is safer.

Math names as in fallback.py: x = [p_x, h, V_T, gamma], u = [u1, u2] (N), m mass; the plan's state
x_P(p), forces u_P(p) and pitch offset dtheta_P(p) at downrange p (plan.PlanProfile.at).

Plan tracking (`track_command`): the plan's forces at the vehicle's downrange with a feedback on the
plan's state there, the same loops as the safe command (fallback.py):
  gamma_c = gamma_P + clip((h_P - h) / (V_T tau_h), -gamma_max, gamma_max)
  u1 = u1_P + m (V_P - V_T) / tau_V
  u2 = u2_P + m V_T (gamma_c - gamma) / tau_gamma
and the plan's pitch offset dtheta_P. The plan is a function of downrange, so a vehicle early, late,
high or low is led back onto it.

Which is safer (`floor_margin`): each candidate is flown ahead with the prediction model (eq 29; RK4
steps of dt, each command made exact for the OCP's input set) for the look-ahead, and the smallest
margin of its predicted trajectory above the floor function (terrain floor + h_min) is compared.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..params import VehicleParams
from ..vehicle.point_mass import f_d


@dataclass(frozen=True)
class TrackingSettings:
    tau_h_s: float = 5.0             # altitude error to path-angle command
    gamma_max_rad: float = 0.1       # largest path-angle correction
    tau_V_s: float = 2.0             # speed hold
    tau_gamma_s: float = 1.0         # path-angle hold


def track_command(x, plan, vehicle: VehicleParams, settings: TrackingSettings = TrackingSettings()):
    """(u, dtheta): the plan's forces and pitch offset at x's downrange with feedback (module docstring)."""
    p_x, h, V_T, gamma = (float(v) for v in np.asarray(x, dtype=float).reshape(-1))
    x_P, u_P, dtheta = plan.at(p_x)
    V = max(V_T, 1.0)
    m, s = vehicle.mass_kg, settings
    gamma_c = x_P[3] + float(np.clip((x_P[1] - h) / (V * s.tau_h_s), -s.gamma_max_rad, s.gamma_max_rad))
    u = np.array([u_P[0] + m * (x_P[2] - V_T) / s.tau_V_s, u_P[1] + m * V * (gamma_c - gamma) / s.tau_gamma_s])
    return u, dtheta


def floor_margin(x, command: Callable[[float, np.ndarray], np.ndarray], floor_fn, vehicle: VehicleParams,
                 dt: float, horizon_s: float) -> float:
    """The smallest h - floor_fn(p_x) along the prediction from x flying command(t, x) for horizon_s."""
    x = np.asarray(x, dtype=float).reshape(-1).copy()
    worst = math.inf
    for k in range(max(int(round(horizon_s / dt)), 1)):
        x = np.asarray(f_d(x, np.asarray(command(k * dt, x), dtype=float), vehicle, dt), dtype=float).reshape(-1)
        if not np.all(np.isfinite(x)):
            return -math.inf
        worst = min(worst, float(x[1] - float(np.asarray(floor_fn(np.array([x[0]]))).reshape(-1)[0])))
    return worst


