"""Replay check on bags written from a pure-core closed loop (see test_bag_report.py for the helpers)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from test_bag_report import core_run, write_bag

from tfnmpc_ros.bag.replay_check import main, replay_check, replay_tolerance_n, reset_on_new_terrain_setting
from tfnmpc_ros.bag.report import BagWarning


@pytest.fixture(scope="module")
def run():
    return core_run()


@pytest.fixture(scope="module")
def bag(run, tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("replay") / "run.mcap", run)


TOL = replay_tolerance_n()  # 1e4 x guidance.tolerance = 1e-6 N (replay_check.py explains the factor)


def test_tolerance_is_derived_from_the_solver_tolerance():
    from tfnmpc_ros.core.params import GuidanceParams

    assert TOL == pytest.approx(1e-6)
    assert replay_tolerance_n(GuidanceParams(tolerance=1e-8)) == pytest.approx(1e-4)


def test_same_code_replays_within_solver_tolerance(run, bag):
    result = replay_check(bag)
    assert result.num_commands == len(run.log.u) > 100
    assert result.max_abs_diff_n <= TOL
    np.testing.assert_allclose(result.replayed_u, run.log.u, rtol=0, atol=TOL)
    assert result.passed(TOL) and result.complete and result.terrain_resets == 0


def test_a_regression_above_the_tolerance_is_caught(run, tmp_path):
    path = write_bag(tmp_path / "small.mcap", run, perturb=(70, 0, 20 * TOL))
    result = replay_check(path)
    assert not result.passed(TOL) and result.worst_index == 70


def test_perturbed_command_is_found_with_its_size(run, tmp_path):
    k, delta = 40, 0.37
    path = write_bag(tmp_path / "perturbed.mcap", run, perturb=(k, 1, delta))
    result = replay_check(path)
    assert result.worst_index == k
    assert result.max_abs_diff_n == pytest.approx(delta, abs=1e-12)
    assert np.count_nonzero(result.abs_diffs_n) == 1  # the replay does not use recorded commands
    assert result.diffs_n[k, 0] == 0.0 and result.diffs_n[k, 1] == pytest.approx(-delta, abs=1e-12)
    assert not result.passed() and result.passed(tolerance=0.5)
    assert "worst at command 40" in result.summary()


def test_terrain_model_change_mid_bag(tmp_path):
    changed = core_run(change_at=60)
    path = write_bag(tmp_path / "refit.mcap", changed)
    result = replay_check(path)
    assert result.terrain_resets == 1
    assert result.max_abs_diff_n <= TOL
    # Using the first model throughout would not reproduce the run.
    a, b = changed.log.u[60:], core_run().log.u[60:]
    n = min(len(a), len(b))
    assert np.max(np.abs(a[:n] - b[:n])) > 1e3 * TOL
    # Keeping the warm start changes where the solver starts: the real-time iteration (the default) reaches
    # the new optimum over a few ticks instead, which moves the commands by its accuracy (measured 2.2e-4 N)
    kept = replay_check(path, reset_on_new_terrain=False)
    assert kept.terrain_resets == 0 and TOL < kept.max_abs_diff_n <= 1e-3, kept.max_abs_diff_n


def test_a_bag_without_a_floor_under_a_floor_design_is_an_input_error(run, tmp_path, capsys):
    import dataclasses

    floorless = dataclasses.replace(run, models=[(k, L, h_c, c, None) for k, L, h_c, c, _floor in run.models])
    path = write_bag(tmp_path / "floorless.mcap", floorless)
    assert main([str(path)]) == 2  # the default design has guidance.floor_enabled
    err = capsys.readouterr().err
    assert "no clearance floor" in err and "--params" in err and "Traceback" not in err


def test_missing_state_fails_the_check(run, tmp_path):
    path = write_bag(tmp_path / "gap.mcap", run, drop_state_at=30)
    with pytest.warns(BagWarning, match="1 of 121 commands have no recorded state"):
        result = replay_check(path)
    assert result.missing_states == 1 and not result.complete
    assert result.num_commands == len(run.log.u) - 1
    assert not result.passed(tolerance=1e9)


def test_late_recording_is_reported_incomplete(run, tmp_path):
    path = write_bag(tmp_path / "late.mcap", run, drop_commands=range(10))
    result = replay_check(path)
    assert result.unrecorded_solves == 10 and not result.complete and not result.passed(tolerance=1e9)
    assert "not in the bag" in result.summary()


def test_reset_setting_from_params(tmp_path):
    p = tmp_path / "guidance.yaml"
    p.write_text("guidance:\n  ros__parameters:\n    node:\n      reset_on_new_terrain: false\n")
    other = tmp_path / "sim.yaml"
    other.write_text("sim:\n  ros__parameters:\n    node:\n      reset_on_new_terrain: true\n")
    assert reset_on_new_terrain_setting() is True
    assert reset_on_new_terrain_setting([p, other]) is False


def test_cli_exit_codes(run, bag, tmp_path, capsys):
    assert main([str(bag)]) == 0
    out = capsys.readouterr().out
    assert "PASS" in out and "max |du| = 0.0 N" in out
    perturbed = write_bag(tmp_path / "p.mcap", run, perturb=(5, 0, 2.0))
    assert main([str(perturbed)]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert main([str(perturbed), "--tolerance", "2.5"]) == 0
    assert main([str(tmp_path / "absent.mcap")]) == 2
    assert "no such bag file" in capsys.readouterr().err


WAYPOINTS = [-84.1585, 36.603, -84.16171974148, 36.602255578944]  # first 300 m of the default path


def fly_nodes(tmp_path, name: str, on_guidance=None, on_clock=None):
    """terrain_server + guidance + accelerated sim + recorder in one executor over a 300 m path.

    on_guidance(guidance) runs before the flight (e.g. to wrap its solve_fn); on_clock(guidance, t_ns)
    on every /clock step. Returns (bag, params file of the path, guidance node)."""

    from ros_helpers import NO_VERDICT, add, ros_context
    from rosgraph_msgs.msg import Clock

    from tfnmpc_ros.bag.recorder import Recorder, drain
    from tfnmpc_ros.nodes import convert as cv
    from tfnmpc_ros.nodes.guidance import Guidance
    from tfnmpc_ros.nodes.sim import Sim
    from tfnmpc_ros.nodes.terrain_server import TerrainServer

    params = tmp_path / "short.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n      waypoints: "
                      f"[{', '.join(map(repr, WAYPOINTS))}]\n")
    bag = tmp_path / f"{name}.mcap"
    with ros_context() as (ctx, ex, nodes):
        recorder = add(ex, nodes, Recorder(context=ctx, output=str(bag)))
        common = {"terrain.waypoints": WAYPOINTS}
        add(ex, nodes, TerrainServer(context=ctx, parameters={**common, **NO_VERDICT}))
        guidance = add(ex, nodes, Guidance(context=ctx, parameters={**common, "use_sim_time": True}))
        if on_guidance is not None:
            on_guidance(guidance)
        if on_clock is not None:
            guidance.create_subscription(Clock, cv.CLOCK_TOPIC,
                                         lambda msg: on_clock(guidance, cv.time_to_ns(msg.clock)), cv.CLOCK_QOS)
        sim = add(ex, nodes, Sim(context=ctx, parameters={**common, "use_sim_time": True,
                                                         "node.mode": "accelerated",
                                                         "node.start_subscribers": 2}))
        deadline = time.monotonic() + 300.0  # a hang guard: tens of seconds idle, 77 s measured beside two CPU hogs
        while not sim.finished and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        assert sim.finished and sim.reached_end
        settle = time.monotonic() + 0.5
        while time.monotonic() < settle:
            ex.spin_once(timeout_sec=0.05)
        drain(ex, recorder)
        recorder.close()
    return bag, params, guidance


def test_bag_recorded_from_the_nodes_replays_bit_identical(tmp_path):
    bag, params, _g = fly_nodes(tmp_path, "nodes")
    result = replay_check(bag, [params])
    assert result.num_commands > 100 and result.complete
    assert result.max_abs_diff_n <= TOL
    assert result.replayed_modes == ["nmpc"] * result.num_commands


def test_bag_with_solver_faults_replays_through_the_fallback(tmp_path):
    """Solves 20-44 of the node fail (NaN, failed status): it flies the plan of solve 19 for 19 ticks, then
    the safe command, and cold starts. The replay's own solver does not fail there: it follows the
    recorded failures and must fly the same plan and safe commands, and the same cold-started solves."""
    import dataclasses

    from tfnmpc_ros.bag.replay_check import replay_run
    from tfnmpc_ros.bag.report import load_run
    from tfnmpc_ros.core.params import load_config

    def inject(guidance):
        real, calls = guidance.solve_fn, {"n": 0}

        def failing(x, terrain, **kwargs):
            sol = real(x, terrain, **kwargs)
            calls["n"] += 1
            if 20 < calls["n"] <= 45:
                sol = dataclasses.replace(sol, u0=np.full(2, np.nan), success=False, status="Injected_Failure")
            return sol
        guidance.solve_fn = failing

    bag, params, g = fly_nodes(tmp_path, "faults", on_guidance=inject)
    assert g.failures == 25 and g.plan_commands == 19 and g.safe_commands == 6
    result = replay_check(bag, [params])
    assert result.complete and result.followed_failures == 25 and result.mode_mismatches == 0
    assert result.replayed_modes[20:45] == ["plan"] * 19 + ["safe"] * 6
    assert result.max_abs_diff_n <= TOL, result.summary()  # measured 0.0 N
    assert result.passed(TOL)
    # Without the recorded verdicts the replay flies its own (good) solves there: caught (measured 34 N).
    run = load_run(bag)
    own = replay_run(dataclasses.replace(run, modes=None), load_config([params]))
    print(f"\nfaults: {result.summary()}\nown verdicts: max |du| = {own.max_abs_diff_n} N")
    assert own.max_abs_diff_n > 1e3 * TOL and not own.passed(TOL)


def test_bag_with_an_in_flight_weight_change_replays_with_it(tmp_path):
    """guidance.weight_altitude = 3.0 set at 4 s of sim time: a new solver takes over at a later tick
    (the tick's diagnostic says which); the replay applies the recorded set there. Ignoring it fails."""
    from rclpy.parameter import Parameter

    def on_clock(guidance, t_ns):
        if t_ns >= 4_000_000_000 and guidance.config.guidance.weight_altitude != 3.0 and not guidance._set_generation:
            assert guidance.set_parameters([Parameter("guidance.weight_altitude", value=3.0)])[0].successful
            # The rebuild may first compile its solver code (tens of seconds in a fresh clone) while the
            # lockstep flight runs on: hold the flight until the new solver is ready (a hang guard bounds
            # it), so that it takes over before the path ends whatever the machine.
            deadline = time.monotonic() + 300.0
            while guidance._pending_ocp is None and guidance.parameter_updates == 0 and time.monotonic() < deadline:
                time.sleep(0.05)

    bag, params, g = fly_nodes(tmp_path, "weights", on_clock=on_clock)
    assert g.parameter_updates == 1 and g.ocp.weight_values["weight_altitude"] == 3.0
    result = replay_check(bag, [params])
    assert result.complete and result.parameter_sets == 1
    assert result.max_abs_diff_n <= TOL, result.summary()  # measured 0.0 N
    ignored = replay_check(bag, [params], apply_parameter_sets=False)  # measured 7.7 N
    print(f"\nweights: {result.summary()}\nset ignored: max |du| = {ignored.max_abs_diff_n} N")
    assert ignored.max_abs_diff_n > 1e3 * TOL and not ignored.passed(TOL)


def test_a_tick_solved_from_map_odometry_replays_from_the_nodes_projection():
    """On map-frame odometry (node.state_input = map) the node solves from its own projection of the odometry
    onto the leg, which may differ from the sim's path-frame state in the last bits; the replay solves from the
    same projection (a survey's bag then replays bit for bit, test_survey_mission.py)."""
    from types import SimpleNamespace

    from tfnmpc_ros.bag.report import _map_solved_states
    from tfnmpc_ros.bag.ticks import Paired
    from tfnmpc_ros.core.mission.leg import Leg
    from tfnmpc_ros.nodes import convert as cv

    leg = Leg([[0.0, 0.0], [300.0, 0.0], [500.0, 150.0]], origin_altitude_m=250.0, path_length_m=550.55)
    truth = np.array([[120.0, 400.0, 25.0, 0.05], [140.0, 401.0, 25.0, 0.05]])
    odometry = []
    for stamp, x in zip((100, 200), truth):
        r, v = leg.map_state(x, cross_track_m=0.4)
        odometry.append((stamp, cv.map_state_to_odometry(r, v, 0.0, stamp)))
    sim_states = truth + np.array([1e-9, 0.0, 0.0, 0.0])          # the sim's path frame: off in the last bits
    c = Paired(stamps=[100, 200], xs=list(sim_states), map_input=[True, False])
    messages = {cv.MAP_ODOMETRY_TOPIC: odometry}
    models = [SimpleNamespace(leg=leg)]
    solved = _map_solved_states(messages, c, models, [0, 0], cv)
    r, v, _stamp = cv.odometry_to_map_state(odometry[0][1])
    np.testing.assert_array_equal(solved[0], leg.project(r, v).x)    # the node's state, exactly
    assert np.max(np.abs(solved[0] - truth[0])) < 1e-9               # (the same flight)
    np.testing.assert_array_equal(solved[1], sim_states[1])          # a tick not on map input keeps the sim's
    assert _map_solved_states({cv.MAP_ODOMETRY_TOPIC: []}, c, models, [0, 0], cv) is None
    assert _map_solved_states(messages, Paired(stamps=[100], xs=[sim_states[0]], map_input=[False]), models, [0],
                              cv) is None
