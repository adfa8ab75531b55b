"""The tick budget in the core: solver back-ends stop at a deadline, the fallback flies the shifted
previous solution after a cut, the closed loop counts it, and the tick loop decides on time alone.

Not timed: every cut here is forced (a deadline already past, or a rescue stage that needs more time
than is left), so the results do not depend on the machine's speed.
"""

import time

import numpy as np
import pytest
from standin_nlp import terrain_safe_nlp
from synthetic import GENTLE, ROUGH, floor_of

import tfnmpc_ros.core.guidance.solvers as S
from tfnmpc_ros.core.guidance.fallback import NMPC, PLAN, SAFE, SHIFTED, Fallback, NotSolved, Solved, plan_input
from tfnmpc_ros.core.guidance.tick import TickLoop
from tfnmpc_ros.core.params import Config, ConfigError, GuidanceParams, VehicleParams

V = VehicleParams()
DT = 0.1


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("solver_cache"))


@pytest.fixture(scope="module")
def standin():
    return terrain_safe_nlp(nc=8, floor_points=48)


def build(name, prob, cache, **opts):
    return S.make_solver(name, prob.nlp, prob.lbx, prob.ubx, prob.lbg, prob.ubg,
                         S.SolverOptions(cache_dir=cache, **opts))


def test_tick_budget_is_validated():
    assert 0 < GuidanceParams().tick_budget_s < GuidanceParams().step_s
    for bad in (0.0, -0.01, 0.1, 0.2, float("nan")):
        with pytest.raises(ConfigError, match="guidance.tick_budget_s"):
            GuidanceParams(tick_budget_s=bad)
    assert GuidanceParams(step_s=0.2, tick_budget_s=0.15).tick_budget_s == 0.15


@pytest.mark.parametrize("name", ["ipopt", "sqp", "rti"])
def test_every_back_end_stops_at_a_passed_deadline(name, standin, cache):
    """A cold solve (IPOPT needs ~15 iterations, the SQP chain more) with its deadline already past stops
    at the first iteration check with the budget status, and its iterate is finite; without a deadline
    the same call converges. The rescue stages after the cut are skipped (no GN retry, no IPOPT rescue)."""
    solver = build(name, standin, cache)
    x0 = [100.0, float(ROUGH.h_t(100.0)) + 30.0, 25.0, 0.0]
    p, w0 = standin.params(x0, ROUGH), standin.initial_guess(x0)
    full = solver.solve(w0, p)
    assert full.success and not full.budget_exceeded, full.status
    solver.reset()
    cut = solver.solve(w0, p, deadline=time.perf_counter() - 1.0)
    assert cut.budget_exceeded and not cut.success and cut.status.endswith(S.BUDGET_EXCEEDED), cut.status
    assert cut.iterations == 0 and np.all(np.isfinite(cut.x))
    if name != "ipopt":
        assert solver.fallbacks == 0 and solver.rescues == 0  # no stage ran after the cut
    solver.reset()
    again = solver.solve(w0, p)  # a later call without a deadline is not affected
    assert again.success and again.iterations == full.iterations


def test_a_rescue_stage_without_time_left_is_skipped(standin, cache, monkeypatch):
    """The exact-Hessian pass capped at one iteration fails; the Gauss-Newton retry runs without a
    deadline, and is skipped when the time left for it is too short (here: the check says so, so the
    test does not depend on the machine's speed)."""
    solver = build("sqp", standin, cache, exact_max_iterations=1, ipopt_cold_start=False, ipopt_rescue=False)
    x0 = [100.0, float(ROUGH.h_t(100.0)) + 30.0, 25.0, 0.0]
    p, w0 = standin.params(x0, ROUGH), standin.initial_guess(x0)
    res = solver.solve(w0, p)
    assert [s.name for s in res.stages] == ["", "gn_retry"] and res.success and solver.fallbacks == 1
    assert res.stages[0].outcome is S.Outcome.FAILED and res.stages[0].status == "Maximum_Iterations_Exceeded"
    monkeypatch.setattr(solver, "_time_left", lambda deadline: False)  # no time for a stage after the first
    res = solver.solve(w0, p, deadline=time.perf_counter() + 60.0)
    assert res.status == f"Maximum_Iterations_Exceeded;gn_retry:{S.BUDGET_EXCEEDED}" and not res.success
    assert res.stages[-1].outcome is S.Outcome.SKIPPED and res.budget_exceeded and solver.fallbacks == 1


def test_a_stage_without_time_to_start_is_not_run(standin, cache):
    """Less than min_stage_s left: the solver is not started; the result is the guess (clipped into
    the bounds), 0 iterations, the budget status."""
    solver = build("ipopt", standin, cache, min_stage_s=30.0)
    x0 = [100.0, float(ROUGH.h_t(100.0)) + 30.0, 25.0, 0.0]
    p, w0 = standin.params(x0, ROUGH), standin.initial_guess(x0)
    res = solver.solve(w0, p, deadline=time.perf_counter() + 10.0)
    assert res.status == S.BUDGET_EXCEEDED and res.iterations == 0 and not res.success and res.budget_exceeded
    np.testing.assert_array_equal(res.x, np.clip(w0, standin.lbx, standin.ubx))


def test_recorded_status_helpers():
    """Statuses read back from bags and CSVs (the strings SolveResult.status renders), older ones included."""
    for cut in ("cold_ipopt:budget_exceeded", "Maximum_Iterations_Exceeded;budget_exceeded",
                "rti_failed:qp_failed;budget_exceeded", "X;ipopt_rescue:budget_exceeded"):
        assert S.recorded_budget_exceeded(cut) and not S.recorded_solved(cut), cut
    assert not S.recorded_budget_exceeded("Solve_Succeeded")
    assert not S.recorded_budget_exceeded("Maximum_Iterations_Exceeded;gn_retry:Solve_Succeeded")
    assert not S.recorded_solved("budget_exceeded")


def test_the_status_string_is_rendered_from_the_stages():
    stages = [S.StageResult("cold_ipopt", "ipopt", S.Outcome.FAILED, "Maximum_Iterations_Exceeded", 200, 0.5),
              S.StageResult("", "sqp_exact", S.Outcome.FAILED, "Search_Direction_Becomes_Too_Small", 8, 0.01),
              S.StageResult("robust_qp", "sqp_piqp", S.Outcome.CUT, "User_Requested_Stop", 2, 0.03)]
    res = S.SolveResult(np.zeros(1), 0.0, np.zeros(1), np.zeros(1), stages)
    assert res.status == ("cold_ipopt:Maximum_Iterations_Exceeded;Search_Direction_Becomes_Too_Small;"
                          "robust_qp:budget_exceeded")
    assert res.budget_exceeded and not res.success and res.iterations == 210 and res.time_s == pytest.approx(0.54)
    assert S.recorded_budget_exceeded(res.status) and res.ran("robust_qp") and not res.ran("gn_retry")


class Sol:
    """A solution-like object: U (N, 2), u0, success, status, budget_cut."""

    def __init__(self, U, success=True, status="Solve_Succeeded", budget_cut=False):
        self.U = np.asarray(U, dtype=float)
        self.u0 = self.U[0]
        self.X = np.zeros((len(self.U) + 1, 4))
        self.success, self.status, self.budget_cut = success, status, budget_cut


def test_fallback_cut_flies_the_shifted_solution_and_keeps_the_warm_start():
    machine = Fallback(V, DT)
    x = np.array([0.0, 100.0, 25.0, 0.0])
    good = Sol(np.column_stack([np.arange(20.0), -np.arange(20.0)]))
    assert machine.tick(0.0, x, Solved.of(good, V)).mode == NMPC
    cut = Sol(np.full((20, 2), np.nan), success=False, status="X;gn_retry:budget_exceeded", budget_cut=True)
    d = machine.tick(0.2, x, Solved.of(cut, V))
    assert d.mode == SHIFTED and d.budget_cut and not d.reset_warm_start
    np.testing.assert_array_equal(d.u, plan_input(good, 0.2, DT))  # = U_2 of the last good solution
    failed = Sol(np.full((20, 2), np.nan), success=False, status="Maximum_Iterations_Exceeded")
    d = machine.tick(0.3, x, Solved.of(failed, V))
    assert d.mode == PLAN and d.reset_warm_start and not d.budget_cut
    # past the plan's N periods a cut flies the safe command, still keeping the warm start
    d = machine.tick(2.5, x, Solved.of(cut, V))
    assert d.mode == SAFE and d.budget_cut and not d.reset_warm_start and machine.plan is None
    # without any good solution (a cut cold start) it is the safe command too
    d = Fallback(V, DT).tick(0.0, x, Solved.of(cut, V))
    assert d.mode == SAFE and not d.reset_warm_start


def test_closed_loop_cut_flies_shifted_is_counted_and_recovers():
    """Tick 5's solve gets a budget of 1 us (a real cut inside the solver); the other ticks run without
    one, so the run does not depend on the machine. The cut flies the shifted previous solution, the
    next tick is a good solve again, started from the cut's iterate (not cold), and the metrics count it."""
    from tfnmpc_ros.core.mission.closed_loop import guidance_controller, run_closed_loop
    from tfnmpc_ros.core.mission.metrics import mode_counts, status_counts

    config = Config()
    floor = floor_of(GENTLE)
    budgets, sols = [], []

    def solve(x, terrain, budget_s=None, **kwargs):
        budgets.append(budget_s)
        sol = controller.ocp.solve(x, terrain, budget_s=1e-6 if len(sols) == 5 else None, **kwargs)
        sols.append(sol)
        return sol

    controller = guidance_controller(config, GENTLE, floor, tick_budget=True, solve=solve)
    log = run_closed_loop(config, GENTLE, controller=controller, end_m=60.0, floor=floor)
    assert budgets and all(b == config.guidance.tick_budget_s for b in budgets)  # the budget reaches the solve
    assert sols[5].budget_cut and S.recorded_budget_exceeded(log.status[5]) and not log.success[5]
    assert log.modes[:5] == [NMPC] * 5 and log.modes[5] == SHIFTED and log.modes[6:] == [NMPC] * (len(log.modes) - 6)
    np.testing.assert_allclose(log.u[5], plan_input(sols[4], DT, DT), rtol=0, atol=1e-12)
    assert all(s.name != "cold_ipopt" for s in sols[6].stages)  # warm start kept through the cut
    m = {**mode_counts(log.modes), **status_counts(log.success, log.status)}  # as metrics_for_run counts them
    assert m["ticks_shifted"] == 1 and m["budget_cuts"] == 1 and m["solver_failures"] == 0
    assert m["ticks_nmpc"] == len(log.u) - 1 and m["ticks_plan"] == m["ticks_safe"] == 0


def test_fixed_phase_timer_reaches_the_stale_branch_at_every_phase():
    """A caller that looks only at one fixed phase of each tick (a 10 Hz timer) and when states arrive:
    states every 20 ms until t_s, then none. At every phase of the timer the no-fresh-state decision
    comes at its first call after t_s + max_state_age. (A tick loop that waits for the state until
    t_k + dt/2 whatever its age never decides at phases in the first half of the tick.)"""
    dt_ns, age_ns = 100_000_000, 300_000_000
    x = np.array([0.0, 100.0, 25.0, 0.0])
    for phase in range(10):
        loop = TickLoop(V, 0.1, 0.3, 0.2)
        t_s = 1_000_000_000 + 7_000_000 * phase      # the last state's time, swept too
        states = {*range(0, t_s, 20_000_000), t_s}
        timer = set(range(phase * dt_ns // 10, t_s + 2_000_000_000, dt_ns))
        first_safe = None
        for now in sorted(states | timer):
            if now in states:
                assert loop.offer(x, now, now) is None
            tick = loop.due(now)
            if tick is not None and not tick.fresh:
                first_safe = now
                break
            if tick is not None:
                loop.solve(lambda s: _good_sol())
        assert first_safe is not None, f"phase {phase}: no decision"
        assert t_s + age_ns < first_safe <= t_s + age_ns + dt_ns, (phase, first_safe - t_s)


def test_next_wake_is_the_next_decision():
    """Woken at next_wake (and at each state), the stale decision comes at t_s + max_state_age + 1 ns,
    or at the next tick when the wait of the pending tick ended first."""
    loop = TickLoop(V, 0.1, 0.3, 0.2)
    x = np.array([0.0, 100.0, 25.0, 0.0])
    t_s = 1_030_000_000
    loop.offer(x, t_s, t_s)
    now = t_s
    assert loop.due(now) is not None  # tick 1.0 s: the state is newer than it
    decisions = []
    while now < t_s + 1_000_000_000:
        now = loop.next_wake(now)
        tick = loop.due(now)
        if tick is not None:
            decisions.append((now, tick.fresh, tick.t_ns))
            if tick.fresh:
                loop.solve(lambda s: _good_sol())
            else:
                break
    # stale solves at 1.15, 1.25 (t_k + dt/2), then the age limit at 1.33 s decides tick 1.3 s
    assert decisions == [(1_150_000_000, True, 1_100_000_000), (1_250_000_000, True, 1_200_000_000),
                         (t_s + 300_000_001, False, 1_300_000_000)]


def _good_sol():
    sol = Sol(np.zeros((20, 2)))
    sol.solve_time_s = 0.0
    return sol


def test_not_solved_is_not_a_cut():
    d = Fallback(V, DT).tick(0.0, np.array([0.0, 100.0, 25.0, 0.0]), NotSolved("stale"))
    assert d.mode == SAFE and not d.budget_cut
