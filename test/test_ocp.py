"""NMPC guidance (paper section 3.2) against an independent IPOPT transcription."""

import casadi as ca
import numpy as np
import pytest
from synthetic import GENTLE, ROUGH

from tfnmpc_ros.core.guidance.ocp import GuidanceError, GuidanceOCP
from tfnmpc_ros.core.params import GuidanceParams, VehicleParams
from tfnmpc_ros.core.vehicle.point_mass import input_bounds

V = VehicleParams()
G = GuidanceParams().paper_design()  # the paper's NLP, against the independent transcription


def independent_u0(x0, terrain, h_c=30.0):
    """Single shooting, written from the paper without the package's OCP code, solved to 1e-12."""
    m, dt, N = 18.7, 0.1, 20
    mg = m * 9.81
    u_lo = [0.0 - 22.9, 0.0 + 172.6 - mg]
    u_hi = [75.0 - 22.9, 45.0 + 172.6 - mg]
    L, c = terrain.length_m, terrain.coefficients

    def rhs(x, u):
        return ca.vertcat(x[2] * ca.cos(x[3]), x[2] * ca.sin(x[3]), u[0] / m, u[1] / (m * x[2]))

    def href(px):
        s = ca.fmin(ca.fmax(px / L, 0), 1)
        return sum(c[k] * ca.cos(k * np.pi * s) for k in range(len(c))) + h_c

    opti = ca.Opti()
    U = opti.variable(2, N)
    x = ca.DM(x0)
    cost = 0
    for k in range(N):
        u = U[:, k]
        cost += 0.01 * (x[2] - 25) ** 2 + (x[1] - href(x[0])) ** 2 + 0.0016 * u[0] ** 2 + 0.0016 * u[1] ** 2
        k1 = rhs(x, u)
        k2 = rhs(x + dt / 2 * k1, u)
        k3 = rhs(x + dt / 2 * k2, u)
        k4 = rhs(x + dt * k3, u)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(x[2] >= 22.0)
        opti.subject_to(opti.bounded(u_lo[0], U[0, k], u_hi[0]))
        opti.subject_to(opti.bounded(u_lo[1], U[1, k], u_hi[1]))
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "sb": "yes", "tol": 1e-12, "max_iter": 1000})
    sol = opti.solve()
    return np.asarray(sol.value(U[:, 0])).ravel()


def random_states(terrain, n, seed):
    rng = np.random.default_rng(seed)
    states = []
    for _ in range(n):
        px = rng.uniform(0, terrain.length_m - 100)
        states.append([px, float(terrain.h_t(px)) + 30 + rng.normal(0, 4.0), rng.uniform(23.0, 27.0),
                       rng.uniform(-0.06, 0.06)])
    return np.array(states)


@pytest.mark.parametrize("terrain", [GENTLE, pytest.param(ROUGH, marks=pytest.mark.slow)], ids=["gentle", "rough"])
def test_u0_matches_independent_solve(terrain):
    ocp = GuidanceOCP(V, G)
    for x0 in random_states(terrain, 6, seed=1):
        ocp.reset()
        sol = ocp.solve(x0, terrain)
        assert sol.success, sol.status
        np.testing.assert_allclose(sol.u0, independent_u0(x0, terrain), atol=1e-3, rtol=0)


def test_solution_respects_bounds_and_dynamics():
    ocp = GuidanceOCP(V, G)
    lo, hi = input_bounds(V)
    bound_hits = 0
    for x0 in random_states(ROUGH, 10, seed=2):
        sol = ocp.solve(x0, ROUGH)
        assert sol.success, sol.status
        assert sol.U.shape == (20, 2) and sol.X.shape == (21, 4) and sol.h_r.shape == (21,)
        assert np.all(sol.U >= lo - 1e-8) and np.all(sol.U <= hi + 1e-8)
        assert np.all(sol.X[1:, 2] >= 22.0 - 1e-8)
        np.testing.assert_array_equal(sol.X[0], x0)
        bound_hits += np.sum(np.isclose(sol.U, lo, atol=1e-6) | np.isclose(sol.U, hi, atol=1e-6))
        assert sol.iterations >= 0 and sol.solve_time_s > 0
    assert bound_hits > 0  # the rough terrain really exercises the bounds


def test_warm_start_gives_same_answer_as_cold():
    warm, cold = GuidanceOCP(V, G), GuidanceOCP(V, G)
    x = np.array([0.0, float(GENTLE.h_t(0)) + 30, 25.0, 0.0])
    for _ in range(5):
        a = warm.solve(x, GENTLE)
        cold.reset()
        b = cold.solve(x, GENTLE)
        np.testing.assert_allclose(a.u0, b.u0, atol=1e-6)
        x = a.X[1]


def test_lower_order_terrain_is_zero_padded():
    ocp = GuidanceOCP(V, GuidanceParams(max_terrain_order=10).paper_design())
    x0 = [100.0, 330.0, 25.0, 0.0]
    short = ocp.solve(x0, GENTLE)
    ocp.reset()
    padded = type(GENTLE)(GENTLE.length_m, np.concatenate([GENTLE.coefficients, np.zeros(5)]))
    np.testing.assert_allclose(ocp.solve(x0, padded).u0, short.u0, atol=1e-9)


@pytest.mark.parametrize("x0, match", [
    ([0.0, 300.0, 25.0], "4 finite values"),
    ([0.0, np.nan, 25.0, 0.0], "4 finite values"),
    ([0.0, 300.0, -1.0, 0.0], "V_T must be > 0"),
])
def test_bad_state_is_rejected(x0, match):
    with pytest.raises(GuidanceError, match=match):
        GuidanceOCP(V, G).solve(x0, GENTLE)


def test_too_many_coefficients_is_rejected():
    big = type(GENTLE)(2700.0, np.ones(70))
    with pytest.raises(GuidanceError, match="max_terrain_order"):
        GuidanceOCP(V, G).solve([0.0, 300.0, 25.0, 0.0], big)
