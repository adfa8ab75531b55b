"""Closed-loop simulator and run metrics on synthetic terrain."""

import numpy as np
import pytest
from synthetic import GENTLE, floor_of

from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state
from tfnmpc_ros.core.guidance.transcription import reference_altitude
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.metrics import compute_metrics, format_metrics
from tfnmpc_ros.core.params import Config, VehicleParams
from tfnmpc_ros.core.vehicle.point_mass import f, input_bounds, rk4_step
from tfnmpc_ros.core.vehicle.simulator import PointMassModel, Simulator


def test_simulator_zero_order_hold_and_substeps():
    v = VehicleParams()
    sim = Simulator(PointMassModel(v), 0.1, 10)
    x0 = np.array([0.0, 300.0, 25.0, 0.05])
    u = np.array([5.0, 10.0])
    x = x0
    for _ in range(10):
        x = rk4_step(lambda a, b: f(a, b, v.mass_kg), x, u, 0.01)
    np.testing.assert_array_equal(sim.advance(x0, u, 0.1), x)
    # Chunked integration (the ROS sim publishes at 50 Hz) is bit-identical.
    y = x0
    for _ in range(5):
        y = sim.advance(y, u, 0.02)
    np.testing.assert_array_equal(y, x)
    with pytest.raises(ValueError, match="multiple"):
        sim.advance(x0, u, 0.015)


def test_closed_loop_gentle_terrain_tracks():
    cfg = Config()
    log = run_closed_loop(cfg, GENTLE, floor=floor_of(GENTLE))
    assert log.reached_end
    np.testing.assert_allclose(log.x[0], initial_guidance_state(cfg, GENTLE))
    assert log.x[0, 1] == pytest.approx(GENTLE.h_t(0.0) + 30.0)
    h_r = reference_altitude(log.x[:, 0], GENTLE.length_m, 30.0, GENTLE.coefficients)
    lo, hi = input_bounds(cfg.vehicle)
    m = compute_metrics(log.x[:, 0], log.x[:, 1], log.x[:, 2], log.u, h_r, GENTLE.h_t(log.x[:, 0]),
                        log.solve_time_s, lo, hi, 22.0)
    # measured RMS 2.4e-3 m (max 2.2e-2 m) with the default real-time iteration (1.1e-4 / 7.9e-4 m converged,
    # guidance.solver = sqp): the gentle series is inside what the vehicle can follow
    assert m["altitude_error_rms_m"] < 8e-3 and m["altitude_error_max_m"] < 6e-2, m["altitude_error_rms_m"]
    assert not m["bound_violated"]
    assert m["max_input_violation_n"] <= 1e-6 and m["max_speed_violation_mps"] <= 1e-6
    assert log.success.all()
    assert m["distance_m"] >= 2700.0
    assert "RMS" in format_metrics(m)


def test_metrics_detect_violations_and_bounds():
    lo, hi = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    p = np.array([0.0, 1.0, 2.0])
    m = compute_metrics(p, [10.0, 12.0, 10.0], [25.0, 21.5, 25.0], [[0.5, 0.0], [0.0, 1.5]],
                        [10.0, 10.0, 10.0], [0.0, 3.0, 0.0], [0.001, 0.003], lo, hi, 22.0)
    assert m["altitude_error_max_m"] == 2.0
    assert m["min_clearance_m"] == 9.0
    assert m["on_bound_fraction"] == 0.5
    assert m["max_input_violation_n"] == pytest.approx(0.5)
    assert m["max_speed_violation_mps"] == pytest.approx(0.5)
    assert m["bound_violated"]
    # which input, its value, the bound and where (p_x of the tick): what a failure message names
    assert (m["input_violation_name"], m["input_violation_value"], m["input_violation_limit"],
            m["input_violation_at_m"]) == ("u2", 1.5, 1.0, 1.0)
    assert m["speed_min_at_m"] == 1.0 and m["min_clearance_at_m"] == 1.0
    # V_T is a soft limit: below V_min alone is no bound violation (core/mission/outcome.py judges it)
    m = compute_metrics(p, [10.0, 12.0, 10.0], [25.0, 21.5, 25.0], [[0.5, 0.0], [0.0, 0.5]],
                        [10.0, 10.0, 10.0], [0.0, 3.0, 0.0], [0.001, 0.003], lo, hi, 22.0)
    assert not m["bound_violated"] and m["max_speed_violation_mps"] == pytest.approx(0.5)
    assert m["solve_time_median_ms"] == pytest.approx(2.0)


def test_closed_loop_on_steep_dem_path_holds_every_bound():
    """Across the ridges the inputs saturate for most of the flight; the bounds still hold."""
    from pathlib import Path

    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    cfg = load_config([Path(__file__).resolve().parents[1] / "config" / "ridge_path.yaml"])
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    log = run_closed_loop(cfg, fit.model, floor=floor_for_fit(fit, cfg.terrain))
    m = metrics_for_run(log, fit, cfg)
    assert m["reached_end"] and m["solver_failures"] == 0
    assert m["steps_below_h_min"] == 0 and m["floor_slack_max_m"] <= 1e-6
    # The terrain-safe design's targets on this path: within 6 % of the whole-path optimum
    # (RMS 3.02 m, max 11.0 m) and never closer than h_min - 0.5 m to the true DEM.
    assert m["altitude_error_rms_m"] <= 3.2 and m["altitude_error_max_m"] <= 11.5
    assert m["min_clearance_m"] >= cfg.guidance.min_clearance_m - 0.5
    assert m["on_bound_fraction"] > 0.2
    assert m["max_input_violation_n"] <= 1e-6 and m["max_speed_violation_mps"] <= 1e-6
    assert m["speed_min_mps"] >= 22.0 - 1e-6
