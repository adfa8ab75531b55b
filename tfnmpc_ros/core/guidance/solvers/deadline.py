"""The deadline of one solver call, on the wall clock or on an emulated work clock, and the nlpsol
`iteration_callback` that stops a solver in time.

Each nlpsol (IPOPT and sqpmethod alike) carries an `IterationDeadline`. It asks the solver to stop
when the next iteration would end past the deadline (IPOPT's own max_wall_time is fixed when the
solver is built, so it could not follow a deadline that moves with each call; the callback makes the
same check at the same point, once per iteration). Without a deadline it returns at once and changes
nothing (same iterates, same result).

Two clocks (`Deadline.clock`):
  wall      time.perf_counter(): the node's real time. The next iteration is predicted to last as long
            as the last one of the same call.
  emulated  a `WorkClock`: time advances only by the work done, each iteration of a solver by its
            calibrated cost (s per iteration of that kind, measured on this machine: core/params/
            solver.py WORK_COSTS, bench/bench_budget.py --calibrate). A run under an emulated budget
            cuts the same solves at the same iteration on any machine, at any load: what the node
            would fly on the calibrated machine, reproducibly.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Mapping

import casadi as ca


@dataclass
class WorkClock:
    """Emulated time (s): `charge(kind)` advances it by the calibrated cost of one iteration of `kind`."""

    costs: Mapping[str, float]
    t: float = 0.0
    charged: dict = field(default_factory=dict)  # iterations charged, by kind

    def now(self) -> float:
        return self.t

    def cost(self, kind: str) -> float:
        return float(self.costs[kind])

    def charge(self, kind: str, count: int = 1) -> None:
        self.t += self.cost(kind) * count
        self.charged[kind] = self.charged.get(kind, 0) + count


@dataclass
class Deadline:
    """The end of a solve's time (s of its clock); clock None: the wall clock (time.perf_counter)."""

    end: float
    clock: WorkClock | None = None

    def now(self) -> float:
        return time.perf_counter() if self.clock is None else self.clock.now()

    def left(self) -> float:
        return self.end - self.now()


def as_deadline(deadline) -> Deadline | None:
    """A Deadline from a solve's `deadline` argument: None, a wall-clock time (perf_counter s) or a Deadline."""
    if deadline is None or isinstance(deadline, Deadline):
        return deadline
    return Deadline(float(deadline))


class IterationDeadline(ca.Callback):
    """The `iteration_callback` of one nlpsol: 1 (stop) when the next iteration would end past `deadline`.

    Called once before the first iteration and after each one with the iterate (x, f, g, lam_x, lam_g,
    lam_p), which it ignores. The next iteration is predicted to last as long as the last one of this
    call; before the first one of a call there is no prediction (a carried-over estimate could stop
    every call at once), so the first iteration runs whenever the deadline has not passed yet."""

    def __init__(self, name: str, nx: int, ng: int, np_: int, kind: str = ""):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "f": 1, "lam_p": np_}
        self.kind = kind         # the work kind of one iteration of its solver (the emulated clock's cost)
        self.deadline: Deadline | None = None
        self.iteration_s = 0.0   # the last iteration of this call (s)
        self.stopped = False
        self._t_prev: float | None = None
        self.listener = None
        self._k = 0
        self.construct(name, {})

    def get_n_in(self):
        return ca.nlpsol_n_out()

    def get_n_out(self):
        return 1

    def get_name_in(self, i):
        return ca.nlpsol_out(i)

    def get_name_out(self, i):
        return "stop"

    def get_sparsity_in(self, i):
        n = self._sizes.get(ca.nlpsol_out(i))
        return ca.Sparsity.dense(n) if n is not None else ca.Sparsity(0, 0)

    def arm(self, deadline: Deadline | None) -> None:
        """Watch `deadline` (None: no time limit)."""
        self.deadline, self.stopped, self._t_prev = deadline, False, None
        self.iteration_s = 0.0

    def left_s(self) -> float:
        """Time left to the deadline (inf without one)."""
        return math.inf if self.deadline is None else self.deadline.left()

    def start(self, listener) -> None:
        """Report the iterates of the next solves to `listener` (None: stop reporting)."""
        self.listener, self._k = listener, 0

    def eval(self, arg):
        if self.listener is not None:
            self.listener(self._k, float(arg[1]))
            self._k += 1
        d = self.deadline
        if d is None:
            return [0]
        work = d.clock
        if work is not None:  # emulated: the iteration just done costs its kind's calibrated time
            if self._t_prev is not None:
                work.charge(self.kind)
            self.iteration_s = work.cost(self.kind)
        now = d.now()
        if work is None and self._t_prev is not None:
            self.iteration_s = now - self._t_prev
        self._t_prev = now
        self.stopped = now + self.iteration_s > d.end
        return [1 if self.stopped else 0]
