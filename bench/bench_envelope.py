"""The envelope guidance's results table: the default, ridge and reversed ridge paths and a campaign of
random paths over the bundled DEM, all on the truth model, written into docs/envelope.md.

  python bench/bench_envelope.py [--paths 12] [--seed 7] [--length 800] [--jobs 2] [--markdown docs/envelope.md]

Per path: the point-mass guidance (the default design) and the envelope guidance with the attitude
held, with a 5° pitch band and with the escape, all flown on the truth model; the whole-path optimum
on the envelope model with the attitude held, with the 5° band and with the pitch free within the
escape band; the flyability verdict (core/mission/verdict.py). The campaign summary counts the
verdicts, how often the verdict agrees with the held-attitude closed loop (flyable or marginal <=> the
closed loop keeps h_min - 0.5 m), the flyable runs below h_min - 0.5 m, the median ratio of the closed
loop's RMS |h - h_r| to the optimum's on the flyable paths, and the same for the 5° band and the escape.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

NAMED = {"default": [], "ridge": ["config/ridge_path.yaml"], "reversed ridge": ["config/ridge_reversed_path.yaml"]}
TRUTH = ["config/truth_model.yaml"]
BAND_RAD = math.radians(5.0)
MARGIN_M = 2.0     # guidance.verdict_margin_m's default: flyable = the optimum keeps h_min + this
V_MAX_MPS = 30.0   # vehicle.max_speed_mps's default


def _metrics(log, fit, cfg) -> dict:
    from tfnmpc_ros.core.mission.metrics import metrics_for_run

    m = metrics_for_run(log, fit, cfg)
    keys = ("altitude_error_rms_m", "altitude_error_max_m", "within_2m_share", "min_clearance_m", "speed_max_mps",
            "solve_time_p99_ms", "solve_time_max_ms", "solver_failures", "ticks_escape", "pitch_offset_max_deg")
    return {k: m.get(k) for k in keys}


def run_path(task) -> dict:
    """All columns of one path (task: (name, params files, waypoints or None))."""
    from tfnmpc_ros.core.guidance.optimum import whole_path_optimum
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
    from tfnmpc_ros.core.mission.verdict import envelope_config, verdict
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    name, files, waypoints = task
    cfg = load_config([ROOT / f for f in TRUTH + files])
    if waypoints is not None:
        cfg = cfg.replace(terrain=dataclasses.replace(cfg.terrain, waypoints=tuple(np.ravel(waypoints))))
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    floor = floor_for_fit(fit, cfg.terrain)
    env = load_config([ROOT / f for f in TRUTH + files + ["config/envelope.yaml"]])  # as a user flies it
    # the attitude held: no escape (bench_escape.py flies that)
    env = env.replace(terrain=cfg.terrain, guidance=dataclasses.replace(env.guidance, escape=False))
    out = {"name": name}
    out["point_mass"] = _metrics(run_closed_loop(cfg, fit.model, floor=floor), fit, cfg)
    out["held"] = _metrics(run_closed_loop(env, fit.model, floor=floor), fit, env)
    for key, change in (("band5_cl", {"pitch_band_rad": BAND_RAD}), ("escape_cl", {"escape": True})):
        c = env.replace(guidance=dataclasses.replace(env.guidance, **change))
        out[key] = _metrics(run_closed_loop(c, fit.model, floor=floor), fit, c)
    for key, c in (("optimum", envelope_config(cfg)), ("band5", envelope_config(cfg, BAND_RAD)),
                   ("free", envelope_config(cfg, cfg.guidance.escape_pitch_rad))):
        log, _ = whole_path_optimum(c, fit.model, floor)
        out[key] = _metrics(log, fit, c) if bool(log.success.all()) and log.reached_end else None
    v = verdict(cfg, fit, floor)
    out["verdict"], out["h_min"] = v.level, cfg.guidance.min_clearance_m
    out["escape_clearance"] = v.min_clearance_escape_m
    return out


def _cell(m, keys=("rms", "share", "clr", "vmax", "p99")) -> str:
    if m is None:
        return "no optimum"
    parts = {"rms": f"{m['altitude_error_rms_m']:.2f} / {m['altitude_error_max_m']:.1f} m",
             "share": f"±2 m {100 * m['within_2m_share']:.0f} %", "clr": f"min clr {m['min_clearance_m']:.1f} m",
             "vmax": f"V max {m['speed_max_mps']:.1f}",
             "p99": f"p99 / max {m['solve_time_p99_ms']:.1f} / {m['solve_time_max_ms']:.0f} ms, "
                    f"{m['solver_failures']} failed"}
    return "<br>".join(parts[k] for k in keys if not (k == "p99" and m.get("solve_time_p99_ms") is None
                                                     or k == "p99" and not np.isfinite(m["solve_time_p99_ms"])))


def path_table(rows) -> str:
    head = ("| path | point-mass guidance, truth model | envelope guidance, attitude held, truth model | "
            "optimum, attitude held | optimum, 5° pitch band | verdict |\n|---|---|---|---|---|---|\n")
    lines = [f"| {r['name']} | {_cell(r['point_mass'])} | {_cell(r['held'])} | {_cell(r['optimum'])} | "
             f"{_cell(r['band5'])} | {r['verdict']} |" for r in rows]
    return head + "\n".join(lines)


def agrees(r) -> bool:
    """The verdict agrees with the held-attitude closed loop (module docstring)."""
    kept = r["held"]["min_clearance_m"] >= r["h_min"] - 0.5
    return kept == (r["verdict"] in ("flyable", "marginal"))


def campaign_summary(rows) -> str:
    levels = {k: sum(r["verdict"] == k for r in rows) for k in ("flyable", "marginal", "escape", "unflyable")}
    flyable = [r for r in rows if r["verdict"] == "flyable"]
    below = sum(r["held"]["min_clearance_m"] < r["h_min"] - 0.5 for r in flyable)
    ratios = [r["held"]["altitude_error_rms_m"] / r["optimum"]["altitude_error_rms_m"] for r in flyable
              if r["optimum"] and r["optimum"]["altitude_error_rms_m"] > 0]
    band_ok = sum(r["band5"] is not None and r["band5"]["min_clearance_m"] >= r["h_min"] for r in rows)
    held_ok = sum(r["optimum"] is not None and r["optimum"]["min_clearance_m"] >= r["h_min"] for r in rows)
    p99 = max(r["held"]["solve_time_p99_ms"] for r in rows)
    fails = sum(r["held"]["solver_failures"] for r in flyable)
    band = [r for r in rows if r["band5"] is not None and r["band5"]["min_clearance_m"] >= r["h_min"] + MARGIN_M]
    band_below = sum(r["band5_cl"]["min_clearance_m"] < r["h_min"] - 0.5 for r in band)
    band_rms = [r["band5_cl"]["altitude_error_rms_m"] / r["band5"]["altitude_error_rms_m"] for r in band
                if r["band5"]["altitude_error_rms_m"] > 0]
    band_share = [r["band5_cl"]["within_2m_share"] / r["band5"]["within_2m_share"] for r in band
                  if r["band5"]["within_2m_share"] > 0]
    free = [r for r in rows if r["free"] is not None and r["free"]["min_clearance_m"] >= r["h_min"]]
    esc_below = sum(r["escape_cl"]["min_clearance_m"] < 0.0 for r in free)
    esc_hmin = sum(r["escape_cl"]["min_clearance_m"] < r["h_min"] - 0.5 for r in free)
    v_max = max(r["escape_cl"]["speed_max_mps"] for r in rows)
    median = lambda v: f"{np.median(v):.2f} ({len(v)} paths)" if v else "no path"  # noqa: E731
    return "\n".join([
        "| campaign | value |", "|---|---|",
        f"| paths | {len(rows)} |",
        "| verdicts flyable / marginal / escape / unflyable | " + " / ".join(str(levels[k]) for k in levels) + " |",
        f"| verdict agrees with the held-attitude closed loop | {sum(map(agrees, rows))} of {len(rows)} |",
        f"| flyable paths whose closed loop goes below h_min - 0.5 m | {below} |",
        f"| median RMS closed loop / optimum, flyable paths | "
        f"{np.median(ratios):.2f} ({len(ratios)} paths) |" if ratios else "| median RMS ratio | no flyable path |",
        f"| failed solves on flyable paths (closed loop) | {fails} |",
        f"| largest solve p99, held-attitude closed loop | {p99:.1f} ms |",
        f"| paths whose optimum keeps h_min: attitude held / 5° band | {held_ok} / {band_ok} |",
        f"| 5° band: paths whose optimum keeps h_min + {MARGIN_M:.0f} m (flyable with the band) | {len(band)} |",
        f"| 5° band: of those, closed loops below h_min - 0.5 m | {band_below} |",
        f"| 5° band: median RMS closed loop / optimum; median ±2 m share closed loop / optimum | "
        f"{median(band_rms)}; {median(band_share)} |",
        f"| escape: paths whose free-pitch optimum keeps h_min | {len(free)} |",
        f"| escape: of those, closed loops below the terrain / below h_min - 0.5 m | {esc_below} / {esc_hmin} |",
        f"| escape: largest V_T of every closed loop (V_max {V_MAX_MPS:.0f} m/s, soft) | {v_max:.2f} m/s |",
        f"| escape: closed loops with escape ticks; largest pitch offset | "
        f"{sum(r['escape_cl']['ticks_escape'] > 0 for r in rows)}; "
        f"{max(r['escape_cl']['pitch_offset_max_deg'] for r in rows):.1f}° |",
    ])


def main() -> int:
    from tfnmpc_ros.app.campaign.spec import random_paths
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.terrain.profile import load_terrain_dem

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", type=int, default=12, help="random paths of the campaign (default 12)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--length", type=float, default=800.0, help="length of the random paths (m)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--markdown", metavar="FILE", help="write the tables into FILE's bench_envelope blocks")
    args = ap.parse_args()
    cfg = load_config([ROOT / f for f in TRUTH])
    dem, _ = load_terrain_dem(cfg.terrain, cfg.base_dir)
    lines = random_paths(dem, args.paths, args.seed, args.length, 200.0)
    tasks = [(n, f, None) for n, f in NAMED.items()] + [(f"random {i + 1}", [], w) for i, w in enumerate(lines)]
    with ProcessPoolExecutor(args.jobs) as pool:
        rows = list(pool.map(run_path, tasks))
    named, campaign = rows[:len(NAMED)], rows[len(NAMED):]
    tables = {"bench_envelope_paths": path_table(named),
              "bench_envelope_campaign": campaign_summary(campaign) + "\n\n<details><summary>every path of the "
              "campaign</summary>\n\n" + path_table(campaign) + "\n\n</details>"}
    for t in tables.values():
        print(t, "\n")
    if args.markdown:
        note = (f"\n\nCampaign: {args.paths} random {args.length:.0f} m paths over the bundled DEM, seed "
                f"{args.seed}, truth model in still air.")
        tables["bench_envelope_campaign"] += note
        write_markdown(args.markdown, tables)
    return 0


if __name__ == "__main__":
    sys.exit(main())
