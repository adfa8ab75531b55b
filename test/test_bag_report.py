"""Bag report: bags written as the nodes would write them (no DDS) from a pure-core closed loop.

`core_run()` flies 300 m of the default path with a GuidanceOCP fed the states *as the guidance node
decodes them* (Odometry round trip), and `write_bag()` stores that run on the contract topics with
the bag writer: 50 Hz states, 10 Hz commands / thrusts / guidance diagnostics, latched terrain model
and reference path, the sim's final diagnostic. test_replay_check.py uses the same helpers.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from rclpy.serialization import serialize_message

from tfnmpc_ros.bag.report import BagError, BagWarning, load_run, main, report
from tfnmpc_ros.bag.writer import BagWriter
from tfnmpc_ros.core.guidance.ocp import GuidanceOCP
from tfnmpc_ros.core.guidance.plan import path_plan
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.metrics import metrics_for_run
from tfnmpc_ros.core.params import load_config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.profile import TerrainModel, dem_elevation_along, fit_from_params
from tfnmpc_ros.core.vehicle.point_mass import thrusts
from tfnmpc_ros.core.vehicle.simulator import PointMassModel, Simulator
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes import diag_keys as dk
from tfnmpc_ros.nodes.guidance import solve_values

END_M = 300.0
LOG_BASE_NS = 1_700_000_000 * 10**9  # receive times: wall clock of a fictitious recording
STATE_PERIOD_NS = 20_000_000         # 50 Hz


@dataclasses.dataclass
class CoreRun:
    config: object
    fit: object
    log: object
    models: list          # [(first tick index, L, h_c, coefficients)]
    tick_ns: int


def _decoded(L, h_c, c, floor):
    """Terrain model and floor as the guidance node holds them after decoding the message."""
    msg = cv.encode_terrain_model(L, h_c, c, floor)
    L, h_c, c = cv.decode_terrain_model(msg)
    return TerrainModel(length_m=L, coefficients=c), h_c, cv.decode_terrain_floor(msg)


@functools.lru_cache(maxsize=None)
def core_run(change_at: int | None = None) -> CoreRun:
    """Closed loop over END_M m; at tick `change_at` a re-fit (c_0 + 5 m) comes in force (cold start)."""
    config = load_config()
    fit = fit_from_params(config.terrain, config.base_dir)
    L, h_c, c = fit.model.length_m, config.guidance.clearance_m, fit.model.coefficients
    floor = floor_for_fit(fit, config.terrain)
    models = [(0, L, h_c, c, floor)]
    if change_at is not None:
        c2 = np.array(c)
        c2[0] += 5.0
        models.append((change_at, L, h_c, c2, floor))
    ocp = GuidanceOCP(config.vehicle, config.guidance)
    tick_ns = cv.s_to_ns(config.guidance.step_s)
    def decoded(*model):
        terrain, clearance, floor_msg = _decoded(*model)
        # the path plan as the guidance node makes it from the message (nodes/guidance.py)
        return terrain, clearance, floor_msg, path_plan(config, terrain, floor_msg, clearance)

    state = {"terrain": decoded(L, h_c, c, floor)}

    def controller(t, x_g):
        k = round(t / config.guidance.step_s)
        if change_at is not None and k == change_at:
            state["terrain"] = decoded(*models[1][1:])
            ocp.reset()
        x, _stamp = cv.odometry_to_state(cv.state_to_odometry(x_g, k * tick_ns))
        terrain, clearance, floor_msg, plan = state["terrain"]
        sol = ocp.solve(x, terrain, clearance_m=clearance, floor=floor_msg, plan=plan)
        return sol.u0, sol, SimpleNamespace(mode="nmpc", adjusted=False, pitch_offset_rad=0.0)  # as flown

    log = run_closed_loop(config, fit.model, controller=controller, end_m=END_M)
    return CoreRun(config, fit, log, models, tick_ns)


def guidance_values(log, i: int, stamp: int, k: int) -> dict:
    """The guidance status of tick k (solve i of the core run) as the node writes it: its solve_values
    and what every tick status carries (nodes/diag_keys.py Guidance.TICK)."""
    G = dk.Guidance
    sol = SimpleNamespace(solve_time_s=float(log.solve_time_s[i]), status=log.status[i],
                          iterations=int(log.iterations[i]), cost=math.nan,
                          floor_slack_max_m=float(log.floor_slack_m[i]), speed_slack_max_mps=0.0)
    values = solve_values(sol, stamp, 0.0, k > 0, k + 1)
    values.update({G.MODE: log.modes[i], G.PARAMETER_SET: 0, G.NODE: "/guidance", G.PLAN_IN_FORCE: 1,
                   G.COMMAND_ADJUSTED: bool(log.adjusted[i])})
    return values


def write_bag(path: Path, run: CoreRun, *, perturb: tuple | None = None, drop_topics=(),
              drop_state_at: int | None = None, drop_commands=(), answer_last_state: bool = False,
              chunk_size: int = 256 * 1024, drop_diag_keys=(),
              close: bool = True) -> Path:
    """The run as the nodes publish it. perturb = (tick, input index, added N) alters one command;
    drop_diag_keys leaves keys out of every guidance status (a writer that lost them)."""
    cfg, log = run.config, run.log
    sim = Simulator(PointMassModel(cfg.vehicle), cfg.guidance.step_s, cfg.sim.substeps)
    per_tick = run.tick_ns // STATE_PERIOD_NS
    writer = BagWriter(path, chunk_size=chunk_size)
    topics = {
        cv.STATE_TOPIC: ("nav_msgs/msg/Odometry", cv.STREAM_QOS),
        cv.COMMAND_TOPIC: ("geometry_msgs/msg/WrenchStamped", cv.STREAM_QOS),
        cv.THRUST_TOPIC: ("geometry_msgs/msg/WrenchStamped", cv.STREAM_QOS),
        cv.TERRAIN_MODEL_TOPIC: ("std_msgs/msg/Float64MultiArray", cv.LATCHED_QOS),
        cv.REFERENCE_PATH_TOPIC: ("nav_msgs/msg/Path", cv.LATCHED_QOS),
        cv.DIAGNOSTICS_TOPIC: ("diagnostic_msgs/msg/DiagnosticArray", cv.STREAM_QOS),
    }
    ids = {t: writer.add_topic(t, ty, [q]) for t, (ty, q) in topics.items() if t not in drop_topics}

    def put(topic, msg, log_ns):
        if topic in ids:
            writer.write(ids[topic], serialize_message(msg), LOG_BASE_NS + log_ns)

    def put_model(index, log_ns):
        _k, L, h_c, c, floor = run.models[index]
        put(cv.TERRAIN_MODEL_TOPIC, cv.encode_terrain_model(L, h_c, c, floor), log_ns)
        p_x = run.fit.dense_p_x_m
        h_r = TerrainModel(length_m=L, coefficients=c).h_t(p_x) + h_c
        put(cv.REFERENCE_PATH_TOPIC, cv.profile_to_path(p_x, h_r, 0), log_ns)

    put_model(0, -10**9)
    x = log.x[0]
    K = len(log.u)
    for k in range(K + 1):
        stamp = k * run.tick_ns
        assert np.array_equal(x, log.x[k])  # the 50 Hz states reproduce the core run's ticks
        for j in range(per_tick if k < K else 1):
            if not (j == 0 and k == drop_state_at):
                put(cv.STATE_TOPIC, cv.state_to_odometry(x, stamp + j * STATE_PERIOD_NS),
                    stamp + j * STATE_PERIOD_NS + 1_000_000)
            if k < K:
                x = sim.advance(x, log.u[k], STATE_PERIOD_NS * 1e-9)
        if k == K and not answer_last_state:
            break
        for index, (first, *_rest) in enumerate(run.models):
            if index and first == k:
                put_model(index, stamp + 500_000)
        if k in drop_commands:
            continue
        u = np.array(log.u[min(k, K - 1)])  # k == K: the guidance answers the state past the end
        if perturb is not None and perturb[0] == k:
            u[perturb[1]] += perturb[2]
        put(cv.COMMAND_TOPIC, cv.vector_to_wrench(u, stamp), stamp + 5_000_000)
        put(cv.THRUST_TOPIC, cv.vector_to_wrench(thrusts(u, cfg.vehicle), stamp), stamp + 5_000_000)
        i = min(k, K - 1)
        values = guidance_values(log, i, stamp, k)
        for key in drop_diag_keys:
            values.pop(key)
        put(cv.DIAGNOSTICS_TOPIC, cv.diagnostic(dk.GUIDANCE, cv.OK, log.status[i], values, stamp),
            stamp + 6_000_000)
    put(cv.DIAGNOSTICS_TOPIC, cv.diagnostic(dk.SIM, cv.OK, "end of path reached",
                                            {dk.Sim.FINISHED: True, dk.Sim.REACHED_END: True}, K * run.tick_ns),
        K * run.tick_ns + 2_000_000)
    if close:
        writer.close()
    else:
        writer.flush()
        writer._stream.close()  # a killed recorder: no summary, no footer
    return path


@pytest.fixture(scope="module")
def run():
    return core_run()


@pytest.fixture(scope="module")
def bag(run, tmp_path_factory):
    return write_bag(tmp_path_factory.mktemp("bag") / "run.mcap", run)


def _assert_metrics_equal(got: dict, want: dict) -> None:
    assert set(got) == set(want)
    for key, value in want.items():
        if isinstance(value, float):
            assert math.isclose(got[key], value, rel_tol=0, abs_tol=1e-9), (key, got[key], value)
        else:
            assert got[key] == value, key


def test_load_run_ticks_match_core_run(run, bag):
    data = load_run(bag)
    log = run.log
    assert len(data.u) == len(log.u) and data.has_final_state
    assert np.array_equal(data.u, log.u)
    assert np.allclose(data.x, log.x, rtol=0, atol=1e-9)
    assert np.allclose(data.t_s, log.t, rtol=0, atol=1e-12)
    assert np.allclose(data.thrust, thrusts(log.u, run.config.vehicle), rtol=0, atol=1e-12)
    assert np.allclose(data.solve_time_s, log.solve_time_s, rtol=1e-12, atol=0)
    assert data.status == log.status and np.array_equal(data.iterations, log.iterations)
    assert len(data.terrain_models) == 1 and data.reached_end is True
    assert np.array_equal(data.terrain.coefficients, run.fit.model.coefficients)
    assert data.reference_path.shape == (len(run.fit.dense_p_x_m), 2)
    assert data.num_states == len(log.u) * 5 + 1 and data.commands_without_state == 0


def test_report_metrics_equal_core_metrics_and_figures(run, bag, tmp_path, capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)  # the rebuilt fit matches the bag
        metrics = report(bag, tmp_path / "out")
    _assert_metrics_equal(metrics, metrics_for_run(run.log, run.fit, run.config))
    for name in ("fig2_terrain.png", "fig3_tracking.png", "fig4_inputs.png"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000
    assert json.loads((tmp_path / "out" / "metrics.json").read_text())["steps"] == len(run.log.u)
    out = capsys.readouterr().out
    assert "|h - h_r| RMS" in out and "min clearance above ground" in out
    # the path and the flown track for a GIS (test_gis.py reads each format back): GeoJSON here, its
    # clearance error being the run's h - h_dem - h_c
    feats = json.loads((tmp_path / "out" / "flight.geojson").read_text())["features"]
    (leg,) = [f for f in feats if f["properties"]["kind"] == "leg"]
    np.testing.assert_allclose(leg["geometry"]["coordinates"], run.fit.path.waypoints, atol=1e-8)
    errors = [f["properties"]["clearance_error_m"] for f in feats if f["properties"]["kind"] == "track"]
    h_dem = dem_elevation_along(run.fit, run.log.x[:, 0])
    err = run.log.x[:, 1] - h_dem - run.config.guidance.clearance_m
    assert min(errors) >= err.min() - 1e-3 and max(errors) <= err.max() + 1e-3
    # pieces of at least SEGMENT_M = 10 m along the flown stretch, at most one tick (2.5 m at 25 m/s) longer
    flown_m = run.log.x[-1, 0] - run.log.x[0, 0]
    assert flown_m / 12.5 - 1 <= len(errors) <= flown_m / 10.0 + 1
    assert (tmp_path / "out" / "flight.kml").stat().st_size > 0 and (tmp_path / "out" / "flight.gpx").exists()


def test_bound_metrics_measure_the_thrusts_the_bag_says_were_commanded(run, bag):
    """With thrust bounds (exact constraints, the envelope model) the report judges the thrusts on
    /tfnmpc/thrust, as the guidance published them, not thrusts rebuilt from u at the recorded state."""
    from tfnmpc_ros.bag.report import run_metrics
    from tfnmpc_ros.core.mission.metrics import constrained_inputs
    from tfnmpc_ros.core.vehicle.exact_limits import ExactThrustLimits

    cfg = run.config
    exact = cfg.replace(guidance=dataclasses.replace(cfg.guidance, input_constraints="exact", solver="ipopt"))
    data = load_run(bag).flown()
    m = run_metrics(data, exact, dem_elevation_along(run.fit, data.x[:, 0]))
    lim = ExactThrustLimits(exact.vehicle, exact.aero)
    published = max(0.0, float(np.max(lim.T_lo - data.thrust)), float(np.max(data.thrust - lim.T_hi)))
    rebuilt = constrained_inputs(exact, data.x, data.u).values  # what a bag without thrusts gets
    assert not np.allclose(rebuilt, data.thrust, atol=1e-3)
    assert m["max_input_violation_n"] == published


def test_guidance_diagnostics_are_read_whole_and_a_lost_key_is_reported(run, bag, tmp_path):
    """Every column the report takes from the guidance's statuses is filled from the writer's own keys;
    a writer that loses one is told in a warning, not by a silent column of -1."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", BagWarning)
        data = load_run(bag)
    assert (data.parameter_sets == 0).all() and (data.plan_in_force == 1).all() and all(data.modes)
    assert (data.solve_counts >= 1).all() and np.isfinite(data.solve_time_s).all()
    lossy = write_bag(tmp_path / "lossy.mcap", run, drop_diag_keys=(dk.Guidance.PARAMETER_SET,))
    with pytest.warns(BagWarning, match=r"guidance diagnostics lack key\(s\) parameter_set \(\d+ ticks\)"):
        data = load_run(lossy)
    assert (data.parameter_sets == -1).all()


def test_report_warns_when_params_rebuild_another_terrain(bag, tmp_path):
    params = tmp_path / "other.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n      order: 20\n")
    with pytest.warns(BagWarning, match="differs from the bag's terrain model"):
        report(bag, tmp_path / "out", [params], figures=False, quiet=True)


def test_command_for_the_state_past_the_end_is_not_a_step(run, tmp_path):
    path = write_bag(tmp_path / "answered.mcap", run, answer_last_state=True)
    data = load_run(path)
    assert len(data.u) == len(run.log.u) + 1 and not data.has_final_state
    flown = data.flown()
    assert len(flown.u) == len(run.log.u) and flown.has_final_state and len(flown.x) == len(run.log.x)
    metrics = report(path, tmp_path / "out", figures=False, quiet=True)
    _assert_metrics_equal(metrics, metrics_for_run(run.log, run.fit, run.config))


@pytest.mark.parametrize("topic, what", [(cv.STATE_TOPIC, "states"), (cv.COMMAND_TOPIC, "commands"),
                                         (cv.TERRAIN_MODEL_TOPIC, "terrain model")])
def test_missing_topic_names_file_and_topic(run, tmp_path, topic, what):
    path = write_bag(tmp_path / "partial.mcap", run, drop_topics=(topic,))
    with pytest.raises(BagError, match=what) as info:
        load_run(path)
    assert str(path) in str(info.value) and topic in str(info.value)


def test_unreadable_and_absent_bags(tmp_path):
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"this is not a bag at all" * 10)
    with pytest.raises(BagError, match="not an MCAP bag") as info:
        load_run(junk)
    assert str(junk) in str(info.value)
    with pytest.raises(BagError, match="no such bag file"):
        load_run(tmp_path / "absent.mcap")
    assert main([str(junk), "--out", str(tmp_path / "r")]) == 2


def test_truncated_bag_without_summary_is_read(run, tmp_path):
    path = write_bag(tmp_path / "killed.mcap", run, chunk_size=8 * 1024, close=False)
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * 0.7)])  # torn last chunk
    got = load_run(path)
    assert 10 < len(got.u) < len(run.log.u)
    assert np.array_equal(got.u, run.log.u[: len(got.u)])


def test_directory_bag_and_cli(run, bag, tmp_path, capsys):
    folder = tmp_path / "rosbag2_run"
    folder.mkdir()
    (folder / "run_0.mcap").write_bytes(bag.read_bytes())
    assert main([str(folder), "--out", str(tmp_path / "rep"), "--no-figures"]) == 0
    assert "guidance ticks" in capsys.readouterr().out
    assert (tmp_path / "rep" / "metrics.json").exists()
