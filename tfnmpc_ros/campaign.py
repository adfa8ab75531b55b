"""`tfnmpc campaign`: seeded random straight paths over a DEM, each flown by the paper's design, the
terrain-safe design and the whole-path optimum, in parallel on the local cores.

  tfnmpc campaign [--params FILE]... [--paths K] [--seed S] [--jobs J] [--length-m 2700.0] [--out DIR]

Paths: a start point uniform over the DEM (kept `--margin-m` from its edges) and a uniform heading;
a path is kept when its end lies inside the same margin, so the whole line and its floor corridor are
on the DEM. The generator is numpy's PCG64 seeded with S: the same seed gives the same paths and the
same table. Designs:
  paper         the given parameters with the paper's grid and no floor (as config/paper.yaml)
  terrain_safe  the given parameters (the default is the terrain-safe design)
  optimum       the whole-path optimum (core/optimum.py) with the terrain-safe parameters
Output: DIR/campaign.csv (one row per path and design, inputs and metrics) and a printed summary.
Rows are appended as runs finish, so an interrupted campaign keeps what it measured; `--resume` then
skips the (path, design) runs already in DIR/campaign.csv for the same seed and length.
A path is flyable when the whole-path optimum keeps h_min - 0.5 m on it (no guidance can do better
with the same limits); the summary counts the designs' clearance failures on the flyable paths too.
Exit code 0 when every run finished and the terrain-safe design kept h_min - 0.5 m on every flyable
path (on every path when the optimum was not flown), 1 otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import numpy as np

DESIGNS = ("paper", "terrain_safe", "optimum")
# Campaign target: a path counts as unsafe below h_min - this (m).
CLEARANCE_TOLERANCE_M = 0.5
METRIC_COLUMNS = ["altitude_error_rms_m", "altitude_error_max_m", "min_clearance_m", "steps_below_h_min",
                  "floor_slack_max_m", "within_2m_share", "speed_min_mps", "solver_failures",
                  "solve_time_median_ms", "solve_time_p99_ms", "flight_time_s", "reached_end"]
COLUMNS = ["path", "seed", "design", "x0", "y0", "x1", "y1", "length_m", "relief_m", *METRIC_COLUMNS,
           "wall_s", "error"]


def random_paths(dem, count: int, seed: int, length_m: float, margin_m: float) -> list[np.ndarray]:
    """`count` straight paths (2, 2) in DEM coordinates (module docstring)."""
    rng = np.random.default_rng(seed)
    xmin, xmax, ymin, ymax = dem.extent
    frame = dem.local_frame()
    sx, sy = frame.scales
    mx, my = margin_m / sx, margin_m / sy
    if xmax - xmin <= 2 * mx or ymax - ymin <= 2 * my:
        raise ValueError(f"{dem.source}: DEM is too small for paths with a {margin_m} m margin")
    paths = []
    for _ in range(1000 * count):
        if len(paths) == count:
            break
        x0, y0 = rng.uniform(xmin + mx, xmax - mx), rng.uniform(ymin + my, ymax - my)
        heading = rng.uniform(0.0, 2.0 * math.pi)
        local = dem.local_frame(x0, y0)
        x1, y1 = local.inverse(length_m * math.sin(heading), length_m * math.cos(heading))
        if xmin + mx <= x1 <= xmax - mx and ymin + my <= y1 <= ymax - my:
            paths.append(np.array([[x0, y0], [float(x1), float(y1)]]))
    if len(paths) < count:
        raise ValueError(f"{dem.source}: found only {len(paths)} of {count} paths of {length_m} m inside the DEM")
    return paths


def fly(task) -> dict:
    """One (path, design) run in a worker process; returns a CSV row (errors are recorded, not raised)."""
    index, seed, design, waypoints, config = task
    from .core.floor import floor_for_fit
    from .core.metrics import metrics_for_run
    from .core.optimum import whole_path_optimum
    from .core.sim import run_closed_loop
    from .core.terrain import fit_terrain
    from .core.dem import load_dem

    row = {"path": index, "seed": seed, "design": design, "x0": waypoints[0, 0], "y0": waypoints[0, 1],
           "x1": waypoints[1, 0], "y1": waypoints[1, 1], "error": ""}
    t0 = time.perf_counter()
    try:
        tp = config.terrain
        dem = load_dem(config.dem_path())
        fit = fit_terrain(dem, waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
        floor = floor_for_fit(fit, tp)
        row["length_m"] = fit.model.length_m
        row["relief_m"] = float(np.ptp(fit.dense_dem_m))
        if design == "paper":
            config = config.replace(guidance=config.guidance.paper_design())
            log = run_closed_loop(config, fit.model)
        elif design == "terrain_safe":
            log = run_closed_loop(config, fit.model, floor=floor)
        else:
            log, _ = whole_path_optimum(config, fit.model, floor if config.guidance.floor_enabled else None)
        m = metrics_for_run(log, fit, config)
        row.update({k: m.get(k, "") for k in METRIC_COLUMNS})
    except Exception as exc:  # noqa: BLE001 - one failed run must not end the campaign
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    return row


def _progress(done: int, total: int, t0: float, stream=sys.stderr) -> None:
    elapsed = time.perf_counter() - t0
    eta = elapsed / done * (total - done) if done else float("nan")
    width = 30
    bar = "#" * int(width * done / total) + "-" * (width - int(width * done / total))
    end = "\r" if stream.isatty() and done < total else "\n"
    if end == "\n" and done < total and done % max(1, total // 20):
        return  # not a terminal: a line every 5 %
    stream.write(f"[campaign] [{bar}] {done}/{total} runs, {elapsed:.0f} s elapsed, ETA {eta:.0f} s{end}")
    stream.flush()


def summarise(rows: list[dict], h_min: float) -> tuple[str, dict]:
    """Summary table (text) and its values per design."""
    out = {}
    for design in DESIGNS:
        rs = [r for r in rows if r["design"] == design and not r["error"]]
        if not rs:
            continue
        col = {k: np.array([float(r[k]) for r in rs]) for k in METRIC_COLUMNS if k != "reached_end"}
        out[design] = {
            "runs": len(rs),
            "errors": sum(1 for r in rows if r["design"] == design and r["error"]),
            "paths_below_h_min_tol": int(np.sum(col["min_clearance_m"] < h_min - CLEARANCE_TOLERANCE_M)),
            "paths_below_terrain": int(np.sum(col["min_clearance_m"] < 0)),
            "rms_median_m": float(np.median(col["altitude_error_rms_m"])),
            "max_median_m": float(np.median(col["altitude_error_max_m"])),
            "min_clearance_worst_m": float(np.min(col["min_clearance_m"])),
            "within_2m_median": float(np.median(col["within_2m_share"])),
            "solver_failures": int(np.sum(col["solver_failures"])),
            "solve_median_ms": float(np.nanmedian(col["solve_time_median_ms"])) if design != "optimum" else math.nan,
            "solve_p99_median_ms": float(np.nanmedian(col["solve_time_p99_ms"])) if design != "optimum" else math.nan,
        }
    # A path is flyable when the whole-path optimum keeps h_min - tolerance on it: no guidance can do
    # better with these limits, so the campaign's clearance target counts on those paths.
    optimum_keeps = {r["path"] for r in rows if r["design"] == "optimum" and not r["error"]
                     and float(r["min_clearance_m"]) >= h_min - CLEARANCE_TOLERANCE_M}
    has_optimum = any(r["design"] == "optimum" and not r["error"] for r in rows)
    for design, v in out.items():
        below = {r["path"] for r in rows if r["design"] == design and not r["error"]
                 and float(r["min_clearance_m"]) < h_min - CLEARANCE_TOLERANCE_M}
        v["flyable_paths"] = len(optimum_keeps) if has_optimum else None
        v["paths_below_h_min_tol_flyable"] = len(below & optimum_keeps) if has_optimum else None
    opt = out.get("optimum", {}).get("rms_median_m")
    lines = [f"{'design':<14}{'runs':>6}{'<h_min-0.5':>12}{'<terrain':>10}{'RMS med':>10}{'max med':>10}"
             f"{'worst clr':>11}{'±2 m med':>10}{'fails':>7}{'solve med':>11}{'p99 med':>9}{'RMS/opt':>9}"]
    for design, v in out.items():
        ratio = v["rms_median_m"] / opt if opt else math.nan
        lines.append(f"{design:<14}{v['runs']:>6}{v['paths_below_h_min_tol']:>12}{v['paths_below_terrain']:>10}"
                     f"{v['rms_median_m']:>10.3f}{v['max_median_m']:>10.2f}{v['min_clearance_worst_m']:>11.2f}"
                     f"{v['within_2m_median']:>10.1%}{v['solver_failures']:>7}{v['solve_median_ms']:>11.2f}"
                     f"{v['solve_p99_median_ms']:>9.2f}{ratio:>9.3f}")
        v["rms_ratio_to_optimum"] = ratio
    if has_optimum:
        lines.append(f"flyable paths (the optimum keeps h_min - {CLEARANCE_TOLERANCE_M} m): {len(optimum_keeps)}; "
                     + ", ".join(f"{d} below h_min - {CLEARANCE_TOLERANCE_M} m on {v['paths_below_h_min_tol_flyable']}"
                                 for d, v in out.items() if d != "optimum") + " of them")
    return "\n".join(lines), out


def _read_rows(path: Path, seed: int, length_m: float) -> list[dict]:
    """Rows of an earlier (partial) run of the same campaign, for --resume."""
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        rows = [dict(r) for r in csv.DictReader(fh)]
    keep = []
    for r in rows:
        if int(r["seed"]) == seed and r["length_m"] and abs(float(r["length_m"]) - length_m) < 1.0:
            r["path"] = int(r["path"])
            keep.append(r)
    return keep


def run_campaign(config, paths: int, seed: int, jobs: int, length_m: float, margin_m: float,
                 out_dir: Path, designs=DESIGNS, quiet: bool = False,
                 resume: bool = False) -> tuple[list[dict], dict]:
    from .core.dem import load_dem

    dem = load_dem(config.dem_path())
    lines = random_paths(dem, paths, seed, length_m, margin_m)
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "campaign.csv"
    rows = _read_rows(csv_path, seed, length_m) if resume else []
    done = {(r["path"], r["design"]) for r in rows if not r["error"]}
    rows = [r for r in rows if (r["path"], r["design"]) in done and r["path"] < paths]
    tasks = [(i, seed, d, wp, config) for i, wp in enumerate(lines) for d in designs if (i, d) not in done]
    t0 = time.perf_counter()
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})
        fh.flush()
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(fly, t) for t in tasks]
            for n, fut in enumerate(as_completed(futures), 1):
                row = fut.result()
                rows.append(row)
                w.writerow({k: row.get(k, "") for k in COLUMNS})
                fh.flush()
                if not quiet:
                    _progress(n, len(tasks), t0)
    rows.sort(key=lambda r: (int(r["path"]), DESIGNS.index(r["design"])))
    with open(csv_path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in COLUMNS})
    text, summary = summarise(rows, config.guidance.min_clearance_m)
    if not quiet:
        print(text)
        print(f"wrote {out_dir / 'campaign.csv'}")
    return rows, summary


def main(argv=None) -> int:
    from .core.dem import DemError
    from .core.params import ConfigError, load_config

    ap = argparse.ArgumentParser(prog="tfnmpc campaign", description=__doc__.split("\n\n")[0])
    ap.add_argument("--params", action="append", default=[], metavar="FILE", help="params files (repeatable)")
    ap.add_argument("--paths", type=int, default=100, help="number of random paths K (default 100)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the path generator (default 1)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)")
    ap.add_argument("--length-m", type=float, default=2700.0, help="path length (default 2700.0 m)")
    ap.add_argument("--margin-m", type=float, default=100.0, help="distance kept from the DEM edge (m)")
    ap.add_argument("--designs", nargs="+", choices=DESIGNS, default=list(DESIGNS))
    ap.add_argument("--out", default="out/campaign", help="output folder (default out/campaign)")
    ap.add_argument("--resume", action="store_true", help="keep the runs already in OUT/campaign.csv")
    args = ap.parse_args(argv)
    try:
        if args.paths < 1 or args.jobs < 1 or not args.length_m > 0 or not args.margin_m >= 0:
            raise ConfigError("--paths and --jobs must be >= 1, --length-m > 0 and --margin-m >= 0")
        config = load_config(args.params)
        rows, summary = run_campaign(config, args.paths, args.seed, args.jobs, args.length_m, args.margin_m,
                                     Path(args.out), tuple(args.designs), resume=args.resume)
    except (ConfigError, DemError, ValueError) as exc:
        print(f"tfnmpc campaign: error: {exc}", file=sys.stderr)
        return 2
    errors = [r for r in rows if r["error"]]
    for r in errors[:5]:
        print(f"tfnmpc campaign: path {r['path']} {r['design']}: {r['error']}", file=sys.stderr)
    safe = summary.get("terrain_safe", {})
    # with the optimum flown, only the paths it keeps count (flyable); without it, every path
    flyable = safe.get("paths_below_h_min_tol_flyable")
    unsafe = safe.get("paths_below_h_min_tol", 0) if flyable is None else flyable
    if unsafe:
        print(f"tfnmpc campaign: FAILED: the terrain-safe design went below h_min - {CLEARANCE_TOLERANCE_M} m "
              f"on {unsafe} {'flyable ' if flyable is not None else ''}paths", file=sys.stderr)
    return 1 if errors or unsafe else 0


if __name__ == "__main__":
    sys.exit(main())
