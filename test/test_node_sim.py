"""sim: a constant command integrates like the core Simulator; /clock advances in accelerated mode."""

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from ros_helpers import add, ros_context, spin_until
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.vehicle.simulator import PointMassModel, Simulator
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.sim import Sim

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize("mode", ["accelerated", "realtime"])
def test_constant_command_matches_core(mode):
    u_c = np.array([3.5, -1.25])
    L, h_c, c = 5000.0, 30.0, np.array([400.0, 10.0])
    params = {"node.mode": mode, "sim.max_time_s": 2.0}
    if mode == "accelerated":
        params["use_sim_time"] = True
    with ros_context() as (ctx, ex, nodes):
        sim = add(ex, nodes, Sim(context=ctx, parameters=params))
        test = add(ex, nodes, Node("sim_driver", context=ctx))
        states, clocks = [], []
        cmd_pub = test.create_publisher(WrenchStamped, cv.COMMAND_TOPIC, cv.STREAM_QOS)

        def on_state(msg):
            states.append(cv.odometry_to_state(msg))
            cmd_pub.publish(cv.vector_to_wrench(u_c, states[-1][1]))  # answer every state: lockstep

        test.create_subscription(Odometry, cv.STATE_TOPIC, on_state, cv.STREAM_QOS)
        test.create_subscription(Clock, cv.CLOCK_TOPIC, lambda m: clocks.append(cv.time_to_ns(m.clock)),
                                 cv.CLOCK_QOS)
        model_pub = test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        model_pub.publish(cv.encode_terrain_model(L, h_c, c))
        assert spin_until(ex, lambda: sim.finished, 20)
        spin_until(ex, lambda: False, 0.1)
    assert sim.exit_code == 1 and not sim.reached_end  # max_time_s reached before L
    x0 = np.array([0.0, c.sum() + h_c, 25.0, 0.0])  # h_t(0) = sum of the coefficients
    x_s, t_s = states[0]
    np.testing.assert_array_equal(x_s, x0)
    x_end, t_end = states[-1]
    assert t_end - t_s == 2_000_000_000
    config = Config()
    core = Simulator(PointMassModel(config.vehicle), config.guidance.step_s, config.sim.substeps)
    # The first interval flies trim (no command yet) in realtime; in lockstep the command is there.
    first = sim.ticks[0][2]
    x1 = core.advance(x0, first, 0.1)
    expected = core.advance(x1, u_c, 1.9)
    np.testing.assert_allclose(x_end, expected, rtol=0, atol=1e-9)
    stamps = [t for _, t in states]
    assert np.all(np.diff(stamps) == 20_000_000)
    if mode == "accelerated":
        np.testing.assert_array_equal(first, u_c)
        assert sim.lockstep_timeouts == 0
        assert clocks[0] == 0 and clocks[-1] == 2_000_000_000
        assert np.all(np.diff(clocks) > 0)
    else:
        assert clocks == []


def test_truth_model_publishes_its_extra_states():
    """sim.model = longitudinal: the state integrates like the core truth model and the extra states
    go out on /tfnmpc/truth_state with the state's stamps."""
    from sensor_msgs.msg import JointState

    from tfnmpc_ros.core.vehicle.longitudinal import EXTRA_NAMES, LongitudinalModel

    u_c = np.array([1.5, 2.0])
    L, h_c, c = 5000.0, 30.0, np.array([400.0, 10.0])
    params = {"node.mode": "accelerated", "use_sim_time": True, "sim.max_time_s": 1.0,
              "sim.model": "longitudinal"}
    with ros_context() as (ctx, ex, nodes):
        sim = add(ex, nodes, Sim(context=ctx, parameters=params))
        test = add(ex, nodes, Node("sim_driver", context=ctx))
        states, truth = [], []
        cmd_pub = test.create_publisher(WrenchStamped, cv.COMMAND_TOPIC, cv.STREAM_QOS)

        def on_state(msg):
            states.append(cv.odometry_to_state(msg))
            cmd_pub.publish(cv.vector_to_wrench(u_c, states[-1][1]))

        test.create_subscription(Odometry, cv.STATE_TOPIC, on_state, cv.STREAM_QOS)
        test.create_subscription(JointState, cv.TRUTH_STATE_TOPIC,
                                 lambda m: truth.append(cv.msg_to_truth_state(m)), cv.STREAM_QOS)
        test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS).publish(
            cv.encode_terrain_model(L, h_c, c))
        assert spin_until(ex, lambda: sim.finished, 20)
        spin_until(ex, lambda: False, 0.2)
    config = Config.from_flat({"sim.model": "longitudinal"})
    model = LongitudinalModel(config)
    core = Simulator(model, config.guidance.step_s, config.sim.substeps)
    x = model.initial_state(np.array([0.0, c.sum() + h_c, 25.0, 0.0]))
    t_last = (states[-1][1] - states[0][1]) * 1e-9
    assert t_last == pytest.approx(1.0)
    x = core.advance(x, u_c, 1.0)
    np.testing.assert_allclose(states[-1][0], model.guidance_state(x), rtol=0, atol=1e-6)
    assert [t for _, t in truth] == [t for _, t in states]
    assert list(truth[-1][0]) == list(EXTRA_NAMES)
    np.testing.assert_allclose([truth[-1][0][n] for n in EXTRA_NAMES], model.extra_state(x), atol=1e-9)
    assert truth[0][0]["theta"] == pytest.approx(model.theta_hold)


def test_realtime_command_timeout_flies_the_safe_command_and_recovers():
    from diagnostic_msgs.msg import DiagnosticArray

    from tfnmpc_ros.core.guidance.fallback import safe_command

    L, h_c, c = 50_000.0, 30.0, np.array([400.0])
    params = {"node.mode": "realtime", "sim.max_time_s": 60.0, "node.diagnostics_period_s": 0.1}
    with ros_context() as (ctx, ex, nodes):
        sim = add(ex, nodes, Sim(context=ctx, parameters=params))
        test = add(ex, nodes, Node("sim_timeout_driver", context=ctx))
        answer = {"on": True}
        diags = []
        cmd_pub = test.create_publisher(WrenchStamped, cv.COMMAND_TOPIC, cv.STREAM_QOS)

        def on_state(msg):
            if answer["on"]:
                cmd_pub.publish(cv.vector_to_wrench([0.0, -2.0], cv.odometry_to_state(msg)[1]))

        test.create_subscription(Odometry, cv.STATE_TOPIC, on_state, cv.STREAM_QOS)
        test.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC,
                                 lambda m: diags.extend(s for s in m.status if s.name == "tfnmpc/sim"), 10)
        model_pub = test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        model_pub.publish(cv.encode_terrain_model(L, h_c, c))
        # The state each timeout check sees (the safe command is of that state; the sim then advances it).
        checked, check = [], sim._check_command_timeout
        sim._check_command_timeout = lambda: (checked.append(np.array(sim.x)), check())
        assert spin_until(ex, lambda: sim.started and sim.commands > 10, 20)
        assert not sim.on_safe
        answer["on"] = False                                  # the guidance goes quiet
        assert spin_until(ex, lambda: sim.on_safe and sim.command_timeouts > 20, 10)
        x = sim.sim.model.guidance_state(checked[-1])
        np.testing.assert_allclose(sim.u, safe_command(x, Config().vehicle).u, rtol=0, atol=1e-12)
        # ... recomputed every period, not a command of a state long gone: one 20 ms step later it is
        # measured 0.33 N off (u2 = 16.3 N decays as e^-t on the path-angle hold: 16.3 N x 0.02).
        assert np.abs(sim.u - safe_command(sim.sim.model.guidance_state(sim.x), Config().vehicle).u).max() < 1.0
        assert sim.u[1] >= 0                                  # never pushes toward the terrain
        assert any(d.level == cv.ERROR and "SAFE COMMAND" in d.message for d in diags)
        answer["on"] = True                                   # commands are back
        assert spin_until(ex, lambda: not sim.on_safe, 10)
        np.testing.assert_array_equal(sim.u, [0.0, -2.0])
        assert len(sim.ticks) <= sim.settings.history_length
