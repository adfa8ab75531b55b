"""Campaign benchmark: the paper design against the terrain-safe design over >= 200 runs
(config/campaign_bench.yaml: 50 random 800 m paths on each of three DEMs x 2 wind/noise seeds x 2 settings
on the truth model in wind with the exact thrust constraints), and a check that the same seed gives the
same table.

  python bench/bench_campaign.py [--campaign config/campaign_bench.yaml] [--jobs J | --scheduler ADDR]
                                 [--out out/bench_campaign] [--resume] [--check-repeat K] [--compare OLD.parquet]
                                 [--yardstick] [--paths K] [--markdown docs/campaigns.md]

Flies the campaign into OUT/campaign/ (campaign.parquet, campaign.csv, campaign_summary.png), prints a
markdown table per setting (median RMS and max |h - h_r|, worst minimum clearance, paths and runs below
h_min - 0.5 m and below the terrain, solver failures, solve time: median of the per-run medians,
median and worst of the per-run p99), with several DEMs also one table per DEM, and writes them with
the summary values, the campaign's wall time and the machine to OUT/bench_campaign.{md,json}.
--check-repeat K (default 8; 0: off) flies runs 0..K-1 again into OUT/repeat/ and checks that their
deterministic table (everything but the timing columns) equals those rows of the full campaign, bit
for bit; --compare checks the whole deterministic table against an earlier campaign.parquet (on the
columns both have: a table from before the dem column compares on the others).
--yardstick also flies the whole-path optimum (same parameters and limits, terrain known, no wind)
once per path into OUT/yardstick/ and adds the column "paths below h_min - 0.5 m that the optimum keeps"
(flyable paths: on the others no guidance with these limits can keep h_min).
--paths K flies only the first K of the campaign's random paths (the same lines: the generator draws
them in order), a quicker size of the same benchmark. --markdown FILE replaces the block
bench_campaign of FILE with the table.
Exit code 0 when the checks agree (and every run finished), 1 otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.app.campaign.runner import (  # noqa: E402
    CLEARANCE_TOLERANCE_M,
    run_campaign,
    summarise_by_dem,
)
from tfnmpc_ros.app.campaign.spec import Setting, load_campaign  # noqa: E402
from tfnmpc_ros.app.campaign.table import deterministic_table  # noqa: E402


def markdown(summary: dict, runs: int, wall_s: float | None, where: str, flyable: set | None = None) -> str:
    """The markdown table of `summary`; wall_s None: a part of the campaign (no wall time of its own)."""
    tol = CLEARANCE_TOLERANCE_M
    extra = f" of them flyable ({len(flyable)} flyable paths) |" if flyable is not None else ""
    lines = [f"| setting | runs | median RMS \\|h−h_r\\| (m) | median max \\|h−h_r\\| (m) | "
             "worst min clearance (m) | "
             f"paths (runs) below h_min − {tol} m |{extra} paths (runs) below terrain | solver failures "
             "(runs with any) | solve median / p99 (ms) | worst p99 (ms) |",
             "|---|---|---|---|---|---|" + ("---|" if extra else "") + "---|---|---|---|"]
    for name, v in summary.items():
        cell = f" {v['paths_below_flyable']} |" if flyable is not None else ""
        lines.append(f"| {name} | {v['runs']} | {v['rms_median_m']:.2f} | {v['max_median_m']:.2f} | "
                     f"{v['min_clearance_worst_m']:.2f} | {v['paths_below_h_min_tol']} ({v['runs_below_h_min_tol']}) |"
                     f"{cell} {v['paths_below_terrain']} ({v['runs_below_terrain']}) | {v['solver_failures']} "
                     f"({v['runs_with_failures']}) | {v['solve_median_ms']:.2f} / {v['solve_p99_median_ms']:.2f} | "
                     f"{v['solve_p99_worst_ms']:.1f} |")
    names = list(summary)
    if len(names) > 1 and summary[names[0]]["solve_median_ms"] == summary[names[0]]["solve_median_ms"]:
        base = summary[names[0]]
        lines.append("")
        lines.append(f"Solve time against `{names[0]}` in this run: " + "; ".join(
            f"`{n}` median {summary[n]['solve_median_ms'] / base['solve_median_ms']:.2f}×, p99 "
            f"{summary[n]['solve_p99_median_ms'] / base['solve_p99_median_ms']:.2f}×" for n in names[1:]) + ".")
    lines.append("")
    took = f"in {wall_s / 60:.1f} min ({where})" if wall_s is not None else "of the campaign"
    lines.append(f"{runs} runs {took}. Solve times: median over the runs of each "
                 "run's median / p99 per tick; worst p99: the largest per-run p99."
                 + (" Flyable: the whole-path optimum keeps h_min − 0.5 m on the path (in still air)."
                    if flyable is not None else ""))
    return "\n".join(lines)


def add_counts(summary: dict, rows: list[dict], flyable: set | None) -> None:
    """Add the runs with solver failures and, with the yardstick, the flyable paths below h_min - tol."""
    for name, v in summary.items():
        mine = [r for r in rows if r["setting"] == name and not r["error"]]
        v["runs_with_failures"] = sum(1 for r in mine if (r["solver_failures"] or 0) > 0)
        if flyable is not None:
            v["paths_below_flyable"] = len({r["path"] for r in mine
                                            if r["min_clearance_m"] < r["h_min_m"] - CLEARANCE_TOLERANCE_M} & flyable)
            v["flyable_paths"] = len(flyable)


def yardstick(spec, out: Path, args) -> tuple[set, float]:
    """(the paths whose whole-path optimum keeps h_min - tol, its wall time): the optimum ignores the wind
    and noise seeds, so one run per path is the whole yardstick."""
    yard = dataclasses.replace(spec, seeds=(0,), settings=(Setting(name="optimum", design="optimum"),),
                               require_clearance=())
    t1 = time.perf_counter()
    opt_rows, _ = run_campaign(yard, out / "yardstick", args.jobs, args.scheduler, quiet=True, plot=False,
                               resume=args.resume)
    yard_wall = time.perf_counter() - t1
    flyable = {r["path"] for r in opt_rows if not r["error"]
               and r["min_clearance_m"] >= r["h_min_m"] - CLEARANCE_TOLERANCE_M}
    print(f"yardstick: the whole-path optimum keeps h_min - {CLEARANCE_TOLERANCE_M} m on {len(flyable)} of "
          f"{len(opt_rows)} paths ({yard_wall / 60:.1f} min)")
    return flyable, yard_wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--campaign", default=str(ROOT / "config" / "campaign_bench.yaml"))
    ap.add_argument("--jobs", type=int, help="local worker processes (default: the cores)")
    ap.add_argument("--scheduler", help="Dask scheduler address instead of the local pool")
    ap.add_argument("--out", default="out/bench_campaign")
    ap.add_argument("--resume", action="store_true", help="keep the finished runs of OUT/campaign/")
    ap.add_argument("--check-repeat", type=int, default=8, metavar="K", help="fly runs 0..K-1 again and compare")
    ap.add_argument("--compare", metavar="PARQUET", help="compare with an earlier campaign.parquet")
    ap.add_argument("--yardstick", action="store_true", help="fly the whole-path optimum once per path too")
    ap.add_argument("--paths", type=int, metavar="K", help="only the first K random paths (a quicker size)")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_campaign block")
    args = ap.parse_args()
    out = Path(args.out)
    spec = load_campaign(args.campaign)
    if args.paths is not None:
        if spec.paths_kind != "random" or not 1 <= args.paths <= spec.paths_args["count"]:
            ap.error(f"--paths needs a campaign of random paths and 1 <= K <= their count ({spec.source})")
        spec = dataclasses.replace(spec, paths_args={**spec.paths_args, "count": args.paths})
    t0 = time.perf_counter()
    rows, summary = run_campaign(spec, out / "campaign", args.jobs, args.scheduler, resume=args.resume)
    wall = time.perf_counter() - t0
    flyable, yard_wall = yardstick(spec, out, args) if args.yardstick else (None, None)
    jobs = args.jobs or os.cpu_count()
    where = f"--scheduler {args.scheduler}" if args.scheduler else f"{jobs} local workers on {os.cpu_count()} cores"
    add_counts(summary, rows, flyable)
    table = markdown(summary, len(rows), wall, where, flyable)
    by_dem = {}
    if len({r["dem"] for r in rows}) > 1:
        _, by_dem = summarise_by_dem(rows, spec.config.guidance.min_clearance_m)
        for dem, dem_summary in by_dem.items():
            dem_rows = [r for r in rows if r["dem"] == dem]
            dem_flyable = None if flyable is None else flyable & {r["path"] for r in dem_rows}
            add_counts(dem_summary, dem_rows, dem_flyable)
            worker_min = sum(r["wall_s"] or 0.0 for r in dem_rows) / 60
            table += (f"\n\nDEM `{dem}` ({worker_min:.1f} min of worker time):\n\n"
                      + markdown(dem_summary, len(dem_rows), None, where, dem_flyable))
    print(table)
    ok = not any(r["error"] for r in rows)
    checks = {}
    full = deterministic_table(out / "campaign" / "campaign.parquet")
    if args.check_repeat > 0:
        k = min(args.check_repeat, full.num_rows)
        run_campaign(spec, out / "repeat", args.jobs, args.scheduler, quiet=True, runs=range(k), plot=False)
        again = deterministic_table(out / "repeat" / "campaign.parquet")
        same = again.equals(full.slice(0, k)) and again.column("run").to_pylist() == list(range(k))
        checks["repeat"] = {"runs": k, "identical": same}
        print(f"repeat of runs 0..{k - 1} from the same seed: deterministic table {'identical' if same else 'DIFFERS'}")
        ok &= same
    if args.compare:
        old = deterministic_table(args.compare)
        common = [c for c in full.column_names if c in old.column_names]
        same = old.select(common).equals(full.select(common))
        checks["compare"] = {"with": args.compare, "identical": same}
        print(f"against {args.compare}: deterministic table {'identical' if same else 'DIFFERS'}")
        ok &= same
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_campaign.md").write_text(table + "\n")
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    meta = {"campaign": args.campaign, "runs": len(rows), "wall_s": wall, "resumed": args.resume,
            "yardstick_wall_s": yard_wall, "where": where,
            "cpu_count": os.cpu_count(), "load_average_at_end": load, "python": platform.python_version(),
            "machine": platform.machine(), "errors": sum(1 for r in rows if r["error"]), "checks": checks}
    doc = json.loads(json.dumps({"meta": meta, "summary": summary, "by_dem": by_dem}),
                     parse_constant=lambda c: None)  # NaN (no solve times: the optimum) -> null
    (out / "bench_campaign.json").write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {out / 'bench_campaign.md'} and {out / 'bench_campaign.json'}")
    if args.markdown:
        write_markdown(args.markdown, {"bench_campaign": table})
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
