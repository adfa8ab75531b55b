"""The envelope guidance with the attitude held, with a 5° pitch band and with the escape, on the truth
model, against the optimum of the same model; written into docs/envelope.md.

  python bench/bench_escape.py [--jobs 2] [--solver sqp] [--markdown docs/envelope.md]

Rows: the default, ridge and reversed ridge paths and a synthetic 65 m step (15 m logistic width, on
a flat 700 m path: the held-attitude optimum keeps 3 m there, below h_min). Columns: the closed loop
(config/truth_model.yaml + config/envelope.yaml, guidance.solver as given) with the attitude held,
with guidance.pitch_band_rad = 5°, and with guidance.escape on (band 0, escape to
guidance.escape_pitch_rad); the whole-path optimum with the attitude held, with the 5° band and with
the pitch free within the escape band; the verdict. Each cell: RMS / max |h - h_r|, the share of the
path within ±2 m of h_r flown inside the band (the sensor metric), the minimum clearance, V_T max, the
escape ticks and the largest pitch offset, the solve p99 / max.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

NAMED = {"default": [], "ridge": ["config/ridge_path.yaml"], "reversed ridge": ["config/ridge_reversed_path.yaml"]}
FILES = ["config/truth_model.yaml", "config/envelope.yaml"]
BAND_RAD = math.radians(5.0)
STEP_M = 65.0
KEYS = ("altitude_error_rms_m", "altitude_error_max_m", "within_2m_share", "min_clearance_m", "speed_max_mps",
        "solve_time_p99_ms", "solve_time_max_ms", "solver_failures", "ticks_escape", "pitch_offset_max_deg")


def step_params(folder: Path) -> Path:
    """A params file of the synthetic step (module docstring): the DEM and the path over it."""
    x = np.arange(0.0, 2000.0, 10.0)
    z = 100.0 + STEP_M / (1.0 + np.exp(-(x - 700.0) / 15.0))
    dem = folder / "step.npz"
    np.savez(dem, elevation=np.tile(z, (40, 1)), x0=0.0, y0=200.0, dx=10.0, dy=-10.0, crs="EPSG:32633")
    params = folder / "step.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n"
                      f"      dem_file: {dem}\n      waypoints: [300.0, 100.0, 1000.0, 100.0]\n"
                      "      vertical_datum: EPSG:5773\n")
    return params


def run_path(task) -> dict:
    """Every column of one path (task: (name, params files, solver))."""
    from tfnmpc_ros.core.guidance.optimum import whole_path_optimum
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.mission.verdict import envelope_config, verdict
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params
    from tfnmpc_ros.core.vehicle.simulator import make_model

    name, files, solver = task
    cfg = load_config([ROOT / f for f in FILES] + [f if Path(f).is_absolute() else ROOT / f for f in files])
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    floor = floor_for_fit(fit, cfg.terrain)
    out = {"name": name, "h_min": cfg.guidance.min_clearance_m}
    for key, change in (("held", {"escape": False}), ("band5", {"pitch_band_rad": BAND_RAD, "escape": False}),
                        ("escape", {"escape": True})):
        c = cfg.replace(guidance=dataclasses.replace(cfg.guidance, solver=solver, **change))
        m = metrics_for_run(run_closed_loop(c, fit.model, model=make_model(c), floor=floor), fit, c)
        out[key] = {k: m.get(k) for k in KEYS}
    g = cfg.guidance
    for key, band in (("opt_held", 0.0), ("opt_band5", BAND_RAD), ("opt_free", g.escape_pitch_rad)):
        c = envelope_config(cfg, band)
        log, _ = whole_path_optimum(c, fit.model, floor)
        ok = bool(log.success.all()) and log.reached_end
        out[key] = {k: metrics_for_run(log, fit, c).get(k) for k in KEYS} if ok else None
    out["verdict"] = verdict(cfg, fit, floor).level
    return out


def _cell(m) -> str:
    if m is None:
        return "no optimum"
    text = [f"{m['altitude_error_rms_m']:.2f} / {m['altitude_error_max_m']:.1f} m",
            f"±2 m {100 * m['within_2m_share']:.0f} %", f"min clr {m['min_clearance_m']:.1f} m",
            f"V max {m['speed_max_mps']:.1f}"]
    if m.get("ticks_escape") is not None:  # a closed loop; without a pitch input the attitude is held
        pitch = m.get("pitch_offset_max_deg") or 0.0
        text.append(f"escape {m['ticks_escape']} ticks, pitch max {pitch:.1f}°")
    if m.get("solve_time_p99_ms") is not None and np.isfinite(m["solve_time_p99_ms"]):
        text.append(f"p99 / max {m['solve_time_p99_ms']:.0f} / {m['solve_time_max_ms']:.0f} ms, "
                    f"{m['solver_failures']} failed")
    return "<br>".join(text)


def table(rows) -> str:
    head = ("| path | attitude held | 5° pitch band | escape (band 0, up to 10°) | optimum, held | optimum, 5° band "
            "| optimum, pitch free | verdict |\n|---|---|---|---|---|---|---|---|\n")
    return head + "\n".join(
        f"| {r['name']} | " + " | ".join(_cell(r[k]) for k in ("held", "band5", "escape", "opt_held", "opt_band5",
                                                                "opt_free")) + f" | {r['verdict']} |"
        for r in rows)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--solver", default="sqp", help="guidance.solver of the closed loops (default sqp)")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_escape block")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tasks = [(n, f, args.solver) for n, f in NAMED.items()]
        tasks.append((f"{STEP_M:.0f} m step (synthetic)", [str(step_params(Path(tmp)))], args.solver))
        with ProcessPoolExecutor(args.jobs) as pool:
            rows = list(pool.map(run_path, tasks))
    text = table(rows)
    print(text)
    if args.markdown:
        write_markdown(args.markdown, {"bench_escape": text + f"\n\nClosed loops on guidance.solver = {args.solver}."})
    return 0


if __name__ == "__main__":
    sys.exit(main())
