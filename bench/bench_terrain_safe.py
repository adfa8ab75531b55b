"""Terrain safety benchmark: the paper's design, the terrain-safe design without and with its path plan,
and the whole-path optimum, on the default path and config/ridge_path.yaml, in one run.

  python bench/bench_terrain_safe.py [--out out/bench_terrain_safe] [--markdown docs/terrain-safety.md]

Every design flies on the default solver (guidance.solver), so the solve-time ratio against the paper
design, measured in the same run back to back on the same path, compares the designs, not the solvers
(config/paper.yaml itself flies the reference IPOPT). Prints the table, writes it with the raw metrics
to OUT/terrain_safe.{md,json}, and with --markdown FILE replaces the block `bench_terrain_safe` of FILE.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.guidance.optimum import whole_path_optimum  # noqa: E402
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop  # noqa: E402
from tfnmpc_ros.core.mission.metrics import metrics_for_run  # noqa: E402
from tfnmpc_ros.core.params import load_config  # noqa: E402
from tfnmpc_ros.core.terrain.floor import floor_for_fit  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_from_params  # noqa: E402

PATHS = {"default": [], "ridge": [ROOT / "config" / "ridge_path.yaml"]}
DESIGNS = {"paper": "paper design (N = 20 × 0.1 s, no floor)",
           "no_plan": "terrain-safe, no path plan",
           "terrain_safe": "terrain-safe (default)",
           "optimum": "whole-path optimum"}


def fly(files) -> dict:
    cfg = load_config(files)
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    floor = floor_for_fit(fit, cfg.terrain)
    solver = cfg.guidance.solver
    paper = cfg.replace(guidance=dataclasses.replace(cfg.guidance.paper_design(), solver=solver))
    no_plan = cfg.replace(guidance=dataclasses.replace(cfg.guidance, plan_enabled=False))
    out = {}
    for name, c, fl in (("paper", paper, None), ("no_plan", no_plan, floor), ("terrain_safe", cfg, floor)):
        t0 = time.perf_counter()
        out[name] = metrics_for_run(run_closed_loop(c, fit.model, floor=fl), fit, c)
        out[name]["wall_s"] = time.perf_counter() - t0
    log, solve_s = whole_path_optimum(cfg, fit.model, floor)
    out["optimum"] = {**metrics_for_run(log, fit, cfg), "optimum_solve_time_s": solve_s}
    out["solver"] = solver
    return out


def markdown(results: dict) -> str:
    lines = ["| path | design | RMS \\|h−h_r\\| (m) | max \\|h−h_r\\| (m) | min clearance (m) | ticks below h_min | "
             "failed solves | solve median / p99 (ms) | median solve ÷ paper design's |",
             "|---|---|---|---|---|---|---|---|---|"]
    for path, r in results.items():
        base = r["paper"]["solve_time_median_ms"]
        for key, label in DESIGNS.items():
            m = r[key]
            if key == "optimum":
                timing, ratio = f"one NLP, {m['optimum_solve_time_s']:.1f} s", "–"
            else:
                timing = f"{m['solve_time_median_ms']:.2f} / {m['solve_time_p99_ms']:.2f}"
                ratio = f"{m['solve_time_median_ms'] / base:.2f}"
            lines.append(f"| {path} | {label} | {m['altitude_error_rms_m']:.3f} | {m['altitude_error_max_m']:.2f} | "
                         f"{m['min_clearance_m']:.1f} | {m['steps_below_h_min']} | {m['solver_failures']} | "
                         f"{timing} | {ratio} |")
    solvers = sorted({r["solver"] for r in results.values()})
    lines += ["", f"Solver of the closed loops: `{', '.join(solvers)}` (guidance.solver). Ratios are within this "
              "run, path by path."]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/bench_terrain_safe")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_terrain_safe block")
    args = ap.parse_args()
    results = {name: fly(files) for name, files in PATHS.items()}
    for name, r in results.items():
        for key in ("no_plan", "terrain_safe"):
            ratio = r[key]["solve_time_median_ms"] / r["paper"]["solve_time_median_ms"]
            print(f"{name}: {key} / paper median solve time = {ratio:.2f} (same run)")
    table = markdown(results)
    print(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "terrain_safe.md").write_text(table + "\n")
    (out / "terrain_safe.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / 'terrain_safe.md'} and {out / 'terrain_safe.json'}")
    if args.markdown:
        write_markdown(args.markdown, {"bench_terrain_safe": table})
    return 0


if __name__ == "__main__":
    sys.exit(main())
