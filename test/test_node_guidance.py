"""guidance: 10 Hz on sim time, bounded commands equal to the core solve; silent without a state."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from ros_helpers import add, ros_context, spin_until, wait_for_publishers, wait_for_subscribers
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.plan import path_plan
from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_from_params
from tfnmpc_ros.core.vehicle.aero import calibrate
from tfnmpc_ros.core.vehicle.point_mass import input_bounds
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance

pytestmark = pytest.mark.timeout(90)


@pytest.fixture(scope="module")
def fit():
    return fit_from_params(Config().terrain)


def test_commands_at_10hz_on_sim_time_equal_core(fit):
    config = Config()
    x = initial_guidance_state(config, fit.model)
    step_ns, dt_ns, end_ns = 20_000_000, 100_000_000, 5_000_000_000
    with ros_context() as (ctx, ex, nodes):
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={"use_sim_time": True}))
        test = add(ex, nodes, Node("guidance_driver", context=ctx))
        cmds, thrusts, paths, attitudes = [], [], [], []
        cmd_sub = test.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, cmds.append, cv.STREAM_QOS)
        test.create_subscription(WrenchStamped, cv.THRUST_TOPIC, thrusts.append, cv.STREAM_QOS)
        test.create_subscription(QuaternionStamped, cv.ATTITUDE_REFERENCE_TOPIC, attitudes.append, cv.STREAM_QOS)
        test.create_subscription(Path, cv.PREDICTED_PATH_TOPIC, paths.append, cv.STREAM_QOS)
        model_pub = test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        state_pub = test.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
        clock_pub = test.create_publisher(Clock, cv.CLOCK_TOPIC, cv.CLOCK_QOS)
        floor = floor_for_fit(fit, config.terrain)
        model_pub.publish(cv.encode_terrain_model(fit.model.length_m, config.guidance.clearance_m,
                                                  fit.model.coefficients, floor))
        wait_for_subscribers(ex, state_pub)
        wait_for_subscribers(ex, clock_pub)
        wait_for_publishers(ex, cmd_sub)
        assert spin_until(ex, lambda: guidance.terrain is not None, 10)
        # Drive sim time like the sim does: state(t) then /clock(t), 50 Hz, lockstep at the ticks.
        for t in range(0, end_ns, step_ns):
            state_pub.publish(cv.state_to_odometry(x, t))
            clock_pub.publish(Clock(clock=cv.ns_to_time(t)))
            if t % dt_ns == 0:
                assert spin_until(ex, lambda: cmds and cv.time_to_ns(cmds[-1].header.stamp) == t, 5), t
            else:
                for _ in range(3):
                    ex.spin_once(timeout_sec=0.001)
        spin_until(ex, lambda: False, 0.2)
    stamps = [cv.time_to_ns(m.header.stamp) for m in cmds]
    assert abs(len(stamps) - 50) <= 1
    assert stamps == sorted(set(stamps))
    assert all(s % dt_ns == 0 for s in stamps)
    assert guidance.stale_solves == 0
    u = np.array([cv.wrench_to_vector(m)[0] for m in cmds])
    lo, hi = input_bounds(config.vehicle)
    assert np.all(u >= lo - 1e-8) and np.all(u <= hi + 1e-8)
    # Same state every tick, same warm-start chain: the core must give the same sequence.
    ocp = GuidanceOCP(config.vehicle, config.guidance)
    plan = path_plan(config, fit.model, floor)  # as the node plans the path on the terrain model
    expected = np.array([ocp.solve(x, fit.model, floor=floor, plan=plan).u0 for _ in stamps])
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9)
    # the point mass holds the attitude: every command goes with the reference theta_hold, same stamp
    pitch = [cv.quaternion_to_pitch(m) for m in attitudes]
    assert [stamp for _, stamp in pitch] == stamps
    theta_hold = calibrate(config.vehicle, config.aero).theta_trim + config.truth.pitch_offset_rad
    assert max(abs(theta - theta_hold) for theta, _ in pitch) < 1e-12 and theta_hold > 0.01
    T = np.array([cv.wrench_to_vector(m)[0] for m in thrusts])
    assert T.shape == u.shape and np.all(T >= -1e-8)
    assert len(paths[-1].poses) == config.guidance.horizon_steps + 1
    assert paths[-1].poses[0].pose.position.x == pytest.approx(x[0])
    assert cv.time_to_ns(paths[-1].poses[1].header.stamp) - cv.time_to_ns(paths[-1].poses[0].header.stamp) == dt_ns


def test_no_state_no_command_and_diagnostic(fit):
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, Guidance(context=ctx, parameters={"node.diagnostics_period_s": 0.2}))
        test = add(ex, nodes, Node("guidance_watcher", context=ctx))
        cmds, diags = [], []
        test.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, cmds.append, cv.STREAM_QOS)
        test.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 10)
        model_pub = test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        model_pub.publish(cv.encode_terrain_model(fit.model.length_m, 30.0, fit.model.coefficients))

        def why():
            return [s for d in diags for s in d.status
                    if s.name == "tfnmpc/guidance" and s.level == cv.WARN and "state" in s.message]
        assert spin_until(ex, why, 10)
        spin_until(ex, lambda: False, 1.0)  # 10 ticks of wall time
        assert cmds == []
        assert "terrain model" not in why()[-1].message  # the model is there; only the state is missing


def test_the_expected_wait_for_a_state_is_quiet_and_a_long_one_warns(fit):
    """Waiting for a state (start-up, a survey's next leg) is a WARN diagnostic at once, but a WARN in the
    log only after node.wait_warn_after_s of wall time: the first report of a wait never is one, and the
    log line comes once the wait is longer (bounded by ordering, not by a rate)."""
    params = {"node.diagnostics_period_s": 0.05, "node.wait_warn_after_s": 2.0}  # 40 periods
    with ros_context() as (ctx, ex, nodes):
        guidance = add(ex, nodes, Guidance(context=ctx, parameters=params))
        test = add(ex, nodes, Node("wait_watcher", context=ctx))
        diags = []
        test.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 100)

        def waits():
            return [s for d in diags for s in d.status if s.name == "tfnmpc/guidance" and "waiting" in s.message]

        assert spin_until(ex, waits, 10)
        assert guidance.wait_warnings == 0 and waits()[0].level == cv.WARN
        assert spin_until(ex, lambda: guidance.wait_warnings >= 1, 10)
        assert len(waits()) >= 2  # it was reported before it was logged
