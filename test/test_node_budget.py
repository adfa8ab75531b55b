"""guidance node, bounded ticks: the stale-state decision on the wall clock at every timer phase, a solve
cut off at the budget flies the shifted previous solution, and a steep path answered within the budget.

Real-time tests run the node on the system clock in this process (SingleThreadedExecutor, fresh
Context) with a publisher sending states at 50 Hz; times are the node's own (diagnostic header stamps)
or wall arrival times (time.time_ns, the node's clock without use_sim_time).
"""

import dataclasses
import gc
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from ros_helpers import add, ros_context, spin_until, wait_for_publishers, wait_for_subscribers
from std_msgs.msg import Float64MultiArray
from test_node_faults import CONFIG, HI, LO, Rig, assert_bounded

from tfnmpc_ros.core.guidance.fallback import plan_input
from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state
from tfnmpc_ros.core.params import load_config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import fit_from_params
from tfnmpc_ros.core.vehicle.point_mass import f_d
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.guidance import Guidance

pytestmark = pytest.mark.timeout(180)
DT_NS = 100_000_000
BUDGET_S = CONFIG.guidance.tick_budget_s


@pytest.fixture(scope="module")
def fit():
    return fit_from_params(CONFIG.terrain)


class RealTime:
    """The guidance on the system clock, a terrain model, and a 50 Hz state publisher run from the test
    thread between executor spins. States follow the commands (prediction model) when `follow`."""

    def __init__(self, ctx, ex, nodes, config, fit, **params):
        self.ex = ex
        self.g = add(ex, nodes, Guidance(context=ctx, parameters=params))
        self.node = add(ex, nodes, Node("budget_driver", context=ctx))
        self.cmds, self.diags = [], []   # (arrival ns, msg), (arrival ns, header stamp ns, status)
        cmd_sub = self.node.create_subscription(
            WrenchStamped, cv.COMMAND_TOPIC, lambda m: self.cmds.append((time.time_ns(), m)), cv.STREAM_QOS)
        self.node.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, self._diag, 100)
        model_pub = self.node.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
        self.state_pub = self.node.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
        model_pub.publish(cv.encode_terrain_model(fit.model.length_m, config.guidance.clearance_m,
                                                  fit.model.coefficients, floor_for_fit(fit, config.terrain)))
        wait_for_subscribers(ex, self.state_pub)
        wait_for_publishers(ex, cmd_sub)
        assert spin_until(ex, lambda: self.g.terrain is not None, 20)
        self.x = initial_guidance_state(config, fit.model)
        self.vehicle = config.vehicle
        self.last_stamp = None
        self.sent = []   # stamps of the states sent

    def _diag(self, msg):
        now, stamp = time.time_ns(), cv.time_to_ns(msg.header.stamp)
        self.diags.extend((now, stamp, s) for s in msg.status if s.name == "tfnmpc/guidance")

    def fly(self, duration_s: float, follow: bool = False) -> None:
        """States at 50 Hz (wall clock) for duration_s, stamped when sent, from a thread of their own (as
        from another process: a solve in the executor does not hold them up); the executor spins here."""
        done = threading.Event()
        thread = threading.Thread(target=self._send, args=(follow, done), daemon=True)
        thread.start()
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.002)
        done.set()
        thread.join()

    def _send(self, follow: bool, done: threading.Event) -> None:
        next_send, u, t_prev = time.monotonic(), np.zeros(2), None
        while not done.is_set():
            stamp = time.time_ns()
            if follow:
                if self.cmds:
                    u, _ = cv.wrench_to_vector(self.cmds[-1][1])
                if t_prev is not None:
                    self.x = np.asarray(f_d(self.x, u, self.vehicle, (stamp - t_prev) * 1e-9)).reshape(-1)
                t_prev = stamp
            self.state_pub.publish(cv.state_to_odometry(self.x, stamp))
            self.sent.append(stamp)
            self.last_stamp = stamp
            next_send += 0.02
            done.wait(max(0.0, next_send - time.monotonic()))

    def mode_of(self, stamp: int) -> str | None:
        return next((m for s, m in reversed(self.g.command_modes) if s == stamp), None)

    def tick_diags(self):
        """(header stamp ns: the node's clock when it published, values) of the tick diagnostics (those
        of a command: with stamp_ns)."""
        out = []
        for _arr, stamp, s in self.diags:
            v = cv.diagnostic_values(s)
            if "stamp_ns" in v:
                out.append((stamp, v))
        return out


def test_stale_state_safe_command_within_0_45_s_at_every_timer_phase(fit):
    """Good states at 50 Hz, then none. The tick timer is restarted at each of 10 phases of the tick
    (what a node started at that instant would have), and the last state lands at another phase: every
    time the safe command and its ERROR diagnostic arrive within 0.45 s of the last state (the age limit
    is 0.3 s; measured 0.30-0.36 s here). A timer-driven wait for the state until t_k + dt/2 stays
    silent at the phases in the first half of the tick."""
    with ros_context() as (ctx, ex, nodes):
        rt = RealTime(ctx, ex, nodes, CONFIG, fit)
        # the path plan solves in the background at start-up; let it finish so it takes no CPU here
        assert spin_until(ex, lambda: not rt.g.plan_pending, 60)
        delays = []
        for phase in range(10):
            target = phase * DT_NS // 10
            while (time.time_ns() - target) % DT_NS > 2_000_000:  # wait for this phase of the tick grid
                ex.spin_once(timeout_sec=0.0005)
            rt.g.tick_timer.reset()
            rt.fly(0.4 + 0.013 * phase)
            t_last = rt.last_stamp
            n_cmd, n_diag = len(rt.cmds), len(rt.diags)

            def stale_safe(m):  # the safe command of a tick without a fresh state: stamped at the tick
                stamp = cv.time_to_ns(m.header.stamp)
                return stamp > t_last and rt.mode_of(stamp) == "safe"

            def safe_seen():
                cmd = any(stale_safe(m) for _t, m in rt.cmds[n_cmd:])
                err = any(s.level == cv.ERROR and "no fresh state" in s.message for _t, _h, s in rt.diags[n_diag:])
                return cmd and err
            assert spin_until(ex, safe_seen, 3.0, step_s=0.001), f"phase {phase}: no safe command in 3 s"
            t_cmd = next(t for t, m in rt.cmds[n_cmd:] if stale_safe(m))
            t_err = next(t for t, _h, s in rt.diags[n_diag:] if s.level == cv.ERROR and "no fresh state" in s.message)
            delays.append(((t_cmd - t_last) * 1e-9, (t_err - t_last) * 1e-9))
        print("safe command / ERROR diagnostic after the last state (s):",
              [(round(a, 3), round(b, 3)) for a, b in delays])
        assert all(0.3 < a <= 0.45 and 0.3 < b <= 0.45 for a, b in delays), delays


def test_solve_cut_off_flies_the_shifted_solution_and_recovers(fit):
    """Lockstep sim time with the budget enforced (node.enforce_budget = always). The terrain model starts
    the cold start from the path's entry in the background, so tick 0 solves warm. Chosen solves get a
    budget of 1 us (cut inside the solver), the others none, so the run does not depend on the machine.
    Two cuts: those ticks fly the last good solution shifted in time, WARN, counted; the next tick is a
    good solve again, warm started from the cut's iterate. Then a failed solve (cold start next) whose
    cold start is cut too: it goes on in the background, unbounded, while the ticks fly the previous
    plan; then NMPC again."""
    with ros_context() as (ctx, ex, nodes):
        rig = Rig(ctx, ex, nodes, fit, **{"node.enforce_budget": "always"})
        assert spin_until(ex, lambda: not rig.g.session.cold_start_running, 60)  # the entry's cold start
        # The path plan solves in the background on the wall clock. Put it in force before the ticks: coming
        # in at a tick it resets the warm start (a cold start in the background, the tick flies shifted),
        # which in the sequence below would depend on the machine's speed.
        assert spin_until(ex, lambda: not rig.g.session.plan_pending, 60)
        rig.g.session.poll()
        real, budgets, solutions, cut_next, fail_next = rig.g.solve_fn, [], [], [0], [0]

        def fn(x, terrain, budget_s=None, **kwargs):
            budgets.append(budget_s)
            cut = cut_next[0] > 0
            cut_next[0] -= cut
            sol = real(x, terrain, budget_s=1e-6 if cut else None, **kwargs)
            if fail_next[0] > 0:
                fail_next[0] -= 1
                sol = dataclasses.replace(sol, success=False, status="Injected_Failure")
            solutions.append(sol)
            return sol
        rig.g.solve_fn = fn
        rig.run(0, 400_000_000)
        assert rig.modes() == ["nmpc"] * 4 and rig.g.budget_cuts == 0
        assert all(b == BUDGET_S for b in budgets)  # the node hands its budget to every tick's solve
        good, cut_next[0] = solutions[-1], 2
        rig.run(400_000_000, 800_000_000)
        modes = rig.modes()
        assert modes[4:6] == ["shifted"] * 2 and modes[6:] == ["nmpc"] * 2, modes
        u = rig.u()
        np.testing.assert_allclose(u[4:6], [np.clip(plan_input(good, k * 0.1, 0.1), LO, HI) for k in (1, 2)],
                                   rtol=0, atol=1e-12)
        assert rig.g.budget_cuts == 2 and rig.g.shifted_commands == 2 and rig.g.failures == 0
        warns = [d for d in rig.diags if d.level == cv.WARN and "cut off at the tick budget" in d.message]
        assert len(warns) == 2 and all("shifted in time" in d.message for d in warns)
        values = [cv.diagnostic_values(d) for d in rig.diags if "stamp_ns" in cv.diagnostic_values(d)]
        assert values[5]["shifted_commands"] == "2" and values[5]["budget_cuts"] == "2"
        assert values[6]["start"] == "warm" and values[6]["mode"] == "nmpc"  # the cut's iterate carried on
        # tick 0.8 s fails (previous plan, cold start next); tick 0.9 s's cold start is cut: background
        n = len(budgets)
        fail_next[0], cut_next[0] = 1, 0
        rig.run(800_000_000, 900_000_000)
        cut_next[0] = 1
        rig.run(900_000_000, 1_000_000_000)
        assert rig.modes()[8:10] == ["plan", "shifted"] and budgets[n + 1:n + 3] == [BUDGET_S, None]
        assert spin_until(ex, lambda: not rig.g.session.cold_start_running, 60)
        rig.run(1_000_000_000, 1_400_000_000)
        modes = rig.modes()
        assert set(modes[10:]) <= {"shifted", "nmpc"} and modes[-2:] == ["nmpc"] * 2, modes
        assert rig.g.failures == 1 and rig.g.safe_commands == 0
        assert_bounded(rig.u())
        assert [v["mode"] for v in (cv.diagnostic_values(d) for d in rig.diags)
                if "stamp_ns" in v] == rig.modes()


def cpu_share(duration_s: float = 0.3) -> float:
    """The share of one core this process gets, from a busy loop of duration_s (1.0 on an idle machine)."""
    t0, c0 = time.perf_counter(), time.process_time()
    while time.perf_counter() - t0 < duration_s:
        pass
    return (time.process_time() - c0) / (time.perf_counter() - t0)


class StallWatch:
    """Gaps in a 5 ms sleep loop of a thread of this process (> 0.15 s), each with the CPU time the
    process spent meanwhile, and the longest garbage collection: a gap in which the process hardly ran
    (CPU < half the gap) is the machine's (the process was not scheduled), one with the CPU spent is
    this process's (a collection or a call holding the interpreter)."""

    def __init__(self):
        self.gaps, self.longest_gc_s, self._gc_t0 = [], 0.0, 0.0
        self._done = threading.Event()
        self._thread = threading.Thread(target=self._watch, daemon=True)

    def _on_gc(self, phase, _info):
        if phase == "start":
            self._gc_t0 = time.perf_counter()
        else:
            self.longest_gc_s = max(self.longest_gc_s, time.perf_counter() - self._gc_t0)

    def _watch(self):
        last, cpu = time.perf_counter(), time.process_time()
        while not self._done.wait(0.005):
            now, c = time.perf_counter(), time.process_time()
            if now - last > 0.15:
                self.gaps.append((now - last, c - cpu))
            last, cpu = now, c

    def __enter__(self):
        gc.callbacks.append(self._on_gc)
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._done.set()
        self._thread.join()
        gc.callbacks.remove(self._on_gc)

    def descheduled(self) -> list[tuple[float, float]]:
        return [(gap, cpu) for gap, cpu in self.gaps if cpu < 0.5 * gap]


# A real-time claim needs the CPU it is made for: below this share of a core (other processes on a
# machine with few cores; 0.3-0.45 here at a load average of 4) the ticks cannot keep up whatever the
# guidance does, and the test says so instead of failing.
MIN_CPU_SHARE = 0.25


def test_steep_path_every_tick_answered_within_the_budget():
    """The first 6 s of the ridge path (terrain falling at 22 %) in real time, states following the
    commands, from a cold start with the plan solving in the background: every tick is answered from a
    fresh state, each tick diagnostic leaves the node within 0.2 s of its state's stamp (its own
    clock), half of them within the budget. Measured with 0.7 of a core: max 0.06 s, median 0.013 s;
    with 0.33-0.35 of a core: max 0.08-0.17 s,
    median 0.02-0.03 s, 54-55 of 60 ticks NMPC (the first ~5 safe while the cut cold start solves in
    the background); without the budget (node.enforce_budget = never, plan solved first) the cold
    start and the first warm solve took 0.13 s and 0.09 s, a response of 0.24 s. The first command
    comes before the plan is ready (it flies without the terminal cost)."""
    config = load_config(["config/ridge_path.yaml"])
    fit = fit_from_params(config.terrain, config.base_dir)
    share = cpu_share()
    if share < MIN_CPU_SHARE:
        pytest.skip(f"this process gets {share:.2f} of a core (< {MIN_CPU_SHARE}): the machine is too loaded "
                    "for a real-time measurement")
    with ros_context() as (ctx, ex, nodes):
        rt = RealTime(ctx, ex, nodes, config, fit)
        with StallWatch() as watch:
            rt.fly(6.0, follow=True)
        if watch.descheduled():
            pytest.skip(f"the machine did not run this process for (s, CPU s) {watch.descheduled()}: "
                        "too loaded for a real-time measurement")
        ticks = rt.tick_diags()
        response = np.array([(stamp - int(v["stamp_ns"])) * 1e-9 for stamp, v in ticks])
        modes = [v["mode"] for _s, v in ticks]
        print(f"cpu share {share:.2f}; response s: median {np.median(response):.4f} "
              f"p99 {np.percentile(response, 99):.4f} "
              f"max {response.max():.4f}; modes {({m: modes.count(m) for m in set(modes)})}; "
              f"budget cuts {rt.g.budget_cuts}, missed ticks {rt.g.missed_ticks}, stale ticks {rt.g.stale_ticks}; "
              f"process gaps (s, CPU s) {watch.gaps}, longest collection {watch.longest_gc_s:.3f} s")
        assert len(ticks) >= 50 and rt.g.missed_ticks == 0 and rt.g.stale_ticks == 0  # every tick, from a fresh state
        assert response.max() <= 0.2 and np.median(response) <= BUDGET_S, response
        assert ticks[0][1]["plan_in_force"] == "0"   # flown without the plan while it solves
        assert modes.count("nmpc") >= 0.7 * len(modes)
        assert_bounded(np.array([cv.wrench_to_vector(m)[0] for _t, m in rt.cmds]))

