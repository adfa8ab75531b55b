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
from ros_helpers import NO_VERDICT, add, ros_context, spin_until
from rosgraph_msgs.msg import Clock

from tfnmpc_ros.bag.reader import bag_info, read_bag
from tfnmpc_ros.bag.recorder import Recorder, drain
from tfnmpc_ros.bag.report import load_run
from tfnmpc_ros.core.guidance.fallback import plan_input, safe_command
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.vehicle.point_mass import input_bounds
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance
from tfnmpc_ros.nodes.sim import Sim
from tfnmpc_ros.nodes.terrain_server import TerrainServer

_WP = Config().terrain.waypoint_array()
LONG_WAYPOINTS = [float(v) for v in np.concatenate([_WP[0], _WP[0] + 3.0 * (_WP[1] - _WP[0])])]  # 8.1 km


KINDS = ("status", "nan", "bounds", "raise")


class FaultySolver:
    """solve_fn wrapper: bursts of failures of a random kind, seeded.

    Kinds: "status" (a failed status, u0 inside the bounds: what clipping would make flyable), "nan", "bounds"
    (u0 + [500, -500] N) and "raise" (the solver crashes after solving). For each failed solve it records
    what must be flown instead, computed here from what it saw: the input of the last good solve's plan at
    this tick (or None when used up) and the safe command at this state; and the failed result's u0 (for a
    crash: the u0 it would have returned), which must not be flown."""

    def __init__(self, real, rng, guidance, p_start=0.04, max_burst=30):
        self.real, self.rng, self.p, self.max_burst = real, rng, p_start, max_burst
        self.guidance = guidance
        self.left, self.kind, self.bursts = 0, None, 0
        self.kinds = list(rng.permutation(KINDS))  # every kind in turn (in a seeded order): all are exercised
        self.good = None   # (solution, stamp) of the last solve passed through successful
        self.failed = []   # one dict per failed solve

    def __call__(self, x, terrain, **kwargs):
        g = self.guidance
        if self.left == 0 and self.rng.random() < self.p:
            self.left = int(self.rng.integers(1, self.max_burst + 1))
            self.kind = self.kinds[self.bursts % len(KINDS)]
            self.bursts += 1
        sol = self.real(x, terrain, **kwargs)
        stamp = g.loop.state_ns
        if self.left == 0:
            if sol.success:
                self.good = (sol, stamp)
            return sol
        self.left -= 1
        plan_u = (plan_input(self.good[0], (stamp - self.good[1]) * 1e-9, g.ocp.dt)
                  if self.good is not None else None)
        record = dict(index=len(g.commands), stamp=stamp, kind=self.kind, u0=sol.u0.copy(), plan_u=plan_u,
                      safe_u=safe_command(x, g.vehicle, g.floor_fn).u)
        self.failed.append(record)
        if self.kind == "raise":
            raise RuntimeError("injected solver crash")
        if self.kind == "nan":
            sol = dataclasses.replace(sol, u0=np.full(2, np.nan), success=False, status="Invalid_Number_Detected")
        elif self.kind == "status":
            sol = dataclasses.replace(sol, success=False, status="Maximum_Iterations_Exceeded")
        else:
            sol = dataclasses.replace(sol, u0=sol.u0 + np.array([500.0, -500.0]))
        if self.kind != "raise":
            record["u0"] = sol.u0.copy()
        return sol


def soak(tmp_path, sim_s: float, seed: int, waypoints=None):
    rng = np.random.default_rng(seed)
    bag = tmp_path / "soak.mcap"
    common = {"terrain.waypoints": waypoints} if waypoints else {}
    st = {"use_sim_time": True}
    with ros_context() as (ctx, ex, nodes):
        recorder = add(ex, nodes, Recorder(context=ctx, output=str(bag)))
        server = add(ex, nodes, TerrainServer(context=ctx, parameters={**common, **NO_VERDICT}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={**common, **st,
                                                                    "node.history_length": 100_000}))
        # its own generator: the faults do not depend on how the callbacks interleave
        faulty = FaultySolver(guidance.solve_fn, np.random.default_rng(seed + 1), guidance)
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
    # no command from a failed solve, of any of the four kinds: the command flown at a failed tick is the
    # fallback's (the last good plan's input while it lasts, the path plan tracked, else the safe command),
    # never the failed u0
    modes = [m for _s, m in g.command_modes]
    cmds = list(g.commands)
    lo, hi = input_bounds(Config().vehicle)
    u_all = np.array([u for _s, u in cmds])
    assert np.all(np.isfinite(u_all)) and np.all(u_all >= lo - 1e-8) and np.all(u_all <= hi + 1e-8)
    assert sum(m != "nmpc" for m in modes) == g.failures + g.stale_ticks
    assert g.ocp.limits is None  # the default design: the fallback's commands are clipped, not projected
    kinds = {}
    for rec in r["faulty"].failed:
        stamp, u = cmds[rec["index"]]
        mode = modes[rec["index"]]
        assert stamp == rec["stamp"] and mode in ("plan", "track", "safe"), (rec["kind"], mode)
        if mode != "track":  # track: the path plan's tracking law (plan_tracking.py), checked in its own tests
            expected = rec["plan_u"] if mode == "plan" else rec["safe_u"]
            np.testing.assert_array_equal(u, np.clip(expected, lo, hi))
        assert not np.array_equal(u, np.clip(rec["u0"], lo, hi)), rec["kind"]  # NaN u0: never equal either
        kinds[rec["kind"]] = kinds.get(rec["kind"], 0) + 1
    print(f"failed solves compared with the command flown, by kind: {kinds}")
    assert set(kinds) == set(KINDS)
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
