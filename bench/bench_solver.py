"""Warm start against cold start: the guidance's solve time on the states of the default mission,
warm-started from the shifted previous solution and its multipliers (as flown) against a cold start
(reset before every solve: the baseline, measured in the same run on the same states).

    python bench/bench_solver.py [--steps K] [--solvers sqp,ipopt] [--markdown docs/performance.md]

The states are those of the closed loop of the default design (floor and path plan), flown first.
Prints absolute times and the ratios; --markdown FILE replaces the block bench_solver of FILE.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP  # noqa: E402
from tfnmpc_ros.core.guidance.plan import path_plan  # noqa: E402
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop  # noqa: E402
from tfnmpc_ros.core.params import Config  # noqa: E402
from tfnmpc_ros.core.terrain.floor import floor_for_fit  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_from_params  # noqa: E402


def timings(ocp, states, model, floor, plan, cold: bool) -> tuple[np.ndarray, np.ndarray]:
    """(solve times in ms, iterations) of one solve per state."""
    ms, its = [], []
    ocp.reset()
    for x in states:
        if cold:
            ocp.reset()
        sol = ocp.solve(x, model, floor=floor, plan=plan)
        ms.append(sol.solve_time_s * 1e3)
        its.append(sol.iterations)
    return np.array(ms), np.array(its)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="guidance ticks to time (default 300)")
    ap.add_argument("--solvers", default="sqp,ipopt", help="guidance.solver values to time (default sqp,ipopt)")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_solver block")
    args = ap.parse_args()
    cfg = Config()
    fit = fit_from_params(cfg.terrain)
    floor = floor_for_fit(fit, cfg.terrain)
    log = run_closed_loop(cfg, fit.model, end_m=args.steps * cfg.guidance.step_s * 25.0, floor=floor)
    states = log.x[:-1][:args.steps]
    plan = path_plan(cfg, fit.model, floor)
    rows = ["| solver | start | solve median / p99 / max (ms) | iterations median / max | "
            "cold start's median ÷ this median |", "|---|---|---|---|---|"]
    for solver in [s for s in args.solvers.split(",") if s]:
        c = dataclasses.replace(cfg.guidance, solver=solver)
        ocp = GuidanceOCP(cfg.vehicle, c, cfg.aero, cfg.truth.pitch_offset_rad)
        cold_ms, cold_it = timings(ocp, states, fit.model, floor, plan, cold=True)
        warm_ms, warm_it = timings(ocp, states, fit.model, floor, plan, cold=False)
        base = np.median(cold_ms)
        for name, ms, it in (("cold (baseline)", cold_ms, cold_it), ("warm (as flown)", warm_ms, warm_it)):
            print(f"{solver:6s} {name:16s} median {np.median(ms):7.3f} ms  p99 {np.percentile(ms, 99):7.3f} ms  "
                  f"max {ms.max():7.3f} ms  iterations {np.median(it):.0f} / {it.max()}  "
                  f"cold / this median {base / np.median(ms):.2f}")
            rows.append(f"| {solver} | {name} | {np.median(ms):.2f} / {np.percentile(ms, 99):.2f} / {ms.max():.1f} | "
                        f"{np.median(it):.0f} / {it.max()} | {base / np.median(ms):.1f} |")
    rows += ["", f"{len(states)} states of the default mission (default design: floor, path plan), each solved "
             "cold and warm by the same solver object; the warm pass solves them in flight order."]
    table = "\n".join(rows)
    print(table)
    if args.markdown:
        write_markdown(args.markdown, {"bench_solver": table})
    return 0


if __name__ == "__main__":
    sys.exit(main())
