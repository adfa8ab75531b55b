"""Prediction model: dynamics, RK4 order, input bounds and thrust mapping (paper section 3.1)."""

import numpy as np
import pytest

from tfnmpc_ros.core.params import VehicleParams
from tfnmpc_ros.core.vehicle.point_mass import f, f_d, input_bounds, rk4_step, thrusts

V = VehicleParams()


def test_bounds_match_table1():
    lo, hi = input_bounds(V)
    mg = 18.7 * 9.81
    np.testing.assert_allclose(lo, [-22.9, 0.0 + 172.6 - mg], atol=1e-12)
    np.testing.assert_allclose(hi, [75.0 - 22.9, 45.0 + 172.6 - mg], atol=1e-12)
    assert hi[0] == pytest.approx(52.1, abs=1e-12)


def test_thrusts_invert_pseudo_controls():
    lo, hi = input_bounds(V)
    np.testing.assert_allclose(thrusts(lo, V), [0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(thrusts(hi, V), [75.0, 45.0], atol=1e-12)
    batch = thrusts(np.array([lo, hi]), V)
    assert batch.shape == (2, 2)


def test_dynamics_values():
    x = np.array([10.0, 300.0, 25.0, 0.1])
    u = np.array([3.0, -2.0])
    np.testing.assert_allclose(
        f(x, u, V.mass_kg),
        [25.0 * np.cos(0.1), 25.0 * np.sin(0.1), 3.0 / 18.7, -2.0 / (18.7 * 25.0)], rtol=1e-15)


def test_casadi_and_numpy_agree():
    import casadi as ca

    xs, us = ca.SX.sym("x", 4), ca.SX.sym("u", 2)
    fun = ca.Function("fd", [xs, us], [f_d(xs, us, V, 0.1)])
    x = np.array([5.0, 310.0, 23.0, -0.05])
    u = np.array([10.0, 20.0])
    np.testing.assert_allclose(np.asarray(fun(x, u)).ravel(), f_d(x, u, V, 0.1), rtol=1e-14)


def test_rk4_is_fourth_order():
    x0 = np.array([0.0, 300.0, 24.0, 0.2])
    u = np.array([20.0, 30.0])
    fun = lambda x, uu: f(x, uu, V.mass_kg)  # noqa: E731
    T = 8.0  # long steps keep the error above round-off

    def integrate(n):
        x = x0
        for _ in range(n):
            x = rk4_step(fun, x, u, T / n)
        return x

    ref = integrate(4096)
    errs = [np.linalg.norm(integrate(n) - ref) for n in (4, 8, 16, 32)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(orders - 4.0) < 0.15), orders
