"""The reference back-end: CasADi nlpsol + IPOPT, as in the paper (package docstring)."""

from __future__ import annotations

import casadi as ca

from .base import Bound, NlpSolver
from .result import SolveResult


class IpoptSolver(NlpSolver):
    """The reference: IPOPT through nlpsol, interpreted SX, exact Hessian. With `watch`, `self.watch`
    is the cold solve's IterationDeadline, whose `start(listener)` reports the iterates. `compiled`
    (SqpSolver's rescue and cold start): the compiled functions of an SqpSolver, which IPOPT then
    evaluates instead of the interpreted ones (the same iterates; measured 1.3-1.7x faster per solve
    on the envelope OCP)."""

    name = "ipopt"

    def __init__(self, nlp, lbx, ubx, lbg, ubg, options=None, watch: bool = False, compiled: dict | None = None):
        super().__init__(nlp, lbx, ubx, lbg, ubg, options)
        self._problem, self._derivatives = self.nlp, {}
        if compiled is not None:
            self._problem, self._derivatives = self._compiled_problem(compiled)
        o = self.options
        ipopt = {"print_level": 0, "sb": "yes", "tol": o.tolerance, "max_iter": o.max_iterations,
                 # Bounds are honoured exactly (no relaxation), as the caller relies on u in U.
                 "bound_relax_factor": 0.0, "mu_strategy": "adaptive"}
        self._cold = self._ipopt("tfnmpc_ipopt", ipopt)
        self.watch = self._cold.clock if watch else None  # the cold solve's callback reports its iterates
        self._warm = None
        if o.ipopt_warm_start:
            warm = {**ipopt, "warm_start_init_point": "yes", "warm_start_bound_push": 1e-9,
                    "warm_start_bound_frac": 1e-9, "warm_start_slack_bound_push": 1e-9,
                    "warm_start_slack_bound_frac": 1e-9, "warm_start_mult_bound_push": 1e-9}
            self._warm = self._ipopt("tfnmpc_ipopt_warm", warm)

    def _compiled_problem(self, funs: dict):
        """The NLP and IPOPT's derivative functions (gradient, Jacobian, upper triangle of the exact
        Hessian) on the compiled functions `funs` of an SqpSolver; lam_p is not computed (no derivative
        of the compiled f with respect to p exists, and nothing uses it)."""
        x, p = ca.MX.sym("x", self.nx), ca.MX.sym("p", self.np)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.ng)
        f, g = funs["fg"](x, p)
        _, grad_f, _, jac_g = funs["jac_fg"](x, p)
        hess = funs["hess_exact"](x, p, lam_f, lam_g)
        return {"x": x, "p": p, "f": f, "g": g}, {
            "grad_f": ca.Function("nlp_grad_f", [x, p], [f, grad_f], ["x", "p"], ["f", "grad_f_x"]),
            "jac_g": ca.Function("nlp_jac_g", [x, p], [g, jac_g], ["x", "p"], ["g", "jac_g_x"]),
            "hess_lag": ca.Function("nlp_hess_l", [x, p, lam_f, lam_g], [ca.triu(hess)],
                                    ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]),
            "calc_lam_p": False, "no_nlp_grad": True}

    def _ipopt(self, name: str, ipopt: dict):
        clock = self._deadline(name, "ipopt")
        return self._bind(ca.nlpsol(name, "ipopt", self._problem, {"print_time": False, "ipopt": ipopt,
                                                                   "iteration_callback": clock,
                                                                   **self._derivatives}), clock)

    def bound_for(self, lam_x0, lam_g0) -> Bound:
        """The nlpsol a call with these multipliers runs (the warm one when both are given)."""
        return self._warm if self._warm is not None and lam_x0 is not None and lam_g0 is not None else self._cold

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None, name: str = "") -> SolveResult:
        """One IPOPT solve; `name` is the stage's name in the result (the sqp chain's cold start and
        rescue name theirs)."""
        bound = self.bound_for(lam_x0, lam_g0)
        if bound is self._warm:
            return self._run(bound, x0, p, lam_x0, lam_g0, deadline, name, "ipopt")
        # Without warm_start_init_point IPOPT ignores multipliers; do not pretend to pass them.
        return self._run(bound, x0, p, None, None, deadline, name, "ipopt")
