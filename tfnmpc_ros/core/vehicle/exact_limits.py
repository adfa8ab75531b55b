"""Exact input constraints of the guidance (guidance.input_constraints = "exact").

The paper bounds the pseudo-controls by a box (eq 20-27), which assumes alpha, gamma small and
D = D_bar, L = L_bar. With the attitude held at theta_hold the rotors must instead deliver the
thrusts that eq (14)-(15) need at the predicted state:

  T_min <= T(x_k, u_k) <= T_max,   T = [T_R, T_F] = aero.exact_thrusts(af, x_k, u_k, theta_hold)

with alpha = theta_hold - gamma_k, D and L from the aero model at V_T,k (elevator trimmed for
M_y = 0), and the m g sin gamma, m g cos gamma terms kept. These are four inequalities per stage of
the transcription (transcription.Transcription); for a fixed state the set of admissible u is a rectangle
rotated by alpha, never empty, so hard thrust constraints keep the NLP feasible (the V_min and floor
constraints stay soft).

Math names as in aero.py: x = [p_x, h, V_T, gamma], u = [u1, u2], T = [T_R, T_F], af the calibrated
airframe, alpha, D, L, delta_e, m g. T_lo, T_hi the Table 1 thrust limits.
"""

from __future__ import annotations

import numpy as np

from ..params import AeroParams, GuidanceParams, VehicleParams
from .aero import Airframe, calibrate, exact_thrusts, net_forces


class ExactThrustLimits:
    """The thrust map and limits the "exact" guidance constrains (module docstring)."""

    def __init__(self, vehicle: VehicleParams, aero: AeroParams | None = None, pitch_offset_rad: float = 0.0):
        self.airframe: Airframe = calibrate(vehicle, aero or AeroParams())
        self.theta_hold = self.airframe.theta_trim + float(pitch_offset_rad)
        self.T_lo = np.array([vehicle.rear_thrust_min_n, vehicle.front_thrust_min_n])
        self.T_hi = np.array([vehicle.rear_thrust_max_n, vehicle.front_thrust_max_n])

    def thrusts(self, x, u, dtheta=0.0):
        """[T_R, T_F] for u at state x with the pitch `dtheta` off the held attitude (scalar, or (K,)
        with (K, 4), (K, 2) arrays -> (K, 2)); numpy or CasADi (2-list)."""
        theta = self.theta_hold + dtheta
        if isinstance(x, np.ndarray) and x.ndim == 2:
            x, u = np.asarray(x, float), np.asarray(u, float)
            T = exact_thrusts(self.airframe, x.T, u.T, theta)
            return np.column_stack(T)
        return exact_thrusts(self.airframe, x, u, theta)

    def pseudo_controls(self, x, T, dtheta: float = 0.0) -> np.ndarray:
        """u = [u1, u2] that thrusts T give at state x with the attitude held at theta_hold + dtheta
        (inverse of `thrusts`)."""
        return np.array(net_forces(self.airframe, float(x[2]), float(x[3]), float(T[0]), float(T[1]),
                                   self.theta_hold + dtheta))

    def project(self, x, u, dtheta: float = 0.0) -> np.ndarray:
        """u moved so that T(x, u) lies within [T_lo, T_hi] (clipping T); unchanged if it does."""
        u = np.asarray(u, dtype=float)
        T = np.array(self.thrusts(np.asarray(x, float), u, dtheta), dtype=float)
        T_c = np.clip(T, self.T_lo, self.T_hi)
        if np.array_equal(T_c, T):
            return u
        return self.pseudo_controls(x, T_c, dtheta)

    def excess(self, x, u, dtheta=0.0) -> np.ndarray:
        """Amount (N, >= 0) by which T(x, u) lies outside the limits; (K,) for (K, 4), (K, 2) arrays."""
        T = np.atleast_2d(np.asarray(self.thrusts(np.asarray(x, float), np.asarray(u, float), dtheta),
                                     dtype=float))
        out = np.maximum(np.max(self.T_lo - T, axis=-1), np.max(T - self.T_hi, axis=-1))
        return np.maximum(out, 0.0)


def limits_for(vehicle: VehicleParams, guidance: GuidanceParams, aero: AeroParams | None = None,
               pitch_offset_rad: float = 0.0) -> ExactThrustLimits | None:
    """The exact limits if guidance.input_constraints asks for them, else None (the paper's box)."""
    if guidance.input_constraints == "exact":
        return ExactThrustLimits(vehicle, aero, pitch_offset_rad)
    return None


def command_limits(vehicle: VehicleParams, guidance: GuidanceParams, aero: AeroParams | None = None,
                   pitch_offset_rad: float = 0.0) -> ExactThrustLimits | None:
    """The thrust map a command of `guidance` is judged and published through: the exact limits with
    guidance.input_constraints = exact and with the envelope model (whose inputs are the thrusts), else
    None (the paper's box on u, eq 26-27)."""
    if guidance.model == "envelope":
        return ExactThrustLimits(vehicle, aero, pitch_offset_rad)
    return limits_for(vehicle, guidance, aero, pitch_offset_rad)


def commanded_thrusts(vehicle: VehicleParams, limits: ExactThrustLimits | None, x, u, dtheta=0.0) -> np.ndarray:
    """[T_R, T_F] a command asks of the rotors, as the guidance publishes them on /tfnmpc/thrust: with
    exact `limits` T(x, u, dtheta) at the state x the command was made exact at (the state the guidance
    flew it from, not the vehicle's later or true one), else eq (24)-(25) of the paper's point mass.
    (2,) for one command, (K, 2) for (K, 4) states and (K, 2) commands."""
    from .point_mass import thrusts

    if limits is None or x is None:
        return np.asarray(thrusts(u, vehicle), dtype=float)
    u = np.asarray(u, dtype=float)
    if u.ndim == 2:
        return np.asarray(limits.thrusts(np.asarray(x, float), u, np.asarray(dtheta, float) + np.zeros(len(u))),
                          dtype=float).reshape(-1, 2)
    return np.asarray(limits.thrusts(np.asarray(x, float), u, float(dtheta)), dtype=float).reshape(-1)
