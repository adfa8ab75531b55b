"""The deadline of one solver call: an nlpsol `iteration_callback` that stops the solver in time.

Each nlpsol (IPOPT and sqpmethod alike) carries one. It asks the solver to stop when the next
iteration, predicted to last as long as the last one of the same call, would end past the deadline
(IPOPT's own max_wall_time is fixed when the solver is built, so it could not follow a deadline that
moves with each call; the callback makes the same check at the same point, once per iteration).
Without a deadline it returns at once and changes nothing (same iterates, same result).
"""

from __future__ import annotations

import math
import time

import casadi as ca


class IterationDeadline(ca.Callback):
    """The `iteration_callback` of one nlpsol: 1 (stop) when the next iteration would end past `deadline`.

    Called once before the first iteration and after each one with the iterate (x, f, g, lam_x, lam_g,
    lam_p), which it ignores. The next iteration is predicted to last as long as the last one of this
    call; before the first one of a call there is no prediction (a carried-over estimate could stop
    every call at once), so the first iteration runs whenever the deadline has not passed yet."""

    def __init__(self, name: str, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "f": 1, "lam_p": np_}
        self.deadline: float | None = None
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

    def arm(self, deadline: float | None) -> None:
        """Watch `deadline` (perf_counter s; None: no time limit)."""
        self.deadline, self.stopped, self._t_prev = deadline, False, None
        self.iteration_s = 0.0

    def left_s(self) -> float:
        """Time left to the deadline (inf without one)."""
        return math.inf if self.deadline is None else self.deadline - time.perf_counter()

    def start(self, listener) -> None:
        """Report the iterates of the next solves to `listener` (None: stop reporting)."""
        self.listener, self._k = listener, 0

    def eval(self, arg):
        if self.listener is not None:
            self.listener(self._k, float(arg[1]))
            self._k += 1
        if self.deadline is None:
            return [0]
        now = time.perf_counter()
        if self._t_prev is not None:
            self.iteration_s = now - self._t_prev
        self._t_prev = now
        self.stopped = now + self.iteration_s > self.deadline
        return [1 if self.stopped else 0]
