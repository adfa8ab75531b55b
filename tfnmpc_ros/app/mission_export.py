"""`tfnmpc survey --export-mission`: the planned legs with the whole-path optimum's altitude profile as an
autopilot mission: `survey_mission.plan` (QGroundControl), `survey_mission.waypoints` (QGC WPL 110, which
Mission Planner, QGroundControl and MAVProxy load) and `survey_mission.json` (what was written: the frame,
the datum, the tolerance, the deviation of every leg's segments from its profile, the transits' clearance).

The profile of each leg is the whole-path optimum (core/guidance/optimum.py) on the guidance's grid, from the
leg's nominal entry (h_t(0) + h_c at the survey speed), with the survey's h_c, h_min and speed: the best
altitude profile the guidance's model, cost and limits allow on that leg. The waypoints are its points kept by
core/mission/mission_export.keep_within at --mission-tolerance-m, in --mission-frame: amsl (MAVLink's AMSL,
EGM96 geoid heights, converted from the terrain model's datum; an undeclared DEM datum is taken as AMSL and
said so) or terrain (the height above the DEM, for an autopilot whose terrain database is this DEM).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ..core.mission import autopilot as ap
from ..core.mission import mission_export as mx

STEM = "survey_mission"


def add_arguments(p) -> None:
    p.add_argument("--export-mission", action="store_true",
                   help=f"write the legs with the whole-path optimum's altitude profile as {STEM}.plan "
                        f"(QGroundControl) and {STEM}.waypoints (QGC WPL 110) into --out")
    p.add_argument("--mission-frame", choices=tuple(mx.FRAMES), default="amsl",
                   help="altitudes of the exported mission: amsl (EGM96) or terrain (above the DEM)")
    p.add_argument("--mission-tolerance-m", type=float, default=1.0,
                   help="largest altitude difference between the autopilot's straight segments and the profile (m)")


def leg_profile(config, fit, floor, speed_mps: float):
    """(p_x, h) of the whole-path optimum over the leg, ending at its end L."""
    from ..core.guidance.optimum import whole_path_optimum

    log, _time_s = whole_path_optimum(config, fit.model, floor if config.guidance.floor_enabled else None)
    p_x, h = log.x[:, 0], log.x[:, 1]
    inside = p_x < fit.model.length_m
    L = fit.model.length_m
    h_end = float(np.interp(L, p_x, h))
    return np.append(p_x[inside], L), np.append(h[inside], h_end)


def export(out_dir: Path, plan, dem, config, frame: str = "amsl", tolerance_m: float = 1.0, fits=None) -> dict:
    """Write the three files of module docstring; returns the summary (the JSON's content)."""
    from ..core.mission.area_file import to_lonlat
    from ..core.terrain.floor import floor_for_fit
    from ..core.terrain.profile import fit_terrain

    if not tolerance_m > 0:
        raise ValueError(f"--mission-tolerance-m must be > 0, got {tolerance_m}")
    s = plan.survey
    config = config.replace(vehicle=dataclasses.replace(config.vehicle, nominal_speed_mps=float(s.speed_mps)),
                            sim=dataclasses.replace(config.sim, initial_speed_mps=float(s.speed_mps)))
    tp, datum = config.terrain, dem.vertical_datum
    lonlat = to_lonlat(dem)
    legs, summary_legs, ends = [], [], []
    for k, leg in enumerate(plan.legs):
        fit = fits[k] if fits is not None else fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order,
                                                           tp.check_spacing_m)
        p_x, h = leg_profile(config, fit, floor_for_fit(fit, tp), s.speed_mps)
        xy = fit.path.point_at(p_x)
        lon, lat = (np.asarray(v, float) for v in lonlat(xy[:, 0], xy[:, 1]))
        ground = dem.elevation_at(xy[:, 0], xy[:, 1])
        z = h - ground if frame == "terrain" else np.asarray(ap.model_to_amsl(h, lat, lon, datum), float)
        keep = mx.keep_within(p_x, z, tolerance_m)
        legs.append((lat[keep], lon[keep], z[keep]))
        ends.append((xy[0], xy[-1], h[0], h[-1]))
        summary_legs.append({"leg": k + 1, "profile_points": int(p_x.size), "waypoints": int(keep.size),
                             "max_deviation_m": mx.flown_deviation(p_x, z, keep),
                             "min_profile_clearance_m": float(np.min(h - ground))})
    home_xy = ends[0][0]
    home_lon, home_lat = (float(v) for v in lonlat(home_xy[0], home_xy[1]))
    home_h = float(dem.elevation_at(home_xy[0], home_xy[1]))
    home = (home_lat, home_lon, float(ap.model_to_amsl(home_h, home_lat, home_lon, datum)))
    items = mx.mission_items(home, s.speed_mps, legs, frame)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{STEM}.plan").write_text(mx.plan_text(items, frame, s.speed_mps))
    (out_dir / f"{STEM}.waypoints").write_text(mx.wpl_text(items))
    summary = {"frame": frame, "mav_frame": mx.FRAMES[frame], "tolerance_m": tolerance_m,
               "altitude_datum": _datum_text(frame, datum), "speed_mps": s.speed_mps, "home": list(home),
               "items": len(items), "legs": summary_legs, "transits": _transits(dem, ends, frame)}
    (out_dir / f"{STEM}.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _datum_text(frame: str, datum: str) -> str:
    if frame == "terrain":
        return "height above the DEM (the autopilot's terrain database must be this DEM)"
    if datum in ("egm96", "ellipsoid"):
        return "EGM96 geoid heights (MAVLink AMSL)" + (", converted from WGS 84 ellipsoidal" if datum == "ellipsoid"
                                                       else "")
    return f"the DEM's heights ({datum or 'vertical datum undeclared'}), taken as AMSL"


def _transits(dem, ends, frame: str) -> list[dict]:
    """The straight flights from each leg's end to the next leg's start: their smallest clearance above the
    DEM (altitude linear along them, in the mission's frame)."""
    out = []
    for k in range(len(ends) - 1):
        a, b = np.asarray(ends[k][1], float), np.asarray(ends[k + 1][0], float)
        f = np.linspace(0.0, 1.0, 51)
        xy = a[None, :] + f[:, None] * (b - a)[None, :]
        ground = dem.elevation_at(xy[:, 0], xy[:, 1])
        h_a, h_b = ends[k][3], ends[k + 1][2]
        if frame == "terrain":
            g_a, g_b = ground[0], ground[-1]
            clearance = (h_a - g_a) + f * ((h_b - g_b) - (h_a - g_a))
        else:
            clearance = h_a + f * (h_b - h_a) - ground
        out.append({"after_leg": k + 1, "min_clearance_m": float(np.min(clearance))})
    return out


def export_for_survey(args, plan, dem, config) -> None:
    """The survey command's call: export, print where and what."""
    summary = export(Path(args.out), plan, dem, config, args.mission_frame, args.mission_tolerance_m)
    worst = max(leg["max_deviation_m"] for leg in summary["legs"])
    print(f"[survey] mission: {summary['items']} items in {Path(args.out) / STEM}.plan and .waypoints; altitudes "
          f"{summary['altitude_datum']}; straight segments within {worst:.2f} m of the profile (tolerance "
          f"{summary['tolerance_m']:g} m)", flush=True)
