"""`tfnmpc campaign`: many closed-loop runs (paths x wind/noise seeds x guidance settings) in parallel, on
the local cores or on a Dask cluster, into one table (Parquet + CSV), a summary and summary plots.

  tfnmpc campaign --campaign FILE.yaml [--params FILE]... [--jobs J | --scheduler tcp://HOST:PORT]
                  [--out DIR] [--resume] [--no-plot]
  tfnmpc campaign [--params FILE]... [--paths K] [--seed S] [--length-m 2700.0] [--margin-m 100.0]
                  [--designs paper terrain_safe optimum] [--jobs J | --scheduler ADDR] [--out DIR] [--resume]

The campaign file (schema: app/campaign/spec.py) names the master seed, base params files, the DEMs
(campaign.dems, optional), the paths (random, grid, survey legs or explicit polylines), the wind/noise
seeds per path and the named settings.
Without --campaign the flags give the built-in campaign of earlier versions: K random straight paths of
--length-m from seed S, one run per path and design with the params' own truth.seed. Designs:
  paper         the given parameters with the paper's grid and no floor (as config/paper.yaml)
  terrain_safe  the given parameters (the default is the terrain-safe design)
  optimum       the whole-path optimum (core/guidance/optimum.py) with the given parameters

Execution: by default a process pool of --jobs workers (default: the cores) with progress on stderr
(app/progress.py: runs done, distance and sim time flown, real-time factor, ETA; --quiet: none); with
--scheduler the same run function (`fly`, plain data in and out) goes to the Dask scheduler at that
address through distributed.Client.map. The workers must import this same tfnmpc_ros and read the
DEM at the same path (a shared file system), and should run one thread each (`dask worker --nthreads 1`):
two closed loops in one process would time each other's solves. Local workers are spawned (not
forked) with one BLAS/OpenMP thread, as Dask's nanny starts its workers, so both give the same numbers.
Dask's nanny also sets MALLOC_TRIM_THRESHOLD_=65536 (distributed.nanny.pre-spawn-environ): measured on
the test campaign, runs took 2-2.5x as long with it (same results); leave it out of that setting.

Output in DIR: campaign.csv (a line per run, appended as runs finish, then rewritten in run order),
campaign.parquet (written at the end, one row per run in run order, the spec in its metadata;
columns: app/campaign/table.py), campaign_summary.png (per setting: RMS and max |h - h_r|, minimum
clearance with h_min, solve time median and p99) and a printed summary per setting (with several
DEMs also one per DEM and setting, `summarise_by_dem`). An interrupted campaign keeps its CSV lines;
`--resume` keeps the finished runs whose inputs (config hash, path) are unchanged and flies the rest
(a campaign.csv of another column layout, e.g. from before the dem column, is flown again).
`deterministic_table(DIR/campaign.parquet)` is the table without its
timing columns: the same for the same campaign file, whatever --jobs or --scheduler.

Reproducibility: a run's result depends only on its inputs (paths and truth seeds derive from the
master seed, app/campaign/spec.py). Nothing in the core guidance depends on wall time: IPOPT has no CPU or
wall-time limit here (max_iter only), the SQP back-ends stop on iteration counts, the closed loop
(core/mission/closed_loop.py) applies each command at its tick however long the solve took; solve times are only
measured. The ROS guidance node differs (a late solve there is a deadline miss and a stale command).
A path is flyable when the whole-path optimum keeps h_min - 0.5 m on it (no guidance can do better with
the same limits); with an optimum setting the summary counts clearance failures on flyable paths too.
Exit code 0 when every run finished and every setting of require_clearance (default: the terrain_safe
design settings) kept h_min - 0.5 m on every flyable path (every path without an optimum setting), 1
otherwise, 2 on bad input.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

import numpy as np

from .spec import (  # noqa: F401
    DESIGNS,
    FLAG_DESIGNS,
    expand_groups,
    expand_runs,
    flag_spec,
    load_campaign,
    path_groups,
    random_paths,
    spec_lines,
)
from .table import (
    METRIC_COLUMNS,
    OPTIONAL_METRIC_COLUMNS,
    TIMING_COLUMNS,
    CsvLog,
    clean,
    read_csv,
    write_parquet,
)

# Campaign target: a run counts as unsafe below h_min - this (m).
CLEARANCE_TOLERANCE_M = 0.5
# Dask's nanny starts workers with these (distributed.nanny.pre-spawn-environ); local workers get the
# same, so both use the same BLAS kernels, and J workers on J cores do not oversubscribe them.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
_DEMS: dict = {}
_DEMS_KEPT = 4  # DEMs a process keeps read (a campaign over campaign.dems alternates between a few)


def _dem(config, path: str | None = None):
    """The DEM of a worker process in the vehicle's vertical datum (the terrain settings of `config`;
    `path` instead of its terrain.dem_file), read once per process and file (the last _DEMS_KEPT files)."""
    import dataclasses

    from ...core.terrain.profile import load_terrain_dem

    tp = config.terrain if path is None else dataclasses.replace(config.terrain, dem_file=str(path))
    key = (str(tp.resolved_dem_file(config.base_dir)), tp.vertical_datum, tp.altitude_datum, tp.require_datum)
    if key not in _DEMS:
        while len(_DEMS) >= _DEMS_KEPT:
            _DEMS.pop(next(iter(_DEMS)))
        _DEMS[key] = load_terrain_dem(tp, config.base_dir)[0]
    return _DEMS[key]


def _input_row(task: dict) -> dict:
    cfg, wp = task["config"], np.asarray(task["waypoints"], dtype=float)
    return {"run": task["run"], "path": task["path"], "replicate": task["replicate"], "seed": task["seed"],
            "setting": task["setting"], "design": task["design"], "dem": task["dem"], "overrides": task["overrides"],
            "tick_budget": task.get("tick_budget", "off"),
            "config_sha": task["config_sha"], "model": cfg.sim.model,
            "input_constraints": cfg.guidance.input_constraints, "h_c_m": cfg.guidance.clearance_m,
            "h_min_m": cfg.guidance.min_clearance_m, "waypoints": wp.tolist(), "x0": wp[0, 0], "y0": wp[0, 1],
            "x1": wp[-1, 0], "y1": wp[-1, 1], "vertices": len(wp), "error": ""}


def fly(task: dict) -> dict:
    """One run (a dict of campaign_spec.expand_runs: plain data and a Config) -> its table row.
    Errors are recorded in the row, not raised: one failed run must not end the campaign."""
    from ...core.guidance.optimum import whole_path_optimum
    from ...core.mission.ground_run import fly_over_ground, run_ground
    from ...core.mission.metrics import GROUND_KEYS, dem_key, metrics_for_run
    from ...core.terrain.floor import floor_for_fit
    from ...core.terrain.profile import fit_terrain

    row = _input_row(task)
    cfg = task["config"]
    t0 = time.perf_counter()
    try:
        tp = cfg.terrain
        fit = fit_terrain(_dem(cfg), np.asarray(task["waypoints"], dtype=float), tp.num_samples,
                          tp.order, tp.check_spacing_m)
        row.update(length_m=fit.model.length_m, relief_m=float(np.ptp(fit.dense_dem_m)), fit_rms_m=fit.rms_error_m)
        floor = floor_for_fit(fit, tp)
        if task["design"] == "verdict":
            row.update(_verdict_row(cfg, fit, floor))
        else:
            ground = run_ground(fit, cfg)  # the true ground of truth.ground_* (the DEM without a ground model)
            if task["design"] == "optimum":
                log, row["optimum_solve_s"] = whole_path_optimum(cfg, fit.model,
                                                                 floor if cfg.guidance.floor_enabled else None)
            else:
                # The paper design flies without a floor (its fallback has none either), as before settings.
                use_floor = task["design"] != "paper" or cfg.guidance.floor_enabled
                log = fly_over_ground(cfg, fit, floor if use_floor else None, ground.at,
                                      tick_budget=task.get("tick_budget", "off")).log
            m = metrics_for_run(log, fit, cfg, ground if cfg.truth.ground_model else None)
            for key in GROUND_KEYS:  # without a ground model the ground is the DEM: the same values
                m.setdefault(dem_key(key), m.get(key))
            row.update({k: m.get(k) for k in METRIC_COLUMNS + OPTIONAL_METRIC_COLUMNS + TIMING_COLUMNS if k in m})
    except Exception as exc:  # noqa: BLE001
        row["error"] = f"{type(exc).__name__}: {exc}"
    row["wall_s"] = time.perf_counter() - t0
    return row


def _verdict_row(cfg, fit, floor) -> dict:
    """The verdict columns of a run of design verdict (core/mission/verdict.py)."""
    from ...core.mission.verdict import verdict

    v = verdict(cfg, fit, floor)
    return {"verdict": v.level, "verdict_clearance_held_m": v.min_clearance_m,
            "verdict_clearance_escape_m": v.min_clearance_escape_m, "verdict_rms_held_m": v.rms_held_m,
            "verdict_rms_escape_m": v.rms_escape_m, "verdict_status": v.held_status or v.escape_status}


def _lost_row(task: dict, exc: BaseException) -> dict:
    """The row of a run whose worker died or whose result never came back."""
    row = _input_row(task)
    row["error"] = f"{type(exc).__name__}: {exc}"
    return row


@contextmanager
def _worker_env():
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def run_local(tasks: list[dict], jobs: int, done) -> None:
    """Fly `tasks` on a local process pool; done(row) as each finishes."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # Spawned, not forked: the parent may hold threads (a Dask client, a ROS executor) that a fork
    # would copy mid-operation; a spawned worker reads the thread environment as it starts, and
    # ProcessPoolExecutor starts its spawned workers inside submit(), so all of them inside this block.
    pool = ProcessPoolExecutor(max_workers=max(1, min(jobs, len(tasks))),
                               mp_context=multiprocessing.get_context("spawn"))
    try:
        with _worker_env():
            futures = {pool.submit(fly, t): t for t in tasks}
        for fut in as_completed(futures):
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - a worker died (BrokenProcessPool): record, go on
                row = _lost_row(futures[fut], exc)
            done(row)
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


@contextmanager
def dask_client(address: str, worker_timeout_s: float = 60.0):
    """A distributed.Client of the scheduler at `address` with at least one worker, closed on exit."""
    from ...core.params import ConfigError

    try:
        from distributed import Client
    except ImportError as exc:  # pragma: no cover - listed in requirements.txt
        raise ConfigError(f"--scheduler needs the 'distributed' package: {exc}") from None
    try:
        client = Client(address, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise ConfigError(f"--scheduler {address}: cannot connect to the scheduler: {exc}") from None
    with client:
        try:
            client.wait_for_workers(1, timeout=worker_timeout_s)
        except TimeoutError:
            raise ConfigError(f"--scheduler {address}: no worker joined within {worker_timeout_s:g} s") from None
        yield client


def run_dask(tasks: list[dict], client, done) -> None:
    """Fly `tasks` on a distributed.Client; done(row) as each finishes."""
    from distributed import as_completed

    # pure=False: every run is its own task, never merged with an equal-looking one
    futures = client.map(fly, tasks, pure=False)
    task_of = {f.key: t for f, t in zip(futures, tasks)}
    for fut in as_completed(futures, loop=client.loop):
        try:
            row = fut.result()
        except Exception as exc:  # noqa: BLE001 - KilledWorker etc.: record it, --resume retries
            row = _lost_row(task_of[fut.key], exc)
        done(row)
        fut.release()


def _values(rows: list[dict], key: str) -> np.ndarray:
    out = []
    for r in rows:
        v = r.get(key)
        out.append(float(v) if v not in (None, "") else math.nan)
    return np.array(out, dtype=float)


def _stat(fn, a: np.ndarray) -> float:
    a = a[np.isfinite(a)]
    return float(fn(a)) if a.size else math.nan


def _setting_of(r: dict) -> str:
    return r.get("setting") or r["design"]


def summarise(rows: list[dict], h_min: float) -> tuple[str, dict]:
    """Summary table (text) and its values per setting. A run's h_min is its h_min_m column (else
    `h_min`). "paths_below_*" count distinct paths, "runs_below_*" runs (equal with one seed)."""
    names = list(dict.fromkeys(_setting_of(r) for r in sorted(rows, key=lambda r: r.get("run", 0))))

    def floor_of(r):
        v = r.get("h_min_m")
        return float(v) if v not in (None, "") else h_min

    def unsafe(r):
        return float(r["min_clearance_m"]) < floor_of(r) - CLEARANCE_TOLERANCE_M

    ok = [r for r in rows if not r["error"] and r["design"] != "verdict"]  # a verdict row flies nothing
    optimum = [r for r in ok if r["design"] == "optimum"]
    # A path is flyable when the whole-path optimum keeps h_min - tolerance on it: no guidance can do
    # better with these limits, so the clearance target counts on those paths.
    flyable = {r["path"] for r in optimum if not unsafe(r)}
    opt_name = next((n for n in names if any(_setting_of(r) == n for r in optimum)), None)
    out = {}
    for name in names:
        rs = [r for r in ok if _setting_of(r) == name]
        if not rs:
            continue
        get = lambda k: _values(rs, k)  # noqa: E731
        below = [r for r in rs if unsafe(r)]
        under = [r for r in rs if float(r["min_clearance_m"]) < 0.0]
        out[name] = {
            "design": rs[0]["design"], "runs": len(rs),
            "errors": sum(1 for r in rows if _setting_of(r) == name and r["error"]),
            "h_min_m": floor_of(rs[0]),
            "runs_below_h_min_tol": len(below), "paths_below_h_min_tol": len({r["path"] for r in below}),
            "runs_below_terrain": len(under), "paths_below_terrain": len({r["path"] for r in under}),
            "rms_median_m": _stat(np.median, get("altitude_error_rms_m")),
            "max_median_m": _stat(np.median, get("altitude_error_max_m")),
            "min_clearance_worst_m": _stat(np.min, get("min_clearance_m")),
            "within_2m_median": _stat(np.median, get("within_2m_share")),
            "solver_failures": int(np.nansum(get("solver_failures"))),
            "solve_median_ms": _stat(np.median, get("solve_time_median_ms")),
            "solve_p99_median_ms": _stat(np.median, get("solve_time_p99_ms")),
            "solve_p99_worst_ms": _stat(np.max, get("solve_time_p99_ms")),
            "flyable_paths": len(flyable) if optimum else None,
            "paths_below_h_min_tol_flyable": len({r["path"] for r in below} & flyable) if optimum else None,
        }
    opt = out.get(opt_name, {}).get("rms_median_m")
    lines = [f"{'setting':<16}{'runs':>6}{'<h_min-0.5':>12}{'<terrain':>10}{'RMS med':>10}{'max med':>10}"
             f"{'worst clr':>11}{'±2 m med':>10}{'fails':>7}{'solve med':>11}{'p99 med':>9}{'RMS/opt':>9}"]
    for name, v in out.items():
        v["rms_ratio_to_optimum"] = v["rms_median_m"] / opt if opt else math.nan
        lines.append(f"{name:<16}{v['runs']:>6}{v['runs_below_h_min_tol']:>12}{v['runs_below_terrain']:>10}"
                     f"{v['rms_median_m']:>10.3f}{v['max_median_m']:>10.2f}{v['min_clearance_worst_m']:>11.2f}"
                     f"{v['within_2m_median']:>10.1%}{v['solver_failures']:>7}{v['solve_median_ms']:>11.2f}"
                     f"{v['solve_p99_median_ms']:>9.2f}{v['rms_ratio_to_optimum']:>9.3f}")
    if optimum:
        lines.append(f"flyable paths (the optimum keeps h_min - {CLEARANCE_TOLERANCE_M} m): {len(flyable)}; "
                     + ", ".join(f"{n} below h_min - {CLEARANCE_TOLERANCE_M} m on {v['paths_below_h_min_tol_flyable']}"
                                 for n, v in out.items() if v["design"] != "optimum") + " of them")
    return "\n".join(lines), out


def summarise_by_dem(rows: list[dict], h_min: float) -> tuple[str, dict]:
    """`summarise` for the runs of each DEM (table column dem), in run order: (text, {dem: summary})."""
    dems = list(dict.fromkeys(r.get("dem") or "" for r in sorted(rows, key=lambda r: r.get("run", 0))))
    texts, out = [], {}
    for dem in dems:
        text, out[dem] = summarise([r for r in rows if (r.get("dem") or "") == dem], h_min)
        texts.append(f"DEM {dem}:\n{text}")
    return "\n".join(texts), out


def plot_summary(rows: list[dict], out: Path, title: str = "") -> Path:
    """campaign_summary.png: per setting, the distributions of RMS and max |h - h_r|, the minimum
    clearance (h_min of each setting dashed, the terrain at 0) and the per-run median and p99 solve times."""
    import matplotlib.pyplot as plt

    from ...plots.figures import _save

    ok = [r for r in sorted(rows, key=lambda r: r["run"]) if not r["error"]]
    names = list(dict.fromkeys(r["setting"] for r in rows))
    fig, axs = plt.subplots(2, 2, figsize=(11, 8))
    x = np.arange(1, len(names) + 1)

    def strip(ax, key, pos_shift=0.0, width=0.5, color="C0", label=None):
        data = [_values([r for r in ok if r["setting"] == n], key) for n in names]
        data = [d[np.isfinite(d)] for d in data]
        have = [i for i, d in enumerate(data) if d.size]
        if have:
            ax.boxplot([data[i] for i in have], positions=x[have] + pos_shift, widths=width, showfliers=False,
                       medianprops={"color": color}, manage_ticks=False)
        for i in have:  # every run as a point; fixed offsets, not random jitter, so the figure is reproducible
            offs = np.linspace(-0.4, 0.4, data[i].size) * width if data[i].size > 1 else np.zeros(1)
            ax.plot(x[i] + pos_shift + offs, data[i], ".", ms=3, alpha=0.5, color=color,
                    label=label if i == have[0] else None)
        return [d for d in data if d.size]

    for ax, key, label in ((axs[0, 0], "altitude_error_rms_m", "RMS |h - h_r| [m]"),
                           (axs[0, 1], "altitude_error_max_m", "max |h - h_r| [m]")):
        data = strip(ax, key)
        pos = np.concatenate(data) if data else np.zeros(0)
        if pos.size and pos.min() > 0 and pos.max() / pos.min() > 30:
            ax.set_yscale("log")  # the paper design and the terrain-safe one differ by orders of magnitude
        ax.set_ylabel(label)
    ax = axs[1, 0]
    strip(ax, "min_clearance_m")
    for i, n in enumerate(names):
        h = [r["h_min_m"] for r in rows if r["setting"] == n and r.get("h_min_m") is not None]
        if h:
            ax.hlines(h[0], x[i] - 0.4, x[i] + 0.4, colors="C3", linestyles="--", label="h_min" if i == 0 else None)
    ax.axhline(0.0, color="0.3", lw=0.8, label="terrain")
    ax.set_ylabel("min clearance above DEM [m]")
    ax.legend(loc="lower right", fontsize=8)
    ax = axs[1, 1]
    strip(ax, "solve_time_median_ms", -0.18, 0.3, "C0", "per-run median")
    strip(ax, "solve_time_p99_ms", 0.18, 0.3, "C1", "per-run p99")
    ax.set_yscale("log")
    ax.set_ylabel("solve time [ms]")
    ax.legend(loc="best", fontsize=8)
    for ax in axs.flat:
        ax.set_xticks(x, names, rotation=20 if len(names) > 3 else 0)
        ax.set_xlim(0.4, len(names) + 0.6)
        ax.grid(alpha=0.3)
    fig.suptitle(title or f"Campaign: {len(rows)} runs")
    return _save(fig, out)


def _key(r: dict) -> tuple:
    """What a finished run must match to be kept by --resume."""
    wp = r["waypoints"]
    wp = wp.tolist() if hasattr(wp, "tolist") else wp
    return (r["run"], r["config_sha"], r["setting"], r["design"], tuple(map(tuple, wp)))


def run_campaign(spec, out_dir: Path, jobs: int | None = None, scheduler: str | None = None,
                 quiet: bool = False, resume: bool = False, runs=None, plot: bool = True,
                 progress: bool | None = None) -> tuple[list[dict], dict]:
    """Fly the campaign `spec` (campaign_spec.CampaignSpec) into out_dir; `runs`: only these run indices.
    `quiet` prints nothing; `progress` (default: not quiet) shows the progress alone."""
    from ..progress import Progress

    tasks = expand_groups(spec, path_groups(spec, lambda path: _dem(spec.config, path)))
    if runs is not None:
        tasks = [t for t in tasks if t["run"] in set(runs)]
    out_dir.mkdir(parents=True, exist_ok=True)
    csv_path = out_dir / "campaign.csv"
    wanted = {_key(t) for t in tasks}
    rows, seen = [], set()
    for r in read_csv(csv_path) if resume else []:
        if not r["error"] and _key(r) in wanted and r["run"] not in seen:
            rows.append(r)
            seen.add(r["run"])
    todo = [t for t in tasks if t["run"] not in seen]
    shown = Progress("campaign", len(todo), "runs", enabled=not quiet if progress is None else progress,
                     step=0.05, from_start=True)
    flown = {"m": 0.0, "s": 0.0}

    def done(row):
        row = clean(row)
        rows.append(row)
        log.add(row)
        for key, column in (("m", "distance_m"), ("s", "flight_time_s")):
            v = row.get(column)
            flown[key] += float(v) if v not in (None, "") and math.isfinite(float(v)) else 0.0
        shown.update(len(rows) - len(seen), flown_m=flown["m"], sim_s=flown["s"])

    with ExitStack() as stack:
        stack.callback(shown.close)
        # connect first: a scheduler that is not there must not cost the CSV of an earlier run
        client = stack.enter_context(dask_client(scheduler)) if scheduler and todo else None
        log = CsvLog(csv_path, rows)
        stack.callback(log.close)
        if client is not None:
            run_dask(todo, client, done)
        elif todo:
            run_local(todo, jobs or os.cpu_count() or 1, done)
    rows.sort(key=lambda r: r["run"])
    tmp = csv_path.with_name(csv_path.name + ".tmp")
    CsvLog(tmp, rows).close()
    os.replace(tmp, csv_path)  # the appended log stays whole until the sorted copy is complete
    write_parquet(out_dir / "campaign.parquet", rows, spec.describe())
    text, summary = summarise(rows, spec.config.guidance.min_clearance_m)
    if plot:
        plot_summary(rows, out_dir / "campaign_summary.png",
                     f"{Path(spec.source).name}: {len(rows)} runs ({len(spec.settings)} settings)")
    if not quiet:
        print(text)
        if len({r.get("dem") for r in rows}) > 1:
            print("\nper DEM:\n" + summarise_by_dem(rows, spec.config.guidance.min_clearance_m)[0])
        print(f"wrote {csv_path}, {out_dir / 'campaign.parquet'}" + (f", {out_dir / 'campaign_summary.png'}"
                                                                       if plot else ""))
    return rows, summary


def unsafe_settings(spec, summary: dict) -> dict:
    """{setting: count} of require_clearance settings below h_min - tolerance on flyable (else any) paths."""
    out = {}
    for name in spec.require_clearance:
        v = summary.get(name, {})
        flyable = v.get("paths_below_h_min_tol_flyable")
        n = v.get("paths_below_h_min_tol", 0) if flyable is None else flyable
        if n:
            out[name] = n
    return out


def main(argv=None) -> int:
    from ...core.mission.survey import SurveyError
    from ...core.params import ConfigError, load_config
    from ...core.terrain.dem import DemError
    from ...core.terrain.profile import TerrainError

    ap = argparse.ArgumentParser(prog="tfnmpc campaign", description=__doc__.split("\n\n")[0])
    ap.add_argument("--campaign", metavar="FILE.yaml", help="campaign file (schema: tfnmpc_ros/app/campaign/spec.py)")
    ap.add_argument("--params", action="append", default=[], metavar="FILE",
                    help="params files (repeatable; after the campaign file's own)")
    ap.add_argument("--paths", type=int, help="without --campaign: number of random paths K (default 100)")
    ap.add_argument("--seed", type=int, help="without --campaign: seed of the path generator (default 1)")
    ap.add_argument("--length-m", type=float, help="without --campaign: path length (default 2700.0 m)")
    ap.add_argument("--margin-m", type=float, help="without --campaign: distance kept from the DEM edge (100.0 m)")
    ap.add_argument("--designs", nargs="+", choices=DESIGNS,
                    help=f"without --campaign: designs flown (default: {' '.join(FLAG_DESIGNS)})")
    ap.add_argument("--jobs", type=int, help="local worker processes (default: the cores)")
    ap.add_argument("--scheduler", metavar="ADDRESS", help="Dask scheduler, e.g. tcp://host:8786 (instead of --jobs)")
    ap.add_argument("--out", default="out/campaign", help="output folder (default out/campaign)")
    ap.add_argument("--resume", action="store_true", help="keep the finished runs already in OUT/campaign.csv")
    ap.add_argument("--no-plot", action="store_true", help="do not write OUT/campaign_summary.png")
    ap.add_argument("--quiet", action="store_true", help="no progress display")
    args = ap.parse_args(argv)
    try:
        if args.jobs is not None and args.jobs < 1:
            raise ConfigError(f"--jobs must be >= 1, got {args.jobs}")
        if args.jobs is not None and args.scheduler:
            raise ConfigError("--jobs and --scheduler exclude each other (the cluster has its own workers)")
        flags = {"--paths": args.paths, "--seed": args.seed, "--length-m": args.length_m,
                 "--margin-m": args.margin_m, "--designs": args.designs}
        if args.campaign:
            given = [k for k, v in flags.items() if v is not None]
            if given:
                raise ConfigError(f"{args.campaign}: {', '.join(given)} cannot be combined with --campaign "
                                  "(the campaign file sets paths, seeds and settings)")
            spec = load_campaign(args.campaign, args.params)
        else:
            paths = 100 if args.paths is None else args.paths
            length = 2700.0 if args.length_m is None else args.length_m
            margin = 100.0 if args.margin_m is None else args.margin_m
            if paths < 1 or not length > 0 or not margin >= 0:
                raise ConfigError(f"--paths must be >= 1 (got {paths}), --length-m > 0 (got {length}) and "
                                  f"--margin-m >= 0 (got {margin})")
            spec = flag_spec(load_config(args.params), paths, 1 if args.seed is None else args.seed, length,
                             margin, tuple(args.designs or FLAG_DESIGNS), args.params)
        rows, summary = run_campaign(spec, Path(args.out), args.jobs, args.scheduler, resume=args.resume,
                                     plot=not args.no_plot, progress=not args.quiet)
    except (ConfigError, DemError, TerrainError, SurveyError, ValueError) as exc:
        print(f"tfnmpc campaign: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"\ntfnmpc campaign: interrupted; the finished runs are in {Path(args.out) / 'campaign.csv'}, "
              "--resume flies the rest", file=sys.stderr)
        return 130
    errors = [r for r in rows if r["error"]]
    for r in errors[:5]:
        print(f"tfnmpc campaign: run {r['run']} (path {r['path']}, seed {r['seed']}, {r['setting']}): {r['error']}",
              file=sys.stderr)
    unsafe = unsafe_settings(spec, summary)
    for name, n in unsafe.items():
        flyable = summary[name].get("flyable_paths") is not None
        print(f"tfnmpc campaign: FAILED: setting {name} went below h_min - {CLEARANCE_TOLERANCE_M} m on {n} "
              f"{'flyable ' if flyable else ''}paths", file=sys.stderr)
    return 1 if errors or unsafe else 0


if __name__ == "__main__":
    sys.exit(main())
