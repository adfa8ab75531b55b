"""Soak: the whole system (terrain_server, guidance, sim accelerated, recorder) in one executor, with
faults injected at random (seeded): solver failures (NaN, failed status, out-of-bounds, exceptions) via
the guidance's solve_fn hook, bad and future-/old-stamped states on /tfnmpc/state, and an in-flight h_c
change on terrain_server. It must end with every node alive, the bag readable and complete, and no
command from a failed solve.

Normal suite: 30 s of sim time. Slow tier (TFNMPC_SLOW=1): 300 s (5 minutes) on a 8.1 km path.
"""

import dataclasses
import time

import numpy as np
import pytest
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock

from ros_helpers import add, ros_context, spin_until
from tfnmpc_ros.bag.reader import bag_info, read_bag
from tfnmpc_ros.bag.recorder import Recorder, drain
from tfnmpc_ros.bag.report import load_run
from tfnmpc_ros.core.vehicle.point_mass import input_bounds
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

_WP = Config().terrain.waypoint_array()
LONG_WAYPOINTS = [float(v) for v in np.concatenate([_WP[0], _WP[0] + 3.0 * (_WP[1] - _WP[0])])]  # 8.1 km


class FaultySolver:
    """solve_fn wrapper: bursts of failures of a random kind, seeded."""

    def __init__(self, real, rng, p_start=0.02, max_burst=30):
        self.real, self.rng, self.p, self.max_burst = real, rng, p_start, max_burst
        self.left, self.kind = 0, None
        self.failed = []   # (state, kind, u0 or None) of every failed solve

    def __call__(self, x, terrain, **kwargs):
        if self.left == 0 and self.rng.random() < self.p:
            self.left = int(self.rng.integers(1, self.max_burst + 1))
            self.kind = self.rng.choice(["nan", "status", "bounds", "raise"])
        sol = self.real(x, terrain, **kwargs)
        if self.left == 0:
            return sol
        self.left -= 1
        if self.kind == "raise":
            self.failed.append((x.copy(), "raise", None))
            raise RuntimeError("injected solver crash")
        if self.kind == "nan":
            sol = dataclasses.replace(sol, u0=np.full(2, np.nan), success=False, status="Invalid_Number_Detected")
        elif self.kind == "status":
            sol = dataclasses.replace(sol, success=False, status="Maximum_Iterations_Exceeded")
        else:
            sol = dataclasses.replace(sol, u0=sol.u0 + np.array([500.0, -500.0]))
        self.failed.append((x.copy(), self.kind, sol.u0.copy()))
        return sol


def soak(tmp_path, sim_s: float, seed: int, waypoints=None):
    rng = np.random.default_rng(seed)
    bag = tmp_path / "soak.mcap"
    common = {"terrain.waypoints": waypoints} if waypoints else {}
    st = {"use_sim_time": True}
    with ros_context() as (ctx, ex, nodes):
        recorder = add(ex, nodes, Recorder(context=ctx, output=str(bag)))
        server = add(ex, nodes, TerrainServer(context=ctx, parameters=common))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={**common, **st,
                                                                    "node.history_length": 100_000}))
        faulty = FaultySolver(guidance.solve_fn, rng)
        guidance.solve_fn = faulty
        sim = add(ex, nodes, Sim(context=ctx, parameters={**common, **st, "node.mode": "accelerated",
                                                         "node.start_subscribers": 2, "sim.max_time_s": sim_s,
                                                         "node.history_length": 100_000}))
        injector = add(ex, nodes, Node("fault_injector", context=ctx))
        bad_pub = injector.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
        injected = {"n": 0, "h_c": False}

        def on_clock(msg):
            t = cv.time_to_ns(msg.clock)
            if rng.random() < 0.01 and sim.x is not None:
                kind = rng.integers(0, 3)
                x = sim.sim.model.guidance_state(sim.x)
                if kind == 0:
                    x = np.array([np.nan, x[1], x[2], x[3]])
                stamp = t + 50_000_000_000 if kind == 1 else t - 500_000_000 if kind == 2 else t
                bad_pub.publish(cv.state_to_odometry(x, max(stamp, 0)))
                injected["n"] += 1
            if not injected["h_c"] and t >= sim_s * 1e9 / 3:
                injected["h_c"] = True
                result = server.set_parameters([Parameter("guidance.clearance_m", value=35.0)])[0]
                assert result.successful, result.reason

        injector.create_subscription(Clock, cv.CLOCK_TOPIC, on_clock, cv.CLOCK_QOS)
        t0 = time.monotonic()
        assert spin_until(ex, lambda: sim.finished, 60 + 8 * sim_s), f"sim at {sim._t_ns() * 1e-9} s"
        wall = time.monotonic() - t0
        spin_until(ex, lambda: False, 0.5)
        drain(ex, recorder)
        counts = recorder.close()
        alive = [n.get_name() for n in (server, guidance, sim, injector) if n.handle is not None]
    return dict(guidance=guidance, sim=sim, faulty=faulty, bag=bag, counts=counts, injected=injected["n"],
                wall_s=wall, alive=alive)


def check(r, sim_s):
    g, s = r["guidance"], r["sim"]
    print(f"\nsoak: {sim_s} s sim in {r['wall_s']:.1f} s wall; {g.commands_published} commands, "
          f"{g.failures} failed solves ({len(r['faulty'].failed)} injected), {g.plan_commands} plan, "
          f"{g.safe_commands} safe, {g.bad_states} bad states, {g.rejected_stamps} rejected stamps, "
          f"{r['injected']} injected states, lockstep timeouts {s.lockstep_timeouts}")
    assert s.finished and s._t_ns() * 1e-9 >= sim_s - 1e-6          # flew the whole soak
    assert len(r["alive"]) == 4
    assert s.lockstep_timeouts == 0                                  # the guidance never stalled the loop
    assert g.failures == len(r["faulty"].failed) > 0
    assert g.plan_commands > 0
    assert g.bad_states + g.rejected_stamps >= 1
    # no command from a failed solve: the published command at a failed tick is never its u0
    modes = dict(g.command_modes)
    cmds = {stamp: u for stamp, u in g.commands}
    lo, hi = input_bounds(Config().vehicle)
    u_all = np.array(list(cmds.values()))
    assert np.all(np.isfinite(u_all)) and np.all(u_all >= lo - 1e-8) and np.all(u_all <= hi + 1e-8)
    assert sum(m != "nmpc" for m in modes.values()) == g.failures + g.stale_ticks
    for x, kind, u0 in r["faulty"].failed:
        matches = [st for st, u in cmds.items() if modes[st] != "nmpc" and u0 is not None and np.array_equal(u, u0)]
        assert not matches
    # the bag: readable, complete (every message the recorder counted, every command the guidance sent)
    info = bag_info(r["bag"])
    assert info.indexed
    assert {t: i.message_count for t, i in info.topics.items()} == {t: c for t, c in r["counts"].items() if c}
    assert info.topics[cv.COMMAND_TOPIC].message_count == g.commands_published
    assert info.topics[cv.STATE_TOPIC].message_count == s.j + 1 + s.republished + r["injected"]
    assert sum(1 for _ in read_bag(r["bag"], [cv.COMMAND_TOPIC])) == g.commands_published
    run = load_run(r["bag"])
    assert len(run.u) >= g.commands_published - g.stale_ticks - 2
    assert len(run.terrain_models) >= 2                               # the in-flight h_c change is recorded
    assert run.terrain_models[-1].clearance_m == 35.0


@pytest.mark.timeout(600)
def test_soak_30s_with_random_faults(tmp_path):
    check(soak(tmp_path, 30.0, seed=8), 30.0)


@pytest.mark.slow
@pytest.mark.timeout(3600)
def test_soak_5min_with_random_faults(tmp_path):
    check(soak(tmp_path, 300.0, seed=80, waypoints=LONG_WAYPOINTS), 300.0)
