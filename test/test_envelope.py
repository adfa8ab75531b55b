"""The envelope prediction model (guidance.model = envelope) and the flyability verdict."""

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, fsolve
from synthetic import SeriesTerrain, floor_of, step_dem

from tfnmpc_ros.core.guidance.model import EnvelopeInputs
from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.params import load_config
from tfnmpc_ros.core.vehicle.exact_limits import ExactThrustLimits
from tfnmpc_ros.core.vehicle.longitudinal import LongitudinalModel

ROOT = Path(__file__).resolve().parents[1]
ENVELOPE = ["config/truth_model.yaml", "config/envelope.yaml"]


@pytest.fixture(scope="module")
def cfg():
    return load_config(ENVELOPE)


def _window(margin, span=0.3):
    """(lo, hi) of the gamma where margin(gamma) >= 0 (one interval inside +-span), rad."""
    grid = np.linspace(-span, span, 601)
    ok = np.array([margin(g) >= 0 for g in grid])
    i, j = int(np.argmax(ok)), len(ok) - 1 - int(np.argmax(ok[::-1]))
    return brentq(margin, grid[i - 1], grid[i], xtol=1e-12), brentq(margin, grid[j], grid[j + 1], xtol=1e-12)


def _box_margin(cfg, T_R, T_F):
    v = cfg.vehicle
    return min(T_R - v.rear_thrust_min_n, v.rear_thrust_max_n - T_R, T_F - v.front_thrust_min_n,
               v.front_thrust_max_n - T_F)


@pytest.mark.parametrize("V", [22.0, 25.0, 30.0])
def test_steady_window_equals_the_truth_models_equilibrium(cfg, V):
    """Steady flight (u = 0) at V with the attitude held: the gamma window of the envelope model's own
    force map equals the one of the truth model's equilibrium (its derivative at rest, solved for the
    thrusts and the elevator independently) to 0.05 deg."""
    held = dataclasses.replace(cfg.guidance, escape=False)  # the inputs [T_R, T_F] alone
    model = EnvelopeInputs(cfg.vehicle, held, cfg.aero, cfg.truth.pitch_offset_rad)

    def envelope_margin(gamma):
        x = np.array([0.0, 0.0, V, gamma])
        T = fsolve(lambda T: model.forces(x, T), [20.0, 20.0], xtol=1e-10)
        return _box_margin(cfg, *T)

    truth = LongitudinalModel(cfg)

    def truth_margin(gamma):
        def rates(z):  # V_dot, gamma_dot, q_dot at rest with the actuators settled on (T_R, T_F, delta_e)
            T_R, T_F, d_e = z
            x = np.array([V, gamma, 0.0, truth.theta_hold, 0.0, 100.0, d_e, T_R, T_F, 0.0])
            d = truth.derivative(x, truth.thrust_command(x, np.zeros(2)))
            return [d[0], d[1] * V, d[2]]
        T_R, T_F, _ = fsolve(rates, [20.0, 20.0, truth.airframe.elevator_trim], xtol=1e-10)
        return _box_margin(cfg, T_R, T_F)

    lo, hi = _window(envelope_margin)
    lo_t, hi_t = _window(truth_margin)
    assert math.degrees(abs(lo - lo_t)) < 0.05 and math.degrees(abs(hi - hi_t)) < 0.05, \
        (math.degrees(lo), math.degrees(hi), math.degrees(lo_t), math.degrees(hi_t))
    if V == 25.0:  # the held-attitude window of the docs (docs/envelope.md): about -0.5 .. +2.2 deg
        assert -0.8 < math.degrees(lo) < -0.2 and 1.9 < math.degrees(hi) < 2.5


TERRAIN = SeriesTerrain(600.0, np.array([300.0, -4.0, 2.0]))


@pytest.mark.slow
def test_flown_thrusts_within_table_1_on_every_tick(cfg):
    """The command flown at each tick needs thrusts within Table 1's limits at that state (to 1e-9 N),
    and the truth model's rotors never saturate."""
    log = run_closed_loop(cfg, TERRAIN, end_m=400.0, floor=floor_of(TERRAIN))
    assert log.reached_end and bool(log.success.all())
    limits = ExactThrustLimits(cfg.vehicle, cfg.aero, cfg.truth.pitch_offset_rad)
    T = limits.thrusts(log.x[:len(log.u)], log.u)
    v = cfg.vehicle
    assert T[:, 0].min() >= v.rear_thrust_min_n - 1e-9 and T[:, 0].max() <= v.rear_thrust_max_n + 1e-9
    assert T[:, 1].min() >= v.front_thrust_min_n - 1e-9 and T[:, 1].max() <= v.front_thrust_max_n + 1e-9
    assert set(log.modes) == {"nmpc"} and not log.adjusted.any()


@pytest.mark.slow
def test_sqp_agrees_with_ipopt_on_20_states(cfg):
    """The envelope OCP on sqp (compiled) and on IPOPT: the same u0 to 1e-4 N from 20 states."""
    floor = floor_of(TERRAIN)
    ocps = {s: GuidanceOCP(cfg.vehicle, dataclasses.replace(cfg.guidance, solver=s, plan_enabled=False), cfg.aero,
                           cfg.truth.pitch_offset_rad) for s in ("ipopt", "sqp")}
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(20):
        p_x = rng.uniform(0.0, 400.0)
        x = np.array([p_x, TERRAIN.h_t(p_x) + 30.0 + rng.uniform(-5.0, 5.0), rng.uniform(22.5, 27.5),
                      rng.uniform(-0.02, 0.03)])
        sols = {s: ocp.solve(x, TERRAIN, floor=floor) for s, ocp in ocps.items()}
        assert all(sol.success for sol in sols.values()), [sol.status for sol in sols.values()]
        worst = max(worst, float(np.max(np.abs(sols["sqp"].u0 - sols["ipopt"].u0))))
        for ocp in ocps.values():
            ocp.reset()
    assert worst < 1e-4, worst


@pytest.mark.slow
def test_a_tick_where_qrqp_cycles_is_solved_by_the_first_pass_as_ipopt_solves_it():
    """A tick of the reversed ridge on the truth model with the attitude held, recorded as the sqp
    chain met it (test/data/degenerate_envelope_tick.npz: the guess, parameters and multipliers of
    the NLP). Thrusts on their box fix a speed whose soft limit is active too: a degenerate vertex.
    qrqp keeping every nonzero multiplier cycles there and fails; the envelope's qrqp (a smallest
    kept multiplier) solves it in the first pass, and so does the PIQP pass behind a cycling qrqp;
    both give IPOPT's thrusts u0 to 1e-4 N. The first pass takes full steps: with sqpmethod's line
    search (which shortens steps but never rejects one) the same pass needs more iterations. A QP
    stopped at its iteration limit still gives the pass a step: with 3 QP iterations it converges
    to the same u0."""
    from tfnmpc_ros.core.guidance.solvers import make_solver, options_from_guidance

    c = load_config(ENVELOPE + ["config/ridge_reversed_path.yaml"])
    guidance = dataclasses.replace(c.guidance, solver="sqp", escape=False)
    ocp = GuidanceOCP(c.vehicle, guidance, c.aero, c.truth.pitch_offset_rad)
    tick = np.load(ROOT / "test" / "data" / "degenerate_envelope_tick.npz")
    args = (tick["w0"], tick["p"], tick["lam_w0"], tick["lam_g0"])
    assert args[0].size == ocp.tr.lbw.size and args[1].size == ocp.tr.np_, "recorded tick of another OCP layout"
    res = ocp._backend.solve(*args)
    assert res.status == "Solve_Succeeded", res.status
    assert ocp._backend.robust_passes == 0 and ocp._backend.rescues == 0
    tr, nlp = ocp.tr, ocp._nlp_dict()
    def sqp(**o):
        return make_solver("sqp", nlp, tr.lbw, tr.ubw, tr.lbg, tr.ubg,
                                      options_from_guidance(guidance, ipopt_rescue=False, **o))
    assert not sqp(qp_min_multiplier=None, robust_qpsol=None).solve(*args).success
    shortened = sqp(exact_max_line_search=None, robust_qpsol=None).solve(*args)
    assert shortened.success and res.iterations < shortened.iterations, (res.iterations, shortened.iterations)
    short_qps = sqp(exact_qp_max_iterations=3, robust_qpsol=None).solve(*args)
    assert short_qps.status == "Solve_Succeeded", short_qps.status
    piqp = sqp(qp_min_multiplier=None)
    if "robust_qp" not in piqp.stage_names:
        pytest.skip("this CasADi build has no PIQP")
    behind = piqp.solve(*args)
    assert [s.name for s in behind.stages] == ["", "robust_qp"] and behind.success, behind.status
    assert piqp.robust_passes == 1 and behind.last.solver == "sqp_piqp"
    ref = make_solver("ipopt", nlp, tr.lbw, tr.ubw, tr.lbg, tr.ubg, options_from_guidance(guidance)).solve(*args)
    assert ref.success, ref.status
    for x in (res.x, behind.x, short_qps.x):
        assert np.abs(x[:2] - ref.x[:2]).max() < 1e-4, (x[:2], ref.x[:2])


def _wall_dem(path: Path) -> Path:
    """A projected DEM with a 160 m wall 400 m into an east-going path: no pitch clears it."""
    return step_dem(path, 160.0)


def _wall_params(tmp_path: Path) -> Path:
    dem = _wall_dem(tmp_path / "wall.npz")
    params = tmp_path / "wall.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n"
                      f"      dem_file: {dem}\n      waypoints: [300.0, 100.0, 1300.0, 100.0]\n"
                      "      vertical_datum: EPSG:5773\n")
    return params


def test_wall_is_unflyable_and_the_mission_refuses_it_before_takeoff(tmp_path):
    params = _wall_params(tmp_path)
    def run(*a):
        return subprocess.run([sys.executable, "-m", "tfnmpc_ros.app.cli", *a], cwd=tmp_path, text=True,
                                        capture_output=True, timeout=600)
    check = run("check", "--params", str(params))
    assert check.returncode == 1 and "path: UNFLYABLE" in check.stdout, check.stdout + check.stderr
    mission = run("mission", "--params-file", str(params), "--no-record", "--quiet", "--domain-id", "91")
    assert mission.returncode == 1, mission.stdout + mission.stderr
    assert "REFUSED before takeoff: path unflyable" in mission.stdout
    assert "[guidance]" not in mission.stdout and "[sim]" not in mission.stdout  # no node was started


def test_default_and_ridge_paths_are_flyable_and_the_reversed_ridge_is_not():
    from tfnmpc_ros.core.mission.verdict import FLYABLE, MARGINAL, verdict
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    levels = {}
    for name, files in (("default", []), ("ridge", ["config/ridge_path.yaml"]),
                        ("reversed", ["config/ridge_reversed_path.yaml"])):
        c = load_config(files)
        fit = fit_from_params(c.terrain, c.base_dir)
        levels[name] = verdict(c, fit, floor_for_fit(fit, c.terrain))
    assert levels["default"].level == FLYABLE and levels["ridge"].level == FLYABLE
    # measured 10.7 m: above h_min (10 m) but within the verdict's margin, where the truth model dips to 7 m
    assert levels["reversed"].level == MARGINAL, levels["reversed"].line()


def _step_flight(tmp_path: Path, escape: bool):
    """The envelope guidance on the truth model over a 65 m step: the held-attitude optimum keeps 1.3 m
    there (below h_min = 10 m), the free-pitch optimum 12 m (verdict ESCAPE)."""
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params
    from tfnmpc_ros.core.vehicle.simulator import make_model

    dem = step_dem(tmp_path / "step.npz", 65.0)
    c = load_config(ENVELOPE)
    c = c.replace(terrain=dataclasses.replace(c.terrain, dem_file=str(dem), waypoints=(300.0, 100.0, 1000.0, 100.0),
                                              vertical_datum="EPSG:5773"),
                  guidance=dataclasses.replace(c.guidance, escape=escape))
    fit = fit_from_params(c.terrain, c.base_dir)
    log = run_closed_loop(c, fit.model, model=make_model(c), floor=floor_for_fit(fit, c.terrain))
    return c, log, metrics_for_run(log, fit, c)


def test_escape_keeps_h_min_over_a_step_the_band_cannot_clear_and_comes_back(tmp_path):
    c, log, m = _step_flight(tmp_path, escape=True)
    g = c.guidance
    assert log.reached_end and m["solver_failures"] == 0
    esc = np.array([mode == "escape" for mode in log.modes])
    assert esc.sum() > 20, m                                   # measured 170 ticks: led by the escape plan
    last = np.flatnonzero(esc)[-1]
    assert last < len(esc) - 20                                # it ends after the step
    assert m["min_clearance_m"] >= g.min_clearance_m - 0.5, m  # measured 10.9 m
    d = np.abs(log.pitch_offset_rad)
    assert d.max() <= g.escape_pitch_rad + 1e-9 and d.max() > math.radians(4.0)  # measured 6.4 deg
    assert d[last + 30:].max() <= 1e-9                         # back at the held attitude
    # the truth model's attitude hold followed the reference through the 10 deg excursion (measured
    # 1.2 deg at most one tick after each command)
    theta = log.extra[:-1, 0]
    ref = LongitudinalModel(c).theta_hold + log.pitch_offset_rad
    assert np.max(np.abs(theta[1:] - ref[:-1])) < math.radians(3.0)
    _, _, held = _step_flight(tmp_path, escape=False)
    assert held["min_clearance_m"] < g.min_clearance_m - 5.0, held  # measured -6.6 m: the band alone cannot


def test_escape_does_not_trigger_on_the_default_path():
    c = load_config(ENVELOPE)
    c = c.replace(guidance=dataclasses.replace(c.guidance, escape=True))
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params
    from tfnmpc_ros.core.vehicle.simulator import make_model

    fit = fit_from_params(c.terrain, c.base_dir)
    log = run_closed_loop(c, fit.model, model=make_model(c), floor=floor_for_fit(fit, c.terrain))
    assert log.reached_end and set(log.modes) == {"nmpc"}
    assert not np.any(log.pitch_offset_rad)
