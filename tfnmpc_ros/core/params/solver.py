"""The back-ends' chains for each prediction model: the sqp passes (core/guidance/solvers/sqp.py) and
the real-time iteration's steps (core/guidance/solvers/rti.py).

Not ROS parameters: they belong to the prediction model (guidance.model) and were chosen by
measurement on it (docs/envelope.md "Solver"); `core.guidance.solvers.options_from_guidance` takes
the preset of the model flown. One definition here, so the solver code holds no model's numbers.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SqpChainSettings:
    """One model's sqp chain: the capped exact-Hessian qrqp pass, then (optionally) the same pass with
    an interior-point QP solver, a Gauss-Newton retry, and IPOPT."""

    # The exact-Hessian pass gives up after this many SQP iterations (then the next pass runs): on hard
    # ticks its QPs can need hundreds of active-set iterations; each of its QPs stops at the second limit.
    exact_max_iterations: int
    exact_qp_max_iterations: int
    # The Gauss-Newton retry between a failed exact-Hessian pass and the IPOPT rescue.
    gn_retry: bool
    # The chain after an IPOPT solve starts from IPOPT's multipliers with those of inactive constraints
    # zeroed always, not only under a deadline.
    zero_inactive_always: bool
    # A second exact-Hessian pass with this QP solver (a CasADi conic plugin name; None: none) between a
    # failed qrqp pass and the rest of the chain.
    robust_qpsol: str | None
    # qrqp's min_lam, the smallest multiplier its active set keeps (None: qrqp's own default).
    qp_min_multiplier: float | None
    # sqpmethod's max_iter_ls in the capped exact-Hessian qrqp pass (None: sqpmethod's own; 0: full steps).
    exact_max_line_search: int | None
    # rti: Gauss-Newton steps a tick takes with qrqp (each QP capped at rti_qp_max_iterations) until one
    # ends nearly feasible, then as many with robust_qpsol; with rti_converge the qrqp steps go on
    # (within rti_max_steps) until the SQP's own KKT test passes.
    rti_max_steps: int = 3
    rti_qp_max_iterations: int = 100
    rti_converge: bool = False


# The paper's point mass: the exact pass with a Gauss-Newton retry (the ridge path's hard ticks,
# floor and inputs switching, need it) and IPOPT behind it. Its real-time iteration converges within
# its 3 steps where it can: with the truth model's lags the prediction model errs by metres, and a
# single step per tick then tracks worse (point-mass guidance on the truth model, default path: RMS
# 3.79 m against 3.23 m converged, docs/envelope.md "Bounded ticks").
POINT_MASS_SQP = SqpChainSettings(
    exact_max_iterations=15, exact_qp_max_iterations=100, gn_retry=True, zero_inactive_always=False,
    robust_qpsol=None, qp_min_multiplier=None, exact_max_line_search=None, rti_converge=True)

# The airframe's envelope (measured on the truth model, docs/envelope.md "Solver"):
# - no Gauss-Newton retry: on a 65 m step the failing retries took 0.8 s a tick, IPOPT then 20 ms;
# - an exact-Hessian pass started from IPOPT's interior multipliers fails ("Search direction becomes
#   too small") and calls the rescue again, tick after tick: inactive ones are always zeroed;
# - qrqp cycles at degenerate active sets (thrusts on their box fixing the speed of a stage whose soft
#   limit is active as well): keeping only multipliers above 1e-10 drops such a row, and where qrqp
#   fails all the same the interior-point QP solver PIQP is not troubled by them;
# - the qrqp pass takes full steps (sqpmethod's line search never rejects a step, it only shortens it,
#   and shortened steps cost iterations here), is capped at 8 SQP iterations (its good solves take
#   3-5; its failures cycle to any limit) and 10 QP iterations (a QP stopped there still gives a step:
#   the pass ends only on the NLP's own KKT test, and long QPs cost more than the extra iterations);
# - its real-time iteration accepts the first nearly feasible step (going on to convergence doubled
#   the steep ticks' cost for no gain in clearance), and where qrqp's step fails, PIQP's step follows.
ENVELOPE_SQP = SqpChainSettings(
    exact_max_iterations=8, exact_qp_max_iterations=10, gn_retry=False, zero_inactive_always=True,
    robust_qpsol="piqp", qp_min_multiplier=1e-10, exact_max_line_search=0, rti_qp_max_iterations=30)

SQP_CHAINS = {"point_mass": POINT_MASS_SQP, "envelope": ENVELOPE_SQP}


# The emulated tick budget (core/guidance/solvers/deadline.py WorkClock): the cost (s) of one iteration
# of each kind of solver work on each model's OCP (N = 20), a high percentile (p95) of the CPU time per
# iteration measured on this machine (2-core AMD EPYC VM, 2026-12-23) by `bench/bench_work_costs.py`
# (docs/envelope.md "Bounded ticks"), so that a run under the emulated budget cuts where the node on this
# machine would, or earlier. Kinds: an RTI step with qrqp / PIQP, an SQP iteration of the exact,
# Gauss-Newton and PIQP passes, an IPOPT iteration. The point mass has no PIQP pass: its entries are the
# envelope's (a larger OCP, so an upper bound); the envelope has no Gauss-Newton pass: its exact pass's.
WORK_COSTS = {
    "point_mass": {"rti": 0.40e-3, "rti_piqp": 1.8e-3, "sqp_exact": 0.68e-3, "sqp_gn": 0.76e-3, "sqp_piqp": 3.2e-3,
                   "ipopt": 1.23e-3},
    "envelope": {"rti": 2.53e-3, "rti_piqp": 1.78e-3, "sqp_exact": 1.13e-3, "sqp_gn": 1.13e-3, "sqp_piqp": 3.20e-3,
                 "ipopt": 3.23e-3},
}
