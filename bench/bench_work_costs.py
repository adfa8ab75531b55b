"""Calibration of the emulated tick budget: the CPU time of one iteration of each kind of solver work,
per prediction model, on this machine (core/params/solver.py WORK_COSTS reads the p95 column).

Each model flies a set of paths with the real-time iteration (`rti`, the default) and with the converged
SQP (`sqp`), unbounded, in this process; every stage of every solve gives (kind, iterations, CPU time)
(solvers/result.py StageResult.cpu_s: this process's CPU time, so other processes on a shared machine
change it little). Per kind: the number of iterations seen and the CPU time per iteration, median / p95 /
p99 / max, and the p95 against the median (the tail the emulated budget covers).

    python bench/bench_work_costs.py [--paths default,ridge,reversed,exploradores] [--markdown docs/envelope.md]
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.mission.closed_loop import guidance_controller, run_closed_loop  # noqa: E402
from tfnmpc_ros.core.params import load_config  # noqa: E402
from tfnmpc_ros.core.params.solver import WORK_COSTS  # noqa: E402
from tfnmpc_ros.core.terrain.floor import floor_for_fit  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_from_params  # noqa: E402

CONFIG = ROOT / "config"
EXPLORADORES = ROOT.parent / "shared" / "dems" / "patagonia_exploradores_dem.tif"
# The bench's paths: params files per name (the Exploradores line is a steep escape path of the shipped DEM).
PATHS = {"default": [], "ridge": [CONFIG / "ridge_path.yaml"], "reversed": [CONFIG / "ridge_reversed_path.yaml"],
         "exploradores": "exploradores"}
MODELS = {"point_mass": [], "envelope": [CONFIG / "truth_model.yaml", CONFIG / "envelope.yaml"]}


def exploradores_params(tmp: Path) -> Path:
    p = tmp / "exploradores.yaml"
    p.write_text("/**:\n  ros__parameters:\n    terrain:\n"
                 f"      dem_file: {EXPLORADORES}\n"
                 "      waypoints: [634076.58, 4849158.56, 632142.79, 4848648.24]\n")
    return p


def costs_of(files: list, solver: str, per: dict) -> None:
    """Fly the path of `files` with `solver`; append each stage's CPU time per iteration to per[kind]."""
    cfg = load_config(files)
    cfg = cfg.replace(guidance=dataclasses.replace(cfg.guidance, solver=solver))
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    floor = floor_for_fit(fit, cfg.terrain)

    def solve(*a, **k):
        sol = controller.ocp.solve(*a, **k)
        for st in sol.stages:
            if st.iterations > 0 and st.cpu_s > 0:
                per[st.solver].append(st.cpu_s / st.iterations)
        return sol

    controller = guidance_controller(cfg, fit.model, floor, solve=solve)
    run_closed_loop(cfg, fit.model, controller=controller, floor=floor)


def table(per_model: dict) -> str:
    lines = ["| model | kind | iterations | CPU ms per iteration: median | p95 | p99 | max | p95 / median | "
             "WORK_COSTS (ms) |", "|---|---|---|---|---|---|---|---|---|"]
    for model, per in per_model.items():
        for kind in sorted(per):
            v = np.asarray(per[kind]) * 1e3
            q = np.percentile(v, [50, 95, 99])
            used = WORK_COSTS[model].get(kind)
            lines.append(f"| {model} | {kind} | {v.size} | {q[0]:.2f} | {q[1]:.2f} | {q[2]:.2f} | {v.max():.2f} | "
                         f"{q[1] / q[0]:.1f} | {'-' if used is None else f'{used * 1e3:.2f}'} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--paths", default="default,ridge,reversed,exploradores")
    ap.add_argument("--markdown", help="write the table into this doc (block bench_work_costs)")
    args = ap.parse_args()
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        per_model = {}
        for model, base in MODELS.items():
            per = collections.defaultdict(list)
            for name in args.paths.split(","):
                path = PATHS[name]
                files = [*base, *(path if isinstance(path, list) else [exploradores_params(Path(tmp))])]
                for solver in ("rti", "sqp"):
                    print(f"{model} {name} {solver}", flush=True)
                    costs_of(files, solver, per)
            per_model[model] = per
    text = table(per_model)
    print(text)
    if args.markdown:
        write_markdown(Path(args.markdown), {"bench_work_costs": text + "\n\nFlown unbounded, in one process, "
                                             f"paths {args.paths}, each with rti and sqp."})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
