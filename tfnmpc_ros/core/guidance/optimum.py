"""Whole-path optimum: the best any guidance could do with the same model, cost, limits and floor.

One NLP over the whole flight with the terrain fully known in advance (no receding horizon, no
preview limit). It is the yardstick of the terrain-safe guidance: a causal guidance cannot beat it.

Math names as in transcription.py. The grid is uniform, K intervals of dt = guidance.step_s, long enough to
reach the end of the path at V_min: K = ceil(L / (V_min dt)) + 1 (0.8 V_min with the exact input
constraints, exact_limits.py). The cost (eq 33, summed as in
eq 34) runs over every interval, the reference held beyond the end of the path as in the guidance;
the reported run stops at the first tick at or beyond L, like the closed loop. The floor is the whole
profile as one table (f_0 = 0). The penalties, bounds and slack are those of the guidance, so a
floor the vehicle cannot keep shows up as slack, not as an infeasible problem.
"""

from __future__ import annotations

import dataclasses
import math
import threading

import numpy as np

from ..params import Config
from ..vehicle.exact_limits import limits_for
from ..vehicle.point_mass import NU
from .model import prediction_inputs
from .ocp import BUILD_LOCK
from .solvers import IpoptSolver, SolverOptions
from .trajectory import RunLog, initial_guidance_state
from .transcription import Transcription, reference_altitude, weight_fields

_BUILT: dict = {}  # (problem key) -> (Transcription, nlpsol): a re-plan of the same path builds nothing
_BUILT_MAX = 4
# One solve at a time on a built solver: its buffers are shared (a plan in a guidance's background
# thread and another in the foreground would overwrite each other's).
_SOLVE_LOCK = threading.Lock()


def _built(config: Config, dt: float, K: int, nc: int, nf: int, tol: float, max_iterations: int,
           watch: bool = False, excess: bool = False):
    """The NLP and its IPOPT solver, built once per problem shape and settings. h_c, h_min, the
    weights, the terrain, the floor and x0 are parameters, so they are not part of the key."""
    # h_c, h_min and the cost weights are NLP parameters: not part of the problem's shape
    g = dataclasses.replace(config.guidance, clearance_m=1.0, min_clearance_m=0.0,
                            **{name: 1.0 for name in weight_fields(True, pitch_excess=True)})
    key = (config.vehicle, g, config.aero, config.truth.pitch_offset_rad, dt, K, nc, nf, tol, max_iterations, watch,
           excess)
    with BUILD_LOCK:  # CasADi construction is not thread-safe (ocp.py)
        if key not in _BUILT:
            limits = limits_for(config.vehicle, g, config.aero, config.truth.pitch_offset_rad)
            inputs = prediction_inputs(config.vehicle, g, config.aero, config.truth.pitch_offset_rad)
            tr = Transcription(config.vehicle, g, [dt] * K, nc, nf, limits, inputs=inputs, pitch_excess=excess)
            solver = IpoptSolver(tr.nlp, tr.lbw, tr.ubw, tr.lbg, tr.ubg,
                                 SolverOptions(tolerance=tol, max_iterations=max_iterations, ipopt_warm_start=False),
                                 watch=watch)
            while len(_BUILT) >= _BUILT_MAX:
                _BUILT.pop(next(iter(_BUILT)))
            _BUILT[key] = (tr, solver)
        return _BUILT[key]


def _initial_states(config: Config, t: np.ndarray, x0: np.ndarray, L: float, c: np.ndarray, floor,
                    guess: RunLog | None) -> np.ndarray:
    """The states of the initial guess on the grid times `t`: flying V_bar on the reference lifted onto the
    floor, or a previous flight of the same path (`guess`, continued at its last speed on the reference)."""
    g = config.guidance
    if guess is None:
        p_x = x0[0] + config.vehicle.nominal_speed_mps * t
        V = np.full(t.size, config.vehicle.nominal_speed_mps)
    else:
        tg, xg = np.asarray(guess.t, dtype=float), np.asarray(guess.x, dtype=float)
        beyond = np.maximum(t - tg[-1], 0.0)
        p_x = np.interp(t, tg, xg[:, 0]) + xg[-1, 2] * beyond
        V = np.interp(t, tg, xg[:, 2])
    h = reference_altitude(p_x, L, g.clearance_m, c)
    if floor is not None:
        h = np.maximum(h, floor.at(p_x) + g.min_clearance_m)
    if guess is not None:
        h = np.where(t <= tg[-1], np.interp(t, tg, xg[:, 1]), h)
    return np.column_stack([p_x, h, V, np.gradient(h, p_x)])


def whole_path_optimum(config: Config, terrain, floor=None, x0=None, max_iterations: int = 3000,
                       step_s: float | None = None, tol: float = 1e-8,
                       on_iteration=None, escape_band_rad: float | None = None,
                       guess: RunLog | None = None) -> tuple[RunLog, float]:
    """Solve the whole flight offline: (RunLog like `run_closed_loop`, solver wall time in s).

    `step_s` (default guidance.step_s) is the interval of the grid; the path plan (plan.py) uses a
    coarse one. `on_iteration(iteration, objective)` is called at each IPOPT iterate (progress).
    The optimum keeps to the pitch band guidance.pitch_band_rad; with `escape_band_rad` (the envelope
    model) the pitch is free within that wider band, and |dtheta| beyond the pitch band costs
    guidance.plan_pitch_excess_weight per rad (L1): the escape plan, which leaves the band only where
    the floor needs it and only as far (plan.py). `guess`, a previous flight of the path (another
    optimum's log), is the initial guess instead of the reference lifted onto the floor."""
    band = config.guidance.pitch_band_rad
    excess = escape_band_rad is not None
    # The escape is a closed-loop decision: the optimum (and the path plan) keep to their band.
    config = config.replace(guidance=dataclasses.replace(
        config.guidance, escape=False, pitch_band_rad=float(escape_band_rad) if excess else band))
    g = config.guidance
    dt = g.step_s if step_s is None else float(step_s)
    L = float(terrain.length_m)
    # With the exact thrust limits the vehicle may trade the (soft) V_min for altitude on climbs; the
    # grid then also covers a flight at 0.8 V_min.
    V_grid = config.vehicle.min_speed_mps * (0.8 if g.input_constraints == "exact" or g.model == "envelope"
                                             else 1.0)
    K = int(math.ceil(L / (V_grid * dt))) + 1
    c = np.asarray(terrain.coefficients, dtype=float)
    use_floor = g.floor_enabled and floor is not None
    if g.floor_enabled and floor is None:
        raise ValueError("the whole-path optimum with guidance.floor_enabled needs the floor profile")
    nf = floor.values.size if use_floor else 0
    tr, solver = _built(config, dt, K, c.size, nf, tol, max_iterations, watch=on_iteration is not None,
                        excess=excess)
    x0 = initial_guidance_state(config, terrain) if x0 is None else np.asarray(x0, dtype=float)
    values = {"x0": x0, "L": L, "h_c": g.clearance_m, "c": c, **tr.weight_values(g)}
    if use_floor:
        values.update(f0=0.0, ds=floor.spacing_m, h_min=g.min_clearance_m, F=floor.values, G=np.zeros(nf))
    if tr.pitch:
        values["dtheta_prev"] = 0.0  # the flight starts at the held attitude
    if tr.excess:
        values["pitch_band_p"] = band
    p = tr.layout.pack(values)
    X = _initial_states(config, tr.t[1:], x0, L, c, floor if use_floor else None, guess)
    w0 = tr.join(tr.inputs.inputs_for(np.vstack([x0, X[:-1]]), np.zeros((K, NU))), X, np.zeros(K), np.zeros(K))
    with _SOLVE_LOCK:
        if solver.watch is not None:
            solver.watch.start(on_iteration)
        try:
            res = solver.solve(w0, p)
        finally:
            if solver.watch is not None:
                solver.watch.start(None)
        V, Xs, _v, s = tr.split(res.x.copy())  # the solver's arrays are reused by the next (re-)plan
        U = tr.forces(x0, V, Xs)
        dtheta = V[:, NU].copy() if tr.pitch else None
        res = dataclasses.replace(res, x=None, lam_x=None, lam_g=None)
    X_all = np.vstack([x0, Xs])
    reached = np.flatnonzero(X_all[:, 0] >= L)
    end = int(reached[0]) if reached.size else K
    return RunLog(t=tr.t[:end + 1].copy(), x=X_all[:end + 1], u=U[:end].reshape(-1, NU),
                  solve_time_s=np.full(end, np.nan), iterations=np.full(end, res.iterations),
                  success=np.full(end, res.success), floor_slack_m=s[:end].copy(), status=[res.status] * end,
                  reached_end=bool(reached.size),
                  pitch_offset_rad=None if dtheta is None else dtheta[:end]), res.time_s
