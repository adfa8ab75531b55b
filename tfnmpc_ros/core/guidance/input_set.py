"""The input constraint set the guidance OCP really has, as one object for everything that checks or
makes a command exact (the fallback state machine, the closed loop, the guidance node, the replay check).

Math names: x = [p_x, h, V_T, gamma] (guidance state), u = [u1, u2] (N), T = [T_R, T_F] (N),
dtheta the pitch offset from the held attitude the command is flown with (rad; the envelope model's
third input, 0 with the attitude held): the thrusts a u needs depend on the attitude it is flown at.

  guidance.input_constraints = "paper": the box u_lo <= u <= u_hi of eq (26)-(27)
      problem(x, u): u outside the box by more than tol_n;  make_exact(x, u) = clip(u, u_lo, u_hi)
  guidance.input_constraints = "exact": T_lo <= T(x, u) <= T_hi (core/vehicle/exact_limits.py), no box
      problem(x, u): T(x, u) outside [T_lo, T_hi] by more than tol_n;  make_exact(x, u) = limits.project(x, u)

tol_n (N) is the solver's constraint tolerance scaled by the size of the bounded quantity: the OCP's
own solve meets its constraints to the solver tolerance (IPOPT's tol; the SQP's tol_pr for sqp / rti),
which is relative to the constraint values, so tol_n = max(tol, 1e-12) * max(1, max |bound|). A
command the OCP returned within that is a good solve; make_exact then moves it at most tol_n.
"""

from __future__ import annotations

import numpy as np

from ..params import GuidanceParams, VehicleParams
from ..vehicle.point_mass import input_bounds


def solver_tolerance(guidance: GuidanceParams | None) -> float:
    """The constraint tolerance of the solver `guidance.solver` (module doc)."""
    from .solvers import SolverOptions

    if guidance is None:
        return SolverOptions().tolerance
    return guidance.tolerance if guidance.solver == "ipopt" else SolverOptions().sqp_tolerance


def _scaled(tol: float, bounds) -> float:
    return max(float(tol), 1e-12) * max(1.0, float(np.max(np.abs(np.concatenate(bounds)))))


class BoxInputSet:
    """The paper's box on u (eq 26-27)."""

    kind = "paper"

    def __init__(self, vehicle: VehicleParams, tol: float | None = None):
        self.lo, self.hi = input_bounds(vehicle)
        self.tol_n = _scaled(solver_tolerance(None) if tol is None else tol, (self.lo, self.hi))

    def problem(self, x, u, dtheta: float = 0.0) -> str | None:
        """None if u is inside the box to tol_n; else why not."""
        u = np.asarray(u, dtype=float).reshape(-1)
        if np.any(u < self.lo - self.tol_n) or np.any(u > self.hi + self.tol_n):
            return (f"command {np.round(u, 3).tolist()} outside the input bounds "
                    f"[{np.round(self.lo, 3).tolist()}, {np.round(self.hi, 3).tolist()}] (eq 26-27)")
        return None

    def make_exact(self, x, u, dtheta: float = 0.0) -> np.ndarray:
        return np.minimum(np.maximum(np.asarray(u, dtype=float), self.lo), self.hi)


class ExactInputSet:
    """The exact thrust rows T_lo <= T(x, u) <= T_hi (exact_limits.ExactThrustLimits)."""

    kind = "exact"

    def __init__(self, limits, tol: float | None = None):
        self.limits = limits
        self.tol_n = _scaled(solver_tolerance(None) if tol is None else tol, (limits.T_lo, limits.T_hi))

    def problem(self, x, u, dtheta: float = 0.0) -> str | None:
        """None if T(x, u) is within the thrust limits to tol_n; else why not."""
        excess = float(np.max(self.limits.excess(np.asarray(x, float), np.asarray(u, float), dtheta)))
        if not excess <= self.tol_n:
            T = np.asarray(self.limits.thrusts(np.asarray(x, float), np.asarray(u, float), dtheta), dtype=float)
            return (f"command {np.round(np.asarray(u, float), 3).tolist()} needs thrusts "
                    f"{np.round(T.reshape(-1), 3).tolist()} N outside the limits "
                    f"[{self.limits.T_lo.tolist()}, {self.limits.T_hi.tolist()}] by {excess:.3g} N")
        return None

    def make_exact(self, x, u, dtheta: float = 0.0) -> np.ndarray:
        return np.asarray(self.limits.project(np.asarray(x, float), u, dtheta), dtype=float)


def input_set_for(vehicle: VehicleParams, guidance: GuidanceParams | None = None, limits=None):
    """The input set of an OCP with exact limits `limits` (or None: the paper's box) and the solver
    tolerance of `guidance`."""
    tol = solver_tolerance(guidance)
    return BoxInputSet(vehicle, tol) if limits is None else ExactInputSet(limits, tol)
