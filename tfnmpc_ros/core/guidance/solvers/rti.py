"""Real-time iteration: a few SQP steps per call at most, with the converged sqp chain as its safe start."""

from __future__ import annotations

import dataclasses
import time

import casadi as ca
import numpy as np

from .base import Bound
from .deadline import as_deadline
from .result import Outcome, SolveResult, StageResult
from .sqp import SqpSolver

# The interior-point QP of a robust RTI step stops here (its good solves take 10-30 iterations).
RTI_ROBUST_QP_MAX_ITERATIONS = 50


class RtiSolver(SqpSolver):
    """Real-time iteration: SQP steps (Gauss-Newton Hessian if nlp has "r", full step, no line search)
    from the caller's shifted guess, each from the last, until one ends (nearly) feasible: at most
    options.rti_max_steps with qrqp, then as many with options.robust_qpsol (an interior-point QP
    solver, where qrqp's QP failed at a degenerate active set). Safe start: the converged "sqp" solve
    on the first call and on the call after `reset()` (the guidance calls it on a cold start or a new
    terrain model); a failed step is replaced in the same call by that solve from the same guess, so
    a returned result is never a failed step (stages "rti_failed", then "safe_start" ...)."""

    name = "rti"

    def __init__(self, nlp, lbx, ubx, lbg, ubg, options=None):
        super().__init__(nlp, lbx, ubx, lbg, ubg, options)
        step = "gn" if "gn" in self.hessians else "exact"
        # sqpmethod reports a failed QP of its last iteration only as "Maximum_Iterations_Exceeded"
        # (error_on_fail would raise, but casadi then dumps the whole QP to stderr); so the step is
        # judged by the constraint violation at the new iterate (output g), see `_steps_from`.
        # Each step's QP is capped (a QP stopped at its cap still gives a step, judged by its
        # feasibility): a qrqp cycling at a degenerate active set must not hold the tick.
        self.step_qpsol_options = {**self._common["qpsol_options"], "max_iter": self.options.rti_qp_max_iterations}
        self._step = self._bind(self._nlpsol("tfnmpc_rti", step, max_iter=1, max_iter_ls=0,
                                             qpsol_options=self.step_qpsol_options))
        self._stepping = [("rti", self._step)]
        robust = self.options.robust_qpsol
        if robust and ca.has_conic(robust):
            self._stepping.append((f"rti_{robust}", self._bind(self._nlpsol(
                "tfnmpc_rti_robust", step, max_iter=1, max_iter_ls=0, qpsol=robust,
                qpsol_options={"error_on_fail": False, "piqp": {"max_iter": RTI_ROBUST_QP_MAX_ITERATIONS}}))))
        self._viol = np.zeros(self.ng)
        self._need_start = True
        self.safe_starts = 0

    def reset(self) -> None:
        super().reset()
        self._need_start = True

    def _infeasibility(self, bound: Bound | None = None) -> float:
        g = (bound or self._step).res["g"]
        np.subtract(self.lbg, g, out=self._viol)
        np.maximum(self._viol, 0.0, out=self._viol)
        worst = float(self._viol.max(initial=0.0))
        np.subtract(g, self.ubg, out=self._viol)
        return max(worst, float(self._viol.max(initial=0.0)))

    def _steps(self, x0, p, lam_x0, lam_g0, deadline) -> SolveResult:
        """The steps (class docstring), each one stage: intermediate ones "rti_step" (failed: the status
        says why, "infeasible" or "not_converged"), the accepted one "" with status "rti" (solved), or
        the last one "rti_failed"; the result holds the last step's iterate. Under a deadline a step
        starts only when its work fits (a cut: the last stage is "rti_step" with outcome CUT)."""
        stages, out, why = [], self._step.res, "error"
        for solver, bound in self._stepping:
            for _ in range(self.options.rti_max_steps):
                if not self._step_fits(deadline, solver):
                    stages.append(StageResult("rti_step", solver, Outcome.CUT, "budget_exceeded"))
                    return SolveResult(out["x"], float(out["f"][0]), out["lam_x"], out["lam_g"], stages)
                t0 = time.perf_counter()
                try:
                    res = self._run(bound, x0, p, lam_x0, lam_g0, name="", solver=solver)
                except RuntimeError as exc:
                    stages.append(StageResult("rti_step", solver, Outcome.FAILED,
                                              "qp_failed" if "conic" in str(exc) else "error", 1,
                                              time.perf_counter() - t0))
                    break
                if deadline is not None and deadline.clock is not None:
                    deadline.clock.charge(solver)
                out, stage, why = bound.res, res.last, res.last.status
                # One iteration ends with "Maximum_Iterations_Exceeded" by design (0 iterations and
                # "Solve_Succeeded" if the guess already meets the tolerance, or after the step with
                # rti_converge); the step is good when the new iterate is finite and (nearly) feasible:
                # a shifted guess is within a few cm of feasible and one Newton-type step improves it.
                usable = stage.status in ("Maximum_Iterations_Exceeded", "Solve_Succeeded") and \
                    bool(np.isfinite(res.x).all())
                feasible = usable and self._infeasibility(bound) <= self.options.rti_max_infeasibility
                done = stage.status == "Solve_Succeeded" or not self.options.rti_converge \
                    or len(stages) + 1 >= self.options.rti_max_steps
                if feasible and done:
                    stages.append(dataclasses.replace(stage, outcome=Outcome.SOLVED, status="rti", iterations=1))
                    return SolveResult(res.x, res.f, res.lam_x, res.lam_g, stages)
                why = why if not usable else ("infeasible" if not feasible else "not_converged")
                stages.append(dataclasses.replace(stage, name="rti_step", outcome=Outcome.FAILED, status=why,
                                                  iterations=1))
                if not usable:
                    break
                x0, lam_x0, lam_g0 = out["x"].copy(), out["lam_x"].copy(), out["lam_g"].copy()  # go on from here
        stages[-1] = dataclasses.replace(stages[-1], name="rti_failed")
        return SolveResult(out["x"], float(out["f"][0]), out["lam_x"], out["lam_g"], stages)

    def _step_fits(self, deadline, solver: str) -> bool:
        """Whether a step may start: on the wall clock options.min_stage_s left, on an emulated clock the
        step's own calibrated cost."""
        if deadline is None:
            return True
        need = self.options.min_stage_s if deadline.clock is None else deadline.clock.cost(solver)
        return deadline.left() >= need

    def _safe_start(self, x0, p, lam_x0, lam_g0, deadline) -> SolveResult:
        res = self._solve_full(x0, p, lam_x0, lam_g0, deadline)
        first = res.stages[0]
        res.stages[0] = dataclasses.replace(first, name="safe_start" + (f":{first.name}" if first.name else ""))
        self.safe_starts += 1
        self._need_start = not res.success
        return res

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:
        deadline = as_deadline(deadline)
        if self._need_start:
            return self._safe_start(x0, p, lam_x0, lam_g0, deadline)
        if deadline is not None or self.options.zero_inactive_always:
            lam_x0, lam_g0 = self._budget_start(lam_x0, lam_g0)
        step = self._steps(x0, p, lam_x0, lam_g0, deadline)
        if step.success or step.budget_exceeded:
            # a robust step's multipliers are interior (PIQP): the next step starts with the tiny ones zeroed
            self._after_ipopt = step.success and step.last.solver != "rti"
            return step
        # A failed step is never returned: this tick becomes a safe start from the same guess, when the
        # budget leaves time for it.
        if not self._time_left(deadline):
            self._need_start = True  # the next call is a safe start
            return step.skip("safe_start", self._chain[0].solver)
        return step.then(self._safe_start(x0, p, lam_x0, lam_g0, deadline))
