"""The range sensor and the terrain estimator through the ROS nodes: /tfnmpc/range through the topics and the bag,
the replay check with the estimator, the DEM-mismatch WARN on /diagnostics."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import DOMAIN_ID, NO_VERDICT, add, ros_context, spin_until

from tfnmpc_ros.core.params import Config
from tfnmpc_ros.nodes import convert as cv

ROOT = Path(__file__).resolve().parents[1]
_WP = Config().terrain.waypoint_array()
SHORT_WAYPOINTS = [float(v) for v in np.concatenate([_WP[0], _WP[0] + (_WP[1] - _WP[0]) * 300.0 / 2700.0])]
WITH_RANGE = {"range.enabled": True, "range.forward_beam": True, "estimator.enabled": True}


def test_range_messages_round_trip():
    from tfnmpc_ros.core.params.sensing import RangeParams
    from tfnmpc_ros.core.terrain.estimator import RangeReading

    r = RangeReading(1_230_000_000, 1, 88.5)
    msg = cv.reading_to_range(r, RangeParams())
    assert msg.header.frame_id == cv.RANGE_FRAMES[1] and msg.radiation_type == msg.INFRARED
    assert msg.max_range == pytest.approx(200.0) and msg.variance == pytest.approx(0.05 ** 2)
    assert cv.range_to_reading(msg) == r
    none = cv.reading_to_range(RangeReading(5, 0, float("inf")), RangeParams())
    assert cv.range_to_reading(none).range_m == float("inf")   # REP 117: no return
    msg.header.frame_id = "laser_link"
    with pytest.raises(ValueError, match="range frame"):
        cv.range_to_reading(msg)


def test_terrain_model_carries_the_dem_profile():
    from tfnmpc_ros.core.terrain.floor import FloorProfile

    floor = FloorProfile(5.0, np.arange(21.0), 100.0)
    msg = cv.encode_terrain_model(100.0, 30.0, [1.0, 2.0], floor, ((0.0, 0.0, 0.0), [[0.0, 0.0], [100.0, 0.0]]),
                                  vertical_datum="egm96", dem_profile=np.arange(21.0) - 1.0)
    np.testing.assert_array_equal(cv.decode_terrain_dem_profile(msg), np.arange(21.0) - 1.0)
    older = cv.encode_terrain_model(100.0, 30.0, [1.0, 2.0], floor, ((0.0, 0.0, 0.0), [[0.0, 0.0], [100.0, 0.0]]),
                                    vertical_datum="egm96")
    assert cv.decode_terrain_dem_profile(older) is None and cv.decode_terrain_floor(older) is not None


@pytest.mark.slow
@pytest.mark.timeout(240)
def test_launched_mission_carries_range_through_topics_and_bag_and_replays_with_the_estimator(tmp_path):
    from tfnmpc_ros.bag.replay_check import replay_check
    from tfnmpc_ros.bag.report import load_run

    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    files = [ROOT / "config" / "ground_error.yaml", ROOT / "config" / "range_sensor.yaml"]
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.launcher", "--domain-id", str(DOMAIN_ID), "--timeout", "150",
           "--waypoints=" + ",".join(repr(v) for v in SHORT_WAYPOINTS), *(f"--params-file={f}" for f in files)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=200, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert "exit codes: recorder=0, terrain_server=0, guidance=0, sim=0" in out
    assert "sensor height error RMS" in out and "min clearance above DEM" in out, out[-3000:]
    bags = sorted((tmp_path / "bags").glob("mission_*.mcap"))
    assert len(bags) == 1
    run = load_run(bags[0])
    flown_s = (run.stamps_ns[-1] - run.stamps_ns[0]) * 1e-9
    beams = {r.beam for r in run.ranges}
    assert beams == {0, 1} and len(run.ranges) >= 2 * 25 * flown_s   # both beams at 25 Hz, all recorded
    assert np.all(run.range_stamps_ns[5:] > 0)                          # the guidance fused them
    result = replay_check(bags[0], params_files=files)
    assert result.complete and result.num_commands >= 100
    assert result.max_abs_diff_n == 0.0, result.summary()               # the same readings, the same commands
    off = replay_check(bags[0], params_files=[files[0]])               # without the estimator: another flight
    assert off.max_abs_diff_n > 1e-3


@pytest.mark.timeout(180)
def test_dem_mismatch_warns_on_diagnostics_and_the_floor_margin_grows():
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node

    from tfnmpc_ros.nodes.guidance import Guidance
    from tfnmpc_ros.nodes.sim import Sim
    from tfnmpc_ros.nodes.terrain_server import TerrainServer

    # the DEM 30 m above the ground (heights in the wrong vertical datum)
    common = {**WITH_RANGE, "truth.ground_bias_m": -30.0, "terrain.waypoints": SHORT_WAYPOINTS}
    statuses = []
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters={**NO_VERDICT, "terrain.waypoints": SHORT_WAYPOINTS}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={**common, "use_sim_time": True}))
        sim = add(ex, nodes, Sim(context=ctx, parameters={**common, "use_sim_time": True, "node.mode": "accelerated"}))
        probe = add(ex, nodes, Node("probe", context=ctx))
        probe.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC,
                                  lambda m: statuses.extend(s for s in m.status if s.name == "tfnmpc/guidance"), 100)
        assert spin_until(ex, lambda: sim.finished, 150)
        spin_until(ex, lambda: False, 0.3)
    ticks = [(int(cv.diagnostic_values(s)["stamp_ns"]), s) for s in statuses if "stamp_ns" in cv.diagnostic_values(s)]
    assert len(ticks) > 100 and guidance.fusion.estimator.counters.mismatches == 1
    late = [s for t, s in ticks if t > 6e9]
    early = [s for t, s in ticks if 1e9 < t < 4e9]
    assert all("DEM does not match the ground" in s.message and s.level >= cv.WARN for s in late)
    assert not any("DEM does not match" in s.message for s in early)
    margins = [float(cv.diagnostic_values(s)["ground_floor_margin_m"]) for s in late]
    assert margins[-1] > margins[0] and all(np.diff(margins) >= 0)
    assert sim.reached_end


@pytest.mark.timeout(180)
def test_an_aimed_forward_beam_through_the_nodes_is_fused_where_the_sim_aimed_it():
    from tfnmpc_ros.nodes.guidance import Guidance
    from tfnmpc_ros.nodes.sim import Sim
    from tfnmpc_ros.nodes.terrain_server import TerrainServer

    # the sim aims the beam over the terrain model it was sent, the guidance's estimator over its own copy: a
    # return placed anywhere else than where it was aimed would be off the 4 m bias by metres and rejected
    common = {**WITH_RANGE, "truth.ground_bias_m": -4.0, "terrain.waypoints": SHORT_WAYPOINTS,
              "range.forward_aim_m": 150.0}
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters={**NO_VERDICT, "terrain.waypoints": SHORT_WAYPOINTS}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={**common, "use_sim_time": True}))
        sim = add(ex, nodes, Sim(context=ctx, parameters={**common, "use_sim_time": True, "node.mode": "accelerated"}))
        assert spin_until(ex, lambda: sim.finished, 150)
    est = guidance.fusion.estimator
    c = est.counters
    assert sim.reached_end and c.outliers == 0 and c.steps == 0
    assert c.fused > 2 * 25 * 10.0          # both beams, over the ~12 s of flight
    p_v = float(est._x[0])
    assert float(est.last.delta_at(p_v)) == pytest.approx(-4.0, abs=0.3)
    assert float(est.last.delta_at(p_v + 150.0)) == pytest.approx(-4.0, abs=0.3)
