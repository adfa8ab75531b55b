"""The guidance on steep terrain: config/campaign_steep.yaml (30 random 2.7 km lines on each of the bundled
DEM and the two steep public DEMs of ../shared/dems x the point mass's paper design, default design and
optimum, the real airframe's envelope guidance with the attitude held and with the escape under the
node's emulated tick budget, and the verdict with its optima held and pitch free), one table per DEM
and the targets over all of them.

    python bench/bench_steep.py [--campaign config/campaign_steep.yaml] [--jobs J] [--out out/bench_steep]
                                [--resume] [--paths K] [--markdown docs/envelope.md]

Per DEM: the verdict counts (and those with no escape margin, escape whenever the pitch-free
optimum keeps h_min), then per setting: median RMS |h - h_r| and ±2 m share, the worst minimum
clearance, the runs below h_min - 0.5 m and below the terrain among the paths
whose verdict is not unflyable, failed solves, budget cuts, the largest emulated tick and the solve
time p99 (worst run). --markdown writes the blocks bench_steep (the targets) and bench_steep_dems.
Exit code 0 when every run finished.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.app.campaign.runner import CLEARANCE_TOLERANCE_M, run_campaign  # noqa: E402
from tfnmpc_ros.app.campaign.spec import load_campaign  # noqa: E402

CLOSED_LOOPS = ("paper", "default", "envelope_held", "envelope_escape")
YARDSTICK_MARGIN_M = 5.0  # "safety from the guidance": paths whose pitch-free optimum keeps h_min + this


def by_path(rows: list[dict]) -> dict:
    """{(dem, path): {setting: row}} of the runs that finished."""
    out: dict = {}
    for r in rows:
        if not r["error"]:
            out.setdefault((r["dem"], r["path"]), {})[r["setting"]] = r
    return out


def _f(v) -> float:
    return math.nan if v in (None, "") else float(v)


def verdict_counts(paths: dict, h_min: float) -> tuple[dict, dict]:
    """({level: paths} of the verdict, {level: paths} with no escape margin: escape when c_escape >= h_min)."""
    now, before = {}, {}
    for runs in paths.values():
        v = runs.get("verdict")
        if v is None:
            continue
        now[v["verdict"]] = now.get(v["verdict"], 0) + 1
        level = v["verdict"]
        if level in ("escape", "unflyable"):
            c = _f(v["verdict_clearance_escape_m"])
            level = "escape" if math.isfinite(c) and c >= h_min else "unflyable"
        before[level] = before.get(level, 0) + 1
    return now, before


def _ratio(runs_list, setting: str, yardstick: str, key: str = "altitude_error_rms_m") -> float:
    """Median over the paths of setting's RMS / the yardstick's: a setting's row, or a column of the verdict
    row (verdict_rms_held_m, verdict_rms_escape_m: the verdict's optima)."""
    def ref(r):
        return _f(r["verdict"][yardstick]) if yardstick.startswith("verdict_") else _f(r[yardstick][key])

    vals = [_f(r[setting][key]) / ref(r) for r in runs_list
            if setting in r and (yardstick in r or "verdict" in r) and ref(r) > 0]
    return float(np.median(vals)) if vals else math.nan


def targets(paths: dict, h_min: float) -> dict:
    """The steep-terrain targets over `paths` (module docstring)."""
    tol = CLEARANCE_TOLERANCE_M
    accepted = [r for r in paths.values() if "verdict" in r and r["verdict"]["verdict"] != "unflyable"]
    flyable = [r for r in accepted if r["verdict"]["verdict"] == "flyable"]
    escape = [r for r in accepted if r["verdict"]["verdict"] == "escape"]
    loop = [r["envelope_escape"] for r in accepted if "envelope_escape" in r]
    every = [r for r in paths.values() if "verdict" in r and "envelope_escape" in r]
    agree = sum(1 for r in every if (r["verdict"]["verdict"] != "unflyable")
                == (_f(r["envelope_escape"]["min_clearance_m"]) >= h_min - tol))
    # the pitch-free optimum keeps h_min + 5 m: where the verdict computed it, its clearance; on a flyable or
    # marginal path the held optimum's (the pitch-free one keeps at least as much)
    def free_clearance(r):
        v = r["verdict"]
        c = _f(v["verdict_clearance_escape_m"])
        return c if math.isfinite(c) else _f(v["verdict_clearance_held_m"])

    yard = [r for r in paths.values() if "verdict" in r and free_clearance(r) >= h_min + YARDSTICK_MARGIN_M]
    env = [r[s] for r in paths.values() for s in ("envelope_held", "envelope_escape") if s in r]
    return {
        "paths": len(paths), "accepted": len(accepted),
        "below_h_min_accepted": sum(1 for r in loop if _f(r["min_clearance_m"]) < h_min - tol),
        "below_terrain_accepted": sum(1 for r in loop if bool(r["below_terrain"])),
        "agree": agree, "judged": len(every),
        "rms_flyable_vs_held_optimum": _ratio(flyable, "envelope_escape", "verdict_rms_held_m"),
        "rms_escape_vs_free_optimum": _ratio(escape, "envelope_escape", "verdict_rms_escape_m"),
        "failed_solves_envelope": int(sum(_f(r["solver_failures"]) for r in env)),
        "yardstick_paths": len(yard),
        "yardstick_refused": sum(1 for r in yard if r.get("verdict", {}).get("verdict") == "unflyable"),
        "yardstick_below": sum(1 for r in yard if "envelope_escape" in r
                               and _f(r["envelope_escape"]["min_clearance_m"]) < h_min - tol),
        "rms_point_mass_vs_optimum": _ratio(list(paths.values()), "default", "optimum"),
        "failed_solves_point_mass": int(sum(_f(r["default"]["solver_failures"]) for r in paths.values()
                                            if "default" in r)),
        "solve_p99_worst_ms": max((_f(r["solve_time_p99_ms"]) for r in env), default=math.nan),
        "solve_p99_median_ms": float(np.median([_f(r["solve_time_p99_ms"]) for r in env])) if env else math.nan,
        "work_max_ms": max((_f(r["work_time_max_ms"]) for r in env), default=math.nan),
    }


def setting_table(paths: dict, h_min: float) -> str:
    tol = CLEARANCE_TOLERANCE_M
    lines = [f"| setting | median RMS (m) | median ±2 m | worst min clearance (m) | below h_min − {tol} m "
             "(not unflyable) | below terrain (not unflyable) | failed solves | budget cuts | "
             "largest emulated tick (ms) | worst solve p99 (ms) |", "|---|---|---|---|---|---|---|---|---|---|"]
    names = [s for s in ("paper", "default", "optimum", "envelope_held", "envelope_escape")
             if any(s in r for r in paths.values())]
    for s in names:
        runs = [r[s] for r in paths.values() if s in r]
        ok = [r[s] for r in paths.values() if s in r and r.get("verdict", {}).get("verdict") != "unflyable"]
        med = lambda key: float(np.median([_f(x[key]) for x in runs])) if runs else math.nan  # noqa: E731
        closed = s in CLOSED_LOOPS
        lines.append(
            f"| {s} | {med('altitude_error_rms_m'):.2f} | {med('within_2m_share'):.0%} | "
            f"{min(_f(x['min_clearance_m']) for x in runs):.1f} | "
            f"{sum(1 for x in ok if _f(x['min_clearance_m']) < h_min - tol)} of {len(ok)} | "
            f"{sum(1 for x in ok if bool(x['below_terrain']))} | "
            + (f"{int(sum(_f(x['solver_failures']) for x in runs))} | "
               f"{int(sum(_f(x['budget_cuts']) or 0 for x in runs))} | " if closed else "- | - | ")
            + (f"{max(_f(x['work_time_max_ms']) for x in runs):.1f} | " if s.startswith("envelope") else "- | ")
            + (f"{max(_f(x['solve_time_p99_ms']) for x in runs):.1f} |" if closed else "- |"))
    return "\n".join(lines)


def target_table(t: dict, budget_ms: float) -> str:
    rows = [
        ("real airframe: runs below h_min − 0.5 m, paths not unflyable", f"{t['below_h_min_accepted']} of "
         f"{t['accepted']}", "0"),
        ("… below the terrain", f"{t['below_terrain_accepted']}", "0"),
        ("verdict and closed loop (escape) agree", f"{t['agree']} of {t['judged']} "
         f"({t['agree'] / max(t['judged'], 1):.0%})", "≥ 95 %"),
        ("median RMS / held optimum, flyable paths", f"{t['rms_flyable_vs_held_optimum']:.2f}", "≤ 1.10"),
        ("median RMS / pitch-free optimum, escape paths", f"{t['rms_escape_vs_free_optimum']:.2f}", "≤ 1.25"),
        ("failed solves, envelope closed loops", f"{t['failed_solves_envelope']}", "0"),
        (f"paths whose pitch-free optimum keeps h_min + {YARDSTICK_MARGIN_M:g} m: refused / below h_min − 0.5 m",
         f"{t['yardstick_refused']} / {t['yardstick_below']} of {t['yardstick_paths']}", "0 / 0"),
        ("point mass, default design: median RMS / optimum", f"{t['rms_point_mass_vs_optimum']:.2f}", "≤ 1.15"),
        ("point mass: failed solves", f"{t['failed_solves_point_mass']}", "0"),
        ("envelope: solve p99, median / worst run (ms)", f"{t['solve_p99_median_ms']:.1f} / "
         f"{t['solve_p99_worst_ms']:.1f}", "≤ 10"),
        ("envelope: largest emulated tick (ms)", f"{t['work_max_ms']:.1f}", f"≤ {budget_ms:.0f}"),
    ]
    return "\n".join(["| target | measured | goal |", "|---|---|---|"] + [f"| {a} | {b} | {c} |" for a, b, c in rows])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--campaign", default=str(ROOT / "config" / "campaign_steep.yaml"))
    ap.add_argument("--jobs", type=int)
    ap.add_argument("--out", default="out/bench_steep")
    ap.add_argument("--resume", action="store_true")
    ap.add_argument("--paths", type=int, metavar="K", help="only the first K random paths of each DEM")
    ap.add_argument("--markdown", metavar="FILE")
    args = ap.parse_args()
    spec = load_campaign(args.campaign)
    if args.paths is not None:  # the first K lines of every DEM (the generator draws them in order)
        spec = dataclasses.replace(spec, paths_args={**spec.paths_args, "count": args.paths}, dems=tuple(
            dataclasses.replace(e, paths_args={**e.paths_args, "count": args.paths}) for e in spec.dems))
    t0 = time.perf_counter()
    rows, _ = run_campaign(spec, Path(args.out) / "campaign", args.jobs, quiet=False, resume=args.resume, plot=False)
    wall = time.perf_counter() - t0
    h_min, budget_ms = spec.config.guidance.min_clearance_m, spec.config.guidance.tick_budget_s * 1e3
    paths = by_path(rows)
    dems = sorted({d for d, _ in paths}, key=lambda d: [e.name for e in spec.dems].index(d) if spec.dems else 0)
    parts, all_t = [], targets(paths, h_min)
    for dem in dems:
        mine = {k: v for k, v in paths.items() if k[0] == dem}
        now, before = verdict_counts(mine, h_min)
        counts = " / ".join(str(now.get(k, 0)) for k in ("flyable", "marginal", "escape", "unflyable"))
        counts_before = " / ".join(str(before.get(k, 0)) for k in ("flyable", "marginal", "escape", "unflyable"))
        parts.append(f"DEM `{dem}`: {len(mine)} paths; verdicts flyable / marginal / escape / unflyable "
                     f"{counts} (with no escape margin, escape whenever the pitch-free optimum keeps h_min: "
                     f"{counts_before}).\n\n" + setting_table(mine, h_min) + "\n\n"
                     + target_table(targets(mine, h_min), budget_ms))
    jobs = args.jobs or os.cpu_count()
    first = f", the first {args.paths} random paths of each DEM" if args.paths is not None else ""
    work_h = sum(_f(r.get("wall_s")) for r in rows if math.isfinite(_f(r.get("wall_s")))) / 3600.0
    kept = ", the runs of earlier invocations kept by --resume" if args.resume else ""
    foot = (f"{len(rows)} runs, {work_h:.1f} h of worker time (this invocation {wall / 60:.1f} min, {jobs} local "
            f"workers on {os.cpu_count()} cores{kept}), config/campaign_steep.yaml{first}. "
            f"DEMs: the bundled SRTM crop (USGS, public domain); "
            f"Arzler Alm, Tyrol (Land Tirol, data.tirol.gv.at, CC BY 4.0); Exploradores glacier, ASTER "
            f"(NASA/JAXA, via geoutils-data).")
    summary = target_table(all_t, budget_ms) + "\n\n" + foot
    per_dem = "\n\n".join(parts) + "\n\n" + foot
    print(per_dem + "\n\nAll DEMs:\n\n" + summary)
    out = Path(args.out)
    (out / "bench_steep.md").write_text(per_dem + "\n\nAll DEMs:\n\n" + summary + "\n")
    (out / "bench_steep.json").write_text(json.dumps({"targets": all_t, "wall_s": wall}, indent=2, default=str) + "\n")
    if args.markdown:
        write_markdown(args.markdown, {"bench_steep": summary, "bench_steep_dems": per_dem})
    return 0 if not any(r["error"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
