"""The guidance on steep terrain: the escape led by the escape plan, ticks bounded by the emulated budget,
the fallback's plan tracking, and the verdict's failed optima."""

import dataclasses
import math
import os
from pathlib import Path

import numpy as np
import pytest
from synthetic import GENTLE, floor_of, step_dem

from tfnmpc_ros.core.guidance.fallback import SHIFTED, TRACK, Fallback, Solved
from tfnmpc_ros.core.guidance.plan import PlanProfile
from tfnmpc_ros.core.guidance.solvers.deadline import Deadline, WorkClock
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.metrics import metrics_for_run
from tfnmpc_ros.core.params import Config, load_config
from tfnmpc_ros.core.params.solver import WORK_COSTS
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_from_params
from tfnmpc_ros.core.vehicle.point_mass import input_bounds
from tfnmpc_ros.core.vehicle.simulator import make_model

ROOT = Path(__file__).resolve().parents[1]
ENVELOPE = [str(ROOT / "config" / "truth_model.yaml"), str(ROOT / "config" / "envelope.yaml")]


def shared_dems() -> Path:
    """The steep public DEMs beside the repository (../shared/dems), or $TFNMPC_SHARED_DEMS; the first
    folder above the repository holding shared/dems (a clone placed elsewhere)."""
    env = os.environ.get("TFNMPC_SHARED_DEMS")
    if env:
        return Path(env)
    for parent in ROOT.parents:
        if (parent / "shared" / "dems").is_dir():
            return parent / "shared" / "dems"
    # a clone with no steep DEMs above it (as the other tests of ../shared/dems): skipped, saying why
    pytest.skip(f"no shared/dems above {ROOT} (the steep DEMs; set TFNMPC_SHARED_DEMS)")


def _step_config(tmp_path: Path, height_m: float, at_m: float = 700.0, end_m: float = 1000.0,
                 **guidance) -> Config:
    dem = step_dem(tmp_path / f"step{height_m:g}_{at_m:g}.npz", height_m, at_m)
    c = load_config(ENVELOPE)
    return c.replace(terrain=dataclasses.replace(c.terrain, dem_file=str(dem), waypoints=(300.0, 100.0, end_m, 100.0),
                                                 vertical_datum="EPSG:5773"),
                     guidance=dataclasses.replace(c.guidance, **guidance))


def _fly(c: Config, tick_budget="off"):
    fit = fit_from_params(c.terrain, c.base_dir)
    floor = floor_for_fit(fit, c.terrain)
    log = run_closed_loop(c, fit.model, model=make_model(c), floor=floor, tick_budget=tick_budget)
    return log, metrics_for_run(log, fit, c)


def test_the_escape_plan_opens_the_band_before_the_reactive_escape(tmp_path):
    """A 130 m step 900 m ahead that the held attitude cannot clear (its optimum keeps -14.5 m, the
    pitch-free one 10.7 m, h_min 10 m):
    led by the escape plan the guidance plans to leave the band (its first escape tick) seconds before the
    reactive escape, which waits until the step is inside the preview and a solve in the band predicts
    floor slack, and then lacks the height (it dips below h_min); led, the guidance keeps h_min, and the
    attitude comes back to the band after the step."""
    c = _step_config(tmp_path, 130.0, at_m=1200.0, end_m=1900.0)
    led, m_led = _fly(c)
    reactive, m_reactive = _fly(c.replace(guidance=dataclasses.replace(c.guidance, escape_plan=False)))
    first = {}
    for name, log in (("led", led), ("reactive", reactive)):
        escape = np.flatnonzero(np.array(log.modes) == "escape")
        assert escape.size, name
        first[name] = int(escape[0])
        assert escape[-1] < len(log.modes) - 30, name  # the escape ends after the step
        assert np.abs(log.pitch_offset_rad[escape[-1] + 30:]).max() <= math.radians(0.5), name  # back in the band
    print(f"\nfirst escape tick: led {first['led']} (p_x {led.x[first['led'], 0]:.0f} m), reactive "
          f"{first['reactive']} (p_x {reactive.x[first['reactive'], 0]:.0f} m); min clearance "
          f"{m_led['min_clearance_m']:.1f} / {m_reactive['min_clearance_m']:.1f} m")
    # measured: led 77 (173 m), reactive 164 (477 m); min clearance 11.3 m led, 7.7 m reactive
    assert first["led"] < first["reactive"] - 20, first
    assert m_led["min_clearance_m"] >= c.guidance.min_clearance_m - 0.5 and m_led["solver_failures"] == 0, m_led
    assert m_reactive["min_clearance_m"] < m_led["min_clearance_m"] - 1.0, (m_reactive, m_led)
    assert np.abs(led.pitch_offset_rad).max() <= c.guidance.escape_pitch_rad + 1e-9


def test_the_emulated_budget_gives_the_same_run_twice_and_cuts_at_the_same_ticks(tmp_path):
    """The emulated work clock is a count of iterations: two runs are equal bit for bit, and a budget too
    small for some ticks cuts the same ticks in both (flown as the fallback says)."""
    # The converged SQP (its iterations vary from tick to tick; an RTI tick is always one step) with 10 ms
    # of emulated work: measured 51 of 264 ticks cut, the flight still above h_min.
    c = _step_config(tmp_path, 65.0, tick_budget_s=0.010, solver="sqp")
    runs = [_fly(c, "emulated") for _ in range(2)]
    (a, ma), (b, mb) = runs
    assert np.array_equal(a.x, b.x) and np.array_equal(a.u, b.u) and a.status == b.status
    assert ma["budget_cuts"] == mb["budget_cuts"] > 0, ma
    step = max(WORK_COSTS["envelope"].values())
    assert np.nanmax(a.work_s) <= c.guidance.tick_budget_s + step  # never an iteration past the budget
    cut = [k for k, s in enumerate(a.status) if s.endswith("budget_exceeded")]
    assert {a.modes[k] for k in cut} <= {"shifted", "track", "safe"}, {a.modes[k] for k in cut}


def test_a_work_clock_stops_a_solver_at_its_calibrated_iteration():
    """Each iteration costs its kind's calibrated time: a budget of 3.5 iterations lets 3 run."""
    from standin_nlp import terrain_safe_nlp

    from tfnmpc_ros.core.guidance import solvers as S

    prob = terrain_safe_nlp(N=4, nc=4, floor_points=8)
    ipopt = S.make_solver("ipopt", prob.nlp, prob.lbx, prob.ubx, prob.lbg, prob.ubg, S.SolverOptions(min_stage_s=0.0))
    x0 = [100.0, float(GENTLE.h_t(100.0)) + 30.0, 25.0, 0.0]
    p, w0 = prob.params(x0, GENTLE), prob.initial_guess(x0)
    clock = WorkClock({"ipopt": 1.0})
    res = ipopt.solve(w0, p, deadline=Deadline(3.5, clock))
    assert res.budget_exceeded and res.iterations == 3 and clock.charged == {"ipopt": 3}, (res.status, clock)
    assert ipopt.solve(w0, p).iterations > 3  # the same solve, unbounded, needs more


def _straight_plan(h: float) -> PlanProfile:
    t = np.arange(0.0, 110.0)
    x = np.column_stack([25.0 * t, np.full(t.size, h), np.full(t.size, 25.0), np.zeros(t.size)])
    return PlanProfile(t=t, x=x, length_m=2700.0, u=np.zeros((t.size - 1, 2)))


class _Sol:
    def __init__(self, U):
        self.U = np.asarray(U, dtype=float)
        self.u0 = self.U[0]
        self.X = np.zeros((len(self.U) + 1, 4))
        self.t = np.arange(len(self.U) + 1) * 0.1
        self.success, self.status, self.budget_cut = True, "Solve_Succeeded", False


def test_a_cut_tick_flies_the_safer_of_the_shifted_solution_and_the_tracked_plan():
    """A cut solve 3 m above h_min, descending at 3 deg: the previous solution pushes down (u2 at its lower
    bound) while the plan holds 30 m above the terrain, so tracking the plan keeps the larger floor margin
    and is flown (mode track, warm start kept); with a previous solution that climbs hard, the shifted
    solution is as safe and is flown."""
    v = Config().vehicle
    floor = floor_of(GENTLE)
    h_min = 10.0

    def floor_fn(p):
        return floor.at(p) + h_min

    x = np.array([500.0, float(floor_fn(np.array([500.0]))[0]) + 3.0, 25.0, -0.05])  # 3 m above h_min, descending
    cut = Solved(None, "cut", budget_cut=True)
    lo, hi = input_bounds(v)
    for push, expected in ((lo[1], TRACK), (hi[1], SHIFTED)):
        machine = Fallback(v, 0.1)
        machine.path_plan = _straight_plan(float(GENTLE.h_t(500.0)) + 30.0)
        assert machine.tick(0.0, x, Solved.of(_Sol(np.tile([0.0, push], (20, 1))), v), floor_fn).mode == "nmpc"
        d = machine.tick(0.1, x, cut, floor_fn)
        assert d.mode == expected and d.budget_cut and not d.reset_warm_start, (push, d.mode)
    machine.path_plan = None  # without a plan there is nothing to track
    assert machine.tick(0.2, x, cut, floor_fn).mode == SHIFTED


def test_a_failed_optimum_is_reported_with_its_status_never_as_a_number():
    from tfnmpc_ros.core.mission.verdict import UNFLYABLE, verdict

    c = load_config([str(ROOT / "config" / "ridge_reversed_path.yaml")])
    c = c.replace(guidance=dataclasses.replace(c.guidance, plan_max_iterations=2))
    fit = fit_from_params(c.terrain, c.base_dir)
    v = verdict(c, fit, floor_for_fit(fit, c.terrain))
    line = v.line("path")
    assert v.level == UNFLYABLE and v.held_status and v.escape_status, line
    assert "held-attitude optimum failed (Maximum_Iterations_Exceeded" in line, line
    assert "inf" not in line and "nan" not in line, line


@pytest.mark.slow
def test_the_exploradores_line_with_the_budget_emulated_keeps_h_min(tmp_path):
    """The steep escape path of the shipped ASTER DEM (held-attitude optimum -46 m, pitch-free 11 m):
    flown on the truth model with the node's tick budget emulated, the closed loop keeps h_min - 0.5 m,
    with no failed solve and every tick within the budget."""
    params = tmp_path / "exploradores.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n"
                      f"      dem_file: {shared_dems() / 'patagonia_exploradores_dem.tif'}\n"
                      "      waypoints: [634076.58, 4849158.56, 632142.79, 4848648.24]\n")
    c = load_config(ENVELOPE + [str(params)])
    log, m = _fly(c, "emulated")
    print(f"\nExploradores: min clearance {m['min_clearance_m']:.2f} m, RMS {m['altitude_error_rms_m']:.2f} m, "
          f"escape ticks {m['ticks_escape']}, cuts {m['budget_cuts']}, work max {m['work_time_max_ms']:.1f} ms")
    assert log.reached_end and m["solver_failures"] == 0, m
    assert m["min_clearance_m"] >= c.guidance.min_clearance_m - 0.5, m
    assert m["work_time_max_ms"] <= c.guidance.tick_budget_s * 1e3 + 6.0, m


def test_an_optimum_started_from_its_own_flight_is_that_optimum():
    """The verdict's retry starts the whole-path optimum from another flight of the path (`guess`): from
    its own optimum it converges back to it, within the solver's tolerance (the slow test below shows a
    guess finding what the reference does not)."""
    from tfnmpc_ros.core.guidance.optimum import whole_path_optimum
    from tfnmpc_ros.core.mission.verdict import envelope_config

    c = envelope_config(load_config([str(ROOT / "config" / "ridge_reversed_path.yaml")]))
    fit = fit_from_params(c.terrain, c.base_dir)
    floor = floor_for_fit(fit, c.terrain)
    g = c.guidance
    first, _ = whole_path_optimum(c, fit.model, floor, step_s=g.plan_step_s, tol=1e-6,
                                  max_iterations=g.plan_max_iterations)
    again, _ = whole_path_optimum(c, fit.model, floor, step_s=g.plan_step_s, tol=1e-6,
                                  max_iterations=g.plan_max_iterations, guess=first)
    assert first.success.all() and again.success.all(), (first.status[0], again.status[0])
    assert again.iterations[0] != first.iterations[0]  # it did start elsewhere (29 and 21 measured)
    assert again.x.shape == first.x.shape
    assert np.max(np.abs(again.x[:, 1] - first.x[:, 1])) < 1e-5  # m: the same optimum (9e-8 m measured, tol 1e-6)


@pytest.mark.slow
def test_a_pitch_free_optimum_that_fails_from_the_reference_is_found_from_the_held_flight():
    """Exploradores line 29 of the steep campaign: from the reference the pitch-free optimum ends at its
    iteration limit; started from the held-attitude optimum's flight it keeps 11.5 m (the closed loop
    with the escape keeps 10.9 m, h_min 10 m), so the verdict says escape instead of refusing the path."""
    from tfnmpc_ros.core.mission.verdict import ESCAPE, envelope_config, optimum_clearance, verdict

    c = load_config([])
    c = c.replace(terrain=dataclasses.replace(
        c.terrain, dem_file=str(shared_dems() / "patagonia_exploradores_dem.tif"),
        waypoints=(630391.5629575151, 4851649.877851154, 633087.7194557339, 4851505.863486895)))
    fit = fit_from_params(c.terrain, c.base_dir)
    floor = floor_for_fit(fit, c.terrain)
    from_reference = optimum_clearance(envelope_config(c, c.guidance.escape_pitch_rad), fit, floor)
    v = verdict(c, fit, floor)
    assert from_reference.status, from_reference  # what the retry is for
    assert v.level == ESCAPE and not v.escape_status, v.line()
    assert v.min_clearance_escape_m >= c.guidance.min_clearance_m, v.line()
