"""Solver back-ends of core/guidance/solvers.py on the stand-in terrain-safe NLP and today's OCP NLP.

Not timed. Problems use few terrain slots so the C code compiles in about a second; the cache
directory is per test session (tmp), so the user's cache is never touched.
"""

import warnings

import numpy as np
import pytest
from standin_nlp import paper_nlp, terrain_safe_nlp
from synthetic import GENTLE, ROUGH

import tfnmpc_ros.core.guidance.solvers as S
from tfnmpc_ros.core.params import ConfigError, GuidanceParams
from tfnmpc_ros.core.vehicle.point_mass import NU, f_d


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("solver_cache"))


@pytest.fixture(scope="module")
def standin():
    return terrain_safe_nlp(nc=8, floor_points=48)


def build(name, prob, cache, **opts):
    # The SQP mechanics are tested: cold calls run the SQP chain, not the IPOPT cold start.
    opts.setdefault("ipopt_cold_start", False)
    return S.make_solver(name, prob.nlp, prob.lbx, prob.ubx, prob.lbg, prob.ubg,
                         S.SolverOptions(cache_dir=cache, **opts))


def random_states(terrain, n, seed):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        px = rng.uniform(0, terrain.length_m - 400)
        out.append([px, float(terrain.h_t(px)) + 30 + rng.normal(0, 4.0), rng.uniform(23.0, 27.0),
                    rng.uniform(-0.06, 0.06)])
    return np.array(out)


def test_solver_names_match_params():
    assert set(GuidanceParams.SOLVERS) == set(S.SOLVER_NAMES)
    for name in S.SOLVER_NAMES:
        assert GuidanceParams(solver=name).solver == name
    with pytest.raises(ConfigError, match="guidance.solver"):
        GuidanceParams(solver="acados")
    with pytest.raises(ValueError, match="solver must be one of"):
        S.make_solver("nope", {}, [], [], [], [])


@pytest.mark.parametrize("which", ["standin", "paper"])
def test_converged_u0_matches_ipopt_on_20_random_states(which, standin, cache):
    prob = standin if which == "standin" else paper_nlp(guidance=GuidanceParams(max_terrain_order=7))
    ipopt, sqp = build("ipopt", prob, cache), build("sqp", prob, cache)
    rti = build("rti", prob, cache)
    assert sqp.compiled and rti.compiled
    terrain = ROUGH if which == "standin" else GENTLE
    worst = 0.0
    for i, x0 in enumerate(random_states(terrain, 20, seed=7)):
        p, w0 = prob.params(x0, terrain), prob.initial_guess(x0)
        ref = ipopt.solve(w0, p)
        assert ref.success, ref.status
        u_ref = ref.x[:NU].copy()
        res = sqp.solve(w0, p)
        assert res.success, (i, res.status)
        worst = max(worst, np.abs(res.x[:NU] - u_ref).max())
        rti.reset()  # cold start: the RTI safe start runs the full SQP
        res = rti.solve(w0, p)
        assert res.success and res.status.startswith("safe_start"), res.status
        worst = max(worst, np.abs(res.x[:NU] - u_ref).max())
    assert worst < 1e-4, worst


def test_closed_loop_same_as_ipopt(standin, cache):
    """Converged SQP flies IPOPT's closed loop; RTI stays within bounds and tracks within 10 %."""
    x0 = [300.0, float(ROUGH.h_t(300.0)) + 30.0, 25.0, 0.0]
    runs = {}
    for name in ("ipopt", "sqp", "rti"):
        X, U, out = standin.closed_loop(build(name, standin, cache), ROUGH, x0, 60)
        assert all(o[2] for o in out), [o[3] for o in out if not o[2]]
        err = X[:, 1] - (ROUGH.h_t(X[:, 0]) + 30.0)
        runs[name] = (U, float(np.sqrt(np.mean(err ** 2))))
    U_ref, rms_ref = runs["ipopt"]
    assert np.abs(runs["sqp"][0] - U_ref).max() < 1e-4
    assert abs(runs["sqp"][1] - rms_ref) <= 0.02 * rms_ref
    assert abs(runs["rti"][1] - rms_ref) <= 0.10 * rms_ref


def test_rti_terrain_change_mid_flight_stays_within_bounds(standin, cache):
    rti = build("rti", standin, cache)
    lo, hi = standin.lbx[:NU], standin.ubx[:NU]
    x = np.array([500.0, float(GENTLE.h_t(500.0)) + 30.0, 25.0, 0.0])
    w, lam = standin.initial_guess(x), (None, None)
    statuses = []
    for k in range(50):
        terrain = GENTLE if k < 20 else ROUGH
        if k == 20:
            rti.reset()  # what the guidance does on a new terrain model
        res = rti.solve(w, standin.params(x, terrain), *lam)
        statuses.append(res.status)
        assert res.success, (k, res.status)
        u = res.x[:NU].copy()
        assert np.all(u >= lo - 1e-8) and np.all(u <= hi + 1e-8), (k, u)
        assert np.all(res.x >= standin.lbx - 1e-8) and np.all(res.x <= standin.ubx + 1e-8)
        w = standin.shift(res.x, x)
        lam = standin.shift_multipliers(res.lam_x, res.lam_g)
        x = np.asarray(f_d(x, u, standin.vehicle, standin.dts[0])).reshape(-1)
    assert statuses[0].startswith("safe_start") and statuses[20].startswith("safe_start")
    accepted = [s.endswith("rti") and "safe_start" not in s for s in statuses]  # the RTI steps' own tick
    assert accepted[1]
    # Other safe starts only where the steps were judged failed (replaced in the same tick).
    assert all(a or "rti_failed:" in s for k, (a, s) in enumerate(zip(accepted, statuses)) if k not in (0, 20))
    assert sum(accepted) >= 0.8 * (len(statuses) - 2), statuses
    # The vehicle follows the new terrain: tracking error bounded after the switch.
    assert abs(x[1] - (float(ROUGH.h_t(x[0])) + 30.0)) < 30.0


def test_codegen_cache_rebuilds_on_config_change(tmp_path):
    prob = terrain_safe_nlp(N=4, nc=4, floor_points=8)
    a = build("sqp", prob, str(tmp_path))
    libs = sorted(tmp_path.glob("*.so"))
    assert a.compiled and libs == [a.library]
    mtime = a.library.stat().st_mtime_ns
    b = build("rti", prob, str(tmp_path))  # same problem and options: loaded, not rebuilt
    assert b.library == a.library and a.library.stat().st_mtime_ns == mtime
    changed = terrain_safe_nlp(guidance=GuidanceParams(horizon_steps=4, fine_steps=4,
                                                       weight_altitude=2.0), nc=4, floor_points=8)
    c = build("sqp", changed, str(tmp_path))
    assert c.compiled and c.library != a.library
    d = build("sqp", prob, str(tmp_path), cflags=("-O0", "-fPIC", "-shared"))  # option change
    assert d.library not in (a.library, c.library)
    assert len(list(tmp_path.glob("*.so"))) == 3


def test_interpreted_fallback_with_broken_compiler(tmp_path, monkeypatch, standin, cache):
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(S.codegen, "_warned", set())
    prob = terrain_safe_nlp(N=4, nc=4, floor_points=8)
    with pytest.warns(RuntimeWarning, match="interpreted") as record:
        sqp = build("sqp", prob, str(tmp_path / "c"))
        rti = build("rti", prob, str(tmp_path / "c"))
    assert len([w for w in record if issubclass(w.category, RuntimeWarning)]) == 1
    assert not sqp.compiled and not rti.compiled and not list((tmp_path / "c").glob("*.so"))
    monkeypatch.delenv("CC")
    ref = build("ipopt", prob, cache)
    x0 = [400.0, float(GENTLE.h_t(400.0)) + 33.0, 24.0, 0.01]
    w0, p = prob.initial_guess(x0), prob.params(x0, GENTLE)
    u_ref = ref.solve(w0, p).x[:NU].copy()
    for solver in (sqp, rti):
        res = solver.solve(w0, p)
        assert res.success, res.status
        np.testing.assert_allclose(res.x[:NU], u_ref, atol=1e-4, rtol=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        monkeypatch.setenv("PATH", str(tmp_path))  # no gcc on PATH either: still no second warning
        monkeypatch.setenv("CC", "gcc")
        build("sqp", terrain_safe_nlp(N=3, nc=4, floor_points=8), str(tmp_path / "d"))


def test_ipopt_multiplier_warm_start_is_explicit(standin, cache):
    """Without ipopt_warm_start the multipliers are dropped (IPOPT ignores them anyway); with it they
    are used and the answer is the same."""
    x0 = [800.0, float(GENTLE.h_t(800.0)) + 31.0, 25.5, 0.0]
    p, w0 = standin.params(x0, GENTLE), standin.initial_guess(x0)
    plain = build("ipopt", standin, cache, ipopt_warm_start=False)
    warm = build("ipopt", standin, cache)
    first = plain.solve(w0, p)
    x, lx, lg = first.x.copy(), first.lam_x.copy(), first.lam_g.copy()
    ignored = plain.solve(x, p, lx, lg)  # restarts the barrier: multipliers really are dropped
    n_ignored = ignored.iterations
    again = warm.solve(x, p, lx, lg)
    assert again.success and ignored.success
    assert again.iterations < n_ignored, (again.iterations, n_ignored)
    np.testing.assert_allclose(again.x[:NU], x[:NU], atol=1e-6)


def test_rti_failed_step_is_replaced_by_a_safe_start(standin, cache):
    """A step judged failed (here: any step, via a negative infeasibility limit) is replaced in the
    same call by the converged solve from the same guess."""
    rti = build("rti", standin, cache, rti_max_infeasibility=-1.0)
    x0 = np.array([900.0, float(ROUGH.h_t(900.0)) + 36.0, 24.0, 0.02])
    first = rti.solve(standin.initial_guess(x0), standin.params(x0, ROUGH))
    assert first.success and rti.safe_starts == 1
    w, lam = standin.shift(first.x, x0), standin.shift_multipliers(first.lam_x, first.lam_g)
    x1 = np.asarray(f_d(x0, first.x[:NU], standin.vehicle, standin.dts[0])).reshape(-1)
    res = rti.solve(w, standin.params(x1, ROUGH), *lam)
    assert res.success and "rti_failed:" in res.status and ";safe_start:" in res.status
    assert rti.safe_starts == 2
    ref = build("sqp", standin, cache).solve(w, standin.params(x1, ROUGH), *lam)
    np.testing.assert_allclose(res.x[:NU], ref.x[:NU], atol=1e-6)


def test_rti_step_output_g_is_at_the_new_iterate(standin, cache):
    """The RTI failure test reads nlpsol's g output: it must be g at the returned x."""
    import casadi as ca
    rti = build("rti", standin, cache)
    x0 = np.array([700.0, float(ROUGH.h_t(700.0)) + 28.0, 25.0, 0.0])
    p = standin.params(x0, ROUGH)
    first = rti.solve(standin.initial_guess(x0), p)
    w = first.x.copy() + 0.01
    res = rti.solve(w, p, first.lam_x.copy(), first.lam_g.copy())
    assert res.success and res.last.name == "" and res.status.endswith("rti"), res.status
    g = ca.Function("g", [standin.nlp["x"], standin.nlp["p"]], [standin.nlp["g"]])
    np.testing.assert_allclose(rti._step.res["g"], np.asarray(g(res.x, p)).ravel(), atol=1e-9)
    assert rti._infeasibility() < 1e-2


def test_a_robust_qp_solver_missing_from_casadi_warns_once_and_the_chain_still_solves(monkeypatch):
    """robust_qpsol names a CasADi conic plugin; a build without it must not break the guidance."""
    import casadi as ca

    monkeypatch.setattr(S.codegen, "_warned", set())
    x, p = ca.SX.sym("x", 2), ca.SX.sym("p")
    nlp = {"x": x, "p": p, "f": (x[0] - p) ** 2 + x[1] ** 2, "g": x[0] + x[1]}
    with pytest.warns(RuntimeWarning, match="'no_such_qp' is not in this CasADi build"):
        solver = S.SqpSolver(nlp, [-5, -5], [5, 5], [-1], [1],
                             S.SolverOptions(robust_qpsol="no_such_qp", codegen=False))
    res = solver.solve(np.zeros(2), [0.5])
    assert res.success and np.allclose(res.x, [0.5, 0.0], atol=1e-6)
    with_piqp = S.SqpSolver(nlp, [-5, -5], [5, 5], [-1], [1], S.SolverOptions(robust_qpsol="piqp", codegen=False))
    assert with_piqp.solve(np.zeros(2), [0.5]).success
