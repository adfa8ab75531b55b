"""What every back-end shares: problem sizes, bounds, and one nlpsol call on preallocated buffers."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from .deadline import Deadline, IterationDeadline, as_deadline
from .options import SolverOptions
from .result import BUDGET_EXCEEDED, Outcome, SolveResult, StageResult, unsolved


@dataclass(frozen=True)
class Bound:
    """One nlpsol Function bound to preallocated numpy arguments and results (Function.buffer()), with
    its deadline callback (None: its solves have no time limit)."""

    buf: object
    call: object
    args: dict
    res: dict
    clock: IterationDeadline | None


class NlpSolver:
    """Common part: problem sizes, bounds, preallocated buffers around one casadi nlpsol Function."""

    name = "?"

    def __init__(self, nlp: dict, lbx, ubx, lbg, ubg, options: SolverOptions | None = None):
        self.options = options or SolverOptions()
        self.nlp = {k: nlp[k] for k in ("x", "p", "f", "g")}
        self.residual = nlp.get("r")
        self.penalty = nlp.get("f1")  # f - r'r given explicitly: its Hessian is then cheap
        self.nx = int(nlp["x"].numel())
        self.np = int(nlp["p"].numel())
        self.ng = int(nlp["g"].numel())
        self.lbx, self.ubx = self._vec(lbx, self.nx), self._vec(ubx, self.nx)
        self.lbg, self.ubg = self._vec(lbg, self.ng), self._vec(ubg, self.ng)
        self.compiled = False
        self.library: Path | None = None
        self._bound: list[Bound] = []  # every bound nlpsol (set_bounds updates their arguments)

    @staticmethod
    def _vec(v, n):
        a = np.array(v, dtype=float).reshape(-1)
        if a.size != n:
            raise ValueError(f"bound vector has {a.size} entries, expected {n}")
        return a

    def _deadline(self, name: str, kind: str) -> IterationDeadline:
        """A deadline callback for the nlpsol `name`, whose iterations are of work kind `kind` (kept alive
        with the solver: CasADi holds a pointer)."""
        return IterationDeadline(f"{name}_deadline", self.nx, self.ng, self.np, kind)

    def _bind(self, fun: ca.Function, clock: IterationDeadline | None = None) -> Bound:
        buf, call = fun.buffer()
        args = {n: np.zeros(fun.nnz_in(n)) for n in fun.name_in()}
        res = {n: np.zeros(fun.nnz_out(n)) for n in fun.name_out()}
        for i, n in enumerate(fun.name_in()):
            buf.set_arg(i, memoryview(args[n]))
        for i, n in enumerate(fun.name_out()):
            buf.set_res(i, memoryview(res[n]))
        args["lbx"][:], args["ubx"][:] = self.lbx, self.ubx
        args["lbg"][:], args["ubg"][:] = self.lbg, self.ubg
        bound = Bound(buf, call, args, res, clock)
        self._bound.append(bound)
        return bound

    def set_bounds(self, lbx, ubx) -> None:
        """New variable bounds for every later solve (numbers only: no new solver)."""
        self.lbx[:], self.ubx[:] = self._vec(lbx, self.nx), self._vec(ubx, self.nx)
        for bound in self._bound:
            bound.args["lbx"][:], bound.args["ubx"][:] = self.lbx, self.ubx

    def _time_left(self, deadline: Deadline | None) -> bool:
        """Whether another stage may start before `deadline`: options.min_stage_s left (the stage itself
        stops once its next iteration would not fit)."""
        return deadline is None or deadline.left() >= self.options.min_stage_s

    @staticmethod
    def _load(args, x0, p, lam_x0, lam_g0):
        args["x0"][:] = x0
        args["p"][:] = p
        if lam_x0 is None:
            args["lam_x0"].fill(0.0)
        else:
            args["lam_x0"][:] = lam_x0
        if lam_g0 is None:
            args["lam_g0"].fill(0.0)
        else:
            args["lam_g0"][:] = lam_g0

    def reset(self) -> None:
        """Forget solver state (RTI: the next solve is a safe start)."""

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:  # pragma: no cover
        raise NotImplementedError

    def _run(self, bound: Bound, x0, p, lam_x0, lam_g0, deadline=None, name: str = "",
             solver: str = "") -> SolveResult:
        """One stage: the nlpsol of `bound` from (x0, multipliers) with parameters p, until `deadline`."""
        args, res, clock = bound.args, bound.res, bound.clock
        deadline = as_deadline(deadline)
        self._load(args, x0, p, lam_x0, lam_g0)
        if deadline is not None and deadline.left() < self.options.min_stage_s:
            # No time even to start (the solver's set-up alone takes ms): the guess, unsolved.
            np.clip(args["x0"], self.lbx, self.ubx, out=res["x"])
            res["lam_x"][:], res["lam_g"][:] = args["lam_x0"], args["lam_g0"]
            return unsolved(res["x"], res["lam_x"], res["lam_g"], name, solver)
        if clock is not None:
            clock.arm(deadline)
        t0, c0 = time.perf_counter(), time.process_time()
        bound.call()
        stats = bound.buf.stats()
        dt, cpu = time.perf_counter() - t0, time.process_time() - c0
        status = str(stats.get("return_status", "unknown"))
        ok = bool(stats.get("success", False)) and bool(np.isfinite(res["x"]).all())
        outcome = Outcome.SOLVED if ok else Outcome.FAILED
        if clock is not None:
            if clock.stopped:
                outcome, status = Outcome.CUT, BUDGET_EXCEEDED
            clock.arm(None)
        # Iterates are inside the bounds up to the QP/IPOPT round-off; make it exact for consumers.
        np.clip(res["x"], self.lbx, self.ubx, out=res["x"])
        stage = StageResult(name, solver, outcome, status, int(stats.get("iter_count", -1)), dt, cpu)
        return SolveResult(res["x"], float(res["f"][0]), res["lam_x"], res["lam_g"], [stage])
