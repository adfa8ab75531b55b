"""`tfnmpc survey`: fly a survey's lawnmower legs through the ROS nodes, then report per leg and in total.

  tfnmpc survey [--survey config/survey_field.yaml | AREA.geojson|.kml|.gpkg [--layer L] [--feature F]]
                [--choose-heading [--headings DEG,...]] [--fly-unflyable] [--allow-gaps]
                [--plan-only] [--mode accelerated|realtime] [--params-file F]...
                [--out out/survey] [--bag-dir bags] [--no-record] [--timeout S] [--domain-id D]
                [--live [--live-port P]] [--quiet]

--survey takes a survey YAML or an area file directly (GeoJSON, KML, GeoPackage; core/mission/area_file.py):
the area is then surveyed with the documented defaults of core/mission/survey.py (`survey_for_area`: lines
along its long axis, 100 m apart; settings in the feature's attributes override them, as a re-fly file's
do) and h_c, h_min and speed from the params files.

Before takeoff the legs' lead-ins are sized from the whole-path optimum on the model flown
(core/mission/lead_in.py), the plan's swaths are checked against the area (core/mission/swath.py) and
the plan summary is printed and written (app/survey_outputs.py: survey_plan.{json,md}, survey_plan_map.png,
survey_plan.{geojson,kml,gpx}). A plan whose swaths leave part of the area uncovered is refused (exit 1,
with where and how much) unless --allow-gaps. --plan-only stops there, before any node starts.

Every leg's flyability verdict is printed before takeoff and an unflyable leg refuses the survey (exit 1)
unless --fly-unflyable (app/preflight.py). --choose-heading first chooses the line heading among
candidates (the survey's own and +45, +90, +135 deg, or --headings) by the share of the surveyed length
on flyable legs (core/mission/heading.py), prints their table and flies the chosen plan; with
--plan-only it writes the chosen plan and stops (refusing nothing: `tfnmpc check --survey F
--choose-heading` exits 1 on an unflyable leg).

The legs come from core/mission/survey.py (`lawnmower`). The processes are those of `tfnmpc mission`
(app/launcher.py: recorder, terrain_server, guidance, sim), started with the survey's settings:
  every node    guidance.clearance_m = the survey's clearance_m (h_c), guidance.min_clearance_m =
                its min_clearance_m (h_min), vehicle.nominal_speed_mps and sim.initial_speed_mps = its
                speed_mps, terrain.waypoints = leg 0
  guidance      node.state_input = map: it flies from nav_msgs/Odometry in the map frame (REP 105,
                /tfnmpc/odometry, sensor-data QoS) through the adapter (core/mission/leg.py)
  sim           node.map_odometry = true, node.legs = the number of legs
An in-process driver node (SurveyDriver, a RunMonitor) sends each next leg on /tfnmpc/set_path when
the sim reports the previous one done; the terrain_server fits it (profile and floor) and publishes it
with its map-frame geometry; the sim flies the turn (climb and hold, nodes/sim.py) and the next leg.
It prints a line per leg started, progress every 25 % of a leg, and the leg's metrics when it ends;
the distance flown over all legs, sim time, real-time factor and ETA go to stderr (app/progress.py,
`--quiet`: none). `--live` streams the flight to Foxglove as `tfnmpc mission --live` does (app/live.py).

Output in --out: survey_report.json (the coverage, per-leg and total metrics, turns), survey_report.md
(the same as tables, the coverage first), survey_ticks.csv (one row per guidance tick: TICK_COLUMNS, legs
numbered from 1 as in the report, lon/lat WGS 84 and east/north metres of the report's local_frame),
survey_map.png (core/mission/survey_metrics.py has the definitions), survey_flight.{geojson,kml,gpx}
(the area, the planned legs, the flown track with its clearance error, the turns, the coverage gaps;
core/mission/gis_export.py), the coverage raster, gaps and re-fly plan (app/survey_outputs.py), the
plan files, and the bag under --bag-dir. Exit code 0 when every leg passed
(core/mission/survey_metrics.survey_failure, the verdict of core/mission/outcome.py on each leg: flown to its
end, never below the terrain or h_min, every commanded input within its bounds, V_T within the tolerance
of its soft limits; and every turn above h_min) and valid sensor data cover at least survey.min_coverage
of the area; 1 otherwise (or refused before takeoff), 2 for a bad survey or configuration, 130 when
interrupted. V_T beyond a soft limit within the tolerance is a note of the report.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from ..core.params import ConfigError, config_dir, load_config

DEFAULT_SURVEY = "survey_field.yaml"


def parse_args(argv):
    from . import launcher, mission_export
    from .preflight import add_area_arguments, add_heading_arguments, add_verdict_argument

    p = argparse.ArgumentParser(prog="tfnmpc survey", description=__doc__.splitlines()[0])
    p.add_argument("--survey", type=Path, default=None,
                   help=f"survey YAML, or an area file (.geojson, .kml, .gpkg) (default config/{DEFAULT_SURVEY})")
    add_area_arguments(p)
    p.add_argument("--plan-only", action="store_true",
                   help="write the plan (survey_plan.geojson/.kml/.gpx/.md/.json, survey_plan_map.png) and stop")
    p.add_argument("--allow-gaps", action="store_true",
                   help="plan or fly a plan whose swaths leave part of the area uncovered (refused otherwise)")
    p.add_argument("--mode", choices=("accelerated", "realtime"), default="accelerated")
    launcher.add_graph_arguments(p)
    p.add_argument("--timeout", type=float, default=3600.0, help="wall-clock limit (s)")
    p.add_argument("--bag-dir", type=Path, default=Path("bags"), help="folder for the bag (default bags/)")
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--out", type=Path, default=Path("out/survey"), help="report folder (default out/survey)")
    launcher.add_view_arguments(p)
    add_verdict_argument(p)
    add_heading_arguments(p)
    mission_export.add_arguments(p)
    args = p.parse_args(argv)
    args.choose_heading = args.choose_heading or args.headings is not None
    if args.domain_id is not None and not 0 <= args.domain_id <= 101:
        p.error("--domain-id must be in 0..101")
    args.no_metrics = False  # the driver is the monitor; launcher._run needs it
    args.waypoints = None
    return args


def survey_parameters(plan, config) -> tuple[dict, dict]:
    """(parameters for every node, {node: parameters}) that make the mission fly `plan`."""
    s = plan.survey
    common = {"guidance.clearance_m": float(s.clearance_m), "guidance.min_clearance_m": float(s.min_clearance_m),
              "terrain.waypoints": [float(v) for v in plan.legs[0].waypoints.reshape(-1)]}
    if s.speed_mps != config.vehicle.nominal_speed_mps:
        common.update({"vehicle.nominal_speed_mps": float(s.speed_mps), "sim.initial_speed_mps": float(s.speed_mps)})
    # sim.max_time_s is the whole survey's safety stop: at least twice the plan at its speed (a headwind, a
    # slow climb) and a minute
    gaps = [np.linalg.norm(a.vertices_m[-1] - b.vertices_m[0]) for a, b in zip(plan.legs, plan.legs[1:])]
    distance = sum(leg.length_m for leg in plan.legs) + 0.5 * math.pi * sum(gaps)
    planned_s = 2.0 * distance / s.speed_mps + 60.0
    if planned_s > config.sim.max_time_s:
        common["sim.max_time_s"] = float(math.ceil(planned_s))
    per_node = {"guidance": {"node.state_input": "map"},
                "sim": {"node.map_odometry": True, "node.legs": len(plan.legs)}}
    return common, per_node


def survey_config(plan, config):
    """The configuration the nodes fly the survey with (survey_parameters), for the verdict and report."""
    return config.replace(guidance=dataclasses.replace(
        config.guidance, clearance_m=plan.survey.clearance_m, min_clearance_m=plan.survey.min_clearance_m))


def make_driver(plan, fits, config):
    """A SurveyDriver node factory (launcher._Monitor calls it with context=)."""
    import functools

    from .survey_driver import SurveyDriver

    return functools.partial(SurveyDriver, plan, fits, config)


def _index_or_name(value):
    return int(value) if isinstance(value, str) and value.lstrip("-").isdigit() else value


def load_plan(survey_path: Path, dem, config, layer=None, feature=None):
    """The lawnmower plan of a survey YAML or of an area file (core/mission/survey.survey_for_area)."""
    from ..core.mission.area_file import AREA_SUFFIXES
    from ..core.mission.survey import lawnmower, load_survey, survey_for_area

    if survey_path.suffix.lower() in AREA_SUFFIXES:
        survey = survey_for_area(survey_path, dem, config, _index_or_name(layer), _index_or_name(feature))
    else:
        if layer is not None or feature is not None:
            raise ConfigError(f"{survey_path}: --layer / --feature choose a polygon of an area file; in a survey "
                              "YAML write layer: / feature: next to area_file:")
        survey = load_survey(survey_path, dem)
    return lawnmower(survey, dem)


def planned_turns(plan) -> list:
    """The turn arcs between consecutive legs (DEM coordinates)."""
    from ..core.mission.plan_summary import planned_turns as arcs

    return arcs(plan)


def flight_geometry(plan, dem, track=(), datum: str = "", gaps=(), description: str = ""):
    from ..core.mission.gis_export import FlightGeometry
    from ..core.mission.survey import display_name

    return FlightGeometry(legs=[leg.waypoints for leg in plan.legs],
                          surveyed_from_m=[leg.surveyed_from_m for leg in plan.legs], track=list(track),
                          turns=planned_turns(plan), vertical_datum=datum, name=display_name(plan.survey),
                          area=plan.survey.rings, gaps=list(gaps), description=description)


TICK_COLUMNS = ["leg", "t_s", "lon_deg", "lat_deg", "east_m", "north_m", "p_x_m", "h_m", "V_T_mps", "gamma_rad",
                "h_r_m", "h_dem_m", "clearance_error_m", "pitch_offset_rad", "valid", "u1_n", "u2_n", "solve_time_ms"]


def _leg_ticks(k, track, fit, sensor, rule, h_c: float, to_lonlat) -> list:
    """The rows of survey_ticks.csv of leg k (TICK_COLUMNS; legs numbered from 1 as in the report)."""
    from ..core.guidance.transcription import reference_altitude
    from ..core.terrain.profile import dem_elevation_along

    p_x = track.x[:, 0]
    pts = fit.path.point_at(np.clip(p_x, 0.0, fit.model.length_m))
    lon, lat = (np.ravel(v) for v in to_lonlat(pts[:, 0], pts[:, 1]))
    h_dem = dem_elevation_along(fit, p_x)
    h_r = reference_altitude(p_x, fit.model.length_m, h_c, fit.model.coefficients)
    valid = rule.valid(sensor.height_above_ground_m, sensor.pitch_offset_rad)
    rows = []
    for i in range(len(p_x)):
        u = track.u[i] if i < len(track.u) else (math.nan, math.nan)
        st = track.solve_time_s[i] * 1e3 if i < len(track.solve_time_s) else math.nan
        rows.append([k + 1, track.t_s[i], f"{lon[i]:.8f}", f"{lat[i]:.8f}", *sensor.east_north_m[i], *track.x[i],
                     h_r[i], h_dem[i], sensor.height_above_ground_m[i] - h_c, sensor.pitch_offset_rad[i], int(valid[i]),
                     u[0], u[1], st])
    return rows


def _turn(plan, dem, config, k, leg, track, nxt_track) -> tuple[dict, np.ndarray]:
    from ..core.mission.survey_metrics import turn_arc, turn_clearance

    nxt = plan.legs[k + 1]
    d = np.diff(np.asarray(leg.vertices_m, dtype=float), axis=0)[-1]
    t = turn_clearance(dem, plan.frame, leg.waypoints[-1], nxt.waypoints[0], d / np.linalg.norm(d),
                       float(nxt_track.x[0, 1]), config.terrain.floor_corridor_m)
    gx, gy, _gap = turn_arc(plan.frame, leg.waypoints[-1], nxt.waypoints[0], d / np.linalg.norm(d), spacing_m=10.0)
    return (dict(t, after_leg=k, altitude_m=float(nxt_track.x[0, 1]),
                 duration_s=float(nxt_track.t_s[0] - track.t_s[-1])), np.column_stack([gx[:, 0], gy[:, 0]]))


def _optimum_out_of_tolerance(config, rule, fit, leg, track) -> float:
    """The whole-path optimum's out-of-tolerance length over the leg's surveyed stretch, from the state the
    leg was flown from (core/mission/lead_in.forecast_leg)."""
    from ..core.mission.lead_in import forecast_leg

    x0 = np.array(track.x[0], dtype=float)
    x0[0] = 0.0
    return forecast_leg(config, rule, fit, leg.index, leg.surveyed_from_m, x0, leg.lead_out_m).out_of_tolerance_m


def write_report(out_dir: Path, plan, fits, tracks, config, dem, heading_choice=None, theta_hold: float = 0.0,
                 start_utc_s: float | None = None, quiet: bool = True) -> tuple[dict, str]:
    """survey_report.{json,md}, survey_ticks.csv, survey_map.png, survey_flight.*, the coverage files
    (app/survey_outputs.py); returns (report, failure reason). `heading_choice` (core/mission/heading
    .HeadingChoice, --choose-heading) adds its candidates; `theta_hold` is the held pitch the recorded
    pitch is measured from; `start_utc_s` the wall-clock time of sim time 0 for the GPX's times."""
    from ..core.mission.area_file import to_lonlat
    from ..core.mission.coverage import SensorRule
    from ..core.mission.gis_export import TrackPiece, write_flight_files
    from ..core.mission.survey_metrics import leg_metrics, survey_failure, survey_notes, survey_totals
    from ..core.terrain.ground import ground_profiles
    from ..plots.survey_maps import Basemap, fig_survey_map
    from .survey_outputs import coverage_outputs, sensor_tracks

    out_dir.mkdir(parents=True, exist_ok=True)
    s, h_c = plan.survey, plan.survey.clearance_m
    rule, f = SensorRule.of(s), to_lonlat(dem)
    flown = [t for t in tracks if t is not None]
    # the ground the sim flew over: the true ground of truth.ground_* (the DEM without a ground model)
    grounds = ground_profiles(fits[0].dem, config, [f.path for f in fits]) if config.truth.ground_model else None
    sensor = sensor_tracks(plan, fits, tracks, theta_hold, grounds)
    legs, turns, map_legs, turn_paths, rows, pieces = [], [], [], [], [], []
    for k, (leg, fit, track, seen) in enumerate(zip(plan.legs, fits, flown, sensor)):
        end = fit.model.length_m - leg.lead_out_m
        h_ground = None if grounds is None else grounds[k].at(track.x[:, 0])
        m = leg_metrics(track, fit, leg.surveyed_from_m, h_c, config, end, h_ground=h_ground)
        oot = rule.out_of_tolerance_m(track.x[:, 0], seen.height_above_ground_m, seen.pitch_offset_rad,
                                      leg.surveyed_from_m, end)
        legs.append(dict(m, leg=k + 1, lead_in_m=leg.surveyed_from_m, lead_out_m=leg.lead_out_m,
                         out_of_tolerance_m=oot,
                         optimum_out_of_tolerance_m=_optimum_out_of_tolerance(config, rule, fit, leg, track)))
        pts = fit.path.point_at(np.clip(track.x[:, 0], 0.0, fit.model.length_m))
        err = seen.height_above_ground_m - h_c
        map_legs.append((pts, err, str(k + 1)))
        utc = None if start_utc_s is None else track.t_s + (0.0 if track.t_s[0] > 946684800.0 else start_utc_s)
        pieces.append(TrackPiece(leg=k, points=pts, clearance_error_m=err, altitude_m=track.x[:, 1], time_utc_s=utc))
        rows += _leg_ticks(k, track, fit, seen, rule, h_c, f)
        if k + 1 < len(flown):
            turn, path = _turn(plan, dem, config, k, leg, track, flown[k + 1])
            turns.append(turn)
            turn_paths.append(path)
    if not legs:
        return {}, "no leg was flown"
    coverage, gap_rings = coverage_outputs(out_dir, plan, sensor, dem, config, quiet)
    totals = survey_totals(legs, turns)
    totals["legs"] = len(plan.legs)
    totals["out_of_tolerance_m"] = float(sum(m["out_of_tolerance_m"] for m in legs))
    totals["optimum_out_of_tolerance_m"] = float(sum(m["optimum_out_of_tolerance_m"] for m in legs))
    why = survey_failure(totals, legs, turns, config)
    if not why and not coverage["covered_share"] >= s.min_coverage:
        why = (f"valid sensor data cover {coverage['covered_share']:.1%} of the area, less than survey.min_coverage "
               f"= {s.min_coverage:.0%}")
    report = {"survey": s.source, "legs_planned": len(plan.legs), "clearance_m": h_c,
              "min_clearance_m": config.guidance.min_clearance_m, "coverage": coverage, "totals": totals, "legs": legs,
              "turns": turns, "passed": not why, "failure": why, "notes": survey_notes(legs, config),
              "line_heading_deg": s.line_heading_deg,
              "local_frame": {"lon0_deg": plan.frame.lon0_deg, "lat0_deg": plan.frame.lat0_deg,
                              "geographic": plan.frame.geographic}}
    if heading_choice is not None:
        report["heading_choice"] = heading_choice.as_dict()
    (out_dir / "survey_report.json").write_text(json.dumps(report, indent=2, default=float))
    (out_dir / "survey_report.md").write_text(report_markdown(report))
    with open(out_dir / "survey_ticks.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TICK_COLUMNS)
        w.writerows(rows)
    note = f"valid sensor data cover {coverage['covered_share']:.1%} of the area ({coverage['gaps']} gap(s))"
    write_flight_files(out_dir, "survey_flight", flight_geometry(plan, dem, pieces, dem.vertical_datum, gap_rings,
                                                                 note), dem)
    base = Basemap(dem, plan.frame, f, s.rings + [leg.waypoints for leg in plan.legs])
    fig_survey_map(out_dir / "survey_map.png", base, s.rings, map_legs, turn_paths,
                   title=f"Survey: {len(legs)} legs, h_c = {h_c:g} m; coverage {coverage['covered_share']:.1%}, "
                         f"within +-1 m of h_c {totals['within_1m_dem_share']:.0%}, "
                         f"+-2 m {totals['within_2m_dem_share']:.0%}")
    return report, why


def report_markdown(report: dict) -> str:
    t = report["totals"]
    c = report.get("coverage")
    head = (f"Coverage: valid sensor data over **{c['covered_share']:.1%}** of the area (survey.min_coverage "
            f"{c['min_coverage']:.0%}); {c['gaps']} gap(s), {c['uncovered_m2']:.0f} m2 uncovered "
            f"(cells of {c['cell_m']:.1f} m)." if c else "")
    if c and "parent" in c:
        p = c["parent"]
        head += (f" The area this re-fly completes: {p['covered_share_before']:.1%} covered before, "
                 f"{p['covered_share_after']:.1%} after.")
    if c and "refly" in c and "legs" in c["refly"]:
        r = c["refly"]
        head += (f" Re-fly: {r['legs']} legs at line heading {r['line_heading_deg']:g} deg over the gaps "
                 "(`tfnmpc survey --survey gaps.geojson`).")
    lines = [f"# Survey report: {report['survey']}", "", head, "",
             f"h_c = {report['clearance_m']:g} m, h_min = {report['min_clearance_m']:g} m; "
             f"{t['legs_completed']} of {report['legs_planned']} legs, "
             f"{t['surveyed_length_m'] / 1000:.2f} km surveyed, {t['flight_time_s']:.0f} s on the legs. Result: "
             + ("passed" if report["passed"] else f"FAILED: {report['failure']}"),
             *([""] + [f"- note: {n}" for n in report["notes"]] if report.get("notes") else []),
             "", "| leg | length m | surveyed m | lead-in m | clr err RMS m | max m | within ±1 m | ±2 m | "
             "±2 m of h_r | out of tolerance m | optimum's m | min clearance m | failures | solve p99 ms |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in report["legs"]:
        lines.append(f"| {m['leg']} | {m['length_m']:.0f} | {m['surveyed_length_m']:.0f} | "
                     f"{m.get('lead_in_m', math.nan):.0f} | "
                     f"{m['surveyed_clearance_error_rms_m']:.2f} | {m['surveyed_clearance_error_max_m']:.2f} | "
                     f"{m['within_1m_dem_share']:.1%} | {m['within_2m_dem_share']:.1%} | "
                     f"{m['within_2m_h_r_share']:.1%} | {m.get('out_of_tolerance_m', math.nan):.0f} | "
                     f"{m.get('optimum_out_of_tolerance_m', math.nan):.0f} | "
                     f"{m['min_clearance_m']:.1f} | {m.get('solver_failures', 0)} | {m['solve_time_p99_ms']:.2f} |")
    lines.append(f"| total | | {t['surveyed_length_m']:.0f} | | {t['surveyed_clearance_error_rms_m']:.2f} | "
                 f"{t['surveyed_clearance_error_max_m']:.2f} | {t['within_1m_dem_share']:.1%} | "
                 f"{t['within_2m_dem_share']:.1%} | {t['within_2m_h_r_share']:.1%} | "
                 f"{t.get('out_of_tolerance_m', math.nan):.0f} | {t.get('optimum_out_of_tolerance_m', math.nan):.0f} | "
                 f"{t['min_clearance_m']:.1f} | | |")
    if report["turns"]:
        lines += ["", "| turn after leg | gap m | duration s | altitude m | highest DEM m | clearance m |",
                  "|---|---|---|---|---|---|"]
        for tr in report["turns"]:
            lines.append(f"| {tr['after_leg'] + 1} | {tr['gap_m']:.0f} | {tr['duration_s']:.1f} | "
                         f"{tr['altitude_m']:.1f} | "
                         f"{tr['max_dem_m']:.1f} | {tr['clearance_m']:.1f} |")
    if "heading_choice" in report:
        lines += ["", heading_markdown(report["heading_choice"])]
    return "\n".join(lines) + "\n"


def heading_markdown(choice: dict) -> str:
    """The candidates of --choose-heading as a table (shares of the surveyed length)."""
    lines = [f"Line heading {choice['chosen_heading_deg']:g} deg chosen by the flyability verdict "
             f"({choice['rule']}):", "",
             "| heading deg | legs | surveyed m | flyable | flyable or marginal | unflyable | chosen |",
             "|---|---|---|---|---|---|---|"]
    for c in choice["candidates"]:
        if c["skipped"]:
            lines.append(f"| {c['heading_deg']:g} | skipped: {c['skipped']} | | | | | |")
            continue
        lines.append(f"| {c['heading_deg']:g} | {c['legs']} | {c['surveyed_length_m']:.0f} | "
                     f"{c['flyable_share']:.0%} | {c['flyable_or_marginal_share']:.0%} | {c['unflyable_share']:.0%} | "
                     f"{'yes' if c['chosen'] else ''} |")
    return "\n".join(lines)


def _verdicts(config, fits, plan, sized, choice) -> list:
    """[(name, Verdict)] of the sized legs: those --choose-heading judged on the same fit are reused."""
    from .preflight import path_verdicts

    names = [f"leg {i + 1}" for i in range(len(fits))]
    same = [choice is not None and a.surveyed_from_m == b.surveyed_from_m for a, b in zip(plan.legs, sized.legs)]
    todo = [i for i in range(len(fits)) if not same[i]]
    judged = dict(zip(todo, (v for _n, v in path_verdicts(config, [fits[i] for i in todo], [names[i] for i in todo]))))
    return [(names[i], choice.best.verdicts[i] if same[i] else judged[i]) for i in range(len(fits))]


def prepare(args, survey_path: Path, config, dem):
    """(plan sized, fits, verdicts, heading choice, plan coverage) before flight, the plan files written and
    the summary printed (app/survey_outputs.py)."""
    from ..core.mission.gis_export import write_flight_files
    from ..core.mission.lead_in import size_lead_ins
    from ..core.mission.plan_summary import plan_coverage
    from .preflight import choose_plan
    from .progress import console
    from .survey_outputs import gap_lines, plan_outputs, plan_table

    plan = load_plan(survey_path, dem, config, args.layer, args.feature)
    choice = None
    if args.choose_heading:  # before the plan is written: the chosen heading's plan is the plan
        choice = choose_plan(plan, dem, survey_config(plan, config), args.headings, "survey", args.quiet)
        plan = choice.best.plan
    config = survey_config(plan, config)

    def on_leg(k, f):
        if not args.quiet and len(f.tried_m) > 1:
            tried = ", ".join(f"{a:g} m: {b:.0f} m" for a, b in f.tried_m)
            console(f"[survey] leg {k + 1}: lead-in {f.lead_in_m:g} m (the optimum's out-of-tolerance start at the "
                    f"area's edge with lead-in {tried})")

    sized, forecasts = size_lead_ins(plan, dem, config, on_leg)
    fits = [f.fit for f in forecasts]
    verdicts = _verdicts(config, fits, plan, sized, choice)
    coverage = plan_coverage(sized)
    doc = plan_outputs(args.out, sized, forecasts, [v for _n, v in verdicts], coverage, dem)
    written = write_flight_files(args.out, "survey_plan", flight_geometry(sized, dem, (), dem.vertical_datum), dem)
    print(f"[survey] {len(sized.legs)} legs planned over {survey_path} (line heading "
          f"{sized.survey.line_heading_deg:.1f} deg, spacing {sized.survey.line_spacing_m:g} m, swath "
          f"{sized.survey.swath_m:g} m); plan in {', '.join(str(w) for w in written)}, "
          f"{Path(args.out) / 'survey_plan.md'}, {Path(args.out) / 'survey_plan_map.png'}", flush=True)
    for line in plan_table(doc) + gap_lines(coverage, sized, dem):
        print(f"[survey] {line}", flush=True)
    return sized, fits, verdicts, choice, coverage


def main(argv=None) -> int:
    from . import launcher

    args = parse_args(sys.argv[1:] if argv is None else argv)
    return launcher.with_view(args, "survey", lambda view: _survey(args, view))


def _survey(args, view) -> int:
    from ..core.mission.area_file import GisError
    from ..core.mission.survey import SurveyError
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError, load_terrain_dem
    from . import launcher, mission_export
    from .preflight import check_node_files, refused, warn_speed_limit

    cfg_dir = (args.config_dir or config_dir()).resolve()
    survey_path = args.survey or cfg_dir / DEFAULT_SURVEY
    try:
        files = [cfg_dir / "vehicle.yaml"] + [cfg_dir / f"{n}.yaml" for n, _m, _e in launcher.PROCESSES
                                              if (cfg_dir / f"{n}.yaml").exists()] + list(args.params_file)
        config = load_config(files)
        check_node_files([n for n, _m, _e in launcher.PROCESSES], files)
        dem, _datum = load_terrain_dem(config.terrain, config.base_dir)  # in the vehicle's vertical datum
        plan, fits, verdicts, choice, coverage = prepare(args, survey_path, config, dem)
        if args.export_mission:  # the legs and the optimum's profile as an autopilot mission (app/mission_export.py)
            mission_export.export_for_survey(args, plan, dem, survey_config(plan, config))
        common, per_node = survey_parameters(plan, config)
        config = survey_config(plan, config)
    except (ConfigError, DemError, SurveyError, TerrainError, GisError) as exc:
        print(f"tfnmpc survey: error: {exc}", file=sys.stderr)
        return 2
    if not coverage.complete and not args.allow_gaps:
        print(f"[survey] REFUSED: the plan leaves {coverage.uncovered_m2:.0f} m2 of the area outside every swath "
              "(above; a smaller line_spacing_m or a wider swath_m covers it, --allow-gaps flies it anyway)",
              flush=True)
        return 1
    if args.plan_only:
        for name, v in verdicts:
            print(f"[survey] verdict: {v.line(name)}", flush=True)
        return 0
    if refused(verdicts, "survey", args.fly_unflyable):
        return 1
    warn_speed_limit(config, plan.survey.speed_mps, "the survey's speed_mps", "survey")
    bag, recorder = None, []
    if not args.no_record:
        bag = (args.bag_dir / time.strftime("survey_%Y%m%d-%H%M%S.mcap")).resolve()
        bag.parent.mkdir(parents=True, exist_ok=True)
        recorder = [("recorder", "tfnmpc_ros.bag.recorder", ["-p", f"output:={bag}"])]
    processes = recorder + launcher.PROCESSES
    start_utc_s = time.time()

    def on_monitor(node) -> bool:
        from .survey_driver import leg_tracks
        from .survey_outputs import theta_hold_rad

        tracks = leg_tracks(node.collector, node.leg_starts, len(plan.legs), node.modes, node.pitch)
        report, why = write_report(args.out, plan, fits, tracks, config, dem, choice, theta_hold_rad(config),
                                   start_utc_s, args.quiet)
        print((Path(args.out) / "survey_report.md").read_text() if report else "", flush=True)
        if why:
            print(f"[survey] FAILED: {why}", flush=True)
        print(f"[survey] report in {args.out}" + (f", bag {bag}" if bag else ""), flush=True)
        return not why

    with tempfile.TemporaryDirectory(prefix="tfnmpc_survey_") as tmp:
        overrides = Path(tmp) / "survey_overrides.yaml"
        overrides.write_text(yaml.safe_dump(launcher.overrides_document(args, processes, common, per_node)))
        commands = launcher.build_commands(args, processes, cfg_dir, overrides)
        rc = launcher._run(args, commands, config, view, report_metrics=False,
                           monitor_factory=make_driver(plan, fits, config), on_monitor=on_monitor)
    return rc


if __name__ == "__main__":
    from tfnmpc_ros.app import launcher as _launcher

    _launcher.OWNS_PROCESS = True
    raise SystemExit(main())
