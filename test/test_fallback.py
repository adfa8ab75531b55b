"""core/guidance/fallback.py: the safe command, the previous-plan fallback, solution and state checks."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from tfnmpc_ros.core.guidance.fallback import (
    SafeCommandSettings,
    clip_to_bounds,
    plan_input,
    predict_state,
    safe_command,
    state_problem,
    usable_solution,
)
from tfnmpc_ros.core.params import VehicleParams
from tfnmpc_ros.core.vehicle.point_mass import f_d, input_bounds

V = VehicleParams()
LO, HI = input_bounds(V)
S = SafeCommandSettings()


def fly_safe(x, seconds, floor_fn=None, dt=0.1):
    """Closed loop under the safe command only (prediction model, 0.1 s hold). Returns states, inputs."""
    xs, us = [np.asarray(x, float)], []
    for _ in range(int(round(seconds / dt))):
        u = safe_command(xs[-1], V, floor_fn).u
        us.append(u)
        xs.append(np.asarray(f_d(xs[-1], u, V, dt)).reshape(-1))
    return np.array(xs), np.array(us)


@pytest.mark.parametrize("x0", [[0, 100, 25.0, 0.0], [0, 100, 21.0, -0.2], [0, 100, 30.0, 0.3],
                                [0, 100, 22.5, -0.6], [0, 100, 12.0, 0.0]])
def test_safe_command_holds_speed_and_climbs_within_bounds(x0):
    xs, us = fly_safe(x0, 60.0)
    assert np.all(us >= LO) and np.all(us <= HI)
    assert xs[-1, 2] == pytest.approx(V.nominal_speed_mps, abs=0.05)
    assert xs[-1, 3] == pytest.approx(S.climb_rad, abs=1e-3)
    assert xs[-1, 1] > xs[-200, 1] + 5  # still climbing at the end
    # never toward the terrain: while below the target climb angle the nose only goes up
    below = xs[:-1, 3] < S.climb_rad
    assert np.all(us[below, 1] >= 0)


def test_safe_command_from_a_steep_climb_only_eases_to_the_target():
    xs, us = fly_safe([0, 100, 25.0, 0.5], 30.0)
    assert np.any(us[:, 1] < 0)              # lowers the nose back ...
    assert np.all(xs[:, 3] >= S.climb_rad - 1e-3)  # ... but never below a climb
    assert np.all(np.diff(xs[:, 1]) > 0)


def ridge(base, height, start, width):
    """floor_fn: base before `start`, a ramp of `height` over `width` metres, flat after."""
    def fn(p_x):
        p = np.asarray(p_x, float)
        return base + height * np.clip((p - start) / width, 0.0, 1.0)
    return fn


def test_safe_command_clears_a_floor_ahead():
    floor = ridge(100.0, 45.0, 250.0, 300.0)  # +45 m in 300 m, starting 250 m ahead
    xs, us = fly_safe([0, 110, 25.0, -0.05], 40.0, floor)
    assert np.all(xs[:, 1] >= floor(xs[:, 0]))
    assert np.all(us >= LO) and np.all(us <= HI)
    # without the floor the default climb (0.05 rad) would not clear it
    xs0, _ = fly_safe([0, 110, 25.0, -0.05], 40.0)
    assert np.any(xs0[:, 1] < floor(xs0[:, 0]))


def test_safe_command_at_full_climb_when_the_floor_cannot_be_cleared():
    wall = ridge(100.0, 500.0, 50.0, 10.0)
    cmd = safe_command([0, 105, 25.0, 0.0], V, wall)
    assert not cmd.floor_clear and cmd.u[1] == HI[1]
    below = safe_command([0, 90, 25.0, 0.0], V, lambda p: np.full(np.shape(p), 100.0))
    assert not below.floor_clear and below.u[1] == HI[1]
    unknown = safe_command([0, 150, 25.0, 0.0], V, lambda p: np.full(np.shape(p), np.nan))
    assert unknown.u[1] == HI[1]


def test_safe_command_rejects_a_bad_state():
    for x in ([0, 0, np.nan, 0], [0, 0, 0.0, 0], [1, 2, 3]):
        with pytest.raises(ValueError, match="finite state"):
            safe_command(x, V)


def sol(U, t=None, success=True, dt=0.1):
    U = np.asarray(U, float)
    X = np.zeros((U.shape[0] + 1, 4))
    ns = dict(u0=U[0], U=U, X=X, success=success, status="Solve_Succeeded" if success else "Infeasible",
              iterations=3, solve_time_s=0.001, cost=0.0)
    if t is not None:
        ns["t"] = np.asarray(t, float)
    return SimpleNamespace(**ns)


def test_plan_input_uniform_grid_lasts_n_steps():
    U = np.arange(40, dtype=float).reshape(20, 2)
    s = sol(U)
    for k in range(20):
        np.testing.assert_array_equal(plan_input(s, k * 0.1, 0.1), U[k])
        np.testing.assert_array_equal(plan_input(s, k * 0.1 + 0.05, 0.1), U[k])
    assert plan_input(s, 2.0, 0.1) is None
    assert plan_input(s, -0.5, 0.1) is None
    assert plan_input(s, math.nan, 0.1) is None


def test_plan_input_non_uniform_grid():
    # 8 fine steps of 0.1 s then 12 of 1.25 s: the plan holds u_8 from 0.8 s, and stops after N periods
    t = np.concatenate([np.arange(9) * 0.1, 0.8 + 1.25 * np.arange(1, 13)])
    U = np.arange(40, dtype=float).reshape(20, 2)
    s = sol(U, t)
    np.testing.assert_array_equal(plan_input(s, 0.3, 0.1), U[3])
    np.testing.assert_array_equal(plan_input(s, 0.8, 0.1), U[8])
    np.testing.assert_array_equal(plan_input(s, 1.9, 0.1), U[8])
    assert plan_input(s, 2.0, 0.1) is None       # N = 20 periods of 0.1 s
    short = sol(U[:3], t=[0.0, 0.1, 0.2, 0.25])
    np.testing.assert_array_equal(plan_input(short, 0.21, 0.1), U[2])
    assert plan_input(short, 0.25, 0.1) is None  # e >= t[-1]


def test_plan_input_ends_on_a_non_finite_input():
    U = np.zeros((20, 2))
    U[5] = np.nan
    assert plan_input(sol(U), 0.5, 0.1) is None and plan_input(sol(U), 0.4, 0.1) is not None


def test_usable_solution():
    good = sol(np.zeros((20, 2)))
    assert usable_solution(good, V) is None
    assert "status Infeasible" in usable_solution(sol(np.zeros((20, 2)), success=False), V)
    nan = sol(np.full((20, 2), np.nan))
    assert "non-finite" in usable_solution(nan, V)
    out = sol(np.tile([HI[0] + 1.0, 0.0], (20, 1)))
    assert "outside the input bounds" in usable_solution(out, V)
    x_nan = sol(np.zeros((20, 2)))
    x_nan.X[3, 1] = np.inf
    assert "non-finite plan" in usable_solution(x_nan, V)


def test_state_problem():
    assert state_problem([0, 100, 25, 0]) is None
    assert "non-finite" in state_problem([0, np.nan, 25, 0])
    assert "V_T" in state_problem([0, 100, 0.0, 0])
    assert "gamma" in state_problem([0, 100, 25, math.pi / 2])
    assert "gamma" in state_problem([0, 100, 25, -2.0])


def test_predict_state_matches_model_steps():
    x = np.array([0, 100, 25.0, 0.01])
    u = np.array([3.0, 2.0])
    ref = x
    for _ in range(3):
        ref = np.asarray(f_d(ref, u, V, 0.1)).reshape(-1)
    ref = np.asarray(f_d(ref, u, V, 0.05)).reshape(-1)
    np.testing.assert_allclose(predict_state(x, u, 0.35, V, 0.1), ref, rtol=0, atol=1e-12)


def test_clip_to_bounds():
    np.testing.assert_array_equal(clip_to_bounds([1e9, -1e9], V), [HI[0], LO[1]])


def fly_machine(ocp, x, ticks, fail=lambda x: False):
    """Closed loop (prediction model, 0.1 s) through the fallback state machine; `fail(x)` makes the solve
    at x a failed one (the solver's status). Returns the final state and [(x, Decision)] per tick."""
    import dataclasses

    from synthetic import GENTLE

    from tfnmpc_ros.core.guidance.fallback import Fallback, Solved

    machine, log = Fallback(V, 0.1), []
    for k in range(ticks):
        sol = ocp.solve(x, GENTLE)
        if fail(x):
            sol = dataclasses.replace(sol, success=False, status="Infeasible_Problem_Detected")
        d = machine.tick(k * 0.1, x, Solved(sol, usable_solution(sol, V)))
        if d.reset_warm_start:
            ocp.reset()
        assert np.all(d.u >= LO - 1e-8) and np.all(d.u <= HI + 1e-8)
        log.append((x, d))
        x = np.asarray(f_d(x, d.u, V, 0.1)).reshape(-1)
    return x, log


def slow_start():
    from synthetic import GENTLE

    from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
    from tfnmpc_ros.core.params import GuidanceParams

    ocp = GuidanceOCP(V, GuidanceParams().paper_design())
    return ocp, np.array([0.0, float(GENTLE.h_t(0.0)) + 30.0, 20.5, 0.0])  # V_T below V_min


def test_infeasible_start_stays_feasible_with_the_soft_speed_bound():
    """V_T below what one step can bring back to V_min made the paper's hard bound infeasible. With the
    soft V_min (exact penalty on slack) the OCP stays feasible: the NMPC itself accelerates back above
    V_min at full u1 and never leaves nmpc mode; no failure loop."""
    ocp, x = slow_start()
    speeds = []
    real = ocp.solve
    ocp.solve = lambda *a, **k: (lambda sol: speeds.append(sol.speed_slack_max_mps) or sol)(real(*a, **k))
    x, log = fly_machine(ocp, x, 40)
    assert [d.mode for _x, d in log] == ["nmpc"] * 40
    assert speeds[0] > 1.0 and speeds[-1] == pytest.approx(0.0, abs=1e-6)
    assert x[2] >= V.min_speed_mps


def test_infeasible_start_recovers_through_the_safe_command():
    """With a solver that fails while V_T < V_min (what the paper's hard bound did from this start) the
    first solves fail and there is no previous plan: the machine flies the safe command, which holds the
    nose up and speeds up toward V_bar, resets the warm start after each failure, and hands back to the
    NMPC at the first good solve, once V_T >= V_min."""
    ocp, x = slow_start()
    x, log = fly_machine(ocp, x, 40, fail=lambda x: x[2] < V.min_speed_mps)
    modes = [d.mode for _x, d in log]
    n = modes.index("nmpc")
    assert n >= 1 and modes[:n] == ["safe"] * n and modes[n:] == ["nmpc"] * (40 - n)
    for x_k, d in log[:n]:
        assert x_k[2] < V.min_speed_mps and d.reset_warm_start and "Infeasible" in d.reason
        assert d.u[0] > 0 and d.u[1] >= 0                 # speeds up toward V_bar, nose not lowered
        np.testing.assert_array_equal(d.u, safe_command(x_k, V).u)
    assert log[n][0][2] >= V.min_speed_mps and not log[n][1].reset_warm_start
    print(f"\n{n} safe commands before the NMPC took over at V_T = {log[n][0][2]:.3f} m/s")
    assert x[2] >= V.min_speed_mps


def test_core_closed_loop_never_flies_a_failed_solve(monkeypatch):
    """run_closed_loop's default controller falls back like the guidance node: the previous plan."""
    import dataclasses

    from synthetic import GENTLE, floor_of

    from tfnmpc_ros.core.guidance import ocp as ocp_module
    from tfnmpc_ros.core.guidance.fallback import plan_input
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
    from tfnmpc_ros.core.params import Config

    solve, calls, sols = ocp_module.GuidanceOCP.solve, [0], []

    def failing(self, *args, **kwargs):
        sol = solve(self, *args, **kwargs)
        calls[0] += 1
        if calls[0] == 6:  # tick 5 fails, with a command that must not be flown
            sol = dataclasses.replace(sol, success=False, status="Injected_Failure",
                                      u0=np.array([50.0, -10.0]))
        sols.append(sol)
        return sol

    monkeypatch.setattr(ocp_module.GuidanceOCP, "solve", failing)
    config = Config()
    log = run_closed_loop(config, GENTLE, end_m=100.0, floor=floor_of(GENTLE))
    assert not log.success[5] and log.success[4] and log.success[6]
    expected = plan_input(sols[4], config.guidance.step_s, config.guidance.step_s)
    np.testing.assert_allclose(log.u[5], expected, atol=1e-12)
    assert not np.allclose(log.u[5], [50.0, -10.0])


def test_fallback_machine_follows_its_table():
    """The transitions of the module doc's table, one tick each (times in s)."""
    from tfnmpc_ros.core.guidance.fallback import Fallback, NotSolved, Solved

    U = np.column_stack([np.arange(20) * 0.5, -np.arange(20) * 0.25])  # a distinct input per step
    good, failed = sol(U), Solved(None, "solver raised RuntimeError: injected")
    x = np.array([0.0, 100.0, 25.0, 0.0])
    machine = Fallback(V, 0.1)
    d = machine.tick(1.0, x, Solved(good, None))
    assert (d.mode, d.reset_warm_start, d.reason) == ("nmpc", False, None)
    np.testing.assert_array_equal(d.u, U[0])
    d = machine.tick(1.3, x, failed)                      # the plan of 1.0 s, 0.3 s on
    assert (d.mode, d.reset_warm_start, d.reason) == ("plan", True, failed.why)
    np.testing.assert_array_equal(d.u, U[3])
    assert d.plan_age_s == pytest.approx(0.3)
    d = machine.tick(1.4, x, NotSolved("no fresh state"))  # no solve: safe, warm start and plan kept
    assert (d.mode, d.reset_warm_start, d.reason) == ("safe", False, "no fresh state")
    np.testing.assert_array_equal(d.u, safe_command(x, V).u)
    d = machine.tick(2.9, x, Solved(good, "solver status Infeasible"))  # still the plan: 19 periods on
    assert d.mode == "plan" and np.array_equal(d.u, U[19])
    d = machine.tick(3.0, x, failed)                      # used up after N = 20 periods: safe, plan dropped
    assert (d.mode, d.reset_warm_start) == ("safe", True) and machine.plan is None
    np.testing.assert_array_equal(d.u, d.safe.u)
    d = machine.tick(3.1, x, Solved(good, None))          # any good solve: back to nmpc
    assert d.mode == "nmpc" and machine.plan is good and machine.plan_t == 3.1
    machine.forget()
    assert machine.tick(3.2, x, failed).mode == "safe"    # no plan after a forget (new terrain, clock reset)


def test_fallback_machine_projects_onto_exact_limits():
    """The command flown is the input set's make_exact(x, u) of the mode's command, at the limit state."""
    from tfnmpc_ros.core.guidance.fallback import Fallback, Solved

    class Halve:  # a stand-in input set: scales u by 1/2 and records the state it was given
        def make_exact(self, x, u, dtheta=0.0):
            self.x = np.array(x)
            return np.asarray(u) * 0.5

    x, held = np.array([0.0, 100.0, 25.0, 0.0]), np.array([1.0, 101.0, 24.0, 0.01])
    inputs = Halve()
    d = Fallback(V, 0.1).tick(0.0, x, Solved(sol(np.ones((20, 2))), None), inputs=inputs, limit_state=held)
    np.testing.assert_array_equal(d.u, [0.5, 0.5])
    np.testing.assert_array_equal(inputs.x, held)
    assert d.adjusted and d.adjusted_n == 0.5
