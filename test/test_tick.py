"""core/guidance/tick.py: the guidance node's tick bookkeeping without ROS (stamps in ns)."""

import math

import numpy as np
import pytest

from tfnmpc_ros.core.guidance.fallback import predict_state, safe_command
from tfnmpc_ros.core.guidance.tick import NO_STAMP, TickLoop
from tfnmpc_ros.core.params import VehicleParams

V = VehicleParams()
DT = 100_000_000
X = np.array([0.0, 100.0, 25.0, 0.0])


def loop():
    return TickLoop(V, 0.1, max_state_age_s=0.3, max_future_s=0.2)


def test_states_are_filtered_by_validity_and_stamp():
    t = loop()
    assert t.offer(X, 1_000_000_000, now=1_000_000_000) is None
    bad = t.offer([0.0, 100.0, 0.0, 0.0], 1_100_000_000, now=1_100_000_000)
    assert bad.kind == "state" and "V_T" in bad.why and t.counters.bad_states == 1
    assert "ahead of the clock" in t.offer(X, 1_500_000_000, now=1_000_000_000).why   # > 0.2 s ahead
    assert "duplicate" in t.offer(X, 1_000_000_000, now=1_000_000_000).why
    older = X + 1.0
    assert "older" in t.offer(older, 900_000_000, now=1_000_000_000).why
    assert t.counters.rejected_stamps == 3 and t.state_ns == 1_000_000_000
    # once the held state is older than max_state_age an older stamp (a restarted source) is taken
    assert t.offer(older, 900_000_000, now=1_400_000_000) is None and t.state_ns == 900_000_000


def test_a_tick_waits_for_its_state_then_solves_stale():
    t = loop()
    t.offer(X, 0, now=0)
    tick = t.due(0)
    assert (tick.k, tick.t_ns, tick.stale, tick.fresh) == (0, 0, False, True)
    assert t.due(20_000_000) is None                 # tick 0 handled
    assert t.due(DT) is None                         # tick 1: waiting for the state of 0.1 s
    tick = t.due(DT + DT // 2)                       # half a period later: solve from the latest state
    assert tick.k == 1 and tick.stale and tick.fresh and t.counters.stale_solves == 1
    t.offer(X, 4 * DT, now=4 * DT)
    assert t.due(4 * DT).k == 4 and t.counters.missed_ticks == 2     # ticks 2 and 3 were never handled
    t.new_path = True
    t.offer(X, 9 * DT, now=9 * DT)
    assert t.due(9 * DT).k == 9 and t.counters.missed_ticks == 2     # the gap of a path change is not counted


def test_without_a_fresh_state_the_held_state_is_dead_reckoned():
    t = loop()
    t.offer(X, 0, now=0)
    t.due(0)
    result = t.solve(lambda x: (_ for _ in ()).throw(RuntimeError("down")))  # a crashing solver
    assert result.sol is None and "RuntimeError: down" in result.why and t.counters.solves == 1
    d = t.fly_solved(result)
    assert d.mode == "safe" and d.reset_warm_start and t.counters.failures == 1
    tick = t.due(5 * DT + DT // 2)                   # no state since 0 s: 0.55 s > max_state_age
    assert tick.t_ns == 5 * DT and not tick.fresh and tick.state_age_s == pytest.approx(0.55)
    assert t.counters.stale_ticks == 1
    d = t.fly_without_state(tick.t_ns, "no fresh state")
    # from the safe command's state and time (0 s), the safe command held for 0.5 s
    x_pred = predict_state(X, safe_command(X, V).u, 0.5, V, 0.1)
    np.testing.assert_allclose(d.u, safe_command(x_pred, V).u, rtol=0, atol=1e-12)
    assert t.est[1] == 5 * DT and t.counters.safe_commands == 2 and not d.reset_warm_start


def test_a_clock_reset_forgets_ticks_and_state_and_takes_the_restarted_source():
    t = loop()
    t.offer(X, 30 * DT, now=30 * DT)
    t.due(30 * DT)
    assert t.clock_behind(10 * DT) is not None and t.clock_behind(29 * DT) is None
    t.offer(X + 1.0, 1 * DT, now=1 * DT)             # the restarted source: older than the held state
    t.reset_time(now=2 * DT)
    assert t.counters.clock_resets == 1 and t.last_tick == -1
    assert t.state_ns == DT and np.array_equal(t.state, X + 1.0) and t.fallback.plan is None
    t.drop_state()
    assert t.state is None and t.state_ns == NO_STAMP and not t.has_state
    # no state held: nothing is on its way, so t_k is decided at once (on time alone), not at t_k + dt/2
    tick = t.due(3 * DT)
    assert tick is not None and tick.stale and not tick.fresh and math.isinf(tick.state_age_s)
    assert t.due(3 * DT + DT // 2) is None           # handled already
