"""Point-mass prediction model of paper section 3.1.

Math names (as in the paper):
  x = [p_x, h, V_T, gamma]  downrange (m), altitude (m), true airspeed (m/s), flight-path angle (rad)
  u = [u1, u2]              pseudo-controls (N): along-track and normal net force
  m, g                      mass (kg), gravity (m/s^2)
  D_bar, L_bar              nominal drag and lift at trim (N)
  T_R, T_F                  rear (horizontal) and front (vertical) rotor thrust (N)
  dt                        discretisation interval (s)

Everything here works on numpy arrays and on CasADi symbols alike (the `np`-like module is chosen
from the argument type), so the OCP, the simulator and the tests share one definition.
"""

from __future__ import annotations

import numpy as np

from ..params import VehicleParams

NX = 4
NU = 2
STATE_NAMES = ("p_x", "h", "V_T", "gamma")
INPUT_NAMES = ("u1", "u2")


def _ops(x):
    """numpy for numeric input, casadi for symbols."""
    if isinstance(x, np.ndarray) or np.isscalar(x) or isinstance(x, (list, tuple)):
        return np
    import casadi

    return casadi


def f(x, u, m: float):
    """Continuous dynamics x_dot = f(x, u)."""
    ops = _ops(x)
    V_T, gamma = x[2], x[3]
    # eq (29)
    rows = [V_T * ops.cos(gamma), V_T * ops.sin(gamma), u[0] / m, u[1] / (m * V_T)]
    if ops is np:
        return np.array(rows, dtype=float)
    return ops.vertcat(*rows)


def rk4_step(fun, x, u, dt: float):
    """One classical Runge-Kutta 4 step of x_dot = fun(x, u) with u held constant."""
    # eq (30)-(31): x_{k+1} = f_d(x_k, u_k), one RK4 step of size dt
    k1 = fun(x, u)
    k2 = fun(x + 0.5 * dt * k1, u)
    k3 = fun(x + 0.5 * dt * k2, u)
    k4 = fun(x + dt * k3, u)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def f_d(x, u, vehicle: VehicleParams, dt: float):
    """Discrete prediction model of the guidance law."""
    return rk4_step(lambda xx, uu: f(xx, uu, vehicle.mass_kg), x, u, dt)


def input_bounds(vehicle: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """(u_lo, u_hi) from the thrust limits and the trim drag/lift."""
    mg = vehicle.mass_kg * vehicle.gravity_mps2
    D_bar, L_bar = vehicle.nominal_drag_n, vehicle.nominal_lift_n
    # eq (26)
    u1 = (vehicle.rear_thrust_min_n - D_bar, vehicle.rear_thrust_max_n - D_bar)
    # eq (27)
    u2 = (vehicle.front_thrust_min_n + L_bar - mg, vehicle.front_thrust_max_n + L_bar - mg)
    return np.array([u1[0], u2[0]]), np.array([u1[1], u2[1]])


def thrusts(u, vehicle: VehicleParams) -> np.ndarray:
    """Rotor thrusts [T_R, T_F] implied by u (works on (2,) or (K, 2) arrays)."""
    u = np.asarray(u, dtype=float)
    mg = vehicle.mass_kg * vehicle.gravity_mps2
    # eq (24)-(25) solved for the thrusts: T_R = u1 + D_bar, T_F = u2 - L_bar + m g
    return np.stack([u[..., 0] + vehicle.nominal_drag_n,
                     u[..., 1] - vehicle.nominal_lift_n + mg], axis=-1)
