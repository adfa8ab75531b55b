"""Map-frame odometry through the adapter (guidance node.state_input = map) and survey legs in the sim
(node.map_odometry, node.legs), in one executor."""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from ros_helpers import NO_VERDICT, add, ros_context, spin_until, wait_for_publishers, wait_for_subscribers
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.plan import path_plan
from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state
from tfnmpc_ros.core.mission.leg import leg_in_map, map_origin, rotate
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.dem import load_dem
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_terrain
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

pytestmark = pytest.mark.timeout(180)

# Two short survey-like legs on the bundled DEM, 100 m apart (north), flown east then west.
LEG0 = [[-84.1720, 36.6000], [-84.1686, 36.6000]]
LEG1 = [[-84.1686, 36.6009], [-84.1720, 36.6009]]


@pytest.fixture(scope="module")
def dem():
    return load_dem(Config().dem_path())


def _guidance_diag(diags):
    return [cv.diagnostic_values(s) for d in diags for s in d.status if s.name == "tfnmpc/guidance"]


def test_best_effort_map_odometry_drives_the_guidance(dem):
    """An autopilot-like publisher (sensor-data QoS, map frame, crabbing 7 m left of the path) drives the
    guidance: each command is the core solve at the projected state; a state 80 m off is rejected."""
    config = Config()
    tp = config.terrain
    fit = fit_terrain(dem, LEG0, tp.num_samples, tp.order, tp.check_spacing_m)
    floor = floor_for_fit(fit, tp)
    origin = map_origin(dem)
    leg = leg_in_map(dem, origin, fit.path.waypoints, fit.model.length_m)
    x = initial_guidance_state(config, fit.model) + np.array([20.0, 0.0, 0.0, 0.01])
    crab = 0.3  # body yaw off the path: the twist is given in base_link, so the adapter must rotate it
    dt_ns, ticks = 100_000_000, 8
    with ros_context() as (ctx, ex, nodes):
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={"use_sim_time": True,
                                                                    "node.state_input": "map"}))
        test = add(ex, nodes, Node("autopilot", context=ctx))
        cmds, diags = [], []
        cmd_sub = test.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, cmds.append, cv.STREAM_QOS)
        test.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 100)
        model_pub = test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        odom_pub = test.create_publisher(Odometry, cv.MAP_ODOMETRY_TOPIC, cv.SENSOR_QOS)
        clock_pub = test.create_publisher(Clock, cv.CLOCK_TOPIC, cv.CLOCK_QOS)
        model_pub.publish(cv.encode_terrain_model(fit.model.length_m, config.guidance.clearance_m,
                                                  fit.model.coefficients, floor, (origin, leg.P)))
        wait_for_subscribers(ex, odom_pub)
        wait_for_subscribers(ex, clock_pub)
        wait_for_publishers(ex, cmd_sub)
        assert spin_until(ex, lambda: guidance.leg is not None, 30)

        def odometry(e_y, t):
            r, v = leg.map_state(x, cross_track_m=e_y)
            msg = cv.map_state_to_odometry(r, v, leg.heading_at(x[0]) + crab, t)
            # the twist really is in base_link: rotating it back by the orientation gives v
            q = msg.pose.pose.orientation
            tw = msg.twist.twist.linear
            np.testing.assert_allclose(rotate([q.x, q.y, q.z, q.w], [tw.x, tw.y, tw.z]), v, atol=1e-12)
            return msg

        for k in range(ticks):
            t = k * dt_ns
            odom_pub.publish(odometry(7.0, t))
            clock_pub.publish(Clock(clock=cv.ns_to_time(t)))
            assert spin_until(ex, lambda: cmds and cv.time_to_ns(cmds[-1].header.stamp) == t, 20), t
        # Off the path (e.g. already turning to the next leg): rejected, no command for it.
        t = ticks * dt_ns
        odom_pub.publish(odometry(80.0, t))
        clock_pub.publish(Clock(clock=cv.ns_to_time(t)))
        assert spin_until(ex, lambda: guidance.off_path_states >= 1, 10)
        spin_until(ex, lambda: False, 0.3)
    assert len(cmds) == ticks and all(cv.time_to_ns(m.header.stamp) != t for m in cmds)
    u = np.array([cv.wrench_to_vector(m)[0] for m in cmds])
    ocp = GuidanceOCP(config.vehicle, config.guidance)
    plan = path_plan(config, fit.model, floor)
    expected = np.array([ocp.solve(x, fit.model, floor=floor, plan=plan).u0 for _ in range(ticks)])
    # The projection returns x to ~1e-12 m; the solver's tolerance (1e-10) bounds the rest.
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-6)
    cross = [float(v["cross_track_m"]) for v in _guidance_diag(diags) if "cross_track_m" in v]
    assert len(cross) >= ticks and np.allclose(cross[:ticks], 7.0, atol=1e-6)


@pytest.mark.parametrize("mode", ["accelerated", pytest.param("realtime", marks=pytest.mark.slow)])
def test_sim_flies_two_legs_on_map_odometry_through_the_adapter(mode):
    """terrain_server + guidance (map input) + sim (map odometry, 2 legs): leg 1 is sent through
    /tfnmpc/set_path when the sim reports leg 0 done; the turn climbs to the entry height. In real time
    the three nodes share this process and its executor: what the test proves there is the sequence of
    legs on wall-clock stamps, so the stale-state and command watchdogs get a generous 10 periods (a
    loaded machine starves the executor for longer than their 0.3 s; the watchdogs are tested on their
    own in test_node_budget.py and test_node_sim.py)."""
    common = {"use_sim_time": mode == "accelerated", "terrain.waypoints": [v for p in LEG0 for v in p]}
    patient = {"node.max_state_age_s": 1.0} if mode == "realtime" else {}
    with ros_context() as (ctx, ex, nodes):
        server = add(ex, nodes, TerrainServer(context=ctx, parameters={**common, **NO_VERDICT}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters=dict(common, **patient,
                                                                        **{"node.state_input": "map"})))
        sim = add(ex, nodes, Sim(context=ctx, parameters=dict(common, **{
            "node.mode": mode, "node.map_odometry": True, "node.legs": 2, "node.start_subscribers": 1},
            **({"node.command_timeout_s": 1.0} if mode == "realtime" else {}))))
        driver = add(ex, nodes, Node("survey_driver", context=ctx))
        path_pub = driver.create_publisher(Path, cv.SET_PATH_TOPIC, cv.STREAM_QOS)
        wait_for_subscribers(ex, path_pub)
        sent = []

        def on_diag(msg):
            for s in msg.status:
                v = cv.diagnostic_values(s)
                if s.name == "tfnmpc/sim" and v.get("between_legs") == "True" and not sent:
                    sent.append(sim.ticks[-1])
                    path_pub.publish(cv.waypoints_to_path(LEG1))

        driver.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, on_diag, 100)
        assert spin_until(ex, lambda: sim.finished, 150)
        spin_until(ex, lambda: False, 0.2)
    assert sim.exit_code == 0 and sim.reached_end and sim.legs_completed == 2
    assert server.fits == 2 and sent
    assert guidance.failures == 0  # no solve failed (a budget cut on a starved executor is not a failure)
    (turn,) = sim.turns
    if mode == "realtime":  # wall-clock stamps: the next leg starts when its model is in, not after the turn
        assert guidance.off_path_states == 0
        return
    assert guidance.safe_commands == 0 and sim.lockstep_timeouts == 0 and guidance.missed_ticks == 0
    assert turn["gap_m"] == pytest.approx(100.0, rel=0.02)  # 0.0009 deg of latitude, end to start
    entry = float(guidance.terrain.h_t(0.0)) + guidance.clearance_m
    assert turn["altitude_m"] >= entry - 1e-9
    assert turn["duration_s"] >= 0.5 * math.pi * turn["gap_m"] / turn["speed_mps"] - 1e-9
    # the guidance flew both legs from map odometry: on the path, and its p_x reached each leg's end
    assert guidance.leg_state is not None and abs(guidance.leg_state.cross_track_m) < 1e-6
    starts = [i for i, (_t, x, _u) in enumerate(sim.ticks) if x[0] == 0.0]
    assert len(starts) == 2 and sim.ticks[starts[1]][1][1] == pytest.approx(turn["altitude_m"])
    times = [t for t, _x, _u in sim.ticks]
    # the last tick recorded on leg 0 is the one before its end (t_end - dt); the turn follows t_end
    assert times[starts[1]] - times[starts[1] - 1] == pytest.approx(turn["duration_s"] * 1e9 + 1e8, abs=1e3)
    assert guidance.off_path_states == 0  # the end of leg 0, measured against leg 1, is dropped silently
