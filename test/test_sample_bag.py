"""The shipped sample bags (bags/README.md): readable everywhere, and each replays with its documented
command to within the replay tolerance with this version."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tfnmpc_ros.bag.recorder import DEFAULT_TOPICS
from tfnmpc_ros.nodes.convert import MAP_ODOMETRY_TOPIC, RANGE_TOPIC, SET_PATH_TOPIC, TRUTH_STATE_TOPIC

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "bags" / "sample_mission.mcap"   # the paper's design
DEFAULT = ROOT / "bags" / "sample_default.mcap"  # the default design
PAPER = ROOT / "config" / "paper.yaml"
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
# The replay commands of bags/README.md, exactly (run from the repository root).
REPLAY_COMMANDS = {
    "sample_mission": ["replay-check", "bags/sample_mission.mcap", "--params", "config/paper.yaml"],
    "sample_default": ["replay-check", "bags/sample_default.mcap"],
}


@pytest.mark.parametrize("bag", [SAMPLE, DEFAULT], ids=lambda p: p.stem)
def test_sample_bag_is_small_and_a_rosbag2_mcap(bag):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    assert bag.stat().st_size <= 5 * 1024 * 1024
    with open(bag, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count > 10_000
    channels = {c.topic: c for c in summary.channels.values()}
    # One path on the point-mass model: no truth-model states, no map-frame odometry, no path change, no range
    # sensor (the recorder records what is published); every other default topic.
    absent = (TRUTH_STATE_TOPIC, MAP_ODOMETRY_TOPIC, SET_PATH_TOPIC, RANGE_TOPIC)
    expected = {t: ty for t, ty in DEFAULT_TOPICS.items() if t not in absent}
    assert set(channels) == set(expected)
    for topic in ("/tfnmpc/terrain_model", "/tfnmpc/reference_path"):
        assert "transient_local" in channels[topic].metadata["offered_qos_profiles"]
    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == expected


@pytest.mark.timeout(600)
@pytest.mark.parametrize("name", list(REPLAY_COMMANDS))
def test_sample_bag_replays_with_its_documented_command(name):
    from tfnmpc_ros.bag.replay_check import replay_tolerance_n

    proc = subprocess.run([sys.executable, "-m", "tfnmpc_ros.app.cli", *REPLAY_COMMANDS[name]], cwd=ROOT,
                          env=ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "PASS" in proc.stdout and "Traceback" not in proc.stderr
    replayed = int(proc.stdout.split("replayed ")[1].split()[0])
    assert replayed > 1000
    # the tolerance printed is the default one: solver tolerance x 1e4 (replay_check.py)
    assert f"tolerance {replay_tolerance_n()!r} N" in proc.stdout


@pytest.mark.timeout(600)
def test_default_design_on_the_paper_sample_fails_without_a_traceback():
    proc = subprocess.run([sys.executable, "-m", "tfnmpc_ros.app.cli", "replay-check", "bags/sample_mission.mcap"],
                          cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1 and "FAIL" in proc.stdout and "Traceback" not in proc.stderr


def test_sample_bag_report_matches_core_closed_loop(tmp_path):
    from tfnmpc_ros.bag.report import report
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    metrics = report(SAMPLE, tmp_path, [PAPER], quiet=True)
    assert metrics["reached_end"] and not metrics["bound_violated"]
    cfg = load_config([PAPER])
    fit = fit_from_params(cfg.terrain)
    core = metrics_for_run(run_closed_loop(cfg, fit.model), fit, cfg)
    assert metrics["steps"] == core["steps"]
    assert metrics["altitude_error_rms_m"] == pytest.approx(core["altitude_error_rms_m"], rel=1e-6)
    assert metrics["min_clearance_m"] == pytest.approx(core["min_clearance_m"], rel=1e-6)
    for name in ("fig2_terrain.png", "fig3_tracking.png", "fig4_inputs.png"):
        assert (tmp_path / name).stat().st_size > 10_000
