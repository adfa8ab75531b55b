"""Longitudinal truth model (core/vehicle/aero.py, core/vehicle/longitudinal.py, core/vehicle/wind.py)."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import fsolve
from synthetic import GENTLE

from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.params import AeroParams, Config, ConfigError, TruthParams, VehicleParams, load_config
from tfnmpc_ros.core.vehicle.aero import (
    calibrate,
    exact_thrust_function,
    exact_thrusts,
    exact_thrusts_numeric,
    thrusts_from_pseudo_controls,
)
from tfnmpc_ros.core.vehicle.longitudinal import LongitudinalModel
from tfnmpc_ros.core.vehicle.point_mass import input_bounds
from tfnmpc_ros.core.vehicle.simulator import PointMassModel, Simulator, make_model
from tfnmpc_ros.core.vehicle.wind import DrydenField, low_altitude_turbulence


def _truth_config(base: Config | None = None, **truth) -> Config:
    cfg = base or Config()
    return cfg.replace(sim=dataclasses.replace(cfg.sim, model="longitudinal"),
                       truth=dataclasses.replace(cfg.truth, **truth))


LEVEL = np.array([0.0, 300.0, 25.0, 0.0])


def test_calibration_reproduces_table1_trim_exactly():
    v = VehicleParams()
    af = calibrate(v, AeroParams())
    D, L, M = af.forces(v.nominal_speed_mps, af.alpha_trim, 0.0, af.elevator_trim)
    assert D == pytest.approx(22.9, abs=1e-9) and L == pytest.approx(172.6, abs=1e-9)
    assert abs(M) < 1e-9
    # The model's full derivative vanishes at the documented trim (all 10 states).
    m = LongitudinalModel(Config())
    x = m.initial_state(LEVEL)
    assert x[3] == pytest.approx(af.theta_trim) and x[6] == pytest.approx(af.elevator_trim)
    xd = m.derivative(x, np.zeros(2))
    np.testing.assert_allclose(np.delete(xd, 4), 0.0, atol=1e-9)
    assert xd[4] == pytest.approx(25.0)
    # A generic root finder on eq (1)-(3) from a rough guess lands on the same trim.
    def residual(z):
        alpha, de, T_R, T_F = z
        xx = x.copy()
        xx[3], xx[6], xx[7], xx[8] = alpha, de, T_R, T_F
        d = m.derivative(xx, np.zeros(2))
        D_, L_, _ = af.forces(25.0, alpha, 0.0, de)
        return [d[0], d[1], d[2], L_ - 172.6]
    z = fsolve(residual, [0.0, 0.0, 20.0, 5.0], xtol=1e-13)
    np.testing.assert_allclose(z, [af.alpha_trim, af.elevator_trim, af.rear_thrust_trim,
                                   af.front_thrust_trim], atol=1e-8)
    # Another Table 1 gives another (still exact) calibration.
    v2 = dataclasses.replace(v, nominal_lift_n=160.0, nominal_drag_n=25.0)
    af2 = calibrate(v2, AeroParams())
    D2, L2, _ = af2.forces(25.0, af2.alpha_trim, 0.0, af2.elevator_trim)
    assert (D2, L2) == (pytest.approx(25.0), pytest.approx(160.0)) and af2.alpha_trim < af.alpha_trim


def test_elevator_is_an_aft_tail_and_calibration_stays_exact():
    """delta_e + = trailing edge down = nose down: on the aft tail it adds lift and pitches the nose
    down (C_Lde > 0, C_mde < 0); the calibration still hits Table 1's trim for either sign."""
    a = AeroParams()
    assert a.lift_elevator_per_rad > 0 > a.moment_elevator_per_rad
    v = VehicleParams()
    af = calibrate(v, a)
    D0, L0, M0 = af.forces(25.0, af.alpha_trim, 0.0, 0.0)
    D1, L1, M1 = af.forces(25.0, af.alpha_trim, 0.0, math.radians(1.0))
    assert L1 > L0 and M1 < M0                  # more tail lift, nose down
    # the tail lift acts -C_mde / C_Lde = 1.39 chords aft of the CG
    assert -(M1 - M0) / (L1 - L0) / a.mean_chord_m == pytest.approx(0.5 / 0.36, rel=1e-9)
    for sign in (1.0, -1.0):
        af_s = calibrate(v, dataclasses.replace(a, lift_elevator_per_rad=sign * 0.36))
        D, L, M = af_s.forces(v.nominal_speed_mps, af_s.alpha_trim, 0.0, af_s.elevator_trim)
        assert D == pytest.approx(22.9, abs=1e-9) and L == pytest.approx(172.6, abs=1e-9) and abs(M) < 1e-9
    # measured: alpha_bar 5.926 deg, delta_e_bar -7.183 deg (4.537 / -6.127 deg with the canard sign)
    assert math.degrees(af.alpha_trim) == pytest.approx(5.926, abs=2e-3)
    assert math.degrees(af.elevator_trim) == pytest.approx(-7.183, abs=2e-3)


def test_calibration_errors_name_the_parameter():
    with pytest.raises(ConfigError, match="aero.induced_drag_factor"):
        calibrate(VehicleParams(), AeroParams(induced_drag_factor=0.5))
    with pytest.raises(ConfigError, match="aero.moment_elevator_per_rad"):
        AeroParams(moment_elevator_per_rad=0.0)
    with pytest.raises(ConfigError, match="truth.rotor_time_constant_s"):
        TruthParams(rotor_time_constant_s=0.0)
    with pytest.raises(ConfigError, match="truth.turbulence_height_m"):
        TruthParams(turbulence_height_m=400.0)
    with pytest.raises(ConfigError, match="sim.model"):
        Config.from_flat({"sim.model": "six_dof"})
    cfg = Config.from_flat({"sim.model": "longitudinal", "truth.seed": 3, "aero.wing_area_m2": 0.8})
    assert isinstance(make_model(cfg), LongitudinalModel) and cfg.truth.seed == 3
    assert isinstance(make_model(Config()), PointMassModel)


def test_trim_holds_level_flight_60s():
    m = LongitudinalModel(Config())
    sim = Simulator(m, 0.1, 10)
    x0 = m.initial_state(LEVEL)
    x = x0
    worst_v = worst_h = 0.0
    for _ in range(600):
        x = sim.advance(x, np.zeros(2), 0.1)
        worst_v = max(worst_v, abs(x[0] - 25.0))
        worst_h = max(worst_h, abs(x[5] - 300.0))
    # Measured: 0.0 exactly for all three (the calibrated trim has |x'| <= 1e-9, test above, which could
    # move V by at most 6e-8 m/s and h by 2e-6 m in 60 s).
    assert worst_v < 1e-7 and worst_h < 5e-6
    assert x[4] == pytest.approx(1500.0, abs=5e-6)
    assert abs(x[3] - m.theta_hold) < 1e-9


def test_pitch_hold_rejects_an_attitude_upset():
    m = LongitudinalModel(Config())
    sim = Simulator(m, 0.1, 10)
    x = m.initial_state(LEVEL)
    x[3] += math.radians(2.0)
    errs = []
    for _ in range(30):
        x = sim.advance(x, np.zeros(2), 0.1)
        errs.append(abs(x[3] - m.theta_hold))
    assert errs[-1] < math.radians(0.01)        # measured 0.0029 deg after 3 s
    assert max(errs[10:]) < math.radians(0.3)   # settled within ~1 s: measured 0.141 deg from t = 1 s


def test_allocation_inverts_eq14_15_and_saturates():
    cfg = Config()
    m = LongitudinalModel(cfg)
    v = cfg.vehicle
    x = m.initial_state(np.array([0.0, 300.0, 24.0, 0.02]))
    af = m.airframe
    alpha = x[3] - x[1]
    D, L, _ = af.forces(x[0], alpha, x[2], x[6])
    for u in ([3.0, -2.0], [-10.0, 5.0], [0.0, 0.0]):
        T_R, T_F = m.thrust_command(x, u)
        # eq (14)-(15) forward reproduce u
        u1 = T_R * math.cos(alpha) - T_F * math.sin(alpha) - D - af.mg * math.sin(x[1])
        u2 = T_R * math.sin(alpha) + T_F * math.cos(alpha) + L - af.mg * math.cos(x[1])
        assert (u1, u2) == (pytest.approx(u[0], abs=1e-9), pytest.approx(u[1], abs=1e-9))
    tau = cfg.truth.rotor_time_constant_s
    for u, (want_R, want_F) in (([500.0, 500.0], (v.rear_thrust_max_n, v.front_thrust_max_n)),
                                ([-500.0, -500.0], (v.rear_thrust_min_n, v.front_thrust_min_n))):
        d = m.derivative(x, np.array(u))
        assert x[7] + tau * d[7] == pytest.approx(want_R)
        assert x[8] + tau * d[8] == pytest.approx(want_F)
    # First-order lag: after one time constant 63 % of a step (RK4, 10 substeps per 0.1 s).
    sim = Simulator(m, 0.1, 10)
    y = sim.advance(x, np.array([500.0, 0.0]), tau)
    frac = (y[7] - x[7]) / (v.rear_thrust_max_n - x[7])
    assert frac == pytest.approx(1.0 - math.exp(-1.0), abs=0.03)


def test_steady_headwind_airspeed_vs_ground_speed():
    m = LongitudinalModel(_truth_config(headwind_mps=5.0))
    sim = Simulator(m, 0.1, 10)
    x = sim.advance(m.initial_state(LEVEL), np.zeros(2), 10.0)
    x_g = m.guidance_state(x)
    # The guidance sees airspeed and the air-relative flight-path angle; p_x is inertial.
    assert x_g[2] == pytest.approx(25.0, abs=1e-9) and x_g[3] == pytest.approx(0.0, abs=1e-12)
    assert x_g[0] == pytest.approx(200.0, abs=1e-6) and x_g[1] == pytest.approx(300.0, abs=1e-9)
    assert m.extra_state(x)[6] == -5.0


def _short_flight(cfg, seconds=20.0):
    def controller(_t, x_g):
        # A simple altitude/speed hold, so that state noise changes the commands.
        h_r = float(GENTLE.h_t(x_g[0])) + 30.0
        return np.array([-20.0 * (x_g[2] - 25.0), 2.0 * (h_r - x_g[1]) - 300.0 * x_g[3]]), None

    cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, max_time_s=seconds))
    return run_closed_loop(cfg, GENTLE, controller=controller)


def test_same_seed_same_flight_other_seed_other_flight():
    windy = dict(turbulence_w20_mps=7.7, headwind_mps=3.0, noise_altitude_m=0.3, noise_speed_mps=0.1,
                 noise_flight_path_rad=0.002)
    a = _short_flight(_truth_config(seed=11, **windy))
    b = _short_flight(_truth_config(seed=11, **windy))
    c = _short_flight(_truth_config(seed=12, **windy))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.extra, b.extra)
    assert np.abs(a.x[:, 1] - c.x[:, 1]).max() > 0.01
    # Noise only on what the controller sees: the logged trajectory is the true state, and a
    # noise-free flight in the same air differs from the noisy one only through the commands.
    quiet = _short_flight(_truth_config(seed=11, turbulence_w20_mps=7.7, headwind_mps=3.0))
    assert np.abs(quiet.u - a.u).max() > 0.1
    m = LongitudinalModel(_truth_config(seed=11, **windy))
    x = m.initial_state(LEVEL)
    assert not np.array_equal(m.measured_state(x), m.guidance_state(x))


def test_dryden_statistics_match_documented_intensity():
    p = low_altitude_turbulence(7.72, 30.0)   # light turbulence (15 kt at 20 ft) at 30 m
    assert p["sigma_w"] == pytest.approx(0.772)
    assert p["L_w"] == 30.0 and p["L_u"] == pytest.approx(152.5, abs=0.5)
    assert p["sigma_u"] / p["sigma_w"] == pytest.approx(1.719, abs=0.005)
    f = DrydenField(p["sigma_u"], p["L_u"], p["sigma_w"], p["L_w"], 1.0, seed=5)
    u, w = f.samples(120_000)

    def corr(s, lag):
        s = s - s.mean()
        return float(np.mean(s[:-lag] * s[lag:]) / s.var())

    assert u.std() == pytest.approx(p["sigma_u"], rel=0.12)
    assert w.std() == pytest.approx(p["sigma_w"], rel=0.05)
    Lu, Lw = int(round(p["L_u"])), int(round(p["L_w"]))
    assert corr(u, Lu) == pytest.approx(math.exp(-1.0), abs=0.08)          # R_u(L_u) / sigma_u^2
    assert corr(w, Lw) == pytest.approx(0.5 * math.exp(-1.0), abs=0.04)    # R_w(L_w) / sigma_w^2
    assert corr(w, 2 * Lw) == pytest.approx(0.0, abs=0.04)
    # Evaluation between grid points interpolates, with the slope of the cell.
    ug, wg, du, dw = f.at(10.5)
    k = int(10.5 + 64)
    assert ug == pytest.approx(0.5 * (u[k] + u[k + 1])) and du == pytest.approx(u[k + 1] - u[k])


def test_exact_thrusts_casadi_agrees_with_numpy_and_root_finder():
    rng = np.random.default_rng(0)
    for aero in (AeroParams(), AeroParams(front_rotor_arm_m=0.1, induced_drag_factor=0.05)):
        af = calibrate(VehicleParams(), aero)
        F = exact_thrust_function(af)
        for _ in range(20):
            x = np.array([0.0, 0.0, rng.uniform(20.0, 32.0), rng.uniform(-0.3, 0.3)])
            u = rng.uniform([-22.9, -10.8], [52.1, 34.2])
            T_np = np.array(exact_thrusts(af, x, u, af.theta_trim), dtype=float)
            T_ca = np.array(F(x, u)).ravel()
            T_ref = exact_thrusts_numeric(af, x, u, af.theta_trim)
            np.testing.assert_allclose(T_ca, T_np, rtol=1e-12, atol=1e-9)
            np.testing.assert_allclose(T_np, T_ref, rtol=1e-9, atol=1e-7)
        # At trim with u = 0: the trim thrusts. With gamma != 0 the paper's eq (24)-(25) is off.
        T0 = exact_thrusts(af, np.array([0, 0, 25.0, 0.0]), np.zeros(2), af.theta_trim)
        np.testing.assert_allclose(T0, [af.rear_thrust_trim, af.front_thrust_trim], atol=1e-9)
    # Also on MX (what casadi.Opti variables are), e.g. one column of a multiple-shooting grid.
    import casadi

    X, U = casadi.MX.sym("X", 4, 3), casadi.MX.sym("U", 2, 3)
    G = casadi.Function("g", [X, U], [casadi.vertcat(*exact_thrusts(af, X[:, 1], U[:, 1], af.theta_trim))])
    x, u = np.array([0.0, 0.0, 24.0, 0.03]), np.array([2.0, 3.0])
    np.testing.assert_allclose(np.array(G(np.tile(x[:, None], 3), np.tile(u[:, None], 3))).ravel(),
                               exact_thrusts(af, x, u, af.theta_trim), rtol=1e-12)
    af = calibrate(VehicleParams(), AeroParams())
    T_climb = exact_thrusts(af, np.array([0, 0, 25.0, math.radians(3.0)]), np.zeros(2), af.theta_trim)
    assert T_climb[1] > 45.0   # holding a 3 deg climb at constant attitude needs more than T_F,max


def test_thrusts_from_pseudo_controls_is_a_rotation():
    T_R, T_F = thrusts_from_pseudo_controls(1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 0.0)
    assert math.hypot(T_R, T_F) == pytest.approx(math.hypot(1.0, 2.0))


@pytest.fixture(scope="module")
def paper_mission_on_truth():
    """The default mission, the paper's guidance (config/paper.yaml), flown on the truth model."""
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    cfg = _truth_config(load_config(["config/paper.yaml"]))
    fit = fit_from_params(cfg.terrain, cfg.base_dir)

    class Recording(LongitudinalModel):
        def measured_state(self, x):
            self.last_x = np.array(x)
            return super().measured_state(x)

    m = Recording(cfg)
    commanded = []

    from tfnmpc_ros.core.guidance.ocp import GuidanceOCP

    ocp = GuidanceOCP(cfg.vehicle, cfg.guidance)

    def controller(_t, x_g):
        sol = ocp.solve(x_g, fit.model)
        commanded.append(m.thrust_command(m.last_x, sol.u0))
        return sol.u0, sol

    log = run_closed_loop(cfg, fit.model, controller=controller, model=m)
    return cfg, m, log, np.array(commanded)


def test_attitude_hold_through_default_mission(paper_mission_on_truth):
    cfg, m, log, commanded = paper_mission_on_truth
    assert log.reached_end
    theta_dev = np.abs(log.extra[:, 0] - m.theta_hold)
    assert theta_dev.max() < math.radians(0.03), math.degrees(theta_dev.max())  # measured 0.0084 deg
    # The rotors never leave their limits (the allocation saturates) ...
    v = cfg.vehicle
    T_R, T_F = log.extra[:, 3], log.extra[:, 4]
    assert T_R.min() >= v.rear_thrust_min_n - 1e-9 and T_R.max() <= v.rear_thrust_max_n + 1e-9
    assert T_F.min() >= v.front_thrust_min_n - 1e-9 and T_F.max() <= v.front_thrust_max_n + 1e-9
    # ... although commands within the paper's bounds (eq 26-27) ask for thrusts outside them.
    lo, hi = input_bounds(v)
    assert (log.u >= lo - 1e-8).all() and (log.u <= hi + 1e-8).all()
    excess = np.maximum.reduce([commanded[:, 0] - v.rear_thrust_max_n, v.rear_thrust_min_n - commanded[:, 0],
                                commanded[:, 1] - v.front_thrust_max_n, v.front_thrust_min_n - commanded[:, 1]])
    assert excess.max() > 15.0, excess.max()  # measured 33.7 N above a limit
    # So a rotor sits on a limit for most of the mission: measured 0.696 of the ticks, in a few
    # stretches; the tolerance (0.027 of the ticks) lets each stretch's ends move by a few ticks.
    from tfnmpc_ros.core.mission.metrics import truth_metrics

    saturated = truth_metrics(log, cfg)["thrust_saturated_fraction"]
    assert saturated == pytest.approx(0.696, abs=0.027), saturated


def test_run_csv_and_metrics_carry_the_truth_states(tmp_path):
    from tfnmpc_ros.app.cli import CSV_COLUMNS, TRUTH_COLUMNS, write_run_csv
    from tfnmpc_ros.core.mission.metrics import truth_metrics

    cfg = _truth_config()
    log = _short_flight(cfg, seconds=3.0)
    assert log.extra.shape == (len(log.t), len(TRUTH_COLUMNS))
    n = len(log.t)
    write_run_csv(tmp_path / "run.csv", log, np.zeros(n), np.zeros(n), np.zeros((n - 1, 2)))
    rows = (tmp_path / "run.csv").read_text().splitlines()
    assert rows[0].split(",") == CSV_COLUMNS + TRUTH_COLUMNS and len(rows) == n + 1
    assert float(rows[1].split(",")[len(CSV_COLUMNS)]) == pytest.approx(LongitudinalModel(cfg).theta_hold)
    m = truth_metrics(log, cfg)
    # Near trim in still air: measured 2.2e-5 deg off theta_hold, and no rotor on a limit (the closest
    # stays 8.7 N inside), so the saturated share is exactly 0.
    assert m["theta_deviation_max_deg"] < 1e-4, m["theta_deviation_max_deg"]
    assert m["thrust_saturated_fraction"] == 0.0, m["thrust_saturated_fraction"]
    theta_hold = LongitudinalModel(cfg).theta_hold
    assert m["theta_deviation_max_deg"] == pytest.approx(np.degrees(np.abs(log.extra[:, 0] - theta_hold).max()))


def test_steady_flight_path_range_at_constant_attitude():
    from tfnmpc_ros.core.vehicle.aero import attitude_hold_solution, steady_flight_path_range

    af = calibrate(VehicleParams(), AeroParams())
    lo, hi = steady_flight_path_range(af, 25.0)
    assert lo < 0.0 < hi
    assert math.degrees(hi - lo) < 3.0   # the lift change with alpha eats T_F's range
    T_lo = attitude_hold_solution(af, 25.0, lo, 0.0, 0.0, af.theta_trim)
    T_hi = attitude_hold_solution(af, 25.0, hi, 0.0, 0.0, af.theta_trim)
    assert T_lo[1] == pytest.approx(0.0, abs=1e-6) and T_hi[1] == pytest.approx(45.0, abs=1e-6)
    # Faster flight can only hold climbs, slower only descents.
    assert steady_flight_path_range(af, 30.0)[0] > 0.0 and steady_flight_path_range(af, 22.0)[1] < 0.0
    # measured (deg): [-0.52, +2.24] at 25 m/s, [-3.85, -0.21] at 22, [+2.90, +4.79] at 30 (aft tail)
    for V, want in ((22.0, (-3.85, -0.21)), (25.0, (-0.52, 2.24)), (30.0, (2.90, 4.79))):
        np.testing.assert_allclose(np.degrees(steady_flight_path_range(af, V)), want, atol=0.01)
    # The truth model really holds a steady climb inside the range (u = 0, 20 s).
    m = LongitudinalModel(Config())
    g = 0.5 * (lo + hi)
    x = Simulator(m, 0.1, 10).advance(m.initial_state(np.array([0.0, 300.0, 25.0, g])), np.zeros(2), 20.0)
    assert x[0] == pytest.approx(25.0, abs=1e-6) and x[1] == pytest.approx(g, abs=1e-8)


def test_shipped_truth_configs_load():
    cfg = load_config(["config/truth_model.yaml"])
    assert cfg.sim.model == "longitudinal" and cfg.truth == TruthParams()
    windy = load_config(["config/truth_model.yaml", "config/truth_windy.yaml"])
    m = make_model(windy)
    assert isinstance(m, LongitudinalModel) and m.wind.turbulence is not None and m.noise.enabled


def test_cli_run_model_option_selects_the_truth_model():
    from tfnmpc_ros.app.cli import _config, build_parser

    args = build_parser().parse_args(["run", "--model", "longitudinal", "--params", "config/paper.yaml"])
    assert _config(args).sim.model == "longitudinal"
    assert _config(build_parser().parse_args(["run"])).sim.model == "point_mass"
    with pytest.raises(SystemExit):
        build_parser().parse_args(["run", "--model", "six_dof"])


def test_alpha_feedforward_tightens_the_pitch_hold():
    devs = {}
    for ff in (True, False):
        cfg = _truth_config(alpha_feedforward=ff)
        cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, initial_altitude_offset_m=-15.0))  # climb
        log = _short_flight(cfg, seconds=15.0)
        devs[ff] = np.abs(log.extra[:, 0] - LongitudinalModel(cfg).theta_hold).max()
        assert np.ptp(log.x[:, 3]) > math.radians(1.0)   # the flight path really changed: measured 1.9 deg
    # Measured: 0.0158 deg with the feedforward, 0.131 deg without (ratio 0.12).
    assert devs[True] < math.radians(0.05) and devs[False] < math.radians(0.4), \
        {k: math.degrees(d) for k, d in devs.items()}
    assert devs[True] < 0.25 * devs[False]


def test_wind_gradient_terms_keep_newton_in_the_inertial_frame():
    """With a wind varying along p_x, the air-relative equations must still give m dv/dt = F for the
    inertial velocity v = V_T e(gamma) + W, F = thrust + aero + gravity written in inertial axes."""
    m = LongitudinalModel(Config())

    class Ramp:
        def at(self, x):
            return -3.0 + 0.02 * x, 0.5 - 0.01 * x, 0.02, -0.01

    m.wind = Ramp()
    x = m.initial_state(np.array([40.0, 300.0, 24.0, 0.05]))
    x[7], x[8], x[2] = 30.0, 20.0, 0.01
    d = m.derivative(x, np.array([2.0, -1.0]))
    V, g, th = x[0], x[1], x[3]
    e, n = np.array([math.cos(g), math.sin(g)]), np.array([-math.sin(g), math.cos(g)])
    W_dot = np.array([0.02, -0.01]) * d[4]
    v_dot = d[0] * e + V * d[1] * n + W_dot
    D, L, _ = m.airframe.forces(V, th - g, x[2], x[6])
    body_x = np.array([math.cos(th), math.sin(th)])
    body_up = np.array([-math.sin(th), math.cos(th)])
    F = x[7] * body_x + x[8] * body_up - D * e + L * n + np.array([0.0, -m.airframe.mg])
    np.testing.assert_allclose(m.vehicle.mass_kg * v_dot, F, atol=1e-9)
    np.testing.assert_allclose(d[4:6], V * e + np.array(Ramp().at(x[4])[:2]))
