"""The OCP of paper section 3.2 as an NLP, transcribed once: variables, parameters, cost, constraints, bounds.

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
the measured state (a parameter). The parameters p, by name in this order (`Transcription.layout`,
layout.py: the one definition the build and the fill share): x0, L, h_c, c (c_0 .. c_nmax); with a
floor f0, ds, h_min, F and G (the ground's offset from the terrain model, added to h_r); with a pitch
input dtheta_prev; with the path plan sqrt_W_T, x_T, delta_T; with the plan tube tube_m, H_plan; then
one entry per cost weight (`weight_names`: w_V, w_h, w_u1, w_u2, rho_1 and rho_2 of the floor and of
the speed, ...): terrain, floor and weights are parameters, so a re-fit, a new path or a new weight
never rebuilds the solver's code; fits of lower order are zero-padded.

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

import casadi as ca
import numpy as np

from ..params import GuidanceParams, VehicleParams
from ..terrain.series import cosine_series
from ..vehicle.point_mass import NU, NX, f_d
from .layout import ParameterLayout
from .model import PointMassInputs
from .solvers import BufferedFunction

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


# The cost weights of every OCP, first in its layout's weight parameters (Transcription.weight_names).
WEIGHT_FIELDS = ("weight_speed", "weight_altitude", "weight_u1", "weight_u2", "floor_weight_l1",
                 "floor_weight_l2", "speed_weight_l1", "speed_weight_l2")


def weight_fields(pitch: bool = False, tube: bool = False, pitch_excess: bool = False) -> tuple[str, ...]:
    """The weight parameters of an OCP with or without a pitch-offset input, a plan tube and the
    escape plan's penalty on the pitch beyond the band."""
    return (WEIGHT_FIELDS + (("weight_pitch",) if pitch else ())
            + (("plan_tube_weight_l1", "plan_tube_weight_l2") if tube else ())
            + (("plan_pitch_excess_weight",) if pitch_excess else ()))


class Transcription:
    """Multiple-shooting NLP over intervals `dts` (module docstring), shared by the receding-horizon
    guidance and the whole-path optimum. `nc` series slots, `nf` floor-table slots (0: no floor)."""

    def __init__(self, vehicle: VehicleParams, guidance: GuidanceParams, dts, nc: int, nf: int,
                 limits=None, terminal: bool = False, inputs=None, pitch_excess: bool = False):
        """`pitch_excess` (a pitch input needed): the escape plan's exact penalty on |dtheta| beyond
        the band b_p (parameter pitch_band_p): where the plan leaves the band, it does so only as far
        as the floor needs (plan.py)."""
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
        # the plan's altitude on the floor window (the stage reference and the tube follow it) needs the
        # plan and the floor table; the tube: plan_tube_m > 0
        self.follow = bool(terminal and nf)
        self.tube = bool(self.follow and guidance.plan_tube_m > 0)
        self.excess = bool(pitch_excess and self.pitch)
        # variables per stage: v, x, speed slack, (floor slack s), (tube slack), (pitch excess tau)
        self.nv = self.nu + NX + 1 + (1 if nf else 0) + (1 if self.tube else 0) + (1 if self.excess else 0)
        # soft rows per stage: V_min, (V_max: the envelope model), (floor), (tube: below, above),
        # (pitch excess: tau - dtheta + b_p, tau + dtheta + b_p)
        self.ns = (1 + (1 if self.envelope else 0) + (1 if nf else 0) + (2 if self.tube else 0)
                   + (2 if self.excess else 0))
        # The cost weights are parameters too (weight_names), so changing one in flight needs no new
        # solver code (no recompile of the C back-ends).
        self.weight_names = weight_fields(self.pitch, self.tube, self.excess)
        self.layout = self._parameters()
        x_N, J, P, r = self._stages()
        if terminal:
            J = self._terminal_cost(x_N, J, r)
        self.w_sym, self.p_sym = ca.vertcat(*self._w), self.layout.symbol()
        # eq (34)
        self.nlp = {"x": self.w_sym, "p": self.p_sym, "f": J + P, "g": ca.vertcat(*self._g)}
        self.residual, self.penalty = ca.vertcat(*r), P
        self.np_ = int(self.p_sym.numel())
        href, hlow, tube_gap = self._along
        self.along = BufferedFunction(ca.Function("along", [self.p_sym, self.w_sym], [
            ca.densify(ca.vertcat(*href)), ca.densify(ca.vertcat(*hlow)) if nf else ca.DM.zeros(0),
            ca.densify(ca.vertcat(*tube_gap)) if self.tube else ca.DM.zeros(0)]))
        self._set_bounds(limits, guidance)

    def _parameters(self) -> ParameterLayout:
        """The layout of p (module docstring); self._sym holds each parameter's symbol by name."""
        lay, nf = ParameterLayout(), self.nf
        names = [("x0", NX), ("L", 1), ("h_c", 1), ("c", self.nc)]
        if nf:
            names += [("f0", 1), ("ds", 1), ("h_min", 1), ("F", nf), ("G", nf)]
            self._table = ca.interpolant("floor_table", "linear", [np.arange(nf, dtype=float)], 1)
        if self.pitch:
            names.append(("dtheta_prev", 1))  # the pitch offset flown now
        if self.terminal:  # the terminal cost towards the path plan: sqrt(W), x_T, delta
            names += [("sqrt_W_T", NX), ("x_T", NX), ("delta_T", NX)]
        if self.follow:  # the plan's altitude and the stage reference's weight on it, on the floor window
            names += [("H_plan", nf), ("A_plan", nf)]
        if self.tube:  # the tube's half-width (m)
            names.append(("tube_m", 1))
        if self.excess:  # the band the escape plan's pitch is free in
            names.append(("pitch_band_p", 1))
        names += [(w, 1) for w in self.weight_names]
        self._sym = {name: lay.add(name, size) for name, size in names}
        return lay

    def weight_values(self, guidance: GuidanceParams) -> dict:
        """{weight name: value} of `guidance` for this OCP's cost-weight parameters."""
        return {name: float(getattr(guidance, name)) for name in self.weight_names}

    def _reference(self, p_x):
        """h_r at p_x: the terrain model plus h_c (eq 32 through reference_altitude), plus the ground
        offset G on the floor window where there is a floor (the terrain estimator's correction of the
        DEM ahead; zeros without one, which leave h_r exactly the terrain model's)."""
        q = self._sym
        h_r = reference_altitude(p_x, q["L"], q["h_c"], q["c"], ca)
        return h_r + self._on_table(q["G"], p_x) if self.nf else h_r

    def _stage_reference(self, p_x, h_r):
        """The altitude the stage cost tracks: h_r, moved towards the plan's altitude H by the weight A in
        [0, 1] (both tables on the floor window; A = 0 where the plan and h_r agree, so h_r exactly)."""
        if not self.follow:
            return h_r
        q = self._sym
        return h_r + self._on_table(q["A_plan"], p_x) * (self._on_table(q["H_plan"], p_x) - h_r)

    def _on_table(self, values, p_x):
        """The floor-window table `values` (F or H) at downrange p_x (linear, held at its ends)."""
        q = self._sym
        return self._table(ca.fmin(ca.fmax((p_x - q["f0"]) / q["ds"], 0.0), self.nf - 1.0), values)

    def _stages(self):
        """The N stages: decision variables self._w, constraint rows self._g, (x_N, J, P, r) with
        J = r'r + P (r the least-squares residual of the Gauss-Newton back-ends, P the slack penalties)."""
        q, vehicle = self._sym, self.vehicle
        weights = tuple(q[name] for name in WEIGHT_FIELDS[:4])
        sq = [ca.sqrt(v) for v in weights]
        V_bar, V_min, V_max = vehicle.nominal_speed_mps, vehicle.min_speed_mps, self.v_max
        self._w, self._g, J, P, r = [], [], 0, 0, []
        href, hlow, tube_gap = [self._reference(q["x0"][0])], [], []
        self._steps = {}
        x_k, dtheta_prev = q["x0"], q.get("dtheta_prev")
        for k in range(self.N):
            v_k = ca.SX.sym(f"u{k}", self.nu)
            u_k = ca.vertcat(*self.inputs.forces(x_k, v_k))
            weight = self.dts[k] / self.dts[0]
            h_ref = self._stage_reference(x_k[0], href[-1])
            J += weight * stage_cost(x_k, u_k, h_ref, V_bar, weights)
            r += [math.sqrt(weight) * v for v in (sq[0] * (x_k[2] - V_bar), sq[1] * (x_k[1] - h_ref),
                                                   sq[2] * u_k[0], sq[3] * u_k[1])]
            if self.pitch:
                J += weight * q["weight_pitch"] * v_k[2] ** 2
                r.append(math.sqrt(weight) * ca.sqrt(q["weight_pitch"]) * v_k[2])
            x_next, s_v = ca.SX.sym(f"x{k + 1}", NX), ca.SX.sym(f"v{k + 1}")
            self._w += [v_k, x_next, s_v]
            self._g.append(x_next - self._step(float(self.dts[k]))(x_k, u_k))
            # eq (28), softened
            self._g.append(x_next[2] + s_v - V_min)
            if self.envelope:  # the upper speed limit, soft with the same slack (both cannot be active)
                self._g.append(V_max - x_next[2] + s_v)
            P += weight * slack_penalty(s_v, q["speed_weight_l1"], q["speed_weight_l2"])
            href.append(self._reference(x_next[0]))
            if self.nf:
                s_next = ca.SX.sym(f"s{k + 1}")
                self._w.append(s_next)
                hlow.append(self._on_table(q["F"], x_next[0]) + q["h_min"])
                self._g.append(x_next[1] + s_next - hlow[-1])
                P += weight * slack_penalty(s_next, q["floor_weight_l1"], q["floor_weight_l2"])
            if self.tube:  # |h - h_plan(p_x)| <= tube, soft: the plan where the terrain turns hard
                sigma = ca.SX.sym(f"sigma{k + 1}")
                self._w.append(sigma)
                e = x_next[1] - self._on_table(q["H_plan"], x_next[0])
                self._g += [e + q["tube_m"] + sigma, q["tube_m"] - e + sigma]
                tube_gap.append(ca.fabs(e) - q["tube_m"])
                P += weight * slack_penalty(sigma, q["plan_tube_weight_l1"], q["plan_tube_weight_l2"])
            if self.excess:  # tau >= |dtheta_k| - b_p: the pitch beyond the band, L1-penalised
                tau = ca.SX.sym(f"tau{k}")
                self._w.append(tau)
                self._g += [tau - v_k[2] + q["pitch_band_p"], tau + v_k[2] + q["pitch_band_p"]]
                P += weight * q["plan_pitch_excess_weight"] * tau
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

    def _terminal_cost(self, x_N, J, r: list):
        """J plus the terminal cost at x_N (its residuals appended to r)."""
        # Terminal cost towards the path plan (plan.py): it stands in for the cost-to-go beyond the
        # preview, which a vehicle with a push-over radius over 1 km needs. x_T is the plan's state
        # one preview after the plan passed x_0's downrange; W its weights (no plan: W = 0). Each term
        # is W e^2 near e = 0 and grows like 2 W delta |e| beyond delta, so its pull is bounded and
        # the exact penalties of the floor and V_min outweigh it when the plan is out of reach.
        # sqrt(W) is the parameter, so d/dp stays finite at W = 0
        sqrt_W, x_T, delta = (self._sym[k] for k in ("sqrt_W_T", "x_T", "delta_T"))
        for i in range(NX):
            e = x_N[i] - x_T[i]
            r_i = sqrt_W[i] * e / (1.0 + (e / delta[i]) ** 2) ** 0.25
            J += r_i ** 2
            r.append(r_i)
        return J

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

    def pitch_bounds(self, band_rad) -> tuple[np.ndarray, np.ndarray]:
        """(lbw, ubw) with |dtheta_k| <= band_rad (one value, or one per stage; at most the box the
        inputs were built with)."""
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        if self.pitch:
            b = np.clip(np.broadcast_to(np.asarray(band_rad, dtype=float), (self.N,)), 0.0, float(self.inputs.hi[NU]))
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

    def join(self, U, X, v, s, sigma=None, tau=None) -> np.ndarray:
        cols = [U, X, np.asarray(v).reshape(-1, 1)]
        if self.nf:
            cols.append(np.asarray(s).reshape(-1, 1))
        if self.tube:
            cols.append(np.zeros((self.N, 1)) if sigma is None else np.asarray(sigma).reshape(-1, 1))
        if self.excess:
            cols.append(np.zeros((self.N, 1)) if tau is None else np.asarray(tau).reshape(-1, 1))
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
