"""`tfnmpc truth-table`: both guidance designs, with the paper's and with the exact input constraints,
flown on the point-mass sim, the truth model and the truth model in wind, over the default path and
config/ridge_path.yaml, in parallel on the local cores; plus the whole-path optimum as the yardstick.

  tfnmpc truth-table [--jobs J] [--paths default ridge] [--sims ...] [--end-m M] [--out out/truth_table]

--end-m flies only the first M metres of each path (a quick check; no optimum rows then).

Runs (paths x sims x designs x constraints, 24 by default):
  sim          point_mass (eq 16-19) | truth (config/truth_model.yaml) |
               truth_windy (config/truth_model.yaml + config/truth_windy.yaml)
  design       paper (GuidanceParams.paper_design(), as config/paper.yaml) | terrain_safe (the default)
  constraints  paper (eq 26-27 box on u) | exact (guidance.input_constraints = exact)
Yardstick rows (sim "optimum"): the whole-path optimum (core/guidance/optimum.py) of the terrain-safe design on
each path with each constraint variant; with the exact constraints it is the best flight the truth
model's thrust can give (attitude held, still air).

Columns: RMS and max |h - h_r|; minimum clearance above the true DEM; minimum V_T (the V_min bound of
eq 28 is soft: below 22 m/s it is traded for clearance); max |theta - theta_hold|
(truth model only); the share of ticks with a rotor thrust on a limit (truth model: the rotors'
actual thrust within 1e-3 N of a limit; point mass and optimum: the guidance's own thrusts, eq 24-25
or the exact ones, within 1e-3 N); the share of ticks whose command asks for thrusts outside the
limits at the logged state (exact thrust map, by > 1e-6 N); solver failures; path completed.
Output: DIR/truth_table.md, DIR/truth_table.json, DIR/fig_<path>_altitude.png, DIR/fig_clearance.png.
Progress on stderr, a line per finished run (app/progress.py; --quiet: none).
Exit code 0 when every run finished without an error, 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

PATHS = {"default": (), "ridge": ("ridge_path.yaml",)}
SIMS = {"point_mass": (), "truth": ("truth_model.yaml",), "truth_windy": ("truth_model.yaml", "truth_windy.yaml")}
DESIGNS = ("paper", "terrain_safe")
CONSTRAINTS = ("paper", "exact")
COLUMNS = [("altitude_error_rms_m", "RMS \\|h−h_r\\| (m)", "{:.2f}"),
           ("altitude_error_max_m", "max \\|h−h_r\\| (m)", "{:.2f}"),
           ("min_clearance_m", "min clearance (m)", "{:.2f}"),
           ("speed_min_mps", "V_T min (m/s)", "{:.2f}"),
           ("theta_deviation_max_deg", "θ dev (°)", "{:.3f}"),
           ("thrust_saturated_fraction", "thrust saturated", "{:.0%}"),
           ("thrust_outside_fraction", "T asked outside", "{:.0%}"),
           ("solver_failures", "fails", "{}"),
           ("fallback_ticks", "plan / safe ticks", "{}"),   # good or failed solves not flown (fallback)
           ("ticks_adjusted", "u0 adjusted", "{}"),          # good solves flown with another u0
           ("reached_end", "end", "{}")]


def task_config(path: str, sim: str, design: str, constraints: str):
    """Config of one run: the path's and the sim's params files, then design and constraints."""
    import dataclasses

    from ..core.params import config_dir, load_config

    files = [config_dir() / f for f in PATHS[path] + (SIMS[sim] if sim in SIMS else ())]
    cfg = load_config(files)
    g = cfg.guidance.paper_design() if design == "paper" else cfg.guidance
    # the exact thrust constraints are solved by IPOPT (GuidanceParams: the SQP back-ends do not converge)
    solver = {"solver": "ipopt"} if constraints == "exact" else {}
    return cfg.replace(guidance=dataclasses.replace(g, input_constraints=constraints, **solver))


def fly(task) -> dict:
    """One run in a worker process; returns its row (errors are recorded, not raised)."""
    path, sim, design, constraints, end_m = task
    row = {"path": path, "sim": sim, "design": design, "constraints": constraints, "error": ""}
    t0 = time.perf_counter()
    try:
        from ..core.guidance.optimum import whole_path_optimum
        from ..core.mission.closed_loop import run_closed_loop
        from ..core.mission.metrics import metrics_for_run, thrust_shares, truth_metrics
        from ..core.terrain.floor import floor_for_fit
        from ..core.terrain.profile import fit_from_params

        cfg = task_config(path, sim, design, constraints)
        fit = fit_from_params(cfg.terrain, cfg.base_dir)
        floor = floor_for_fit(fit, cfg.terrain)
        if sim == "optimum":
            log, _ = whole_path_optimum(cfg, fit.model, floor if cfg.guidance.floor_enabled else None)
        else:
            log = run_closed_loop(cfg, fit.model, floor=floor, end_m=end_m)
        m = metrics_for_run(log, fit, cfg)
        if "ticks_plan" in m:  # a closed loop (the optimum has no fallback)
            m["fallback_ticks"] = m["ticks_plan"] + m["ticks_safe"]
        m.update(truth_metrics(log, cfg) if log.extra is not None else thrust_shares(cfg, log))
        row.update({k: m.get(k, math.nan) for k, _, _ in COLUMNS})
        row.update({"steps_below_h_min": m.get("steps_below_h_min"), "distance_m": m.get("distance_m"),
                    "flight_time_s": m.get("flight_time_s"),
                    "min_clearance_floor_m": cfg.guidance.min_clearance_m,
                    "p_x": log.x[:, 0].tolist(), "h": log.x[:, 1].tolist()})
    except Exception as exc:  # noqa: BLE001 - one failed run must not end the table
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    return row


def tasks_for(paths, end_m: float | None, sims=tuple(SIMS)) -> list[tuple]:
    """Every run; the whole-path optima only for whole paths (end_m None)."""
    runs = [(p, s, d, c, end_m) for p in paths for s in sims for d in DESIGNS for c in CONSTRAINTS]
    if end_m is not None:
        return runs
    return runs + [(p, "optimum", "terrain_safe", c, None) for p in paths for c in CONSTRAINTS]


def _order(row) -> tuple:
    sims = list(SIMS) + ["optimum"]
    return (list(PATHS).index(row["path"]), sims.index(row["sim"]), DESIGNS.index(row["design"]),
            CONSTRAINTS.index(row["constraints"]))


def markdown(rows: list[dict]) -> str:
    head = "| path | sim | design | constraints | " + " | ".join(c[1] for c in COLUMNS) + " |"
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    for r in rows:
        cells = [r["path"], r["sim"], r["design"], r["constraints"]]
        for key, _, fmt in COLUMNS:
            v = r.get(key)
            if r["error"]:
                cells.append("error")
            elif v is None or (isinstance(v, float) and math.isnan(v)):
                cells.append("–")
            elif key == "reached_end":
                cells.append("yes" if v else "no")
            else:
                cells.append(fmt.format(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figures(rows: list[dict], out: Path) -> list[Path]:
    """Altitude over each path (truth model and optimum, exact vs paper constraints) and min clearance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..core.terrain.profile import dem_elevation_along, fit_from_params

    written = []
    for path in dict.fromkeys(r["path"] for r in rows):
        cfg = task_config(path, "point_mass", "terrain_safe", "paper")
        fit = fit_from_params(cfg.terrain, cfg.base_dir)
        fig, ax = plt.subplots(figsize=(10, 4.5))
        p = np.linspace(0.0, fit.model.length_m, 600)
        ax.plot(p, dem_elevation_along(fit, p), "k-", lw=1.5, label="DEM")
        ax.plot(p, dem_elevation_along(fit, p) + cfg.guidance.min_clearance_m, "k:", lw=1,
                label=f"DEM + h_min ({cfg.guidance.min_clearance_m:g} m)")
        for r in rows:
            if r["path"] != path or r["error"] or r["design"] != "terrain_safe" or r["sim"] not in ("truth", "optimum"):
                continue
            style = "-" if r["constraints"] == "exact" else "--"
            ax.plot(r["p_x"], r["h"], style, lw=1.2, label=f"{r['sim']}, {r['constraints']} constraints")
        ax.set_xlabel("p_x (m)")
        ax.set_ylabel("h (m)")
        ax.set_title(f"{path} path: terrain-safe design")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
        name = out / f"fig_{path}_altitude.png"
        fig.tight_layout()
        fig.savefig(name, dpi=110)
        plt.close(fig)
        written.append(name)
    ok = [r for r in rows if not r["error"]]
    fig, ax = plt.subplots(figsize=(10, 4.5))
    labels = [f"{r['path']}/{r['sim']}/{r['design'][:5]}/{r['constraints']}" for r in ok]
    ax.bar(range(len(ok)), [r["min_clearance_m"] for r in ok],
           color=["tab:blue" if r["constraints"] == "exact" else "tab:orange" for r in ok])
    if ok:
        ax.axhline(ok[0]["min_clearance_floor_m"], color="k", ls=":", lw=1, label="h_min")
    ax.axhline(0.0, color="k", lw=0.8)
    ax.set_xticks(range(len(ok)))
    ax.set_xticklabels(labels, rotation=90, fontsize=6)
    ax.set_ylabel("min clearance above DEM (m)")
    ax.set_title("minimum clearance (blue: exact constraints, orange: paper's)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    name = out / "fig_clearance.png"
    fig.savefig(name, dpi=110)
    plt.close(fig)
    written.append(name)
    return written


def run_table(paths, jobs: int, out: Path, end_m: float | None = None, quiet: bool = False,
              with_figures: bool = True, sims=tuple(SIMS), progress: bool | None = None) -> list[dict]:
    """The table; `quiet` prints nothing, `progress` (default: not quiet) shows the progress alone
    (app/progress.py), a line per finished run."""
    from .progress import Progress

    tasks = tasks_for(paths, end_m, sims)
    rows, flown = [], {"m": 0.0, "s": 0.0}
    shown = Progress("truth-table", len(tasks), "runs", enabled=not quiet if progress is None else progress,
                     from_start=True)
    with shown, ProcessPoolExecutor(max_workers=jobs) as pool:
        for fut in as_completed([pool.submit(fly, t) for t in tasks]):
            r = fut.result()
            rows.append(r)
            flown["m"] += r.get("distance_m") or 0.0
            flown["s"] += r.get("flight_time_s") or 0.0
            shown.update(len(rows), flown_m=flown["m"], sim_s=flown["s"],
                         note=f"{r['path']}/{r['sim']}/{r['design']}/{r['constraints']}: {r['error'] or 'ok'} "
                              f"({r['wall_s']:.0f} s)")
    rows.sort(key=_order)
    out.mkdir(parents=True, exist_ok=True)
    text = markdown(rows)
    (out / "truth_table.md").write_text(text + "\n")
    (out / "truth_table.json").write_text(json.dumps(
        [{k: v for k, v in r.items() if k not in ("p_x", "h")} for r in rows], indent=2) + "\n")
    if with_figures:
        for p in figures(rows, out):
            if not quiet:
                print(f"figure: {p}")
    if not quiet:
        print(text)
        print(f"wrote {out / 'truth_table.md'} and {out / 'truth_table.json'}")
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="tfnmpc truth-table", description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)")
    ap.add_argument("--paths", nargs="+", choices=list(PATHS), default=list(PATHS))
    ap.add_argument("--sims", nargs="+", choices=list(SIMS), default=list(SIMS))
    ap.add_argument("--end-m", type=float, default=None, help="fly only the first M metres of each path")
    ap.add_argument("--out", default="out/truth_table", help="output folder (default out/truth_table)")
    ap.add_argument("--no-figures", action="store_true")
    ap.add_argument("--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    if args.jobs < 1 or (args.end_m is not None and not args.end_m > 0):
        print("tfnmpc truth-table: error: --jobs must be >= 1 and --end-m > 0", file=sys.stderr)
        return 2
    rows = run_table(args.paths, args.jobs, Path(args.out), args.end_m, with_figures=not args.no_figures,
                     sims=tuple(args.sims), progress=not args.quiet)
    errors = [r for r in rows if r["error"]]
    for r in errors:
        print(f"tfnmpc truth-table: {r['path']}/{r['sim']}/{r['design']}/{r['constraints']}: {r['error']}",
              file=sys.stderr)
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
