"""NMPC terrain-following guidance of paper section 3.2, built once, solved every tick.

Math names:
  N, dt_k          horizon length and the length of interval k (k = 0 .. N-1); dt_0 = step_s is the
                   command period. t_k = dt_0 + .. + dt_{k-1} are the times of x_k.
  x_k, u_k         predicted state / input at step k (see model.py), X = [x_0 .. x_N], U = [u_0 .. u_{N-1}]
  h_t(p_x)         terrain model (cosine series, series.py); L its path length, c its coefficients
  h_c, h_r         clearance and reference altitude
  w_V, w_h, w_u1, w_u2   cost weights; V_bar nominal speed; V_min the speed bound of eq (28)
  h_floor, h_min   clearance floor (floor.py) and the minimum clearance above it
  s_k, v_k         floor slack (m) and speed slack (m/s) of x_k, k = 1 .. N
  rho_1, rho_2     L1 and L2 weights of the slack penalties
  F, f_0, ds       floor window table (K values), the downrange of its first slot, its spacing

Transcription: multiple shooting. Decision variables w = [u_0, x_1, v_1, (s_1), u_1, x_2, ...]; x_0 is
the measured state (a parameter). Parameters p = [x_0, L, h_c, c_0 .. c_nmax, (f_0, ds, h_min, F),
(plan: sqrt W_T, x_T, delta_T), w_V, w_h, w_u1, w_u2, rho_1 and rho_2 of the floor, of the speed]:
terrain, floor and weights are parameters, so a re-fit, a new path or a new weight never rebuilds
the solver's code; fits of lower order are zero-padded.

Time grid: the paper uses N = 20 intervals of 0.1 s (a 2 s preview). The terrain-safe design keeps N
but lets later intervals be longer (guidance.fine_steps, guidance.coarse_step_s), so the vehicle, whose
push-over radius exceeds 1 km, sees the terrain coming hundreds of metres ahead. Each stage cost is
weighted by dt_k / dt_0, so J stays the same integral (and equals the paper's J on its uniform grid).

Soft constraints: V_T >= V_min (eq 28) and h >= h_floor(p_x) + h_min hold on x_1 .. x_N through slack
with the exact penalty rho_1 s + rho_2 s^2 (weighted like the stage cost): whenever the hard problem is
feasible and rho_1 exceeds the constraint's multiplier the solution is the hard one, and from any state
(slower than V_min, below the floor) the problem stays feasible.

Input constraints: the paper's box on u (eq 26-27), or with guidance.input_constraints = "exact" two
rows per stage T_lo <= T(x_k, u_k) <= T_hi on the rotor thrusts through eq (14)-(15) instead
(exact_limits.py); hard (always satisfiable by u_k), with no box on u.

Beyond the end of the path the reference holds the terrain elevation at the end (h_t is evaluated at
clamp(p_x / L, 0, 1)); before the start likewise. The cosine series has zero slope at both ends, so the
held reference is C1-continuous.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..params import AeroParams, GuidanceParams, VehicleParams
from ..terrain.series import cosine_series
from ..vehicle.exact_limits import ExactThrustLimits, limits_for
from ..vehicle.point_mass import NU, NX, f_d, input_bounds
from .input_set import input_set_for
from .model import PointMassInputs, has_pitch_input, prediction_inputs
from .solvers import BufferedFunction, budget_exceeded, make_solver, options_from_guidance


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
    status: str             # solver's return status, e.g. "Solve_Succeeded"
    success: bool
    iterations: int
    solve_time_s: float     # wall time of the solver call
    thrust: np.ndarray | None = None            # (N, 2) [T_R, T_F] of the envelope model (N)
    pitch_offset_rad: np.ndarray | None = None  # (N,) dtheta of the envelope model with a pitch band


_SERIES_FUNCTIONS: dict = {}


def _series_function(nc: int) -> ca.Function:
    """h_t(p_hat, c) for nc coefficients as one SX Function, built once per nc: calling it with SX
    arguments inlines the expression in C++, where composing it stage by stage in Python costs ~5 ms
    per stage (the whole-path plan has hundreds)."""
    if nc not in _SERIES_FUNCTIONS:
        s, c = ca.SX.sym("p_hat"), ca.SX.sym("c", nc)
        _SERIES_FUNCTIONS[nc] = ca.Function("h_t", [s, c], [cosine_series(s, c, ca.cos)])
    return _SERIES_FUNCTIONS[nc]


def reference_altitude(p_x, L, h_c, c, ops=np):
    """h_r = h_t(p_x) + h_c with the terrain held beyond [0, L]."""
    if ops is ca:
        return _series_function(int(c.numel()))(ca.fmin(ca.fmax(p_x / L, 0.0), 1.0), c) + h_c
    # eq (32)
    return cosine_series(np.clip(p_x / L, 0.0, 1.0), c, np.cos) + h_c


def stage_cost(x, u, h_r, V_bar, w):
    """J(x, u) with w = (w_V, w_h, w_u1, w_u2)."""
    w_V, w_h, w_u1, w_u2 = w
    # eq (33)
    return w_V * (x[2] - V_bar) ** 2 + w_h * (x[1] - h_r) ** 2 + w_u1 * u[0] ** 2 + w_u2 * u[1] ** 2


def slack_penalty(s, rho_1: float, rho_2: float):
    return rho_1 * s + rho_2 * s ** 2


# Cost weights in the order of the NLP's last parameters (Transcription.weight_values).
WEIGHT_FIELDS = ("weight_speed", "weight_altitude", "weight_u1", "weight_u2", "floor_weight_l1",
                 "floor_weight_l2", "speed_weight_l1", "speed_weight_l2")


def weight_fields(pitch: bool = False, tube: bool = False) -> tuple[str, ...]:
    """The weight parameters of an OCP with or without a pitch-offset input and a plan tube."""
    return (WEIGHT_FIELDS + (("weight_pitch",) if pitch else ())
            + (("plan_tube_weight_l1", "plan_tube_weight_l2") if tube else ()))


class Transcription:
    """Multiple-shooting NLP over intervals `dts` (module docstring), shared by the receding-horizon
    guidance and the whole-path optimum. `nc` series slots, `nf` floor-table slots (0: no floor)."""

    def __init__(self, vehicle: VehicleParams, guidance: GuidanceParams, dts, nc: int, nf: int,
                 limits=None, terminal: bool = False, inputs=None):
        self.limits = limits    # exact_limits.ExactThrustLimits, or None for the paper's u box
        # the OCP's own inputs v per stage and the forces u(x, v) they give (model.py)
        self.inputs = inputs or PointMassInputs(vehicle, exact=limits is not None)
        self.nu = self.inputs.nu
        self.dts = np.asarray(dts, dtype=float)
        self.N = self.dts.size
        self.nc, self.nf, self.terminal = nc, nf, terminal
        self.vehicle = vehicle
        # the speed the envelope model plans up to (V_max less the lags' margin)
        self.v_max = vehicle.max_speed_mps - guidance.max_speed_margin_mps
        self.t = np.concatenate([[0.0], np.cumsum(self.dts)])
        self.envelope = self.inputs.kind == "envelope"
        self.pitch = self.inputs.pitch
        # the tube around the path plan needs the plan and the floor table; plan_tube_m = 0: no tube
        self.tube = bool(terminal and nf and guidance.plan_tube_m > 0)
        # variables per stage: v, x, speed slack, (floor slack s), (tube slack)
        self.nv = self.nu + NX + 1 + (1 if nf else 0) + (1 if self.tube else 0)
        # soft rows per stage: V_min, (V_max: the envelope model), (floor), (tube: below, above)
        self.ns = 1 + (1 if self.envelope else 0) + (1 if nf else 0) + (2 if self.tube else 0)
        # The cost weights are parameters too (weight_values), so changing one in flight needs no new
        # solver code (no recompile of the C back-ends).
        self.cw = ca.SX.sym("cost_weights", len(weight_fields(self.pitch, self.tube)))
        x0, L, h_c, c = ca.SX.sym("x0", NX), ca.SX.sym("L"), ca.SX.sym("h_c"), ca.SX.sym("c", nc)
        self._sym = {"x0": x0, "L": L, "h_c": h_c, "c": c}
        p = [x0, L, h_c, c]
        if nf:
            self._sym.update(f0=ca.SX.sym("f0"), ds=ca.SX.sym("ds"), h_min=ca.SX.sym("h_min"),
                             F=ca.SX.sym("F", nf))
            p += [self._sym[k] for k in ("f0", "ds", "h_min", "F")]
            self._table = ca.interpolant("floor_table", "linear", [np.arange(nf, dtype=float)], 1)
        if self.pitch:
            self._sym["dtheta_prev"] = ca.SX.sym("dtheta_prev")  # the pitch offset flown now
            p.append(self._sym["dtheta_prev"])
        if self.tube:  # half-width (m) and the plan's altitude on the floor table's samples
            self._sym.update(tube=ca.SX.sym("tube_m"), H=ca.SX.sym("H_plan", nf))
        x_N, J, P, r = self._stages()
        if terminal:
            J, p_T = self._terminal_cost(x_N, J, r)
            p += p_T
        if self.tube:
            p += [self._sym["tube"], self._sym["H"]]
        p.append(self.cw)
        self.w_sym, self.p_sym = ca.vertcat(*self._w), ca.vertcat(*p)
        # eq (34)
        self.nlp = {"x": self.w_sym, "p": self.p_sym, "f": J + P, "g": ca.vertcat(*self._g)}
        self.residual, self.penalty = ca.vertcat(*r), P
        self.np_ = int(self.p_sym.numel())
        href, hlow, tube_gap = self._along
        self.along = BufferedFunction(ca.Function("along", [self.p_sym, self.w_sym], [
            ca.densify(ca.vertcat(*href)), ca.densify(ca.vertcat(*hlow)) if nf else ca.DM.zeros(0),
            ca.densify(ca.vertcat(*tube_gap)) if self.tube else ca.DM.zeros(0)]))
        self._set_bounds(limits, guidance)

    def _on_table(self, values, p_x):
        """The floor-window table `values` (F or H) at downrange p_x (linear, held at its ends)."""
        q = self._sym
        return self._table(ca.fmin(ca.fmax((p_x - q["f0"]) / q["ds"], 0.0), self.nf - 1.0), values)

    def _stages(self):
        """The N stages: decision variables self._w, constraint rows self._g, (x_N, J, P, r) with
        J = r'r + P (r the least-squares residual of the Gauss-Newton back-ends, P the slack penalties)."""
        q, cw, vehicle = self._sym, self.cw, self.vehicle
        weights = (cw[0], cw[1], cw[2], cw[3])
        sq = [ca.sqrt(v) for v in weights]
        V_bar, V_min, V_max = vehicle.nominal_speed_mps, vehicle.min_speed_mps, self.v_max
        self._w, self._g, J, P, r = [], [], 0, 0, []
        href, hlow, tube_gap = [reference_altitude(q["x0"][0], q["L"], q["h_c"], q["c"], ca)], [], []
        self._steps = {}
        x_k, dtheta_prev = q["x0"], q.get("dtheta_prev")
        i_pitch, i_tube = len(WEIGHT_FIELDS), len(weight_fields(self.pitch))
        for k in range(self.N):
            v_k = ca.SX.sym(f"u{k}", self.nu)
            u_k = ca.vertcat(*self.inputs.forces(x_k, v_k))
            weight = self.dts[k] / self.dts[0]
            J += weight * stage_cost(x_k, u_k, href[-1], V_bar, weights)
            r += [math.sqrt(weight) * v for v in (sq[0] * (x_k[2] - V_bar), sq[1] * (x_k[1] - href[-1]),
                                                   sq[2] * u_k[0], sq[3] * u_k[1])]
            if self.pitch:
                J += weight * cw[i_pitch] * v_k[2] ** 2
                r.append(math.sqrt(weight) * ca.sqrt(cw[i_pitch]) * v_k[2])
            x_next, s_v = ca.SX.sym(f"x{k + 1}", NX), ca.SX.sym(f"v{k + 1}")
            self._w += [v_k, x_next, s_v]
            self._g.append(x_next - self._step(float(self.dts[k]))(x_k, u_k))
            # eq (28), softened
            self._g.append(x_next[2] + s_v - V_min)
            if self.envelope:  # the upper speed limit, soft with the same slack (both cannot be active)
                self._g.append(V_max - x_next[2] + s_v)
            P += weight * slack_penalty(s_v, cw[6], cw[7])
            href.append(reference_altitude(x_next[0], q["L"], q["h_c"], q["c"], ca))
            if self.nf:
                s_next = ca.SX.sym(f"s{k + 1}")
                self._w.append(s_next)
                hlow.append(self._on_table(q["F"], x_next[0]) + q["h_min"])
                self._g.append(x_next[1] + s_next - hlow[-1])
                P += weight * slack_penalty(s_next, cw[4], cw[5])
            if self.tube:  # |h - h_plan(p_x)| <= tube, soft: the plan where the terrain turns hard
                sigma = ca.SX.sym(f"sigma{k + 1}")
                self._w.append(sigma)
                e = x_next[1] - self._on_table(q["H"], x_next[0])
                self._g += [e + q["tube"] + sigma, q["tube"] - e + sigma]
                tube_gap.append(ca.fabs(e) - q["tube"])
                P += weight * slack_penalty(sigma, cw[i_tube], cw[i_tube + 1])
            if self.limits is not None:
                # T_lo <= T(x_k, u_k) <= T_hi replaces eq (20)-(27) (exact_limits.py)
                self._g.append(ca.vertcat(*self.limits.thrusts(x_k, u_k)))
            if self.pitch:  # |dtheta_k - dtheta_{k-1}| <= rate dt_{k-1}: what the attitude hold follows
                self._g.append(v_k[2] - dtheta_prev)
                dtheta_prev = v_k[2]
                self._g.append(self.inputs.alpha(x_k, v_k))  # |alpha| within the stall margin
            x_k = x_next
        self._along = (href, hlow, tube_gap)
        return x_k, J, P, r

    @staticmethod
    def _terminal_cost(x_N, J, r: list):
        """J plus the terminal cost at x_N (its residuals appended to r) and the terminal parameters."""
        # Terminal cost towards the path plan (plan.py): it stands in for the cost-to-go beyond the
        # preview, which a vehicle with a push-over radius over 1 km needs. x_T is the plan's state
        # one preview after the plan passed x_0's downrange; W its weights (no plan: W = 0). Each term
        # is W e^2 near e = 0 and grows like 2 W delta |e| beyond delta, so its pull is bounded and
        # the exact penalties of the floor and V_min outweigh it when the plan is out of reach.
        # sqrt(W) is the parameter, so d/dp stays finite at W = 0
        sqrt_W, x_T, delta = ca.SX.sym("sqrt_W_T", NX), ca.SX.sym("x_T", NX), ca.SX.sym("delta_T", NX)
        for i in range(NX):
            e = x_N[i] - x_T[i]
            r_i = sqrt_W[i] * e / (1.0 + (e / delta[i]) ** 2) ** 0.25
            J += r_i ** 2
            r.append(r_i)
        return J, [sqrt_W, x_T, delta]

    def _set_bounds(self, limits, guidance: GuidanceParams) -> None:
        """lbg/ubg (dynamics = 0, soft constraints >= 0, exact thrust rows, pitch rate) and lbw/ubw (the
        box on the inputs v: model.py)."""
        g_lo, g_hi = [np.zeros(NX), np.zeros(self.ns)], [np.zeros(NX), np.full(self.ns, np.inf)]
        if limits is not None:
            g_lo.append(limits.T_lo)
            g_hi.append(limits.T_hi)
        lbg, ubg = [], []
        for dt_k in np.concatenate([[self.dts[0]], self.dts[:-1]]):
            # over the interval before v_k; then |alpha_k|
            rate = [guidance.pitch_rate_radps * dt_k, self.inputs.alpha_max] if self.pitch else []
            lbg.append(np.concatenate(g_lo + [np.negative(rate)]))
            ubg.append(np.concatenate(g_hi + [rate]))
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        lo = np.concatenate([self.inputs.lo, np.full(NX, -np.inf), np.zeros(self.nv - self.nu - NX)])
        hi = np.concatenate([self.inputs.hi, np.full(NX, np.inf), np.full(self.nv - self.nu - NX, np.inf)])
        self.lbw, self.ubw = np.tile(lo, self.N), np.tile(hi, self.N)

    @staticmethod
    def weight_values(guidance: GuidanceParams, tube: bool = False) -> np.ndarray:
        """The cost-weight parameters (the last entries of p) of `guidance`."""
        return np.array([float(getattr(guidance, name)) for name in weight_fields(
            has_pitch_input(guidance), tube)])

    def pitch_bounds(self, band_rad: float) -> tuple[np.ndarray, np.ndarray]:
        """(lbw, ubw) with |dtheta_k| <= band_rad (at most the box the inputs were built with)."""
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        if self.pitch:
            b = min(max(float(band_rad), 0.0), float(self.inputs.hi[NU]))
            idx = np.arange(self.N) * self.nv + NU
            lbw[idx], ubw[idx] = -b, b
        return lbw, ubw

    def _step(self, dt: float) -> ca.Function:
        """f_d over one interval of length dt as an SX Function, one per distinct dt: calling it with
        SX arguments inlines the RK4 graph in C++, so a long grid (the path plan) builds quickly."""
        if dt not in self._steps:
            x, u = ca.SX.sym("x", NX), ca.SX.sym("u", NU)
            self._steps[dt] = ca.Function("f_d", [x, u], [f_d(x, u, self.vehicle, dt)])
        return self._steps[dt]

    # --- layout helpers -------------------------------------------------------------------------
    def split(self, w: np.ndarray):
        """w -> (V (N, nu) the OCP's inputs, X_1..N (N, 4), speed slack (N,), floor slack (N,) or zeros)."""
        W = w.reshape(self.N, self.nv)
        nu = self.nu
        s = W[:, nu + NX + 1] if self.nf else np.zeros(self.N)
        return W[:, :nu], W[:, nu:nu + NX], W[:, nu + NX], s

    def forces(self, x0, V, X) -> np.ndarray:
        """(N, 2) the forces u_k of the inputs V (N, nu) at the states [x0, X_1 .. X_{N-1}]."""
        return self.inputs.forces_along(np.vstack([x0, X[:-1]]), V)

    def join(self, U, X, v, s, sigma=None) -> np.ndarray:
        cols = [U, X, np.asarray(v).reshape(-1, 1)]
        if self.nf:
            cols.append(np.asarray(s).reshape(-1, 1))
        if self.tube:
            cols.append(np.zeros((self.N, 1)) if sigma is None else np.asarray(sigma).reshape(-1, 1))
        return np.hstack(cols).reshape(-1)

    def coast_guess(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Cold start: hold trim (u = 0) and coast the state along the grid: (V (N, nu), X (N, 4))."""
        X = np.empty((self.N, NX))
        x = np.asarray(x0, dtype=float)
        for k in range(self.N):
            x = np.asarray(f_d(x, np.zeros(NU), self.vehicle, self.dts[k])).reshape(-1)
            X[k] = x
        V = self.inputs.inputs_for(np.vstack([x0, X[:-1]]), np.zeros((self.N, NU)))
        return V, X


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
        self.weights = (guidance.weight_speed, guidance.weight_altitude, guidance.weight_u1, guidance.weight_u2)
        self._weight_values = Transcription.weight_values(guidance, tr.tube)

        # core/guidance/solvers.py: IPOPT (the reference), converged SQP with code generation, or real-time
        # iteration; built once, called with numbers only.
        self._backend = make_solver(guidance.solver, self._nlp_dict(), tr.lbw, tr.ubw, tr.lbg,
                                    tr.ubg, options_from_guidance(guidance))
        self._shift = self._shift_operator()
        # dtheta flown now (envelope model with a pitch input): where the pitch-rate rows start; the
        # caller sets it after each tick (the flown offset, fallback.Decision.pitch_offset_rad)
        self.pitch_offset_flown = 0.0
        self.lbw, self.ubw = tr.lbw, tr.ubw
        self.pitch_band_rad = math.nan  # the box of the inputs until set_pitch_band narrows it
        if tr.pitch:
            self.set_pitch_band(guidance.pitch_band_rad)
        self.reset()

    def set_pitch_band(self, band_rad: float) -> None:
        """|dtheta| <= band_rad from the next solve on (numbers only: the solver's bounds; the escape
        widens the band to guidance.escape_pitch_rad and narrows it back, core/guidance/escape.py)."""
        if not self.tr.pitch:
            return
        # never narrower than the flown offset less one period's rate: the pitch-rate rows of the next
        # solve must be satisfiable (with room), so after an escape the offset comes back near the rate limit
        reach = abs(self.pitch_offset_flown) - 0.9 * self.guidance.pitch_rate_radps * self.dt
        band_rad = max(float(band_rad), reach)
        if band_rad == self.pitch_band_rad:
            return
        self.lbw, self.ubw = self.tr.pitch_bounds(band_rad)
        self.pitch_band_rad = float(self.ubw[NU])
        self._backend.set_bounds(self.lbw, self.ubw)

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
                   min_clearance_m: float | None = None, plan=None) -> np.ndarray:
        x0 = np.asarray(x0, dtype=float).reshape(-1)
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
        p = [x0, [length_m, clearance_m], c_pad]
        if self.nf:
            if floor is None:
                raise GuidanceError("the terrain-safe guidance (guidance.floor_enabled) needs the clearance "
                                    "floor profile of the DEM along the path; none was given")
            h_min = self.guidance.min_clearance_m if min_clearance_m is None else float(min_clearance_m)
            if not (math.isfinite(h_min) and h_min >= 0):
                raise GuidanceError(f"minimum clearance h_min must be finite and >= 0, got {h_min}")
            f0, table = floor.window(float(x0[0]), self.nf)
            p += [[f0, floor.spacing_m, h_min], table]
        if self.tr.pitch:
            p.append([self.pitch_offset_flown])
        if self.guidance.plan_enabled:
            g = self.guidance
            delta = [g.plan_scale_downrange_m, g.plan_scale_altitude_m, g.plan_scale_speed_mps,
                     g.plan_scale_flight_path_rad]
            if plan is None or not plan.success:
                p += [np.zeros(2 * NX), delta]
            else:
                W = [g.plan_weight_downrange, g.plan_weight_altitude, g.plan_weight_speed,
                     g.plan_weight_flight_path]
                x_T = plan.target(float(x0[0]), float(self.tr.t[-1]))
                if self.nf:  # the target never below the floor: the terminal cost must not fight it
                    x_T[1] = max(x_T[1], float(floor.at(x_T[0])) + h_min + g.plan_margin_m)
                p += [np.sqrt(W), x_T, delta]
            if self.tr.tube:
                p += self._tube_parameters(plan, f0, floor, h_min)
        p.append(self._weight_values)
        return np.concatenate(p)

    def _tube_parameters(self, plan, f0: float, floor, h_min: float) -> list:
        """[tube half-width], H: the plan's altitude at the floor window's samples, never below the
        floor's h_min + plan_margin (the tube must not fight the floor). Without a converged plan the
        tube is off (a half-width no state reaches)."""
        p_x = f0 + floor.spacing_m * np.arange(self.nf)
        if plan is None or not plan.success:
            return [[TUBE_OFF_M], np.zeros(self.nf)]
        H = np.interp(p_x, plan.x[:, 0], plan.x[:, 1])
        H = np.maximum(H, floor.at(p_x) + h_min + self.guidance.plan_margin_m)
        return [[self.guidance.plan_tube_m], H]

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
              min_clearance_m: float | None = None, plan=None, budget_s: float | None = None) -> GuidanceSolution:
        """Solve eq (34) from state x0 over `terrain` (any object with length_m and coefficients).

        `floor` is the clearance floor (floor.FloorProfile) of the path; required when the guidance
        was built with guidance.floor_enabled, ignored otherwise. `plan` (plan.PlanProfile) is the
        target of the terminal cost when guidance.plan_enabled; without one (or if its solve failed)
        that cost is off. `budget_s` (wall s from this call, e.g. guidance.tick_budget_s; None: no
        time limit) stops the solver at that deadline (solvers.py "Tick budget"): the solution then
        has a status ending in solvers.BUDGET_EXCEEDED and success False, and its iterate and
        multipliers stay the warm start of the next solve (the next tick continues from where this
        one stopped).
        """
        deadline = None if budget_s is None else time.perf_counter() + budget_s
        h_c = self.guidance.clearance_m if clearance_m is None else clearance_m
        p = self.parameters(x0, float(terrain.length_m), h_c, terrain.coefficients, floor, min_clearance_m,
                            plan)
        x0 = p[:NX]
        tr = self.tr
        guess = np.clip(self._initial_guess(x0, p), self.lbw, self.ubw)  # the band may have narrowed
        # The previous multipliers, unshifted (a one-stage shift puts them at the wrong scale at the
        # fine/coarse junction of the grid; solvers.py), warm start IPOPT and the SQP active set.
        res = self._backend.solve(guess, p, self._lam_prev[0], self._lam_prev[1], deadline)
        w, cost, status, success, iterations, solve_time_s = (
            np.array(res.x, dtype=float), res.f, res.status, res.success, res.iterations, res.time_s)
        lam = (res.lam_x, res.lam_g)
        keep = success or budget_exceeded(status)  # a cut solve's multipliers carry on next tick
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
        return self._solution(w, x0, p, cost, status, success, iterations, solve_time_s)

    def _solution(self, w, x0, p, cost, status, success, iterations, solve_time_s) -> GuidanceSolution:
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
            cost=cost, status=status, success=success, iterations=iterations, solve_time_s=solve_time_s,
            thrust=V[:, :NU].copy() if envelope else None,
            pitch_offset_rad=V[:, NU].copy() if tr.pitch else None)
