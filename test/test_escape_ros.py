"""The escape through the nodes: terrain server, envelope guidance and the truth-model sim in lockstep
over a 65 m step the held attitude cannot climb. The guidance reports ESCAPE at ERROR, sends its pitch
on /tfnmpc/attitude_reference, and the sim's attitude hold flies it."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped
from rclpy.node import Node
from ros_helpers import NO_VERDICT, add, ros_context, spin_until
from sensor_msgs.msg import JointState
from synthetic import step_dem

from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer


@pytest.mark.slow
@pytest.mark.timeout(900)  # a hang guard: 241 s measured beside two CPU-bound processes
def test_escape_is_an_error_diagnostic_and_the_sim_flies_the_attitude_reference(tmp_path):
    common = {"terrain.dem_file": str(step_dem(tmp_path / "step.npz", 65.0)), "terrain.vertical_datum": "EPSG:5773",
              "terrain.waypoints": [300.0, 100.0, 1000.0, 100.0], "guidance.model": "envelope",
              "guidance.plan_tube_m": 5.0, "guidance.escape": True, "guidance.solver": "ipopt",
              "sim.model": "longitudinal"}
    sim_time = {**common, "use_sim_time": True}
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters={**common, **NO_VERDICT}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters=sim_time))
        probe = add(ex, nodes, Node("escape_probe", context=ctx))
        diags, refs, truth = [], [], []
        probe.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC,
                                  lambda m: diags.extend(s for s in m.status if s.name == "tfnmpc/guidance"), 100)
        probe.create_subscription(QuaternionStamped, cv.ATTITUDE_REFERENCE_TOPIC, refs.append, cv.STREAM_QOS)
        probe.create_subscription(JointState, cv.TRUTH_STATE_TOPIC, truth.append, cv.STREAM_QOS)
        # lockstep: every tick waits for its command; the timeout is a hang guard (an IPOPT tick took 5 s
        # of wall time beside two CPU-bound processes), so that the flight is the core loop's
        sim = add(ex, nodes, Sim(context=ctx, parameters={**sim_time, "node.mode": "accelerated",
                                                          "node.start_subscribers": 1,
                                                          "node.lockstep_timeout_s": 60.0}))
        assert spin_until(ex, lambda: sim.finished, 280)
        spin_until(ex, lambda: False, 0.3)
    assert sim.reached_end and sim.lockstep_timeouts == 0
    modes = [cv.diagnostic_values(s).get("mode") for s in diags]
    escape = [s for s, mode in zip(diags, modes) if mode == "escape"]
    assert len(escape) > 20, modes                      # core closed loop: 152 ticks
    assert all(s.level == cv.ERROR and s.message.startswith("ESCAPE") for s in escape)
    assert modes[-1] == "nmpc"                          # back in the band after the step
    theta_hold = guidance.theta_hold
    pitch = np.array([cv.quaternion_to_pitch(m)[0] for m in refs]) - theta_hold
    assert pitch.max() > math.radians(5.0) and np.abs(pitch).max() <= math.radians(10.0) + 1e-9
    assert abs(pitch[-1]) < 1e-9
    # the sim's attitude hold followed the reference (truth theta at each tick's state vs the previous ref)
    stamps = {cv.time_to_ns(m.header.stamp): cv.quaternion_to_pitch(m)[0] for m in refs}
    theta = {cv.msg_to_truth_state(m)[1]: cv.msg_to_truth_state(m)[0]["theta"] for m in truth}
    dt = round(guidance.config.guidance.step_s * 1e9)
    err = [abs(theta[t + dt] - ref) for t, ref in stamps.items() if t + dt in theta]
    assert len(err) > 100 and max(err) < math.radians(3.0), max(err)
    # a clearance kept: the floor clearance of every solved state stays above h_min - 0.5 m
    clear = [float(cv.diagnostic_values(s)["floor_clearance_m"]) for s in diags
             if "floor_clearance_m" in cv.diagnostic_values(s)]
    assert min(clear) >= guidance.config.guidance.min_clearance_m - 0.5, min(clear)
