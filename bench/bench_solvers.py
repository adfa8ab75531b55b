"""Solver back-ends of the guidance: IPOPT (the baseline) vs converged SQP vs RTI, one run.

Every solver flies its own closed loop of the whole path with its own GuidanceOCP (core/guidance/ocp.py: warm
start from the shifted previous solution and its multipliers, path plan, floor), the loops
interleaved tick by tick (tick k of every solver before tick k+1 of any), so the machine's load hits
all of them alike and the ratios are meaningful on a busy machine. Plant: the point mass (core/vehicle/simulator.py
Simulator), the solver's u_0 held over the tick.

Designs: paper (GuidanceParams.paper_design(): uniform 2 s grid, no floor, no plan) and safe (the
defaults: non-uniform 15.8 s grid, floor, path plan). Paths: default, paper_scenario
(config/paper_scenario.yaml, the paper's Fig 3 conditions), ridge (config/ridge_path.yaml).

Output: a table per design and path (per-solve median / p95 / p99 / max in ms, iterations median /
max, failures, solver time of the flight, RMS |h - h_r|, max |u - u_ipopt|, ratios IPOPT / solver
at p99 and median), the in-process closed loop of `tfnmpc run` (core/mission/closed_loop.run_closed_loop, plan and
fallback included) per solver, the step time against N = 10, 20, 40, 80 (safe design on a uniform
0.1 s grid), the build times, and JSON (--json, default out/bench_solvers.json).

    python bench/bench_solvers.py [--designs paper,safe] [--paths default,paper_scenario,ridge]
                                  [--sweep 10,20,40,80] [--no-run] [--markdown docs/performance.md]

--markdown FILE replaces the blocks bench_solvers, bench_solvers_run and bench_solvers_sweep of FILE
with this run's tables.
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.guidance import solvers as S  # noqa: E402
from tfnmpc_ros.core.guidance.ocp import GuidanceOCP  # noqa: E402
from tfnmpc_ros.core.guidance.plan import path_plan  # noqa: E402
from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state  # noqa: E402
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop  # noqa: E402
from tfnmpc_ros.core.params import load_config  # noqa: E402
from tfnmpc_ros.core.terrain.floor import floor_for_fit  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_from_params  # noqa: E402
from tfnmpc_ros.core.vehicle.simulator import PointMassModel, Simulator  # noqa: E402

SOLVERS = ("ipopt", "sqp", "rti")
PATHS = {"default": [], "paper_scenario": [str(ROOT / "config" / "paper_scenario.yaml")],
         "ridge": [str(ROOT / "config" / "ridge_path.yaml")]}


def design_config(config, design: str, solver: str, N: int | None = None):
    g = config.guidance.paper_design() if design == "paper" else config.guidance
    if N is not None:  # the sweep: N steps of 0.1 s with the floor, no plan
        g = dataclasses.replace(g, horizon_steps=N, fine_steps=N, plan_enabled=False)
    return dataclasses.replace(config, guidance=dataclasses.replace(g, solver=solver))


def build_all(configs: dict):
    out, build_s = {}, {}
    for name, cfg in configs.items():
        t0 = time.perf_counter()
        out[name] = GuidanceOCP(cfg.vehicle, cfg.guidance, cfg.aero, cfg.truth.pitch_offset_rad)
        build_s[name] = time.perf_counter() - t0
    return out, build_s


def interleaved_loops(ocps: dict, cfg, fit, floor, plan, steps: int):
    """Closed loops of all solvers, interleaved per tick."""
    sim = Simulator(PointMassModel(cfg.vehicle), cfg.guidance.step_s, cfg.sim.substeps)
    x0 = initial_guidance_state(cfg, fit.model)
    use_floor = floor if cfg.guidance.floor_enabled else None
    st = {n: {"x": x0.copy(), "t": [], "it": [], "ok": [], "X": [x0.copy()], "U": []} for n in ocps}
    for _ in range(steps):
        for name, ocp in ocps.items():
            s = st[name]
            if s["x"][0] >= fit.model.length_m:
                continue
            sol = ocp.solve(s["x"], fit.model, floor=use_floor, plan=plan)
            s["x"] = sim.advance(s["x"], sol.u0, cfg.guidance.step_s)
            s["t"].append(sol.solve_time_s)
            s["it"].append(sol.iterations)
            s["ok"].append(sol.success)
            s["X"].append(s["x"].copy())
            s["U"].append(sol.u0.copy())
    return st


def summary(s, fit, h_c, ref_U=None, skip: int = 0):
    """`skip`: leave out the first ticks (the sweep's short loops: the cold start would be their p99)."""
    ms = np.array(s["t"][skip:]) * 1e3
    X, U = np.array(s["X"]), np.array(s["U"])
    err = X[:, 1] - (np.asarray(fit.model.h_t(X[:, 0])) + h_c)
    out = {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
           "p99_ms": float(np.percentile(ms, 99)), "max_ms": float(ms.max()),
           "iter_median": float(np.median(s["it"])), "iter_max": int(np.max(s["it"])),
           "failures": int(len(s["ok"]) - sum(s["ok"])), "solver_time_s": float(ms.sum() / 1e3),
           "rms_h_err_m": float(np.sqrt(np.mean(err ** 2))), "ticks": len(ms)}
    if ref_U is not None:
        n = min(len(U), len(ref_U))
        out["max_du_vs_ipopt_n"] = float(np.abs(U[:n] - ref_U[:n]).max())
    return out


def print_table(title, rows):
    print(f"\n{title}")
    print(f"{'solver':7s} {'median':>7s} {'p95':>7s} {'p99':>7s} {'max':>7s} {'iters':>7s} {'fail':>4s} "
          f"{'solver s':>8s} {'RMS m':>7s} {'|du| N':>8s} {'p99 x':>6s} {'med x':>6s}")
    base = rows.get("ipopt")
    for name, r in rows.items():
        ratio_p99 = base["p99_ms"] / r["p99_ms"] if base else float("nan")
        ratio_med = base["median_ms"] / r["median_ms"] if base else float("nan")
        r["p99_ratio"], r["median_ratio"] = ratio_p99, ratio_med
        print(f"{name:7s} {r['median_ms']:7.3f} {r['p95_ms']:7.3f} {r['p99_ms']:7.3f} {r['max_ms']:7.1f} "
              f"{r['iter_median']:3.0f}/{r['iter_max']:<3d} {r['failures']:4d} {r['solver_time_s']:8.3f} "
              f"{r['rms_h_err_m']:7.3f} {r.get('max_du_vs_ipopt_n', 0.0):8.1e} {ratio_p99:6.1f} {ratio_med:6.1f}")


def markdown(rep: dict) -> dict[str, str]:
    """The docs' tables of one report: per-solve rows, the in-process run, the N sweep."""
    out = ["| design, path | solver | median | p95 | p99 | max | iterations med/max | failures | solver s (flight) | "
           "RMS m | max \\|Δu\\| vs IPOPT (N) | p99 ratio | median ratio |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, rows in rep["closed_loop"].items():
        for i, (name, r) in enumerate(rows.items()):
            base = rows.get("ipopt", r)
            du = f"{r['max_du_vs_ipopt_n']:.1e}" if "max_du_vs_ipopt_n" in r else "–"
            out.append(f"| {key.replace('/', ', ') if i == 0 else ''} | {name} | {r['median_ms']:.2f} | "
                       f"{r['p95_ms']:.2f} | {r['p99_ms']:.2f} | {r['max_ms']:.1f} | {r['iter_median']:.0f} / "
                       f"{r['iter_max']} | {r['failures']} | {r['solver_time_s']:.2f} | "
                       f"{r['rms_h_err_m']:.3f} | {du} | "
                       f"{base['p99_ms'] / r['p99_ms']:.1f} | {base['median_ms'] / r['median_ms']:.1f} |")
    tables = {"bench_solvers": "\n".join(out)}
    if rep.get("run"):
        base = rep["run"].get("ipopt")
        run = ["| solver | wall s | solver s | failed solves | wall ÷ IPOPT's |", "|---|---|---|---|---|"]
        run += [f"| {n} | {r['wall_s']:.2f} | {r['solver_time_s']:.2f} | {r['failures']} | "
                f"{r['wall_s'] / base['wall_s']:.2f} |" if base else
                f"| {n} | {r['wall_s']:.2f} | {r['solver_time_s']:.2f} | {r['failures']} | – |"
                for n, r in rep["run"].items()]
        tables["bench_solvers_run"] = "\n".join(run)
    if rep.get("sweep"):
        names = [n for n in next(iter(rep["sweep"].values())) if n != "build_s"]
        sweep = ["| N | " + " | ".join(f"{n} median / p99 (ms)" for n in names) + " | build s ("
                 + ", ".join(names) + ") |", "|---|" + "---|" * (len(names) + 1)]
        for N, rows in rep["sweep"].items():
            sweep.append(f"| {N} | " + " | ".join(f"{rows[n]['median_ms']:.2f} / {rows[n]['p99_ms']:.2f}"
                                                 for n in names)
                         + " | " + ", ".join(f"{rows['build_s'][n]:.1f}" for n in names) + " |")
        tables["bench_solvers_sweep"] = "\n".join(sweep)
    return tables


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=0, help="ticks per closed loop (default: whole path)")
    ap.add_argument("--paths", default="default,paper_scenario,ridge")
    ap.add_argument("--designs", default="paper,safe")
    ap.add_argument("--solvers", default=",".join(SOLVERS))
    ap.add_argument("--sweep", default="10,20,40,80", help="horizon lengths N for the step-time sweep ('' skips)")
    ap.add_argument("--sweep-steps", type=int, default=150)
    ap.add_argument("--no-run", action="store_true", help="skip the in-process `tfnmpc run` loops")
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_solvers.json"))
    ap.add_argument("--markdown", metavar="FILE", help="write the tables into FILE's bench_solvers* blocks")
    args = ap.parse_args()
    names = [n for n in args.solvers.split(",") if n]
    report = {"machine": {"cpus": os.cpu_count(), "load_avg_start": os.getloadavg(),
                          "python": platform.python_version()},
              "cache_dir": str(S.cache_dir()), "closed_loop": {}, "run": {}, "sweep": {}, "build_s": {}}
    data = {}
    for pname in [n for n in args.paths.split(",") if n]:
        cfg = load_config(PATHS[pname])
        fit = fit_from_params(cfg.terrain, cfg.base_dir)
        data[pname] = (cfg, fit, floor_for_fit(fit, cfg.terrain))
    for design in [n for n in args.designs.split(",") if n]:
        for pname, (cfg, fit, floor) in data.items():
            configs = {n: design_config(cfg, design, n) for n in names}
            ocps, build_s = build_all(configs)
            report["build_s"][f"{design}/{pname}"] = build_s
            g = configs[names[0]].guidance
            plan = path_plan(configs[names[0]], fit.model, floor) if g.plan_enabled else None
            steps = args.steps or int(1.2 * fit.model.length_m / (cfg.vehicle.min_speed_mps * g.step_s))
            st = interleaved_loops(ocps, configs[names[0]], fit, floor, plan, steps)
            ref_U = np.array(st["ipopt"]["U"]) if "ipopt" in st else None
            rows = {n: summary(st[n], fit, g.clearance_m, ref_U if n != "ipopt" else None) for n in names}
            print_table(f"{design} design, {pname} path: {rows[names[0]]['ticks']} ticks, ms; ratios = IPOPT / "
                        f"solver (same run); build s: " + ", ".join(f"{k} {v:.1f}" for k, v in build_s.items()),
                        rows)
            report["closed_loop"][f"{design}/{pname}"] = rows
    if not args.no_run and "default" in data:
        cfg, fit, floor = data["default"]
        print("\nin-process closed loop of the 2.7 km default path "
              "(core/mission/closed_loop.run_closed_loop: plan, fallback; "
              "the solver built before the clock starts)")
        for n in names:
            c = design_config(cfg, "safe", n)
            GuidanceOCP(c.vehicle, c.guidance)  # compile / load first: the loop measures flying
            t0 = time.perf_counter()
            log = run_closed_loop(c, fit.model, floor=floor)
            wall = time.perf_counter() - t0
            report["run"][n] = {"wall_s": wall, "solver_time_s": float(np.sum(log.solve_time_s)),
                                "ticks": len(log.u), "failures": int((~log.success).sum())}
            print(f"  {n:6s} wall {wall:6.2f} s, solver {report['run'][n]['solver_time_s']:6.3f} s, "
                  f"{len(log.u)} ticks, {report['run'][n]['failures']} failed solves")
    if args.sweep and "default" in data:
        cfg, fit, floor = data["default"]
        print(f"\nstep time against N (safe design on a uniform 0.1 s grid, no plan, default path, "
              f"{args.sweep_steps} ticks after the cold start, interleaved; ms)")
        print(f"{'N':>4s} " + " ".join(f"{n + ' med':>10s} {n + ' p99':>10s}" for n in names) + "   build s")
        for N in [int(v) for v in args.sweep.split(",")]:
            configs = {n: design_config(cfg, "safe", n, N) for n in names}
            ocps, build_s = build_all(configs)
            st = interleaved_loops(ocps, configs[names[0]], fit, floor, None, args.sweep_steps)
            rows = {n: summary(st[n], fit, cfg.guidance.clearance_m, skip=1) for n in names}
            rows["build_s"] = build_s
            report["sweep"][N] = rows
            print(f"{N:4d} " + " ".join(f"{rows[n]['median_ms']:10.3f} {rows[n]['p99_ms']:10.3f}" for n in names)
                  + "   " + ", ".join(f"{v:.1f}" for v in build_s.values()))
    report["machine"]["load_avg_end"] = os.getloadavg()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1))
    print(f"\nJSON: {args.json}; load average start {report['machine']['load_avg_start']}, end "
          f"{report['machine']['load_avg_end']}")
    if args.markdown:
        write_markdown(args.markdown, markdown(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
