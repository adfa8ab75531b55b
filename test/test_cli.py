"""The ROS-free `tfnmpc` command: fit, solve and run on the bundled DEM, and its input errors."""

import csv
import json

import numpy as np
import pytest

from tfnmpc_ros.app.cli import CSV_COLUMNS, main
from tfnmpc_ros.core.guidance.solvers import recorded_solved


def test_fit_then_solve(tmp_path, capsys):
    profile = tmp_path / "fit.json"
    assert main(["fit", "-o", str(profile)]) == 0
    doc = json.loads(profile.read_text())
    assert doc["length_m"] == pytest.approx(2700.0, abs=0.01)
    assert len(doc["coefficients"]) == 32 and doc["rank"] == 31
    assert doc["clearance_m"] == 30.0
    assert doc["dense_check"]["spacing_m"] <= 5.0
    h0 = sum(doc["coefficients"]) + 30.0  # h_t(0) = sum c_k
    out = tmp_path / "solve.json"
    assert main(["solve", "--profile", str(profile), "--state", "0", str(h0), "25", "0", "-o", str(out)]) == 0
    sol = json.loads(out.read_text())
    assert sol["success"] and recorded_solved(sol["status"])
    assert len(sol["U"]) == 20 and len(sol["X"]) == 21
    u1, u2 = sol["u0"]
    assert -22.9 - 1e-8 <= u1 <= 52.1 + 1e-8
    assert sol["thrust_n"]["T_R"] == pytest.approx(u1 + 22.9, abs=1e-12)


def test_run_on_bundled_dem(tmp_path, capsys):
    rc = main(["run", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert rc == 0
    assert "|h - h_r| RMS" in text and "min clearance above ground" in text and "solve time p99" in text
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["reached_end"] and not metrics["bound_violated"]
    assert metrics["speed_min_mps"] >= 22.0 - 1e-6
    with open(tmp_path / "run.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == CSV_COLUMNS
    assert float(rows[-1]["p_x_m"]) >= 2700.0
    v = np.array([float(r["V_T_mps"]) for r in rows])
    assert v.min() >= 22.0 - 1e-6
    for name in ("fig2_terrain.png", "fig3_tracking.png", "fig4_inputs.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_run_with_the_tick_budget_emulated(tmp_path, capsys):
    """`tfnmpc run --tick-budget emulated`: the node's budget on the emulated work clock, every tick's work
    within it, printed and in metrics.json."""
    from tfnmpc_ros.core.params import GuidanceParams
    from tfnmpc_ros.core.params.solver import WORK_COSTS

    rc = main(["run", "--out", str(tmp_path), "--no-figures", "--tick-budget", "emulated"])
    text = capsys.readouterr().out
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert rc == 0 and "emulated tick work max" in text, text
    assert metrics["reached_end"] and metrics["solver_failures"] == 0
    budget_ms = GuidanceParams().tick_budget_s * 1e3
    assert 0 < metrics["work_time_max_ms"] <= budget_ms + 1e3 * max(WORK_COSTS["point_mass"].values())


@pytest.mark.parametrize("args, match", [
    (["fit", "--dem", "/nonexistent/dem.tif"], "dem.tif"),
    (["fit", "--waypoints", "0", "0", "1"], "terrain.waypoints"),
    (["fit", "--waypoints", "-90", "36.6", "-89.9", "36.6"], "extent"),
    (["fit", "--order", "-1"], "order"),
    (["solve", "--profile", "/nonexistent/p.json", "--state", "0", "0", "25", "0"], "p.json"),
])
def test_bad_input_exits_2_with_message(args, match, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err
    assert match in err and "error" in err
