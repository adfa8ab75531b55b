"""The guidance's OCP at run time: built once (transcription.py), then every tick its parameters filled,
the warm start shifted, the back-end called (solvers/) and the solution read back.

Math names as in transcription.py. `GuidanceOCP.solve(x0, terrain, ...)` fills the parameter vector
by name (`parameters`: the state, the terrain model, the floor window, the plan's terminal target and
tube, the weights), shifts the previous solution by one command period as the initial guess, and
returns a `GuidanceSolution`: the command u0, the predicted trajectory and inputs, and what the
solver did (its stages, success, whether the tick budget cut it).
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from dataclasses import dataclass

import numpy as np

from ..params import AeroParams, GuidanceParams, VehicleParams
from ..params.solver import WORK_COSTS
from ..vehicle.exact_limits import ExactThrustLimits, limits_for
from ..vehicle.point_mass import NU, NX, f_d, input_bounds
from .input_set import input_set_for
from .model import prediction_inputs
from .solvers import make_solver, options_from_guidance
from .solvers.deadline import Deadline, WorkClock
from .transcription import Transcription, reference_altitude


class GuidanceError(ValueError):
    """Invalid input to the guidance solve (state, terrain model, floor)."""


@dataclass(frozen=True)
class GuidanceSolution:
    u0: np.ndarray          # (2,) command to apply now [u1, u2] in N
    U: np.ndarray           # (N, 2) optimal input sequence
    X: np.ndarray           # (N+1, 4) predicted states, X[0] is the measured state
    t: np.ndarray           # (N+1,) times of X relative to X[0], s
    h_r: np.ndarray         # (N+1,) reference altitude along the prediction
    h_min_along: np.ndarray  # (N+1,) h_floor + h_min along the prediction (-inf without a floor)
    floor_slack_max_m: float
    speed_slack_max_mps: float
    cost: float
    status: str             # what the solver did, for logs and bags (solvers/result.py), e.g. "Solve_Succeeded"
    success: bool
    iterations: int
    solve_time_s: float     # wall time of the solver call
    thrust: np.ndarray | None = None            # (N, 2) [T_R, T_F] of the envelope model (N)
    pitch_offset_rad: np.ndarray | None = None  # (N,) dtheta of the envelope model with a pitch band
    budget_cut: bool = False  # stopped at the tick budget: not a failure, out of time (solvers/result.py)
    work_s: float = math.nan  # the emulated work time of the solve, under an emulated budget (s)
    stages: tuple = ()        # solvers.StageResult of every stage the solver ran


TUBE_OFF_M = 1e6  # the tube's half-width without a plan: no predicted state reaches it

# CasADi's symbolic graphs are not thread-safe (unsynchronised reference counts, global state in
# Function construction): two threads building at once can crash the process (seen: the guidance node
# building a new solver in its background thread while another build ran). Every construction of a
# solver (GuidanceOCP, the whole-path NLP of optimum.py) holds this lock; evaluating built Functions
# does not need it.
BUILD_LOCK = threading.RLock()


class GuidanceOCP:
    """The NLP of eq (34) on the guidance grid, built once for given vehicle and guidance parameters."""

    def __init__(self, vehicle: VehicleParams, guidance: GuidanceParams, aero: AeroParams | None = None,
                 pitch_offset_rad: float = 0.0):
        """`aero` and `pitch_offset_rad` (truth.pitch_offset_rad) define the airframe and the held
        attitude of guidance.input_constraints = "exact"; the paper's constraints ignore them."""
        with BUILD_LOCK:
            self._build(vehicle, guidance, aero, pitch_offset_rad)

    def _build(self, vehicle, guidance, aero, pitch_offset_rad) -> None:
        self.vehicle = vehicle
        self.guidance = guidance
        self.dt = guidance.step_s
        self.nc = guidance.max_terrain_order + 1
        self.nf = guidance.floor_window_points if guidance.floor_enabled else 0
        self.inputs = prediction_inputs(vehicle, guidance, aero, pitch_offset_rad)
        envelope = self.inputs.kind == "envelope"
        # The thrust map at the held attitude: the exact rows of the point mass, or with the envelope
        # model (whose thrust box is exact by construction) the check and the /tfnmpc/thrust of u0.
        self.limits = (ExactThrustLimits(vehicle, aero, pitch_offset_rad) if envelope
                       else limits_for(vehicle, guidance, aero, pitch_offset_rad))
        # the constraint set on u this OCP has (the paper's box, the exact thrust rows or the envelope's
        # thrust box): what the fallback checks and makes the flown command exact by
        self.input_set = input_set_for(vehicle, guidance, self.limits)
        self.tr = tr = Transcription(vehicle, guidance, guidance.interval_lengths(), self.nc, self.nf,
                                     None if envelope else self.limits, guidance.plan_enabled, self.inputs)
        self.N, self.t = tr.N, tr.t
        self.u_lo, self.u_hi = input_bounds(vehicle)
        self.weight_values = tr.weight_values(guidance)  # {weight name: value} in the parameter vector

        # core/guidance/solvers/: IPOPT (the reference), converged SQP with code generation, or real-time
        # iteration; built once, called with numbers only.
        self._backend = make_solver(guidance.solver, self._nlp_dict(), tr.lbw, tr.ubw, tr.lbg,
                                    tr.ubg, options_from_guidance(guidance))
        self._shift = self._shift_operator()
        # dtheta flown now (envelope model with a pitch input): where the pitch-rate rows start; the
        # caller sets it after each tick (the flown offset, fallback.Decision.pitch_offset_rad)
        self.pitch_offset_flown = 0.0
        self.lbw, self.ubw = tr.lbw, tr.ubw
        self.pitch_band_rad = math.nan  # the box of the inputs until set_pitch_band narrows it
        self.stage_bands = None          # (N,) |dtheta_k| bound of each stage in the solver's bounds
        if tr.pitch:
            self.set_pitch_band(guidance.pitch_band_rad)
        self.reset()

    def set_pitch_band(self, band_rad: float) -> None:
        """|dtheta| <= band_rad from the next solve on (numbers only: the solver's bounds; the escape
        widens the band to guidance.escape_pitch_rad and narrows it back, core/guidance/escape.py). An
        escape plan opens the band further ahead where it leaves it (`solve`)."""
        if not self.tr.pitch:
            return
        # never narrower than the flown offset less one period's rate: the pitch-rate rows of the next
        # solve must be satisfiable (with room), so after an escape the offset comes back near the rate limit
        reach = abs(self.pitch_offset_flown) - 0.9 * self.guidance.pitch_rate_radps * self.dt
        self.pitch_band_rad = min(max(float(band_rad), reach), float(self.inputs.hi[NU]))
        self._set_stage_bands(np.full(self.N, self.pitch_band_rad))

    def _set_stage_bands(self, bands: np.ndarray) -> None:
        if self.stage_bands is not None and np.array_equal(bands, self.stage_bands):
            return
        self.lbw, self.ubw = self.tr.pitch_bounds(bands)
        self.stage_bands = self.ubw[np.arange(self.N) * self.tr.nv + NU].copy()
        self._backend.set_bounds(self.lbw, self.ubw)

    def _plan_bands(self, x0, guess, plan) -> None:
        """Where an escape plan leaves the band near a stage's downrange (from the guess), that stage's
        band opens to what the plan needs (plan.PlanProfile.pitch_band), on top of set_pitch_band's."""
        if not (self.tr.pitch and plan is not None and plan.success and plan.pitch_offset_rad is not None):
            return
        _V, X, _v, _s = self.tr.split(guess)
        p_x = np.concatenate([[x0[0]], X[:-1, 0]])  # v_k flies the interval from x_k
        g = self.guidance
        need = plan.pitch_band(p_x, g.pitch_band_rad, g.escape_plan_lead_m, g.escape_plan_margin_rad)
        self._set_stage_bands(np.maximum(need, self.pitch_band_rad))

    def _shift_operator(self):
        """The warm start's shift by one command period, made once: (S, beyond, idx) with
        X_new = S @ [x_0, X] (linear interpolation on the grid at t_k + dt_0), `beyond` the (k, dt) of
        times past t_N (propagated from x_N with the last input) and idx the input held at each k."""
        tr = self.tr
        t_new = tr.t[1:] + self.dt
        inside = t_new <= tr.t[-1] + 1e-12
        S = np.zeros((tr.N, tr.N + 1))
        for j in range(tr.N + 1):  # column j: the interpolant of the j-th unit vector
            S[inside, j] = np.interp(t_new[inside], tr.t, np.eye(tr.N + 1)[j])
        beyond = [(int(k), float(t_new[k] - tr.t[-1])) for k in np.flatnonzero(~inside)]
        idx = np.clip(np.searchsorted(tr.t, tr.t[:-1] + self.dt, side="right") - 1, 0, tr.N - 1)
        return S, beyond, idx

    def _nlp_dict(self) -> dict:
        return {**self.tr.nlp, "r": self.tr.residual, "f1": self.tr.penalty}

    def nlp_problem(self) -> dict:
        """The NLP {"x", "p", "f", "g", "r", "f1"} (SX; f = r'r + f1, r the least-squares residual, f1 the
        slack penalties) and its bounds."""
        tr = self.tr
        return {"nlp": self._nlp_dict(), "lbx": tr.lbw, "ubx": tr.ubw, "lbg": tr.lbg, "ubg": tr.ubg}

    def reset(self) -> None:
        """Forget the warm start (e.g. after a jump in state or terrain)."""
        self._w_prev = None
        self._x0_prev = None
        self._lam_prev = (None, None)
        self._backend.reset()

    def parameters(self, x0, length_m: float, clearance_m: float, coefficients, floor=None,
                   min_clearance_m: float | None = None, plan=None, ground=None) -> np.ndarray:
        """The parameter vector p of one solve, filled by name (transcription.py's layout). `ground`: the
        offset of the ground from the terrain model ahead (an object with `offset_at(p_x)` in m, e.g. a
        terrain estimate), added to h_r on the floor window; None: no offset."""
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        values = {"x0": x0, **self._terrain_values(x0, length_m, clearance_m, coefficients), **self.weight_values}
        h_min = self.guidance.min_clearance_m if min_clearance_m is None else float(min_clearance_m)
        if self.nf:
            values.update(self._floor_values(x0, floor, h_min))
            p_x = values["f0"] + floor.spacing_m * np.arange(self.nf)
            values["G"] = np.zeros(self.nf) if ground is None else ground.offset_at(p_x)
        if self.tr.pitch:
            values["dtheta_prev"] = self.pitch_offset_flown
        if self.tr.terminal:
            values.update(self._plan_values(x0, plan, floor, h_min))
        if self.tr.follow:
            values.update(self._follow_values(plan, values, floor, h_min))
        return self.tr.layout.pack(values)

    def _terrain_values(self, x0, length_m: float, clearance_m: float, coefficients) -> dict:
        """x0 checked; L, h_c and the series coefficients zero-padded to the OCP's slots."""
        c = np.asarray(coefficients, dtype=float).reshape(-1)
        if x0.shape != (NX,) or not np.all(np.isfinite(x0)):
            raise GuidanceError(f"state must be 4 finite values [p_x, h, V_T, gamma], got {x0.tolist()}")
        if x0[2] <= 0:
            raise GuidanceError(f"state V_T must be > 0 m/s, got {x0[2]}")
        if c.size > self.nc:
            raise GuidanceError(f"terrain model has {c.size} coefficients; the solver was built for at "
                                f"most {self.nc} (guidance.max_terrain_order = {self.nc - 1})")
        if c.size == 0 or not np.all(np.isfinite(c)):
            raise GuidanceError("terrain coefficients must be a non-empty finite vector")
        if not (math.isfinite(length_m) and length_m > 0):
            raise GuidanceError(f"terrain length L must be > 0 m, got {length_m}")
        if not math.isfinite(clearance_m):
            raise GuidanceError(f"clearance must be finite, got {clearance_m}")
        c_pad = np.zeros(self.nc)
        c_pad[: c.size] = c
        return {"L": length_m, "h_c": clearance_m, "c": c_pad}

    def _floor_values(self, x0, floor, h_min: float) -> dict:
        """The floor window from just behind x0 (floor.py) and h_min."""
        if floor is None:
            raise GuidanceError("the terrain-safe guidance (guidance.floor_enabled) needs the clearance "
                                "floor profile of the DEM along the path; none was given")
        if not (math.isfinite(h_min) and h_min >= 0):
            raise GuidanceError(f"minimum clearance h_min must be finite and >= 0, got {h_min}")
        f0, table = floor.window(float(x0[0]), self.nf)
        return {"f0": f0, "ds": floor.spacing_m, "h_min": h_min, "F": table}

    def _plan_values(self, x0, plan, floor, h_min: float) -> dict:
        """The terminal cost's weights, target and scales (transcription.py); without a converged plan
        W = 0: the cost is off."""
        g = self.guidance
        delta = [g.plan_scale_downrange_m, g.plan_scale_altitude_m, g.plan_scale_speed_mps,
                 g.plan_scale_flight_path_rad]
        if plan is None or not plan.success:
            return {"sqrt_W_T": np.zeros(NX), "x_T": np.zeros(NX), "delta_T": delta}
        W = [g.plan_weight_downrange, g.plan_weight_altitude, g.plan_weight_speed, g.plan_weight_flight_path]
        x_T = plan.target(float(x0[0]), float(self.tr.t[-1]))
        if self.nf:  # the target never below the floor: the terminal cost must not fight it
            x_T[1] = max(x_T[1], float(floor.at(x_T[0])) + h_min + g.plan_margin_m)
        return {"sqrt_W_T": np.sqrt(W), "x_T": x_T, "delta_T": delta}

    def _follow_values(self, plan, values: dict, floor, h_min: float) -> dict:
        """On the floor window's samples: H, the plan's altitude, never below the floor's h_min +
        plan_margin (neither the tube nor the stage reference may fight the floor); A, the stage
        reference's weight on H: 0 where |H - h_r| <= plan_follow_from_m (h_r is followed), rising to 1
        at plan_follow_full_m (the plan knows h_r cannot be followed there); the tube's half-width.
        Without a converged plan A = 0 and the tube is off (a half-width no state reaches)."""
        g, n = self.guidance, self.nf
        p_x = values["f0"] + floor.spacing_m * np.arange(n)
        if plan is None or not plan.success:
            return {"H_plan": np.zeros(n), "A_plan": np.zeros(n), **({"tube_m": TUBE_OFF_M} if self.tr.tube else {})}
        H = np.interp(p_x, plan.x[:, 0], plan.x[:, 1])
        H = np.maximum(H, floor.at(p_x) + h_min + g.plan_margin_m)
        h_r = reference_altitude(p_x, values["L"], values["h_c"], values["c"]) + values["G"]
        span = max(g.plan_follow_full_m - g.plan_follow_from_m, 1e-9)
        A = np.clip((np.abs(H - h_r) - g.plan_follow_from_m) / span, 0.0, 1.0)
        return {"H_plan": H, "A_plan": A, **({"tube_m": g.plan_tube_m} if self.tr.tube else {})}

    def _initial_guess(self, x0: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Previous solution shifted by one command period in time; cold start: coast at trim."""
        tr = self.tr
        if self._w_prev is None:
            U, X = tr.coast_guess(x0)
        else:
            U_prev, X_prev, _, _ = tr.split(self._w_prev)
            S, beyond, idx = self._shift
            X = S @ np.vstack([self._x0_prev, X_prev])
            u_last = tr.inputs.forces_along(X_prev[-1:], U_prev[-1:])[0]
            for k, dt_k in beyond:
                X[k] = np.asarray(f_d(X_prev[-1], u_last, self.vehicle, dt_k)).reshape(-1)
            U = U_prev[idx]
        v = np.maximum(self.vehicle.min_speed_mps - X[:, 2], 0.0)
        if tr.envelope:
            v = np.maximum(v, X[:, 2] - tr.v_max)
        s = sigma = np.zeros(tr.N)
        if self.nf:  # the slacks that make the guess feasible
            _href, hlow, gap = tr.along(p, tr.join(U, X, v, s))
            s = np.maximum(hlow - X[:, 1], 0.0)
            if tr.tube:
                sigma = np.maximum(gap, 0.0)
        return tr.join(U, X, v, s, sigma)

    def solve(self, x0, terrain, clearance_m: float | None = None, floor=None,
              min_clearance_m: float | None = None, plan=None, budget_s: float | None = None,
              ground=None, emulate: bool = False) -> GuidanceSolution:
        """Solve eq (34) from state x0 over `terrain` (any object with length_m and coefficients).

        `floor` is the clearance floor (floor.FloorProfile) of the path; required when the guidance
        was built with guidance.floor_enabled, ignored otherwise. `plan` (plan.PlanProfile) is the
        target of the terminal cost when guidance.plan_enabled; without one (or if its solve failed)
        that cost is off. `ground` (see `parameters`) shifts h_r ahead by the ground's offset from the
        terrain model. `budget_s` (s from this call, e.g. guidance.tick_budget_s; None: no time limit)
        stops the solver at that deadline (solvers/ "Tick budget"), of wall time, or with `emulate` of
        emulated work time (solvers/deadline.py WorkClock: reproducible on any machine): the solution then
        has budget_cut True and success False, and its iterate and multipliers stay the warm start of
        the next solve (the next tick continues from where this one stopped).
        """
        deadline = None if budget_s is None else (
            Deadline(budget_s, WorkClock(WORK_COSTS[self.guidance.model])) if emulate
            else Deadline(time.perf_counter() + budget_s))
        h_c = self.guidance.clearance_m if clearance_m is None else clearance_m
        p = self.parameters(x0, float(terrain.length_m), h_c, terrain.coefficients, floor, min_clearance_m,
                            plan, ground)
        x0 = self.tr.layout.view(p, "x0")
        tr = self.tr
        guess = self._initial_guess(x0, p)
        if tr.pitch:
            self._set_stage_bands(np.full(self.N, self.pitch_band_rad))
            self._plan_bands(x0, guess, plan)
        guess = np.clip(guess, self.lbw, self.ubw)  # the band may have narrowed
        # The previous multipliers, unshifted (a one-stage shift puts them at the wrong scale at the
        # fine/coarse junction of the grid; solvers/), warm start IPOPT and the SQP active set.
        res = self._backend.solve(guess, p, self._lam_prev[0], self._lam_prev[1], deadline)
        w = np.array(res.x, dtype=float)
        lam = (res.lam_x, res.lam_g)
        keep = res.success or res.budget_exceeded  # a cut solve's multipliers carry on next tick
        self._lam_prev = ((lam[0].copy(), lam[1].copy()) if keep and all(np.isfinite(v).all() for v in lam)
                          else (None, None))
        # IPOPT keeps iterates inside bounds up to round-off; make it exact for consumers.
        w = np.clip(w, self.lbw, self.ubw)
        if tr.limits is not None and np.all(np.isfinite(w)):
            # the thrust constraints hold to the solver tolerance; make u_0's exact
            w[:NU] = self.limits.project(x0, w[:NU])
        if np.all(np.isfinite(w)):
            self._w_prev, self._x0_prev = w, x0.copy()
        else:
            self.reset()
        sol = self._solution(w, x0, p, res)
        if deadline is not None and deadline.clock is not None:
            sol = dataclasses.replace(sol, work_s=deadline.clock.now())
        return sol

    def _solution(self, w, x0, p, res) -> GuidanceSolution:
        """The solution of iterate w from x0 with parameters p; `res` the back-end's SolveResult."""
        tr = self.tr
        V, X, v, s = tr.split(w)
        U = tr.forces(x0, V, X) if np.all(np.isfinite(w)) else V[:, :NU].copy()
        href, hlow, _gap = tr.along(p, w)
        h_min_along = (np.concatenate([[-np.inf], hlow]) if self.nf
                       else np.full(tr.N + 1, -np.inf))
        envelope = tr.inputs.kind == "envelope"
        return GuidanceSolution(
            u0=U[0].copy(), U=U, X=np.vstack([x0, X]), t=tr.t.copy(),
            h_r=href.copy(), h_min_along=h_min_along,
            floor_slack_max_m=float(np.max(s)) if self.nf else 0.0, speed_slack_max_mps=float(np.max(v)),
            cost=res.f, status=res.status, success=res.success, iterations=res.iterations,
            solve_time_s=res.time_s, thrust=V[:, :NU].copy() if envelope else None,
            pitch_offset_rad=V[:, NU].copy() if tr.pitch else None, budget_cut=res.budget_exceeded,
            stages=tuple(res.stages))
