"""The terrain estimator's cost: one range reading fused, one estimate handed to a solve, and what the estimated
ground adds to filling the OCP's parameters, against the guidance's own solve measured in the same run.

  python bench/bench_estimator.py [--readings 20000] [--markdown docs/ground.md]

The estimator (config/range_sensor.yaml: two beams at 25 Hz) is fed the readings of a vehicle flying scenario S
(config/ground_error.yaml) along the default path at h_c above the DEM; the sensor's own work (ray casting) is
done before the clock starts. Per reading: the time of add_reading + fusion (the filter's propagation, gate and
update) divided by the readings; per tick: estimate() (the monitors, the snapshot), the estimated floor's window
and G of the OCP's floor window. The baseline is the median guidance solve of the default path (point mass, the
default solver) in the same run: the ratio says what share of a tick the estimator takes. Writes the block
`bench_estimator` of the doc with --markdown.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.params import load_config  # noqa: E402

CONFIG = ROOT / "config"


def readings_of_a_flight(config, fit, count: int):
    """(poses [(stamp, x)], readings [RangeReading]) of `count` readings along the path, h_c above the DEM."""
    from tfnmpc_ros.core.terrain.ground import ground_for_fit
    from tfnmpc_ros.core.terrain.profile import dem_elevation_along
    from tfnmpc_ros.core.vehicle.range_sensor import RangeSensor

    sensor = RangeSensor(config.range, ground_for_fit(fit, config).at)
    beams = len(config.range.beam_angles_rad)
    steps = count // beams
    poses, readings = [], []
    for j in range(steps):
        p = (25.0 * j * sensor.period_s) % (fit.model.length_m - 300.0)
        x = np.array([p, float(dem_elevation_along(fit, p)) + config.guidance.clearance_m, 25.0, 0.0])
        poses.append((j * sensor.period_ns, x))
        readings.extend(sensor.read(j, p, x[1], 0.0))
    return poses, readings


def time_estimator(config, fit, floor, poses, readings) -> dict:
    from tfnmpc_ros.core.mission.ground_run import prior_for_fit
    from tfnmpc_ros.core.terrain.estimator import TerrainEstimator

    est = TerrainEstimator(config)
    est.set_prior(prior_for_fit(fit, floor))
    per_step = len(readings) // len(poses)
    ticks_every = round(config.guidance.step_s / (poses[1][0] - poses[0][0]) * 1e9)
    fuse_s = estimate_s = fill_s = 0.0
    n_ticks = 0
    nf = config.guidance.floor_window_points
    for j, (stamp, x) in enumerate(poses):
        t0 = time.perf_counter()
        est.add_pose(stamp, x)
        for r in readings[j * per_step:(j + 1) * per_step]:
            est.add_reading(r)
        est._fuse_held(stamp)
        fuse_s += time.perf_counter() - t0
        if j % ticks_every == 0:
            t0 = time.perf_counter()
            g = est.estimate(stamp, x)
            estimate_s += time.perf_counter() - t0
            t0 = time.perf_counter()
            f0, _table = g.floor.window(float(x[0]), nf)
            g.offset_at(f0 + floor.spacing_m * np.arange(nf))
            fill_s += time.perf_counter() - t0
            n_ticks += 1
    return {"per_reading_ms": 1e3 * fuse_s / len(readings), "estimate_ms": 1e3 * estimate_s / n_ticks,
            "window_ms": 1e3 * fill_s / n_ticks, "readings": len(readings), "ticks": n_ticks,
            "fused": est.counters.fused}


def baseline_solve_ms(config, fit, floor) -> float:
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop

    log = run_closed_loop(load_config([]), fit.model, floor=floor, end_m=1000.0)
    return float(np.median(log.solve_time_s)) * 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readings", type=int, default=20000)
    ap.add_argument("--markdown", type=Path)
    args = ap.parse_args(argv)
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    config = load_config([CONFIG / "ground_error.yaml", CONFIG / "range_sensor.yaml"])
    fit = fit_from_params(config.terrain)
    floor = floor_for_fit(fit, config.terrain)
    poses, readings = readings_of_a_flight(config, fit, args.readings)
    m = time_estimator(config, fit, floor, poses, readings)
    solve_ms = baseline_solve_ms(config, fit, floor)
    tick_ms = m["estimate_ms"] + m["window_ms"] + m["per_reading_ms"] * len(readings) / m["ticks"]
    lines = ["| what | time (ms) | ÷ median guidance solve |", "|---|---|---|",
             f"| one range reading fused (add_reading + propagation, gate, update) | {m['per_reading_ms']:.4f} | "
             f"{m['per_reading_ms'] / solve_ms:.3f} |",
             f"| one estimate for a solve (monitors, snapshot) | {m['estimate_ms']:.4f} | "
             f"{m['estimate_ms'] / solve_ms:.3f} |",
             f"| the estimated floor window and G of one solve | {m['window_ms']:.4f} | "
             f"{m['window_ms'] / solve_ms:.3f} |",
             f"| all of it per 0.1 s tick ({len(readings) / m['ticks']:.0f} readings) | {tick_ms:.4f} | "
             f"{tick_ms / solve_ms:.3f} |",
             f"| baseline: median guidance solve, default path, point mass | {solve_ms:.3f} | 1.000 |"]
    table = "\n".join(lines) + (f"\n\n{m['readings']} readings ({m['fused']} fused), {m['ticks']} estimates; the "
                                "target is at most 0.1 ms per reading.")
    print(table)
    if args.markdown:
        write_markdown(args.markdown, {"bench_estimator": table})
    return 0 if m["per_reading_ms"] <= 0.1 else 1


if __name__ == "__main__":
    sys.exit(main())
