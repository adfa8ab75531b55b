"""The back-ends' settings, and the ones a guidance's parameters give."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from ...params.solver import POINT_MASS_SQP, SQP_CHAINS

_PM = POINT_MASS_SQP


@dataclass(frozen=True)
class SolverOptions:
    """Back-end settings. `tolerance` is IPOPT's tol; `sqp_tolerance` is sqpmethod's tol_pr = tol_du
    (sqp, rti safe start); `max_iterations` is IPOPT's max_iter and the SQP iteration limit of sqp's
    Gauss-Newton pass. The sqp chain's fields (exact_max_iterations ... exact_max_line_search) default
    to the point mass's preset and are described with it (core/params/solver.py)."""

    tolerance: float = 1e-10
    max_iterations: int = 200
    # "auto": sqp = exact Hessian, Gauss-Newton retry; rti = Gauss-Newton steps (both need nlp["r"],
    # else exact only). "exact" / "gauss-newton": that one only.
    hessian: str = "auto"
    codegen: bool = True               # compile the NLP functions to C (sqp, rti)
    cache_dir: str | None = None       # default: codegen.cache_dir
    cflags: tuple = ("-O1", "-fPIC", "-shared")
    ipopt_warm_start: bool = True      # pass multipliers with warm_start_init_point (faster, bench)
    sqp_tolerance: float = 1e-6        # sqpmethod tol_pr / tol_du (KKT residual, cost units)
    exact_max_iterations: int = _PM.exact_max_iterations
    exact_qp_max_iterations: int = _PM.exact_qp_max_iterations
    gn_retry: bool = _PM.gn_retry
    zero_inactive_always: bool = _PM.zero_inactive_always
    robust_qpsol: str | None = _PM.robust_qpsol
    qp_min_multiplier: float | None = _PM.qp_min_multiplier
    exact_max_line_search: int | None = _PM.exact_max_line_search
    rti_max_infeasibility: float = 1.0  # an RTI step ending more infeasible than this is a failure
    rti_max_steps: int = _PM.rti_max_steps
    rti_qp_max_iterations: int = _PM.rti_qp_max_iterations
    rti_converge: bool = _PM.rti_converge
    ipopt_rescue: bool = True           # sqp / RTI safe start: IPOPT when both SQP passes failed
    ipopt_cold_start: bool = True       # sqp / RTI safe start without multipliers: IPOPT first
    min_stage_s: float = 0.002          # with a deadline: a rescue stage needs this much time left (s)


def options_from_guidance(guidance, **overrides) -> SolverOptions:
    """SolverOptions from a GuidanceParams: its tolerance and iteration limit, the sqp chain of its
    prediction model (core/params/solver.py SQP_CHAINS); keyword overrides win."""
    chain = SQP_CHAINS[getattr(guidance, "model", "point_mass")]
    return SolverOptions(**{"tolerance": guidance.tolerance, "max_iterations": guidance.max_iterations,
                            **dataclasses.asdict(chain),
                            **overrides})
