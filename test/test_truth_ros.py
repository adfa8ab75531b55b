"""The truth model through ROS: terrain server, guidance, sim (sim.model = longitudinal) and recorder in
one accelerated process; the bag holds /tfnmpc/truth_state next to every state."""

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from ros_helpers import NO_VERDICT, add, ros_context, spin_until
from sensor_msgs.msg import JointState

from tfnmpc_ros.bag.reader import read_bag
from tfnmpc_ros.bag.recorder import Recorder
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.vehicle.longitudinal import EXTRA_NAMES, LongitudinalModel
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

pytestmark = pytest.mark.timeout(120)


def test_truth_model_mission_records_extra_states(tmp_path):
    bag = tmp_path / "truth.mcap"
    sim_time = {"use_sim_time": True}
    with ros_context() as (ctx, ex, nodes):
        recorder = add(ex, nodes, Recorder(context=ctx, output=str(bag)))
        add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        add(ex, nodes, Guidance(context=ctx, parameters=sim_time))
        sim = add(ex, nodes, Sim(context=ctx, parameters={
            **sim_time, "node.mode": "accelerated", "node.start_subscribers": 2,
            "sim.model": "longitudinal", "sim.max_time_s": 3.0}))
        # The recorder subscribes once it sees the publishers; the sim waits for two state subscribers.
        assert spin_until(ex, lambda: sim.finished, 90)
        spin_until(ex, lambda: False, 0.5)
        counts = recorder.close()
    assert sim.exit_code == 1 and not sim.reached_end          # stopped by sim.max_time_s
    assert counts[cv.TRUTH_STATE_TOPIC] == counts[cv.STATE_TOPIC] >= 150
    states, truth = {}, {}
    for m in read_bag(bag, [cv.STATE_TOPIC, cv.TRUTH_STATE_TOPIC]):
        if m.topic == cv.STATE_TOPIC:
            x, t = cv.odometry_to_state(deserialize_message(m.data, Odometry))
            states[t] = x
        else:
            values, t = cv.msg_to_truth_state(deserialize_message(m.data, JointState))
            truth[t] = values
    assert set(truth) == set(states)
    assert all(list(v) == list(EXTRA_NAMES) for v in truth.values())
    theta_hold = LongitudinalModel(Config.from_flat({"sim.model": "longitudinal"})).theta_hold
    theta = np.array([v["theta"] for v in truth.values()])
    assert np.abs(theta - theta_hold).max() < np.radians(0.015)   # measured 0.0042 deg
    assert all(0.0 <= v["T_F"] <= 45.0 and 0.0 <= v["T_R"] <= 75.0 for v in truth.values())
    # Commands were flown: the guidance's commands reached the sim (not a trim-only run).
    assert sim.commands >= 29   # a command per 0.1 s tick of the 3 s: measured 31
