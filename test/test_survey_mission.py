"""`tfnmpc survey` end to end: 6 legs over the bundled DEM through the ROS nodes as separate processes,
accelerated, the guidance on map-frame odometry through the adapter."""

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import DOMAIN_ID

ROOT = Path(__file__).resolve().parents[1]

SURVEY = """survey:
  area:
    rectangle: {center: [-84.1700, 36.6110], width_m: 500.0, length_m: 300.0}
  coordinates: lonlat
  line_heading_deg: 90.0
  line_spacing_m: 80.0
  clearance_m: 30.0
  min_clearance_m: 10.0
  speed_mps: 25.0
  lead_in_m: 50.0
"""


def _check_ticks_csv(tmp_path, report) -> None:
    # The same shares recomputed from survey_ticks.csv: each tick interval weighs its overlap with the
    # surveyed stretch [lead-in, L - lead-out], inside a band when |h - h_dem - h_c| is inside at both ends.
    ticks = np.genfromtxt(tmp_path / "out" / "survey" / "survey_ticks.csv", delimiter=",", names=True)
    for leg in report["legs"]:
        rows = ticks[ticks["leg"] == leg["leg"]]
        p_x, err = rows["p_x_m"], rows["h_m"] - rows["h_dem_m"] - 30.0
        np.testing.assert_allclose(err, rows["clearance_error_m"], atol=1e-9)
        s0, s1 = leg["lead_in_m"], leg["length_m"] - leg["lead_out_m"]
        w = np.maximum(np.clip(p_x[1:], s0, s1) - np.clip(p_x[:-1], s0, s1), 0.0)
        for band in (1, 2):
            inside = (np.abs(err[:-1]) <= band) & (np.abs(err[1:]) <= band)
            assert leg[f"within_{band}m_dem_share"] == pytest.approx(np.sum(w * inside) / np.sum(w), abs=1e-9)


def _check_files(tmp_path) -> None:
    for name in ("survey_report.md", "survey_ticks.csv", "survey_map.png", "survey_flight.kml", "survey_flight.gpx",
                 "survey_plan.geojson"):
        assert (tmp_path / "out" / "survey" / name).stat().st_size > 0
    # the flight for a GIS: 6 planned legs, 5 turns, the flown track of every leg with its clearance error
    feats = json.loads((tmp_path / "out" / "survey" / "survey_flight.geojson").read_text())["features"]
    kinds = [f["properties"]["kind"] for f in feats]
    assert kinds.count("leg") == 6 and kinds.count("turn") == 5
    assert {f["properties"]["leg"] for f in feats if f["properties"]["kind"] == "track"} == set(range(1, 7))


def _check_bag(tmp_path, report) -> None:
    # The guidance flew from the map-frame odometry: it is in the bag, and every solve's diagnostic has
    # the adapter's cross-track distance (0: the sim flies on the path).
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    from tfnmpc_ros.bag.reader import read_bag
    from tfnmpc_ros.nodes import convert as cv
    from tfnmpc_ros.nodes import diag_keys as dk

    (bag,) = sorted((tmp_path / "bags").glob("survey_*.mcap"))
    odometry = cross = 0
    for m in read_bag(bag, [cv.MAP_ODOMETRY_TOPIC, cv.DIAGNOSTICS_TOPIC]):
        if m.topic == cv.MAP_ODOMETRY_TOPIC:
            odometry += 1
            continue
        for s in deserialize_message(m.data, DiagnosticArray).status:
            v = cv.diagnostic_values(s)
            if s.name == dk.GUIDANCE and dk.Guidance.SOLVE_TIME_MS in v:
                assert abs(float(v[dk.Guidance.CROSS_TRACK_M])) < 1e-6
                cross += 1
    steps = sum(leg["steps"] for leg in report["legs"])
    # 50 Hz odometry (5 per 0.1 s tick) and a diagnostic per solve, plus at most one of each per leg at its
    # ends: measured 4246 odometry = 5 * 848 steps + 6 and 854 solves = 848 + 6.
    assert 5 * steps <= odometry <= 5 * steps + 6 * 5 and steps <= cross <= steps + 6, (odometry, cross, steps)
    # A fresh guidance reproduces the survey's commands from its bag, legs and cold starts included;
    # the one-path report refuses the bag instead of mixing the legs.
    from tfnmpc_ros.bag.replay_check import replay_check
    from tfnmpc_ros.bag.report import BagError
    from tfnmpc_ros.bag.report import report as bag_report

    result = replay_check(bag, params_files=[ROOT / "config" / "vehicle.yaml"])
    assert result.complete and result.num_commands >= steps
    with pytest.raises(BagError, match="survey of 6 legs"):
        bag_report(bag, tmp_path / "report")
    # the node solved each tick from its projection of the map odometry onto the leg; the replay from the same
    assert result.max_abs_diff_n == 0.0, result.summary()


@pytest.mark.slow
@pytest.mark.timeout(720)
def test_survey_of_six_legs_flies_end_to_end_on_map_odometry(tmp_path):
    (tmp_path / "field.yaml").write_text(SURVEY)
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.survey_mission", "--survey", "field.yaml",
           "--domain-id", str(DOMAIN_ID),
           "--timeout", "600"]  # hang guards, a generous multiple of the run's duration on a loaded machine
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=660, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    print(f"\nsurvey mission took {time.monotonic() - t0:.1f} s")
    assert proc.returncode == 0, out[-5000:]
    assert "exit codes: recorder=0, terrain_server=0, guidance=0, sim=0" in out
    # the leg-by-leg progress display
    for k in range(1, 7):
        assert f"[survey] leg {k}/6 done: clearance error RMS" in out, out[-5000:]
    assert "[survey] leg 6 of 6 sent" in out and "[survey] leg 2/6 [####----] 50 %" in out
    report = json.loads((tmp_path / "out" / "survey" / "survey_report.json").read_text())
    assert report["passed"] and report["totals"]["legs_completed"] == 6 and len(report["turns"]) == 5
    for leg in report["legs"]:
        assert leg["reached_end"] and leg["surveyed_length_m"] == pytest.approx(300.0, abs=0.5)
        assert leg["min_clearance_m"] >= 10.0 and leg["solver_failures"] == 0
    # What the survey achieves over the true DEM. Measured (accelerated, lockstep: the same on every run):
    # within +-1 m of h_c 100 % on every leg, worst error 0.25-0.43 m; leg 3 gets a 100 m lead-in (the
    # 50 m one left 1.5 % of it at up to 1.04 m), the others 50 m. One 0.1 s tick interval is 2.5 m of a
    # 300 m leg (0.8 %): the share tolerance is two intervals. Valid sensor data cover the whole area.
    for leg in report["legs"]:
        assert leg["within_1m_dem_share"] == pytest.approx(1.0, abs=0.017), (leg["leg"], leg["within_1m_dem_share"])
        assert leg["within_2m_dem_share"] == 1.0, (leg["leg"], leg["within_2m_dem_share"])
        assert leg["surveyed_clearance_error_max_m"] < 2.0 and leg["surveyed_clearance_error_rms_m"] < 0.5
    assert report["totals"]["within_1m_dem_share"] == pytest.approx(1.0, abs=0.005)
    assert report["totals"]["surveyed_clearance_error_rms_m"] < 0.3
    assert report["coverage"]["covered_share"] == 1.0 and report["coverage"]["gaps"] == 0
    _check_ticks_csv(tmp_path, report)
    for turn in report["turns"]:
        # the spacing across; along, the next leg's lead-in (sized, from 50 m) less this one's 50 m lead-out
        lead_in = report["legs"][turn["after_leg"] + 1]["lead_in_m"]
        assert turn["gap_m"] == pytest.approx(np.hypot(80.0, lead_in - 50.0), rel=0.01)
        # flown level at the next leg's start altitude: measured 29.28-29.84 m above the highest DEM
        assert turn["clearance_m"] >= 10.0 and turn["clearance_m"] == pytest.approx(30.0, abs=1.5)
    _check_files(tmp_path)
    _check_bag(tmp_path, report)


def test_bad_survey_is_an_input_error_naming_the_file_and_field(tmp_path, capsys):
    from tfnmpc_ros.app import survey_mission

    bad = tmp_path / "bad.yaml"
    bad.write_text(SURVEY.replace("line_spacing_m: 80.0", "line_spacing_m: -5.0"))
    assert survey_mission.main(["--survey", str(bad), "--no-record"]) == 2
    err = capsys.readouterr().err
    assert "tfnmpc survey: error:" in err and str(bad) in err and "line_spacing_m" in err


def test_a_misspelt_parameter_names_the_file_of_several_that_holds_it(tmp_path, capsys):
    """`tfnmpc survey` reads the config folder's files and every --params-file: an unknown name (of a core
    section or of a node's own) is refused before any node starts, naming that file and the closest name."""
    from tfnmpc_ros.app.survey_mission import main

    good = tmp_path / "good.yaml"
    good.write_text("/**:\n  ros__parameters:\n    guidance:\n      min_clearance_m: 12.0\n")
    node = tmp_path / "node.yaml"
    node.write_text("guidance:\n  ros__parameters:\n    node:\n      stat_input: map\n")
    core = tmp_path / "core.yaml"
    core.write_text("/**:\n  ros__parameters:\n    guidance:\n      min_clearence_m: 12.0\n")
    base = ["--plan-only", "--out", str(tmp_path / "out"), "--params-file", str(good)]
    assert main([*base, "--params-file", str(node)]) == 2
    err = capsys.readouterr().err
    assert f"{node}: unknown parameter node.stat_input (did you mean node.state_input?)" in err, err
    assert main([*base, "--params-file", str(core)]) == 2
    err = capsys.readouterr().err
    assert f"{core}: unknown parameter guidance.min_clearence_m (did you mean guidance.min_clearance_m?)" in err, err
    assert main(base) == 0  # the shipped config folder and the good file pass
