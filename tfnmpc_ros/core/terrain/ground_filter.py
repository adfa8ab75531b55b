"""The terrain estimator's filter: the DEM's error along the path, fused from range returns, and the ground
ahead it gives the guidance (estimator.*). The estimator around it (returns, poses, faults) is estimator.py.

Math names:
  p              downrange (m); p_v the vehicle's
  d(p)           the DEM's profile along the path: its elevation at the clearance floor's samples p_i = i ds,
                 linear between them (GroundPrior); h_t(p) the terrain model (cosine series), F(p) the floor
  g(p)           the true ground, delta(p) = g(p) - d(p) the DEM's error
  delta = b + e  b the DEM's bias, e its correlated error: each a first-order Gauss-Markov process in p,
                 d e / d p = -e / l_e + w, of stationary std sigma_e (estimator.error_sigma_m,
                 estimator.correlation_length_m); b likewise with sigma_b, l_b (bias_sigma_m, bias_correlation_m;
                 l_b long: nearly a constant that still falls back to the prior without returns)
  rho_i(D)       exp(-|D| / l_i), the correlation of process i over a distance D; rho = rho_e(ds) node to node
  Window:        e is held at the nodes p_j = j ds (the floor's grid) from BACK_NODES behind the vehicle to
                 estimator.window_ahead_m ahead of it, n nodes: the state z = [b, e_j0 .. e_j0+n-1], estimate
                 z_hat, covariance P ((n+1) x (n+1)). Prior: P_bb = sigma_b^2, P_e = sigma_e^2 rho^|j - j'|.
  Propagation    to the vehicle's p_v: b_hat <- rho_b b_hat and its row of P by rho_b, P_bb += sigma_b^2 (1 -
                 rho_b^2) (D = p_v - p_k); the window slides with the vehicle: nodes that fall behind are dropped
                 (marginalised), nodes that come into it ahead are the Gauss-Markov continuation of the last one,
                 e_new = rho e_last + w: mean rho e_hat_last, covariance rho P[:, last], variance
                 rho^2 P_last + sigma_e^2 (1 - rho^2). Exact for the two processes: no approximation enters here.
  A return:      the vehicle at (p_v, h_v), a beam at beta from nadir (its mounting plus the pitch offset flown),
                 range r: it hit the ground at p_m = p_v + r sin(beta), z_m = h_v - r cos(beta).
                 y = z_m - d(p_m) = b + e(p_m) + v with e(p_m) = (1 - w) e_j + w e_j+1 + bridge,
                 p_m = (j + w) ds: H = [1 at b, 1 - w at e_j, w at e_j+1],
                 R = (sigma_r cos beta)^2 + sigma_e^2 (2 ds / l_e) w (1 - w) (the process between two nodes, as a
                 Brownian bridge: ds << l_e). The forward beam's footprint, far ahead, updates the nodes there.
  Update:        nu = y - H z_hat, S = H P H' + R; nu^2 > gamma^2 S is an outlier (gate, estimator.gate_sigma);
                 else with P h = P H': z_hat += (P h) nu / S, P -= (P h)(P h)' / S
  Step:          a run of rejected returns of one beam that agree (estimator.py) is a step of the ground (canopy,
                 an offset of the DEM): the nodes from one before its first footprint to the end of the window
                 take a common variance of the run's mean innovation squared (P += nu_bar^2 on that block: the
                 step is taken to go on ahead until returns from there say otherwise) and the run is fused
  Estimate:      at a node delta_hat_j = b_hat + e_hat_j, sigma_j^2 = P_bb + 2 P_bj + P_jj, linear between nodes;
                 beyond the window at D from its end node k (ahead, or behind the first):
                 delta_hat = rho_b(D) b_hat + rho_e(D) e_hat_k,
                 sigma^2 = a' P_(b,k) a + sigma_b^2 (1 - rho_b(D)^2) + sigma_e^2 (1 - rho_e(D)^2), a = [rho_b, rho_e]:
                 far ahead of the returns the estimate decays to the DEM, and its uncertainty grows to the prior's,
                 over the correlation length. g_hat(p) = d(p) + delta_hat(p).
  For the OCP:   G(p) = g_hat(p) - h_t(p) on the floor window (added to h_r: h_r = g_hat + h_c), and the floor
                 F_hat(p) = F(p) + delta_hat(p) + k sigma(p) + m, k = estimator.floor_sigma_factor and m the
                 margin of a DEM mismatch (estimator.py): the floor keeps h_min plus k standard deviations of the
                 estimate at every point ahead. The path plan's altitudes move by G too (`shifted_plan`).
  Unseen ground: the floor adds a_u(p) min(1, sigma(p) / sigma_0) (sigma_0 the prior's RMS), with
                 a_u(p) = clip(a - R max(s_g - s(p), 0), 0, a): a = estimator.unseen_allowance_m, R the forward
                 beam's reach ahead (estimator.py), s_g = estimator.unseen_grade, s(p) the DEM's grade over
                 GRADE_BASE_M around p. Ground the beam first sees R ahead leaves the vehicle R to climb over
                 what it finds there; where the terrain already climbs at s_g or more the vehicle has no such
                 climb to spare, so the floor keeps the whole allowance on the DEM's steep climbs only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

# The base (m) of the DEM grade s(p) the unseen allowance looks at: about a 90 m DEM's cell, so one
# cell's noise does not decide it.
GRADE_BASE_M = 100.0

__all__ = ["GroundPrior", "WindowFilter", "WindowState", "GroundEstimate", "EstimatedFloor", "dem_profile"]


@dataclass(frozen=True, eq=False)
class GroundPrior:
    """What the guidance knows of the ground along one path: the terrain model (length_m, coefficients, h_t),
    its clearance floor (FloorProfile) and the DEM's profile d_i at the floor's samples p_i."""

    terrain: object
    floor: object
    dem_m: np.ndarray
    residual_m: np.ndarray = field(init=False, repr=False)   # d_i - h_t(p_i): the series' own error

    def __post_init__(self) -> None:
        d = np.array(self.dem_m, dtype=float).reshape(-1)
        if d.shape != self.floor.values.shape or not np.all(np.isfinite(d)):
            raise ValueError(f"the DEM profile needs {self.floor.values.size} finite values (one per floor sample), "
                             f"got {d.size}")
        d.setflags(write=False)
        r = d - np.asarray(self.terrain.h_t(self.floor.p_x_m), dtype=float)
        r.setflags(write=False)
        object.__setattr__(self, "dem_m", d)
        object.__setattr__(self, "residual_m", r)

    @property
    def spacing_m(self) -> float:
        return self.floor.spacing_m

    def dem_at(self, p) -> np.ndarray:
        """d(p), held beyond the ends."""
        return np.interp(np.asarray(p, dtype=float), self.floor.p_x_m, self.dem_m)

    def residual_at(self, p) -> np.ndarray:
        """d(p) - h_t(p) on the floor's samples, linear between them."""
        return np.interp(np.asarray(p, dtype=float), self.floor.p_x_m, self.residual_m)


def dem_profile(fit, floor) -> np.ndarray:
    """d_i: the DEM along a TerrainFit's path at the floor's samples (clamped to [0, L])."""
    from .profile import dem_elevation_along

    return dem_elevation_along(fit, floor.p_x_m)


BACK_NODES = 2   # nodes of the window behind the vehicle's node


class WindowFilter:
    """The Kalman filter of delta = b + e on the window of nodes (module docstring)."""

    def __init__(self, params, spacing_m: float):
        self.ds = float(spacing_m)
        self.sigma = np.array([params.bias_sigma_m, params.error_sigma_m])
        self.length = np.array([params.bias_correlation_m, params.correlation_length_m])
        self.rho = math.exp(-self.ds / self.length[1])
        self.n = BACK_NODES + 1 + max(1, math.ceil(params.window_ahead_m / self.ds))
        self.z = np.zeros(self.n + 1)
        self.P = np.zeros((self.n + 1, self.n + 1))
        self.reset(0.0)

    def _error_block(self, n: int) -> np.ndarray:
        k = np.arange(n)
        return self.sigma[1] ** 2 * self.rho ** np.abs(np.subtract.outer(k, k))

    def reset(self, p_v: float = 0.0, keep_bias: bool = False) -> None:
        """Back to the prior around p_v; with keep_bias the bias and its variance stay (a new path)."""
        b, P_bb = (self.z[0], self.P[0, 0]) if keep_bias else (0.0, self.sigma[0] ** 2)
        self.z = np.zeros(self.n + 1)
        self.z[0] = b
        self.P = np.zeros((self.n + 1, self.n + 1))
        self.P[0, 0] = P_bb
        self.P[1:, 1:] = self._error_block(self.n)
        self.p_k = float(p_v)
        self.j0 = math.floor(p_v / self.ds) - BACK_NODES

    def propagate(self, p_v: float) -> None:
        if p_v != self.p_k:  # (the beams of one instant share p_v: nothing moves between them)
            rb = math.exp(-abs(p_v - self.p_k) / self.length[0])
            self.z[0] *= rb
            self.P[0, :] *= rb
            self.P[:, 0] *= rb
            self.P[0, 0] += self.sigma[0] ** 2 * (1.0 - rb * rb)
            self.p_k = float(p_v)
        shift = math.floor(p_v / self.ds) - BACK_NODES - self.j0
        if shift == 0:
            return
        if abs(shift) >= self.n:
            self.reset(p_v, keep_bias=True)
            return
        keep = np.r_[0, (np.arange(shift, self.n) if shift > 0 else np.arange(0, self.n + shift)) + 1]
        self.z, self.P = self.z[keep], self.P[np.ix_(keep, keep)]
        for _ in range(abs(shift)):
            self._extend(ahead=shift > 0)
        self.j0 += shift

    def _extend(self, ahead: bool) -> None:
        """One node more at the window's end (or its start), the Gauss-Markov continuation of its neighbour."""
        k = len(self.z) - 1 if ahead else 1
        row = self.rho * self.P[k, :]
        var = self.rho ** 2 * self.P[k, k] + self.sigma[1] ** 2 * (1.0 - self.rho ** 2)
        m = len(self.z)
        P = np.empty((m + 1, m + 1))
        at = m if ahead else 1
        others = [i for i in range(m + 1) if i != at]
        P[np.ix_(others, others)] = self.P
        P[at, others] = P[others, at] = row
        P[at, at] = var
        self.P = P
        self.z = np.insert(self.z, at, self.rho * self.z[k])

    def observation(self, p_m: float) -> tuple[np.ndarray, np.ndarray, float] | None:
        """(state indices, H at them, bridge variance) of delta at p_m; None outside the window."""
        u = p_m / self.ds - self.j0
        j = math.floor(u)
        if j < 0 or j + 1 > self.n - 1:
            return None
        w = u - j
        bridge = self.sigma[1] ** 2 * 2.0 * self.ds / self.length[1] * w * (1.0 - w)
        return np.array([0, j + 1, j + 2]), np.array([1.0, 1.0 - w, w]), bridge

    def innovation(self, y: float, idx: np.ndarray, h: np.ndarray, var: float) -> tuple[float, float, np.ndarray]:
        """(nu, S, P h) of a measurement y = h . z[idx] + noise of variance var."""
        ph = self.P[:, idx] @ h
        return float(y - h @ self.z[idx]), float(h @ ph[idx] + var), ph

    def update(self, nu: float, S: float, ph: np.ndarray) -> None:
        self.z += ph * (nu / S)
        self.P -= np.outer(ph, ph) / S

    def widen(self, p_lo: float, var_m2: float) -> None:
        """A step of the ground from p_lo on: the nodes from one before it to the end of the window take var_m2
        more, in common (the step is taken to go on ahead until returns from there say otherwise)."""
        lo = min(max(0, math.floor(p_lo / self.ds) - self.j0 - 1), self.n - 1)
        sel = np.arange(lo, self.n) + 1
        self.P[np.ix_(sel, sel)] += var_m2

    def delta_at_vehicle(self, p_v: float) -> float:
        obs = self.observation(p_v)
        return float(self.z[0] + self.z[1 + BACK_NODES]) if obs is None else float(obs[1] @ self.z[obs[0]])

    def snapshot(self) -> "WindowState":
        P, z = self.P, self.z
        e = np.arange(1, self.n + 1)
        var = P[0, 0] + 2.0 * P[0, e] + P[e, e]
        return WindowState(p_nodes=(self.j0 + np.arange(self.n)) * self.ds, delta=z[0] + z[e],
                           sigma=np.sqrt(np.maximum(var, 0.0)), b=float(z[0]), P_bb=float(P[0, 0]),
                           first=(float(z[1]), float(P[0, 1]), float(P[1, 1])),
                           last=(float(z[-1]), float(P[0, -1]), float(P[-1, -1])))


@dataclass(frozen=True, eq=False)
class WindowState:
    """The filter's estimate at one instant: nodes, delta_hat and sigma at them, and what extrapolates beyond
    the window: b_hat, P_bb and (e_hat, P_b e, P_ee) of its first and last node."""

    p_nodes: np.ndarray
    delta: np.ndarray
    sigma: np.ndarray
    b: float
    P_bb: float
    first: tuple
    last: tuple


@dataclass(frozen=True, eq=False)
class GroundEstimate:
    """The ground ahead for one solve: the filter's WindowState, the prior, and the floor's extra margin m.
    `offset_at` is what GuidanceOCP.solve(ground=) adds to h_r; `floor` is the floor it keeps (module doc)."""

    prior: GroundPrior
    state: WindowState
    sigma: np.ndarray          # prior std devs (sigma_b, sigma_e)
    length: np.ndarray         # correlation lengths (l_b, l_e)
    floor_sigma_factor: float
    margin_m: float = 0.0
    smoothing_m: float = 0.0   # the width of the average G takes (estimator.reference_smoothing_m)
    unseen_m: float = 0.0      # a (estimator.unseen_allowance_m): kept over ground not yet seen
    reach_m: float = 0.0       # R: how far ahead the forward beam sees the ground (0: no forward beam)
    unseen_grade: float = 0.0  # s_g (estimator.unseen_grade)

    def _terms(self, p) -> tuple[np.ndarray, np.ndarray]:
        shape = np.shape(p)
        p = np.atleast_1d(np.asarray(p, dtype=float)).ravel()
        w = self.state
        delta = np.interp(p, w.p_nodes, w.delta)
        sigma = np.interp(p, w.p_nodes, w.sigma)
        for side, edge, beyond in ((w.last, w.p_nodes[-1], p > w.p_nodes[-1]),
                                   (w.first, w.p_nodes[0], p < w.p_nodes[0])):
            if np.any(beyond):
                e, P_be, P_ee = side
                D = np.abs(p[beyond] - edge)
                rb, re = np.exp(-D / self.length[0]), np.exp(-D / self.length[1])
                delta[beyond] = rb * w.b + re * e
                var = (rb * rb * w.P_bb + 2.0 * rb * re * P_be + re * re * P_ee
                       + self.sigma[0] ** 2 * (1.0 - rb * rb) + self.sigma[1] ** 2 * (1.0 - re * re))
                sigma[beyond] = np.sqrt(np.maximum(var, 0.0))
        return delta.reshape(shape), sigma.reshape(shape)

    def delta_at(self, p) -> np.ndarray:
        """delta_hat(p): the estimated error of the DEM."""
        return self._terms(p)[0]

    def sigma_at(self, p) -> np.ndarray:
        return self._terms(p)[1]

    def ground_at(self, p) -> np.ndarray:
        """g_hat(p) = d(p) + delta_hat(p)."""
        return self.prior.dem_at(p) + self.delta_at(p)

    def offset_at(self, p) -> np.ndarray:
        """G(p): the estimated ground's offset from the terrain model (OCP table G), g_hat - h_t averaged over
        +-smoothing_m / 2 (module docstring)."""
        p = np.asarray(p, dtype=float)
        half = int(round(0.5 * self.smoothing_m / self.prior.spacing_m))
        q = p[..., None] + self.prior.spacing_m * np.arange(-half, half + 1)
        return (self.prior.residual_at(q) + self.delta_at(q)).mean(axis=-1)

    def floor_margin_at(self, p) -> np.ndarray:
        """delta_hat(p) + k sigma(p) + m + a_u(p) min(1, sigma / sigma_0): what the estimated floor adds to the
        DEM's."""
        delta, sigma = self._terms(p)
        out = delta + self.floor_sigma_factor * sigma + self.margin_m
        if self.unseen_m:
            out = out + self.unseen_allowance_at(p) * np.minimum(sigma / math.hypot(*self.sigma), 1.0)
        return out

    def unseen_allowance_at(self, p) -> np.ndarray:
        """a_u(p) (module docstring): the allowance over unseen ground at p before its sigma scaling."""
        p = np.asarray(p, dtype=float)
        half = 0.5 * GRADE_BASE_M
        grade = (self.prior.dem_at(p + half) - self.prior.dem_at(p - half)) / GRADE_BASE_M
        spare = self.reach_m * np.maximum(self.unseen_grade - grade, 0.0)
        return np.clip(self.unseen_m - spare, 0.0, self.unseen_m)

    @property
    def floor(self) -> "EstimatedFloor":
        return EstimatedFloor(self)

    def shifted_plan(self, plan):
        """The path plan (core/guidance/plan.py PlanProfile, flown over the terrain model) moved onto the
        estimated ground: its altitudes raised by G(p), as h_r is, so that its terminal target and tube do not
        pull the vehicle back to the DEM. None stays None."""
        if plan is None or not getattr(plan, "success", False):
            return plan
        import dataclasses

        x = np.array(plan.x, dtype=float)
        x[:, 1] += self.offset_at(x[:, 0])
        return dataclasses.replace(plan, x=x)


@dataclass(frozen=True, eq=False)
class EstimatedFloor:
    """F_hat (module docstring) with the FloorProfile interface the OCP and the fallback use."""

    estimate: GroundEstimate

    @property
    def base(self):
        return self.estimate.prior.floor

    @property
    def spacing_m(self) -> float:
        return self.base.spacing_m

    @property
    def length_m(self) -> float:
        return self.base.length_m

    @property
    def p_x_m(self) -> np.ndarray:
        return self.base.p_x_m

    @property
    def values(self) -> np.ndarray:
        return self.base.values + self.estimate.floor_margin_at(self.base.p_x_m)

    def at(self, p_x) -> np.ndarray:
        return self.base.at(p_x) + self.estimate.floor_margin_at(p_x)

    def window(self, p_x: float, count: int) -> tuple[float, np.ndarray]:
        f0, table = self.base.window(p_x, count)
        return f0, table + self.estimate.floor_margin_at(f0 + self.spacing_m * np.arange(count))
