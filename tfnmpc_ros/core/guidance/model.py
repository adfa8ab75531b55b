"""The guidance's prediction model (guidance.model): what the OCP's own inputs are, and the net forces
they give.

Math names: x = [p_x, h, V_T, gamma] (point_mass.py); u = [u1, u2] the net forces along and normal to
the flight path (N): the input of eq (29), the command the guidance publishes; v the OCP's inputs
per stage, with box bounds v_lo <= v <= v_hi:

  point_mass   v = u. The paper's box of eq (26)-(27), or, with guidance.input_constraints = exact, no
               box and the thrust rows of exact_limits.py instead (they belong to the transcription).
  envelope     v = [T_R, T_F], plus dtheta (the pitch offset from the held attitude theta_hold) when
               guidance.pitch_band_rad > 0 or guidance.escape; the box is Table 1's thrust limits (exact
               by construction) and |dtheta| <= the widest band the guidance may fly (escape_pitch_rad
               with the escape, else pitch_band_rad; the OCP narrows it per solve: ocp.set_pitch_band).
               u = u(x, v) is eq (14)-(15) forward with D and L from
               the aero model at alpha = theta_hold + dtheta - gamma and the current V_T, the elevator
               trimmed for M_y = 0, and m g sin gamma, m g cos gamma kept (aero.net_forces).

In both the dynamics are eq (29) with u held over an interval, as the truth model's thrust allocation
holds the commanded u between guidance ticks. So the paper's point mass is the envelope model with
D, L frozen at D_bar, L_bar, alpha and gamma small and m g sin gamma dropped (eq 20-27): the envelope
model is the same integrator with the real force map in front of it.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ..params import AeroParams, GuidanceParams, VehicleParams
from ..vehicle.aero import attitude_hold_solution, calibrate, net_forces
from ..vehicle.point_mass import NU, input_bounds

V_FLOOR = 5.0  # m/s: the airspeed below which the aero map is held (EnvelopeInputs.forces)


class PointMassInputs:
    """v = u (the paper). `exact`: no box on u (the exact thrust rows bound it instead)."""

    kind = "point_mass"
    nu = NU
    pitch = False

    def __init__(self, vehicle: VehicleParams, exact: bool = False):
        lo, hi = input_bounds(vehicle)
        self.lo, self.hi = (np.full(NU, -np.inf), np.full(NU, np.inf)) if exact else (lo, hi)

    def forces(self, x, v):
        """u of inputs v at state x (CasADi: a 2-list)."""
        return [v[0], v[1]]

    def forces_along(self, X, V) -> np.ndarray:
        """(K, 2) u of the (K, nu) inputs V at the (K, 4) states X."""
        return np.asarray(V, dtype=float)[:, :NU].copy()

    def inputs_for(self, X, U) -> np.ndarray:
        """(K, nu) inputs that give the (K, 2) forces U at the states X (inside the box)."""
        return np.clip(np.asarray(U, dtype=float), self.lo, self.hi)


class EnvelopeInputs:
    """v = [T_R, T_F(, dtheta)] with the airframe's force map (module docstring)."""

    kind = "envelope"

    def __init__(self, vehicle: VehicleParams, guidance: GuidanceParams, aero: AeroParams | None = None,
                 pitch_offset_rad: float = 0.0):
        self.airframe = calibrate(vehicle, aero or AeroParams())
        self.theta_hold = self.airframe.theta_trim + float(pitch_offset_rad)
        self.band = float(guidance.escape_pitch_rad if guidance.escape else guidance.pitch_band_rad)
        # |alpha| <= alpha_max with a pitch band (with the attitude held alpha moves by -gamma only)
        self.alpha_max = float((aero or AeroParams()).stall_alpha_rad - guidance.stall_margin_rad)
        self.pitch = has_pitch_input(guidance)
        self.nu = NU + (1 if self.pitch else 0)
        lo = [vehicle.rear_thrust_min_n, vehicle.front_thrust_min_n] + ([-self.band] if self.pitch else [])
        hi = [vehicle.rear_thrust_max_n, vehicle.front_thrust_max_n] + ([self.band] if self.pitch else [])
        self.lo, self.hi = np.array(lo, dtype=float), np.array(hi, dtype=float)

    def alpha(self, x, v):
        """The angle of attack at state x with inputs v (the held attitude plus dtheta, minus gamma)."""
        return self._theta(v) - x[3]

    def _theta(self, v):
        return self.theta_hold + (v[2] if self.pitch else 0.0)

    def forces(self, x, v):
        # The aero map divides by the dynamic pressure (the elevator trim): an NLP iterate with V_T near
        # 0 (far outside the V_min slack's reach) must not give inf; no real state comes near V_FLOOR.
        V = ca.fmax(x[2], V_FLOOR) if isinstance(x[2], (ca.SX, ca.MX)) else np.maximum(x[2], V_FLOOR)
        u1, u2 = net_forces(self.airframe, V, x[3], v[0], v[1], self._theta(v))
        return [u1, u2]

    def forces_along(self, X, V) -> np.ndarray:
        X, V = np.asarray(X, dtype=float), np.asarray(V, dtype=float)
        return np.column_stack(self.forces(X.T, V.T))

    def inputs_for(self, X, U, dtheta=None) -> np.ndarray:
        """Thrusts (and dtheta, default 0) that give the forces U at the states X with the attitude held,
        clipped into the box (so the closest the airframe comes to U)."""
        X, U = np.asarray(X, dtype=float), np.asarray(U, dtype=float)
        d = np.zeros(len(X)) if dtheta is None else np.asarray(dtheta, dtype=float)
        T_R, T_F, _ = attitude_hold_solution(self.airframe, X[:, 2], X[:, 3], U[:, 0], U[:, 1],
                                             self.theta_hold + d)
        cols = [T_R, T_F] + ([d] if self.pitch else [])
        return np.clip(np.column_stack(cols), self.lo, self.hi)


def has_pitch_input(guidance: GuidanceParams) -> bool:
    """Whether the OCP of `guidance` has the pitch offset dtheta among its inputs (module docstring)."""
    return guidance.model == "envelope" and (guidance.pitch_band_rad > 0 or guidance.escape)


def prediction_inputs(vehicle: VehicleParams, guidance: GuidanceParams, aero: AeroParams | None = None,
                      pitch_offset_rad: float = 0.0):
    """The OCP inputs of guidance.model (module docstring)."""
    if guidance.model == "envelope":
        return EnvelopeInputs(vehicle, guidance, aero, pitch_offset_rad)
    return PointMassInputs(vehicle, exact=guidance.input_constraints == "exact")
