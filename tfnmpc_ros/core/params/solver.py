"""The sqp back-end's chain of passes for each prediction model (core/guidance/solvers/sqp.py).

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


# The paper's point mass: the exact pass with a Gauss-Newton retry (the ridge path's hard ticks,
# floor and inputs switching, need it) and IPOPT behind it.
POINT_MASS_SQP = SqpChainSettings(
    exact_max_iterations=15, exact_qp_max_iterations=100, gn_retry=True, zero_inactive_always=False,
    robust_qpsol=None, qp_min_multiplier=None, exact_max_line_search=None)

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
#   the pass ends only on the NLP's own KKT test, and long QPs cost more than the extra iterations).
ENVELOPE_SQP = SqpChainSettings(
    exact_max_iterations=8, exact_qp_max_iterations=10, gn_retry=False, zero_inactive_always=True,
    robust_qpsol="piqp", qp_min_multiplier=1e-10, exact_max_line_search=0)

SQP_CHAINS = {"point_mass": POINT_MASS_SQP, "envelope": ENVELOPE_SQP}
