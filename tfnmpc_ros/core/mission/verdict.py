"""Flyability before flight: can this airframe keep its clearance floor along this path?

The whole-path optimum (core/guidance/optimum.py, on the path plan's grid of guidance.plan_step_s) on
the envelope model (core/guidance/model.py: the
rotor thrusts within Table 1's limits, lift and drag from the aero model, V_min <= V_T <= V_max) is
the best any guidance can do along a path with the terrain known in advance. Its smallest clearance
above the DEM along the path, c_held with the attitude held (pitch band 0) and c_escape with the
pitch free within guidance.escape_pitch_rad (the stall margin on alpha kept), decides:

  flyable     c_held >= h_min + verdict_margin_m + terrain.dem_accuracy_m   (the margin covers what the
                 truth model's lags and the receding horizon lose against the optimum; the DEM's stated
                 accuracy what the ground may stand above the DEM)
  marginal    h_min <= c_held < h_min + verdict_margin_m
  escape      c_held < h_min, c_escape >= h_min + escape_margin_m: flyable only by leaving the held
              attitude (escape_margin_m: what the closed loop with the escape loses, from campaigns)
  unflyable   c_escape < h_min + escape_margin_m: not even with the pitch free

An optimum that does not converge (or does not reach the end of the path) says nothing about the path:
it counts as not keeping its clearance, and the verdict line reports its solver status instead of a
number. Where the pitch-free optimum fails or falls short of its clearance, it is solved again from the
held-attitude optimum's flight as the initial guess (the NLP is non-convex; that flight already climbs
where the terrain does), and the better converged one counts.

`mission` and `survey` refuse an unflyable path before the vehicle starts (a flag flies it anyway, for
a test flight). For a path that is not flyable with the attitude held, `suggest` tries a small grid
of larger clearances h_c (CLEARANCE_GRID_M) and of pitch bands (PITCH_BAND_GRID_RAD) and reports the
smallest of each that makes it flyable.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ..params import Config
from ..terrain.profile import dem_elevation_along

FLYABLE, MARGINAL, ESCAPE, UNFLYABLE = "flyable", "marginal", "escape", "unflyable"
CLEARANCE_GRID_M = (40.0, 50.0, 60.0, 80.0, 100.0)
PITCH_BAND_GRID_RAD = tuple(math.radians(d) for d in (2.0, 5.0, 10.0))


@dataclass(frozen=True)
class Verdict:
    level: str                      # FLYABLE, MARGINAL, ESCAPE or UNFLYABLE
    min_clearance_m: float          # c_held: the held-attitude optimum's smallest clearance above the DEM (nan: failed)
    min_clearance_escape_m: float   # c_escape (nan when not computed, c_held already flyable, or failed)
    min_clearance_floor_m: float    # h_min
    margin_m: float
    speed_max_mps: float            # the held-attitude optimum's largest V_T
    suggestions: tuple = ()         # ("h_c", value) / ("pitch_band_rad", value) that make it flyable
    held_status: str = ""           # the held-attitude optimum's solver status when it failed ("": solved)
    escape_status: str = ""         # the pitch-free optimum's, likewise
    escape_margin_m: float = 0.0    # guidance.escape_margin_m: an escape path's pitch-free optimum keeps h_min + this
    rms_held_m: float = math.nan    # RMS |h - h_r| of the held-attitude optimum (the closed loop's yardstick)
    rms_escape_m: float = math.nan  # RMS |h - h_r| of the pitch-free optimum (nan when not computed)
    dem_accuracy_m: float = 0.0     # the DEM's stated accuracy (terrain.dem_accuracy_m), part of margin_m

    @property
    def refused(self) -> bool:
        """Not flyable even with the pitch free: `mission` and `survey` do not take off."""
        return self.level == UNFLYABLE

    def line(self, name: str = "path") -> str:
        if self.dem_accuracy_m > 0:  # the margin is widened by what the DEM itself may be wrong by
            floor = (f"(h_min {self.min_clearance_floor_m:.0f} m + margin {self.margin_m - self.dem_accuracy_m:.0f} m"
                     f" + DEM accuracy {self.dem_accuracy_m:.1f} m)")
        else:
            floor = f"(h_min {self.min_clearance_floor_m:.0f} m + margin {self.margin_m:.0f} m)"
        held = (f"held-attitude optimum failed ({self.held_status}) {floor}" if self.held_status
                else f"held-attitude optimum keeps {self.min_clearance_m:.1f} m {floor}")
        text = f"{name}: {self.level.upper()}: {held}"
        if self.escape_status:
            text += f"; with the pitch free the optimum failed ({self.escape_status})"
        elif math.isfinite(self.min_clearance_escape_m):
            text += f"; with the pitch free {self.min_clearance_escape_m:.1f} m"
            if self.escape_margin_m > 0:
                text += f" (escape needs h_min + {self.escape_margin_m:g} m)"
        for key, value in self.suggestions:
            text += (f"; flyable with h_c = {value:.0f} m" if key == "h_c"
                     else f"; flyable with a pitch band of {math.degrees(value):.0f} deg")
        return text


def envelope_config(config: Config, pitch_band_rad: float = 0.0, clearance_m: float | None = None) -> Config:
    """`config` with the envelope model (and a pitch band, another h_c) for the verdict's optimum."""
    g = dataclasses.replace(config.guidance, model="envelope", input_constraints="paper", solver="ipopt",
                            pitch_band_rad=float(pitch_band_rad), escape=False,
                            clearance_m=config.guidance.clearance_m if clearance_m is None else clearance_m)
    return config.replace(guidance=g)


@dataclass(frozen=True)
class Optimum:
    """What the verdict reads of one whole-path optimum (nan and its solver status when it failed)."""

    clearance_m: float   # its smallest clearance above the DEM
    speed_max_mps: float
    rms_m: float         # RMS |h - h_r| along it
    status: str = ""     # "" when it converged and reached the end of the path


def optimum_clearance(config: Config, fit, floor) -> Optimum:
    """The whole-path optimum of `config` (module docstring); failed when it did not converge or did not
    reach the end: nothing then says the path can be flown."""
    return _optimum(config, fit, floor)[0]


def _optimum(config: Config, fit, floor, guess=None):
    """(Optimum, its RunLog) of `config`, from the initial guess `guess` (a RunLog) if given."""
    from ..guidance.optimum import whole_path_optimum
    from ..guidance.transcription import reference_altitude

    g = config.guidance
    # on the path plan's grid (plan.py): the same coarse optimum the guidance plans with, seconds to solve
    log, _ = whole_path_optimum(config, fit.model, floor if g.floor_enabled else None, step_s=g.plan_step_s,
                                tol=1e-6, max_iterations=g.plan_max_iterations, guess=guess)
    if not bool(log.success.all()) or not log.reached_end:
        status = log.status[0] if log.status else "no optimum"
        status = status if log.reached_end else f"{status}, end of path not reached"
        return Optimum(math.nan, math.nan, math.nan, status), log
    clearance = log.x[:, 1] - dem_elevation_along(fit, log.x[:, 0])
    h_r = reference_altitude(log.x[:, 0], fit.model.length_m, g.clearance_m, fit.model.coefficients)
    rms = float(np.sqrt(np.mean((log.x[:, 1] - h_r) ** 2)))
    return Optimum(float(clearance.min()), float(log.x[:, 2].max()), rms), log


def _keeps(o: Optimum, need_m: float) -> bool:
    return not o.status and o.clearance_m >= need_m


def _escape_optimum(config: Config, fit, floor, need_m: float, held_log) -> Optimum:
    """The pitch-free optimum; where it fails or falls short of `need_m` from the reference as the
    initial guess, solved again from the held-attitude optimum's flight (module docstring), and the
    better converged one is what the verdict reads."""
    cfg = envelope_config(config, config.guidance.escape_pitch_rad)
    best, _ = _optimum(cfg, fit, floor)
    if _keeps(best, need_m) or held_log is None:
        return best
    again, _ = _optimum(cfg, fit, floor, guess=held_log)
    if not again.status and (best.status or again.clearance_m > best.clearance_m):
        return again
    return best


def verdict(config: Config, fit, floor, suggest: bool = False) -> Verdict:
    """The flyability of the path of `fit` (module docstring)."""
    g = config.guidance
    # the DEM's stated accuracy (terrain.dem_accuracy_m) widens the margins: the ground may be that much higher
    accuracy = config.terrain.dem_accuracy_m
    h_min, margin = g.min_clearance_m, g.verdict_margin_m + accuracy
    held, held_log = _optimum(envelope_config(config), fit, floor)
    escape = Optimum(math.nan, math.nan, math.nan)
    if _keeps(held, h_min + margin):
        level = FLYABLE
    elif _keeps(held, h_min):
        level = MARGINAL
    else:
        need = h_min + g.escape_margin_m + accuracy
        escape = _escape_optimum(config, fit, floor, need, held_log)
        level = ESCAPE if _keeps(escape, need) else UNFLYABLE
    found = _suggestions(config, fit, floor, h_min + margin) if suggest and level != FLYABLE else ()
    return Verdict(level, held.clearance_m, escape.clearance_m, h_min, margin, held.speed_max_mps, found, held.status,
                   escape.status, g.escape_margin_m, held.rms_m, escape.rms_m, accuracy)


def _suggestions(config: Config, fit, floor, need_m: float) -> tuple:
    """The smallest h_c and the smallest pitch band of the grids whose optimum keeps need_m."""
    out = []
    for h_c in (v for v in CLEARANCE_GRID_M if v > config.guidance.clearance_m):
        # the floor belongs to the DEM, not to h_c; the clearance kept above it is what is judged
        if optimum_clearance(envelope_config(config, clearance_m=h_c), fit, floor).clearance_m >= need_m:
            out.append(("h_c", h_c))
            break
    for band in PITCH_BAND_GRID_RAD:
        if optimum_clearance(envelope_config(config, band), fit, floor).clearance_m >= need_m:
            out.append(("pitch_band_rad", band))
            break
    return tuple(out)
