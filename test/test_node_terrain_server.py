"""terrain_server: latched model/profile for late subscribers, equality with the core fit, re-fit."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Path
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray

from ros_helpers import add, ros_context, spin_until, wait_for_subscribers
from tfnmpc_ros.core.terrain.dem import load_dem
from tfnmpc_ros.core.params import TerrainParams
from tfnmpc_ros.core.terrain.profile import fit_from_params, fit_terrain
from tfnmpc_ros.nodes import convert as cv
from tfnmpc_ros.nodes.terrain_server import TerrainServer

pytestmark = pytest.mark.timeout(60)


def test_latched_model_refit_and_bad_path():
    params = TerrainParams()
    core = fit_from_params(params)
    with ros_context() as (ctx, ex, nodes):
        server = add(ex, nodes, TerrainServer(context=ctx))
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
        add(ex, nodes, TerrainServer(context=ctx, parameters={"terrain.altitude_datum": "ellipsoid"}))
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
    base = {"terrain.dem_file": dem_file, "terrain.waypoints": list(PATH)}
    with ros_context() as (ctx, ex, nodes):
        add(ex, nodes, TerrainServer(context=ctx, parameters=base))
        client = add(ex, nodes, Node("warn_client", context=ctx))
        models, diags = [], []
        client.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, models.append, cv.LATCHED_QOS)
        client.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, diags.append, 10)
        assert spin_until(ex, lambda: models and _terrain_diag(diags), 10)
        status = _terrain_diag(diags)[-1]
        assert status.level == cv.WARN and dem_file in status.message and "neither in the file nor declared" in status.message
        assert cv.diagnostic_values(status)["vertical_datum"] == "undeclared"
        assert cv.decode_terrain_datum(models[0]) == ""
        with pytest.raises(ConfigError, match="terrain.require_datum is true") as exc:
            TerrainServer(context=ctx, name="strict_server", parameters={**base, "terrain.require_datum": True})
        assert dem_file in str(exc.value)
