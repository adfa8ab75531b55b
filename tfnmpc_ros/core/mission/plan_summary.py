"""A survey plan before flight: does its swath cover the area, and what does the optimum expect of it.

* `plan_coverage`: the area against the swath rectangles of the legs' surveyed stretches
  (core/mission/swath.py), with the lead-ins and the planned turns that cross the area.
* `summary`: per leg its length, lead-in, verdict (core/mission/verdict.py) and the forecast of the
  whole-path optimum (core/mission/lead_in.py): its share of the surveyed stretch within the sensor's
  tolerance and its out-of-tolerance length; in total the distance (legs and turns), the flight time
  (the optimum's on the legs, the turns at the speed they start with) and the expected coverage: the
  coverage raster (core/mission/coverage.py) of the optimum's tracks.
"""

from __future__ import annotations

import math

import numpy as np

from .coverage import SensorRule, SensorTrack, area_grid, coverage_raster
from .survey import SurveyPlan, surveyed_stretch_en
from .swath import PlanCoverage
from .swath import plan_coverage as swath_coverage


def rings_en(plan: SurveyPlan) -> list:
    """The area's polygons in the plan's local frame."""
    return [np.column_stack(plan.frame.forward(r[:, 0], r[:, 1])) for r in plan.survey.rings]


def planned_turns(plan: SurveyPlan, spacing_m: float = 10.0) -> list:
    """The turn arcs between consecutive legs (DEM coordinates), as the sim flies them."""
    from .survey_metrics import turn_arc

    out = []
    for leg, nxt in zip(plan.legs, plan.legs[1:]):
        d = np.diff(np.asarray(leg.vertices_m, dtype=float), axis=0)[-1]
        gx, gy, _gap = turn_arc(plan.frame, leg.waypoints[-1], nxt.waypoints[0], d / np.linalg.norm(d),
                                spacing_m=spacing_m)
        out.append(np.column_stack([gx[:, 0], gy[:, 0]]))
    return out


def plan_coverage(plan: SurveyPlan) -> PlanCoverage:
    """The swath coverage of the plan (module docstring)."""
    stretches = [surveyed_stretch_en(leg) for leg in plan.legs]
    lead_ins = [np.array([leg.vertices_m[0], s[0]]) for leg, s in zip(plan.legs, stretches)]
    turns = [np.column_stack(plan.frame.forward(t[:, 0], t[:, 1])) for t in planned_turns(plan)]
    return swath_coverage(rings_en(plan), stretches, plan.survey.swath_m, lead_ins, turns)


def coverage_grid(plan: SurveyPlan, dem):
    """The coverage raster's grid over the plan's area: cells of swath / CELLS_PER_SWATH, a swath of margin."""
    from .coverage import CELLS_PER_SWATH

    s = plan.survey.swath_m
    return area_grid(dem, plan.frame, plan.survey.rings, s / CELLS_PER_SWATH, s)


def forecast_tracks(plan: SurveyPlan, forecasts) -> list:
    """A SensorTrack per leg from the optimum's samples (module docstring)."""
    out = []
    for leg, f in zip(plan.legs, forecasts):
        if f.p_x is None:
            continue
        xy = f.fit.path.point_at(np.clip(f.p_x, 0.0, f.fit.model.length_m))
        en = np.column_stack(plan.frame.forward(xy[:, 0], xy[:, 1]))
        out.append(SensorTrack(leg.index + 1, en, f.h - f.h_dem, np.zeros(len(f.p_x))))
    return out


def summary(plan: SurveyPlan, forecasts, verdicts, coverage: PlanCoverage, dem) -> tuple[dict, object]:
    """(the plan summary (module docstring) as a JSON-ready dict, the expected coverage raster's
    CoverageMaps); `verdicts` a Verdict per leg (or ())."""
    rule = SensorRule.of(plan.survey)
    turns = planned_turns(plan)
    legs = []
    for k, (leg, f) in enumerate(zip(plan.legs, forecasts)):
        row = {"leg": k + 1, "length_m": leg.length_m, "surveyed_m": leg.surveyed_m,
               "lead_in_m": leg.surveyed_from_m, "lead_out_m": leg.lead_out_m,
               "verdict": verdicts[k].level if k < len(verdicts) else "",
               **{key: v for key, v in f.as_dict().items() if key not in ("leg", "lead_in_m")}}
        legs.append(row)
    turn_m = [float(np.sum(np.hypot(*np.diff(plan.frame.forward(t[:, 0], t[:, 1]), axis=1)))) for t in turns]
    grid = coverage_grid(plan, dem)
    expected = coverage_raster(grid, forecast_tracks(plan, forecasts), rule, rings_en(plan))
    totals = {"legs": len(plan.legs), "surveyed_m": plan.surveyed_length_m,
              "distance_m": float(sum(leg.length_m for leg in plan.legs) + sum(turn_m)),
              "turns_m": float(sum(turn_m)),
              "flight_time_s": float(sum(f.flight_time_s + f.turn_time_s for f in forecasts)),
              "expected_coverage": expected.covered_share,
              "expected_in_tolerance_share": _weighted(legs, "expected_in_tolerance_share", "surveyed_m"),
              "plan_coverage": coverage.covered_share, "uncovered_m2": coverage.uncovered_m2,
              "verdicts": {lvl: sum(r["verdict"] == lvl for r in legs) for lvl in sorted({r["verdict"] for r in legs})}}
    return {"survey": plan.survey.source, "line_heading_deg": plan.survey.line_heading_deg,
            "line_spacing_m": plan.survey.line_spacing_m, "swath_m": plan.survey.swath_m,
            "rule": {"clearance_m": rule.clearance_m, "height_tolerance_m": rule.tolerance_m,
                     "pitch_band_deg": math.degrees(rule.pitch_band_rad), "min_coverage": plan.survey.min_coverage},
            "legs": legs, "totals": totals, "coverage": coverage.as_dict(),
            "cell_m": grid.dx * plan.frame.scales[0]}, expected


def _weighted(rows, key: str, weight: str) -> float:
    w = np.array([r[weight] for r in rows], dtype=float)
    v = np.array([r[key] for r in rows], dtype=float)
    ok = np.isfinite(v)
    return float(np.sum(v[ok] * w[ok]) / np.sum(w[ok])) if ok.any() and np.sum(w[ok]) > 0 else math.nan
