"""Property-based tests (hypothesis) of the fit and the guidance.

Normal suite: a few hundred cases. Slow tier (TFNMPC_SLOW=1, README "Test tiers", run by .ci/run):
10 000 cases each, 3 000 for the guidance property (an NLP solve per case). Properties: only the
documented errors (TerrainError / DemError for the fit) are raised; the command the guidance flies
(core fallback.choose_command, what the node publishes) is, whatever the solver did, the one its
mode calls for (the solve, the previous plan or the safe command) and the mode the right one; the
clip into the input bounds is the nearest point of the box; the safe command is its documented law
clipped into its range and never pushes down below the climb angle.
"""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, target
from hypothesis import strategies as st
from synthetic import floor_of

from tfnmpc_ros.core.guidance.fallback import (
    SafeCommandSettings,
    choose_command,
    clip_to_bounds,
    safe_command,
    usable_solution,
)
from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.solvers import SolverOptions
from tfnmpc_ros.core.params import GuidanceParams, VehicleParams
from tfnmpc_ros.core.terrain.dem import Dem, DemError
from tfnmpc_ros.core.terrain.profile import TerrainError, TerrainModel, fit_terrain
from tfnmpc_ros.core.vehicle.point_mass import f_d, input_bounds

SLOW = os.environ.get("TFNMPC_SLOW", "") not in ("", "0")
# TFNMPC_PROPERTY_CASES=K sets every property's case count (e.g. to time a case); the tiers are below.
_CASES = os.environ.get("TFNMPC_PROPERTY_CASES", "")
FIT_CASES = int(_CASES or (10_000 if SLOW else 150))
GUIDANCE_CASES = int(_CASES or (3_000 if SLOW else 60))
SAFE_CASES = int(_CASES or (10_000 if SLOW else 500))
COMMON = dict(deadline=None, derandomize=not SLOW, suppress_health_check=[HealthCheck.too_slow])
pytestmark = pytest.mark.timeout(3600 if SLOW else 300)

finite = dict(allow_nan=False, allow_infinity=False)


@st.composite
def dems(draw):
    rows, cols = draw(st.integers(2, 40)), draw(st.integers(2, 40))
    step = draw(st.floats(1.0, 200.0, **finite))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    relief = draw(st.floats(0.0, 2000.0, **finite))
    z = draw(st.floats(-400.0, 4000.0, **finite)) + relief * rng.standard_normal((rows, cols)).cumsum(0).cumsum(1) \
        / max(rows * cols, 1)
    if draw(st.booleans()):  # a nodata patch
        i, j = rng.integers(0, rows), rng.integers(0, cols)
        z[i: i + draw(st.integers(1, 5)), j: j + draw(st.integers(1, 5))] = np.nan
    if draw(st.integers(0, 20)) == 0:
        z[:] = np.nan  # all nodata
    return Dem(elevation=z, x0=0.0, y0=0.0, dx=step, dy=-step, crs=None, geographic=False, source="random.npz")


@settings(max_examples=FIT_CASES, **COMMON)
@given(dem=dems(), data=st.data())
def test_fit_raises_only_documented_errors_and_gives_finite_models(dem, data):
    xmax, ymin = dem.dx * (dem.shape[1] - 1), dem.dy * (dem.shape[0] - 1)
    k = data.draw(st.integers(2, 5))
    # mostly inside the extent, sometimes outside
    xs = data.draw(st.lists(st.floats(-0.2 * xmax, 1.2 * xmax, **finite), min_size=k, max_size=k))
    ys = data.draw(st.lists(st.floats(1.2 * ymin, -0.2 * ymin, **finite), min_size=k, max_size=k))
    M, n = data.draw(st.integers(2, 80)), data.draw(st.integers(0, 40))
    waypoints = np.column_stack([xs, ys])
    try:
        fit = fit_terrain(dem, waypoints, M, n, check_spacing_m=data.draw(st.floats(0.5, 50.0, **finite)))
    except (TerrainError, DemError) as exc:
        assert str(exc).startswith("random.npz") or "terrain" in str(exc) or "path" in str(exc), str(exc)
        return
    c = fit.model.coefficients
    assert np.all(np.isfinite(c)) and c.size == n + 1
    assert np.isfinite(fit.rms_error_m) and fit.model.length_m > 0
    assert np.all(np.isfinite(fit.model.h_t(np.linspace(0, fit.model.length_m, 7))))


WEIGHT_SETS = [(0.01, 1.0, 0.0016, 0.0016), (0.1, 0.2, 0.01, 0.05), (0.0, 5.0, 0.0001, 0.0001)]
_OCPS = {}


def ocp_for(i):
    if i not in _OCPS:
        w = WEIGHT_SETS[i]
        g = GuidanceParams(weight_speed=w[0], weight_altitude=w[1], weight_u1=w[2], weight_u2=w[3],
                           max_iterations=60)
        _OCPS[i] = GuidanceOCP(VehicleParams(), g)
    return _OCPS[i]


FAULTS = ["none", "nan", "failed_status", "out_of_bounds", "exception"]


@settings(max_examples=GUIDANCE_CASES, **COMMON)
@given(w=st.integers(0, len(WEIGHT_SETS) - 1),
       c=st.lists(st.floats(-80.0, 80.0, **finite), min_size=1, max_size=12),
       base=st.floats(-100.0, 3000.0, **finite), L=st.floats(200.0, 20000.0, **finite),
       p_x=st.floats(-100.0, 21000.0, **finite), dh=st.floats(-200.0, 200.0, **finite),
       V=st.floats(5.0, 60.0, **finite), gamma=st.floats(-1.4, 1.4, **finite),
       h_c=st.floats(1.0, 200.0, **finite), fault=st.sampled_from(FAULTS),
       age=st.floats(0.0, 3.0, **finite), warm=st.booleans())
def test_guidance_flies_the_solve_the_plan_or_the_safe_command_whatever_the_solver_did(
        w, c, base, L, p_x, dh, V, gamma, h_c, fault, age, warm):
    """choose_command clips what it returns, so "inside the bounds" alone cannot fail. What is checked:
    the mode is the one the fault calls for, and the command is its source (this solve's u_0, the plan's
    input at its age, or the core safe command) up to round-off: the clip never moves it by more than
    1e-8 N, so a solve or plan outside the bounds cannot hide behind it. A converged solve also flies
    the u_0 its own prediction was made with: X_1 = f_d(X_0, u_0) to the solver's tolerance."""
    import dataclasses

    ocp = ocp_for(w)
    if not warm:
        ocp.reset()
    coeffs = np.array([base, *c])
    terrain = TerrainModel(length_m=L, coefficients=coeffs)
    h = float(terrain.h_t(np.clip(p_x, 0, L))) + h_c + dh
    x = np.array([p_x, h, V, gamma])
    # The series is the true terrain here; its floor is the terrain sampled every 5 m.
    sol = ocp.solve(x, terrain, clearance_m=h_c, floor=floor_of(terrain))  # the state is valid: no GuidanceError
    lo, hi = input_bounds(ocp.vehicle)
    if sol.success and not sol.status.endswith("rti"):
        # (A real-time iteration, status "...rti", is one QP step, not a converged solve: its nonlinear
        # defect is second order in the step, measured up to 2.3e-5 m; converged solves only here.)
        # The shooting defect of the first interval is a constraint of the NLP: it holds to the SQP's
        # primal tolerance tol_pr (1e-6; IPOPT's cold starts are tighter). Measured in targeted 10 000-case
        # runs (target() steers hypothesis towards larger defects): 7e-12 m at worst in one, up to 5e-8 in
        # another (warm starts depend on the order of the cases); 4e-12 in 300 uniformly drawn states.
        defect = float(np.max(np.abs(f_d(sol.X[0], sol.u0, ocp.vehicle, sol.t[1] - sol.t[0]) - sol.X[1])))
        target(defect, label="shooting defect of X_1")
        assert defect <= SolverOptions().sqp_tolerance, (defect, sol.status)
    plan = sol if sol.success else None
    if fault == "nan":
        sol = dataclasses.replace(sol, u0=np.full(2, np.nan))
    elif fault == "failed_status":
        sol = dataclasses.replace(sol, success=False, status="Infeasible_Problem_Detected")
    elif fault == "out_of_bounds":
        sol = dataclasses.replace(sol, u0=sol.u0 + np.array([1e3, -1e3]))
    why = "solver raised RuntimeError" if fault == "exception" else usable_solution(sol, ocp.vehicle)
    u, mode = choose_command(sol, why, plan, age, x, ocp.vehicle, ocp.dt)
    # The expected mode and source, from the documented rules (fallback.py): a good solve; else the
    # plan while age < min(t_N, N dt), zero-order hold on its grid; else the safe command.
    if fault == "none" and sol.success:
        want, source = "nmpc", sol.u0
    elif plan is not None and age < min(plan.t[-1], len(plan.U) * ocp.dt) - 1e-9:
        want, source = "plan", plan.U[int(np.sum(plan.t[1:-1] <= age + 1e-9))]
    else:
        want, source = "safe", safe_command(x, ocp.vehicle).u
    assert mode == want, (mode, want, fault, sol.status, age)
    assert np.all(np.isfinite(u)) and np.all(u >= lo) and np.all(u <= hi)
    assert np.all(np.abs(u - source) <= 1e-8), (mode, u, source)


@st.composite
def vehicles(draw):
    m = draw(st.floats(1.0, 100.0, **finite))
    V = draw(st.floats(5.0, 60.0, **finite))
    rlo = draw(st.floats(-50.0, 50.0, **finite))
    flo = draw(st.floats(-50.0, 200.0, **finite))
    return VehicleParams(mass_kg=m, nominal_speed_mps=V, min_speed_mps=V * draw(st.floats(0.3, 1.0)),
                         max_speed_mps=V * draw(st.floats(1.01, 2.0)),
                         nominal_drag_n=draw(st.floats(0.0, 60.0, **finite)),
                         nominal_lift_n=draw(st.floats(0.0, 1500.0, **finite)),
                         rear_thrust_min_n=rlo, rear_thrust_max_n=rlo + draw(st.floats(1.0, 300.0, **finite)),
                         front_thrust_min_n=flo, front_thrust_max_n=flo + draw(st.floats(1.0, 600.0, **finite)))


@settings(max_examples=SAFE_CASES, **COMMON)
@given(v=vehicles(), u=st.lists(st.floats(-1e4, 1e4, **finite), min_size=2, max_size=2))
def test_clip_to_bounds_is_the_nearest_point_of_the_input_box(v, u):
    lo, hi = input_bounds(v)
    got = clip_to_bounds(u, v)
    for i in range(2):
        want = lo[i] if u[i] < lo[i] else hi[i] if u[i] > hi[i] else u[i]
        assert got[i] == want, (i, u, lo, hi, got)


@settings(max_examples=SAFE_CASES, **COMMON)
@given(v=vehicles(), p_x=st.floats(-1e4, 1e5, **finite), h=st.floats(-500.0, 5000.0, **finite),
       V=st.floats(0.5, 100.0, **finite), gamma=st.floats(-1.5, 1.5, **finite),
       floor=st.one_of(st.none(), st.tuples(st.floats(-500.0, 5000.0, **finite), st.floats(-0.5, 0.5, **finite))))
def test_safe_command_is_bounded_and_never_pushes_down_below_the_climb_angle(v, p_x, h, V, gamma, floor):
    fn = None if floor is None else (lambda p, a=floor[0], s=floor[1]: a + s * (np.asarray(p) - p_x))
    cmd = safe_command([p_x, h, V, gamma], v, fn)
    lo, hi = input_bounds(v)
    s = SafeCommandSettings()
    assert s.climb_rad <= cmd.gamma_target_rad <= s.max_climb_rad
    if floor is None:
        assert cmd.floor_clear and cmd.gamma_target_rad == s.climb_rad
    # The documented law (fallback.py), then the clip: each input is the law's value where that is inside
    # its range, else the end of the range on the law's side; below gamma_c the range of u2 starts at 0.
    law = [v.mass_kg * (v.nominal_speed_mps - V) / s.speed_tau_s,
           v.mass_kg * V * (cmd.gamma_target_rad - gamma) / s.gamma_tau_s if cmd.floor_clear else hi[1]]
    u2_lo = lo[1] if gamma > cmd.gamma_target_rad else max(lo[1], 0.0)
    for i, (a, b) in enumerate([(lo[0], hi[0]), (u2_lo, hi[1])]):
        want = min(max(law[i], a), b)  # with hi[1] < 0 the range of u2 is empty below gamma_c: hi[1] wins
        assert cmd.u[i] == pytest.approx(want, rel=1e-12, abs=1e-12), (i, cmd.u, law, a, b)
    if gamma < cmd.gamma_target_rad:  # below the climb angle the nose only goes up (as far as u2 can)
        assert cmd.u[1] >= min(0.0, hi[1])
