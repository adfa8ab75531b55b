"""The guidance's tick bookkeeping without ROS: which state is used, when a tick is handled, what is
flown without a fresh state, and the counters of all that (the guidance node's diagnostics).

Times are integer ns of the guidance clock (the node clock, /clock with use_sim_time); dt_ns is the
command period and tick k is at t_k = k dt_ns. STAMP_TOL_NS: stamps closer than that are one instant.

States (`offer`): rejected when unusable (fallback.state_problem: non-finite, V_T <= 0, |gamma| >=
pi/2), stamped more than max_future ahead of the clock, or not newer than the held state (a duplicate
or older stamp) while the held one is fresh. Once the held state is older than max_state_age an older
stamp is accepted again (a restarted source). The newest state rejected as older is kept: after a
backward clock jump it is the first state of the restarted source (`reset_time` takes it if its stamp
is within [now - max_state_age, now + max_future]).

Ticks (`due`): tick k = floor((now + tol) / dt) is handled once. It is solved at once when the held
state is stamped >= t_k (lockstep: the command of t_k comes from the state of t_k, as in the core
closed loop); otherwise it waits until the clock passes t_k + dt/2 and is then solved from the latest
state (a stale solve). Ticks skipped between two handled ones are missed ticks, except across a path
change (`new_path`: the time of a turn between two legs). A clock more than one tick behind the last
handled tick (`clock_behind`) or a clock event calls for `reset_time`.

Time alone decides: the wait for the state of t_k ends at t_k + dt/2 or as soon as the held state is
older than max_state_age, whichever comes first, and a tick whose held state is already too old is
handled at once (no state is on its way). `next_wake(now)` is the next instant at which `due` can
answer otherwise than now (the next tick, the end of the wait, the instant the held state grows too
old); a caller that wakes then, and when a state arrives, never misses a decision, whatever the phase
of its timer.

State age: at a tick whose held state is older than max_state_age nothing is solved (`fresh` false):
the safe command is flown (fallback.NotSolved) from the held state predicted forward to t_k
(`held_state`: prediction model, fallback.predict_state) with the commands flown since: the safe
command from the last safe tick, else the last command flown. A prediction that leaves the model's
domain restarts from the held state itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ..params import VehicleParams
from .fallback import (
    ESCAPE,
    NMPC,
    PLAN,
    SAFE,
    SHIFTED,
    TRACK,
    Decision,
    Fallback,
    NotSolved,
    Solved,
    predict_state,
    state_problem,
)

STAMP_TOL_NS = 1000
NO_STAMP = -(1 << 62)


def s_to_ns(t_s: float) -> int:
    return int(round(t_s * 1e9))


@dataclass
class TickCounters:
    """Running counts of the guidance (the tfnmpc/guidance diagnostics)."""

    solves: int = 0
    deadline_misses: int = 0     # solves slower than dt
    stale_solves: int = 0        # solved from a state older than the tick
    missed_ticks: int = 0
    failures: int = 0            # failed solves (never flown)
    budget_cuts: int = 0         # solves cut off by the tick budget (never flown)
    plan_commands: int = 0
    shifted_commands: int = 0    # the previous solution shifted in time, after a budget cut
    track_commands: int = 0      # the path plan tracked with feedback, after a cut or failed solve
    safe_commands: int = 0
    escape_commands: int = 0     # good solves flown in the escape band (core/guidance/escape.py)
    adjusted_commands: int = 0   # good solves flown with another u0 (make_exact moved it > ADJUST_TOL_N)
    stale_ticks: int = 0         # ticks without a fresh state
    bad_states: int = 0          # states rejected as unusable (the node adds map-frame ones)
    rejected_stamps: int = 0
    clock_resets: int = 0
    off_path_states: int = 0     # map input: states too far across the path (counted by the node)

    def values(self) -> dict:
        """The diagnostic values, in this order (solver_failures is the diagnostics' name of failures)."""
        return {("solver_failures" if f.name == "failures" else f.name): getattr(self, f.name)
                for f in fields(self) if f.name != "solves"}


COUNTER_NAMES = tuple(f.name for f in fields(TickCounters))


@dataclass(frozen=True)
class Rejection:
    kind: str   # "state" (unusable) or "stamp" (future, duplicate, older)
    why: str


@dataclass(frozen=True)
class Tick:
    k: int
    t_ns: int
    stale: bool          # solved from a state older than t_k (the wait for it ran out)
    state_age_s: float   # age of the held state at the clock (inf without one)
    fresh: bool          # state_age_s <= max_state_age: solve; else fly without a solve


class TickLoop:
    """Held state, tick schedule, dead reckoning, the fallback machine and the counters of one guidance."""

    def __init__(self, vehicle: VehicleParams, dt_s: float, max_state_age_s: float, max_future_s: float):
        self.vehicle, self.dt_s = vehicle, float(dt_s)
        self.dt_ns = s_to_ns(dt_s)
        self.max_state_age_s = max_state_age_s
        self.max_age_ns, self.max_future_ns = s_to_ns(max_state_age_s), s_to_ns(max_future_s)
        self.fallback = Fallback(vehicle, dt_s, time_scale=1e-9)  # times: ns
        self.counters = TickCounters()
        self.state: np.ndarray | None = None
        self.state_ns = NO_STAMP
        self.last_tick = -1          # index k of the last tick handled
        self.new_path = False        # a different path since the last tick: the gap is not missed ticks
        self.est = None              # (x, stamp, u or None): dead-reckoning base for the safe command
        self.older = None            # newest state rejected as older than the held one
        self.last_flown = None       # the last command flown

    @property
    def has_state(self) -> bool:
        return self.state is not None or self.est is not None

    # --- states -------------------------------------------------------------------------------
    def offer(self, x, stamp: int, now: int) -> Rejection | None:
        """Hold x (stamped `stamp`) as the newest state, or say why not (counted)."""
        why = state_problem(x)
        if why is not None:
            self.counters.bad_states += 1
            return Rejection("state", why)
        held_stale = now - self.state_ns > self.max_age_ns
        if stamp > now + self.max_future_ns + STAMP_TOL_NS:
            why = f"stamp {stamp * 1e-9:.3f} s is ahead of the clock ({now * 1e-9:.3f} s)"
        elif stamp <= self.state_ns and not held_stale:
            why = (f"stamp {stamp * 1e-9:.3f} s is a duplicate" if stamp == self.state_ns else
                   f"stamp {stamp * 1e-9:.3f} s is older than the newest ({self.state_ns * 1e-9:.3f} s)")
        if why is not None:
            if stamp < self.state_ns:
                self.older = (x, stamp)  # after a backward clock jump this is the first new state
            self.counters.rejected_stamps += 1
            return Rejection("stamp", why)
        self.state, self.state_ns = x, stamp
        return None

    def drop_state(self) -> None:
        """Forget the held state and what was predicted from it (it is not on the path any more)."""
        self.state, self.state_ns = None, NO_STAMP
        self.est = None
        self.fallback.forget()

    def clock_behind(self, now: int) -> str | None:
        if self.last_tick >= 0 and now < (self.last_tick - 1) * self.dt_ns:
            return f"clock is {(self.last_tick * self.dt_ns - now) * 1e-9:.3f} s behind the last tick"
        return None

    def reset_time(self, now: int) -> None:
        """After a backward clock jump or a clock-source switch: forget ticks, state and plan (the caller
        resets the warm start)."""
        self.counters.clock_resets += 1
        self.last_tick = -1
        self.drop_state()
        if self.older is not None:  # the restarted source's first state may precede the clock jump
            x, stamp = self.older
            if now - self.max_age_ns <= stamp <= now + self.max_future_ns:
                self.state, self.state_ns = x, stamp
        self.older = None

    # --- ticks --------------------------------------------------------------------------------
    def _pending(self, now: int):
        """(k, t_k) of the tick the clock is in, or None when it was handled already."""
        k = (now + STAMP_TOL_NS) // self.dt_ns
        return None if k <= self.last_tick else (k, k * self.dt_ns)

    def _too_old(self, now: int) -> bool:
        return self.state is None or now - self.state_ns > self.max_age_ns

    def due(self, now: int) -> Tick | None:
        """The tick to handle now, or None (handled already, or waiting for its state)."""
        pending = self._pending(now)
        if pending is None:
            return None
        k, tick_ns = pending
        if self.state is not None and self.state_ns >= tick_ns - STAMP_TOL_NS:
            stale = False
        elif now >= tick_ns + self.dt_ns // 2 or self._too_old(now):
            stale = True  # the wait is over, or no state is on its way (module doc)
        else:
            return None  # defer: the state of t_k is on its way
        if self.last_tick >= 0 and k > self.last_tick + 1 and not self.new_path:
            self.counters.missed_ticks += k - self.last_tick - 1
        self.last_tick = k
        self.new_path = False
        age_s = (now - self.state_ns) * 1e-9 if self.state is not None else math.inf
        fresh = not age_s > self.max_state_age_s
        if fresh:
            self.counters.stale_solves += stale
        else:
            self.counters.stale_ticks += 1
        return Tick(k, tick_ns, stale, age_s, fresh)

    def next_wake(self, now: int) -> int:
        """The next clock time (ns, > now) at which `due` may decide something new (module doc)."""
        pending = self._pending(now)
        next_tick = ((now + STAMP_TOL_NS) // self.dt_ns + 1) * self.dt_ns
        if pending is None:
            return next_tick
        _k, tick_ns = pending
        wake = tick_ns + self.dt_ns // 2
        if self.state is not None:
            wake = min(wake, self.state_ns + self.max_age_ns + 1)
        return max(wake, now + 1)

    def solve(self, solve, inputs=None) -> Solved:
        """Solve from the held state (`solve`: x -> solution; an exception is a failed solve), judged
        against `inputs`, the OCP's input set (default: the fallback's)."""
        x = self.state
        self.est = (x.copy(), self.state_ns, None)
        try:
            sol = solve(x)
            result = Solved.of(sol, self.fallback.inputs if inputs is None else inputs)
        except Exception as exc:  # noqa: BLE001 - any solver exception is a failed solve
            sol, result = None, Solved(None, f"solver raised {type(exc).__name__}: {exc}")
        self.counters.solves += 1
        if sol is not None:
            self.counters.deadline_misses += sol.solve_time_s > self.dt_s
        return result

    def fly(self, t_ns: int, x, result: Solved | NotSolved, floor_fn=None, inputs=None,
            limit_state=None, escape: bool = False) -> Decision:
        """The fallback machine's command for this tick (made exact by `inputs`, the OCP's input set),
        counted and remembered for dead reckoning; `escape`: the solve had the escape band."""
        d = self.fallback.tick(t_ns, x, result, floor_fn, inputs, limit_state, escape=escape)
        c = self.counters
        c.failures += d.reset_warm_start
        c.budget_cuts += d.budget_cut
        c.plan_commands += d.mode == PLAN
        c.shifted_commands += d.mode == SHIFTED
        c.track_commands += d.mode == TRACK
        c.safe_commands += d.mode == SAFE
        c.adjusted_commands += d.mode in (NMPC, ESCAPE) and d.adjusted
        c.escape_commands += d.mode == ESCAPE
        if d.mode == SAFE:
            self.est = (x, t_ns, d.safe.u)
        self.last_flown = d.u.copy()
        return d

    def fly_solved(self, result: Solved, floor_fn=None, inputs=None, escape: bool = False) -> Decision:
        """`fly` at the held state's stamp, after `solve`."""
        return self.fly(self.state_ns, self.state, result, floor_fn, inputs, escape=escape)

    def fly_without_state(self, t_ns: int, why: str, floor_fn=None, inputs=None) -> Decision:
        """The safe command at t_ns from the held state predicted forward (no fresh state), made exact
        at the held state (without one: clipped into the paper's box)."""
        x = self.held_state(t_ns)
        held = self.state
        if held is None:
            from .input_set import BoxInputSet

            inputs = BoxInputSet(self.vehicle)
        return self.fly(t_ns, x, NotSolved(why), floor_fn, inputs, held)

    def held_state(self, t_ns: int) -> np.ndarray:
        """The dead-reckoned state at t_ns (module doc)."""
        x0, t0, u_held = self.est if self.est is not None else (self.state, self.state_ns, None)
        if u_held is None:
            u_held = self.last_flown if self.last_flown is not None else np.zeros(2)
        x = predict_state(x0, u_held, max(t_ns - t0, 0) * 1e-9, self.vehicle, self.dt_s)
        return x0 if state_problem(x) is not None else x
