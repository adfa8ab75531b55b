"""Terrain safety benchmark: the paper's design, the terrain-safe design and the whole-path optimum on
the default path and config/ridge_path.yaml, in one run (solve times are ratios within that run).

  python bench/bench_terrain_safe.py [--out out/bench_terrain_safe] [--campaign out/campaign/campaign.csv]

Prints a markdown table (the README's "Terrain safety" table) and writes it with the raw metrics to
OUT/terrain_safe.{md,json}. With --campaign it adds the summary row of a `tfnmpc campaign` CSV. The two
closed loops of a path run back to back in this process, so their solve times see the same machine load.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tfnmpc_ros.core.terrain.floor import floor_for_fit  # noqa: E402
from tfnmpc_ros.core.mission.metrics import metrics_for_run  # noqa: E402
from tfnmpc_ros.core.guidance.optimum import whole_path_optimum  # noqa: E402
from tfnmpc_ros.core.params import load_config  # noqa: E402
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_from_params  # noqa: E402

PATHS = {"default path": [], "ridge path": [ROOT / "config" / "ridge_path.yaml"]}
DESIGNS = ("paper", "terrain_safe", "optimum")


def fly(files) -> dict:
    cfg = load_config(files)
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    floor = floor_for_fit(fit, cfg.terrain)
    out = {}
    # The paper's design on the same solver as the terrain-safe one, so the solve-time ratio compares
    # the designs (paper_design() itself flies the reference IPOPT).
    paper = cfg.replace(guidance=dataclasses.replace(cfg.guidance.paper_design(), solver=cfg.guidance.solver))
    out["paper"] = metrics_for_run(run_closed_loop(paper, fit.model), fit, paper)
    out["terrain_safe"] = metrics_for_run(run_closed_loop(cfg, fit.model, floor=floor), fit, cfg)
    log, solve_s = whole_path_optimum(cfg, fit.model, floor)
    out["optimum"] = {**metrics_for_run(log, fit, cfg), "optimum_solve_time_s": solve_s}
    return out


def cell(m: dict, design: str) -> str:
    text = (f"{m['altitude_error_rms_m']:.3f} / {m['altitude_error_max_m']:.2f} m · clr "
            f"{m['min_clearance_m']:.1f} m · {m['steps_below_h_min']} below · ")
    if design == "optimum":
        return text + f"one NLP {m['optimum_solve_time_s']:.1f} s"
    return text + f"{m['solve_time_median_ms']:.2f} / {m['solve_time_p99_ms']:.2f} ms"


def campaign_row(path: Path) -> dict:
    rows = list(csv.DictReader(open(path)))
    out = {}
    for design in DESIGNS:
        rs = [r for r in rows if r["design"] == design and not r["error"]]
        if not rs:
            continue
        get = lambda k: np.array([float(r[k]) for r in rs])  # noqa: E731
        out[design] = {"paths": len(rs), "rms_median_m": float(np.median(get("altitude_error_rms_m"))),
                       "max_median_m": float(np.median(get("altitude_error_max_m"))),
                       "min_clearance_worst_m": float(np.min(get("min_clearance_m"))),
                       "paths_below_h_min_tol": int(np.sum(get("min_clearance_m") < 10.0 - 0.5)),
                       "solve_median_ms": float(np.nanmedian(get("solve_time_median_ms"))),
                       "solve_p99_ms": float(np.nanmedian(get("solve_time_p99_ms")))}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default="out/bench_terrain_safe")
    ap.add_argument("--campaign", help="campaign.csv of `tfnmpc campaign` for the summary row")
    args = ap.parse_args()
    results = {name: fly(files) for name, files in PATHS.items()}
    lines = ["| | paper design | terrain-safe design | whole-path optimum |", "|---|---|---|---|"]
    for name, r in results.items():
        lines.append(f"| {name} | " + " | ".join(cell(r[d], d) for d in DESIGNS) + " |")
    for name, r in results.items():
        ratio = r["terrain_safe"]["solve_time_median_ms"] / r["paper"]["solve_time_median_ms"]
        print(f"{name}: terrain-safe / paper median solve time = {ratio:.2f}")
        r["solve_median_ratio"] = ratio
    if args.campaign:
        c = campaign_row(Path(args.campaign))
        results["campaign"] = c
        cells = []
        for d in DESIGNS:
            v = c.get(d)
            if v is None:
                cells.append("")
                continue
            text = (f"median {v['rms_median_m']:.2f} / {v['max_median_m']:.1f} m · worst clr "
                    f"{v['min_clearance_worst_m']:.1f} m · {v['paths_below_h_min_tol']} of {v['paths']} paths "
                    "below h_min − 0.5 m")
            if d != "optimum":
                text += f" · {v['solve_median_ms']:.2f} / {v['solve_p99_ms']:.2f} ms"
            cells.append(text)
        lines.append(f"| campaign ({c['paper']['paths']} paths) | " + " | ".join(cells) + " |")
    table = "\n".join(lines)
    print(table)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "terrain_safe.md").write_text(table + "\n")
    (out / "terrain_safe.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out / 'terrain_safe.md'} and {out / 'terrain_safe.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
