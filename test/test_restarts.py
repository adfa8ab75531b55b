"""Restarts mid-flight (accelerated, one executor): a guidance restart and a sim restart recover
within 1 s of sim time; a terrain server restart with a new path switches the model atomically."""

import numpy as np
import pytest
from ros_helpers import NO_VERDICT, add, ros_context, spin_until

from tfnmpc_ros.core.params import Config
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

pytestmark = pytest.mark.timeout(240)
ST = {"use_sim_time": True}
SIM = {**ST, "node.mode": "accelerated", "node.lockstep_timeout_s": 60.0, "sim.max_time_s": 600.0}


def remove(ex, nodes, node):
    ex.remove_node(node)
    nodes.remove(node)
    node.destroy_node()


def sim_s(sim):
    return sim._t_ns() * 1e-9


def test_guidance_restart_recovers_within_1s_of_sim_time():
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        g1 = add(ex, nodes, Guidance(context=ctx, parameters=ST))
        sim = add(ex, nodes, Sim(context=ctx, parameters=SIM))
        assert spin_until(ex, lambda: sim.started and sim_s(sim) >= 2.0, 60)
        remove(ex, nodes, g1)
        t_down = sim_s(sim)
        spin_until(ex, lambda: False, 1.0)               # one wall second without a guidance
        g2 = add(ex, nodes, Guidance(context=ctx, parameters=ST))
        assert spin_until(ex, lambda: g2.commands_published > 0, 30)
        t_back = g2.commands[0][0] * 1e-9
        assert spin_until(ex, lambda: sim_s(sim) >= t_down + 3.0, 60)
        assert t_back - t_down <= 1.0, (t_down, t_back)
        assert sim.lockstep_timeouts == 0 and sim.republished >= 1
        assert [m for _s, m in g2.command_modes][-10:] == ["nmpc"] * 10


def test_sim_restart_recovers_within_1s_of_sim_time():
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        g = add(ex, nodes, Guidance(context=ctx, parameters=ST))
        s1 = add(ex, nodes, Sim(context=ctx, parameters=SIM))
        assert spin_until(ex, lambda: s1.started and sim_s(s1) >= 3.0, 60)
        remove(ex, nodes, s1)
        n_before = g.commands_published
        s2 = add(ex, nodes, Sim(context=ctx, parameters=SIM))  # starts again from t = 0, p_x = 0
        assert spin_until(ex, lambda: s2.started and sim_s(s2) >= 2.0, 60)
        assert g.clock_resets >= 1
        first_new = [st for st, _u in list(g.commands)[n_before - len(g.commands):] if st < 3_000_000_000]
        assert first_new and first_new[0] * 1e-9 <= 1.0
        assert s2.lockstep_timeouts == 0
        assert [m for _s, m in g.command_modes][-10:] == ["nmpc"] * 10


def test_terrain_server_restart_with_new_model_switches_atomically():
    wp = Config().terrain.waypoint_array()
    other = [float(v) for v in np.concatenate([wp[0], wp[0] + 0.5 * (wp[1] - wp[0])])]  # half the path
    with ros_context() as (ctx, ex, nodes):
        server = add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        g = add(ex, nodes, Guidance(context=ctx, parameters=ST))
        used = []
        real = g.solve_fn
        g.solve_fn = lambda x, terrain, **kwargs: (used.append(terrain.length_m), real(x, terrain, **kwargs))[1]
        sim = add(ex, nodes, Sim(context=ctx, parameters=SIM))
        assert spin_until(ex, lambda: sim.started and sim_s(sim) >= 2.0, 60)
        L_old = server.fit.model.length_m
        remove(ex, nodes, server)
        server2 = add(ex, nodes, TerrainServer(context=ctx, parameters={"terrain.waypoints": other, **NO_VERDICT}))
        L_new = server2.fit.model.length_m
        assert spin_until(ex, lambda: used and used[-1] == L_new and sim_s(sim) >= 6.0, 60)
        k = used.index(L_new)
        assert set(used[:k]) == {L_old} and set(used[k:]) == {L_new}   # one switch, never mixed
        assert sim.terrain.length_m == L_new and g.terrain.length_m == L_new
        assert sim.lockstep_timeouts == 0


def test_a_state_sent_again_is_the_same_measurement():
    """While the accelerated sim waits for a tick's command it sends the tick's state again (for a
    guidance that restarted): the same message, not a new measurement with new noise under the same
    stamp, which a guidance holding that stamp would have to reject as a different state."""
    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from tfnmpc_ros.nodes import convert as cv

    noisy = {**SIM, "sim.model": "longitudinal", "truth.noise_altitude_m": 0.5, "truth.seed": 3,
             "node.wait_for_guidance": False, "node.start_subscribers": 0}
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        watcher = add(ex, nodes, Node("state_watcher", context=ctx))
        states = []
        watcher.create_subscription(Odometry, cv.STATE_TOPIC, lambda m: states.append(cv.odometry_to_state(m)), 100)
        sim = add(ex, nodes, Sim(context=ctx, parameters=noisy))
        assert spin_until(ex, lambda: sim.republished >= 2 and len(states) >= 3, 30)  # no command comes
    first = states[0][1]
    copies = [x for x, stamp in states if stamp == first]
    assert len(copies) >= 3 and all(np.array_equal(x, copies[0]) for x in copies), copies
