"""What a solve did: the stages a back-end ran, each with its outcome, iterations and time.

A back-end runs one or more stages per call (sqp: a cold IPOPT solve, the exact-Hessian qrqp pass,
the PIQP pass, a Gauss-Newton retry, the IPOPT rescue; rti: the step, the safe start). Each stage
ends in one `Outcome`:

  SOLVED    the stage's solver converged (CasADi's stats()["success"], or an accepted RTI step)
  FAILED    it did not: the next stage of the chain may run
  CUT       stopped at the deadline (the tick budget): its iterate is the next call's warm start
  SKIPPED   not started: too little of the deadline was left (its iterate is the last stage's)

The solve's outcome is that of its last stage. Code that decides (the chain, the fallback, the
counters) reads these fields. `SolveResult.status` renders them for logs and bags as one string: the
stages joined by ";", each "name:status" (a chain's first pass is unnamed, so a solve that converged
at once reads "Solve_Succeeded"); `recorded_solved` and `recorded_budget_exceeded` read such a string
back from a bag or a CSV, where only the string was kept: the last part decides.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

# The status a cut or skipped stage renders as (and the last part of a recorded status that says so).
BUDGET_EXCEEDED = "budget_exceeded"
# Return statuses a recorded solve succeeded with: IPOPT's that CasADi reports as success, sqpmethod's,
# and an accepted RTI step.
SUCCESS_STATUSES = frozenset({"Solve_Succeeded", "Solved_To_Acceptable_Level", "Feasible_Point_Found", "rti"})


class Outcome(Enum):
    SOLVED = "solved"
    FAILED = "failed"
    CUT = "cut"
    SKIPPED = "skipped"


@dataclass(frozen=True)
class StageResult:
    """One stage of a solve. `name` says which ("" for a chain's first pass, else e.g. "cold_ipopt",
    "robust_qp", "gn_retry", "ipopt_rescue", "rti_failed", "safe_start"); `solver` the solver that ran
    ("qrqp", "piqp", "gauss_newton", "ipopt", "rti"); `status` the solver's own return status (the
    stage's reason for an RTI step that failed)."""

    name: str
    solver: str
    outcome: Outcome
    status: str
    iterations: int = 0
    time_s: float = 0.0      # wall time
    cpu_s: float = 0.0       # this process's CPU time (the calibration of the emulated budget reads it)

    def label(self) -> str:
        status = BUDGET_EXCEEDED if self.outcome in (Outcome.CUT, Outcome.SKIPPED) else self.status
        return f"{self.name}:{status}" if self.name else status


@dataclass
class SolveResult:
    """The iterate of the last stage that ran and every stage. x, lam_x, lam_g may be views of the
    back-end's buffers, overwritten by its next solve: copy what you keep."""

    x: np.ndarray
    f: float
    lam_x: np.ndarray
    lam_g: np.ndarray
    stages: list[StageResult] = field(default_factory=list)

    @property
    def last(self) -> StageResult:
        return self.stages[-1]

    @property
    def success(self) -> bool:
        return bool(self.stages) and self.last.outcome is Outcome.SOLVED

    @property
    def budget_exceeded(self) -> bool:
        """Stopped (or its next stage not started) at the deadline: not a failure, out of time."""
        return bool(self.stages) and self.last.outcome in (Outcome.CUT, Outcome.SKIPPED)

    @property
    def iterations(self) -> int:
        return sum(s.iterations for s in self.stages)

    @property
    def time_s(self) -> float:
        return float(sum(s.time_s for s in self.stages))

    @property
    def status(self) -> str:
        return ";".join(s.label() for s in self.stages)

    def ran(self, name: str) -> bool:
        """Whether a stage of that name ran (was started)."""
        return any(s.name == name and s.outcome is not Outcome.SKIPPED for s in self.stages)

    def then(self, other: "SolveResult") -> "SolveResult":
        """This solve's stages followed by `other`'s, with `other`'s iterate."""
        return SolveResult(other.x, other.f, other.lam_x, other.lam_g, self.stages + other.stages)

    def skip(self, name: str, solver: str) -> "SolveResult":
        """This result with the stage `name` recorded as not started for want of time."""
        self.stages.append(StageResult(name, solver, Outcome.SKIPPED, BUDGET_EXCEEDED))
        return self


def unsolved(x, lam_x, lam_g, name: str, solver: str) -> SolveResult:
    """The guess, unsolved: a stage that had no time even to start."""
    return SolveResult(x, math.nan, lam_x, lam_g, [StageResult(name, solver, Outcome.SKIPPED, BUDGET_EXCEEDED)])


def _last_part(status: str) -> str:
    return str(status).replace(";", ":").rsplit(":", 1)[-1]


def recorded_solved(status: str) -> bool:
    """Whether a status string read back from a bag or a CSV is that of a successful solve."""
    return _last_part(status) in SUCCESS_STATUSES


def recorded_budget_exceeded(status: str) -> bool:
    """Whether a status string read back from a bag or a CSV is that of a solve cut by its deadline."""
    return _last_part(status) == BUDGET_EXCEEDED
