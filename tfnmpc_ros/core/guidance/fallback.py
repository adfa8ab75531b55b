"""What the guidance commands when the NMPC cannot be trusted: the previous plan, then a safe command.

Math names as in model.py: x = [p_x, h, V_T, gamma], u = [u1, u2] (N), m mass, V_bar nominal speed.
With the prediction model of eq (29), V_T' = u1 / m and gamma' = u2 / (m V_T), so speed and path angle
are driven independently by u1 and u2.

Safe command (`safe_command`): hold V_bar and climb, inside the input bounds.
  u1 = clip(m (V_bar - V_T) / speed_tau_s, u1_lo, u1_hi)
  u2 = clip(m V_T (gamma_c - gamma) / gamma_tau_s, u2_min, u2_hi)
with the target path angle gamma_c >= climb_rad > 0. It never pushes toward the terrain: while the
vehicle is not climbing at least gamma_c, u2 >= 0 (nose never lowered); above gamma_c it only lowers the
nose back to gamma_c, which is still a climb. With a clearance floor `floor_fn` (vectorised
p_x [m] -> required minimum altitude [m], terrain floor + h_min), gamma_c is raised to the path angle that
clears the floor over the look-ahead distance (plus the distance needed to rotate to it at full u2),
up to max_climb_rad; when even that does not clear it, u2 is at its upper bound.

Previous plan (`plan_input`): the input of the last good solution at elapsed time e since that solution's
state, following its time grid `t` (non-uniform grids allowed; uniform k dt when the solution has no `t`).
The plan is usable while e < t[-1] and for at most N command periods.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..vehicle.point_mass import input_bounds
from ..params import VehicleParams

FloorFn = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class SafeCommandSettings:
    climb_rad: float = 0.05          # smallest target climb angle (about 2.9 deg)
    max_climb_rad: float = 0.35      # largest target climb angle the floor may ask for (about 20 deg)
    speed_tau_s: float = 2.0         # time constant of the speed hold
    gamma_tau_s: float = 1.0         # time constant of the path-angle hold
    lookahead_s: float = 15.0        # floor look-ahead, in seconds of flight at the current speed
    lookahead_points: int = 64       # floor samples over the look-ahead
    margin_m: float = 2.0            # extra height over the floor the target angle aims for

    def __post_init__(self) -> None:
        if not 0 < self.climb_rad <= self.max_climb_rad < math.pi / 2:
            raise ValueError(f"safe command: need 0 < climb_rad ({self.climb_rad}) <= max_climb_rad "
                             f"({self.max_climb_rad}) < pi/2")
        for name in ("speed_tau_s", "gamma_tau_s", "lookahead_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"safe command: {name} must be > 0, got {getattr(self, name)}")
        if self.lookahead_points < 1 or not self.margin_m >= 0:
            raise ValueError("safe command: lookahead_points must be >= 1 and margin_m >= 0")


@dataclass(frozen=True)
class SafeCommand:
    u: np.ndarray            # (2,) [u1, u2] in N, inside the input bounds
    gamma_target_rad: float  # gamma_c
    floor_clear: bool        # True when no floor or gamma_c <= max_climb_rad clears it


def required_climb_angle(x, floor_fn: FloorFn, settings: SafeCommandSettings, gamma_rate_max: float) -> float:
    """Smallest path angle that keeps h above floor_fn over the look-ahead (may exceed max_climb_rad).

    While the nose rotates from gamma up to a target at gamma_rate_max the vehicle covers about
    V_T * (gamma_c - gamma) / gamma_rate_max metres with little gain, so that distance is taken off
    each sample's run before the angle is computed.
    """
    p_x, h, V_T, gamma = (float(v) for v in x)
    D = max(V_T, 1.0) * settings.lookahead_s
    s = D * np.arange(1, settings.lookahead_points + 1) / settings.lookahead_points
    need = np.asarray(floor_fn(p_x + s), dtype=float).reshape(-1) + settings.margin_m - h
    here = float(np.asarray(floor_fn(np.array([p_x])), dtype=float).reshape(-1)[0]) - h
    if not (np.all(np.isfinite(need)) and math.isfinite(here)):
        return math.inf  # floor unknown ahead: climb as hard as allowed
    if here > 0:
        return math.inf  # already below the floor
    gamma_c = settings.climb_rad
    for _ in range(3):  # the rotation distance depends on the target: a few fixed-point passes
        rot = max(V_T, 1.0) * max(gamma_c - gamma, 0.0) / gamma_rate_max
        run = np.maximum(s - rot, 1e-3)
        gamma_new = float(np.max(np.arctan2(need, run)))
        gamma_new = max(gamma_new, settings.climb_rad)
        if gamma_new <= gamma_c + 1e-9:
            break
        gamma_c = gamma_new
    return gamma_c


def safe_command(x, vehicle: VehicleParams, floor_fn: FloorFn | None = None,
                 settings: SafeCommandSettings = SafeCommandSettings()) -> SafeCommand:
    """The safe command at state x = [p_x, h, V_T, gamma] (finite, V_T > 0)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (4,) or not np.all(np.isfinite(x)) or x[2] <= 0:
        raise ValueError(f"safe command needs a finite state with V_T > 0, got {x.tolist()}")
    lo, hi = input_bounds(vehicle)
    m = vehicle.mass_kg
    V_T, gamma = float(x[2]), float(x[3])
    gamma_rate_max = max(hi[1], 1e-9) / (m * V_T)
    gamma_c, clear = settings.climb_rad, True
    if floor_fn is not None:
        req = required_climb_angle(x, floor_fn, settings, gamma_rate_max)
        clear = req <= settings.max_climb_rad
        gamma_c = min(max(req, settings.climb_rad), settings.max_climb_rad)
    u1 = m * (vehicle.nominal_speed_mps - V_T) / settings.speed_tau_s
    u2 = m * V_T * (gamma_c - gamma) / settings.gamma_tau_s
    if not clear:
        u2 = hi[1]
    # Never toward the terrain: below the target climb the nose only goes up.
    u2_min = lo[1] if gamma > gamma_c else max(lo[1], 0.0)
    u = np.array([min(max(u1, lo[0]), hi[0]), min(max(u2, u2_min), hi[1])])
    return SafeCommand(u=u, gamma_target_rad=gamma_c, floor_clear=clear)


def plan_times(sol, dt: float) -> np.ndarray:
    """Times of sol.X relative to X[0] (s): sol.t when the solution has one, else k dt."""
    n = int(np.asarray(sol.U).shape[0])
    t = getattr(sol, "t", None)
    return np.arange(n + 1) * dt if t is None else np.asarray(t, dtype=float).reshape(-1)


def plan_input(sol, elapsed_s: float, dt: float) -> np.ndarray | None:
    """Planned input of `sol` at `elapsed_s` after its state, or None when the plan is used up.

    Zero-order hold on the plan's grid: u_k for t_k <= e < t_{k+1}. The plan lasts while e < t[-1] and
    for at most N command periods (e < N dt); a non-finite planned input also ends it.
    """
    U = np.asarray(sol.U, dtype=float)
    n = U.shape[0]
    t = plan_times(sol, dt)
    e = float(elapsed_s)
    if not (math.isfinite(e) and 0 <= e + 1e-9 and e < t[-1] - 1e-9 and e < n * dt - 1e-9):
        return None
    k = int(np.searchsorted(t, e + 1e-9, side="right") - 1)
    k = min(max(k, 0), n - 1)
    u = U[k]
    return u.copy() if np.all(np.isfinite(u)) else None


def usable_solution(sol, vehicle: VehicleParams, tol: float = 1e-8) -> str | None:
    """None if `sol` may be flown; else why not (failed status, non-finite or out-of-bounds input)."""
    if not getattr(sol, "success", False):
        return f"solver status {getattr(sol, 'status', 'unknown')}"
    u0 = np.asarray(sol.u0, dtype=float).reshape(-1)
    if u0.shape != (2,) or not np.all(np.isfinite(u0)):
        return "non-finite command"
    if not (np.all(np.isfinite(np.asarray(sol.U))) and np.all(np.isfinite(np.asarray(sol.X)))):
        return "non-finite plan"
    lo, hi = input_bounds(vehicle)
    if np.any(u0 < lo - tol) or np.any(u0 > hi + tol):
        return f"command {u0.tolist()} outside the input bounds"
    return None


def clip_to_bounds(u, vehicle: VehicleParams) -> np.ndarray:
    """u clipped into the input bounds (round-off of a good solve)."""
    lo, hi = input_bounds(vehicle)
    return np.minimum(np.maximum(np.asarray(u, dtype=float), lo), hi)


def state_problem(x) -> str | None:
    """None for a usable guidance state [p_x, h, V_T, gamma]; else why it is rejected."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (4,) or not np.all(np.isfinite(x)):
        return f"non-finite state {x.tolist()}"
    if x[2] <= 0:
        return f"V_T = {x[2]} m/s <= 0"
    if abs(x[3]) >= math.pi / 2:
        return f"|gamma| = {abs(x[3]):.3f} rad >= pi/2"
    return None


def predict_state(x, u, duration_s: float, vehicle: VehicleParams, step_s: float) -> np.ndarray:
    """x propagated `duration_s` ahead with u held (prediction model, RK4 steps <= step_s)."""
    from ..vehicle.point_mass import f_d

    x = np.asarray(x, dtype=float).reshape(-1).copy()
    remaining = float(duration_s)
    while remaining > 1e-12:
        h = min(step_s, remaining)
        x = np.asarray(f_d(x, np.asarray(u, dtype=float), vehicle, h), dtype=float).reshape(-1)
        remaining -= h
    return x


def choose_command(sol, why: str | None, plan, plan_age_s: float, x, vehicle: VehicleParams, dt: float,
                   floor_fn: FloorFn | None = None) -> tuple[np.ndarray, str]:
    """The command to fly and its mode, given this tick's solve result.

    sol, why: the solution and usable_solution(sol) (why is not None when it must not be flown);
    plan: the last good solution, computed plan_age_s ago (or None); x: the state of this tick.
    Returns (u, "nmpc") for a good solve, (u, "plan") while the previous plan lasts, else
    (u, "safe"). u is finite and inside the input bounds in every case.
    """
    if why is None:
        return clip_to_bounds(sol.u0, vehicle), "nmpc"
    u = plan_input(plan, plan_age_s, dt) if plan is not None else None
    if u is not None:
        return clip_to_bounds(u, vehicle), "plan"
    return safe_command(x, vehicle, floor_fn).u, "safe"
