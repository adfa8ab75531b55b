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

The state machine (`Fallback`): one object per guidance holds the last good solution and the time of
its state; `Fallback.tick` is called once per command period and decides what is flown. The ROS-free
closed loop (core/mission/closed_loop.py), the guidance node (nodes/guidance.py) and the replay check
(bag/replay_check.py) all fly through it. Its input is the tick time t, the state x, and either the
solve result (`Solved(sol, why, budget_cut)`, why = usable_solution(sol) or why the result must not be
flown, budget_cut when the solver was stopped at the tick budget, guidance.tick_budget_s:
GuidanceSolution.budget_cut) or `NotSolved(why)` when no solve was made (no fresh state: x
is then the held state predicted forward).

  | this tick               | last good plan at age e = t - t_good | flies          | mode    | warm start | plan kept |
  |-------------------------|--------------------------------------|----------------|---------|------------|-----------|
  | good solve (why None)   | any                                  | exact(u0)      | nmpc    | kept       | this one  |
  | solve cut by the budget | plan_input(plan, e) is not None      | exact(U_k(e))  | shifted | kept       | yes       |
  |                         |   ... and tracking is safer          | exact(track(x))| track   | kept       | yes       |
  | solve cut by the budget | none, or used up                     | exact(safe(x)) | safe    | kept       | dropped   |
  |                         |   ... and tracking is safer          | exact(track(x))| track   | kept       | dropped   |
  | failed solve            | plan_input(plan, e) is not None      | exact(U_k(e))  | plan    | reset      | yes       |
  |                         |   ... and tracking is safer          | exact(track(x))| track   | reset      | yes       |
  | failed solve            | none, or used up                     | exact(safe(x)) | safe    | reset      | dropped   |
  |                         |   ... and tracking is safer          | exact(track(x))| track   | reset      | dropped   |
  | no solve (stale state)  | any                                  | exact(safe(x)) | safe    | kept       | yes       |

track(x) flies the path plan in force (`Fallback.path_plan`, set by its owner) with feedback
(plan_tracking.py); "tracking is safer": flown ahead with the prediction model for TRACK_LOOKAHEAD_S, it
keeps a margin above the floor (terrain floor + h_min) larger by more than TRACK_GAIN_M than the mode it
replaces (shifted or plan, then safe; or safe). Without a converged path plan or a floor there is no
tracking.

So from nmpc a failed solve leads to plan while the previous plan lasts (at most N periods), then to
safe; any good solve returns to nmpc, and the solve after a failed one starts cold (the OCP's warm start
is reset: `Decision.reset_warm_start`). A solve cut off by the budget did not fail, it ran out of time:
"shifted" flies the same command as "plan" (the last good solution shifted in time to this tick), but
it is its own mode so that a guidance short of compute is told apart from a failing one (counted
apart, WARN on /diagnostics), and the warm start is kept: the cut solve's iterate and multipliers are
the next solve's start, so a problem that needs more than one budget (a cold start on steep terrain)
converges over a few ticks instead of starting cold again each tick. `forget()` drops the plan (a new
terrain model, a clock reset).
The command flown is the mode's command made exact for the constraint set the OCP really has
(core/guidance/input_set.py, `InputSet.make_exact`): clipped into the paper's box on u (eq 26-27), or,
with guidance.input_constraints = exact, projected onto the exact thrust limits at the state
(`limits.project`; no box on u then). The same set judges a solve (`usable_solution`). `Decision.adjusted_n`
says how far that moved the mode's own command (u0 of the solve in NMPC mode): more than ADJUST_TOL_N
is an adjusted tick, which the closed loop counts and the node reports.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..params import VehicleParams
from ..vehicle.point_mass import input_bounds
from .input_set import BoxInputSet
from .plan_tracking import floor_margin, track_command

# A flown command further than this from the mode's own command (N) is an adjusted tick.
ADJUST_TOL_N = 1e-9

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


def _plan_index(sol, elapsed_s: float, dt: float) -> int | None:
    """The stage k of `sol`'s plan flown at `elapsed_s` after its state (`plan_input`), or None."""
    n = int(np.asarray(sol.U).shape[0])
    t = plan_times(sol, dt)
    e = float(elapsed_s)
    if not (math.isfinite(e) and 0 <= e + 1e-9 and e < t[-1] - 1e-9 and e < n * dt - 1e-9):
        return None
    k = int(np.searchsorted(t, e + 1e-9, side="right") - 1)
    return min(max(k, 0), n - 1)


def plan_input(sol, elapsed_s: float, dt: float) -> np.ndarray | None:
    """Planned input of `sol` at `elapsed_s` after its state, or None when the plan is used up.

    Zero-order hold on the plan's grid: u_k for t_k <= e < t_{k+1}. The plan lasts while e < t[-1] and
    for at most N command periods (e < N dt); a non-finite planned input also ends it.
    """
    k = _plan_index(sol, elapsed_s, dt)
    if k is None:
        return None
    u = np.asarray(sol.U, dtype=float)[k]
    return u.copy() if np.all(np.isfinite(u)) else None


def pitch_offset(sol, elapsed_s: float = 0.0, dt: float = 1.0) -> float:
    """The pitch offset dtheta (rad) `sol` plans at `elapsed_s` after its state (the same stage as
    `plan_input`); 0 for a solution without one (the attitude held)."""
    dtheta = getattr(sol, "pitch_offset_rad", None)
    if dtheta is None:
        return 0.0
    k = _plan_index(sol, elapsed_s, dt) if elapsed_s > 0 else 0
    return float(np.asarray(dtheta, dtype=float)[k or 0])


def as_input_set(inputs):
    """An InputSet (input_set.py) as is; a VehicleParams as the paper's box of that vehicle."""
    return BoxInputSet(inputs) if isinstance(inputs, VehicleParams) else inputs


def usable_solution(sol, inputs) -> str | None:
    """None if `sol` may be flown; else why not (failed status, non-finite input or plan, or u0 outside
    the OCP's input set at the solve's state sol.X[0]). `inputs`: the OCP's InputSet (ocp.input_set),
    or a VehicleParams for the paper's box."""
    if not getattr(sol, "success", False):
        return f"solver status {getattr(sol, 'status', 'unknown')}"
    u0 = np.asarray(sol.u0, dtype=float).reshape(-1)
    if u0.shape != (2,) or not np.all(np.isfinite(u0)):
        return "non-finite command"
    if not (np.all(np.isfinite(np.asarray(sol.U))) and np.all(np.isfinite(np.asarray(sol.X)))):
        return "non-finite plan"
    x0 = np.asarray(sol.X, dtype=float)[0]
    return as_input_set(inputs).problem(x0, u0, pitch_offset(sol))


def clip_to_bounds(u, vehicle: VehicleParams) -> np.ndarray:
    """u clipped into the paper's input box (eq 26-27)."""
    return BoxInputSet(vehicle).make_exact(None, u)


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
                   floor_fn: FloorFn | None = None, inputs=None) -> tuple[np.ndarray, str]:
    """One `Fallback.tick` without the bookkeeping: the command to fly and its mode, given this tick's solve.

    sol, why: the solution and usable_solution(sol) (why is not None when it must not be flown);
    plan: the last good solution, computed plan_age_s ago (or None); x: the state of this tick.
    Returns (u, "nmpc") for a good solve, (u, "plan") while the previous plan lasts, else
    (u, "safe") (a failed solve: `why` is not None; no budget cut). u is finite and inside the input
    set `inputs` (default: the paper's box) in every case.
    """
    machine = Fallback(vehicle, dt, inputs=inputs)
    machine.plan, machine.plan_t = plan, -plan_age_s
    d = machine.tick(0.0, x, Solved(sol, why), floor_fn)
    return d.u, d.mode


NMPC, PLAN, SHIFTED, TRACK, SAFE, ESCAPE = "nmpc", "plan", "shifted", "track", "safe", "escape"
MODES = (NMPC, PLAN, SHIFTED, TRACK, SAFE, ESCAPE)
# The look-ahead over which TRACK is compared with the other fallback (s), and how much larger its
# predicted floor margin must be (m): the previous solution (an optimum of the OCP) is kept unless
# tracking the plan is clearly safer.
TRACK_LOOKAHEAD_S = 5.0
TRACK_GAIN_M = 1.0


@dataclass(frozen=True)
class Solved:
    """A solve was made: its solution (None when the solver raised), why it must not be flown (None: fly
    it) and whether it was cut off by the tick budget (then why is not None either)."""

    sol: object
    why: str | None
    budget_cut: bool = False

    @classmethod
    def of(cls, sol, inputs) -> "Solved":
        """The verdict on `sol` against the OCP's input set `inputs` (usable_solution), and whether the
        tick budget cut it (GuidanceSolution.budget_cut)."""
        return cls(sol, usable_solution(sol, inputs), bool(getattr(sol, "budget_cut", False)))


@dataclass(frozen=True)
class NotSolved:
    """No solve this tick (no fresh state): why."""

    why: str


@dataclass(frozen=True)
class Decision:
    """What `Fallback.tick` decided for one tick."""

    u: np.ndarray                # (2,) the command flown (N), exact for the vehicle (see the module doc)
    mode: str                    # NMPC, PLAN, SHIFTED, TRACK, SAFE or ESCAPE (a good solve in the escape band)
    reset_warm_start: bool       # the OCP must forget its warm start (after a failed solve)
    reason: str | None           # why not the NMPC (the failed solve's or the missing solve's why)
    plan_age_s: float = 0.0      # age of the plan flown (PLAN and SHIFTED modes)
    budget_cut: bool = False     # this tick's solve was cut off by the tick budget
    safe: SafeCommand | None = None  # the safe command (SAFE mode)
    adjusted_n: float = 0.0      # max |u - the mode's own command| (N): what make_exact changed
    pitch_offset_rad: float = 0.0  # dtheta flown with u: the solve's or the plan's; SAFE holds the last

    @property
    def adjusted(self) -> bool:
        """The flown command is not the mode's own (beyond ADJUST_TOL_N)."""
        return self.adjusted_n > ADJUST_TOL_N


class Fallback:
    """The fallback state machine of the module doc: the last good solution and the time of its state.

    Times t are in any unit with a fixed zero; `time_scale` converts a difference of them to seconds
    (1.0 for seconds, 1e-9 for integer nanoseconds: the difference is taken before the scaling).
    `inputs` is the OCP's input set (input_set.py; default the paper's box of `vehicle`); a tick may
    pass the set of the OCP in force instead (parameters set in flight build a new OCP).
    """

    def __init__(self, vehicle: VehicleParams, dt: float, time_scale: float = 1.0, inputs=None):
        self.vehicle, self.dt, self.time_scale = vehicle, float(dt), time_scale
        self.inputs = BoxInputSet(vehicle) if inputs is None else inputs
        self.plan = None   # the last good solution, or None
        self.plan_t = 0    # the time of its state
        self.path_plan = None  # the path plan in force (plan.PlanProfile), set by the owner: TRACK's plan
        self.pitch_flown = 0.0  # dtheta of the last command flown (the safe command keeps the attitude)

    def forget(self) -> None:
        """Drop the plan (it belongs to a terrain model or a clock that is gone)."""
        self.plan = None

    def tick(self, t, x, result: Solved | NotSolved, floor_fn: FloorFn | None = None, inputs=None,
             limit_state=None, escape: bool = False) -> Decision:
        """The command of this tick (module doc table), made exact by `inputs` (default self.inputs)
        at `limit_state` (default x). `escape`: this tick's solve had the escape band
        (core/guidance/escape.py); a good one is flown in mode ESCAPE instead of NMPC."""
        inputs = self.inputs if inputs is None else inputs
        at = x if limit_state is None else limit_state
        hold = self.pitch_flown
        if isinstance(result, NotSolved):
            cmd = safe_command(x, self.vehicle, floor_fn)
            return self._exact(Decision(cmd.u, SAFE, False, result.why, safe=cmd, pitch_offset_rad=hold), at, inputs)
        if result.why is None:
            self.plan, self.plan_t = result.sol, t
            u0 = np.asarray(result.sol.u0, dtype=float)
            d = Decision(u0, ESCAPE if escape else NMPC, False, None, pitch_offset_rad=pitch_offset(result.sol))
            return self._exact(d, at, inputs)
        cut = bool(result.budget_cut)
        age = (t - self.plan_t) * self.time_scale if self.plan is not None else 0.0
        u = plan_input(self.plan, age, self.dt) if self.plan is not None else None
        if u is None:
            self.plan = None
        if self._track_safer(x, floor_fn, age if u is not None else None, inputs):
            u_track, dtheta = track_command(x, self.path_plan, self.vehicle)
            d = Decision(u_track, TRACK, not cut, result.why, budget_cut=cut, pitch_offset_rad=dtheta)
            return self._exact(d, at, inputs)
        if u is not None:
            d = Decision(u, SHIFTED if cut else PLAN, not cut, result.why, plan_age_s=age, budget_cut=cut,
                         pitch_offset_rad=pitch_offset(self.plan, age, self.dt))
            return self._exact(d, at, inputs)
        cmd = safe_command(x, self.vehicle, floor_fn)
        d = Decision(cmd.u, SAFE, not cut, result.why, safe=cmd, budget_cut=cut, pitch_offset_rad=hold)
        return self._exact(d, at, inputs)

    def _track_safer(self, x, floor_fn, age, inputs) -> bool:
        """Whether tracking the path plan keeps a floor margin over the look-ahead larger by more than
        TRACK_GAIN_M than the other candidate: the previous solution shifted in time from `age` (then the
        safe command), or without one (age None) the safe command (plan_tracking.py). False without a
        converged plan or a floor."""
        plan = self.path_plan
        if plan is None or not plan.success or floor_fn is None:
            return False

        def other(t_s, xx):
            u = plan_input(self.plan, age + t_s, self.dt) if age is not None else None
            if u is None:
                return inputs.make_exact(xx, safe_command(xx, self.vehicle, floor_fn).u, self.pitch_flown)
            return inputs.make_exact(xx, u, pitch_offset(self.plan, age + t_s, self.dt))

        def track(_t_s, xx):
            return inputs.make_exact(xx, *track_command(xx, plan, self.vehicle))

        margins = [floor_margin(x, c, floor_fn, self.vehicle, self.dt, TRACK_LOOKAHEAD_S) for c in (other, track)]
        return margins[1] > margins[0] + TRACK_GAIN_M

    def _exact(self, d: Decision, x, inputs) -> Decision:
        own = np.asarray(d.u, dtype=float)
        u = np.asarray(inputs.make_exact(x, own, d.pitch_offset_rad), dtype=float)
        self.pitch_flown = d.pitch_offset_rad
        return dataclasses.replace(d, u=u, adjusted_n=float(np.max(np.abs(u - own))))
