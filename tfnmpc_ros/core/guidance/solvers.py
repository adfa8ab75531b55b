"""NLP solver back-ends for the guidance OCP: one call, three solvers.

The OCP module builds a generic NLP once,

    min_w f(w, p)   s.t.   lbg <= g(w, p) <= ubg,   lbx <= w <= ubx,

as a dict {"x": w, "p": p, "f": f, "g": g} of CasADi SX expressions (call nodes such as a parametric
`interpolant` are fine) plus the bound arrays, and hands it to `make_solver(name, ...)`. Every
back-end answers the same call

    res = solver.solve(x0, p, lam_x0=None, lam_g0=None, deadline=None)      -> SolveResult
    res.x, res.f, res.lam_x, res.lam_g, res.status, res.success, res.iterations, res.time_s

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
point, once per iteration). A stage that would start with less than `min_stage_s` left is not started (its result
is the guess, unsolved). A rescue stage (robust QP pass, Gauss-Newton retry, IPOPT rescue, the converged solve after
a failed RTI step, the SQP chain after a failed cold IPOPT) starts only with `min_stage_s` of the
budget left. A solve stopped or skipped for time returns status ending in
BUDGET_EXCEEDED, not a success; its iterate and multipliers are the solver's when it stopped (a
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

Code generation. The functions f/g, their first derivatives and the Hessian are generated as one C
file, compiled with the system compiler ($CC, else gcc) on first use, and cached as a shared library in
$TFNMPC_CACHE_DIR, else $XDG_CACHE_HOME/tfnmpc_ros, else ~/.cache/tfnmpc_ros. The file name is a hash
of the generated C source, the compiler command and flags and the CasADi version: any change of
problem (N, weights, bounds in the expressions, terrain slots) or options gives a new file, an
unchanged problem loads in milliseconds. If compiling or loading fails (no compiler, broken $CC,
read-only cache) the back-end uses the interpreted functions and warns once per process; it never
fails for that reason.

Hot path. Nothing symbolic happens after construction. Each back-end keeps preallocated numpy input
and output arrays bound to the solver through `Function.buffer()`; `solve` copies the inputs into
them, runs the solver and returns views of the output arrays. The arrays of a SolveResult are
overwritten by the next `solve` of the same solver: copy what you keep.
"""

from __future__ import annotations

import hashlib
import logging
import math
import os
import shlex
import subprocess
import tempfile
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)

SOLVER_NAMES = ("ipopt", "sqp", "rti")
# |multiplier| below this after an IPOPT solve is an inactive constraint's (SqpSolver._budget_start).
IPOPT_INACTIVE_MULTIPLIER = 1e-8
# Return statuses of a successful solve: IPOPT's that CasADi reports as success (stats()["success"]),
# sqpmethod's, and an accepted RTI step. A back-end prefixes what it did before the final solve
# ("gn_retry:", "safe_start:", "rti_failed:...;safe_start:"), so the last part decides (`solved`).
SUCCESS_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level", "Feasible_Point_Found", "rti"})
# The last part of the status of a solve stopped (or a rescue stage skipped) at its deadline.
BUDGET_EXCEEDED = "budget_exceeded"


def solved(status: str) -> bool:
    """Whether a SolveResult.status (as logged and recorded) is a successful solve."""
    return _last(status) in SUCCESS_STATUSES


def budget_exceeded(status: str) -> bool:
    """Whether a SolveResult.status is that of a solve cut off by its deadline (tick budget)."""
    return _last(status) == BUDGET_EXCEEDED


def _last(status: str) -> str:
    return str(status).replace(";", ":").rsplit(":", 1)[-1]


@dataclass(frozen=True)
class SolverOptions:
    """Back-end settings. `tolerance` is IPOPT's tol; `sqp_tolerance` is sqpmethod's tol_pr = tol_du
    (sqp, rti safe start); `max_iterations` is IPOPT's max_iter and the SQP iteration limit of sqp's
    Gauss-Newton pass."""

    tolerance: float = 1e-10
    max_iterations: int = 200
    # "auto": sqp = exact Hessian, Gauss-Newton retry; rti = Gauss-Newton steps (both need nlp["r"],
    # else exact only). "exact" / "gauss-newton": that one only.
    hessian: str = "auto"
    codegen: bool = True               # compile the NLP functions to C (sqp, rti)
    cache_dir: str | None = None       # default: see module docstring
    cflags: tuple = ("-O1", "-fPIC", "-shared")
    ipopt_warm_start: bool = True      # pass multipliers with warm_start_init_point (faster, bench)
    sqp_tolerance: float = 1e-6        # sqpmethod tol_pr / tol_du (KKT residual, cost units)
    # The exact-Hessian pass gives up early (then the Gauss-Newton pass runs): on hard ticks
    # (ridge path, floor and inputs switching) its QPs can need hundreds of active-set iterations.
    exact_max_iterations: int = 15
    exact_qp_max_iterations: int = 100
    # sqp: the Gauss-Newton retry between a failed exact-Hessian pass and the IPOPT rescue. Off, a
    # failed exact pass goes to IPOPT at once (measured on a steep envelope path: the failing GN passes
    # took 0.8 s per tick, IPOPT then 20 ms; docs/envelope.md).
    gn_retry: bool = True
    # sqp: the SQP chain after an IPOPT solve starts from IPOPT's multipliers with those of inactive
    # constraints zeroed (`SqpSolver._budget_start`) always, not only under a deadline. On the envelope
    # model an exact-Hessian pass started from the interior multipliers fails ("Search direction
    # becomes too small") and calls the rescue again, tick after tick.
    zero_inactive_always: bool = False
    # sqp: a second exact-Hessian pass with this QP solver (CasADi conic plugin name; None: none)
    # between a failed qrqp pass and the rest of the chain. qrqp cycles at degenerate active sets
    # (inputs on their bounds fixing a state whose soft limit is active as well: "Enforced ... Dropped
    # ... for regularity" until its iteration limit); an interior-point QP solver is not troubled by
    # them (docs/envelope.md).
    robust_qpsol: str | None = None
    # sqp: qrqp's min_lam, the smallest multiplier its active set keeps (None: qrqp's default). At
    # such a degenerate vertex the soft limit's multiplier goes to zero while qrqp holds the row: a
    # positive threshold drops the row and the QP converges (the recorded reversed-ridge tick of
    # test_envelope.py, on which qrqp's default cycles to the QP limit and the pass fails).
    qp_min_multiplier: float | None = None
    # sqp: sqpmethod's max_iter_ls in the capped exact-Hessian qrqp pass (None: sqpmethod's own, 3;
    # 0: full steps). sqpmethod accepts its last trial step whether or not it meets the Armijo test,
    # so its line search never rejects a step, it only shortens it (to 0.8^2 at most); on the
    # envelope model the shortened steps cost SQP iterations (docs/envelope.md "Solver").
    exact_max_line_search: int | None = None
    rti_max_infeasibility: float = 1.0  # an RTI step ending more infeasible than this is a failure
    ipopt_rescue: bool = True           # sqp / RTI safe start: IPOPT when both SQP passes failed
    ipopt_cold_start: bool = True       # sqp / RTI safe start without multipliers: IPOPT first
    min_stage_s: float = 0.002          # with a deadline: a rescue stage needs this much time left (s)


@dataclass
class SolveResult:
    x: np.ndarray
    f: float
    lam_x: np.ndarray
    lam_g: np.ndarray
    status: str
    success: bool
    iterations: int
    time_s: float


_warned: set[str] = set()


def _warn_once(key: str, message: str) -> None:
    if key in _warned:
        return
    _warned.add(key)
    log.warning(message)
    warnings.warn(message, RuntimeWarning, stacklevel=3)


def cache_dir(options: SolverOptions | None = None) -> Path:
    if options is not None and options.cache_dir:
        return Path(options.cache_dir)
    if os.environ.get("TFNMPC_CACHE_DIR"):
        return Path(os.environ["TFNMPC_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "tfnmpc_ros"


def _compiler() -> list[str]:
    return shlex.split(os.environ.get("CC") or "gcc")


def compile_functions(name: str, functions: list[ca.Function], options: SolverOptions):
    """Generate `functions` as one C file, compile (cached by hash) and load them.

    Returns (list of external Functions, path of the library) or (None, reason) on any failure.
    """
    gen = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    for fun in functions:
        gen.add(fun)
    source = gen.dump()
    cc = _compiler()
    key = hashlib.sha256("\0".join([source, " ".join(cc), " ".join(options.cflags), ca.__version__])
                         .encode()).hexdigest()[:20]
    folder = cache_dir(options)
    lib = folder / f"{name}-{key}.so"
    if not lib.exists():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
                src = Path(tmp) / f"{name}.c"
                src.write_text(source)
                out = Path(tmp) / "lib.so"
                t0 = time.perf_counter()
                proc = subprocess.run([*cc, *options.cflags, str(src), "-o", str(out), "-lm"],
                                      capture_output=True, text=True, timeout=900)
                if proc.returncode != 0:
                    return None, f"compiler {' '.join(cc)!r} failed: {proc.stderr.strip()[:300]}"
                os.replace(out, lib)  # atomic: concurrent builders never load a half-written file
                log.info("compiled %s in %.1f s -> %s", name, time.perf_counter() - t0, lib)
        except (OSError, subprocess.SubprocessError) as exc:
            return None, f"cannot compile with {' '.join(cc)!r}: {exc}"
    try:
        return [ca.external(fun.name(), str(lib)) for fun in functions], lib
    except RuntimeError as exc:
        return None, f"cannot load {lib}: {str(exc).splitlines()[0]}"


class BufferedFunction:
    """A dense CasADi Function called on preallocated numpy arrays through `Function.buffer()`: a few
    microseconds per call where the plain call spends ~0.1 ms converting numpy arrays. The returned
    arrays are overwritten by the next call: copy what you keep."""

    def __init__(self, fun: ca.Function):
        self._buf, self._call = fun.buffer()
        self.args = [np.zeros(fun.nnz_in(i)) for i in range(fun.n_in())]
        self.res = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *args) -> list[np.ndarray]:
        for a, v in zip(self.args, args):
            a[:] = v
        self._call()
        return self.res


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
        self._bound = []  # the argument buffers of every bound nlpsol (set_bounds updates them)

    @staticmethod
    def _vec(v, n):
        a = np.array(v, dtype=float).reshape(-1)
        if a.size != n:
            raise ValueError(f"bound vector has {a.size} entries, expected {n}")
        return a

    def _deadline(self, name: str) -> IterationDeadline:
        """A deadline callback for the nlpsol `name` (kept alive with the solver: CasADi holds a pointer)."""
        return IterationDeadline(f"{name}_deadline", self.nx, self.ng, self.np)

    def _bind(self, fun: ca.Function, clock: IterationDeadline | None = None):
        """Preallocated arguments/results of an nlpsol Function, bound with Function.buffer(); with its
        deadline callback `clock` (None: the solve has no time limit)."""
        buf, call = fun.buffer()
        args = {n: np.zeros(fun.nnz_in(n)) for n in fun.name_in()}
        res = {n: np.zeros(fun.nnz_out(n)) for n in fun.name_out()}
        for i, n in enumerate(fun.name_in()):
            buf.set_arg(i, memoryview(args[n]))
        for i, n in enumerate(fun.name_out()):
            buf.set_res(i, memoryview(res[n]))
        args["lbx"][:], args["ubx"][:] = self.lbx, self.ubx
        args["lbg"][:], args["ubg"][:] = self.lbg, self.ubg
        self._bound.append(args)
        return buf, call, args, res, clock

    def set_bounds(self, lbx, ubx) -> None:
        """New variable bounds for every later solve (numbers only: no new solver)."""
        self.lbx[:], self.ubx[:] = self._vec(lbx, self.nx), self._vec(ubx, self.nx)
        for args in self._bound:
            args["lbx"][:], args["ubx"][:] = self.lbx, self.ubx

    def _time_left(self, bound, deadline: float | None) -> bool:
        """Whether a stage run on `bound` may start before `deadline`: options.min_stage_s left (the
        stage itself stops once its next iteration would not fit)."""
        return deadline is None or deadline - time.perf_counter() >= self.options.min_stage_s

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

    def _run(self, bound, x0, p, lam_x0, lam_g0, deadline=None) -> SolveResult:
        buf, call, args, res, clock = bound
        self._load(args, x0, p, lam_x0, lam_g0)
        if deadline is not None and deadline - time.perf_counter() < self.options.min_stage_s:
            # No time even to start (the solver's set-up alone takes ms): the guess, unsolved.
            np.clip(args["x0"], self.lbx, self.ubx, out=res["x"])
            res["lam_x"][:], res["lam_g"][:] = args["lam_x0"], args["lam_g0"]
            return SolveResult(res["x"], math.nan, res["lam_x"], res["lam_g"], BUDGET_EXCEEDED, False, 0, 0.0)
        if clock is not None:
            clock.arm(deadline)
        t0 = time.perf_counter()
        call()
        stats = buf.stats()
        dt = time.perf_counter() - t0
        status = str(stats.get("return_status", "unknown"))
        if clock is not None:
            if clock.stopped:
                status = BUDGET_EXCEEDED
            clock.arm(None)
        ok = bool(stats.get("success", False)) and bool(np.isfinite(res["x"]).all())
        # Iterates are inside the bounds up to the QP/IPOPT round-off; make it exact for consumers.
        np.clip(res["x"], self.lbx, self.ubx, out=res["x"])
        return SolveResult(res["x"], float(res["f"][0]), res["lam_x"], res["lam_g"], status, ok,
                           int(stats.get("iter_count", -1)), dt)

    def _skipped(self, last: SolveResult) -> SolveResult:
        """`last` (a failed stage) as the result of a solve whose next stage had no time left."""
        if not budget_exceeded(last.status):
            last.status = f"{last.status};{BUDGET_EXCEEDED}"
        last.success = False
        return last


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
        self.watch = self._cold[4] if watch else None  # the cold solve's callback reports its iterates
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
        clock = self._deadline(name)
        return self._bind(ca.nlpsol(name, "ipopt", self._problem, {"print_time": False, "ipopt": ipopt,
                                                                   "iteration_callback": clock,
                                                                   **self._derivatives}), clock)

    def bound_for(self, lam_x0, lam_g0):
        """The nlpsol a call with these multipliers runs (the warm one when both are given)."""
        return self._warm if self._warm is not None and lam_x0 is not None and lam_g0 is not None else self._cold

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:
        bound = self.bound_for(lam_x0, lam_g0)
        if bound is self._warm:
            return self._run(bound, x0, p, lam_x0, lam_g0, deadline)
        # Without warm_start_init_point IPOPT ignores multipliers; do not pretend to pass them.
        return self._run(bound, x0, p, None, None, deadline)


class SqpSolver(NlpSolver):
    """Converged SQP: sqpmethod + qrqp on compiled functions.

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
        funs = self._functions(kinds)
        if o.codegen:
            compiled, info = compile_functions("tfnmpc_nlp_" + "_".join(kinds), list(funs.values()), o)
            if compiled is None:
                _warn_once("codegen", f"tfnmpc solver: C code generation unavailable ({info}); "
                                      f"using the interpreted NLP functions (slower, same result)")
            else:
                funs = dict(zip(funs, compiled))
                self.compiled, self.library = True, info
        # The oracle is fg itself, so line search and the final evaluation also run compiled code.
        xs, ps = ca.MX.sym("x", self.nx), ca.MX.sym("p", self.np)
        f_mx, g_mx = funs["fg"](xs, ps)
        self._mx_nlp = {"x": xs, "p": ps, "f": f_mx, "g": g_mx}
        self._funs = funs
        self._common = {
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False,
                              **({} if o.qp_min_multiplier is None else {"min_lam": o.qp_min_multiplier})},
            "print_time": False, "print_header": False, "print_iteration": False,
            "print_status": False, "tol_pr": o.sqp_tolerance, "tol_du": o.sqp_tolerance,
            "jac_fg": funs["jac_fg"], "calc_lam_p": False, "no_nlp_grad": True,
            "error_on_fail": False,
        }
        self._full = [self._full_solver(f"tfnmpc_{self.name}_full", k, o.max_iterations)
                      for k in ("exact", "gn") if k in kinds and (k == "exact" or o.gn_retry or len(kinds) == 1)]
        # the exact-Hessian pass again with an interior-point QP solver, where qrqp failed
        self._robust = None
        if o.robust_qpsol and "exact" in kinds and not ca.has_conic(o.robust_qpsol):
            _warn_once("robust_qpsol", f"tfnmpc solver: QP solver {o.robust_qpsol!r} is not in this CasADi "
                                       f"build; the sqp chain goes on without its pass (slower on hard ticks)")
        elif o.robust_qpsol and "exact" in kinds:
            clock = self._deadline(f"tfnmpc_{self.name}_robust")
            self._robust = self._bind(self._nlpsol(
                f"tfnmpc_{self.name}_robust", "exact", iteration_callback=clock, qpsol=o.robust_qpsol,
                max_iter=min(o.max_iterations, o.exact_max_iterations), qpsol_options={"error_on_fail": False}),
                clock)
        self.fallbacks = self.rescues = self.robust_passes = 0
        # IPOPT on the same NLP: the last resort of a tick on which both SQP passes failed (measured:
        # 2 ticks in 870 on a 250 m wall, "Search_Direction_Becomes_Too_Small"), and the cold start:
        # from a guess without multipliers the SQP chain needs 20-30 iterations of expensive QPs
        # (140-210 ms on the default OCP, over the 100 ms tick), IPOPT 15-30 ms.
        compiled = self._funs if self.compiled and "hess_exact" in self._funs else None
        self._ipopt = (IpoptSolver(nlp, lbx, ubx, lbg, ubg, self.options, compiled=compiled)
                       if self.options.ipopt_rescue or self.options.ipopt_cold_start else None)
        self._after_ipopt = False      # the last result came from IPOPT (its multipliers are interior)
        self._ipopt_unfinished = False  # the last cold IPOPT solve was cut by its deadline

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
        under a deadline, so unbounded runs keep their exact iterates."""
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

        clock = self._deadline(f"{name}_{kind}")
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
        last = str(res.status).replace(";", ":").split(":")
        # an interior-point stage's multipliers (IPOPT's, the robust QP's): zero the inactive ones next
        self._after_ipopt = res.success and bool({"cold_ipopt", "ipopt_rescue", "robust_qp"} & set(last))
        return res

    def _solve_stages(self, x0, p, lam_x0, lam_g0, deadline) -> SolveResult:
        # A cold start cut by its deadline goes on in IPOPT, from where it stopped, on the next call.
        cold = lam_x0 is None or (deadline is not None and self._ipopt_unfinished)
        if cold and self.options.ipopt_cold_start and self._ipopt is not None:
            res = self._ipopt.solve(x0, p, lam_x0, lam_g0, deadline)
            res.status = "cold_ipopt:" + res.status
            self._ipopt_unfinished = budget_exceeded(res.status)
            if res.success:
                return res
            if budget_exceeded(res.status) or not self._time_left(self._full[0], deadline):
                return self._skipped(res)
            spent, tried = res.time_s, res.iterations
            res = self._sqp_chain(x0, p, lam_x0, lam_g0, deadline)
            res.time_s += spent
            res.iterations += tried
            return res
        if deadline is not None or self.options.zero_inactive_always:
            lam_x0, lam_g0 = self._budget_start(lam_x0, lam_g0)
        return self._sqp_chain(x0, p, lam_x0, lam_g0, deadline)

    def _sqp_chain(self, x0, p, lam_x0, lam_g0, deadline=None) -> SolveResult:
        res = self._run(self._full[0], x0, p, lam_x0, lam_g0, deadline)
        if not res.success and self._robust is not None and not budget_exceeded(res.status):
            if not self._time_left(self._robust, deadline):
                return self._skipped(res)
            self.robust_passes += 1
            first = res
            res = self._run(self._robust, x0, p, lam_x0, lam_g0, deadline)
            res.iterations += first.iterations
            res.time_s += first.time_s
            res.status = f"{first.status};robust_qp:{res.status}"
        if not res.success and len(self._full) > 1 and not budget_exceeded(res.status):
            if not self._time_left(self._full[1], deadline):
                return self._skipped(res)
            self.fallbacks += 1
            first = res
            res = self._run(self._full[1], x0, p, lam_x0, lam_g0, deadline)
            res.iterations += first.iterations
            res.time_s += first.time_s
            res.status = "gn_retry:" + res.status
        if not res.success and self.options.ipopt_rescue and self._ipopt is not None \
                and not budget_exceeded(res.status):
            if not self._time_left(self._ipopt.bound_for(lam_x0, lam_g0), deadline):
                return self._skipped(res)
            self.rescues += 1
            failed = res
            res = self._ipopt.solve(x0, p, lam_x0, lam_g0, deadline)
            res.iterations += failed.iterations
            res.time_s += failed.time_s
            res.status = f"{failed.status};ipopt_rescue:{res.status}"
        return res

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:
        return self._solve_full(x0, p, lam_x0, lam_g0, deadline)


class RtiSolver(SqpSolver):
    """Real-time iteration: one SQP step per call (Gauss-Newton Hessian if nlp has "r", qrqp, full step,
    no line search) from the caller's shifted guess. Safe start: the converged "sqp" solve on the first
    call and on the call after `reset()` (the guidance calls it on a cold start or a new terrain
    model); a failed step is replaced in the same call by that solve from the same guess, so a
    returned result is never a failed step (status "rti_failed:...;safe_start:...")."""

    name = "rti"

    def __init__(self, nlp, lbx, ubx, lbg, ubg, options=None):
        super().__init__(nlp, lbx, ubx, lbg, ubg, options)
        step = "gn" if "gn" in self.hessians else "exact"
        # sqpmethod reports a failed QP of its last iteration only as "Maximum_Iterations_Exceeded"
        # (error_on_fail would raise, but casadi then dumps the whole QP to stderr); so the step is
        # judged by the constraint violation at the new iterate (output g), see solve().
        self.step_qpsol_options = dict(self._common["qpsol_options"])
        self._step = self._bind(self._nlpsol("tfnmpc_rti", step, max_iter=1, max_iter_ls=0,
                                             qpsol_options=self.step_qpsol_options))
        self._viol = np.zeros(self.ng)
        self._need_start = True
        self.safe_starts = 0

    def reset(self) -> None:
        super().reset()
        self._need_start = True

    def _run_result_of_step(self, spent: float) -> SolveResult:
        """The failed step's iterate as a (failed) result: the budget left no time for a safe start."""
        res = self._step[3]
        return SolveResult(res["x"], float(res["f"][0]), res["lam_x"], res["lam_g"], "", False, 1, spent)

    def _infeasibility(self) -> float:
        g = self._step[3]["g"]
        np.subtract(self.lbg, g, out=self._viol)
        np.maximum(self._viol, 0.0, out=self._viol)
        worst = float(self._viol.max(initial=0.0))
        np.subtract(g, self.ubg, out=self._viol)
        return max(worst, float(self._viol.max(initial=0.0)))

    def solve(self, x0, p, lam_x0=None, lam_g0=None, deadline=None) -> SolveResult:
        if not self._need_start:
            t0 = time.perf_counter()
            if deadline is not None:
                lam_x0, lam_g0 = self._budget_start(lam_x0, lam_g0)
            try:
                res = self._run(self._step, x0, p, lam_x0, lam_g0)
                failed = res.status
                # One iteration ends with "Maximum_Iterations_Exceeded" by design (0 iterations and
                # "Solve_Succeeded" if the guess already meets the tolerance); the step is good when
                # the new iterate is finite and (nearly) feasible: a shifted guess is within a few
                # cm of feasible and one Newton-type step improves it.
                if res.status in ("Maximum_Iterations_Exceeded", "Solve_Succeeded") and \
                        bool(np.isfinite(res.x).all()) and \
                        self._infeasibility() <= self.options.rti_max_infeasibility:
                    res.success, res.status = True, "rti"
                    self._after_ipopt = False
                    return res
            except RuntimeError as exc:
                failed = "qp_failed" if "conic" in str(exc) else "error"
            spent = time.perf_counter() - t0
            # A failed step is never returned: this tick becomes a safe start from the same guess,
            # when the budget leaves time for it.
            if deadline is not None and deadline - time.perf_counter() < self.options.min_stage_s:
                res = self._run_result_of_step(spent)
                res.status = f"rti_failed:{failed};{BUDGET_EXCEEDED}"
                self._need_start = True  # the next call is a safe start
                return res
            res = self._solve_full(x0, p, lam_x0, lam_g0, deadline)
            res.time_s += spent
            res.status = f"rti_failed:{failed};safe_start:{res.status}"
        else:
            res = self._solve_full(x0, p, lam_x0, lam_g0, deadline)
            res.status = "safe_start:" + res.status
        self.safe_starts += 1
        self._need_start = not res.success
        return res


_BACKENDS = {"ipopt": IpoptSolver, "sqp": SqpSolver, "rti": RtiSolver}


def options_from_guidance(guidance, **overrides) -> SolverOptions:
    """SolverOptions from a GuidanceParams (tolerance, max_iterations); keyword overrides win.

    The envelope model's sqp chain (measured on the truth model, docs/envelope.md "Solver"): a failed
    exact-Hessian qrqp pass goes to the same pass with PIQP, then to IPOPT, with no Gauss-Newton retry
    (on a 65 m step the failing retries took 0.8 s a tick); the qrqp pass takes full steps and is
    capped at 8 SQP iterations (its good solves take 3-5; its failures cycle to any limit) and 10 QP
    iterations (a QP stopped there still gives a step: the pass ends only on the NLP's own KKT test,
    and the long QPs cost more than the extra SQP iterations); IPOPT's inactive multipliers are
    always zeroed before the next SQP."""
    envelope = getattr(guidance, "model", "point_mass") == "envelope"
    model = {"gn_retry": False, "zero_inactive_always": True, "robust_qpsol": "piqp",
             "exact_max_iterations": 8, "exact_qp_max_iterations": 10,
             "qp_min_multiplier": 1e-10, "exact_max_line_search": 0} if envelope else {}
    return SolverOptions(**{"tolerance": guidance.tolerance, "max_iterations": guidance.max_iterations,
                            **model, **overrides})


def make_solver(name: str, nlp: dict, lbx, ubx, lbg, ubg,
                options: SolverOptions | None = None) -> NlpSolver:
    """The back-end `name` (one of SOLVER_NAMES) for the NLP {"x","p","f","g"[,"r"]} and its bounds."""
    try:
        cls = _BACKENDS[name]
    except KeyError:
        raise ValueError(f"solver must be one of {SOLVER_NAMES}, got {name!r}") from None
    return cls(nlp, lbx, ubx, lbg, ubg, options)
