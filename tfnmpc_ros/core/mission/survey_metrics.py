"""Metrics of a flown survey: per leg, over the surveyed stretches, and of the turns.

Inputs are plain arrays at the guidance ticks (as core/mission/metrics.py), one `LegTrack` per leg, so a
survey flown through the ROS nodes and one flown in process are measured alike.

Names (per leg, m): p_x along the leg, h the altitude, h_dem the true DEM elevation under the vehicle
(bilinear), h_c the commanded clearance, h_r = h_t + h_c the reference of the fitted series, s_0 the
first surveyed metre (the lead-in ends there), s_1 the last (the lead-out starts there; L without one)
and L the leg's length.
  e = h - h_dem - h_c   clearance error above the true DEM: what the mine-detection sensor sees
  e_r = h - h_r         tracking error against the guidance's own reference
Shares are of the surveyed distance [s_0, s_1]: each tick interval counts with the length of its overlap
with [s_0, s_1], as within a band when |e| is within it at both ends (as core/metrics.within_2m_share).
The safety metrics (minimum clearance, ticks below h_min) are over the whole leg, lead-in included.

Turn (the `climb_and_hold` transition of nodes/sim.py): a half circle whose diameter joins the end of a
leg to the start of the next, bulging along the direction of travel; it is flown level at the altitude
the next leg starts at. Its clearance is that altitude minus the highest DEM within +- corridor of the
half circle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..guidance.transcription import reference_altitude
from ..terrain.profile import dem_elevation_along
from .metrics import compute_metrics, constrained_inputs, soft_speed_max

BANDS_M = (1.0, 2.0)


@dataclass(frozen=True)
class LegTrack:
    t_s: np.ndarray           # (K+1,) tick times
    x: np.ndarray             # (K+1, 4) [p_x, h, V_T, gamma] at the ticks
    u: np.ndarray             # (K, 2) commands
    solve_time_s: np.ndarray  # (K,) NaN where unknown
    fallback: np.ndarray | None = None  # (K,) the command came from a fallback (a failed solve), if known
    pitch_rad: np.ndarray | None = None  # (K+1,) the vehicle's pitch theta at the ticks, if recorded (truth model)
    thrust: np.ndarray | None = None    # (K, 2) [T_R, T_F] the guidance published with each command, if known


def _surveyed_lengths(p_x: np.ndarray, s_0: float, L: float) -> np.ndarray:
    a, b = np.clip(p_x[:-1], s_0, L), np.clip(p_x[1:], s_0, L)
    return np.maximum(b - a, 0.0)


def leg_metrics(track: LegTrack, fit, surveyed_from_m: float, clearance_m: float, config,
                surveyed_to_m: float | None = None, *, h_ground=None) -> dict:
    """Metrics of one leg flown over TerrainFit `fit` (module docstring); core metrics plus the
    surveyed-stretch ones (`surveyed_*`, `within_1m_dem_share`, ...) over [surveyed_from_m, surveyed_to_m]
    (default: to the leg's end L). `h_ground` (K+1,): the true ground under the ticks (truth.ground_*,
    core/terrain/ground.py), what clearance and sensor height are then measured against in place of the DEM."""
    x = np.asarray(track.x, dtype=float)
    p_x, h = x[:, 0], x[:, 1]
    L = fit.model.length_m
    end = L if surveyed_to_m is None else float(surveyed_to_m)
    h_r = reference_altitude(p_x, L, clearance_m, fit.model.coefficients)
    h_dem = dem_elevation_along(fit, p_x) if h_ground is None else np.asarray(h_ground, dtype=float)
    # the bounds of what the guidance commanded: u against eq (26)-(27), or the thrusts it published
    b = constrained_inputs(config, x, track.u, thrust=track.thrust)
    m = compute_metrics(p_x, h, x[:, 2], b.values, h_r, h_dem, track.solve_time_s, b.lo, b.hi,
                        config.vehicle.min_speed_mps, clearance_m=clearance_m,
                        min_clearance_m=config.guidance.min_clearance_m, input_names=b.names,
                        V_max=soft_speed_max(config))
    m["reached_end"] = bool(p_x[-1] >= L)
    m["flight_time_s"] = float(track.t_s[-1] - track.t_s[0])
    m["length_m"] = float(L)
    if track.fallback is not None:
        m["solver_failures"] = int(np.sum(track.fallback))
    e, e_r = np.abs(h - h_dem - clearance_m), np.abs(h - h_r)
    w = _surveyed_lengths(p_x, surveyed_from_m, end)
    total = float(np.sum(w))
    m["surveyed_length_m"] = total
    for band in BANDS_M:
        for key, err in (("dem", e), ("h_r", e_r)):
            inside = (err[:-1] <= band) & (err[1:] <= band)
            m[f"within_{band:g}m_{key}_share"] = float(np.sum(w * inside) / total) if total > 0 else math.nan
    on = (p_x >= surveyed_from_m) & (p_x <= end)
    m["surveyed_clearance_error_rms_m"] = float(np.sqrt(np.mean(e[on] ** 2))) if on.any() else math.nan
    m["surveyed_clearance_error_max_m"] = float(np.max(e[on])) if on.any() else math.nan
    m["surveyed_altitude_error_rms_m"] = float(np.sqrt(np.mean(e_r[on] ** 2))) if on.any() else math.nan
    return m


def turn_arc(frame, end_dem, start_dem, heading_en, offsets_m=(0.0,), spacing_m: float = 2.0):
    """The turn's half circle (module docstring) in DEM coordinates: (x, y) arrays of shape
    (points along it, len(offsets_m)) at radius r + offset, r half the gap; and the gap (m)."""
    E = np.array([float(v) for v in frame.forward(*end_dem)])
    S = np.array([float(v) for v in frame.forward(*start_dem)])
    gap = float(np.linalg.norm(S - E))
    C, r = 0.5 * (E + S), 0.5 * gap
    a = (E - C) / r if r > 0 else np.array([1.0, 0.0])
    t = np.asarray(heading_en, dtype=float)
    b = t - np.dot(t, a) * a  # the part of the travel direction across the diameter: where it bulges
    b = b / np.linalg.norm(b) if np.linalg.norm(b) > 1e-9 else np.array([-a[1], a[0]])
    radii = np.maximum(r + np.asarray(offsets_m, dtype=float), 0.0)
    phi = np.linspace(0.0, math.pi, max(3, int(math.ceil(math.pi * radii.max() / spacing_m)) + 1))
    R, PHI = np.meshgrid(radii, phi)
    pts = C + R[..., None] * (np.cos(PHI)[..., None] * a + np.sin(PHI)[..., None] * b)
    x, y = frame.inverse(pts[..., 0], pts[..., 1])
    return np.asarray(x), np.asarray(y), gap


def turn_clearance(dem, frame, end_dem, start_dem, heading_en, altitude_m: float, corridor_m: float,
                   spacing_m: float = 2.0) -> dict:
    """Clearance of the turn from `end_dem` to `start_dem` (DEM coordinates) flown at `altitude_m`
    (module docstring); `heading_en` the unit direction of travel (E, N) at the end of the leg, `frame`
    a dem.LocalFrame. {gap_m, radius_m, max_dem_m, clearance_m}; clearance NaN if it leaves the DEM."""
    from ..terrain.dem import DemError

    offsets = np.linspace(-corridor_m, corridor_m, max(2, int(math.ceil(2 * corridor_m / spacing_m)) + 1))
    gx, gy, gap = turn_arc(frame, end_dem, start_dem, heading_en, offsets, spacing_m)
    try:
        top = float(np.nanmax(dem.elevation_at(gx, gy)))
    except DemError:
        top = math.nan
    return {"gap_m": gap, "radius_m": 0.5 * gap, "max_dem_m": top, "clearance_m": altitude_m - top}


def survey_totals(legs: list[dict], turns: list[dict]) -> dict:
    """Distance-weighted totals over the legs' surveyed stretches, worst cases over legs and turns."""
    w = np.array([m["surveyed_length_m"] for m in legs])
    total = float(np.sum(w))
    out = {"legs": len(legs), "legs_completed": int(sum(m["reached_end"] for m in legs)),
           "surveyed_length_m": total,
           "flight_time_s": float(sum(m["flight_time_s"] for m in legs)),
           "min_clearance_m": float(min(m["min_clearance_m"] for m in legs)),
           "steps_below_h_min": int(sum(m.get("steps_below_h_min", 0) for m in legs)),
           "below_terrain": bool(any(m["below_terrain"] for m in legs)),
           "bound_violated": bool(any(m["bound_violated"] for m in legs)),
           "surveyed_clearance_error_max_m": float(max(m["surveyed_clearance_error_max_m"] for m in legs))}
    for key in [k for k in legs[0] if k.startswith("within_") and ("_dem_" in k or "_h_r_" in k)]:
        vals = np.array([m[key] for m in legs])
        out[key] = float(np.nansum(vals * w) / total) if total > 0 else math.nan
    rms = np.array([m["surveyed_clearance_error_rms_m"] for m in legs])
    out["surveyed_clearance_error_rms_m"] = float(np.sqrt(np.nansum(rms ** 2 * w) / total)) if total > 0 else math.nan
    out["turns"] = len(turns)
    out["turn_min_clearance_m"] = float(min((t["clearance_m"] for t in turns), default=math.nan))
    return out


def survey_failure(totals: dict, legs: list[dict], turns: list[dict], config) -> str:
    """Why the survey failed ('' if it did not): the first leg's failure (outcome.failures: not flown to its
    end, below the terrain or h_min, a commanded input beyond its bound, V_T beyond the speed tolerance),
    a turn below h_min above the DEM or off the DEM, legs not completed."""
    from .outcome import failures

    h_min = config.guidance.min_clearance_m
    for i, m in enumerate(legs, 1):  # legs and turns are numbered from 1 in messages, as in the reports
        why = failures(m, config, on=f" on leg {i}")
        if why:
            return "; ".join(why)
    for t in turns:
        if not t["clearance_m"] >= h_min:  # NaN (off the DEM) fails too
            return (f"the turn after leg {t['after_leg'] + 1} has {t['clearance_m']:.1f} m of clearance above the "
                    f"DEM (h_min = {h_min} m)")
    if totals["legs_completed"] < totals["legs"]:
        return f"{totals['legs_completed']} of {totals['legs']} legs completed"
    return ""


def survey_notes(legs: list[dict], config) -> list[str]:
    """The legs' soft-limit excursions within the tolerance (outcome.excursions): reported, not failed."""
    from .outcome import excursions

    return [note for i, m in enumerate(legs, 1) for note in excursions(m, config, on=f" on leg {i}")]
