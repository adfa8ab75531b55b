"""Real-time iteration: one SQP step per call, with the converged sqp chain as its safe start."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from .result import Outcome, SolveResult, StageResult
from .sqp import SqpSolver


class RtiSolver(SqpSolver):
    """Real-time iteration: one SQP step per call (Gauss-Newton Hessian if nlp has "r", qrqp, full step,
    no line search) from the caller's shifted guess. Safe start: the converged "sqp" solve on the first
    call and on the call after `reset()` (the guidance calls it on a cold start or a new terrain
    model); a failed step is replaced in the same call by that solve from the same guess, so a
    returned result is never a failed step (stages "rti_failed", then "safe_start" ...)."""

    name = "rti"

    def __init__(self, nlp, lbx, ubx, lbg, ubg, options=None):
        super().__init__(nlp, lbx, ubx, lbg, ubg, options)
        step = "gn" if "gn" in self.hessians else "exact"
        # sqpmethod reports a failed QP of its last iteration only as "Maximum_Iterations_Exceeded"
        # (error_on_fail would raise, but casadi then dumps the whole QP to stderr); so the step is
        # judged by the constraint violation at the new iterate (output g), see `_step_once`.
        self.step_qpsol_options = dict(self._common["qpsol_options"])
        self._step = self._bind(self._nlpsol("tfnmpc_rti", step, max_iter=1, max_iter_ls=0,
                                             qpsol_options=self.step_qpsol_options))
        self._viol = np.zeros(self.ng)
        self._need_start = True
        self.safe_starts = 0

    def reset(self) -> None:
        super().reset()
        self._need_start = True

    def _infeasibility(self) -> float:
        g = self._step.res["g"]
        np.subtract(self.lbg, g, out=self._viol)
        np.maximum(self._viol, 0.0, out=self._viol)
        worst = float(self._viol.max(initial=0.0))
        np.subtract(g, self.ubg, out=self._viol)
        return max(worst, float(self._viol.max(initial=0.0)))

    def _step_once(self, x0, p, lam_x0, lam_g0) -> SolveResult:
        """The step: accepted (stage "" with status "rti", solved) or failed (stage "rti_failed" whose
        status says why), with the step's iterate."""
        t0 = time.perf_counter()
        try:
            res = self._run(self._step, x0, p, lam_x0, lam_g0, name="", solver="rti")
            stage = res.last
            # One iteration ends with "Maximum_Iterations_Exceeded" by design (0 iterations and
            # "Solve_Succeeded" if the guess already meets the tolerance); the step is good when the
            # new iterate is finite and (nearly) feasible: a shifted guess is within a few cm of
            # feasible and one Newton-type step improves it.
            if stage.status in ("Maximum_Iterations_Exceeded", "Solve_Succeeded") and \
                    bool(np.isfinite(res.x).all()) and self._infeasibility() <= self.options.rti_max_infeasibility:
                res.stages[-1] = dataclasses.replace(stage, outcome=Outcome.SOLVED, status="rti")
                return res
            why, iterations = stage.status, stage.iterations
        except RuntimeError as exc:
            why, iterations = ("qp_failed" if "conic" in str(exc) else "error"), 1
        out = self._step.res
        failed = StageResult("rti_failed", "rti", Outcome.FAILED, why, iterations, time.perf_counter() - t0)
        return SolveResult(out["x"], float(out["f"][0]), out["lam_x"], out["lam_g"], [failed])

    def _safe_start(self, x0, p, lam_x0, lam_g0, deadline) -> SolveResult:
        res = self._solve_full(x0, p, lam_x0, lam_g0, deadline)
        first = res.stages[0]
        res.stages[0] = dataclasses.replace(first, name="safe_start" + (f":{first.name}" if first.name else ""))
        self.safe_starts += 1
        self._need_start = not res.success
        return res

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:
        if self._need_start:
            return self._safe_start(x0, p, lam_x0, lam_g0, deadline)
        if deadline is not None:
            lam_x0, lam_g0 = self._budget_start(lam_x0, lam_g0)
        step = self._step_once(x0, p, lam_x0, lam_g0)
        if step.success:
            self._after_ipopt = False
            return step
        # A failed step is never returned: this tick becomes a safe start from the same guess, when the
        # budget leaves time for it.
        if not self._time_left(deadline):
            self._need_start = True  # the next call is a safe start
            return step.skip("safe_start", self._chain[0].solver)
        return step.then(self._safe_start(x0, p, lam_x0, lam_g0, deadline))
