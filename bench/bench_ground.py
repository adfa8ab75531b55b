"""The ground is not the DEM: the guidance with the DEM only, with the range sensor and the terrain estimator, and
with perfect knowledge (the same guidance given the true ground as its DEM), over a true ground that is not the
DEM (truth.ground_*); on the point mass and the real airframe (config/truth_model.yaml + config/envelope.yaml),
over scenario S (config/ground_error.yaml) on the default path and config/ridge_path.yaml, and a campaign of
random paths x random error fields on the bundled DEM.

  python bench/bench_ground.py [--paths 30] [--length-m 1500.0] [--jobs 1] [--out out/bench_ground]
                               [--markdown docs/ground.md]

Rows per case: DEM-only (no sensor: the guidance of today), estimator (config/range_sensor.yaml: nadir and
forward beam), estimator with the main beam only, estimator with faults (5 % outliers and a 1 s dropout every
20 s), estimator looking ahead (the forward beam aimed AIM_M ahead, ALLOWANCE_M kept over ground not yet seen),
perfect knowledge (config/range_sensor.yaml over the true ground as the DEM). Every variant starts h_c
above the true ground. Metrics are the run metrics against the true ground: the sensor height error RMS
(h - ground - h_c), the share of the path within +-2 m of h_c, the smallest clearance and the ticks below h_min.
The campaign draws per path the error field's RMS in [3, 8] m, its correlation length in [200, 500] m, the bias
in [-3, 3] m, canopy patches up to 15 m tall over 5 % of the area, and a seed; a path counts ("eligible") where
the whole-path optimum of perfect knowledge (on the plan's grid, as the flyability verdict) keeps h_min + 2 m.
Writes OUT/ground.{md,json}, the figure of DEM, true ground, estimate and sensor height (scenario S, point mass)
to OUT/ground_estimate.png and, with --markdown, the block `bench_ground` of the doc and the figure to docs/img/.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.params import load_config  # noqa: E402

CONFIG = ROOT / "config"
VEHICLES = {"point mass": [], "real airframe": [CONFIG / "truth_model.yaml", CONFIG / "envelope.yaml"]}
PATHS = {"default": [], "ridge": [CONFIG / "ridge_path.yaml"]}
VARIANTS = ("dem", "estimator", "main_beam", "faults", "look_ahead", "look_ahead_faults", "perfect")
# The look-ahead variants: config/look_ahead.yaml's forward beam aimed ahead (range.forward_aim_m) and room kept
# over unseen ground where the DEM climbs too steeply for the vehicle to climb over what the beam finds
# (estimator.unseen_allowance_m, estimator.unseen_grade)
LOOK_AHEAD = load_config([CONFIG / "look_ahead.yaml"])
AIM_M, ALLOWANCE_M = LOOK_AHEAD.range.forward_aim_m, LOOK_AHEAD.estimator.unseen_allowance_m
LABELS = {"dem": "DEM only", "estimator": "estimator", "main_beam": "estimator, main beam only",
          "faults": "estimator, 5 % outliers + 1 s dropouts / 20 s",
          "look_ahead": f"estimator, forward beam aimed {AIM_M:g} m ahead, {ALLOWANCE_M:g} m unseen allowance",
          "look_ahead_faults": f"estimator, forward beam aimed {AIM_M:g} m ahead, {ALLOWANCE_M:g} m unseen "
                               "allowance, 5 % outliers + 1 s dropouts / 20 s",
          "perfect": "perfect knowledge"}
CAMPAIGN_VARIANTS = ("dem", "estimator", "faults", "look_ahead", "look_ahead_faults", "perfect")
KEYS = ("clearance_error_rms_m", "within_2m_share", "min_clearance_m", "steps_below_h_min", "solve_time_median_ms",
        "solve_time_p99_ms", "solver_failures", "reached_end")


def variant_config(config, variant: str):
    """The params of a knowledge variant over `config` (which holds the ground model)."""
    if variant == "dem":
        return config
    on = config.replace(estimator=dataclasses.replace(config.estimator, enabled=True))
    rng = dict(enabled=True, forward_beam=variant != "main_beam")
    if variant in ("faults", "look_ahead_faults"):
        rng.update(outlier_probability=0.05, dropout_period_s=20.0, dropout_duration_s=1.0)
    if variant in ("look_ahead", "look_ahead_faults"):
        rng.update(forward_aim_m=AIM_M)
        on = on.replace(estimator=dataclasses.replace(on.estimator, unseen_allowance_m=ALLOWANCE_M))
    return on.replace(range=dataclasses.replace(config.range, **rng))


def fly_variants(config, fit, variants=VARIANTS, keep_figure: Path | None = None) -> dict:
    """{variant: metrics} over the true ground of `config` along `fit`'s path."""
    from tfnmpc_ros.core.mission.ground_run import fly_over_ground, perfect_knowledge
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.ground import ground_for_fit

    ground = ground_for_fit(fit, config)
    floor = floor_for_fit(fit, config.terrain)
    out = {}
    for v in variants:
        c = variant_config(config, "estimator" if v == "perfect" else v)
        f, fl = perfect_knowledge(fit, config, ground) if v == "perfect" else (fit, floor)
        t0 = time.perf_counter()
        flight = fly_over_ground(c, f, fl, ground.at)
        m = metrics_for_run(flight.log, f, c, ground)
        out[v] = {k: m.get(k) for k in KEYS}
        out[v].update(wall_s=time.perf_counter() - t0, outliers_made=flight.sensor_outliers,
                      outliers_counted=flight.counters.get("range_outliers", 0))
        if keep_figure is not None and v == "estimator":
            from tfnmpc_ros.core.terrain.profile import dem_elevation_along
            from tfnmpc_ros.plots.figures import fig_ground

            p = flight.log.x[:, 0]
            fig_ground(keep_figure, p, dem_elevation_along(fit, p), ground.at(p), flight.log.x[:, 1],
                       config.guidance.clearance_m, flight.estimates[:, [1, 4, 3]],
                       title="Scenario S, default path, point mass: DEM, true ground, estimate (+-2 sigma), "
                             "sensor height")
    return out


def scenario_cases(out_dir: Path) -> list[dict]:
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    rows = []
    for vehicle, vfiles in VEHICLES.items():
        for path, pfiles in PATHS.items():
            config = load_config([*vfiles, *pfiles, CONFIG / "ground_error.yaml"])
            fit = fit_from_params(config.terrain, config.base_dir)
            fig = out_dir / "ground_estimate.png" if (vehicle, path) == ("point mass", "default") else None
            rows.append({"case": "scenario S", "path": path, "vehicle": vehicle,
                         "runs": fly_variants(config, fit, keep_figure=fig)})
            print(f"scenario S, {path}, {vehicle}: " + ", ".join(
                f"{v} {r['clearance_error_rms_m']:.2f} m / {100 * r['within_2m_share']:.0f} %"
                for v, r in rows[-1]["runs"].items()), flush=True)
    return rows


def campaign_ground(rng) -> dict:
    return dict(ground_error_sigma_m=float(rng.uniform(3.0, 8.0)),
                ground_error_correlation_m=float(rng.uniform(200.0, 500.0)),
                ground_bias_m=float(rng.uniform(-3.0, 3.0)), ground_patch_height_m=float(rng.uniform(0.0, 15.0)),
                ground_patch_share=0.05, ground_patch_size_m=40.0, ground_seed=int(rng.integers(0, 2 ** 31 - 1)))


def campaign_task(task: dict) -> dict:
    """One campaign path: its ground, the variants and whether perfect knowledge's optimum keeps h_min + 2 m."""
    from tfnmpc_ros.core.guidance.optimum import whole_path_optimum
    from tfnmpc_ros.core.mission.ground_run import perfect_knowledge
    from tfnmpc_ros.core.terrain.ground import ground_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_terrain

    base = load_config([])
    config = base.replace(truth=dataclasses.replace(base.truth, **task["ground"]))
    tp = config.terrain
    out = {"path": task["path"], "ground": task["ground"], "waypoints": task["waypoints"]}
    try:
        dem = task["dem"]
        fit = fit_terrain(dem, np.asarray(task["waypoints"]), tp.num_samples, tp.order, tp.check_spacing_m)
        ground = ground_for_fit(fit, config)
        known, floor = perfect_knowledge(fit, config, ground)
        g = config.guidance
        log, _s = whole_path_optimum(config, known.model, floor, step_s=g.plan_step_s, tol=1e-6,
                                     max_iterations=g.plan_max_iterations)
        keeps = float(np.min(log.x[:, 1] - ground.at(log.x[:, 0]))) if log.reached_end else -np.inf
        out.update(optimum_min_clearance_m=keeps, eligible=bool(keeps >= g.min_clearance_m + 2.0),
                   runs=fly_variants(config, fit, CAMPAIGN_VARIANTS))
    except Exception as exc:  # noqa: BLE001 - one bad path is recorded, not fatal
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def campaign(count: int, length_m: float, jobs: int, seed: int = 29) -> list[dict]:
    from tfnmpc_ros.app.campaign.spec import random_paths
    from tfnmpc_ros.core.terrain.profile import load_terrain_dem

    config = load_config([])
    dem = load_terrain_dem(config.terrain)[0]
    rng = np.random.default_rng(seed)
    tasks = [{"path": i, "waypoints": wp.tolist(), "ground": campaign_ground(rng), "dem": dem}
             for i, wp in enumerate(random_paths(dem, count, seed, length_m, 300.0))]
    rows = []
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for r in pool.map(campaign_task, tasks):
            rows.append(r)
            status = r.get("error") or (f"eligible {r['eligible']}, " + ", ".join(
                f"{v} {x['clearance_error_rms_m']:.2f} m / {x['steps_below_h_min']} low" for v, x in r["runs"].items()))
            print(f"campaign path {r['path']}: {status}", flush=True)
    return rows


def _fmt(r: dict) -> str:
    return (f"{r['clearance_error_rms_m']:.2f} | {100 * r['within_2m_share']:.1f} % | {r['min_clearance_m']:.1f} | "
            f"{r['steps_below_h_min']} | {r['solve_time_median_ms']:.2f} / {r['solve_time_p99_ms']:.1f}")


def scenario_table(rows: list[dict]) -> str:
    lines = ["| case | path | vehicle | guidance knows | sensor height error RMS (m) | within ±2 m of h_c | "
             "min clearance (m) | ticks below h_min | solve median / p99 (ms) |", "|---" * 9 + "|"]
    for row in rows:
        for v, r in row["runs"].items():
            lines.append(f"| {row['case']} | {row['path']} | {row['vehicle']} | {LABELS[v]} | {_fmt(r)} |")
    return "\n".join(lines)


def campaign_summary(rows: list[dict]) -> tuple[str, dict]:
    ok = [r for r in rows if "error" not in r]
    eligible = [r for r in ok if r["eligible"]]
    out = {"paths": len(rows), "errors": len(rows) - len(ok), "eligible": len(eligible)}
    lines = [f"{len(rows)} random paths ({out['errors']} failed to fly); {len(eligible)} eligible (perfect "
             "knowledge's whole-path optimum keeps h_min + 2 m above the true ground).", "",
             "| guidance knows | paths with ticks below h_min (eligible) | ticks below h_min (eligible) | "
             "median sensor height error RMS (m) | median share within ±2 m | smallest clearance (m) |",
             "|---|---|---|---|---|---|"]
    for v in CAMPAIGN_VARIANTS:
        runs = [r["runs"][v] for r in eligible]
        if not runs:
            continue
        low = [x["steps_below_h_min"] for x in runs]
        stats = {"paths_low": sum(1 for n in low if n), "ticks_low": int(sum(low)),
                 "rms_median": float(np.median([x["clearance_error_rms_m"] for x in runs])),
                 "share_median": float(np.median([x["within_2m_share"] for x in runs])),
                 "min_clearance": float(min(x["min_clearance_m"] for x in runs))}
        out[v] = stats
        lines.append(f"| {LABELS[v]} | {stats['paths_low']} | {stats['ticks_low']} | {stats['rms_median']:.2f} | "
                     f"{100 * stats['share_median']:.1f} % | {stats['min_clearance']:.1f} |")
    return "\n".join(lines), out


def targets(scenario: list[dict], camp: dict) -> tuple[str, list]:
    """The targets of docs/ground.md with their measured values: (markdown, [(name, value, bound, ok)])."""
    out = []
    for row in scenario:
        if row["path"] != "default":
            continue
        pk, runs = row["runs"]["perfect"], row["runs"]
        for v, slack in (("estimator", 1.0), ("faults", 1.1), ("look_ahead", 1.0), ("look_ahead_faults", 1.1)):
            rms_bound = slack * (1.5 * pk["clearance_error_rms_m"] + 0.3)
            share_bound = 0.85 * pk["within_2m_share"] / slack
            r = runs[v]
            out.append((f"{row['vehicle']}, {LABELS[v]}: sensor height RMS ≤ {slack:g} × (1.5 × perfect + 0.3 m)",
                        f"{r['clearance_error_rms_m']:.2f} m", f"{rms_bound:.2f} m",
                        r["clearance_error_rms_m"] <= rms_bound))
            out.append((f"{row['vehicle']}, {LABELS[v]}: ±2 m share ≥ 0.85 × perfect{' / 1.1' if slack > 1 else ''}",
                        f"{100 * r['within_2m_share']:.1f} %", f"{100 * share_bound:.1f} %",
                        r["within_2m_share"] >= share_bound))
    for v in ("estimator", "faults", "look_ahead", "look_ahead_faults"):
        if v in camp:
            out.append((f"campaign, {LABELS[v]}: ticks below h_min on the eligible paths = 0",
                        str(camp[v]["ticks_low"]), "0", camp[v]["ticks_low"] == 0))
    lines = ["| target | measured | bound | met |", "|---|---|---|---|"]
    lines += [f"| {n} | {v} | {b} | {'yes' if ok else 'NO'} |" for n, v, b, ok in out]
    return "\n".join(lines), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--paths", type=int, default=30, help="campaign paths (0: none)")
    ap.add_argument("--length-m", type=float, default=1500.0, help="length of each campaign path (m)")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes of the campaign")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "bench_ground")
    ap.add_argument("--markdown", type=Path, help="doc whose block bench_ground is replaced")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    scenario = scenario_cases(args.out)
    camp_rows = campaign(args.paths, args.length_m, args.jobs) if args.paths else []
    camp_text, camp = campaign_summary(camp_rows) if camp_rows else ("", {})
    target_text, met = targets(scenario, camp)
    body = (scenario_table(scenario) + "\n\nCampaign: " + camp_text + "\n\nTargets:\n\n" + target_text
            if camp_text else scenario_table(scenario) + "\n\nTargets:\n\n" + target_text)
    print(body)
    (args.out / "ground.md").write_text(body + "\n")
    (args.out / "ground.json").write_text(json.dumps({"scenario": scenario, "campaign": camp_rows, "summary": camp},
                                                     indent=1, default=str))
    if args.markdown:
        write_markdown(args.markdown, {"bench_ground": body})
        shutil.copy(args.out / "ground_estimate.png", ROOT / "docs" / "img" / "ground_estimate.png")
    return 0 if all(ok for *_x, ok in met) else 1


if __name__ == "__main__":
    sys.exit(main())
