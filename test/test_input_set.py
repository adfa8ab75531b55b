"""The guidance flies and judges by the constraint set its OCP really has (core/guidance/input_set.py):
the paper's box on u, or with guidance.input_constraints = exact the thrust rows T_lo <= T(x, u) <= T_hi."""

import dataclasses

import numpy as np
import pytest
from synthetic import SeriesTerrain, floor_of

from tfnmpc_ros.core.guidance.fallback import NMPC, Fallback, Solved, usable_solution
from tfnmpc_ros.core.guidance.input_set import BoxInputSet, ExactInputSet, input_set_for
from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.metrics import format_metrics, mode_counts
from tfnmpc_ros.core.params import load_config
from tfnmpc_ros.core.vehicle.exact_limits import ExactThrustLimits
from tfnmpc_ros.core.vehicle.point_mass import input_bounds

TERRAIN = SeriesTerrain(700.0, np.array([320.0, -15.0, 8.0]))


@pytest.fixture(scope="module")
def exact_cfg():
    return load_config(["config/truth_model.yaml", "config/exact_constraints.yaml"])


def test_input_sets_check_and_make_exact():
    cfg = load_config(["config/exact_constraints.yaml"])
    box = input_set_for(cfg.vehicle, None, None)
    lo, hi = input_bounds(cfg.vehicle)
    assert isinstance(box, BoxInputSet) and box.problem(None, (lo + hi) / 2) is None
    assert "outside the input bounds" in box.problem(None, hi + [0.0, 1e-3])
    np.testing.assert_array_equal(box.make_exact(None, hi + 5.0), hi)
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero)
    exact = input_set_for(cfg.vehicle, cfg.guidance, lim)
    assert isinstance(exact, ExactInputSet)
    # IPOPT's tol (1e-10) scaled by the largest thrust limit: a few nN, far below a newton
    assert 1e-10 <= exact.tol_n <= 1e-6
    x = np.array([0.0, 300.0, 25.0, 0.0])
    u_far = np.array([0.0, 200.0])                      # asks for far more front thrust than T_F,max
    assert "outside the limits" in exact.problem(x, u_far)
    u_p = exact.make_exact(x, u_far)
    assert exact.problem(x, u_p) is None and lim.excess(x, u_p)[0] <= 1e-9


def test_exact_solve_outside_the_paper_box_is_flown_unclipped(exact_cfg):
    """A real exact-mode solve whose u0 lies outside the paper's box (a climb from 20 m below the
    reference: measured u0 = [48.3, 39.9] N, u2 above the box's 34.15 N) is a good solve: flown as it
    is, mode nmpc, not a failure, not adjusted."""
    cfg = exact_cfg
    ocp = GuidanceOCP(cfg.vehicle, cfg.guidance, cfg.aero, cfg.truth.pitch_offset_rad)
    x0 = np.array([0.0, float(TERRAIN.h_t(0.0)) + cfg.guidance.clearance_m - 20.0, 25.0, 0.0])
    sol = ocp.solve(x0, TERRAIN, floor=floor_of(TERRAIN))
    assert sol.success
    lo, hi = input_bounds(cfg.vehicle)
    assert np.any(sol.u0 > hi + 1.0) or np.any(sol.u0 < lo - 1.0), sol.u0
    assert usable_solution(sol, cfg.vehicle) is not None      # the paper's box would reject it
    assert usable_solution(sol, ocp.input_set) is None        # the OCP's own constraints accept it
    machine = Fallback(cfg.vehicle, cfg.guidance.step_s, inputs=ocp.input_set)
    d = machine.tick(0.0, x0, Solved(sol, usable_solution(sol, ocp.input_set)))
    assert d.mode == NMPC and d.reason is None and not d.reset_warm_start
    np.testing.assert_allclose(d.u, sol.u0, atol=1e-9)  # not clipped to the paper's box
    assert not d.adjusted and machine.plan is sol


def test_truth_model_with_exact_constraints_has_no_false_failures(exact_cfg):
    """A short survey-like flight on the truth model with exact constraints, started 20 m below the
    reference so the climb needs u outside the paper's box: every tick flies its own solve (measured
    before the input set: every such tick was judged failed and flown as plan / safe)."""
    cfg = exact_cfg.replace(sim=dataclasses.replace(exact_cfg.sim, initial_altitude_offset_m=-20.0))
    log = run_closed_loop(cfg, TERRAIN, end_m=150.0, floor=floor_of(TERRAIN))
    assert log.reached_end and len(log.modes) == len(log.u)
    counts = mode_counts(log.modes, log.adjusted)
    assert counts == {"ticks_nmpc": len(log.u), "ticks_plan": 0, "ticks_shifted": 0, "ticks_track": 0,
                      "ticks_safe": 0, "ticks_escape": 0, "ticks_adjusted": 0}, counts
    lo, hi = input_bounds(cfg.vehicle)
    outside = np.any((log.u > hi + 1e-6) | (log.u < lo - 1e-6), axis=1)
    assert outside.sum() >= 3, outside.sum()       # flown outside the paper's box, as the OCP allows
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero, cfg.truth.pitch_offset_rad)
    assert lim.excess(log.x[:len(log.u)], log.u).max() <= 1e-6


def test_mode_counts_take_any_mode_and_are_printed():
    counts = mode_counts(["nmpc", "plan", "shifted", "nmpc", "safe", "hover"],
                         [True, False, False, False, False, False])
    assert counts == {"ticks_nmpc": 2, "ticks_plan": 1, "ticks_safe": 1, "ticks_shifted": 1, "ticks_track": 0,
                      "ticks_escape": 0, "ticks_hover": 1, "ticks_adjusted": 1}
    assert mode_counts([]) == {} and mode_counts(["", ""]) == {}  # no tick's mode known
    text = format_metrics(counts)
    assert "ticks flown: previous plan" in text and "ticks in mode hover" in text
    assert "NMPC ticks with u0 adjusted" in text


def test_paper_design_flies_clipped_commands_counted():
    """With the paper's box a good solve is flown as it is (the OCP clips u into its bounds): no tick
    adjusted, all nmpc, on the point-mass model."""
    cfg = load_config(["config/paper.yaml"])
    log = run_closed_loop(cfg, TERRAIN, end_m=60.0)
    counts = mode_counts(log.modes, log.adjusted)
    assert counts["ticks_nmpc"] == len(log.u) and counts["ticks_adjusted"] == 0


def test_monitor_counts_the_guidance_modes_at_the_command_stamps():
    """The ROS monitor's metrics count the modes the guidance's diagnostics name per command stamp."""
    from tfnmpc_ros.core.params import Config
    from tfnmpc_ros.nodes.monitor import MetricsCollector

    c = MetricsCollector()
    c.set_terrain(1000.0, 30.0, np.array([300.0]))
    modes = ["nmpc", "nmpc", "plan", "safe", "shifted", "nmpc"]
    for k, mode in enumerate(modes):
        t = k * 100_000_000
        c.add_state(t, [25.0 * k * 0.1, 330.0, 25.0, 0.0])
        c.add_command(t, [0.0, 0.0])
        c.add_mode(t, mode, adjusted=(k == 1))
    c.add_state(len(modes) * 100_000_000, [15.0, 330.0, 25.0, 0.0])
    m = c.metrics(Config())
    counted = (m["ticks_nmpc"], m["ticks_plan"], m["ticks_safe"], m["ticks_shifted"], m["ticks_adjusted"])
    assert counted == (3, 1, 1, 1, 1)
