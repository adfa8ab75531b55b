"""Longitudinal truth model of the tilt-rotor (paper eq 1-8) as a VehicleModel for core/mission/closed_loop.py:
pitch attitude hold on the elevator, thrust allocation of the guidance's u1/u2, rotor and elevator
lag, wind and turbulence, seeded noise on the published state.

Math names (see also core/vehicle/aero.py):
  x = [V_T, gamma, q, theta, p_x, h, delta_e, T_R, T_F, e_I]   the model state (NX = 10):
      V_T    true airspeed (m/s);  gamma  air-relative flight-path angle (rad)
      q, theta  pitch rate (rad/s), pitch angle (rad);  p_x, h  downrange, altitude (m, inertial)
      delta_e   elevator (rad);  T_R, T_F  rotor thrusts (N, lagged actuator states)
      e_I       integral of the pitch error theta - theta_ref (rad s)
  u = [u1, u2(, dtheta)]  the guidance's pseudo-controls (N), held over the guidance interval, and the
                      attitude reference's offset from theta_hold (rad; absent: 0, the attitude held)
  alpha = theta - gamma;  W_x, W_h, dW/dx  wind and its downrange gradient (core/vehicle/wind.py)
  T_R_c, T_F_c        allocated thrust commands (N), before the rotor lag
  tau_R, tau_e        rotor and elevator time constants (s)
  K_p, K_d, K_i       pitch-hold gains (rad/rad, rad s/rad, rad/(rad s)) at trim dynamic pressure
  k_q = qbar_bar / qbar   gain schedule;  M_delta, M_theta, M_q  pitch moment derivatives at trim

Air-mass formulation: V_T and gamma are relative to the air, so eq (1)-(2) and the aerodynamics use
them directly; p_x and h are inertial: p_x_dot = V_T cos gamma + W_x, h_dot = V_T sin gamma + W_h.
A wind that changes along the flight (turbulence, frozen field) adds the inertial terms
-W_dot . e_v to m V_T_dot and -W_dot . e_n to m V_T gamma_dot, with W_dot = dW/dx p_x_dot. Steady wind
adds nothing there.

What the guidance sees (`guidance_state`): [p_x, h, V_T, gamma] with V_T the airspeed and gamma the
air-relative flight-path angle, i.e. the quantities eq (14)-(15), the thrust allocation and the
V_T >= V_min stall bound refer to. In still air these equal ground speed and inertial flight-path
angle; in a steady headwind W the guidance's p_x prediction (eq 16) runs ahead by W per second while
h (eq 17) stays exact. `measured_state` adds the seeded noise of truth.noise_*.

Allocation: T_R_c, T_F_c invert eq (14)-(15) at the actual alpha, gamma, D and L, continuously (an
inner loop much faster than the 10 Hz guidance), saturated at the Table 1 limits; the rotors follow
with a first-order lag tau_R.

Pitch hold: delta_e_c = delta_ff + k_q (K_p (theta - theta_ref) + K_d q + K_i e_I), theta_ref =
theta_hold + dtheta (the guidance's attitude reference), with the
feed-forward delta_ff = `hold_elevator` (core/vehicle/aero.py): the elevator that balances the moment at the
current dynamic pressure, front-rotor moment l_F T_F and alpha_ff = theta_ref - gamma, the angle of
attack the vehicle has when its attitude is on hold (gamma from air data; truth.alpha_feedforward,
default on; off: alpha_ff = theta_ref, the integrator then carries the C_ma moment). Using
theta_ref rather than the actual theta keeps the static stability C_ma in the loop. The gains place
the poles of J_y theta'' = M_theta theta + M_q q + M_delta delta_e (alpha = theta - gamma with gamma
frozen) at s^2 + 2 zeta w s + w^2 and s + p_i (TruthParams). Conditional integration stops e_I
while the elevator command is saturated. The elevator follows with a first-order lag tau_e. The
inner loops (allocation, pitch hold) use the true state; the noise of truth.noise_* is only on what
the guidance is given.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import Config
from .aero import Airframe, attitude_hold_solution, calibrate, hold_elevator, thrusts_from_pseudo_controls
from .wind import StateNoise, Wind

NX = 10
STATE_NAMES = ("V_T", "gamma", "q", "theta", "p_x", "h", "delta_e", "T_R", "T_F", "e_I")
# Extra states published next to the guidance state (nodes/sim.py, /tfnmpc/truth_state).
EXTRA_NAMES = ("theta", "q", "delta_e", "T_R", "T_F", "alpha", "wind_x", "wind_h")


def pitch_gains(af: Airframe, truth) -> tuple[float, float, float]:
    """(K_p, K_d, K_i) by pole placement at level trim (module docstring)."""
    a = af.aero
    V = af.vehicle.nominal_speed_mps
    qSc = af.qbar(V) * a.wing_area_m2 * a.mean_chord_m
    M_delta = qSc * a.moment_elevator_per_rad
    M_theta = qSc * a.moment_slope_per_rad
    M_q = qSc * a.moment_pitch_rate * a.mean_chord_m / (2.0 * V)
    J = a.pitch_inertia_kgm2
    w, z, p = truth.pitch_bandwidth_radps, truth.pitch_damping, truth.pitch_integral_radps
    K_d = -(J * (2.0 * z * w + p) + M_q) / M_delta
    K_p = -(J * (w * w + 2.0 * z * w * p) + M_theta) / M_delta
    K_i = -J * w * w * p / M_delta
    return K_p, K_d, K_i


class LongitudinalModel:
    """Truth model for `run_closed_loop(config, terrain, model=LongitudinalModel(config))`."""

    nx = NX

    def __init__(self, config: Config):
        self.config = config
        self.vehicle = config.vehicle
        self.truth = config.truth
        self.airframe = calibrate(config.vehicle, config.aero)
        self.theta_hold = self.airframe.theta_trim + self.truth.pitch_offset_rad
        self.gains = pitch_gains(self.airframe, self.truth)
        self.qbar_trim = self.airframe.qbar(config.vehicle.nominal_speed_mps)
        self.wind = Wind(self.truth)
        self.noise = StateNoise(self.truth)
        v = self.vehicle
        self._T_lim = ((v.rear_thrust_min_n, v.rear_thrust_max_n), (v.front_thrust_min_n, v.front_thrust_max_n))

    # --- pieces -----------------------------------------------------------------------------------
    def thrust_command(self, x, u) -> tuple[float, float]:
        """Unsaturated allocation (T_R_c, T_F_c) for u at state x (N)."""
        V, g, q, th, _px, _h, de = x[:7]
        alpha = th - g
        D, L, _ = self.airframe.forces(V, alpha, q, de)
        return thrusts_from_pseudo_controls(float(u[0]), float(u[1]), alpha, g, D, L, self.airframe.mg)

    def _elevator_command(self, V, q, theta, gamma, T_F, e_I, theta_ref) -> tuple[float, bool]:
        K_p, K_d, K_i = self.gains
        k_q = self.qbar_trim / self.airframe.qbar(V)
        e = theta - theta_ref
        alpha_ff = theta_ref - gamma if self.truth.alpha_feedforward else theta_ref
        cmd = hold_elevator(self.airframe, V, alpha_ff, T_F) + k_q * (K_p * e + K_d * q + K_i * e_I)
        lim = self.truth.elevator_limit_rad
        return min(max(cmd, -lim), lim), abs(cmd) > lim

    # --- VehicleModel -----------------------------------------------------------------------------
    def derivative(self, x, u):
        V, g, q, th, px, _h, de, TR, TF, e_I = (float(v) for v in x)
        af, m, mg = self.airframe, self.vehicle.mass_kg, self.airframe.mg
        alpha = th - g
        W_x, W_h, dWx, dWh = self.wind.at(px)
        cg, sg = math.cos(g), math.sin(g)
        ca, sa = math.cos(alpha), math.sin(alpha)
        px_dot = V * cg + W_x
        h_dot = V * sg + W_h
        Wdx, Wdh = dWx * px_dot, dWh * px_dot
        D, L, M_aero = af.forces(V, alpha, q, de)
        # eq (1), plus the inertial term of a wind changing along the flight
        V_dot = (TR * ca - TF * sa - D - mg * sg) / m - (Wdx * cg + Wdh * sg)
        # eq (2)
        g_dot = ((TR * sa + TF * ca + L - mg * cg) / m - (-Wdx * sg + Wdh * cg)) / V
        # eq (3): M_y = aerodynamic moment + front-rotor moment
        q_dot = (M_aero + af.aero.front_rotor_arm_m * TF) / af.aero.pitch_inertia_kgm2
        # eq (4) th_dot = q; eq (5)-(6) px_dot, h_dot above (with wind)
        TRc, TFc = thrusts_from_pseudo_controls(float(u[0]), float(u[1]), alpha, g, D, L, mg)
        (r_lo, r_hi), (f_lo, f_hi) = self._T_lim
        TRc, TFc = min(max(TRc, r_lo), r_hi), min(max(TFc, f_lo), f_hi)
        # the attitude reference: theta_hold, or theta_hold + dtheta when the guidance commands one (u[2])
        th_ref = self.theta_hold + (float(u[2]) if len(u) > 2 else 0.0)
        de_c, saturated = self._elevator_command(V, q, th, g, TF, e_I, th_ref)
        tau_R, tau_e = self.truth.rotor_time_constant_s, self.truth.elevator_time_constant_s
        return np.array([V_dot, g_dot, q_dot, q, px_dot, h_dot, (de_c - de) / tau_e,
                         (TRc - TR) / tau_R, (TFc - TF) / tau_R, 0.0 if saturated else th - th_ref])

    def guidance_state(self, x):
        x = np.asarray(x, dtype=float)
        return np.array([x[4], x[5], x[0], x[1]])

    def measured_state(self, x):
        """guidance_state plus the seeded noise (what the guidance is given and the sim publishes)."""
        return self.noise(self.guidance_state(x))

    def initial_state(self, x_g):
        """Attitude held at theta_hold, q = 0, thrusts and elevator for u = 0 (a steady start when
        x_g is level at V_bar: the documented trim). Restarts the noise sequence."""
        self.noise.reset()
        p_x, h, V, g = (float(v) for v in x_g)
        T_R, T_F, de = attitude_hold_solution(self.airframe, V, g, 0.0, 0.0, self.theta_hold)
        (r_lo, r_hi), (f_lo, f_hi) = self._T_lim
        T_R, T_F = min(max(T_R, r_lo), r_hi), min(max(T_F, f_lo), f_hi)
        K_i = self.gains[2] * self.qbar_trim / self.airframe.qbar(V)
        alpha_ff = self.theta_hold - g if self.truth.alpha_feedforward else self.theta_hold
        e_I = (de - hold_elevator(self.airframe, V, alpha_ff, T_F)) / K_i
        return np.array([V, g, 0.0, self.theta_hold, p_x, h, de, T_R, T_F, e_I])

    def extra_state(self, x) -> np.ndarray:
        """[theta, q, delta_e, T_R, T_F, alpha, W_x, W_h] (EXTRA_NAMES) for publishing and logs."""
        x = np.asarray(x, dtype=float)
        W_x, W_h, _, _ = self.wind.at(float(x[4]))
        return np.array([x[3], x[2], x[6], x[7], x[8], x[3] - x[1], W_x, W_h])
