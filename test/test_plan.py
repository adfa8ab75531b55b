"""Path plan (core/guidance/plan.py): the coarse whole-path optimum and the terminal cost that pulls towards it."""

import dataclasses

import numpy as np
import pytest
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from ros_helpers import add, ros_context, spin_until, wait_for_publishers, wait_for_subscribers
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray
from synthetic import GENTLE, ROUGH, floor_of

from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.plan import PlanProfile, path_plan
from tfnmpc_ros.core.params import Config, ConfigError, GuidanceParams
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance


def planned_config(**guidance) -> Config:
    return Config().replace(guidance=GuidanceParams(plan_enabled=True, **guidance))


def straight_plan(V=25.0, K=11, dt=1.0, h=300.0) -> PlanProfile:
    t = np.arange(K) * dt
    x = np.column_stack([V * t, h + 0.5 * V * t, np.full(K, V), np.zeros(K)])
    return PlanProfile(t=t, x=x, length_m=V * t[-1])


def test_plan_profile_rejects_bad_input():
    t = np.arange(3.0)
    good = np.column_stack([t * 25.0, np.full(3, 300.0), np.full(3, 25.0), np.zeros(3)])
    with pytest.raises(ValueError, match=">= 2 states"):
        PlanProfile(t=t[:1], x=good[:1], length_m=50.0)
    with pytest.raises(ValueError, match="finite"):
        PlanProfile(t=t, x=np.where(good == 300.0, np.nan, good), length_m=50.0)
    with pytest.raises(ValueError, match="increase"):
        PlanProfile(t=t, x=good[::-1], length_m=50.0)
    with pytest.raises(ConfigError, match="guidance.plan_step_s"):
        GuidanceParams(plan_step_s=0.0)
    with pytest.raises(ConfigError, match="guidance.plan_weight_altitude"):
        GuidanceParams(plan_weight_altitude=-1.0)


def test_target_is_the_plan_one_preview_after_it_passed_the_vehicle():
    plan = straight_plan()
    # the plan passes p_x = 50 m at t = 2 s; 3 s later it is at t = 5 s
    np.testing.assert_allclose(plan.target(50.0, 3.0), plan.x[5], atol=1e-12)
    np.testing.assert_allclose(plan.target(62.5, 1.0), [87.5, 300.0 + 0.5 * 87.5, 25.0, 0.0], atol=1e-12)
    # beyond the plan's end: straight on at its final state
    beyond = plan.target(250.0, 2.0)
    np.testing.assert_allclose(beyond, [300.0, plan.x[-1, 1], 25.0, 0.0], atol=1e-12)


def test_path_plan_keeps_the_margin_above_the_floor_and_starts_at_the_nominal_entry():
    config = planned_config()
    g = config.guidance
    floor = floor_of(ROUGH)
    plan = path_plan(config, ROUGH, floor)
    assert plan.success, plan.status
    np.testing.assert_allclose(plan.x[0], [0.0, ROUGH.h_t(0.0) + g.clearance_m, 25.0, 0.0], atol=1e-9)
    assert plan.x[-1, 0] >= ROUGH.length_m
    margin = plan.x[1:, 1] - floor.at(plan.x[1:, 0]) - g.min_clearance_m - g.plan_margin_m
    assert margin.min() >= -1e-4  # the plan's NLP tolerance (1e-6) on the floor rows, in m
    assert np.all(plan.x[1:, 2] >= config.vehicle.min_speed_mps - 1e-4)


def test_terminal_cost_pulls_the_end_of_the_preview_towards_the_plan():
    config = planned_config()
    floor = floor_of(GENTLE)
    x0 = np.array([500.0, float(GENTLE.h_t(500.0)) + 30.0, 25.0, 0.0])
    ocp = GuidanceOCP(config.vehicle, config.guidance)
    off = ocp.solve(x0, GENTLE, floor=floor)
    # a plan 40 m above the terrain from 500 m on: the preview's end must move towards it
    q = np.arange(0.0, 4000.0, 25.0)
    t = q / 25.0
    x = np.column_stack([q, GENTLE.h_t(q) + 70.0, np.full(q.size, 25.0), np.zeros(q.size)])
    plan = PlanProfile(t=t, x=x, length_m=GENTLE.length_m)
    ocp.reset()
    on = ocp.solve(x0, GENTLE, floor=floor, plan=plan)
    assert off.success and on.success
    x_T = plan.target(x0[0], float(ocp.t[-1]))
    assert abs(on.X[-1, 1] - x_T[1]) < 0.2 * abs(off.X[-1, 1] - x_T[1])
    assert on.X[-1, 1] > off.X[-1, 1] + 10.0
    # without a plan (or with a failed one) the cost is off: the same solve as the plan-free guidance
    ocp.reset()
    none = ocp.solve(x0, GENTLE, floor=floor)
    np.testing.assert_allclose(none.u0, off.u0, atol=1e-7)
    ocp.reset()
    failed = ocp.solve(x0, GENTLE, floor=floor, plan=dataclasses.replace(plan, success=False))
    np.testing.assert_allclose(failed.u0, off.u0, atol=1e-7)


def test_terminal_target_never_below_the_floor():
    config = planned_config()
    g = config.guidance
    floor = floor_of(GENTLE)
    low = straight_plan(h=0.0, K=200)  # far below the terrain
    ocp = GuidanceOCP(config.vehicle, config.guidance)
    x0 = np.array([100.0, float(GENTLE.h_t(100.0)) + 30.0, 25.0, 0.0])
    p = ocp.parameters(x0, GENTLE.length_m, g.clearance_m, GENTLE.coefficients, floor, plan=low)
    W, x_T = ocp.tr.layout.view(p, "sqrt_W_T"), ocp.tr.layout.view(p, "x_T")
    assert x_T[1] == pytest.approx(float(floor.at(x_T[0])) + g.min_clearance_m + g.plan_margin_m)
    np.testing.assert_allclose(W ** 2, [g.plan_weight_downrange, g.plan_weight_altitude,
                                   g.plan_weight_speed, g.plan_weight_flight_path])


@pytest.mark.timeout(120)
def test_guidance_node_plans_the_path_and_flies_the_core_solve():
    config = planned_config()
    floor = floor_of(GENTLE)
    plan = path_plan(config, GENTLE, floor)
    x = np.array([0.0, float(GENTLE.h_t(0.0)) + 30.0, 25.0, 0.0])
    with ros_context() as (ctx, ex, nodes):
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={"use_sim_time": True,
                                                                    "guidance.plan_enabled": True}))
        test = add(ex, nodes, Node("plan_driver", context=ctx))
        cmds = []
        cmd_sub = test.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, cmds.append, cv.STREAM_QOS)
        model_pub = test.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        state_pub = test.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
        clock_pub = test.create_publisher(Clock, cv.CLOCK_TOPIC, cv.CLOCK_QOS)
        model_pub.publish(cv.encode_terrain_model(GENTLE.length_m, 30.0, GENTLE.coefficients, floor))
        wait_for_subscribers(ex, state_pub)
        wait_for_subscribers(ex, clock_pub)
        wait_for_publishers(ex, cmd_sub)
        assert spin_until(ex, lambda: guidance.path_plan is not None, 30)
        assert guidance.path_plan.success
        np.testing.assert_allclose(guidance.path_plan.x, plan.x, atol=1e-9)
        for k in range(10):
            t = k * 100_000_000
            state_pub.publish(cv.state_to_odometry(x, t))
            clock_pub.publish(Clock(clock=cv.ns_to_time(t)))
            assert spin_until(ex, lambda: cmds and cv.time_to_ns(cmds[-1].header.stamp) == t, 5), t
    u = np.array([cv.wrench_to_vector(m)[0] for m in cmds])
    ocp = GuidanceOCP(config.vehicle, config.guidance)
    expected = np.array([ocp.solve(x, GENTLE, floor=floor, plan=plan).u0 for _ in u])
    np.testing.assert_allclose(u, expected, rtol=0, atol=1e-9)


def test_a_replan_reuses_the_built_nlp_and_gives_the_fresh_answer():
    from tfnmpc_ros.core.guidance import optimum

    config = planned_config()
    floor = floor_of(ROUGH)
    path_plan(config, ROUGH, floor, 30.0)
    built = dict(optimum._BUILT)
    again = path_plan(config, ROUGH, floor, 40.0)  # a new h_c: a parameter, not a new NLP
    assert optimum._BUILT == built
    optimum._BUILT.clear()
    fresh = path_plan(config, ROUGH, floor, 40.0)
    np.testing.assert_array_equal(again.x, fresh.x)
    assert again.x[0, 1] == pytest.approx(ROUGH.h_t(0.0) + 40.0)


def test_a_plan_that_turns_back_is_no_plan_and_does_not_raise(monkeypatch):
    """On terrain steeper than the vehicle can follow, the coarse optimum can end with V_T < 0 between
    its nodes (seen on config/patagonia_exploradores_dem.tif): the closed loop then flies without a
    plan, as the guidance node does, instead of the run failing."""
    from types import SimpleNamespace

    import tfnmpc_ros.core.guidance.optimum as optimum

    t = np.arange(6.0)
    p_x = np.array([0.0, 25.0, 50.0, 48.0, 49.0, 75.0])  # back 2 m after t = 2 s
    x = np.column_stack([p_x, np.full(6, 330.0), np.array([25.0, 25.0, 25.0, -2.0, 5.0, 25.0]), np.zeros(6)])
    log = SimpleNamespace(t=t, x=x, success=np.ones(6, bool), status=["Solve_Succeeded"])
    monkeypatch.setattr(optimum, "whole_path_optimum", lambda *a, **k: (log, 0.0))
    plan = path_plan(planned_config(), GENTLE, None)
    assert not plan.success and "downrange decreases" in plan.status
    np.testing.assert_array_equal(plan.x[:, 0], [0.0, 25.0, 50.0, 75.0])  # the forward part
    # a step of round-off size is dropped, as before, and the plan stands
    x[:, 0], x[:, 2] = [0.0, 25.0, 50.0, 50.0 + 1e-12, 75.0, 100.0], 25.0
    plan = path_plan(planned_config(), GENTLE, None)
    assert plan.success and plan.x[:, 0].tolist() == [0.0, 25.0, 50.0, 75.0, 100.0]
