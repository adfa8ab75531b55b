"""guidance node faults (README "Faults"): real node, rclpy executor, failures injected via solve_fn."""

import dataclasses
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from ros_helpers import add, ros_context, spin_until, wait_for_publishers, wait_for_subscribers
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.core.guidance.fallback import safe_command
from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_from_params
from tfnmpc_ros.core.vehicle.point_mass import f_d, input_bounds
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes import diag_keys as dk
from tfnmpc_ros.nodes.guidance import Guidance

pytestmark = pytest.mark.timeout(120)
DT = 100_000_000
STEP = 20_000_000
CONFIG = Config()
LO, HI = input_bounds(CONFIG.vehicle)


@pytest.fixture(scope="module")
def fit():
    return fit_from_params(CONFIG.terrain)


class Rig:
    """Guidance on sim time driven like the sim does: state(t) then /clock(t) every 20 ms."""

    def __init__(self, ctx, ex, nodes, fit, state_qos=cv.STREAM_QOS, **params):
        self.ex = ex
        self.g = add(ex, nodes, Guidance(context=ctx, parameters={"use_sim_time": True, **params}))
        self.node = add(ex, nodes, Node("fault_driver", context=ctx))
        self.cmds, self.diags = [], []
        cmd_sub = self.node.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, self.cmds.append, cv.STREAM_QOS)
        self.node.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, self._diag, 100)
        model_pub = self.node.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        self.state_pub = self.node.create_publisher(Odometry, cv.STATE_TOPIC, state_qos)
        self.clock_pub = self.node.create_publisher(Clock, cv.CLOCK_TOPIC, cv.CLOCK_QOS)
        self.floor = floor_for_fit(fit, CONFIG.terrain)
        model_pub.publish(cv.encode_terrain_model(fit.model.length_m, CONFIG.guidance.clearance_m,
                                                  fit.model.coefficients, self.floor))
        wait_for_subscribers(ex, self.state_pub)
        wait_for_subscribers(ex, self.clock_pub)
        wait_for_publishers(ex, cmd_sub)
        assert spin_until(ex, lambda: self.g.terrain is not None, 10)
        self.x = initial_guidance_state(CONFIG, fit.model)
        if state_qos.reliability != cv.STREAM_QOS.reliability:
            # best effort may drop the samples sent while the match settles: repeat the first one
            assert spin_until(ex, lambda: self.state_pub.publish(cv.state_to_odometry(self.x, 0))
                              or self.g.state is not None, 10)

    def _diag(self, msg):
        self.diags.extend(s for s in msg.status if s.name == "tfnmpc/guidance")

    def stamps(self):
        return [cv.time_to_ns(m.header.stamp) for m in self.cmds]

    def run(self, t0_ns, t1_ns, state=True, x_of=None):
        """Drive [t0, t1): publish the state (x_of(t) or the flown state) and the clock every 20 ms. At a
        tick with a state, wait for the command stamped t; without a state the tick is handled once the
        clock is dt/2 past it (wait for it at the first step after that). The flown state follows the
        commands (prediction model, one 0.1 s step per tick)."""
        pending = None
        for t in range(t0_ns, t1_ns, STEP):
            if state:
                self.state_pub.publish(cv.state_to_odometry(x_of(t) if x_of else self.x, t))
            self.clock_pub.publish(Clock(clock=cv.ns_to_time(t)))
            if state and t % DT == 0:
                assert spin_until(self.ex, lambda: self.cmds and self.stamps()[-1] == t, 10), t
                u, _ = cv.wrench_to_vector(self.cmds[-1])
                self.x = np.asarray(f_d(self.x, u, CONFIG.vehicle, DT * 1e-9)).reshape(-1)
                continue
            if not state and t % DT == 0:
                pending = len(self.cmds)
            if pending is not None and t % DT >= DT // 2:
                n = pending
                assert spin_until(self.ex, lambda: len(self.cmds) > n, 10), t
                pending = None
            for _ in range(3):
                self.ex.spin_once(timeout_sec=0.001)

    def modes(self):
        return [m for _s, m in self.g.command_modes]

    def u(self):
        return np.array([cv.wrench_to_vector(m)[0] for m in self.cmds])


def assert_bounded(u):
    assert np.all(np.isfinite(u)) and np.all(u >= LO - 1e-8) and np.all(u <= HI + 1e-8)


def failing(real, bad_calls, result="nan"):
    """solve_fn that fails (NaN result with a failure status, or an exception) on the given call numbers."""
    calls = {"n": 0, "failed_u0": []}

    def fn(x, terrain, **kwargs):
        k = calls["n"]
        calls["n"] += 1
        sol = real(x, terrain, **kwargs)
        if k in bad_calls:
            if result == "raise":
                raise RuntimeError("injected solver crash")
            bad = dataclasses.replace(sol, success=False, status="Maximum_Iterations_Exceeded",
                                      u0=np.full(2, np.nan) if result == "nan" else np.array([HI[0] + 50, LO[1] - 50]))
            calls["failed_u0"].append(bad.u0)
            return bad
        return sol
    return fn, calls


def assert_every_tick_status_is_whole(diags):
    """Every tick status carries what its readers need (nodes/diag_keys.py: Guidance.TICK on each, the
    SOLVE keys on each that solved), so no reader's column is a silent NaN or -1."""
    G = dk.Guidance
    ticks = [cv.diagnostic_values(d) for d in diags if G.STAMP_NS in cv.diagnostic_values(d)]
    assert ticks
    for v in ticks:
        assert dk.missing(v, G.TICK) == [], v
        if any(k in v for k in G.SOLVE):
            assert dk.missing(v, G.SOLVE) == [], v


@pytest.mark.parametrize("result", ["nan", "out_of_bounds", "raise"])
def test_failed_solve_flies_plan_then_safe_command_then_resumes(fit, result):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        fn, calls = failing(rig.g.ocp.solve, set(range(10, 35)), result)
        rig.g.solve_fn = fn
        rig.run(0, 4_500_000_000)
        modes = rig.modes()
        assert modes[:10] == ["nmpc"] * 10
        # the plan of tick 9 holds N = 20 inputs; u_0 was flown at tick 9, u_1 .. u_19 at ticks 10 .. 28
        assert modes[10:29] == ["plan"] * 19
        assert modes[29:35] == ["safe"] * 6                  # then the safe command
        assert modes[35:] == ["nmpc"] * (len(modes) - 35)    # and normal guidance resumes by itself
        u = rig.u()
        assert_bounded(u)
        assert rig.g.failures == 25 and rig.g.safe_commands == 6 and rig.g.plan_commands == 19
        errors = [d for d in rig.diags if d.level == cv.ERROR]
        assert errors and all("SAFE COMMAND" in d.message for d in errors)
        assert any("flying the previous plan" in d.message for d in rig.diags if d.level == cv.WARN)
        # cold start after a failure; the first solve after the fault window starts cold
        starts = [cv.diagnostic_values(d).get("start") for d in rig.diags if "stamp_ns" in cv.diagnostic_values(d)]
        assert starts[35] == "cold"
        assert np.all(u[29:35, 1] >= 0)  # level flight, below the safe climb angle: the nose only goes up
        if result != "raise":  # no failed command was ever published
            assert not np.any(np.all(np.isclose(u[:, None, :], np.array(calls["failed_u0"])[None]), axis=2))
        assert_every_tick_status_is_whole(rig.diags)  # nmpc, plan and safe ticks alike


def test_plan_commands_are_the_previous_solution_inputs(fit):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        fn, _ = failing(rig.g.ocp.solve, {5, 6, 7})
        rig.g.solve_fn = fn
        rig.run(0, 800_000_000)
        good = rig.g.last_solution      # solve 4's solution is the plan of ticks 5-7
        u = rig.u()
        np.testing.assert_array_equal(u[5:8], np.clip(good.U[1:4], LO, HI))


def test_stale_state_gives_the_safe_command_and_recovers(fit):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        rig.run(0, 1_000_000_000)
        rig.run(1_000_000_000, 2_000_000_000, state=False)   # the state stops, the clock goes on
        rig.run(2_000_000_000, 2_600_000_000)
        modes = rig.modes()
        assert modes[:10] == ["nmpc"] * 10
        assert "safe" in modes[10:20] and modes[-3:] == ["nmpc"] * 3
        # 0.3 s without a state: ticks 1.0 .. 1.3 may still solve from the last state (stale solves)
        assert modes[10:20].count("safe") >= 6
        assert rig.g.stale_ticks >= 6
        assert_bounded(rig.u())
        assert any(d.level == cv.ERROR and "no fresh state" in d.message for d in rig.diags)
        assert_every_tick_status_is_whole(rig.diags)  # the safe command without a solve too


def test_bad_states_are_rejected_and_the_last_good_one_is_used(fit):
    bad = [[np.nan, 0, 25, 0], [0, 100, 0.0, 0.0], [0, 100, 25, 1.6], [np.inf, 0, 25, 0]]
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        rig.run(0, 500_000_000)
        for i, x in enumerate(bad):
            msg = cv.state_to_odometry([0, 0, 25, 0], 500_000_000 + i)
            msg.pose.pose.position.x, msg.pose.pose.position.z = float(x[0]), float(x[1])
            msg.twist.twist.linear.x = float(x[2] * math.cos(x[3]))
            msg.twist.twist.linear.z = float(x[2] * math.sin(x[3]))
            rig.state_pub.publish(msg)
        assert spin_until(ex, lambda: rig.g.bad_states >= 3, 5)
        rig.run(500_000_000, 1_000_000_000)
        assert rig.modes() == ["nmpc"] * len(rig.modes())
        assert rig.g.bad_states >= 3  # V_T = 0 from a zero twist decodes to gamma = 0: V_T <= 0 rejected


def test_future_duplicate_and_old_stamps_are_rejected_and_never_freeze(fit):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        rig.run(0, 500_000_000)
        rig.state_pub.publish(cv.state_to_odometry(rig.x, 100_000_000_000))   # 100 s in the future
        rig.state_pub.publish(cv.state_to_odometry(rig.x, 480_000_000))       # duplicate of the newest
        rig.state_pub.publish(cv.state_to_odometry(rig.x, 200_000_000))       # older
        assert spin_until(ex, lambda: rig.g.rejected_stamps >= 3, 5)
        rig.run(500_000_000, 1_500_000_000)
        assert rig.modes() == ["nmpc"] * 15
        assert rig.stamps()[-1] == 1_400_000_000


def test_backward_clock_jump_resets_and_goes_on(fit):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        rig.run(0, 1_000_000_000)
        x_restart = rig.x.copy()
        rig.run(0, 1_000_000_000, x_of=lambda t: x_restart)  # sim restart / bag loop: time from 0 again
        assert rig.g.clock_resets == 1
        assert len(rig.cmds) == 20 and rig.stamps()[10:] == list(range(0, 1_000_000_000, DT))
        assert any("clock jumped back" in d.message for d in rig.diags)


def test_best_effort_state_publisher_is_heard(fit):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit, state_qos=qos_profile_sensor_data)
        rig.run(0, 500_000_000)
        assert rig.modes() == ["nmpc"] * 5
        assert rig.g.cmd_pub.qos_profile.reliability == cv.STREAM_QOS.reliability  # commands stay reliable
        assert rig.cmds[-1].header.frame_id == cv.VELOCITY_FRAME  # u1 along, u2 normal to the velocity


def test_safe_command_in_node_equals_core(fit):
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        fn, _ = failing(rig.g.ocp.solve, set(range(0, 100)))
        rig.g.solve_fn = fn
        xs = []
        rig.run(0, 300_000_000, x_of=lambda t: xs.append(rig.x.copy()) or rig.x)
        assert rig.modes() == ["safe"] * 3
        # the state published at the last tick, 0.2 s
        expected = safe_command(xs[10], CONFIG.vehicle, rig.g.floor_fn).u
        np.testing.assert_allclose(rig.u()[-1], expected, rtol=0, atol=1e-12)


def test_use_sim_time_switch_resets_and_goes_on(fit):
    from rclpy.parameter import Parameter

    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        rig.run(0, 500_000_000)
        assert rig.g.set_parameters([Parameter("use_sim_time", value=False)])[0].successful
        assert spin_until(ex, lambda: rig.g.clock_resets == 1, 5)
        assert spin_until(ex, lambda: any("clock source changed" in d.message for d in rig.diags), 5)
        # on the system clock now: wall-stamped states are flown again
        assert spin_until(ex, lambda: rig.state_pub.publish(
            cv.state_to_odometry(rig.x, rig.g.get_clock().now().nanoseconds)) or
            rig.g.commands_published > 5, 10)


def test_non_uniform_plan_times_are_used_for_the_path_and_the_fallback(fit):
    from types import SimpleNamespace

    from nav_msgs.msg import Path

    t_grid = np.concatenate([np.arange(9) * 0.1, 0.8 + 1.25 * np.arange(1, 13)])  # 8 x 0.1 s, 12 x 1.25 s

    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        paths = []
        rig.node.create_subscription(Path, cv.PREDICTED_PATH_TOPIC, paths.append, cv.STREAM_QOS)
        real = rig.g.ocp.solve
        calls = {"n": 0}

        def with_t(x, terrain, **kwargs):
            sol = real(x, terrain, **kwargs)
            calls["n"] += 1
            fields = {k: getattr(sol, k) for k in sol.__dataclass_fields__}
            if calls["n"] > 3:
                fields.update(success=False, status="Maximum_Iterations_Exceeded")
            np.testing.assert_allclose(fields["t"], t_grid, rtol=0, atol=1e-12)  # the default grid
            return SimpleNamespace(**fields)
        rig.g.solve_fn = with_t
        rig.run(0, 600_000_000)
        assert spin_until(ex, lambda: len(paths) >= 3, 5)
        offs = [cv.time_to_ns(p.header.stamp) - cv.time_to_ns(paths[-1].poses[0].header.stamp)
                for p in paths[-1].poses]
        np.testing.assert_array_equal(offs, np.round(t_grid * 1e9).astype(np.int64))
        plan = rig.g.last_solution  # solve 3 (tick 0.2 s) is the plan of ticks 0.3 .. 0.5
        np.testing.assert_array_equal(rig.u()[3:6], np.clip(plan.U[1:4], LO, HI))
        assert rig.modes() == ["nmpc"] * 3 + ["plan"] * 3


def test_weight_change_in_flight_takes_over_at_a_tick(fit):
    from rclpy.parameter import Parameter

    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit)
        rig.run(0, 300_000_000)
        assert rig.g.set_parameters([Parameter("guidance.weight_altitude", value=3.0)])[0].successful
        assert spin_until(ex, lambda: rig.g._pending_ocp is not None, 30)
        rig.run(300_000_000, 600_000_000)
        assert rig.g.parameter_updates == 1 and rig.g.ocp.weight_values["weight_altitude"] == 3.0
        assert rig.modes() == ["nmpc"] * 6
        starts = [cv.diagnostic_values(d).get("start") for d in rig.diags if "stamp_ns" in cv.diagnostic_values(d)]
        assert starts[3] == "cold"
