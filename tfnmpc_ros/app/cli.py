"""`tfnmpc`: the guidance stack without ROS, plus the ROS mission launcher.

  tfnmpc fit     DEM + path -> terrain profile JSON (L, coefficients, samples, residuals, fit quality, the
                 vertical datum of the model: `vertical_datum` and `datum`, core/terrain/datum.py)
  tfnmpc solve   one NMPC step for a state and a profile JSON -> JSON (u0, thrusts, prediction, status)
  tfnmpc run     closed loop over the path -> CSV + metrics (+ figures)
  tfnmpc optimum the whole flight as one NLP, terrain known in advance (the yardstick) -> as `run`
  tfnmpc campaign  paths x wind/noise seeds x settings (campaign YAML, or K random paths x designs),
                 local processes or a Dask scheduler -> Parquet + CSV + summary + plots
  tfnmpc truth-table  both designs x both input constraints x (point mass, truth, truth in wind) on the
                 default and ridge paths + the whole-path optimum -> markdown table, JSON, figures
  tfnmpc mission the ROS 2 system as separate processes (see app/launcher.py)
  tfnmpc survey  a survey area's lawnmower legs flown through the ROS nodes -> report + map (app/survey_mission.py)
  tfnmpc mavlink the guidance on an autopilot's MAVLink link, or on the loopback MAVLink vehicle
                 (app/mavlink_mission.py)
  tfnmpc report  a recorded bag -> figures + metrics (bag/report.py)
  tfnmpc replay-check  a recorded bag through a fresh guidance; max command difference (bag/replay_check.py)
  tfnmpc play / record / recover   bag player, recorder, recovery of a killed recording (bag/)

Every command takes `--params FILE` (repeatable; ROS params-file YAML, e.g. config/*.yaml) and exits 2
with a one-line message naming the file/field/value on bad input. Long work (run, optimum, mission,
survey, campaign, truth-table) shows its progress on stderr (app/progress.py); `--quiet` turns it off.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

from ..core.mission.closed_loop import TICK_BUDGETS
from ..core.params import Config, ConfigError, load_config

CSV_COLUMNS = ["t_s", "p_x_m", "h_m", "V_T_mps", "gamma_rad", "h_r_m", "h_dem_m", "u1_n", "u2_n",
               "T_R_n", "T_F_n", "solve_time_ms", "iterations", "status"]
# Appended when the truth model flies (sim.model = longitudinal): its extra states at each tick
# (core/vehicle/longitudinal.py EXTRA_NAMES), the thrusts being the rotors' actual (lagged, saturated) values.
TRUTH_COLUMNS = ["theta_rad", "q_radps", "delta_e_rad", "T_R_actual_n", "T_F_actual_n", "alpha_rad",
                 "wind_x_mps", "wind_h_mps"]


def _config(args) -> Config:
    cfg = load_config(args.params or [])
    terrain = {}
    if getattr(args, "dem", None):
        terrain["dem_file"] = str(Path(args.dem).resolve())
    if getattr(args, "waypoints", None):
        terrain["waypoints"] = tuple(args.waypoints)
    if getattr(args, "samples", None) is not None:
        terrain["num_samples"] = args.samples
    if getattr(args, "order", None) is not None:
        terrain["order"] = args.order
    if getattr(args, "model", None):
        import dataclasses

        cfg = cfg.replace(sim=dataclasses.replace(cfg.sim, model=args.model))
    if terrain:
        import dataclasses

        try:
            cfg = cfg.replace(terrain=dataclasses.replace(cfg.terrain, **terrain))
        except ConfigError as exc:
            raise ConfigError(f"command line: {exc}") from None
    return cfg


def _fit(cfg: Config):
    from ..core.terrain.profile import fit_from_params

    return fit_from_params(cfg.terrain, cfg.base_dir)


def _floor(cfg: Config, fit):
    """Clearance floor of the fitted path (floor.py)."""
    from ..core.terrain.floor import floor_for_fit

    return floor_for_fit(fit, cfg.terrain)


def _write_json(obj, out: str | None) -> None:
    text = json.dumps(obj, indent=2)
    if out:
        Path(out).write_text(text + "\n")
    else:
        print(text)


def cmd_fit(args) -> int:
    from ..core.terrain.profile import fit_terrain, load_terrain_dem

    cfg = _config(args)
    tp = cfg.terrain
    dem, plan = load_terrain_dem(tp, cfg.base_dir)
    fit = fit_terrain(dem, tp.waypoint_array(), tp.num_samples, tp.order, tp.check_spacing_m)
    doc = fit.to_dict()
    doc["datum"] = plan.as_dict()  # which vertical datum the model is in, and where the DEM's came from
    doc["clearance_m"] = cfg.guidance.clearance_m
    floor = _floor(cfg, fit)
    doc["floor"] = {"spacing_m": floor.spacing_m, "corridor_m": floor.corridor_m,
                    "values": [float(v) for v in floor.values]}
    _write_json(doc, args.output)
    return 0


class _Profile:
    """Terrain model read back from `tfnmpc fit` JSON."""

    def __init__(self, path: str):
        try:
            doc = json.loads(Path(path).read_text())
        except OSError as exc:
            raise ConfigError(f"{path}: cannot read profile: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{path}: not valid JSON: {exc}") from None
        for key in ("length_m", "coefficients"):
            if key not in doc:
                raise ConfigError(f"{path}: profile has no field {key!r} (write it with `tfnmpc fit`)")
        self.length_m = float(doc["length_m"])
        self.coefficients = np.asarray(doc["coefficients"], dtype=float)
        if self.coefficients.ndim != 1 or self.coefficients.size == 0:
            raise ConfigError(f"{path}: field 'coefficients' must be a non-empty list of numbers")
        self.clearance_m = doc.get("clearance_m")
        self.floor = None
        if "floor" in doc:
            from ..core.terrain.floor import FloorProfile

            try:
                f = doc["floor"]
                self.floor = FloorProfile(spacing_m=float(f["spacing_m"]), values=np.asarray(f["values"], float),
                                          length_m=self.length_m, corridor_m=float(f.get("corridor_m", 0.0)))
            except (KeyError, TypeError, ValueError) as exc:
                raise ConfigError(f"{path}: field 'floor' is malformed: {exc}") from None


def cmd_solve(args) -> int:
    from ..core.guidance.ocp import GuidanceOCP
    from ..core.guidance.plan import path_plan
    from ..core.terrain.profile import TerrainModel
    from ..core.vehicle.point_mass import STATE_NAMES, thrusts

    cfg = _config(args)
    profile = _Profile(args.profile)
    ocp = GuidanceOCP(cfg.vehicle, cfg.guidance, cfg.aero, cfg.truth.pitch_offset_rad)
    terrain = TerrainModel(length_m=profile.length_m, coefficients=profile.coefficients)
    # the path plan of the profile, as the guidance node makes it (core/guidance/plan.py)
    plan = (path_plan(cfg, terrain, profile.floor) if cfg.guidance.plan_enabled
            and (profile.floor is not None or not cfg.guidance.floor_enabled) else None)
    sol = ocp.solve(np.array(args.state, dtype=float), profile, floor=profile.floor, plan=plan)
    thrust = (ocp.limits.thrusts(sol.X[0], sol.u0) if ocp.limits is not None
              else thrusts(sol.u0, cfg.vehicle).tolist())
    _write_json({
        "state": dict(zip(STATE_NAMES, map(float, sol.X[0]))),
        "u0": sol.u0.tolist(),
        "thrust_n": dict(zip(("T_R", "T_F"), map(float, thrust))),
        "U": sol.U.tolist(),
        "X": sol.X.tolist(),
        "h_r": sol.h_r.tolist(),
        "h_min_along": [v if np.isfinite(v) else None for v in sol.h_min_along.tolist()],
        "floor_slack_max_m": sol.floor_slack_max_m,
        "cost": sol.cost,
        "status": sol.status,
        "success": sol.success,
        "iterations": sol.iterations,
        "solve_time_s": sol.solve_time_s,
    }, args.output)
    return 0 if sol.success else 1


def run_columns(log, fit, cfg):
    """Per-tick arrays of a RunLog: h_r, true DEM elevation, the thrusts the guidance commanded
    (RunLog.thrust_n: eq 24-25 of u, or with exact constraints and the envelope model the exact thrusts
    at the state the guidance flew the command from; a log without them, e.g. the whole-path optimum's,
    gets those at its logged states)."""
    from ..core.guidance.transcription import reference_altitude
    from ..core.terrain.profile import dem_elevation_along
    from ..core.vehicle.exact_limits import command_limits, commanded_thrusts

    p_x = log.x[:, 0]
    h_r = reference_altitude(p_x, fit.model.length_m, cfg.guidance.clearance_m, fit.model.coefficients)
    thrust = getattr(log, "thrust_n", None)
    if thrust is None or len(thrust) != len(log.u):
        limits = command_limits(cfg.vehicle, cfg.guidance, cfg.aero, cfg.truth.pitch_offset_rad)
        pitch = getattr(log, "pitch_offset_rad", None)
        thrust = commanded_thrusts(cfg.vehicle, limits, log.x[:len(log.u)], log.u,
                                   0.0 if pitch is None or len(pitch) != len(log.u) else pitch)
    return h_r, dem_elevation_along(fit, p_x), np.asarray(thrust, dtype=float).reshape(-1, 2)


def write_run_csv(path: Path, log, h_r, h_dem, thrust) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        extra = getattr(log, "extra", None)
        w.writerow(CSV_COLUMNS + (TRUTH_COLUMNS if extra is not None else []))
        for k in range(len(log.t)):
            row = [f"{log.t[k]:.3f}", *(repr(float(v)) for v in log.x[k]), repr(float(h_r[k])),
                   repr(float(h_dem[k]))]
            if k < len(log.u):
                row += [repr(float(log.u[k, 0])), repr(float(log.u[k, 1])), repr(float(thrust[k, 0])),
                        repr(float(thrust[k, 1])), f"{log.solve_time_s[k] * 1e3:.3f}", str(log.iterations[k]),
                        log.status[k]]
            else:
                row += [""] * 7
            if extra is not None:
                row += [repr(float(v)) for v in extra[k]]
            w.writerow(row)


def _terrain_banner(fit, cfg) -> None:
    print(f"terrain: L = {fit.model.length_m:.1f} m, M = {len(fit.sample_p_x_m)}, "
          f"n = {len(fit.model.coefficients) - 1}, rank {fit.rank}, dense residual RMS "
          f"{fit.rms_error_m:.2f} m / max {fit.max_error_m:.2f} m; guidance: N = {cfg.guidance.horizon_steps}, "
          f"preview {cfg.guidance.preview_s:.1f} s, floor "
          f"{'h_min = %.1f m' % cfg.guidance.min_clearance_m if cfg.guidance.floor_enabled else 'off'}",
          flush=True)


def write_outputs(out: Path, log, fit, cfg, what: str, figures: bool, extra: dict | None = None,
                  flight=None, ground=None) -> int:
    """run.csv, metrics.json, printed metrics (+ figures) of a RunLog; the exit code of the run.

    `ground` (the true ground, with truth.ground_*) is what clearance and sensor height are measured against;
    `flight` (core/mission/ground_run.py GroundFlight) adds range.csv, the estimator's counts and fig_ground.
    1 if the run failed (core/mission/outcome.py: the end not reached, below the terrain or h_min, a
    commanded input beyond its bound, V_T beyond the tolerance of its soft limits).
    """
    from ..core.mission.metrics import format_metrics, metrics_for_run, truth_metrics

    h_r, h_dem, thrust = run_columns(log, fit, cfg)
    write_run_csv(out / "run.csv", log, h_r, h_dem, thrust)
    metrics = {**metrics_for_run(log, fit, cfg, ground), **(extra or {})}
    if flight is not None:
        metrics.update(_ground_outputs(out, flight, fit, cfg, ground, figures and what == "closed-loop"))
    if getattr(log, "extra", None) is not None:
        metrics.update(truth_metrics(log, cfg))
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    print(f"{what} metrics ({cfg.sim.model} model):")
    print(format_metrics(metrics))
    if getattr(log, "extra", None) is not None:
        print(f"  theta deviation max {metrics['theta_deviation_max_deg']:.3f} deg; rotor thrust on a "
              f"limit {100 * metrics['thrust_saturated_fraction']:.1f} % of the ticks")
    if figures:
        from ..plots.figures import run_figures

        for p in run_figures(out, fit, log.x[:, 0], log.x[:, 1], log.x[:, 2], log.u, h_r, h_dem, cfg):
            print(f"figure: {p}")
    print(f"wrote {out / 'run.csv'} and {out / 'metrics.json'}")
    from ..core.mission.outcome import print_verdict

    return print_verdict(metrics, cfg)


def _ground_outputs(out: Path, flight, fit, cfg, ground, figure: bool) -> dict:
    """range.csv (every reading) and fig_ground.png of a flight over the true ground; the estimator's counts."""
    if len(flight.readings):
        path = out / "range.csv"
        with open(path, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["t_s", "p_x_m", "h_m", "beam", "range_m"])
            for t, p, h, beam, r in flight.readings:
                w.writerow([f"{t:.3f}", repr(float(p)), repr(float(h)), int(beam), repr(float(r))])
    if figure:
        from ..core.terrain.profile import dem_elevation_along
        from ..plots.figures import fig_ground

        p_x = flight.log.x[:, 0]
        est = flight.estimates[:, [1, 4, 3]] if len(flight.estimates) else None
        h_g = ground.at(p_x) if ground is not None else dem_elevation_along(fit, p_x)
        made = fig_ground(out / "fig_ground.png", p_x, dem_elevation_along(fit, p_x), h_g, flight.log.x[:, 1],
                          cfg.guidance.clearance_m, est)
        print(f"figure: {made}")
    return {k: v for k, v in flight.counters.items() if isinstance(v, (int, bool)) and not k.endswith("stamp_ns")}


def cmd_run(args) -> int:
    from ..core.guidance.trajectory import initial_guidance_state
    from ..core.mission.ground_run import fly_over_ground, run_ground
    from .progress import Progress

    cfg = _config(args)
    fit = _fit(cfg)
    _terrain_banner(fit, cfg)
    ground = run_ground(fit, cfg)
    p_x0 = float(initial_guidance_state(cfg, fit.model)[0])
    with Progress("run", fit.model.length_m - p_x0, "m", enabled=not args.quiet) as progress:
        flight = fly_over_ground(cfg, fit, _floor(cfg, fit), ground.at, tick_budget=args.tick_budget,
                                 on_step=lambda t, x: progress.update(float(x[0]) - p_x0, sim_s=t))
    return write_outputs(Path(args.out), flight.log, fit, cfg, "closed-loop", not args.no_figures,
                         flight=flight if flight.sensed else None, ground=ground if cfg.truth.ground_model else None)


def cmd_optimum(args) -> int:
    from ..core.guidance.optimum import whole_path_optimum
    from .progress import Progress

    cfg = _config(args)
    fit = _fit(cfg)
    _terrain_banner(fit, cfg)
    # One IPOPT solve: its iterations and objective are what can be shown; how many it will take is
    # not known in advance (at most max_iter), so there is no ETA. A line every 10 iterations.
    with Progress("optimum", None, "IPOPT iterations", enabled=not args.quiet, step=10) as progress:
        log, solve_time_s = whole_path_optimum(
            cfg, fit.model, _floor(cfg, fit) if cfg.guidance.floor_enabled else None,
            on_iteration=lambda k, f: progress.update(k, extra=f"objective {f:.6g}"))
    print(f"whole-path NLP: {log.status[0] if log.status else 'empty'}, {len(log.u)} steps, "
          f"{solve_time_s:.1f} s", flush=True)
    rc = write_outputs(Path(args.out), log, fit, cfg, "whole-path optimum", not args.no_figures,
                       extra={"optimum_solve_time_s": solve_time_s})
    return rc if bool(log.success.all()) else 1


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="tfnmpc", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)

    def common(p, terrain=True, quiet=False):
        p.add_argument("--params", action="append", metavar="FILE",
                       help="ROS params-file YAML overriding the defaults (repeatable)")
        if quiet:
            p.add_argument("--quiet", action="store_true", help="no progress display")
        if terrain:
            p.add_argument("--dem", help="DEM file (.tif/.tiff, .asc, .npz); default: bundled DEM")
            p.add_argument("--waypoints", type=float, nargs="+", metavar="V",
                           help="path as x0 y0 x1 y1 ... in the DEM's coordinates")
            p.add_argument("--samples", type=int, help="number of fit samples M")
            p.add_argument("--order", type=int, help="cosine-series order n")

    p = sub.add_parser("fit", help="fit the terrain model along a path, print JSON")
    common(p)
    p.add_argument("-o", "--output", help="write JSON here instead of stdout")
    p.set_defaults(func=cmd_fit)

    p = sub.add_parser("solve", help="solve one NMPC step, print JSON")
    common(p, terrain=False)
    p.add_argument("--profile", required=True, help="profile JSON written by `tfnmpc fit`")
    p.add_argument("--state", type=float, nargs=4, required=True, metavar=("P_X", "H", "V_T", "GAMMA"),
                   help="state [m, m, m/s, rad]")
    p.add_argument("-o", "--output", help="write JSON here instead of stdout")
    p.set_defaults(func=cmd_solve)

    p = sub.add_parser("run", help="closed loop to the end of the path: CSV, metrics, figures")
    common(p, quiet=True)
    p.add_argument("--out", default="out/run", help="output folder (default out/run)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--model", choices=("point_mass", "longitudinal"),
                   help="vehicle model flown (overrides sim.model; default point_mass)")
    p.add_argument("--tick-budget", choices=TICK_BUDGETS, default="off",
                   help="bound each solve by guidance.tick_budget_s as the node does: emulated (on the calibrated "
                        "work clock, reproducible) or wall (this machine's wall clock); default off")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("optimum", help="the whole flight as one NLP (terrain known): CSV, metrics, figures")
    common(p, quiet=True)
    p.add_argument("--out", default="out/optimum", help="output folder (default out/optimum)")
    p.add_argument("--no-figures", action="store_true")
    p.set_defaults(func=cmd_optimum)

    for name, what in PASS_THROUGH.items():
        sub.add_parser(name, help=f"{what[1]} (options: tfnmpc {name} --help)", add_help=False)
    return ap


# Subcommands whose own parsers take the rest of the command line: name -> (module, help). The ROS
# executables (in FULL_ARGV) take a full argv, program name first, as rclpy does.
PASS_THROUGH = {
    "mission": ("tfnmpc_ros.app.launcher", "run the ROS 2 system as separate processes"),
    "survey": ("tfnmpc_ros.app.survey_mission", "fly a survey's lawnmower legs through the ROS nodes -> report + map"),
    "mavlink": ("tfnmpc_ros.app.mavlink_mission", "the guidance on an autopilot's MAVLink link (ArduPilot, PX4), or "
                "with --loopback on the MAVLink vehicle (docs/autopilots.md)"),
    "campaign": ("tfnmpc_ros.app.campaign.runner", "paths x seeds x settings from a campaign YAML (or random paths x "
                 "designs), local or on Dask: Parquet, CSV, summary, plots"),
    "truth-table": ("tfnmpc_ros.app.truth_table", "both designs x (paper, exact) constraints x (point mass, truth, "
                    "truth in wind) on the default and ridge paths, in parallel: the results table "
                    "(docs/truth-model.md) + figures"),
    "check": ("tfnmpc_ros.app.check", "the flyability verdict of the path or of every survey leg, before "
              "flight (docs/envelope.md)"),
    "report": ("tfnmpc_ros.bag.report", "figures and metrics from a bag"),
    "replay-check": ("tfnmpc_ros.bag.replay_check", "re-run a bag's states through a fresh guidance"),
    "play": ("tfnmpc_ros.bag.player", "republish a bag on live topics with its timing"),
    "record": ("tfnmpc_ros.bag.recorder", "record topics to an MCAP bag (ROS arguments: --ros-args -p ...)"),
    "recover": ("tfnmpc_ros.bag.recover", "make a bag cut short by SIGKILL indexed and readable again"),
}
FULL_ARGV = ("play", "record")


def main(argv: list[str] | None = None) -> int:
    if argv is None:  # the command line: the process is ours (a hung teardown may end it, app/launcher.py)
        from . import launcher

        launcher.OWNS_PROCESS = True
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in PASS_THROUGH:
        import importlib

        rest = argv if argv[0] in FULL_ARGV else argv[1:]
        return importlib.import_module(PASS_THROUGH[argv[0]][0]).main(rest)
    args = build_parser().parse_args(argv)
    from ..core.guidance.ocp import GuidanceError

    try:
        return args.func(args)
    except (ConfigError, GuidanceError, *_input_errors()) as exc:
        print(f"tfnmpc {args.cmd}: error: {exc}", file=sys.stderr)
        return 2


def _input_errors() -> tuple:
    from ..core.terrain.dem import DemError
    from ..core.terrain.profile import TerrainError

    return (DemError, TerrainError)


if __name__ == "__main__":
    sys.exit(main())
