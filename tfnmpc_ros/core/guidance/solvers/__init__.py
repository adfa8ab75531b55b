"""NLP solver back-ends for the guidance OCP: one call, three solvers.

The OCP module builds a generic NLP once,

    min_w f(w, p)   s.t.   lbg <= g(w, p) <= ubg,   lbx <= w <= ubx,

as a dict {"x": w, "p": p, "f": f, "g": g} of CasADi SX expressions (call nodes such as a parametric
`interpolant` are fine) plus the bound arrays, and hands it to `make_solver(name, ...)`. Every
back-end answers the same call

    res = solver.solve(x0, p, lam_x0=None, lam_g0=None, deadline=None)      -> SolveResult
    res.x, res.f, res.lam_x, res.lam_g          the last stage's iterate
    res.stages                                  every stage run: name, solver, outcome, status,
                                                iterations, time (result.py)
    res.success, res.budget_exceeded, res.iterations, res.time_s, res.status (the string for logs)

Back-ends (`guidance.solver`):

  "ipopt"  the reference: CasADi nlpsol + IPOPT, interpreted, as in the paper. Warm start: when the
           caller passes multipliers they are used, through IPOPT's `warm_start_init_point` (without
           it IPOPT ignores them); a call without multipliers runs the cold configuration.
           `ipopt_warm_start=False` uses x0 only. bench/bench_solvers.py measures both in one run:
           with multipliers the median solve is 1.6-2x faster (as many or fewer iterations).
  "sqp"    fast converged solver: CasADi sqpmethod (SQP with line search) + the qrqp active-set QP
           solver, exact Hessian of the Lagrangian; if a solve fails, optionally the same pass with
           an interior-point QP solver (`robust_qpsol`), a Gauss-Newton retry (`gn_retry`), and IPOPT
           from the same guess if those fail too (`ipopt_rescue`); the NLP functions compiled to C.
           A cold start (no multipliers) is solved by IPOPT (`ipopt_cold_start`). Same answer as
           IPOPT to the tolerance (tests: u0 within 1e-4 N).
  "rti"    real-time iteration: one SQP iteration per call from the caller's (shifted) guess,
           Gauss-Newton Hessian, same compiled functions and QP solver as "sqp". Safe start: the
           first call after construction or `reset()` (cold start, new terrain) runs the converged
           "sqp" solve (the same chain, same iteration limit) instead, and so does a call whose
           single iteration failed (same guess, same call): a failed step is never returned.

Tick budget. `solve(..., deadline=t)` (t in time.perf_counter() seconds; None: no time limit) stops
every stage at the deadline: each nlpsol (IPOPT and sqpmethod alike) carries an `iteration_callback`
that asks it to stop when the next iteration, predicted to last as long as the last one of the same
call, would end past the deadline (IPOPT's own max_wall_time is fixed when the solver is built, so it
could not follow a deadline that moves with each call; the callback makes the same check at the same
point, once per iteration). A stage that would start with less than `min_stage_s` left is not
started (its result is the guess, unsolved). A rescue stage (robust QP pass, Gauss-Newton retry,
IPOPT rescue, the converged solve after a failed RTI step, the SQP chain after a failed cold IPOPT)
starts only with `min_stage_s` of the budget left. A solve stopped or skipped for time ends in a
stage whose outcome is CUT or SKIPPED (`res.budget_exceeded`; its status string ends in
BUDGET_EXCEEDED), not a success; its iterate and multipliers are the solver's when it stopped (a
warm start for the next tick). The iteration limits (max_iterations, exact_max_iterations and
exact_qp_max_iterations) still bound each stage; a single QP is not interrupted, so a solve can end
past the deadline by up to one QP solve. Without a deadline the callback returns at once and changes
nothing (same iterates, same result). Under a deadline two things differ for speed: a cold IPOPT
solve that was cut goes on in IPOPT at the next call (from its iterate and multipliers), and the SQP
chain after an IPOPT solve starts from its multipliers with those of inactive constraints zeroed
(`SqpSolver._budget_start`).

Use in the OCP (built once; per tick only numbers):

    self._solver = make_solver(guidance.solver, {"x": w, "p": p, "f": J, "g": g, "r": r},
                               lbw, ubw, lbg, ubg, options_from_guidance(guidance))
    res = self._solver.solve(w_guess, p_num, lam_x_prev, lam_g_prev)   # lam_* may be None
    u0 = res.x[:2].copy()                                             # copy what you keep
    ...; self._solver.reset()   # on a cold start or a new terrain model (RTI: safe start)

Warm start (measured on the stand-in, test/standin_nlp.py): shift the primal guess in time
(interpolate the previous trajectory at t_k + dt_0); on a non-uniform grid pass the previous
multipliers unshifted: a one-stage shift puts multipliers of the wrong scale at the fine/coarse
junction, and qrqp's active-set warm start then misbehaves (RTI iterates 10-100x less feasible, sqp
ticks up to seconds on the ridge path).

Gauss-Newton Hessian. If the NLP dict carries an extra key "r" (residual vector) with f = r'r + f_1
where f_1 has a constant positive semi-definite Hessian (e.g. linear + L2 slack penalties), the
Hessian of the Lagrangian is replaced by 2 J_r' J_r + hess(f_1): always PSD, cheap (no second
derivatives of the terrain series or the dynamics), exact for the quadratic slack penalties. Pass
f_1 itself as "f1" when it is at hand: hess(f - r'r) is the same matrix, but CasADi differentiates
the whole of f - r'r twice (the stage costs do not cancel symbolically), a much larger function. Without
"r" (or with `hessian="exact"`) the exact Hessian of the Lagrangian is used.

Code generation (codegen.py): the NLP functions are compiled to C once per problem and cached; if
compiling fails the back-end uses the interpreted functions and warns once per process.

Files: result.py (the stages of a solve), options.py (SolverOptions; the chains of each prediction
model are in core/params/solver.py), codegen.py, deadline.py (the tick budget's callback), base.py
(what the back-ends share), ipopt.py, sqp.py (the chain of passes), rti.py.

Hot path. Nothing symbolic happens after construction. Each back-end keeps preallocated numpy input
and output arrays bound to the solver through `Function.buffer()`; `solve` copies the inputs into
them, runs the solver and returns views of the output arrays. The arrays of a SolveResult are
overwritten by the next `solve` of the same solver: copy what you keep.
"""

from __future__ import annotations

from .base import NlpSolver
from .codegen import BufferedFunction, cache_dir, compile_functions
from .ipopt import IpoptSolver
from .options import SolverOptions, options_from_guidance
from .result import (
    BUDGET_EXCEEDED,
    SUCCESS_STATUSES,
    Outcome,
    SolveResult,
    StageResult,
    recorded_budget_exceeded,
    recorded_solved,
)
from .rti import RtiSolver
from .sqp import IPOPT_INACTIVE_MULTIPLIER, SqpSolver

SOLVER_NAMES = ("ipopt", "sqp", "rti")
_BACKENDS = {"ipopt": IpoptSolver, "sqp": SqpSolver, "rti": RtiSolver}

__all__ = ["BUDGET_EXCEEDED", "SUCCESS_STATUSES", "SOLVER_NAMES", "IPOPT_INACTIVE_MULTIPLIER", "Outcome", "SolveResult",
           "StageResult", "SolverOptions", "NlpSolver", "IpoptSolver", "SqpSolver", "RtiSolver", "BufferedFunction",
           "cache_dir", "compile_functions", "make_solver", "options_from_guidance", "recorded_solved",
           "recorded_budget_exceeded"]


def make_solver(name: str, nlp: dict, lbx, ubx, lbg, ubg,
                options: SolverOptions | None = None) -> NlpSolver:
    """The back-end `name` (one of SOLVER_NAMES) for the NLP {"x","p","f","g"[,"r"]} and its bounds."""
    try:
        cls = _BACKENDS[name]
    except KeyError:
        raise ValueError(f"solver must be one of {SOLVER_NAMES}, got {name!r}") from None
    return cls(nlp, lbx, ubx, lbg, ubg, options)
