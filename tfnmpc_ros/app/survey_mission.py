"""`tfnmpc survey`: fly a survey's lawnmower legs through the ROS nodes, then report per leg and in total.

  tfnmpc survey [--survey config/survey_field.yaml | AREA.geojson|.kml|.gpkg [--layer L] [--feature F]]
                [--choose-heading [--headings DEG,...]] [--fly-unflyable]
                [--plan-only] [--mode accelerated|realtime] [--params-file F]...
                [--out out/survey] [--bag-dir bags] [--no-record] [--timeout S] [--domain-id D]
                [--live [--live-port P]] [--quiet]

--survey takes a survey YAML or an area file directly (GeoJSON, KML, GeoPackage; core/mission/area_file.py):
the area is then surveyed with the documented defaults of core/mission/survey.py (`survey_for_area`: lines
along its long axis, 100 m apart) and h_c, h_min and speed from the params files. --plan-only writes the
planned legs and turns (survey_plan.{geojson,kml,gpx}) and stops before any node starts.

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

Output in --out: survey_report.json (per-leg and total metrics, turns), survey_report.md (the same as
tables), survey_ticks.csv (one row per guidance tick: leg, t_s, p_x_m, h_m, V_T_mps, gamma_rad,
h_r_m, h_dem_m, clearance_error_m, east_m, north_m, u1_n, u2_n, solve_time_ms), survey_map.png
(core/mission/survey_metrics.py has the definitions), survey_flight.{geojson,kml,gpx} (the planned legs,
the flown track with its clearance error, the turns; lon/lat WGS 84, core/mission/gis_export.py),
survey_plan.{geojson,kml,gpx} (the plan alone), and the bag under --bag-dir. Exit code 0 when every leg
was flown to its end and no leg or turn went below h_min (core/survey_metrics.survey_failure), 1
otherwise, 2 for a bad survey or configuration, 130 when interrupted.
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
    from . import launcher
    from .preflight import add_heading_arguments, add_verdict_argument

    p = argparse.ArgumentParser(prog="tfnmpc survey", description=__doc__.splitlines()[0])
    p.add_argument("--survey", type=Path, default=None,
                   help=f"survey YAML, or an area file (.geojson, .kml, .gpkg) (default config/{DEFAULT_SURVEY})")
    p.add_argument("--layer", default=None, help="layer of the area file holding the polygon (name or index)")
    p.add_argument("--feature", default=None, help="the polygon's feature in the area file (name or index)")
    p.add_argument("--plan-only", action="store_true",
                   help="write the planned legs and turns (survey_plan.geojson/.kml/.gpx) and stop")
    p.add_argument("--mode", choices=("accelerated", "realtime"), default="accelerated")
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID for all nodes (0..101)")
    p.add_argument("--config-dir", type=Path, default=None, help="directory of vehicle.yaml and <node>.yaml")
    p.add_argument("--params-file", action="append", default=[], type=Path,
                   help="extra ROS params file for every node (repeatable)")
    p.add_argument("--timeout", type=float, default=3600.0, help="wall-clock limit (s)")
    p.add_argument("--bag-dir", type=Path, default=Path("bags"), help="folder for the bag (default bags/)")
    p.add_argument("--no-record", action="store_true", help="do not record a bag")
    p.add_argument("--out", type=Path, default=Path("out/survey"), help="report folder (default out/survey)")
    launcher.add_view_arguments(p)
    add_verdict_argument(p)
    add_heading_arguments(p)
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
    from ..core.mission.survey_metrics import turn_arc

    out = []
    for leg, nxt in zip(plan.legs, plan.legs[1:]):
        d = np.diff(np.asarray(leg.vertices_m, dtype=float), axis=0)[-1]
        gx, gy, _gap = turn_arc(plan.frame, leg.waypoints[-1], nxt.waypoints[0], d / np.linalg.norm(d), spacing_m=10.0)
        out.append(np.column_stack([gx[:, 0], gy[:, 0]]))
    return out


def flight_geometry(plan, dem, track=(), datum: str = ""):
    from ..core.mission.gis_export import FlightGeometry

    return FlightGeometry(legs=[leg.waypoints for leg in plan.legs],
                          surveyed_from_m=[leg.surveyed_from_m for leg in plan.legs], track=list(track),
                          turns=planned_turns(plan), vertical_datum=datum, name=str(plan.survey.source))


def write_report(out_dir: Path, plan, fits, tracks, config, dem, heading_choice=None) -> tuple[dict, str]:
    """survey_report.{json,md}, survey_ticks.csv, survey_map.png; returns (report, failure reason).
    `heading_choice` (core/mission/heading.HeadingChoice, --choose-heading) adds its candidates."""
    from ..core.guidance.transcription import reference_altitude
    from ..core.mission.gis_export import TrackPiece, write_flight_files
    from ..core.mission.survey_metrics import (
        leg_metrics,
        survey_failure,
        survey_totals,
        turn_arc,
        turn_clearance,
    )
    from ..core.terrain.ground import ground_profiles
    from ..core.terrain.profile import dem_elevation_along
    from ..plots.figures import fig_survey_map

    out_dir.mkdir(parents=True, exist_ok=True)
    s, h_c = plan.survey, plan.survey.clearance_m
    legs, turns, map_legs, turn_paths, rows, pieces = [], [], [], [], [], []
    # the ground the sim flew over: the true ground of truth.ground_* (the DEM without a ground model)
    grounds = ground_profiles(fits[0].dem, config, [f.path for f in fits]) if config.truth.ground_model else None
    for k, (leg, fit, track) in enumerate(zip(plan.legs, fits, tracks)):
        if track is None:
            break
        p_x = track.x[:, 0]
        h_ground = None if grounds is None else grounds[k].at(p_x)
        m = leg_metrics(track, fit, leg.surveyed_from_m, h_c, config, h_ground)
        legs.append(dict(m, leg=k))
        pts = fit.path.point_at(np.clip(p_x, 0.0, fit.model.length_m))
        h_dem = dem_elevation_along(fit, p_x) if h_ground is None else h_ground
        err = track.x[:, 1] - h_dem - h_c
        map_legs.append((pts, err, str(k + 1)))
        pieces.append(TrackPiece(leg=k, points=pts, clearance_error_m=err, altitude_m=track.x[:, 1]))
        en = np.column_stack(plan.frame.forward(pts[:, 0], pts[:, 1]))
        h_r = reference_altitude(p_x, fit.model.length_m, h_c, fit.model.coefficients)
        for i in range(len(p_x)):
            u = track.u[i] if i < len(track.u) else (math.nan, math.nan)
            st = track.solve_time_s[i] * 1e3 if i < len(track.solve_time_s) else math.nan
            rows.append([k, track.t_s[i], *track.x[i], h_r[i], h_dem[i], err[i], en[i, 0], en[i, 1], u[0], u[1], st])
        if k + 1 < len(tracks) and tracks[k + 1] is not None:
            nxt = plan.legs[k + 1]
            d = np.diff(np.asarray(leg.vertices_m, dtype=float), axis=0)[-1]
            t = turn_clearance(dem, plan.frame, leg.waypoints[-1], nxt.waypoints[0], d / np.linalg.norm(d),
                               float(tracks[k + 1].x[0, 1]), config.terrain.floor_corridor_m)
            turns.append(dict(t, after_leg=k, altitude_m=float(tracks[k + 1].x[0, 1]),
                              duration_s=float(tracks[k + 1].t_s[0] - track.t_s[-1])))
            gx, gy, _gap = turn_arc(plan.frame, leg.waypoints[-1], nxt.waypoints[0], d / np.linalg.norm(d),
                                    spacing_m=10.0)
            turn_paths.append(np.column_stack([gx[:, 0], gy[:, 0]]))
    if not legs:
        return {}, "no leg was flown"
    totals = survey_totals(legs, turns)
    totals["legs"] = len(plan.legs)
    why = survey_failure(totals, legs, turns, config.guidance.min_clearance_m)
    report = {"survey": s.source, "legs_planned": len(plan.legs), "clearance_m": h_c,
              "min_clearance_m": config.guidance.min_clearance_m, "totals": totals, "legs": legs, "turns": turns,
              "passed": not why, "failure": why, "line_heading_deg": s.line_heading_deg}
    if heading_choice is not None:
        report["heading_choice"] = heading_choice.as_dict()
    (out_dir / "survey_report.json").write_text(json.dumps(report, indent=2, default=float))
    (out_dir / "survey_report.md").write_text(report_markdown(report))
    with open(out_dir / "survey_ticks.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["leg", "t_s", "p_x_m", "h_m", "V_T_mps", "gamma_rad", "h_r_m", "h_dem_m", "clearance_error_m",
                    "east_m", "north_m", "u1_n", "u2_n", "solve_time_ms"])
        w.writerows(rows)
    write_flight_files(out_dir, "survey_flight", flight_geometry(plan, dem, pieces, dem.vertical_datum), dem)
    fig_survey_map(out_dir / "survey_map.png", dem, plan.frame, s.area, map_legs, turn_paths,
                   title=f"Survey: {len(legs)} legs, h_c = {h_c:g} m; within +-1 m of h_c "
                         f"{totals['within_1m_dem_share']:.0%}, +-2 m {totals['within_2m_dem_share']:.0%}")
    return report, why


def report_markdown(report: dict) -> str:
    t = report["totals"]
    lines = [f"# Survey report: {report['survey']}", "",
             f"h_c = {report['clearance_m']:g} m, h_min = {report['min_clearance_m']:g} m; "
             f"{t['legs_completed']} of {report['legs_planned']} legs, "
             f"{t['surveyed_length_m'] / 1000:.2f} km surveyed, {t['flight_time_s']:.0f} s on the legs. Result: "
             + ("passed" if report["passed"] else f"FAILED: {report['failure']}"),
             "", "| leg | length m | surveyed m | clr err RMS m | max m | within ±1 m | ±2 m | ±2 m of h_r | "
             "min clearance m | failures | solve p99 ms |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for m in report["legs"]:
        lines.append(f"| {m['leg'] + 1} | {m['length_m']:.0f} | {m['surveyed_length_m']:.0f} | "
                     f"{m['surveyed_clearance_error_rms_m']:.2f} | {m['surveyed_clearance_error_max_m']:.2f} | "
                     f"{m['within_1m_dem_share']:.1%} | {m['within_2m_dem_share']:.1%} | "
                     f"{m['within_2m_h_r_share']:.1%} | "
                     f"{m['min_clearance_m']:.1f} | {m.get('solver_failures', 0)} | {m['solve_time_p99_ms']:.2f} |")
    lines.append(f"| total | | {t['surveyed_length_m']:.0f} | {t['surveyed_clearance_error_rms_m']:.2f} | "
                 f"{t['surveyed_clearance_error_max_m']:.2f} | {t['within_1m_dem_share']:.1%} | "
                 f"{t['within_2m_dem_share']:.1%} | {t['within_2m_h_r_share']:.1%} | {t['min_clearance_m']:.1f} | | |")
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


def _named(verdicts) -> list:
    return [(f"leg {i + 1}", v) for i, v in enumerate(verdicts)]


def main(argv=None) -> int:
    from ..core.mission.area_file import GisError
    from ..core.mission.gis_export import write_flight_files
    from ..core.mission.survey import SurveyError
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError, fit_terrain, load_terrain_dem
    from . import launcher
    from .preflight import choose_plan, path_verdicts, refused

    args = parse_args(sys.argv[1:] if argv is None else argv)
    cfg_dir = (args.config_dir or config_dir()).resolve()
    survey_path = args.survey or cfg_dir / DEFAULT_SURVEY
    try:
        files = [cfg_dir / "vehicle.yaml"] + [cfg_dir / f"{n}.yaml" for n, _m, _e in launcher.PROCESSES
                                              if (cfg_dir / f"{n}.yaml").exists()] + list(args.params_file)
        config = load_config(files)
        dem, _datum = load_terrain_dem(config.terrain, config.base_dir)  # in the vehicle's vertical datum
        plan = load_plan(survey_path, dem, config, args.layer, args.feature)
        choice = None
        if args.choose_heading:  # before the plan is written: the chosen heading's plan is the plan
            choice = choose_plan(plan, dem, survey_config(plan, config), args.headings, "survey", args.quiet)
            plan = choice.best.plan
        written = write_flight_files(args.out, "survey_plan", flight_geometry(plan, dem, (), dem.vertical_datum), dem)
        print(f"[survey] {len(plan.legs)} legs planned over {survey_path} (line heading "
              f"{plan.survey.line_heading_deg:.1f} deg, spacing {plan.survey.line_spacing_m:g} m); plan in "
              f"{', '.join(str(w) for w in written)}", flush=True)
        if args.plan_only:
            for name, v in _named(choice.best.verdicts if choice else ()):
                print(f"[survey] verdict: {v.line(name)}", flush=True)
            return 0
        common, per_node = survey_parameters(plan, config)
        config = survey_config(plan, config)
        if choice is not None:  # judged already, on the same fits
            fits, verdicts = list(choice.best.fits), _named(choice.best.verdicts)
        else:
            tp = config.terrain
            fits = [fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m) for leg in plan.legs]
            verdicts = path_verdicts(config, fits, [f"leg {i + 1}" for i in range(len(fits))])
    except (ConfigError, DemError, SurveyError, TerrainError, GisError) as exc:
        print(f"tfnmpc survey: error: {exc}", file=sys.stderr)
        return 2
    if refused(verdicts, "survey", args.fly_unflyable):
        return 1
    bag, recorder = None, []
    if not args.no_record:
        bag = (args.bag_dir / time.strftime("survey_%Y%m%d-%H%M%S.mcap")).resolve()
        bag.parent.mkdir(parents=True, exist_ok=True)
        recorder = [("recorder", "tfnmpc_ros.bag.recorder", ["-p", f"output:={bag}"])]
    processes = recorder + launcher.PROCESSES

    def on_monitor(node) -> bool:
        from .survey_driver import leg_tracks

        tracks = leg_tracks(node.collector, node.leg_starts, len(plan.legs), node.modes)
        report, why = write_report(args.out, plan, fits, tracks, config, dem, choice)
        print((Path(args.out) / "survey_report.md").read_text() if report else "", flush=True)
        if why:
            print(f"[survey] FAILED: {why}", flush=True)
        print(f"[survey] report in {args.out}" + (f", bag {bag}" if bag else ""), flush=True)
        return not why

    with tempfile.TemporaryDirectory(prefix="tfnmpc_survey_") as tmp:
        overrides = Path(tmp) / "survey_overrides.yaml"
        overrides.write_text(yaml.safe_dump(launcher.overrides_document(args, processes, common, per_node)))
        commands = launcher.build_commands(args, processes, cfg_dir, overrides)
        rc = launcher._run(args, commands, config, report_metrics=False,
                           monitor_factory=make_driver(plan, fits, config), on_monitor=on_monitor,
                           label="survey")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
