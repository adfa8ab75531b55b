"""terrain_server: latched model/profile for late subscribers, equality with the core fit, re-fit."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from nav_msgs.msg import Path
from rclpy.node import Node
from ros_helpers import NO_VERDICT, add, ros_context, spin_until, wait_for_subscribers
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.core.params import TerrainParams
from tfnmpc_ros.core.terrain.dem import load_dem
from tfnmpc_ros.core.terrain.profile import fit_from_params, fit_terrain
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.terrain_server import TerrainServer

# hang guards: a flyability verdict takes seconds of CPU on an idle machine, minutes beside CPU-bound work
pytestmark = pytest.mark.timeout(600)
VERDICT_WAIT_S = 150.0


def test_latched_model_refit_and_bad_path():
    params = TerrainParams()
    core = fit_from_params(params)
    with ros_context() as (ctx, ex, nodes):
        server = add(ex, nodes, TerrainServer(context=ctx, parameters=NO_VERDICT))
        spin_until(ex, lambda: False, 0.3)  # published well before anyone subscribes
        client = add(ex, nodes, Node("late_client", context=ctx))
        models, profiles, diags = [], [], []
        client.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, models.append, cv.LATCHED_QOS)
        client.create_subscription(Path, cv.REFERENCE_PATH_TOPIC, profiles.append, cv.LATCHED_QOS)
        client.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 10)
        assert spin_until(ex, lambda: models and profiles, 10)
        L, h_c, c = cv.decode_terrain_model(models[0])
        assert h_c == server.config.guidance.clearance_m
        assert abs(L - core.model.length_m) <= 1e-12 * L
        np.testing.assert_allclose(c, core.model.coefficients, rtol=0, atol=1e-12)
        pts = cv.path_to_points(profiles[0])
        assert profiles[0].header.frame_id == cv.PATH_FRAME
        np.testing.assert_allclose(pts[:, 0], core.dense_p_x_m, atol=1e-12)
        np.testing.assert_allclose(pts[:, 2], core.dense_model_m + h_c, atol=1e-9)
        assert np.max(np.diff(pts[:, 0])) <= params.check_spacing_m + 1e-9

        # A new path: first half of the default one.
        wp = params.waypoint_array()
        new_wp = np.array([wp[0], 0.5 * (wp[0] + wp[1])])
        setter = client.create_publisher(Path, cv.SET_PATH_TOPIC, cv.STREAM_QOS)
        wait_for_subscribers(ex, setter)
        setter.publish(cv.waypoints_to_path(new_wp))
        assert spin_until(ex, lambda: len(models) >= 2 and len(profiles) >= 2, 10)
        expected = fit_terrain(load_dem(params.resolved_dem_file()), new_wp, params.num_samples, params.order,
                               params.check_spacing_m)
        L2, _, c2 = cv.decode_terrain_model(models[-1])
        assert abs(L2 - expected.model.length_m) <= 1e-12 * L2
        assert L2 < 0.6 * L
        np.testing.assert_allclose(c2, expected.model.coefficients, rtol=0, atol=1e-12)

        # A path leaving the DEM: error diagnostic, old model kept.
        diags.clear()
        setter.publish(cv.waypoints_to_path([[0.0, 0.0], [1.0, 1.0]]))

        def error_seen():
            return any(s.name == "tfnmpc/terrain_server" and s.level == cv.ERROR for d in diags for s in d.status)
        assert spin_until(ex, error_seen, 10)
        spin_until(ex, lambda: False, 0.2)
        assert len(models) == 2
        assert server.fit.model.length_m == L2


def _terrain_diag(diags):
    return [s for d in diags for s in d.status if s.name == "tfnmpc/terrain_server"]


def test_datum_in_the_model_message_and_diagnostics(tmp_path):
    """The bundled DEM (EGM96 heights in its file) flown by an ellipsoidal vehicle: the server converts it
    before the fit and says so in the model message and on /diagnostics."""
    from tfnmpc_ros.core.terrain.geoid import egm96_height_m

    params = TerrainParams(altitude_datum="ellipsoid")
    core = fit_from_params(params)
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters={"terrain.altitude_datum": "ellipsoid", **NO_VERDICT}))
        client = add(ex, nodes, Node("datum_client", context=ctx))
        models, diags = [], []
        client.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, models.append, cv.LATCHED_QOS)
        client.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 10)
        assert spin_until(ex, lambda: models and _terrain_diag(diags), 10)
        _L, _h_c, c = cv.decode_terrain_model(models[0])
        np.testing.assert_allclose(c, core.model.coefficients, rtol=0, atol=1e-12)
        assert cv.decode_terrain_datum(models[0]) == "ellipsoid"
        # the model is the geoid height (about -31 m in Tennessee) below the DEM's own heights
        lon, lat = params.waypoint_array().mean(axis=0)
        shift = c[0] - fit_from_params(TerrainParams()).model.coefficients[0]
        assert shift == pytest.approx(float(egm96_height_m(lat, lon)), abs=0.3)
        status = _terrain_diag(diags)[-1]
        v = cv.diagnostic_values(status)
        assert status.level == cv.OK and v["vertical_datum"] == "ellipsoid" and v["dem_vertical_datum"] == "egm96"
        assert v["dem_vertical_datum_from"] == "file CRS" and v["converted"] == "True"
    # A message of the older layout (no datum) still decodes; its datum is unknown (None).
    old = cv.encode_terrain_model(2700.0, 30.0, [300.0, 1.0])
    assert cv.decode_terrain_model(old)[0] == 2700.0 and cv.decode_terrain_datum(old) is None


def test_undeclared_datum_warns_and_require_datum_refuses_to_start(tmp_path):
    from test_datum import PATH, write_dem

    from tfnmpc_ros.core.params import ConfigError

    dem_file = str(write_dem(tmp_path / "plain.tif", "EPSG:4326"))
    base = {"terrain.dem_file": dem_file, "terrain.waypoints": list(PATH), **NO_VERDICT}
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters=base))
        client = add(ex, nodes, Node("warn_client", context=ctx))
        models, diags = [], []
        client.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, models.append, cv.LATCHED_QOS)
        client.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 10)
        assert spin_until(ex, lambda: models and _terrain_diag(diags), 10)
        status = _terrain_diag(diags)[-1]
        assert status.level == cv.WARN and dem_file in status.message
        assert "neither in the file nor declared" in status.message
        assert cv.diagnostic_values(status)["vertical_datum"] == "undeclared"
        assert cv.decode_terrain_datum(models[0]) == ""
        with pytest.raises(ConfigError, match="terrain.require_datum is true") as exc:
            TerrainServer(context=ctx, name="strict_server", parameters={**base, "terrain.require_datum": True})
        assert dem_file in str(exc.value)


# --- the flyability verdict on /tfnmpc/flyability and in /diagnostics --------------------------------

def _verdict_client(ex, nodes, ctx, name="verdict_client"):
    """A client recording the terrain models and flyability statuses in one list, in arrival order, and
    the terrain_server's /diagnostics statuses."""
    client = add(ex, nodes, Node(name, context=ctx))
    events, diags = [], []
    client.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC,
                               lambda m: events.append(("model", cv.decode_terrain_model(m))), cv.LATCHED_QOS)
    client.create_subscription(DiagnosticStatus, cv.FLYABILITY_TOPIC,
                               lambda s: events.append(("flyability", s)), cv.LATCHED_QOS)
    client.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 10)
    return client, events, diags


def _verdicts(events, length_m=None, clearance_m=None):
    """Indices and statuses of the delivered (not pending) verdicts, of the model (L, h_c) if given."""
    out = []
    for i, (kind, s) in enumerate(events):
        if kind != "flyability" or s.level == cv.STALE:
            continue
        v = cv.diagnostic_values(s)
        if length_m is not None and abs(float(v["length_m"]) - length_m) > 1e-6 * length_m:
            continue
        if clearance_m is not None and float(v["clearance_m"]) != clearance_m:
            continue
        out.append((i, s))
    return out


def _first_model(events, length_m, clearance_m):
    return next(i for i, (kind, m) in enumerate(events)
                if kind == "model" and abs(m[0] - length_m) <= 1e-6 * length_m and m[1] == clearance_m)


def _core_verdict(config, fit):
    from tfnmpc_ros.core.mission.verdict import verdict
    from tfnmpc_ros.core.terrain.floor import floor_for_fit

    return verdict(config, fit, floor_for_fit(fit, config.terrain))


def test_flyability_verdict_follows_the_model_after_it_and_updates_on_a_new_path_and_h_c():
    from rclpy.parameter import Parameter

    from tfnmpc_ros.core.params import load_config

    config = load_config([])
    params = config.terrain
    with ros_context() as (ctx, ex, nodes):
        # subscribed before the server exists, so the latched model and the pending status come first
        client, events, diags = _verdict_client(ex, nodes, ctx)
        server = add(ex, nodes, TerrainServer(context=ctx))
        L, h_c = server.fit.model.length_m, config.guidance.clearance_m
        assert spin_until(ex, lambda: _verdicts(events, L, h_c), VERDICT_WAIT_S), events
        i, status = _verdicts(events, L, h_c)[0]
        assert _first_model(events, L, h_c) < i  # the model did not wait for the verdict
        v = cv.diagnostic_values(status)
        assert status.name == "tfnmpc/flyability" and status.level == cv.OK and v["verdict"] == "flyable"
        assert status.message.startswith("path: FLYABLE: held-attitude optimum keeps")
        # the verdict of the very model published (its fit, floor, vehicle and h_c), as the core gives it
        core = _core_verdict(config, fit_from_params(params))
        assert float(v["min_clearance_m"]) == pytest.approx(core.min_clearance_m, abs=1e-6)
        assert float(v["min_clearance_m"]) >= float(v["min_clearance_floor_m"]) + float(v["margin_m"])
        assert float(v["min_clearance_floor_m"]) == config.guidance.min_clearance_m
        assert 22.0 <= float(v["speed_max_mps"]) <= config.vehicle.max_speed_mps + 0.5
        assert v["min_clearance_escape_m"] == "nan" and int(v["fits"]) == 1 and float(v["time_s"]) > 0
        assert any(s.level == cv.STALE and cv.diagnostic_values(s)["verdict"] == "pending"
                   for kind, s in events[:i] if kind == "flyability")
        def flyable_diag():
            return [cv.diagnostic_values(s) for s in _terrain_diag(diags)
                    if cv.diagnostic_values(s)["verdict"] == "flyable"]
        assert spin_until(ex, flyable_diag, 5)
        d = flyable_diag()[-1]
        assert float(d["verdict_min_clearance_m"]) == pytest.approx(core.min_clearance_m, abs=1e-6)

        # A new path (the first half of the default one): its model first, then pending, then its verdict.
        wp = params.waypoint_array()
        new_wp = np.array([wp[0], 0.5 * (wp[0] + wp[1])])
        seen_pending_at_model = []
        client.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC,
                                   lambda m: seen_pending_at_model.append(server.verdict_result is None),
                                   cv.LATCHED_QOS)
        assert spin_until(ex, lambda: seen_pending_at_model, 10)  # the latched one
        setter = client.create_publisher(Path, cv.SET_PATH_TOPIC, cv.STREAM_QOS)
        wait_for_subscribers(ex, setter)
        setter.publish(cv.waypoints_to_path(new_wp))
        assert spin_until(ex, lambda: server.fits == 2, 10)
        L2 = server.fit.model.length_m
        assert spin_until(ex, lambda: _verdicts(events, L2, h_c), VERDICT_WAIT_S), events[-3:]
        i2, status2 = _verdicts(events, L2, h_c)[0]
        m2 = _first_model(events, L2, h_c)
        pending2 = [k for k, (kind, s) in enumerate(events) if kind == "flyability" and s.level == cv.STALE
                    and abs(float(cv.diagnostic_values(s)["length_m"]) - L2) <= 1e-6 * L2]
        assert m2 < pending2[0] < i2
        assert seen_pending_at_model[-1] is True  # the new model arrived while its verdict was still pending
        v2 = cv.diagnostic_values(status2)
        assert int(v2["fits"]) == 2 and L2 < 0.6 * L
        core2 = _core_verdict(config, fit_terrain(load_dem(params.resolved_dem_file()), new_wp,
                                                  params.num_samples, params.order, params.check_spacing_m))
        assert v2["verdict"] == core2.level
        assert float(v2["min_clearance_m"]) == pytest.approx(core2.min_clearance_m, abs=1e-6)

        # A new h_c: the same path re-published, its verdict recomputed with it (the optimum tracks h_r).
        assert server.set_parameters([Parameter("guidance.clearance_m", value=45.0)])[0].successful
        assert spin_until(ex, lambda: _verdicts(events, L2, 45.0), VERDICT_WAIT_S), events[-3:]
        i3, status3 = _verdicts(events, L2, 45.0)[0]
        assert _first_model(events, L2, 45.0) < i3
        v3 = cv.diagnostic_values(status3)
        # the reference 15 m higher, nothing in the way: the held-attitude optimum keeps 15 m more
        # (measured 29.6 m -> 44.6 m on this path)
        assert float(v3["min_clearance_m"]) == pytest.approx(float(v2["min_clearance_m"]) + 15.0, abs=1.5)


def test_unflyable_wall_is_an_error_on_the_topic_and_in_the_diagnostics(tmp_path):
    from test_envelope import _wall_dem

    dem = _wall_dem(tmp_path / "wall.npz")
    wall = {"terrain.dem_file": str(dem), "terrain.waypoints": [300.0, 100.0, 1300.0, 100.0],
            "terrain.vertical_datum": "EPSG:5773"}
    with ros_context() as (ctx, ex, nodes):
        _client, events, diags = _verdict_client(ex, nodes, ctx, "wall_client")
        server = add(ex, nodes, TerrainServer(context=ctx, parameters=wall))
        assert spin_until(ex, lambda: _verdicts(events), VERDICT_WAIT_S), events
        _i, status = _verdicts(events)[0]
        v = cv.diagnostic_values(status)
        h_min = server.config.guidance.min_clearance_m
        assert status.level == cv.ERROR and v["verdict"] == "unflyable" and "path: UNFLYABLE" in status.message
        # the 160 m wall: not cleared with the attitude held, nor with the pitch free (both computed)
        assert float(v["min_clearance_m"]) < h_min and float(v["min_clearance_escape_m"]) < h_min
        assert float(v["min_clearance_escape_m"]) > -1e3

        def error_diag():
            return [s for s in _terrain_diag(diags) if s.level == cv.ERROR]
        assert spin_until(ex, error_diag, 5)
        d = error_diag()[-1]
        assert d.message == status.message and cv.diagnostic_values(d)["verdict"] == "unflyable"
        assert cv.diagnostic_values(d)["verdict_min_clearance_m"] == v["min_clearance_m"]
        assert cv.diagnostic_values(d)["rejected_paths"] == "0"  # the fit itself is fine


def test_verdict_off_publishes_no_flyability_and_the_model_as_before():
    with ros_context() as (ctx, ex, nodes):
        client, events, diags = _verdict_client(ex, nodes, ctx, "off_client")
        server = add(ex, nodes, TerrainServer(context=ctx, parameters={"node.verdict": False}))
        assert spin_until(ex, lambda: any(k == "model" for k, _ in events) and _terrain_diag(diags), 10)
        assert server.verdict_worker is None
        assert server.count_publishers(cv.FLYABILITY_TOPIC) == 0
        status = _terrain_diag(diags)[-1]
        assert cv.diagnostic_values(status)["verdict"] == "off" and status.level == cv.OK
        assert not any(k.startswith("verdict_") for k in cv.diagnostic_values(status))
        assert [k for k, _ in events] == ["model"]


def test_a_failing_verdict_is_an_error_diagnostic_and_the_node_keeps_serving(monkeypatch):
    from tfnmpc_ros.core.mission import verdict as verdict_mod

    def broken(config, fit, floor, suggest=False):
        raise RuntimeError("Error in Function::call for 'solver' [IpoptInterface] at .../casadi: boom")
    monkeypatch.setattr(verdict_mod, "verdict", broken)
    params = TerrainParams()
    with ros_context() as (ctx, ex, nodes):
        client, events, diags = _verdict_client(ex, nodes, ctx, "broken_client")
        server = add(ex, nodes, TerrainServer(context=ctx))
        assert spin_until(ex, lambda: _verdicts(events), VERDICT_WAIT_S), events
        _i, status = _verdicts(events)[0]
        v = cv.diagnostic_values(status)
        assert status.level == cv.ERROR and v["verdict"] == "failed"
        assert status.message.startswith("flyability verdict failed: RuntimeError: ") and "boom" in status.message
        assert spin_until(ex, lambda: any(s.level == cv.ERROR for s in _terrain_diag(diags)), 5)
        d = [s for s in _terrain_diag(diags) if s.level == cv.ERROR][-1]
        assert "flyability verdict failed" in d.message and cv.diagnostic_values(d)["verdict"] == "failed"
        # still serving: a new path is fitted and published, and its verdict (failing again) reported
        wp = params.waypoint_array()
        setter = client.create_publisher(Path, cv.SET_PATH_TOPIC, cv.STREAM_QOS)
        wait_for_subscribers(ex, setter)
        setter.publish(cv.waypoints_to_path(np.array([wp[0], 0.5 * (wp[0] + wp[1])])))
        assert spin_until(ex, lambda: server.fits == 2 and len(_verdicts(events)) >= 2, VERDICT_WAIT_S)
        assert cv.diagnostic_values(_verdicts(events)[-1][1])["fits"] == "2"
