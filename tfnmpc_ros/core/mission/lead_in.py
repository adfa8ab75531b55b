"""Lead-ins sized from the whole-path optimum on the model flown, and what each leg is expected to see.

With its attitude held the airframe climbs and descends only a little per metre (docs/envelope.md): a
leg started where the terrain leaves it too high or too low takes hundreds of metres to come within the
sensor's tolerance, and a fixed 100 m lead-in puts that stretch inside the area. The whole-path optimum
(core/guidance/optimum.py) on the guidance's own model, from the state the leg starts in, is the best
any guidance can do there, so it sizes the lead-in:

  x_0 of leg 0     the sim's start, core/guidance/trajectory.initial_guidance_state: [0, h_t(0) + h_c, V, gamma_0]
  x_0 of leg k     the `climb_and_hold` turn (core/mission/survey.py) from the optimum's last state on leg
                   k - 1: level at the higher of that altitude and h_t(0) + h_c of leg k (the turn's
                   altitude profile follows from where the lead-in starts)
  start run        the length of the surveyed stretch, counted from the area's edge, that the optimum
                   flies in tick intervals not valid under the survey's rule tightened by SIZING_MARGIN_M
                   (what the truth model's lags lose against the optimum). After a turn it is the worst
                   of the starts at the forecast speed, at V_min and at the fastest the guidance plans
                   (vehicle.max_speed_mps - guidance.max_speed_margin_mps): the speed a leg ends at
                   depends on the terrain and the wind at its end (a descent ends it fast), the turn
                   keeps it, and a fast start cannot lose height as a slow one can

Sizing (`size_lead_ins`, survey.size_lead_in): for each leg in order, the candidate lead-ins are the
survey's lead_in_m and the LEAD_IN_STEPS_M above it up to survey.max_lead_in_m; the first whose start run
is 0 is taken, else the one with the shortest start run (the shortest lead-in among equals); a lead-in
that leaves the DEM ends the search. Each candidate costs one optimum on the path plan's grid
(guidance.plan_step_s), a fraction of a second to seconds.

The forecast of each leg (`LegForecast`), from the optimum with the chosen lead-in: its out-of-tolerance
length and in-tolerance share over the surveyed stretch under the survey's own rule (no margin), its
flight time, the turn before it, and its track for the expected coverage. The optimum keeps the
guidance's pitch band; its pitch offset counts as 0 (the held attitude of the verdict).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .coverage import SensorRule
from .survey import SurveyError, SurveyPlan, climb_and_hold, surveyed_stretch_en, with_lead_in

SIZING_MARGIN_M = 1.0
LEAD_IN_STEPS_M = (50.0, 100.0, 150.0, 200.0, 300.0, 400.0, 600.0, 800.0, 1000.0, 1500.0, 2000.0)


@dataclass(frozen=True)
class LegForecast:
    leg: int                          # index in the plan
    lead_in_m: float
    x0: np.ndarray                    # the state the leg starts in (after the turn before it)
    start_run_m: float                # module docstring; inf when the optimum fails
    out_of_tolerance_m: float         # over the surveyed stretch, the survey's rule
    in_tolerance_share: float
    flight_time_s: float              # the leg, lead-in included
    turn_gap_m: float = 0.0           # the turn before it (0 for the first leg)
    turn_time_s: float = 0.0
    reached_end: bool = True
    p_x: np.ndarray = field(default=None, repr=False)   # the optimum's samples
    h: np.ndarray = field(default=None, repr=False)
    h_dem: np.ndarray = field(default=None, repr=False)
    x_end: np.ndarray = field(default=None, repr=False)
    fit: object = field(default=None, repr=False)
    tried_m: tuple = ()               # (lead-in, start run) of every candidate

    def as_dict(self) -> dict:
        return {"leg": self.leg + 1, "lead_in_m": self.lead_in_m, "entry_altitude_m": float(self.x0[1]),
                "start_run_m": self.start_run_m, "expected_out_of_tolerance_m": self.out_of_tolerance_m,
                "expected_in_tolerance_share": self.in_tolerance_share, "flight_time_s": self.flight_time_s,
                "turn_gap_m": self.turn_gap_m, "turn_time_s": self.turn_time_s, "reached_end": self.reached_end,
                "lead_ins_tried": [[a, b] for a, b in self.tried_m]}


def optimum_log(config, fit, x0):
    """The whole-path optimum on `fit` from x0 on the path plan's grid (as the verdict solves it), or None."""
    from ..guidance.optimum import whole_path_optimum
    from ..terrain.floor import floor_for_fit

    g = config.guidance
    floor = floor_for_fit(fit, config.terrain) if g.floor_enabled else None
    log, _ = whole_path_optimum(config, fit.model, floor, x0=x0, step_s=g.plan_step_s, tol=1e-6,
                                max_iterations=g.plan_max_iterations)
    return log if bool(np.all(log.success)) else None


def forecast_leg(config, rule: SensorRule, fit, index: int, lead_in_m: float, x0,
                 lead_out_m: float = 0.0) -> LegForecast:
    """The optimum on one leg (module docstring) and what it gives the sensor over its surveyed stretch
    [lead_in_m, L - lead_out_m]."""
    from ..terrain.profile import dem_elevation_along

    log = optimum_log(config, fit, x0)
    if log is None:
        return LegForecast(index, lead_in_m, np.asarray(x0, float), math.inf, math.nan, math.nan, math.nan,
                           reached_end=False, fit=fit)
    p_x, h = log.x[:, 0], log.x[:, 1]
    L = fit.model.length_m - lead_out_m  # the surveyed stretch's end
    h_dem = dem_elevation_along(fit, p_x)
    z = h - h_dem
    zero = np.zeros_like(z)
    tight = SensorRule(rule.clearance_m, max(rule.tolerance_m - SIZING_MARGIN_M, 0.0), rule.pitch_band_rad,
                       rule.swath_m)
    bad = ~tight.interval_valid(z, zero)
    w = np.maximum(np.clip(p_x[1:], lead_in_m, L) - np.clip(p_x[:-1], lead_in_m, L), 0.0)
    start_run = 0.0
    for i in np.flatnonzero(w > 0):  # the intervals over the surveyed stretch, from the area's edge on
        if not bad[i]:
            break
        start_run += float(w[i])
    surveyed = max(L - lead_in_m, 0.0)
    oot = rule.out_of_tolerance_m(p_x, z, zero, lead_in_m, L)
    return LegForecast(index, lead_in_m, np.asarray(x0, float), start_run, oot,
                       1.0 - oot / surveyed if surveyed > 0 else math.nan, float(log.t[-1] - log.t[0]),
                       reached_end=bool(log.reached_end), p_x=p_x, h=h, h_dem=h_dem, x_end=log.x[-1].copy(),
                       fit=fit)


def start_speeds(config, x0) -> tuple:
    """The start speeds a leg after a turn is sized for (module docstring), the forecast one first."""
    v = config.vehicle
    top = v.max_speed_mps - config.guidance.max_speed_margin_mps
    return tuple(dict.fromkeys([float(x0[2]), float(v.min_speed_mps), float(top)]))


def _sized_forecast(config, rule, fit, k: int, lead_in: float, x0, lead_out: float) -> LegForecast:
    """The forecast from x0, its start run the worst over start_speeds (the first leg: x0 only)."""
    import dataclasses

    f = forecast_leg(config, rule, fit, k, lead_in, x0, lead_out)
    if k == 0 or not math.isfinite(f.start_run_m):
        return f
    worst = f.start_run_m
    for V in start_speeds(config, x0)[1:]:
        other = forecast_leg(config, rule, fit, k, lead_in, np.array([x0[0], x0[1], V, x0[3]]), lead_out)
        worst = max(worst, other.start_run_m)
    return dataclasses.replace(f, start_run_m=worst)


def _candidates(survey) -> list:
    first = float(survey.lead_in_m)
    return [first] + [m for m in LEAD_IN_STEPS_M if first < m <= survey.max_lead_in_m]


def _start_state(config, plan, fit, k: int, previous: LegForecast | None, leg):
    """(x0 of leg k, turn gap, turn time) as the sim flies it (module docstring)."""
    from ..guidance.trajectory import initial_guidance_state

    if k == 0 or previous is None or previous.x_end is None:
        return initial_guidance_state(config, fit.model), 0.0, 0.0
    end = plan.legs[k - 1].vertices_m[-1]  # the previous leg's end (sizing moves only starts)
    gap, duration, x0 = climb_and_hold(end, leg.vertices_m[0], previous.x_end,
                                       float(fit.model.h_t(0.0)) + config.guidance.clearance_m)
    return x0, gap, duration


def size_lead_ins(plan: SurveyPlan, dem, config, on_leg=None) -> tuple[SurveyPlan, list]:
    """(the plan with each leg's lead-in sized, a LegForecast per leg) (module docstring). `config` flies
    the survey (its h_c and h_min); on_leg(k, forecast) after each leg."""
    import dataclasses

    from ..terrain.profile import fit_terrain

    survey, tp = plan.survey, config.terrain
    rule = SensorRule.of(survey)
    legs, forecasts, previous = [], [], None
    work = plan
    for k, original in enumerate(plan.legs):
        best, tried = None, []
        for lead_in in (_candidates(survey) if survey.size_lead_in else [original.surveyed_from_m]):
            try:
                leg = with_lead_in(work, k, lead_in, dem)
            except SurveyError:
                break  # longer ones leave the DEM too
            fit = fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
            x0, gap, turn_s = _start_state(config, work, fit, k, previous, leg)
            f = dataclasses.replace(_sized_forecast(config, rule, fit, k, lead_in, x0, leg.lead_out_m),
                                    turn_gap_m=gap, turn_time_s=turn_s)
            tried.append((lead_in, f.start_run_m))
            if best is None or f.start_run_m < best[1].start_run_m - 1e-6:
                best = (leg, f)
            if f.start_run_m <= 0.0:
                break
        if best is None:
            raise SurveyError(f"{survey.source}: leg {k} (with lead_in_m = {original.surveyed_from_m:g}) leaves "
                              "the DEM")
        leg, f = best
        f = dataclasses.replace(f, tried_m=tuple(tried))
        legs.append(leg)
        work = dataclasses.replace(work, legs=legs + list(plan.legs[k + 1:]))
        forecasts.append(f)
        previous = f
        if on_leg is not None:
            on_leg(k, f)
    return dataclasses.replace(plan, legs=legs), forecasts


def stretches_en(plan: SurveyPlan) -> list:
    """The surveyed stretch of every leg (local frame)."""
    return [surveyed_stretch_en(leg) for leg in plan.legs]
