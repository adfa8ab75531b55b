"""What `tfnmpc survey` writes besides the flight report (docs/survey.md):

Before flight, in --out:
  survey_plan.json / .md   the plan summary (core/mission/plan_summary.py): per leg its length, lead-in,
                           verdict and the optimum's expected share within the tolerance; the totals
                           (distance, flight time, expected coverage) and the swath coverage of the plan
  survey_plan_map.png      the plan in lon/lat over a hillshade, legs coloured by verdict, swath gaps
After flight:
  survey_coverage.tif      the coverage raster (core/mission/coverage.py) in the DEM's CRS, bands
                           valid, height_error_m, passes, in_area
  survey_coverage.png      its map with the gaps and the re-fly legs
  gaps.geojson / .kml      the gaps, ready for `tfnmpc survey --survey gaps.geojson` (core/mission/refly.py)
  refly_plan.{geojson,kml,gpx}  the re-fly survey's legs at the heading the verdict chose
A re-fly (a survey with parent_coverage) adds its passes to the parent's raster: survey_coverage_merged.tif
(and .png) and the parent area's coverage before and after it; its own gaps.geojson names the merged
raster as its parent, so a second re-fly adds to the field's coverage again.

The sensor's height above the ground (coverage.SensorTrack.height_above_ground_m) is taken here, in
`sensor_tracks`, as the altitude above the true DEM under the vehicle: the one place to change when the
survey is judged against another ground.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

REFLY_FILES = ("gaps.geojson", "gaps.kml", "refly_plan.geojson", "refly_plan.kml", "refly_plan.gpx")

def gap_lines(coverage, plan, dem) -> list[str]:
    """Where and how much of the area the plan's swaths leave uncovered (lon/lat of each gap's centroid),
    and how much of the lead-ins and turns crosses the area (their data are not planned coverage)."""
    from ..core.mission.area_file import to_lonlat

    over = []
    if coverage.lead_in_over_area_m >= 1.0 or coverage.turn_over_area_m >= 1.0:
        over = [f"note: {coverage.lead_in_over_area_m:.0f} m of lead-ins and {coverage.turn_over_area_m:.0f} m of "
                "turns cross the area (a concave area): the plan's coverage counts only the surveyed stretches"]
    if coverage.complete:
        return over
    f = to_lonlat(dem)
    lines = [f"the swaths ({plan.survey.swath_m:g} m) leave {coverage.uncovered_m2:.0f} m2 of the "
             f"{coverage.area_m2:.0f} m2 area uncovered ({1 - coverage.covered_share:.2%}) in {len(coverage.gaps)} "
             "part(s):"]
    for g in coverage.gaps[:10]:
        x, y = plan.frame.inverse(*g.centroid_en)
        lon, lat = f(x, y)
        east, north = (round(v) for v in g.centroid_en)
        lines.append(f"  {g.area_m2:8.0f} m2 around lon {float(lon):.6f}, lat {float(lat):.6f} "
                     f"({east:+d} m east, {north:+d} m north of the area's centre)")
    if len(coverage.gaps) > 10:
        lines.append(f"  ... and {len(coverage.gaps) - 10} more (survey_plan.json)")
    return lines + over


def _en_to_dem(plan, xy):
    x, y = plan.frame.inverse(np.asarray(xy)[:, 0], np.asarray(xy)[:, 1])
    return np.column_stack([x, y])


def plan_markdown(doc: dict) -> str:
    t, r = doc["totals"], doc["rule"]
    lines = [f"# Survey plan: {doc['survey']}", "",
             f"{t['legs']} legs at line heading {doc['line_heading_deg']:.1f} deg, {doc['line_spacing_m']:g} m apart, "
             f"swath {doc['swath_m']:g} m; valid sensor data: height within ±{r['height_tolerance_m']:g} m of "
             f"h_c = {r['clearance_m']:g} m, pitch within ±{r['pitch_band_deg']:g} deg of the held attitude.", "",
             f"Distance {t['distance_m'] / 1000:.2f} km ({t['surveyed_m'] / 1000:.2f} km surveyed, "
             f"{t['turns_m'] / 1000:.2f} km of turns), flight time {t['flight_time_s'] / 60:.1f} min; swaths cover "
             f"{t['plan_coverage']:.2%} of the area; expected coverage by valid data (whole-path optimum) "
             f"{t['expected_coverage']:.1%} (min_coverage {r['min_coverage']:.0%}).", "",
             "| leg | length m | surveyed m | lead-in m | entry altitude m | verdict | expected within tolerance | "
             "expected out of tolerance m |", "|---|---|---|---|---|---|---|---|"]
    for m in doc["legs"]:
        lines.append(f"| {m['leg']} | {m['length_m']:.0f} | {m['surveyed_m']:.0f} | {m['lead_in_m']:.0f} | "
                     f"{m['entry_altitude_m']:.1f} | {m['verdict'] or '-'} | {m['expected_in_tolerance_share']:.1%} | "
                     f"{m['expected_out_of_tolerance_m']:.0f} |")
    lines.append(f"| total | {t['distance_m']:.0f} | {t['surveyed_m']:.0f} | | | | "
                 f"{t['expected_in_tolerance_share']:.1%} | |")
    return "\n".join(lines) + "\n"


def plan_outputs(out_dir, plan, forecasts, verdicts, coverage, dem) -> dict:
    """survey_plan.{json,md} and survey_plan_map.png (module docstring); the summary."""
    from ..core.mission.area_file import to_lonlat
    from ..core.mission.plan_summary import planned_turns, summary
    from ..core.mission.survey import surveyed_stretch_en
    from ..core.mission.swath import swath_rectangle_en
    from ..plots.survey_maps import Basemap, fig_plan_map

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc, _expected = summary(plan, forecasts, verdicts, coverage, dem)
    doc["gap_lines"] = gap_lines(coverage, plan, dem)
    (out_dir / "survey_plan.json").write_text(json.dumps(doc, indent=2, default=float))
    (out_dir / "survey_plan.md").write_text(plan_markdown(doc) + "".join(f"\n{line}" for line in doc["gap_lines"]))
    turns = planned_turns(plan)
    legs = []
    for k, leg in enumerate(plan.legs):
        s = _en_to_dem(plan, surveyed_stretch_en(leg))
        legs.append((np.asarray(leg.waypoints), s, doc["legs"][k]["verdict"], str(k + 1)))
    base = Basemap(dem, plan.frame, to_lonlat(dem), plan.survey.rings + [leg.waypoints for leg in plan.legs])
    t = doc["totals"]
    swaths = [_en_to_dem(plan, np.asarray(swath_rectangle_en(*surveyed_stretch_en(leg), plan.survey.swath_m)
                                      .exterior.coords)) for leg in plan.legs]
    fig_plan_map(out_dir / "survey_plan_map.png", base, plan.survey.rings, legs, turns,
                 [_en_to_dem(plan, np.asarray(g.polygon.exterior.coords)) for g in coverage.gaps], swaths,
                 title=f"Plan: {t['legs']} legs, {t['distance_m'] / 1000:.1f} km, {t['flight_time_s'] / 60:.0f} min; "
                       f"swaths cover {t['plan_coverage']:.1%}, expected coverage {t['expected_coverage']:.1%}")
    return doc


def plan_table(doc: dict) -> list[str]:
    """The plan summary's lines for the console."""
    t = doc["totals"]
    lines = ["  leg  length m  lead-in m  verdict     expected within tolerance"]
    for m in doc["legs"]:
        lines.append(f"  {m['leg']:3d} {m['length_m']:9.0f} {m['lead_in_m']:10.0f}  {m['verdict'] or '-':10s} "
                     f"{m['expected_in_tolerance_share']:8.1%}")
    lines.append(f"  total {t['distance_m'] / 1000:.2f} km (turns included), {t['flight_time_s'] / 60:.1f} min; swaths "
                 f"cover {t['plan_coverage']:.2%} of the area, expected coverage {t['expected_coverage']:.1%}")
    return lines


def theta_hold_rad(config) -> float:
    """The held attitude's pitch of the truth model (its trim plus truth.pitch_offset_rad)."""
    from ..core.vehicle.aero import calibrate

    return float(calibrate(config.vehicle, config.aero).theta_trim + config.truth.pitch_offset_rad)


def sensor_tracks(plan, fits, tracks, theta_hold: float = 0.0, grounds=None) -> list:
    """A coverage.SensorTrack per flown leg (module docstring): the pitch offset from the recorded pitch
    (the truth model's), 0 where none was recorded. `grounds` (a GroundProfile per leg, core/terrain/ground.py:
    with truth.ground_*) is the true ground the sensor's height counts above; None: the DEM."""
    from ..core.mission.coverage import SensorTrack
    from ..core.terrain.profile import dem_elevation_along

    out = []
    for k, (fit, track) in enumerate(zip(fits, tracks)):
        if track is None:
            continue
        p_x = track.x[:, 0]
        pts = fit.path.point_at(np.clip(p_x, 0.0, fit.model.length_m))
        en = np.column_stack(plan.frame.forward(pts[:, 0], pts[:, 1]))
        # the ground the survey is judged against: the true ground the sim flew over (the DEM without one)
        ground = dem_elevation_along(fit, p_x) if grounds is None else grounds[k].at(p_x)
        theta = getattr(track, "pitch_rad", None)
        pitch = np.zeros(len(p_x)) if theta is None else np.asarray(theta, dtype=float) - theta_hold
        out.append(SensorTrack(k + 1, en, track.x[:, 1] - ground, pitch))
    return out


def coverage_outputs(out_dir, plan, sensor, dem, config, quiet: bool = True) -> tuple[dict, list]:
    """The coverage files after flight (module docstring): (the report's `coverage` section, the gaps as
    rings in DEM coordinates)."""
    from ..core.mission.coverage import SensorRule, coverage_raster, gap_polygons, write_geotiff
    from ..core.mission.plan_summary import coverage_grid, rings_en
    from ..core.mission.refly import gap_rings_dem

    out_dir = Path(out_dir)
    rule = SensorRule.of(plan.survey)
    grid, rings = coverage_grid(plan, dem), rings_en(plan)
    maps = coverage_raster(grid, sensor, rule, rings)
    cell_m = grid.dx * plan.frame.scales[0]
    tags = {"covered_share": f"{maps.covered_share:.6f}", "swath_m": rule.swath_m, "cell_m": f"{cell_m:.3f}",
            "clearance_m": rule.clearance_m, "height_tolerance_m": rule.tolerance_m,
            "pitch_band_deg": f"{math.degrees(rule.pitch_band_rad):g}", "survey": plan.survey.source,
            "height_error": "sensor height above the DEM minus h_c (m)"}
    write_geotiff(out_dir / "survey_coverage.tif", grid, maps, tags)
    gaps = gap_polygons(grid, maps, rings)
    gap_rings = gap_rings_dem(gaps, plan.frame)
    doc = {"covered_share": maps.covered_share, "min_coverage": plan.survey.min_coverage,
           "uncovered_m2": maps.uncovered_cells() * grid.cell_area_m2, "cell_m": cell_m,
           "cell_area_m2": grid.cell_area_m2, "area_cells": int(np.sum(maps.in_area)),
           "gaps": len(gaps), "gap_area_m2": float(sum(g.area for g in gaps)), "raster": "survey_coverage.tif"}
    refly_legs = []
    for name in REFLY_FILES:  # a re-fly file of an earlier run in the same folder must not be flown by mistake
        (out_dir / name).unlink(missing_ok=True)
    if gaps:
        doc["refly"], refly_legs = refly_outputs(out_dir, plan, gap_rings, dem, config, quiet)
    from ..core.mission.area_file import to_lonlat
    from ..plots.survey_maps import Basemap, fig_coverage_map

    base = Basemap(dem, plan.frame, to_lonlat(dem), plan.survey.rings + [leg.waypoints for leg in plan.legs])
    if plan.survey.parent_coverage:
        doc["parent"] = parent_merge(out_dir, plan, sensor, rule, tags, dem)
    fig_coverage_map(out_dir / "survey_coverage.png", base, grid, maps, plan.survey.rings, gap_rings, refly_legs,
                     title=f"Coverage by valid sensor data: {maps.covered_share:.1%} of the area; "
                           f"{len(gaps)} gap(s), {doc['gap_area_m2']:.0f} m2")
    return doc, gap_rings


def refly_outputs(out_dir, plan, gap_rings, dem, config, quiet: bool = True) -> tuple[dict, list]:
    """gaps.{geojson,kml} and refly_plan.{geojson,kml,gpx}; (the report's `refly` section, its legs)."""
    from ..core.mission.gis_export import FlightGeometry, write_flight_files
    from ..core.mission.plan_summary import plan_coverage, planned_turns
    from ..core.mission.refly import gaps_survey, refly_choice, write_gaps
    from ..core.mission.survey import SurveyError
    from .progress import console

    # a re-fly's own gaps complete the field it completes: their parent is the merged raster
    parent = "survey_coverage_merged.tif" if plan.survey.parent_coverage else "survey_coverage.tif"
    survey = gaps_survey(plan.survey, gap_rings, parent)
    try:
        choice = refly_choice(survey, dem, config)
    except SurveyError as exc:
        write_gaps(out_dir, gap_rings, survey, dem, parent)
        return {"error": str(exc), "files": ["gaps.geojson", "gaps.kml"]}, []
    best = choice.best
    write_gaps(out_dir, gap_rings, best.plan.survey, dem, parent)
    geom = FlightGeometry(legs=[leg.waypoints for leg in best.plan.legs],
                          surveyed_from_m=[leg.surveyed_from_m for leg in best.plan.legs],
                          turns=planned_turns(best.plan), area=gap_rings, name="refly_plan")
    write_flight_files(out_dir, "refly_plan", geom, dem)
    check = plan_coverage(best.plan)
    if not quiet:
        console(f"[survey] re-fly: {len(gap_rings)} gap(s), {len(best.plan.legs)} legs at line heading "
                f"{best.heading_deg:g} deg (flyable share {best.flyable_share:.0%}); "
                f"tfnmpc survey --survey {Path(out_dir) / 'gaps.geojson'}")
    legs = [np.asarray(leg.waypoints) for leg in best.plan.legs]
    return {"line_heading_deg": best.heading_deg, "legs": len(best.plan.legs),
            "surveyed_m": best.plan.surveyed_length_m, "flyable_share": best.flyable_share,
            "gaps_covered_share": check.covered_share, "gaps_uncovered_m2": check.uncovered_m2,
            "heading_choice": choice.as_dict(), "files": list(REFLY_FILES)}, legs


def parent_merge(out_dir, plan, sensor, rule, tags, dem) -> dict:
    """The parent survey's coverage before and after this re-fly (module docstring), and the map of it
    after (survey_coverage_merged.png, the re-fly's area outlined)."""
    from ..core.mission.area_file import to_lonlat
    from ..core.mission.coverage import coverage_raster, merge, read_geotiff, write_geotiff
    from ..core.mission.plan_summary import rings_en
    from ..plots.survey_maps import Basemap, fig_coverage_map

    grid, before = read_geotiff(plan.survey.parent_coverage, plan.frame)
    more = coverage_raster(grid, sensor, rule, rings_en(plan))
    more.in_area = before.in_area
    after = merge(before, more)
    write_geotiff(Path(out_dir) / "survey_coverage_merged.tif", grid, after,
                  dict(tags, covered_share=after.covered_share))
    cx, cy = grid.centres()
    corners = [np.array([[cx.min(), cy.min()], [cx.max(), cy.max()]])]
    base = Basemap(dem, plan.frame, to_lonlat(dem), corners, margin_m=0.0)
    fig_coverage_map(Path(out_dir) / "survey_coverage_merged.png", base, grid, after, plan.survey.rings,
                     title=f"After the re-fly: valid sensor data over {after.covered_share:.1%} of the area "
                           f"(before {before.covered_share:.1%})", area_label="the re-fly's area")
    return {"raster": plan.survey.parent_coverage, "covered_share_before": before.covered_share,
            "covered_share_after": after.covered_share, "merged_raster": "survey_coverage_merged.tif",
            "uncovered_m2_after": after.uncovered_cells() * grid.cell_area_m2}
