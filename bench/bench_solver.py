"""Guidance solve time on the default mission, warm-started (as flown) against a cold-start baseline
measured in the same run on the same states. Prints absolute times and the ratio.

    python bench/bench_solver.py [--steps K]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP  # noqa: E402
from tfnmpc_ros.core.params import Config  # noqa: E402
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_from_params  # noqa: E402


def stats(ms: np.ndarray) -> str:
    return f"median {np.median(ms):7.3f} ms  p99 {np.percentile(ms, 99):7.3f} ms  max {ms.max():7.3f} ms"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=300, help="guidance ticks to time (default 300)")
    args = ap.parse_args()
    cfg = Config()
    fit = fit_from_params(cfg.terrain)
    t0 = time.perf_counter()
    ocp = GuidanceOCP(cfg.vehicle, cfg.guidance)
    build_s = time.perf_counter() - t0
    log = run_closed_loop(cfg, fit.model, end_m=args.steps * 0.1 * 25.0)
    states = log.x[:-1]
    warm, cold = [], []
    for x in states:
        warm.append(ocp.solve(x, fit.model).solve_time_s)
    cold_ocp = GuidanceOCP(cfg.vehicle, cfg.guidance)
    for x in states:
        cold_ocp.reset()
        cold.append(cold_ocp.solve(x, fit.model).solve_time_s)
    warm_ms, cold_ms = np.array(warm) * 1e3, np.array(cold) * 1e3
    print(f"OCP build: {build_s * 1e3:.0f} ms; {len(states)} ticks of the default mission")
    print(f"cold start (baseline): {stats(cold_ms)}")
    print(f"warm start (flown)   : {stats(warm_ms)}")
    print(f"ratio warm/cold median: {np.median(warm_ms) / np.median(cold_ms):.3f}")
    print(f"real-time margin: median solve uses {np.median(warm_ms) / 100.0:.1%} of the 100 ms tick")
    return 0


if __name__ == "__main__":
    sys.exit(main())
