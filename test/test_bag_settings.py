"""Recorder parameters: defaults from RecorderSettings, bad values refused with the parameter's name."""

import pytest
from rclpy.parameter import Parameter
from ros_helpers import ros_context

from tfnmpc_ros.bag.recorder import DEFAULT_TOPICS, Recorder, RecorderSettings


def test_defaults_and_validation():
    s = RecorderSettings()
    assert s.topics == tuple(DEFAULT_TOPICS) and s.compression == "zstd" and s.output == "bags"
    with pytest.raises(ValueError, match="compression"):
        RecorderSettings(compression="gzip")
    with pytest.raises(ValueError, match="queue_depth"):
        RecorderSettings(queue_depth=0)


@pytest.mark.parametrize("name, value", [("compression", "gzip"), ("flush_period_s", 0.0)])
def test_bad_parameter_stops_the_recorder(tmp_path, name, value):
    with ros_context() as (ctx, _executor, _nodes):
        with pytest.raises(ValueError, match=name):
            Recorder(context=ctx, output=str(tmp_path / "x.mcap"),
                     parameter_overrides=[Parameter(name, value=value)])
    assert not (tmp_path / "x.mcap").exists()


def test_parameters_reach_the_settings(tmp_path):
    with ros_context() as (ctx, _executor, _nodes):
        rec = Recorder(context=ctx, output=str(tmp_path / "y.mcap"),
                       parameter_overrides=[Parameter("topics", value=["tfnmpc/state"]),
                                            Parameter("compression", value="lz4")])
        try:
            assert rec.topic_names == ["/tfnmpc/state"]
            assert rec.settings.compression == "lz4"
        finally:
            rec.close()
            rec.destroy_node()
