"""The shipped sample bag of the paper mission: readable everywhere, replays to 0 with this version."""

from pathlib import Path

import pytest

from tfnmpc_ros.bag.recorder import DEFAULT_TOPICS
from tfnmpc_ros.nodes.convert import MAP_ODOMETRY_TOPIC, SET_PATH_TOPIC, TRUTH_STATE_TOPIC

SAMPLE = Path(__file__).resolve().parents[1] / "bags" / "sample_mission.mcap"
PAPER = Path(__file__).resolve().parents[1] / "config" / "paper.yaml"


def test_sample_bag_is_small_and_a_rosbag2_mcap():
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    assert SAMPLE.stat().st_size <= 5 * 1024 * 1024
    with open(SAMPLE, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary is not None and summary.statistics.message_count > 10_000
    channels = {c.topic: c for c in summary.channels.values()}
    # Recorded before the clearance floor and map-frame odometry existed, on the point-mass model with
    # no path change (no truth-model topic; the recorder records what is published): every other default topic.
    absent = ("/tfnmpc/floor_path", TRUTH_STATE_TOPIC, MAP_ODOMETRY_TOPIC, SET_PATH_TOPIC)
    expected = {t: ty for t, ty in DEFAULT_TOPICS.items() if t not in absent}
    assert set(channels) == set(expected)
    for topic in ("/tfnmpc/terrain_model", "/tfnmpc/reference_path"):
        assert "transient_local" in channels[topic].metadata["offered_qos_profiles"]
    with AnyReader([SAMPLE]) as bag:
        assert {c.topic: c.msgtype for c in bag.connections} == expected


def test_sample_bag_replays_with_zero_difference():
    from tfnmpc_ros.bag.replay_check import replay_check, replay_tolerance_n

    result = replay_check(SAMPLE, [PAPER])  # recorded with the paper's design
    assert result.complete
    assert result.num_commands > 1000
    assert result.max_abs_diff_n <= replay_tolerance_n()  # solver tolerance x 1e4, replay_check.py


def test_sample_bag_report_matches_core_closed_loop(tmp_path):
    from tfnmpc_ros.bag.report import report
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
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
