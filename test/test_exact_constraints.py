"""Exact input constraints (guidance.input_constraints = "exact", core/vehicle/exact_limits.py)."""

import dataclasses
import math

import numpy as np
import pytest
from synthetic import SeriesTerrain, floor_of

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.optimum import whole_path_optimum
from tfnmpc_ros.core.guidance.transcription import Transcription
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.params import Config, ConfigError, GuidanceParams, VehicleParams, load_config
from tfnmpc_ros.core.vehicle.exact_limits import ExactThrustLimits, limits_for
from tfnmpc_ros.core.vehicle.longitudinal import LongitudinalModel
from tfnmpc_ros.core.vehicle.point_mass import NU, NX, input_bounds

TOL_N = 1e-6


def _exact(cfg: Config) -> Config:
    return cfg.replace(guidance=dataclasses.replace(cfg.guidance, input_constraints="exact", solver="ipopt"))


def test_paper_constraints_are_the_default_and_the_option_is_validated():
    assert GuidanceParams().input_constraints == "paper"
    assert load_config(["config/paper.yaml"]).guidance.input_constraints == "paper"
    assert load_config(["config/exact_constraints.yaml"]).guidance.input_constraints == "exact"
    with pytest.raises(ConfigError, match="guidance.input_constraints"):
        GuidanceParams(input_constraints="small_angle")
    assert load_config(["config/exact_constraints.yaml"]).guidance.solver == "ipopt"
    with pytest.raises(ConfigError, match="needs guidance.solver = ipopt"):
        GuidanceParams(input_constraints="exact", solver="sqp")
    v = VehicleParams()
    assert limits_for(v, GuidanceParams()) is None
    # The paper's transcription: u in the box of eq (26)-(27), no thrust rows.
    paper = Transcription(v, GuidanceParams().paper_design(), [0.1] * 4, nc=1, nf=0)
    lo, hi = input_bounds(v)
    assert np.array_equal(paper.lbw.reshape(4, -1)[:, :NU], np.tile(lo, (4, 1)))
    assert paper.lbg.size == 4 * (NX + 1)
    exact = Transcription(v, GuidanceParams(input_constraints="exact", solver="ipopt").paper_design(), [0.1] * 4,
                          nc=1, nf=0,
                          limits=ExactThrustLimits(v))
    assert exact.lbg.size == 4 * (NX + 1 + 2) and np.all(np.isinf(exact.lbw.reshape(4, -1)[:, :NU]))


def test_thrust_map_inverse_and_projection():
    lim = ExactThrustLimits(VehicleParams())
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.array([0.0, 300.0, rng.uniform(20.0, 32.0), rng.uniform(-0.3, 0.3)])
        T = rng.uniform([-10.0, -10.0], [90.0, 60.0])
        u = lim.pseudo_controls(x, T)
        np.testing.assert_allclose(lim.thrusts(x, u), T, atol=1e-9)
        u_p = lim.project(x, u)
        T_p = np.array(lim.thrusts(x, u_p))
        np.testing.assert_allclose(T_p, np.clip(T, lim.T_lo, lim.T_hi), atol=1e-9)
        assert lim.excess(x, u_p)[0] <= 1e-9
    # Vectorised form agrees with the scalar one.
    X = np.array([[0.0, 300.0, 25.0, 0.1], [0.0, 300.0, 23.0, -0.2]])
    U = np.array([[5.0, -3.0], [-2.0, 8.0]])
    np.testing.assert_allclose(lim.thrusts(X, U), [lim.thrusts(X[i], U[i]) for i in range(2)], rtol=1e-12)


def _fly_recording(cfg, fit, end_m):
    """Truth-model flight recording, per tick, the OCP's thrusts at its x_0 for its u_0 and the
    allocation's unsaturated thrust command at the true state."""
    ocp = GuidanceOCP(cfg.vehicle, cfg.guidance, cfg.aero, cfg.truth.pitch_offset_rad)
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero, cfg.truth.pitch_offset_rad)

    class Recording(LongitudinalModel):
        def measured_state(self, x):
            self.last_x = np.array(x)
            return super().measured_state(x)

    model = Recording(cfg)
    ocp_T, alloc_T = [], []

    def controller(_t, x_g):
        sol = ocp.solve(x_g, fit.model)
        ocp_T.append(lim.thrusts(sol.X[0], sol.u0))
        alloc_T.append(model.thrust_command(model.last_x, sol.u0))
        return sol.u0, sol

    log = run_closed_loop(cfg, fit.model, controller=controller, model=model, end_m=end_m)
    return log, np.array(ocp_T, dtype=float), np.array(alloc_T, dtype=float), lim


def _excess(T, lim):
    return np.maximum(np.max(lim.T_lo - T, axis=1), np.max(T - lim.T_hi, axis=1))


def test_exact_variant_never_commands_thrusts_outside_the_limits_where_the_paper_does():
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    base = load_config(["config/paper.yaml", "config/truth_model.yaml"])
    fit = fit_from_params(base.terrain, base.base_dir)
    paper_log, paper_T, paper_alloc, lim = _fly_recording(base, fit, 600.0)
    exact_log, exact_T, exact_alloc, _ = _fly_recording(_exact(base), fit, 600.0)
    assert paper_log.reached_end and exact_log.reached_end
    assert paper_log.success.all() and exact_log.success.all()
    # The OCP's own thrusts at x_0 for u_0: exact within the limits; the paper's u-box asks for more.
    assert _excess(exact_T, lim).max() <= TOL_N
    assert _excess(paper_T, lim).max() > 1.0
    assert np.mean(_excess(paper_T, lim) > TOL_N) > 0.3
    # The truth model's allocation (at the actual theta, q, delta_e) agrees with the prediction to
    # a fraction of a newton, so it saturates (clips) far less.
    exact_clip = _excess(exact_alloc, lim)
    paper_clip = _excess(paper_alloc, lim)
    assert exact_clip.max() < 0.2
    assert paper_clip.max() > 5.0
    assert np.mean(exact_clip > 0.05) < 0.1 * np.mean(paper_clip > 0.05)


def test_whole_path_optimum_with_exact_constraints_keeps_thrusts_in_limits():
    terrain = SeriesTerrain(700.0, np.array([320.0, -15.0, 8.0]))
    cfg = _exact(Config())
    log, _ = whole_path_optimum(cfg, terrain, floor_of(terrain))
    assert log.success.all() and log.reached_end
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero)
    assert lim.excess(log.x[:len(log.u)], log.u).max() <= TOL_N
    # The paper's box would allow thrusts the held attitude cannot give; the exact optimum differs.
    paper, _ = whole_path_optimum(Config(), terrain, floor_of(terrain))
    assert lim.excess(paper.x[:len(paper.u)], paper.u).max() > 1.0


@pytest.mark.slow
def test_ridge_path_on_the_truth_model_keeps_h_min_with_exact_constraints():
    """The whole ridge path (185 m of relief) on the truth model, terrain-safe design, exact
    constraints: the minimum clearance above the true DEM stays >= h_min - 1 m (a full flight, the
    slowest test of this file: about 1-2.5 min on 2 cores)."""
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    cfg = _exact(load_config(["config/ridge_path.yaml", "config/truth_model.yaml"]))
    assert cfg.guidance.floor_enabled and cfg.sim.model == "longitudinal"
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    log = run_closed_loop(cfg, fit.model, floor=floor_for_fit(fit, cfg.terrain))
    m = metrics_for_run(log, fit, cfg)
    assert log.reached_end and m["solver_failures"] == 0
    assert m["min_clearance_m"] >= cfg.guidance.min_clearance_m - 1.0, m["min_clearance_m"]
    # The guidance's own thrusts at the logged state stay within the limits (to the solver tolerance;
    # the logged state is the one it was given: no noise here).
    lim = ExactThrustLimits(cfg.vehicle, cfg.aero)
    assert lim.excess(log.x[:len(log.u)], log.u).max() <= TOL_N


def test_truth_table_command_on_short_paths(tmp_path):
    from tfnmpc_ros.app.truth_table import COLUMNS, main

    assert main(["--jobs", "2", "--paths", "default", "--sims", "point_mass", "truth_windy", "--end-m", "80",
                 "--out", str(tmp_path)]) == 0
    import json

    rows = json.loads((tmp_path / "truth_table.json").read_text())
    assert len(rows) == 2 * 2 * 2 and not any(r["error"] for r in rows)
    assert {(r["sim"], r["design"], r["constraints"]) for r in rows} == {
        (s, d, c) for s in ("point_mass", "truth_windy") for d in ("paper", "terrain_safe")
        for c in ("paper", "exact")}
    for r in rows:
        assert r["reached_end"] and r["min_clearance_m"] > 0
        assert math.isnan(r["theta_deviation_max_deg"]) != r["sim"].startswith("truth")
        if r["constraints"] == "exact" and r["sim"] != "truth_windy":
            assert r["thrust_outside_fraction"] == 0.0   # (noise: the logged state is not the one seen)
        if r["sim"] == "point_mass":  # every tick flies its own solve, in either constraint set
            assert r["fallback_ticks"] == 0 and r["ticks_adjusted"] == 0, r
    text = (tmp_path / "truth_table.md").read_text()
    assert text.count("\n") == 2 + len(rows) and all(c[1] in text for c in COLUMNS)
    assert (tmp_path / "fig_default_altitude.png").stat().st_size > 10_000
    assert (tmp_path / "fig_clearance.png").stat().st_size > 10_000


def test_bound_metrics_measure_the_constrained_inputs():
    from tfnmpc_ros.core.mission.metrics import constrained_inputs

    x = np.array([[0.0, 300.0, 25.0, 0.0], [2.5, 300.0, 25.0, 0.0]])
    u = np.zeros((1, 2))
    b = constrained_inputs(Config(), x, u)
    assert np.array_equal(b.values, u) and np.array_equal((b.lo, b.hi), input_bounds(VehicleParams()))
    assert b.names == ("u1", "u2")
    b = constrained_inputs(_exact(Config()), x, u)
    lim = ExactThrustLimits(VehicleParams())
    # no record of the commanded thrusts: reconstructed at the logged state. Level trim at V_bar: the
    # calibrated trim thrusts, not eq (24)-(25)'s 22.9 N and 10.847 N
    np.testing.assert_allclose(b.values[0], [lim.airframe.rear_thrust_trim, lim.airframe.front_thrust_trim],
                               rtol=1e-12)
    assert np.array_equal(b.lo, lim.T_lo) and np.array_equal(b.hi, lim.T_hi)
    assert not math.isclose(b.values[0, 1], 10.847, abs_tol=0.5)
    assert b.names == ("T_R", "T_F") and b.source == "reconstructed"
    # the thrusts recorded where the command was made are what is measured
    b = constrained_inputs(_exact(Config()), x, u, thrust=np.array([[30.0, 20.0]]))
    assert np.array_equal(b.values, [[30.0, 20.0]]) and b.source == "commanded"
