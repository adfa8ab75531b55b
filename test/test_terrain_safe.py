"""Terrain-safe guidance: long preview at the same N, clearance floor from the true DEM, whole-path optimum."""

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from synthetic import GENTLE, floor_of

from tfnmpc_ros.app.cli import main as cli
from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.transcription import Transcription, stage_cost
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.params import Config, GuidanceParams, VehicleParams, load_config
from tfnmpc_ros.core.terrain.dem import Dem
from tfnmpc_ros.core.terrain.floor import FloorProfile, floor_for_fit, floor_profile
from tfnmpc_ros.core.terrain.profile import HorizontalPath, dem_elevation_along, fit_from_params

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "config" / "paper.yaml"
RIDGE = ROOT / "config" / "ridge_path.yaml"


def wall_dem(path: Path) -> Path:
    """Projected 10 m grid: a valley, then a 250 m wall (slope up to 90 %) onto a plateau."""
    x = np.arange(0.0, 3001.0, 10.0)
    z = 300.0 - 150.0 * np.exp(-((x - 1100.0) / 250.0) ** 2) + 250.0 / (1.0 + np.exp(-(x - 1500.0) / 50.0))
    np.savez(path, elevation=np.tile(z, (41, 1)), x0=0.0, y0=400.0, dx=10.0, dy=-10.0)
    return path


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_steep_ridge_paper_design_goes_below_h_min_terrain_safe_does_not(tmp_path, capsys):
    dem = wall_dem(tmp_path / "wall.npz")
    args = ["run", "--dem", str(dem), "--waypoints", "500", "200", "2500", "200", "--samples", "101",
            "--order", "60", "--no-figures"]
    assert cli(args + ["--params", str(PAPER), "--out", str(tmp_path / "paper")]) == 1
    err = capsys.readouterr().err  # the failure names the clearance and where (core/mission/outcome.py)
    assert "FAILED: below the terrain: clearance " in err or " above the DEM below h_min 10 m at " in err, err
    paper = json.loads((tmp_path / "paper" / "metrics.json").read_text())
    assert paper["min_clearance_m"] < 10.0 and paper["steps_below_h_min"] > 0
    assert cli(args + ["--out", str(tmp_path / "safe")]) == 0
    safe = json.loads((tmp_path / "safe" / "metrics.json").read_text())
    assert safe["reached_end"] and safe["solver_failures"] == 0
    assert safe["steps_below_h_min"] == 0 and safe["min_clearance_m"] >= 10.0


def test_feasible_from_20_m_below_the_floor_and_climbs_back():
    cfg = Config()
    floor = floor_of(GENTLE)
    h_min = cfg.guidance.min_clearance_m
    p0 = 500.0
    x0 = np.array([p0, float(floor.at(p0)) + h_min - 20.0, 25.0, 0.0])
    ocp = GuidanceOCP(cfg.vehicle, cfg.guidance)
    sol = ocp.solve(x0, GENTLE, floor=floor)
    assert sol.success, sol.status
    assert sol.floor_slack_max_m > 1.0
    assert sol.u0[1] == pytest.approx(ocp.u_hi[1], abs=1e-6)  # pulls up as hard as it can
    log = run_closed_loop(cfg, GENTLE, x0=x0, end_m=p0 + 600.0, floor=floor)
    assert log.success.all()
    margin = log.x[:, 1] - (floor.at(log.x[:, 0]) + h_min)
    assert margin[0] == pytest.approx(-20.0)
    back = np.flatnonzero(margin >= -1e-6)
    assert back.size and np.all(margin[back[0]:] >= -1e-3), "climbed back above the floor and stayed"
    assert log.t[back[0]] < 15.0


def test_nonuniform_grid_gives_the_same_cost_as_the_uniform_grid():
    """J is a dt-weighted sum, so a constant error costs the same over the same preview."""
    v, g = VehicleParams(), GuidanceParams(floor_enabled=False)
    dts_a = [0.1] * 8 + [1.25] * 12
    dts_b = [0.1] * 158
    costs = []
    for dts in (dts_a, dts_b):
        tr = Transcription(v, g, dts, nc=1, nf=0)
        N = len(dts)
        h_c, e, dv, u = 30.0, 3.0, -1.5, np.array([2.0, -1.0])
        X = np.tile([0.0, 300.0 + h_c + e, 25.0 + dv, 0.0], (N, 1))
        w = tr.join(np.tile(u, (N, 1)), X, np.zeros(N), np.zeros(N))
        p = tr.layout.pack({"x0": X[0], "L": 2700.0, "h_c": h_c, "c": [300.0], **tr.weight_values(g)})
        J = ca.Function("J", [tr.w_sym, tr.p_sym], [tr.nlp["f"]])
        costs.append(float(J(w, p)))
    per_stage = stage_cost(X[0], u, 300.0 + h_c, 25.0, (g.weight_speed, g.weight_altitude, g.weight_u1, g.weight_u2))
    assert costs[0] == pytest.approx(costs[1], rel=1e-12)
    assert costs[1] == pytest.approx(158 * per_stage, rel=1e-12)


@pytest.mark.parametrize("params", [[], [RIDGE]], ids=["default", "ridge"])
def test_floor_is_conservative_along_the_dense_dem(params):
    cfg = load_config(params)
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    floor = floor_for_fit(fit, cfg.terrain)
    assert floor.spacing_m <= 5.0
    p = np.linspace(0.0, fit.model.length_m, 27001)  # every 0.1 m
    dem = dem_elevation_along(fit, p)
    excess = floor.at(p) - dem
    assert excess.min() >= 0.0
    assert np.median(excess) < 5.0  # conservative, not useless
    # The fitted series misses the terrain between its samples; the floor does not.
    assert np.max(dem - fit.model.h_t(p)) > 0.5


def test_floor_catches_a_spike_between_fit_samples():
    z = np.full((21, 301), 300.0)
    z[10, 137] = 360.0                                    # one 60 m spike at x = 1370 m
    dem = Dem(elevation=z, x0=0.0, y0=200.0, dx=10.0, dy=-10.0, crs=None, geographic=False, source="spike")
    path = HorizontalPath.on_dem(dem, [[0.0, 100.0], [3000.0, 100.0]])
    floor = floor_profile(dem, path, spacing_m=5.0, corridor_m=10.0)
    assert floor.at(1370.0) >= 360.0 - 1e-9
    assert np.all(floor.at(np.linspace(0, 3000, 30001)) >= dem.elevation_at(np.linspace(0, 3000, 30001), 100.0))
    assert floor.at(500.0) == pytest.approx(300.0)
    with pytest.raises(ValueError, match="does not cover"):
        FloorProfile(5.0, np.zeros(10), 100.0)
    with pytest.raises(ValueError, match="finite"):
        FloorProfile(5.0, [0.0, np.nan, 0.0], 10.0)


def test_floor_window_holds_the_rest_of_the_path_in_its_last_slot():
    floor = FloorProfile(5.0, np.arange(100.0), 495.0)
    start, table = floor.window(52.0, 8)
    assert start == 45.0 and table[:7].tolist() == [9.0, 10.0, 11.0, 12.0, 13.0, 14.0, 15.0]
    assert table[-1] == 99.0
    start, table = floor.window(10_000.0, 4)
    assert table.tolist() == [99.0] * 4


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_optimum_on_the_default_path_is_within_01_m_rms_of_the_closed_loop(tmp_path):
    assert cli(["optimum", "--no-figures", "--out", str(tmp_path / "opt")]) == 0
    assert cli(["run", "--no-figures", "--out", str(tmp_path / "run")]) == 0
    opt = json.loads((tmp_path / "opt" / "metrics.json").read_text())
    run = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert opt["reached_end"] and opt["solver_failures"] == 0
    assert abs(opt["altitude_error_rms_m"] - run["altitude_error_rms_m"]) <= 0.1
    assert run["altitude_error_max_m"] <= 0.15
    header = (tmp_path / "opt" / "run.csv").read_text().splitlines()[0]
    assert header == (tmp_path / "run" / "run.csv").read_text().splitlines()[0]


@pytest.mark.timeout(400)
def test_paper_yaml_reproduces_the_papers_design():
    cfg = load_config([PAPER])
    assert cfg.guidance == GuidanceParams().paper_design()
    assert cfg.guidance.interval_lengths() == (0.1,) * 20 and not cfg.guidance.floor_enabled
    # The paper's design over the ridge, as measured before the terrain-safe design existed
    # (commit c551639): RMS 27.411 m, max 77.105 m. IPOPT's tolerance (1e-10) moves these by < 1e-6 m.
    cfg = load_config([RIDGE, PAPER])
    fit = fit_from_params(cfg.terrain, cfg.base_dir)
    from tfnmpc_ros.core.mission.metrics import metrics_for_run

    m = metrics_for_run(run_closed_loop(cfg, fit.model), fit, cfg)
    assert m["altitude_error_rms_m"] == pytest.approx(27.411, abs=2e-3)
    assert m["altitude_error_max_m"] == pytest.approx(77.105, abs=2e-3)


def test_guidance_needs_the_floor_when_enabled():
    from tfnmpc_ros.core.guidance.ocp import GuidanceError

    ocp = GuidanceOCP(VehicleParams(), GuidanceParams())
    with pytest.raises(GuidanceError, match="floor"):
        ocp.solve([0.0, 330.0, 25.0, 0.0], GENTLE)


@pytest.mark.timeout(300)
def test_tiny_campaign_writes_rows_and_is_reproducible(tmp_path, capsys):
    from tfnmpc_ros.app.campaign import runner as campaign

    args = ["--paths", "1", "--jobs", "2", "--seed", "7", "--length-m", "500.0"]
    assert campaign.main(args + ["--out", str(tmp_path / "a")]) == 0
    out = capsys.readouterr().out
    assert "terrain_safe" in out and "optimum" in out and "RMS/opt" in out
    rows = (tmp_path / "a" / "campaign.csv").read_text().splitlines()
    assert len(rows) == 1 + 3 and rows[0].startswith("run,path,replicate,seed,setting,design,")
    # --resume keeps what was measured and runs nothing more for the same campaign.
    assert campaign.main(args + ["--out", str(tmp_path / "a"), "--resume"]) == 0
    again = (tmp_path / "a" / "campaign.csv").read_text().splitlines()
    assert [r.split(",")[:9] for r in again] == [r.split(",")[:9] for r in rows]
    dem = Config().dem_path()
    from tfnmpc_ros.core.terrain.dem import load_dem

    a = campaign.random_paths(load_dem(dem), 5, 7, 500.0, 100.0)
    b = campaign.random_paths(load_dem(dem), 5, 7, 500.0, 100.0)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert campaign.main(["--paths", "0"]) == 2


def test_campaign_counts_clearance_failures_on_the_paths_the_optimum_keeps():
    from tfnmpc_ros.app.campaign.runner import METRIC_COLUMNS, summarise

    def row(path, design, clearance):
        r = {k: 1.0 for k in METRIC_COLUMNS}
        r.update(path=path, design=design, error="", min_clearance_m=clearance)
        return r

    # path 0: all keep h_min; path 1: nobody can (the optimum is below too); path 2: only the optimum keeps it
    rows = [row(0, "paper", 20.0), row(0, "terrain_safe", 20.0), row(0, "optimum", 20.0),
            row(1, "paper", -5.0), row(1, "terrain_safe", 7.0), row(1, "optimum", 7.5),
            row(2, "paper", 3.0), row(2, "terrain_safe", 9.4), row(2, "optimum", 9.6)]
    text, out = summarise(rows, h_min=10.0)
    assert out["terrain_safe"]["paths_below_h_min_tol"] == 2
    assert out["terrain_safe"]["flyable_paths"] == 2
    assert out["terrain_safe"]["paths_below_h_min_tol_flyable"] == 1   # path 2: 9.4 < 9.5 where 9.6 was kept
    assert out["paper"]["paths_below_h_min_tol_flyable"] == 1
    assert "flyable paths (the optimum keeps h_min - 0.5 m): 2" in text
    _, no_opt = summarise([r for r in rows if r["design"] != "optimum"], h_min=10.0)
    assert no_opt["terrain_safe"]["paths_below_h_min_tol_flyable"] is None
