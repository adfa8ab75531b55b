"""Wind for the longitudinal truth model: steady head/tail wind plus Dryden turbulence, and the
seeded noise of the published state.

Math names:
  x                 downrange p_x (m), the coordinate the frozen turbulence field is laid out along
  W_x, W_h          wind velocity along +p_x and up (m/s); a headwind is W_x < 0
  u_g, w_g          longitudinal and vertical turbulence (m/s), part of W_x and W_h
  sigma_u, sigma_w  turbulence intensities (standard deviations, m/s)
  L_u, L_w          turbulence scale lengths (m)
  Omega             spatial frequency (rad/m);  xi  spatial separation (m)
  W_20              wind speed at 6 m (20 ft) that sets the intensity
  h                 height above ground used for the scale lengths (m); h_ft the same in feet

Dryden spectra (MIL-F-8785C, MIL-HDBK-1797), one-sided in Omega:
  Phi_u(Omega) = sigma_u^2 (2 L_u / pi) / (1 + (L_u Omega)^2)
  Phi_w(Omega) = sigma_w^2 (L_w / pi) (1 + 3 (L_w Omega)^2) / (1 + (L_w Omega)^2)^2
with autocorrelations R_u(xi) = sigma_u^2 exp(-xi / L_u) and
R_w(xi) = sigma_w^2 (1 - xi / (2 L_w)) exp(-xi / L_w).
Low-altitude model (h < 1000 ft): L_w = h, L_u = h_ft / (0.177 + 0.000823 h_ft)^1.2 ft,
sigma_w = 0.1 W_20, sigma_u = sigma_w / (0.177 + 0.000823 h_ft)^0.4.

Frozen field (Taylor's hypothesis, as the specifications assume): the turbulence is a function of
downrange only, generated on a grid of spacing dx by the exact discretisation of the shaping filters
(first order for u_g, second order for w_g; transition matrix and noise covariance from the matrix
exponential), started in its stationary distribution, and interpolated linearly in between. The grid is
extended in fixed chunks from a seeded generator, so the same seed gives the same field whatever part
of it a flight visits. Gust gradients enter the truth model through dW/dx * p_x_dot; the rotational
gust q_g is neglected.
"""

from __future__ import annotations

import math

import numpy as np

from ..params import TruthParams

FT = 0.3048
_CHUNK = 4096
_X_START = -64.0  # m: the field starts a little behind the path start


def low_altitude_turbulence(w20_mps: float, height_m: float) -> dict:
    """MIL-F-8785C low-altitude intensities and scale lengths (module docstring), SI units."""
    h_ft = height_m / FT
    base = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20_mps
    return {"sigma_u": sigma_w / base ** 0.4, "sigma_w": sigma_w,
            "L_u": h_ft / base ** 1.2 * FT, "L_w": height_m}


def _discretise(A: np.ndarray, dx: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact (Ad, Qd) of dz/dx = A z + e_last * white noise over dx (Van Loan)."""
    from scipy.linalg import expm

    n = A.shape[0]
    G = np.zeros((n, 1))
    G[-1, 0] = 1.0
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -A
    M[:n, n:] = G @ G.T
    M[n:, n:] = A.T
    F = expm(M * dx)
    Ad = F[n:, n:].T
    Qd = Ad @ F[:n, n:]
    return Ad, 0.5 * (Qd + Qd.T)


class _ShapedProcess:
    """One turbulence component on the grid: z_{k+1} = Ad z_k + chol(Qd) n_k, value = c z."""

    def __init__(self, A: np.ndarray, C: np.ndarray, sigma: float, dx: float, rng: np.random.Generator):
        from scipy.linalg import solve_discrete_lyapunov

        self.Ad, Qd = _discretise(A, dx)
        P = solve_discrete_lyapunov(self.Ad, Qd)
        self.c = C * (sigma / math.sqrt(float(C @ P @ C))) if sigma > 0 else C * 0.0
        self.Lq = np.linalg.cholesky(Qd + 1e-300 * np.eye(len(C)))
        self.rng = rng
        self.z = np.linalg.cholesky(P) @ rng.standard_normal(len(C))
        self.values = np.zeros(0)

    def extend(self) -> None:
        n = len(self.c)
        noise = self.rng.standard_normal((_CHUNK, n))
        out = np.empty(_CHUNK)
        z = self.z
        for k in range(_CHUNK):
            out[k] = self.c @ z
            z = self.Ad @ z + self.Lq @ noise[k]
        self.z = z
        self.values = np.concatenate([self.values, out])


class DrydenField:
    """Frozen Dryden turbulence (u_g, w_g) along downrange."""

    def __init__(self, sigma_u: float, L_u: float, sigma_w: float, L_w: float, dx: float,
                 seed: int):
        rng_u, rng_w = (np.random.default_rng(s) for s in np.random.SeedSequence([seed, 1]).spawn(2))
        self.dx = dx
        self.sigma_u, self.L_u, self.sigma_w, self.L_w = sigma_u, L_u, sigma_w, L_w
        self.u = _ShapedProcess(np.array([[-1.0 / L_u]]), np.array([1.0]), sigma_u, dx, rng_u)
        a = 1.0 / L_w
        # (1 + sqrt(3) L s) / (1 + L s)^2 in controllable canonical form
        A_w = np.array([[0.0, 1.0], [-a * a, -2.0 * a]])
        C_w = np.array([a * a, math.sqrt(3.0) * a])
        self.w = _ShapedProcess(A_w, C_w, sigma_w, dx, rng_w)

    def samples(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """The first n grid values of (u_g, w_g) (grid x_k = -64 m + k dx)."""
        while len(self.u.values) < n:
            self.u.extend()
            self.w.extend()
        return self.u.values[:n], self.w.values[:n]

    def at(self, x: float) -> tuple[float, float, float, float]:
        """(u_g, w_g, du_g/dx, dw_g/dx) at downrange x, linear between grid points."""
        s = (max(x, _X_START) - _X_START) / self.dx
        k = int(s)
        if k + 2 > len(self.u.values):
            self.samples(k + 2)
        fr = s - k
        u0, u1 = self.u.values[k], self.u.values[k + 1]
        w0, w1 = self.w.values[k], self.w.values[k + 1]
        return (u0 + fr * (u1 - u0), w0 + fr * (w1 - w0), (u1 - u0) / self.dx, (w1 - w0) / self.dx)


class Wind:
    """Steady wind plus optional turbulence: `at(x)` -> (W_x, W_h, dW_x/dx, dW_h/dx)."""

    def __init__(self, truth: TruthParams):
        self.steady_x = 0.0 - truth.headwind_mps
        self.turbulence = None
        if truth.turbulence_w20_mps > 0:
            p = low_altitude_turbulence(truth.turbulence_w20_mps, truth.turbulence_height_m)
            self.turbulence = DrydenField(p["sigma_u"], p["L_u"], p["sigma_w"], p["L_w"],
                                          truth.turbulence_grid_m, truth.seed)

    def at(self, x: float) -> tuple[float, float, float, float]:
        if self.turbulence is None:
            return self.steady_x, 0.0, 0.0, 0.0
        u_g, w_g, du, dw = self.turbulence.at(x)
        return self.steady_x + u_g, w_g, du, dw


class StateNoise:
    """Seeded Gaussian noise on the published guidance state [p_x, h, V_T, gamma]."""

    def __init__(self, truth: TruthParams):
        self.std = np.array([truth.noise_downrange_m, truth.noise_altitude_m, truth.noise_speed_mps,
                             truth.noise_flight_path_rad])
        self.seed = truth.seed
        self.reset()

    def reset(self) -> None:
        self.rng = np.random.default_rng(np.random.SeedSequence([self.seed, 2]))

    @property
    def enabled(self) -> bool:
        return bool(np.any(self.std > 0))

    def __call__(self, x_g: np.ndarray) -> np.ndarray:
        if not self.enabled:
            return x_g
        return x_g + self.std * self.rng.standard_normal(4)
