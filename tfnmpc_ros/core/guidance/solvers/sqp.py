"""The fast converged back-end: sqpmethod + qrqp on compiled functions, with its chain of passes.

One call runs stages until one converges, is cut by the deadline, or none is left (package docstring):

  | stage          | runs when                                              | solver                  |
  |----------------|--------------------------------------------------------|-------------------------|
  | cold_ipopt     | no multipliers (a cold start), or the last cold IPOPT   | IPOPT                   |
  |                | solve was cut (it goes on from where it stopped)        |                         |
  | (first pass)   | otherwise, or after a failed cold IPOPT                 | sqpmethod, exact Hessian, qrqp (capped) |
  | robust_qp      | the first pass failed (options.robust_qpsol)            | the same, an interior-point QP solver |
  | gn_retry       | the passes before failed (options.gn_retry)             | sqpmethod, Gauss-Newton Hessian |
  | ipopt_rescue   | every pass failed (options.ipopt_rescue)                | IPOPT                   |

A stage after the first starts only with options.min_stage_s of the deadline left; otherwise it is
recorded as skipped and the solve ends there (budget exceeded). The passes are data (`Pass`): the
chain is built once, and one loop runs it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from .base import NlpSolver
from .codegen import compile_functions, warn_once
from .deadline import as_deadline
from .ipopt import IpoptSolver
from .result import Outcome, SolveResult

# |multiplier| below this after an interior-point solve is an inactive constraint's (`_budget_start`).
IPOPT_INACTIVE_MULTIPLIER = 1e-8
# The stages whose solver is an interior-point method (IPOPT; the robust pass's QP solver, PIQP).
INTERIOR_POINT_STAGES = frozenset({"cold_ipopt", "robust_qp", "ipopt_rescue"})


@dataclass(frozen=True)
class Pass:
    """One stage of the chain: its name in the results, the solver it runs, and the call."""

    name: str
    solver: str
    run: Callable[..., SolveResult]   # (x0, p, lam_x0, lam_g0, deadline) -> SolveResult


class SqpSolver(NlpSolver):
    """Converged SQP: sqpmethod + qrqp on compiled functions (module docstring).

    Hessian "auto": the exact Hessian of the Lagrangian (quadratic convergence: 3 iterations per tick
    where Gauss-Newton needs 5 on the default path and 12 on the ridge path), and if that solve fails
    (e.g. an indefinite QP) the same tick is re-solved with the Gauss-Newton Hessian, which is PSD.
    "exact" / "gauss-newton" use only that one.
    """

    name = "sqp"
    #: Hessians this back-end needs (the library holds them all; one compile per problem).
    _needs = ("exact", "gn")

    def __init__(self, nlp, lbx, ubx, lbg, ubg, options=None):
        super().__init__(nlp, lbx, ubx, lbg, ubg, options)
        o = self.options
        if o.hessian not in ("auto", "gauss-newton", "exact"):
            raise ValueError(f"hessian must be auto, gauss-newton or exact, got {o.hessian!r}")
        if o.hessian == "gauss-newton" and self.residual is None:
            raise ValueError("hessian='gauss-newton' needs the residual nlp['r'] (f = r'r + f_1)")
        kinds = [k for k in self._needs if k != "gn" or self.residual is not None]
        if o.hessian == "exact":
            kinds = ["exact"]
        elif o.hessian == "gauss-newton":
            kinds = ["gn"]
        self.hessians = tuple(kinds)
        self._funs = self._compiled(kinds)
        # The oracle is fg itself, so line search and the final evaluation also run compiled code.
        xs, ps = ca.MX.sym("x", self.nx), ca.MX.sym("p", self.np)
        f_mx, g_mx = self._funs["fg"](xs, ps)
        self._mx_nlp = {"x": xs, "p": ps, "f": f_mx, "g": g_mx}
        self._common = {
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False,
                              **({} if o.qp_min_multiplier is None else {"min_lam": o.qp_min_multiplier})},
            "print_time": False, "print_header": False, "print_iteration": False,
            "print_status": False, "tol_pr": o.sqp_tolerance, "tol_du": o.sqp_tolerance,
            "jac_fg": self._funs["jac_fg"], "calc_lam_p": False, "no_nlp_grad": True,
            "error_on_fail": False,
        }
        self.fallbacks = self.rescues = self.robust_passes = 0
        # IPOPT on the same NLP: the last resort of a tick on which every SQP pass failed (measured:
        # 2 ticks in 870 on a 250 m wall, "Search_Direction_Becomes_Too_Small"), and the cold start:
        # from a guess without multipliers the SQP chain needs 20-30 iterations of expensive QPs
        # (140-210 ms on the default OCP, over the 100 ms tick), IPOPT 15-30 ms.
        compiled = self._funs if self.compiled and "hess_exact" in self._funs else None
        self._ipopt = (IpoptSolver(nlp, lbx, ubx, lbg, ubg, self.options, compiled=compiled)
                       if o.ipopt_rescue or o.ipopt_cold_start else None)
        self._chain = self._build_chain(kinds)
        self._after_ipopt = False      # the last result came from an interior-point stage
        self._ipopt_unfinished = False  # the last cold IPOPT solve was cut by its deadline

    def _compiled(self, kinds) -> dict:
        """The NLP functions of `kinds` (Hessians), compiled to C when options.codegen and possible."""
        funs = self._functions(kinds)
        if not self.options.codegen:
            return funs
        compiled, info = compile_functions("tfnmpc_nlp_" + "_".join(kinds), list(funs.values()), self.options)
        if compiled is None:
            warn_once("codegen", f"tfnmpc solver: C code generation unavailable ({info}); "
                                 f"using the interpreted NLP functions (slower, same result)")
            return funs
        self.compiled, self.library = True, info
        return dict(zip(funs, compiled))

    def _build_chain(self, kinds) -> tuple[Pass, ...]:
        """The passes after a failed first one, in order (module docstring)."""
        o = self.options
        full = [self._full_solver(f"tfnmpc_{self.name}_full", k, o.max_iterations)
                for k in ("exact", "gn") if k in kinds and (k == "exact" or o.gn_retry or len(kinds) == 1)]
        first_solver = "sqp_" + kinds[0]
        chain = [Pass("", first_solver, self._runner(full[0], "", first_solver))]
        robust = self._robust_pass(kinds)
        if robust is not None:
            chain.append(robust)
        if len(full) > 1:
            chain.append(Pass("gn_retry", "sqp_gn", self._runner(full[1], "gn_retry", "sqp_gn")))
        if o.ipopt_rescue and self._ipopt is not None:
            chain.append(Pass("ipopt_rescue", "ipopt", self._ipopt_runner("ipopt_rescue")))
        return tuple(chain)

    def _robust_pass(self, kinds) -> Pass | None:
        """The exact-Hessian pass again with an interior-point QP solver, where qrqp failed."""
        o = self.options
        if not o.robust_qpsol or "exact" not in kinds:
            return None
        if not ca.has_conic(o.robust_qpsol):
            warn_once("robust_qpsol", f"tfnmpc solver: QP solver {o.robust_qpsol!r} is not in this CasADi "
                                      f"build; the sqp chain goes on without its pass (slower on hard ticks)")
            return None
        clock = self._deadline(f"tfnmpc_{self.name}_robust", "sqp_" + o.robust_qpsol)
        bound = self._bind(self._nlpsol(
            f"tfnmpc_{self.name}_robust", "exact", iteration_callback=clock, qpsol=o.robust_qpsol,
            max_iter=min(o.max_iterations, o.exact_max_iterations), qpsol_options={"error_on_fail": False}),
            clock)
        return Pass("robust_qp", "sqp_" + o.robust_qpsol, self._runner(bound, "robust_qp", "sqp_" + o.robust_qpsol))

    def _runner(self, bound, name: str, solver: str):
        def run(x0, p, lam_x0, lam_g0, deadline):
            return self._run(bound, x0, p, lam_x0, lam_g0, deadline, name, solver)
        return run

    def _ipopt_runner(self, name: str):
        def run(x0, p, lam_x0, lam_g0, deadline):
            return self._ipopt.solve(x0, p, lam_x0, lam_g0, deadline, name=name)
        return run

    @property
    def stage_names(self) -> tuple[str, ...]:
        """The names of the chain's passes, in order ("" the first)."""
        return tuple(stage.name for stage in self._chain)

    def reset(self) -> None:
        self._after_ipopt = self._ipopt_unfinished = False

    def set_bounds(self, lbx, ubx) -> None:
        super().set_bounds(lbx, ubx)
        if self._ipopt is not None:
            self._ipopt.set_bounds(lbx, ubx)

    def _budget_start(self, lam_x0, lam_g0):
        """With a deadline: the multipliers the SQP chain starts from. IPOPT's are interior: those of
        inactive constraints are tiny but not zero (below 1e-9 at tol 1e-10), and qrqp takes every
        nonzero one as active, so its first QP removes them one by one (measured on the ridge path's
        first ticks: 110-250 ms for the first SQP solve after IPOPT, 2-5 ms with them zeroed). Only
        under a deadline (or options.zero_inactive_always), so unbounded runs keep their exact iterates."""
        if not self._after_ipopt or lam_x0 is None or lam_g0 is None:
            return lam_x0, lam_g0
        tiny = IPOPT_INACTIVE_MULTIPLIER
        return (np.where(np.abs(lam_x0) < tiny, 0.0, lam_x0), np.where(np.abs(lam_g0) < tiny, 0.0, lam_g0))

    def _full_solver(self, name, kind, max_iter):
        o = self.options
        extra = {"max_iter": max_iter}
        if kind == "exact" and ("gn" in self.hessians or o.ipopt_rescue):  # capped when a retry exists
            extra = {"max_iter": min(max_iter, o.exact_max_iterations),
                     "qpsol_options": {**self._common["qpsol_options"],
                                       "max_iter": o.exact_qp_max_iterations}}
            if o.exact_max_line_search is not None:
                extra["max_iter_ls"] = o.exact_max_line_search
        clock = self._deadline(f"{name}_{kind}", "sqp_" + kind)
        return self._bind(self._nlpsol(f"{name}_{kind}", kind, iteration_callback=clock, **extra), clock)

    def _nlpsol(self, name, hessian, **extra) -> ca.Function:
        return ca.nlpsol(name, "sqpmethod", self._mx_nlp,
                         {**self._common, "hess_lag": self._funs["hess_" + hessian], **extra})

    def _functions(self, kinds) -> dict:
        x, p, f, g = (self.nlp[k] for k in ("x", "p", "f", "g"))
        lam_f, lam_g = ca.SX.sym("lam_f"), ca.SX.sym("lam_g", self.ng)
        out = {"fg": ca.Function("nlp_fg", [x, p], [f, g], ["x", "p"], ["f", "g"]),
               "jac_fg": ca.Function("nlp_jac_fg", [x, p], [f, ca.gradient(f, x), g, ca.jacobian(g, x)],
                                     ["x", "p"], ["f", "grad_f_x", "g", "jac_g_x"])}
        for kind in kinds:
            if kind == "gn":
                r = self.residual
                J_r = ca.jacobian(r, x)
                f_1 = self.penalty if self.penalty is not None else f - ca.sumsqr(r)
                H = lam_f * (2 * ca.mtimes(J_r.T, J_r) + ca.hessian(f_1, x)[0])
            else:
                H = ca.hessian(lam_f * f + ca.dot(lam_g, g), x)[0]
            out["hess_" + kind] = ca.Function(f"nlp_hess_{kind}", [x, p, lam_f, lam_g], [H],
                                              ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        return out

    def _solve_full(self, x0, p, lam_x0, lam_g0, deadline=None) -> SolveResult:
        res = self._solve_stages(x0, p, lam_x0, lam_g0, deadline)
        # an interior-point stage's multipliers (IPOPT's, the robust QP's): zero the inactive ones next
        self._after_ipopt = res.success and res.last.name in INTERIOR_POINT_STAGES
        return res

    def _solve_stages(self, x0, p, lam_x0, lam_g0, deadline) -> SolveResult:
        # A cold start cut by its deadline goes on in IPOPT, from where it stopped, on the next call.
        cold = lam_x0 is None or (deadline is not None and self._ipopt_unfinished)
        if cold and self.options.ipopt_cold_start and self._ipopt is not None:
            res = self._ipopt.solve(x0, p, lam_x0, lam_g0, deadline, name="cold_ipopt")
            self._ipopt_unfinished = res.budget_exceeded
            if res.success or res.budget_exceeded:
                return res
            if not self._time_left(deadline):
                return res.skip(self._chain[0].name, self._chain[0].solver)
            return res.then(self._sqp_chain(x0, p, lam_x0, lam_g0, deadline))
        if deadline is not None or self.options.zero_inactive_always:
            lam_x0, lam_g0 = self._budget_start(lam_x0, lam_g0)
        return self._sqp_chain(x0, p, lam_x0, lam_g0, deadline)

    def _sqp_chain(self, x0, p, lam_x0, lam_g0, deadline=None) -> SolveResult:
        """The passes in order until one converges or is cut (module docstring)."""
        res = None
        for stage in self._chain:
            if res is not None:
                if res.last.outcome is not Outcome.FAILED:
                    break
                if not self._time_left(deadline):
                    return res.skip(stage.name, stage.solver)
            step = stage.run(x0, p, lam_x0, lam_g0, deadline)
            res = step if res is None else res.then(step)
        self.robust_passes += res.ran("robust_qp")
        self.fallbacks += res.ran("gn_retry")
        self.rescues += res.ran("ipopt_rescue")
        return res

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:
        return self._solve_full(x0, p, lam_x0, lam_g0, as_deadline(deadline))
