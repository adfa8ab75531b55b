"""Aerodynamic model, trim and exact thrust mapping of the longitudinal truth model.

Math names (paper section 2.1 and 3.1):
  V_T, gamma, q, theta   true airspeed (m/s), air-relative flight-path angle (rad), pitch rate
                         (rad/s), pitch angle (rad)
  alpha = theta - gamma  angle of attack (rad);  delta_e  elevator deflection (rad, + = trailing edge
                         down = nose down; on the aft tail it adds lift: C_Lde > 0, C_mde < 0)
  T_R, T_F               rear (horizontal, along the body x axis) and front (vertical, along the body
                         -z axis) rotor thrusts (N)
  D, L, M_y              drag, lift (N) and pitching moment (N m)
  rho, S, c, J_y         air density, wing area, mean chord, pitch inertia
  qbar = rho V_T^2 / 2   dynamic pressure (Pa);  qhat = q c / (2 V_T)  non-dimensional pitch rate
  C_L, C_D, C_m          lift, drag and moment coefficients (AeroParams docstring):
                         C_L = C_L0 + C_La alpha + C_Lq qhat + C_Lde delta_e,  C_D = C_D0 + K C_L^2,
                         C_m = C_m0 + C_ma alpha + C_mq qhat + C_mde delta_e
  l_F                    arm of the front rotor thrust ahead of the CG (m, aero.front_rotor_arm_m):
                         M_y = qbar S c C_m + l_F T_F
  u1, u2                 the guidance's pseudo-controls (N), eq (14)-(15)
  m, g                   mass (kg), gravity (m/s^2)
  qS, qSc                qbar S (N) and qbar S c (N m)
  A, B                   C_L = A + B delta_e at q = 0 (attitude-hold solution)
  c0, c1, c2, r          moment balance c2 delta_e^2 + c1 delta_e + c0 = 0, r = l_F / (qbar S c)
  a, b                   right-hand sides u1 + D + m g sin gamma and u2 - L + m g cos gamma of eq (14)-(15)

Calibration (`calibrate`): in level trim at V_bar (gamma = 0, q = 0) the Table 1 values D_bar and
L_bar must come out exactly. With D and L given, eq (1)-(2) fix T_R and T_F for any alpha; the moment
balance and C_L(alpha, 0, delta_e) = L_bar / (qbar S) then fix alpha_bar and delta_e_bar (a scalar
root in alpha), and C_D0 = D_bar / (qbar S) - K C_L_bar^2 is the one calibrated constant.

`exact_thrusts` works on numpy values and on CasADi symbols alike (the OCP building block).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import AeroParams, ConfigError, VehicleParams
from .point_mass import _ops


@dataclass(frozen=True)
class Airframe:
    """The calibrated aerodynamic model: parameters plus the quantities Table 1 fixes."""

    vehicle: VehicleParams
    aero: AeroParams
    drag_zero: float          # C_D0
    alpha_trim: float         # alpha_bar = theta_bar at level trim (rad)
    elevator_trim: float      # delta_e_bar (rad)
    rear_thrust_trim: float   # T_R at level trim (N)
    front_thrust_trim: float  # T_F at level trim (N)

    @property
    def theta_trim(self) -> float:
        return self.alpha_trim  # gamma = 0

    @property
    def mg(self) -> float:
        return self.vehicle.mass_kg * self.vehicle.gravity_mps2

    def qbar(self, V_T):
        return 0.5 * self.aero.air_density_kgpm3 * V_T * V_T

    def coefficients(self, V_T, alpha, q, delta_e):
        """(C_L, C_D, C_m) of the documented coefficient model."""
        a = self.aero
        qhat = q * a.mean_chord_m / (2.0 * V_T)
        C_L = a.lift_zero + a.lift_slope_per_rad * alpha + a.lift_pitch_rate * qhat \
            + a.lift_elevator_per_rad * delta_e
        C_D = self.drag_zero + a.induced_drag_factor * C_L * C_L
        C_m = a.moment_zero + a.moment_slope_per_rad * alpha + a.moment_pitch_rate * qhat \
            + a.moment_elevator_per_rad * delta_e
        return C_L, C_D, C_m

    def forces(self, V_T, alpha, q, delta_e):
        """(D, L, M_aero) in N, N, N m; M_aero excludes the rotor moment l_F T_F."""
        C_L, C_D, C_m = self.coefficients(V_T, alpha, q, delta_e)
        qS = self.qbar(V_T) * self.aero.wing_area_m2
        # eq (7)-(8)
        D = qS * C_D
        L = qS * C_L
        return D, L, qS * self.aero.mean_chord_m * C_m


def thrusts_from_pseudo_controls(u1, u2, alpha, gamma, D, L, mg):
    """[T_R, T_F] that produce (u1, u2) through eq (14)-(15) exactly (no saturation).

    Eq (14)-(15) are a rotation by alpha of (T_R, T_F): with a = u1 + D + m g sin gamma and
    b = u2 - L + m g cos gamma, T_R = a cos alpha + b sin alpha and T_F = -a sin alpha + b cos alpha.
    """
    ops = _ops(alpha)
    a = u1 + D + mg * ops.sin(gamma)
    b = u2 - L + mg * ops.cos(gamma)
    ca, sa = ops.cos(alpha), ops.sin(alpha)
    return a * ca + b * sa, -a * sa + b * ca


def calibrate(vehicle: VehicleParams, aero: AeroParams) -> Airframe:
    """Level trim at V_bar reproducing D_bar and L_bar exactly (module docstring)."""
    from scipy.optimize import brentq

    V, mg = vehicle.nominal_speed_mps, vehicle.mass_kg * vehicle.gravity_mps2
    D_bar, L_bar = vehicle.nominal_drag_n, vehicle.nominal_lift_n
    qS = 0.5 * aero.air_density_kgpm3 * V * V * aero.wing_area_m2
    qSc = qS * aero.mean_chord_m
    C_L_bar = L_bar / qS

    def elevator(alpha):
        _, T_F = thrusts_from_pseudo_controls(0.0, 0.0, alpha, 0.0, D_bar, L_bar, mg)
        # M_y = 0: C_m0 + C_ma alpha + C_mde delta_e + l_F T_F / (qbar S c) = 0
        return -(aero.moment_zero + aero.moment_slope_per_rad * alpha
                 + aero.front_rotor_arm_m * T_F / qSc) / aero.moment_elevator_per_rad

    def lift_error(alpha):
        return aero.lift_zero + aero.lift_slope_per_rad * alpha \
            + aero.lift_elevator_per_rad * elevator(alpha) - C_L_bar

    lim = 0.5
    if lift_error(-lim) * lift_error(lim) > 0:
        raise ConfigError(
            f"aero: no level trim with |alpha| < {lim} rad reproduces vehicle.nominal_lift_n = {L_bar} N "
            f"at vehicle.nominal_speed_mps = {V} (check aero.lift_zero, aero.lift_slope_per_rad, "
            "aero.wing_area_m2)")
    alpha = brentq(lift_error, -lim, lim, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)
    delta_e = elevator(alpha)
    C_D0 = D_bar / qS - aero.induced_drag_factor * C_L_bar ** 2
    if C_D0 < 0:
        raise ConfigError(
            f"aero.induced_drag_factor = {aero.induced_drag_factor} leaves a negative C_D0 ({C_D0:.4f}) "
            f"for vehicle.nominal_drag_n = {D_bar} N")
    T_R, T_F = thrusts_from_pseudo_controls(0.0, 0.0, alpha, 0.0, D_bar, L_bar, mg)
    for name, T, lo, hi in (("rear", T_R, vehicle.rear_thrust_min_n, vehicle.rear_thrust_max_n),
                            ("front", T_F, vehicle.front_thrust_min_n, vehicle.front_thrust_max_n)):
        if not lo <= T <= hi:
            raise ConfigError(f"aero: level trim needs {name} thrust {T:.2f} N outside "
                              f"vehicle.{name}_thrust_min_n/max_n [{lo}, {hi}]")
    return Airframe(vehicle=vehicle, aero=aero, drag_zero=float(C_D0), alpha_trim=float(alpha),
                    elevator_trim=float(delta_e), rear_thrust_trim=float(T_R), front_thrust_trim=float(T_F))


def hold_elevator(af: Airframe, V_T, alpha, T_F):
    """delta_e with M_y = 0 at q = 0 for a given front thrust (numpy or CasADi)."""
    a = af.aero
    qSc = af.qbar(V_T) * a.wing_area_m2 * a.mean_chord_m
    return -(a.moment_zero + a.moment_slope_per_rad * alpha + a.front_rotor_arm_m * T_F / qSc) \
        / a.moment_elevator_per_rad


def forces_at_hold(af: Airframe, V_T, alpha, T_F):
    """(D, L) with the attitude held (q = 0) and the elevator balancing the moment for front thrust T_F."""
    D, L, _ = af.forces(V_T, alpha, 0.0, hold_elevator(af, V_T, alpha, T_F))
    return D, L


def attitude_hold_solution(af: Airframe, V_T, gamma, u1, u2, theta_hold):
    """(T_R, T_F, delta_e) that give pseudo-controls (u1, u2) at airspeed V_T and flight-path angle
    gamma with the attitude held: theta = theta_hold, q = 0, M_y = 0 (numpy or CasADi).

    alpha = theta_hold - gamma; delta_e balances the moment, which itself depends on T_F. D and L come
    from the aero model at V_T, and the m g sin gamma and m g cos gamma terms of eq (14)-(15) are kept.
    The coupled equations (moment balance, eq 14-15 with eq 7-8) are linear in T_R and T_F and
    quadratic in delta_e (through C_D = C_D0 + K C_L^2); the quadratic is solved in closed form with
    the root that stays continuous as K -> 0 or l_F -> 0.
    """
    a, mg = af.aero, af.mg
    ops = _ops(V_T)
    alpha = theta_hold - gamma
    qS = af.qbar(V_T) * a.wing_area_m2
    qSc = qS * a.mean_chord_m
    sa, ca = ops.sin(alpha), ops.cos(alpha)
    # C_L = A + B delta_e at q = 0
    A = a.lift_zero + a.lift_slope_per_rad * alpha
    B = a.lift_elevator_per_rad
    K = a.induced_drag_factor
    # T_F = -sa (u1 + D + mg sin g) + ca (u2 - L + mg cos g), D = qS (C_D0 + K C_L^2), L = qS C_L;
    # moment: C_m0 + C_ma alpha + C_mde delta_e + l_F T_F / qSc = 0  ->  c2 d^2 + c1 d + c0 = 0
    r = a.front_rotor_arm_m / qSc
    base_TF = -sa * (u1 + qS * (af.drag_zero + K * A * A) + mg * ops.sin(gamma)) \
        + ca * (u2 - qS * A + mg * ops.cos(gamma))
    c0 = a.moment_zero + a.moment_slope_per_rad * alpha + r * base_TF
    c1 = a.moment_elevator_per_rad + r * (-sa * qS * 2.0 * K * A * B - ca * qS * B)
    c2 = r * (-sa * qS * K * B * B)
    disc = c1 * c1 - 4.0 * c2 * c0
    disc = np.maximum(disc, 0.0) if ops is np else ops.fmax(disc, 0.0)
    delta_e = -2.0 * c0 / (c1 + ops.sign(c1) * ops.sqrt(disc))
    D, L, _ = af.forces(V_T, alpha, 0.0, delta_e)
    # eq (14)-(15) inverted with the actual D, L, alpha, gamma
    T_R, T_F = thrusts_from_pseudo_controls(u1, u2, alpha, gamma, D, L, mg)
    return T_R, T_F, delta_e


def net_forces(af: Airframe, V_T, gamma, T_R, T_F, theta):
    """(u1, u2): the net forces along and normal to the flight path that thrusts (T_R, T_F) give at
    airspeed V_T and flight-path angle gamma with the attitude held at pitch `theta` (q = 0, elevator
    trimmed for M_y = 0), D and L from the aero model at alpha = theta - gamma (numpy or CasADi)."""
    ops = _ops(V_T)
    alpha = theta - gamma
    D, L = forces_at_hold(af, V_T, alpha, T_F)
    ca, sa = ops.cos(alpha), ops.sin(alpha)
    # eq (14)-(15), forward, with the m g sin gamma and m g cos gamma terms kept
    u1 = T_R * ca - T_F * sa - D - af.mg * ops.sin(gamma)
    u2 = T_R * sa + T_F * ca + L - af.mg * ops.cos(gamma)
    return u1, u2


def exact_thrusts(af: Airframe, x_g, u, theta_hold: float):
    """[T_R, T_F] the truth model needs for pseudo-controls u = [u1, u2] at the (predicted) guidance
    state x_g = [p_x, h, V_T, gamma] with the attitude held at theta_hold (`attitude_hold_solution`).
    Works on numpy values and on CasADi symbols (SX / MX); returns a 2-list.
    """
    T_R, T_F, _ = attitude_hold_solution(af, x_g[2], x_g[3], u[0], u[1], theta_hold)
    return [T_R, T_F]


def exact_thrust_function(af: Airframe, theta_hold: float | None = None):
    """casadi.Function('exact_thrusts', [x_g (4), u (2)], [T (2)]) of `exact_thrusts`."""
    import casadi

    th = af.theta_trim if theta_hold is None else float(theta_hold)
    x = casadi.SX.sym("x", 4)
    u = casadi.SX.sym("u", 2)
    T = exact_thrusts(af, x, u, th)
    return casadi.Function("exact_thrusts", [x, u], [casadi.vertcat(*T)], ["x", "u"], ["T"])


def exact_thrusts_numeric(af: Airframe, x_g, u, theta_hold: float) -> np.ndarray:
    """Reference for `exact_thrusts`: the same conditions solved by a generic root finder."""
    from scipy.optimize import fsolve

    V_T, gamma = float(x_g[2]), float(x_g[3])
    alpha = theta_hold - gamma

    def residual(z):
        T_R, T_F, d_e = z
        D, L, M = af.forces(V_T, alpha, 0.0, d_e)
        # eq (14)-(15) and eq (3) with q_dot = 0
        r1 = T_R * math.cos(alpha) - T_F * math.sin(alpha) - D - af.mg * math.sin(gamma) - u[0]
        r2 = T_R * math.sin(alpha) + T_F * math.cos(alpha) + L - af.mg * math.cos(gamma) - u[1]
        return [r1, r2, (M + af.aero.front_rotor_arm_m * T_F) / 10.0]

    # Start from the thrusts at the trim elevator (a guess, not the answer).
    D0, L0, _ = af.forces(V_T, alpha, 0.0, af.elevator_trim)
    guess = [*thrusts_from_pseudo_controls(u[0], u[1], alpha, gamma, D0, L0, af.mg), af.elevator_trim]
    z, _info, ier, msg = fsolve(residual, guess, xtol=1e-13, full_output=True)
    if ier != 1 and np.max(np.abs(residual(z))) > 1e-9:  # ier 5: no progress left at round-off
        raise RuntimeError(f"exact_thrusts_numeric did not converge: {msg}")
    return np.array(z[:2])


def steady_flight_path_range(af: Airframe, V_T: float, theta_hold: float | None = None,
                             span: float = 0.5) -> tuple[float, float] | None:
    """(gamma_lo, gamma_hi) in rad of the steady flights (u = 0: constant V_T and gamma) the thrust
    limits allow at airspeed V_T with the attitude held; None if there is none within +-span rad.

    With theta held, alpha = theta_hold - gamma, so the lift falls as gamma rises: this interval is
    the flight-path authority a constant attitude leaves (docs/truth-model.md).
    """
    from scipy.optimize import brentq

    th = af.theta_trim if theta_hold is None else float(theta_hold)
    v = af.vehicle

    def margin(gamma: float) -> float:
        T_R, T_F, _ = attitude_hold_solution(af, float(V_T), gamma, 0.0, 0.0, th)
        return float(min(T_R - v.rear_thrust_min_n, v.rear_thrust_max_n - T_R,
                         T_F - v.front_thrust_min_n, v.front_thrust_max_n - T_F))

    grid = np.linspace(-span, span, 2001)
    ok = np.array([margin(g) >= 0 for g in grid])
    if not ok.any():
        return None
    i, j = int(np.argmax(ok)), len(ok) - 1 - int(np.argmax(ok[::-1]))
    lo = grid[i] if i == 0 else brentq(margin, grid[i - 1], grid[i], xtol=1e-12)
    hi = grid[j] if j == len(grid) - 1 else brentq(margin, grid[j], grid[j + 1], xtol=1e-12)
    return float(lo), float(hi)
