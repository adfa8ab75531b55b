"""`tfnmpc campaign --campaign FILE.yaml`: validation, seeds, paths, reproducibility (local and Dask),
Parquet/CSV output, summary plot, --resume (tfnmpc_ros/campaign*.py)."""

import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tfnmpc_ros.app.campaign import runner as campaign
from tfnmpc_ros.app.campaign.spec import expand_runs, load_campaign, run_seed, spec_lines
from tfnmpc_ros.app.campaign.table import (
    COLUMNS,
    METRIC_COLUMNS,
    TIMING_COLUMNS,
    campaign_metadata,
    deterministic_table,
    read_csv,
)
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.dem import load_dem

ROOT = Path(__file__).resolve().parents[1]
WINDY = ROOT / "config" / "truth_windy.yaml"

# 2 paths x 2 seeds x 2 settings on the truth model in wind with state noise, so the seeds change the
# flight; 300 m paths and the compiled SQP solver keep a run at ~1.5 s (the paper design's IPOPT takes
# twice that; test_flag_form_is_the_built_in_campaign and test_terrain_safe.py cover it).
# require_clearance is empty: the exit code then means "every run finished", what these tests are about.
TINY = f"""campaign:
  seed: 3
  params: [{WINDY}]
  paths:
    random: {{count: 2, length_m: 300.0, margin_m: 100.0}}
  seeds: 2
  settings:
    - {{name: safe}}
    - {{name: safe_h12, overrides: {{guidance.min_clearance_m: 12.0}}}}
  require_clearance: []
"""


def write(tmp_path, text, name="campaign.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """The tiny campaign flown once locally with 2 workers: (campaign file, output folder, stdout)."""
    import contextlib
    import io

    d = tmp_path_factory.mktemp("campaign")
    f = write(d, TINY)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        rc = campaign.main(["--campaign", str(f), "--jobs", "2", "--out", str(d / "local")])
    assert rc == 0, out.getvalue()
    return f, d / "local", out.getvalue()


BASE = """campaign:
  seed: 1
  paths:
    random: {count: 1, length_m: 300.0}
  settings:
    - {name: a}
"""


@pytest.mark.parametrize("text, field, message", [
    (BASE + "  sed: 2\n", "campaign.sed", "unknown field"),
    (BASE.replace("random: {count: 1, length_m: 300.0}", "spiral: {turns: 3}"), "campaign.paths.spiral",
     "unknown field"),
    (BASE.replace("random: {count: 1, length_m: 300.0}", "{}"), "campaign.paths", "needs exactly one of"),
    (BASE.replace("count: 1", "count: 0"), "campaign.paths.random.count", "must be >= 1"),
    (BASE + "  seeds: 0\n", "campaign.seeds", "must be >= 1"),
    (BASE + "  seeds: [4, 4]\n", "campaign.seeds", "repeats a seed"),
    (BASE.replace("{name: a}", "{name: a, overrides: {guidance.no_such_field: 1.0}}"),
     "campaign.settings[0].overrides", "unknown parameter guidance.no_such_field"),
    (BASE.replace("{name: a}", "{name: a, overrides: {wing.span: 1.0}}"),
     "campaign.settings[0].overrides.wing.span", "unknown parameter"),
    (BASE.replace("{name: a}", "{name: a, overrides: {guidance.min_clearance_m: 15}}"),
     "campaign.settings[0].overrides", "must be a float (write 15.0"),
    (BASE.replace("{name: a}", "{name: a, overrides: {guidance.fine_steps: 500}}"),
     "campaign.settings[0].overrides", "guidance.fine_steps must be in"),
    (BASE.replace("{name: a}", "{name: a, overrides: {truth.seed: 3}}"),
     "campaign.settings[0].overrides.truth.seed", "is set by campaign.seeds"),
    (BASE.replace("{name: a}", "{name: a, design: papr}"), "campaign.settings[0].design", "must be one of"),
    (BASE.replace("{name: a}", "{name: a}\n    - {name: a, design: paper}"), "campaign.settings",
     "'a' is used twice"),
    (BASE + "  params: [no_such_params.yaml]\n", "campaign.params[0]", "no such file"),
    (BASE + "  require_clearance: [b]\n", "campaign.require_clearance", "'b' is not a setting"),
    (BASE.replace("seed: 1", "seed: -1"), "campaign.seed", "must be >= 0"),
], ids=["unknown-field", "paths-kind", "no-paths", "count-0", "seeds-0", "seeds-repeat", "override-key",
        "override-section", "override-int-for-float", "override-cross-field", "override-reserved", "design",
        "duplicate-name", "missing-params-file", "require-unknown", "negative-seed"])
def test_campaign_file_errors_name_the_file_and_the_field(tmp_path, capsys, text, field, message):
    f = write(tmp_path, text)
    assert campaign.main(["--campaign", str(f), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"tfnmpc campaign: error: {f}: {field}"), err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "out").exists()  # nothing flown, nothing written


def test_missing_file_bad_yaml_mixed_flags_and_off_dem_paths_are_input_errors(tmp_path, capsys):
    missing = tmp_path / "nope.yaml"
    assert campaign.main(["--campaign", str(missing)]) == 2
    assert f"error: {missing}: cannot read the campaign file" in capsys.readouterr().err
    bad = write(tmp_path, "campaign: [1, 2\n", "bad.yaml")
    assert campaign.main(["--campaign", str(bad)]) == 2
    assert f"error: {bad}: not valid YAML" in capsys.readouterr().err
    f = write(tmp_path, BASE)
    assert campaign.main(["--campaign", str(f), "--paths", "3"]) == 2
    assert "--paths cannot be combined with --campaign" in capsys.readouterr().err
    assert campaign.main(["--campaign", str(f), "--jobs", "2", "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    off = write(tmp_path, BASE.replace("random: {count: 1, length_m: 300.0}",
                                       "waypoints: [[[0.0, 0.0], [0.001, 0.0]]]"), "off.yaml")
    assert campaign.main(["--campaign", str(off), "--out", str(tmp_path / "o")]) == 2
    assert f"error: {off}: campaign.paths.waypoints[0]: point 0 [0.0, 0.0] is outside the DEM" in \
        capsys.readouterr().err


def test_unreachable_scheduler_is_an_input_error(tmp_path, capsys):
    import dask
    import distributed  # noqa: F401 - first: its defaults must exist before config.set, which restores on exit

    f = write(tmp_path, BASE)
    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
        assert campaign.main(["--campaign", str(f), "--scheduler", "tcp://127.0.0.1:9", "--out",
                              str(tmp_path / "o")]) == 2
    assert "--scheduler tcp://127.0.0.1:9: cannot connect to the scheduler" in capsys.readouterr().err


def test_run_seeds_are_a_function_of_the_master_seed_and_the_run_only(tmp_path):
    text = BASE.replace("random: {count: 1, length_m: 300.0}", "random: {count: 2, length_m: 300.0}") + \
        "  seeds: 3\n"
    two = text.replace("{name: a}", "{name: a}\n    - {name: b, design: paper}")
    spec1, spec2 = load_campaign(write(tmp_path, text, "one.yaml")), load_campaign(write(tmp_path, two, "two.yaml"))
    dem = load_dem(spec1.config.dem_path())
    runs1, runs2 = expand_runs(spec1, spec_lines(spec1, dem)), expand_runs(spec2, spec_lines(spec2, dem))
    assert [t["run"] for t in runs2] == list(range(12))
    assert [(t["path"], t["replicate"], t["setting"]) for t in runs2[:4]] == [(0, 0, "a"), (0, 0, "b"),
                                                                                (0, 1, "a"), (0, 1, "b")]
    # common random numbers: both settings fly the same seed; adding a setting changes no seed
    seeds = {(t["path"], t["replicate"]): t["seed"] for t in runs1}
    assert all(t["seed"] == seeds[(t["path"], t["replicate"])] for t in runs2)
    assert len(set(seeds.values())) == 6 and all(0 <= s < 2**31 for s in seeds.values())
    assert all(t["config"].truth.seed == t["seed"] for t in runs2)
    assert run_seed(1, 1, 2) == seeds[(1, 2)] and run_seed(2, 1, 2) != run_seed(1, 1, 2)
    listed = load_campaign(write(tmp_path, text.replace("seeds: 3", "seeds: [5, 9]"), "list.yaml"))
    assert [t["seed"] for t in expand_runs(listed, spec_lines(listed, dem))] == [5, 9, 5, 9]


def test_grid_survey_and_polyline_paths(tmp_path):
    from tfnmpc_ros.core.mission.survey import lawnmower, load_survey
    from tfnmpc_ros.core.terrain.profile import HorizontalPath

    grid = BASE.replace("random: {count: 1, length_m: 300.0}",
                        "grid: {rows: 2, cols: 3, heading_deg: 30.0, length_m: 500.0, margin_m: 200.0}")
    spec = load_campaign(write(tmp_path, grid))
    dem = load_dem(spec.config.dem_path())
    lines = spec_lines(spec, dem)
    assert len(lines) == 6
    xmin, xmax, ymin, ymax = dem.extent
    for line in lines:
        assert HorizontalPath.on_dem(dem, line).length_m == pytest.approx(500.0, abs=0.5)
        assert np.all((line[:, 0] > xmin) & (line[:, 0] < xmax) & (line[:, 1] > ymin) & (line[:, 1] < ymax))
    centres = np.array([line.mean(axis=0) for line in lines])
    assert len({round(c, 9) for c in centres[:, 0]}) == 3 and len({round(c, 9) for c in centres[:, 1]}) == 2
    survey = write(tmp_path, """survey:
  area: {rectangle: {center: [-84.17, 36.60], width_m: 200, length_m: 400}}
  line_heading_deg: 90
  line_spacing_m: 50
  clearance_m: 25
  min_clearance_m: 12
""", "survey.yaml")
    spec = load_campaign(write(tmp_path, BASE.replace("random: {count: 1, length_m: 300.0}", "survey: survey.yaml")))
    legs = lawnmower(load_survey(survey, dem), dem).legs
    lines = spec_lines(spec, dem)
    assert len(lines) == len(legs) == 4 and all(np.array_equal(a, b.waypoints) for a, b in zip(lines, legs))
    g = expand_runs(spec, lines)[0]["config"].guidance  # flown at the survey's h_c and h_min
    assert (g.clearance_m, g.min_clearance_m) == (25.0, 12.0)
    # A polyline of three vertices: fit_terrain takes it as one path along its arclength.
    poly = [[-84.17, 36.60], [-84.1675, 36.6015], [-84.165, 36.60]]
    spec = load_campaign(write(tmp_path, BASE.replace("random: {count: 1, length_m: 300.0}",
                                                      f"waypoints: [{json.dumps(poly)}]")))
    task = expand_runs(spec, spec_lines(spec, dem))[0]
    row = campaign.fly(task)
    assert row["error"] == "" and row["vertices"] == 3 and row["reached_end"]
    assert row["length_m"] == pytest.approx(HorizontalPath.on_dem(dem, poly).length_m, rel=1e-12)
    assert row["distance_m"] >= row["length_m"]


@pytest.mark.timeout(300)
def test_parquet_has_one_row_per_run_with_inputs_and_metrics(tiny):
    f, out, stdout = tiny
    table = pq.read_table(out / "campaign.parquet")
    assert table.column_names == COLUMNS and table.num_rows == 8
    rows = table.to_pylist()
    assert [r["run"] for r in rows] == list(range(8))
    assert [r["setting"] for r in rows] == ["safe", "safe_h12"] * 4
    assert [(r["path"], r["replicate"]) for r in rows[::2]] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    assert all(r["error"] == "" and r["model"] == "longitudinal" for r in rows)
    assert {r["overrides"] for r in rows} == {"{}", '{"guidance.min_clearance_m": 12.0}'}
    assert [r["h_min_m"] for r in rows[:2]] == [10.0, 12.0]
    for r in rows:
        assert r["length_m"] == pytest.approx(300.0, abs=0.1) and len(r["waypoints"]) == 2
        assert all(r[k] is not None for k in METRIC_COLUMNS), r
        assert r["reached_end"] and r["steps"] > 100 and r["wall_s"] > 0
        assert math.isfinite(r["solve_time_median_ms"]) and r["solve_time_p99_ms"] >= r["solve_time_median_ms"]
    # the wind/noise seed reaches the truth model: two seeds of one path and setting fly differently
    assert rows[0]["seed"] != rows[2]["seed"]
    assert rows[0]["altitude_error_rms_m"] != rows[2]["altitude_error_rms_m"]
    assert campaign_metadata(out / "campaign.parquet")["seed"] == 3
    csv_lines = (out / "campaign.csv").read_text().splitlines()
    assert len(csv_lines) == 9 and csv_lines[0] == ",".join(COLUMNS)
    assert [{k: r[k] for k in COLUMNS if k not in TIMING_COLUMNS} for r in read_csv(out / "campaign.csv")] == \
        [{k: r[k] for k in COLUMNS if k not in TIMING_COLUMNS} for r in rows]


def test_summary_plot_and_printed_summary(tiny):
    _, out, stdout = tiny
    png = (out / "campaign_summary.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000
    lines = stdout.splitlines()
    head = next(i for i, line in enumerate(lines) if line.startswith("setting"))
    assert lines[head + 1].split()[:2] == ["safe", "4"] and lines[head + 2].split()[:2] == ["safe_h12", "4"]


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_same_seed_gives_the_same_table_whatever_the_worker_count(tiny, tmp_path):
    f, out, _ = tiny
    assert campaign.main(["--campaign", str(f), "--jobs", "1", "--out", str(tmp_path / "again"),
                          "--no-plot"]) == 0
    a, b = deterministic_table(out / "campaign.parquet"), deterministic_table(tmp_path / "again" / "campaign.parquet")
    assert a.num_rows == 8 and not set(TIMING_COLUMNS) & set(a.column_names)
    assert a.equals(b)  # bit for bit: same inputs, same code, same BLAS threads
    other = write(tmp_path, Path(f).read_text().replace("seed: 3", "seed: 4"), "other.yaml")
    spec = load_campaign(other)
    assert expand_runs(spec, spec_lines(spec, load_dem(spec.config.dem_path())))[0]["waypoints"].tolist() != \
        a.column("waypoints")[0].as_py()


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_dask_scheduler_gives_the_same_table_as_the_local_pool(tiny, tmp_path):
    import os

    import dask
    from distributed import Client, LocalCluster

    f, out, _ = tiny
    # Dask's nanny also sets MALLOC_TRIM_THRESHOLD_=65536 in its workers: measured 2-2.5x slower runs
    # (app/campaign/runner.py docstring); these workers get only the thread settings the local pool uses.
    with dask.config.set({"distributed.nanny.pre-spawn-environ": dict(campaign.WORKER_ENV)}):
        cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    try:
        with Client(cluster.scheduler_address, set_as_default=False) as client:
            env = client.run(lambda: (os.environ.get("TFNMPC_CACHE_DIR"), os.environ.get("OPENBLAS_NUM_THREADS")))
        # spawned workers inherit this process's environment: the suite's compiled-solver cache
        assert len(env) == 2 and set(env.values()) == {(os.environ["TFNMPC_CACHE_DIR"], "1")}
        rc = campaign.main(["--campaign", str(f), "--scheduler", cluster.scheduler_address, "--out",
                            str(tmp_path / "dask"), "--no-plot"])
    finally:
        cluster.close()
    assert rc == 0
    dask_table = deterministic_table(tmp_path / "dask" / "campaign.parquet")
    assert dask_table.equals(deterministic_table(out / "campaign.parquet"))


@pytest.mark.timeout(300)
def test_resume_keeps_finished_runs_and_flies_the_rest(tiny, tmp_path):
    f, out, _ = tiny
    part = tmp_path / "part"
    part.mkdir()
    lines = (out / "campaign.csv").read_text().splitlines(keepends=True)
    # an interrupted campaign: runs 0, 3 and 5 finished, run 6 cut off mid-line by the kill
    (part / "campaign.csv").write_text(lines[0] + lines[1] + lines[4] + lines[6] + lines[7][:40])
    assert campaign.main(["--campaign", str(f), "--jobs", "2", "--out", str(part), "--resume", "--no-plot"]) == 0
    before = {r["run"]: r for r in pq.read_table(out / "campaign.parquet").to_pylist()}
    after = {r["run"]: r for r in pq.read_table(part / "campaign.parquet").to_pylist()}
    assert sorted(after) == list(range(8))
    kept = [run for run in after if after[run]["wall_s"] == before[run]["wall_s"]]
    assert kept == [0, 3, 5]  # wall times are never equal to the last bit for a run flown again
    assert deterministic_table(part / "campaign.parquet").equals(deterministic_table(out / "campaign.parquet"))
    # a changed setting changes its runs' config hash, so --resume would fly them again
    spec = load_campaign(write(tmp_path, Path(f).read_text().replace("12.0", "12.5"), "changed.yaml"))
    tasks = expand_runs(spec, spec_lines(spec, load_dem(spec.config.dem_path())))
    old = {r["run"]: r["config_sha"] for r in after.values()}
    assert [t["config_sha"] == old[t["run"]] for t in tasks] == [True, False] * 4


def test_summarise_uses_each_runs_h_min_and_counts_paths_and_runs():
    from tfnmpc_ros.app.campaign.runner import summarise

    def row(run, path, setting, clearance, h_min):
        r = {k: 1.0 for k in METRIC_COLUMNS}
        r.update(run=run, path=path, setting=setting, design="terrain_safe", error="", min_clearance_m=clearance,
                 h_min_m=h_min, solve_time_median_ms=2.0, solve_time_p99_ms=float(run))
        return r

    rows = [row(0, 0, "h10", 9.6, 10.0), row(1, 0, "h15", 9.6, 15.0), row(2, 0, "h10", 9.4, 10.0),
            row(3, 0, "h15", 14.6, 15.0), row(4, 1, "h10", -1.0, 10.0), row(5, 1, "h15", 14.4, 15.0)]
    _, out = summarise(rows, h_min=10.0)
    assert out["h10"]["runs_below_h_min_tol"] == 2 and out["h10"]["paths_below_h_min_tol"] == 2
    assert out["h15"]["runs_below_h_min_tol"] == 2 and out["h15"]["paths_below_h_min_tol"] == 2
    assert out["h10"]["paths_below_terrain"] == 1 and out["h15"]["paths_below_terrain"] == 0
    assert out["h15"]["solve_p99_worst_ms"] == 5.0 and out["h10"]["solve_median_ms"] == 2.0
    assert out["h10"]["flyable_paths"] is None


def test_flag_form_is_the_built_in_campaign():
    from tfnmpc_ros.app.campaign.spec import flag_spec

    cfg = Config()
    spec = flag_spec(cfg, 2, 7, 500.0, 100.0, ("paper", "optimum"))
    tasks = expand_runs(spec, spec_lines(spec, load_dem(cfg.dem_path())))
    assert [(t["run"], t["path"], t["setting"], t["seed"]) for t in tasks] == \
        [(0, 0, "paper", 0), (1, 0, "optimum", 0), (2, 1, "paper", 0), (3, 1, "optimum", 0)]
    same = campaign.random_paths(load_dem(cfg.dem_path()), 2, 7, 500.0, 100.0)
    assert np.array_equal(tasks[2]["waypoints"], same[1])
    assert tasks[0]["config"].guidance == cfg.guidance.paper_design() and tasks[1]["config"].guidance == cfg.guidance


def test_csv_log_round_trips_rows_as_a_worker_returns_them(tmp_path):
    """The CSV lines appended while the campaign runs are what --resume reads back after a kill."""
    from tfnmpc_ros.app.campaign.table import CsvLog, clean

    row = {"run": np.int64(3), "path": 1, "replicate": 0, "seed": 7, "setting": "s", "design": "terrain_safe",
           "overrides": "{}", "config_sha": "abc", "model": "point_mass", "input_constraints": "paper",
           "h_c_m": 30.0, "h_min_m": 10.0, "waypoints": [[-84.1, 36.6], [-84.2, 36.61]], "x0": np.float64(-84.1),
           "y0": np.float64(36.6), "x1": np.float64(-84.2), "y1": np.float64(36.61), "vertices": 2,
           "length_m": 1 / 3, "min_clearance_m": np.float64(0.1 + 0.2), "reached_end": np.bool_(True),
           "steps": np.int64(12), "within_2m_share": float("nan"), "error": ""}
    log = CsvLog(tmp_path / "c.csv", [])
    log.add(row)
    log.close()
    back = read_csv(tmp_path / "c.csv")
    assert len(back) == 1 and math.isnan(back[0].pop("within_2m_share"))  # undefined: nan, as earlier CSVs
    want = clean(row)
    want.pop("within_2m_share")
    assert back[0] == want and back[0]["x0"] == -84.1 and back[0]["min_clearance_m"] == 0.1 + 0.2
    assert back[0]["solver_failures"] is None and back[0]["reached_end"] is True  # missing: empty -> None
