"""The line heading of a survey chosen by the flyability verdict (verdict.py) of its legs.

With its attitude held the airframe keeps only a narrow band of flight-path angles (docs/envelope.md),
so the same area can be flyable along its contours and unflyable across them. For each candidate line
heading psi_i the area is planned again (survey.lawnmower, the area and every other survey setting
unchanged) and each leg judged; the candidate is scored by the share of its surveyed length (lead-ins
excluded, SurveyPlan.surveyed_length_m) on legs of each verdict:

  flyable share        s_F  = L(flyable legs) / L
  flyable-or-marginal  s_FM = L(flyable or marginal legs) / L   (marginal: above h_min but within the
                                                                 verdict's margin)
  unflyable share      s_U  = L(unflyable legs) / L
Escape legs count in neither s_F nor s_FM: they are flyable only by leaving the held attitude.

Candidates (`candidate_headings`): by default the survey's own heading psi_0 and psi_0 + 45, + 90,
+ 135 deg (DEFAULT_OFFSETS_DEG), the line directions in 45 deg steps (psi + 180 gives the same lines,
each flown the other way), or a given list, in its order. A heading whose plan fails (a leg with its
lead-in off the DEM, no leg fits, too many legs) is skipped with the planner's reason.

The choice (`choose`): the highest s_F; on equal s_F the highest s_FM, then the lowest s_U, then the
fewest legs (the fewest turns), then the earliest candidate in the list (the survey's own heading with
the default list). Shares count as equal within SHARE_TOLERANCE.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .survey import Survey, SurveyError, SurveyPlan, lawnmower
from .verdict import ESCAPE, FLYABLE, MARGINAL, UNFLYABLE

DEFAULT_OFFSETS_DEG = (0.0, 45.0, 90.0, 135.0)
SHARE_TOLERANCE = 1e-9
MAX_CANDIDATES = 36  # every verdict costs seconds of CPU: a longer list is a mistake


@dataclass(frozen=True)
class HeadingCandidate:
    heading_deg: float
    plan: SurveyPlan | None = None  # None: skipped
    skipped: str = ""               # why there is no plan
    verdicts: tuple = ()            # a Verdict per leg of the plan, once judged
    fits: tuple = ()                # the TerrainFit per leg the verdicts were computed on

    @property
    def judged(self) -> bool:
        return self.plan is not None and len(self.verdicts) == len(self.plan.legs)

    def share(self, levels) -> float:
        """Share of the surveyed length on legs whose verdict is one of `levels` (nan when not judged)."""
        if not self.judged:
            return math.nan
        total = self.plan.surveyed_length_m
        length = sum(leg.surveyed_m for leg, v in zip(self.plan.legs, self.verdicts) if v.level in levels)
        return float(length / total) if total > 0 else 0.0

    @property
    def flyable_share(self) -> float:
        return self.share((FLYABLE,))

    @property
    def flyable_or_marginal_share(self) -> float:
        return self.share((FLYABLE, MARGINAL))

    @property
    def unflyable_share(self) -> float:
        return self.share((UNFLYABLE,))

    def counts(self) -> dict:
        """Legs of each verdict level."""
        return {level: sum(v.level == level for v in self.verdicts) for level in (FLYABLE, MARGINAL, ESCAPE, UNFLYABLE)}

    def as_dict(self) -> dict:
        out = {"heading_deg": self.heading_deg, "skipped": self.skipped}
        if self.plan is not None:
            out.update(legs=len(self.plan.legs), surveyed_length_m=self.plan.surveyed_length_m)
        if self.judged:
            out.update(flyable_share=self.flyable_share, flyable_or_marginal_share=self.flyable_or_marginal_share,
                       unflyable_share=self.unflyable_share, legs_by_verdict=self.counts(),
                       verdicts=[v.level for v in self.verdicts])
        return out


@dataclass(frozen=True)
class HeadingChoice:
    candidates: tuple   # HeadingCandidate, in the order given
    chosen: int         # index of the chosen one

    @property
    def best(self) -> HeadingCandidate:
        return self.candidates[self.chosen]

    def as_dict(self) -> dict:
        return {"chosen_heading_deg": self.best.heading_deg,
                "rule": "highest flyable share, then flyable-or-marginal share, then lowest unflyable share, "
                        "then fewest legs, then the earliest candidate",
                "candidates": [dict(c.as_dict(), chosen=i == self.chosen) for i, c in enumerate(self.candidates)]}


def candidate_headings(survey: Survey, headings=None) -> tuple:
    """The candidate headings (module docstring) in [0, 360), duplicates dropped, order kept."""
    given = [survey.line_heading_deg + d for d in DEFAULT_OFFSETS_DEG] if headings is None else list(headings)
    out = []
    for h in given:
        if not (isinstance(h, (int, float)) and math.isfinite(h)):
            raise SurveyError(f"{survey.source}: a candidate line heading must be a finite number of degrees, "
                              f"got {h!r}")
        h = float(h) % 360.0
        if not any(abs((h - o + 180.0) % 360.0 - 180.0) < 1e-9 for o in out):
            out.append(h)
    if not out:
        raise SurveyError(f"{survey.source}: no candidate line heading given")
    if len(out) > MAX_CANDIDATES:
        raise SurveyError(f"{survey.source}: {len(out)} candidate line headings (more than {MAX_CANDIDATES}); "
                          "every leg of each costs a verdict of seconds")
    return tuple(out)


def plan_candidates(survey: Survey, dem, headings) -> list:
    """A HeadingCandidate per heading: the lawnmower plan with it, or the reason it has none."""
    out = []
    for h in headings:
        try:
            out.append(HeadingCandidate(h, plan=lawnmower(dataclasses.replace(survey, line_heading_deg=h), dem)))
        except SurveyError as exc:
            reason = str(exc)
            prefix = f"{survey.source}: "
            out.append(HeadingCandidate(h, skipped=reason[len(prefix):] if reason.startswith(prefix) else reason))
    return out


def leg_judge(config, dem):
    """judge(leg) -> (TerrainFit, Verdict) of a survey leg, fitted and floored as the flight will be
    (`config` already carries the survey's h_c and h_min)."""
    from ..terrain.floor import floor_for_fit
    from ..terrain.profile import fit_terrain
    from .verdict import verdict

    tp = config.terrain

    def judge(leg):
        fit = fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
        return fit, verdict(config, fit, floor_for_fit(fit, tp))

    return judge


def judge_candidates(candidates, judge, on_leg=None) -> list:
    """The candidates with each leg of each plan judged; on_leg(done, total, candidate, leg_index, verdict)
    after every leg (for a progress display), the candidate with the verdicts so far (`judged` after its
    last leg)."""
    total = sum(len(c.plan.legs) for c in candidates if c.plan is not None)
    done, out = 0, []
    for c in candidates:
        if c.plan is None:
            out.append(c)
            continue
        fits, verdicts = [], []
        for k, leg in enumerate(c.plan.legs):
            fit, v = judge(leg)
            fits.append(fit)
            verdicts.append(v)
            done += 1
            if on_leg is not None:
                on_leg(done, total, dataclasses.replace(c, verdicts=tuple(verdicts)), k, v)
        out.append(dataclasses.replace(c, fits=tuple(fits), verdicts=tuple(verdicts)))
    return out


def choose(candidates, source: str = "survey") -> HeadingChoice:
    """The best judged candidate by the module docstring's rule; SurveyError when none has a plan."""
    candidates = tuple(candidates)
    judged = [i for i, c in enumerate(candidates) if c.judged]
    if not judged:
        reasons = "; ".join(f"{c.heading_deg:g} deg: {c.skipped}" for c in candidates)
        raise SurveyError(f"{source}: no candidate line heading gives a plan ({reasons})")

    def rank(share: float) -> float:  # equal within the tolerance, so float noise does not decide
        return round(share / SHARE_TOLERANCE) * SHARE_TOLERANCE

    def key(i):
        c = candidates[i]
        return (-rank(c.flyable_share), -rank(c.flyable_or_marginal_share), rank(c.unflyable_share),
                len(c.plan.legs), i)

    return HeadingChoice(candidates, min(judged, key=key))


def choose_heading(survey: Survey, dem, config, headings=None, on_leg=None) -> HeadingChoice:
    """Plan, judge and choose (module docstring); `config` with the survey's h_c and h_min."""
    candidates = plan_candidates(survey, dem, candidate_headings(survey, headings))
    return choose(judge_candidates(candidates, leg_judge(config, dem), on_leg), survey.source)
