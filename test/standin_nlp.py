"""Stand-in NLPs for the solver back-ends' mechanics tests (test_solvers.py); the guidance's own OCP
is tested through the back-ends in test_solvers_guidance.py and measured by bench/bench_solvers.py.

`terrain_safe_nlp` has the structure of the terrain-safe OCP, built independently of core/guidance/ocp.py: a non-uniform
horizon grid (stage cost weighted by dt_k / dt_0), a floor slack s_k >= 0 and a speed slack v_k >= 0
per predicted state with L1 + L2 penalties, inequality constraints

    h_k + s_k - floor(p_x,k) - h_min >= 0,      V_k + v_k - V_min >= 0,

and the clearance floor as a parameter table evaluated inside the NLP by a parametric CasADi
`interpolant('F', 'linear', [grid], 1)` called on SX symbols. It also returns the least-squares
residual r (f - r'r is linear in the slacks) that the Gauss-Newton back-ends use.

`paper_nlp` wraps today's core/guidance/ocp.py NLP (uniform grid, hard V_min bound) through
`GuidanceOCP.nlp_problem()` and adds the residual r built on the same symbols.

Decision layout of both: w = [u_0, z_1, u_1, z_2, ..., u_{N-1}, z_N], z = x (paper) or [x, s, v].
Parameters: p = [x_0, L, h_c, c_0 .. c_{nc-1}] (+ [floor origin, floor table] for the stand-in).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.transcription import reference_altitude
from tfnmpc_ros.core.params import GuidanceParams, VehicleParams
from tfnmpc_ros.core.vehicle.point_mass import NU, NX, f_d, input_bounds


@dataclass
class Problem:
    nlp: dict            # {"x", "p", "f", "g", "r"} SX
    lbx: np.ndarray
    ubx: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    N: int
    nz: int              # entries of z_k (state + slacks)
    vehicle: VehicleParams
    dts: tuple
    nc: int
    floor_points: int = 0
    floor_spacing: float = 0.0
    h_min: float = 10.0
    tail: tuple = ()     # parameters after the terrain (and floor): the guidance OCP's cost weights

    @property
    def stride(self) -> int:
        return NU + self.nz

    def params(self, x0, terrain, h_c=30.0, floor=None):
        """p for state x0 over `terrain` (length_m, coefficients); `floor` = (origin, table) or None."""
        c = np.zeros(self.nc)
        c[: len(terrain.coefficients)] = terrain.coefficients
        p = [np.asarray(x0, float), [terrain.length_m, h_c], c]
        if self.floor_points:
            if floor is None:
                floor = self.default_floor(x0, terrain, h_c)
            p += [[floor[0]], floor[1]]
        return np.concatenate(p + [np.asarray(self.tail, dtype=float)])

    def default_floor(self, x0, terrain, h_c):
        """A floor window starting 20 m behind the vehicle: floor + h_min runs from h_r - 15 m to
        h_r - 5 m (terrain + bumps, like a DEM maximum above the fit), so the floor binds only when
        the tracking error is large (steep terrain, cold starts far off the reference)."""
        origin = float(x0[0]) - 20.0
        px = origin + self.floor_spacing * np.arange(self.floor_points)
        return origin, (np.asarray(terrain.h_t(px), float) + h_c - self.h_min - 15.0
                        + 10.0 * np.sin(px / 60.0) ** 2)

    def initial_guess(self, x0):
        """Cold start: hold trim, coast the state (slacks 0)."""
        w = np.zeros(self.stride * self.N)
        x = np.asarray(x0, float).copy()
        for k in range(self.N):
            x = np.asarray(f_d(x, np.zeros(NU), self.vehicle, self.dts[k])).reshape(-1)
            x[2] = max(x[2], self.vehicle.min_speed_mps)
            w[k * self.stride + NU: k * self.stride + NU + NX] = x
        return w

    def u0(self, w):
        return np.asarray(w[:NU])

    def shift(self, w, x0_prev):
        """Warm start for the next tick, dts[0] later: the previous predicted trajectory evaluated at
        the new grid times t_k + dts[0] (states and slacks linearly interpolated, inputs piecewise
        constant); beyond the horizon the last state is propagated with the last input. On a uniform
        grid this is the classic shift by one stage."""
        s, N, nz = self.stride, self.N, self.nz
        W = w.reshape(N, s)
        t = np.concatenate([[0.0], np.cumsum(self.dts)])
        Z = np.vstack([np.concatenate([x0_prev, np.zeros(nz - NX)]), W[:, NU:]])  # nodes 0..N
        x_end = np.asarray(f_d(Z[-1, :NX], W[-1, :NU], self.vehicle, self.dts[0])).reshape(-1)
        Z_ext = np.vstack([Z, np.concatenate([x_end, Z[-1, NX:]])])
        t_ext = np.concatenate([t, [t[-1] + self.dts[0]]])
        tq = t[1:] + self.dts[0]
        out = np.empty_like(W)
        for j in range(nz):
            out[:, NU + j] = np.interp(tq, t_ext, Z_ext[:, j])
        idx = np.minimum(np.searchsorted(t, t[:-1] + self.dts[0], side="right") - 1, N - 1)
        out[:, :NU] = W[idx, :NU]
        return out.reshape(-1)

    def shift_multipliers(self, lam_x, lam_g):
        """Multiplier warm start. Uniform grid: shifted by one stage like the primal guess. Non-uniform
        grid: kept as they are (the stage weights dt_k/dt_0 jump at the fine/coarse junction, so a
        one-stage shift puts multipliers of the wrong scale there; measured: unshifted multipliers
        leave the RTI iterate 10-100x closer to feasible on the stand-in)."""
        if len(set(self.dts)) > 1:
            return lam_x.copy(), lam_g.copy()
        s = self.stride
        gs = len(lam_g) // self.N
        lx = np.concatenate([lam_x[s:], lam_x[-s:]])
        lg = np.concatenate([lam_g[gs:], lam_g[-gs:]])
        return lx, lg

    def closed_loop(self, solver, terrain, x0, steps, h_c=30.0, record=None):
        """Fly `steps` ticks of dts[0] with the prediction model as the plant; returns (X, U, results)
        where results are (time_s, iterations, success, status) per tick."""
        x = np.asarray(x0, float).copy()
        w = self.initial_guess(x)
        lam_x = lam_g = None
        X, U, out = [x.copy()], [], []
        for _ in range(steps):
            res = solver.solve(w, self.params(x, terrain, h_c), lam_x, lam_g)
            u = np.clip(res.x[:NU], self.lbx[:NU], self.ubx[:NU])
            out.append((res.time_s, res.iterations, res.success, res.status))
            if record is not None:
                record.append(res.x.copy())
            w = self.shift(res.x, x)
            lam_x, lam_g = self.shift_multipliers(res.lam_x, res.lam_g)
            x = np.asarray(f_d(x, u, self.vehicle, self.dts[0])).reshape(-1)
            X.append(x.copy())
            U.append(u.copy())
        return np.array(X), np.array(U), out


def _grid(guidance: GuidanceParams):
    return tuple(guidance.interval_lengths())


def terrain_safe_nlp(vehicle: VehicleParams | None = None, guidance: GuidanceParams | None = None,
                     N: int | None = None, nc: int = 64, floor_points: int = 64,
                     floor_spacing: float = 10.0, h_min: float = 10.0) -> Problem:
    vehicle = vehicle or VehicleParams()
    guidance = guidance or GuidanceParams()
    if N is not None:
        guidance = GuidanceParams(horizon_steps=N, fine_steps=min(guidance.fine_steps, N))
    N = guidance.horizon_steps
    dts = _grid(guidance)
    w_V, w_h, w_u1, w_u2 = (guidance.weight_speed, guidance.weight_altitude, guidance.weight_u1,
                            guidance.weight_u2)
    l1s, l2s = guidance.floor_weight_l1, guidance.floor_weight_l2
    l1v, l2v = guidance.speed_weight_l1, guidance.speed_weight_l2
    V_bar, V_min = vehicle.nominal_speed_mps, vehicle.min_speed_mps

    x0 = ca.SX.sym("x0", NX)
    L, h_c = ca.SX.sym("L"), ca.SX.sym("h_c")
    c = ca.SX.sym("c", nc)
    origin = ca.SX.sym("floor_origin")
    table = ca.SX.sym("floor_table", floor_points)
    p = ca.vertcat(x0, L, h_c, c, origin, table)
    F = ca.interpolant("F", "linear", [list(floor_spacing * np.arange(floor_points))], 1)

    w, g, r, J = [], [], [], 0
    lbg, ubg = [], []
    x_k = x0
    for k in range(N):
        wt = dts[k] / dts[0]
        u_k = ca.SX.sym(f"u{k}", NU)
        h_r = reference_altitude(x_k[0], L, h_c, c, ca)
        res = [math.sqrt(wt * w_V) * (x_k[2] - V_bar), math.sqrt(wt * w_h) * (x_k[1] - h_r),
               math.sqrt(wt * w_u1) * u_k[0], math.sqrt(wt * w_u2) * u_k[1]]
        x_n = ca.SX.sym(f"x{k + 1}", NX)
        s_n, v_n = ca.SX.sym(f"s{k + 1}"), ca.SX.sym(f"v{k + 1}")
        res += [math.sqrt(wt * l2s) * s_n, math.sqrt(wt * l2v) * v_n]
        r += res
        J += sum(e ** 2 for e in res) + wt * (l1s * s_n + l1v * v_n)
        g += [x_n - f_d(x_k, u_k, vehicle, dts[k])]
        lbg += [0.0] * NX
        ubg += [0.0] * NX
        floor = F(x_n[0] - origin, table)
        g += [x_n[1] + s_n - floor - h_min, x_n[2] + v_n - V_min]
        lbg += [0.0, 0.0]
        ubg += [np.inf, np.inf]
        w += [u_k, x_n, s_n, v_n]
        x_k = x_n
    nlp = {"x": ca.vertcat(*w), "p": p, "f": J, "g": ca.vertcat(*g), "r": ca.vertcat(*r)}
    u_lo, u_hi = input_bounds(vehicle)
    z_lo = np.array([-np.inf] * NX + [0.0, 0.0])
    z_hi = np.full(NX + 2, np.inf)
    lbx = np.tile(np.concatenate([u_lo, z_lo]), N)
    ubx = np.tile(np.concatenate([u_hi, z_hi]), N)
    return Problem(nlp, lbx, ubx, np.array(lbg), np.array(ubg), N, NX + 2, vehicle, dts, nc,
                   floor_points, floor_spacing, h_min)


def paper_nlp(vehicle: VehicleParams | None = None, guidance: GuidanceParams | None = None) -> Problem:
    """The guidance OCP's own NLP with the paper's design (uniform grid, no floor; soft V_min slack),
    with its least-squares residual r, through GuidanceOCP.nlp_problem()."""
    vehicle = vehicle or VehicleParams()
    guidance = (guidance or GuidanceParams()).paper_design()
    ocp = GuidanceOCP(vehicle, guidance)
    prob = ocp.nlp_problem()
    return Problem(prob["nlp"], prob["lbx"], prob["ubx"], prob["lbg"], prob["ubg"], ocp.N, ocp.tr.nv - NU,
                   vehicle, tuple(ocp.tr.dts), ocp.nc, tail=tuple(ocp.tr.weight_values(guidance).values()))
