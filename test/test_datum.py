"""Vertical datums end to end without ROS: a DEM in EGM96 heights flown by a vehicle in ellipsoidal
heights (core/terrain/datum.py), the undeclared-datum warning, terrain.require_datum, and mismatches
that no grid resolves."""

import dataclasses
import json
import logging

import numpy as np
import pytest

from tfnmpc_ros.app import cli
from tfnmpc_ros.core.params import ConfigError, TerrainParams
from tfnmpc_ros.core.terrain.datum import DatumError, resolve
from tfnmpc_ros.core.terrain.dem import load_dem
from tfnmpc_ros.core.terrain.geoid import egm96_height_m
from tfnmpc_ros.core.terrain.profile import fit_from_params, load_terrain_dem

# NGA's first EGM96 check point (test_geoid.py): 38.6281550 N, 269.7791550 E, N = -31.628 m.
LAT0, LON0, N0 = 38.6281550, 269.7791550 - 360.0, -31.628
STEP = 1.0 / 1200.0  # 3 arc-seconds, as SRTM


def geoid_heights(lon, lat):
    """H: gentle hills above the geoid (m), the DEM's truth."""
    return 200.0 + 15.0 * np.sin((lon - LON0) * 90.0) * np.cos((lat - LAT0) * 70.0)


def write_dem(path, crs, heights=geoid_heights, size=121):
    """A GeoTIFF of `heights` on a 3" lon/lat grid centred on the NGA check point, with CRS `crs`."""
    import rasterio
    from rasterio.transform import Affine

    west, north = LON0 - size / 2 * STEP, LAT0 + size / 2 * STEP
    lon = west + (np.arange(size) + 0.5) * STEP
    lat = north - (np.arange(size) + 0.5) * STEP
    z = heights(*np.meshgrid(lon, lat))
    with rasterio.open(path, "w", driver="GTiff", width=size, height=size, count=1, dtype="float64", crs=crs,
                       transform=Affine(STEP, 0.0, west, 0.0, -STEP, north)) as ds:
        ds.write(z, 1)
    return path


PATH = (LON0 - 0.02, LAT0 - 0.01, LON0 + 0.02, LAT0 + 0.012)  # about 4 km across the DEM


def terrain(dem_file, **kw):
    return TerrainParams(dem_file=str(dem_file), waypoints=PATH, num_samples=200, order=60, **kw)


def test_egm96_dem_flown_in_ellipsoidal_heights(tmp_path):
    dem_file = write_dem(tmp_path / "egm96.tif", "EPSG:4326+5773")
    converted = fit_from_params(terrain(dem_file, altitude_datum="ellipsoid"))
    as_is = fit_from_params(terrain(dem_file))  # no vehicle datum: the model stays in the DEM's
    assert converted.dem.vertical_datum == "ellipsoid" and as_is.dem.vertical_datum == "egm96"
    pts = converted.path.point_at(converted.dense_p_x_m)
    truth = geoid_heights(pts[:, 0], pts[:, 1]) + egm96_height_m(pts[:, 1], pts[:, 0])  # h = H + N
    # The fitted terrain against the ellipsoidal truth: within 0.5 m with the conversion (measured 0.03 m,
    # the fit's own residual), off by the geoid height (-31.6 m here) without it.
    assert np.max(np.abs(converted.dense_model_m - truth)) <= 0.5
    assert np.mean(as_is.dense_model_m - truth) == pytest.approx(-N0, abs=0.5)
    # An independent anchor: NGA's published N at the centre node of the DEM.
    dem = load_terrain_dem(terrain(dem_file, altitude_datum="ellipsoid"))[0]
    assert dem.elevation[60, 60] - load_dem(dem_file).elevation[60, 60] == pytest.approx(N0, abs=0.15)


def test_closed_loop_clearance_over_the_converted_dem(tmp_path):
    """A short ROS-free flight on the fitted profile: its clearance above the ellipsoidal truth is h_c
    (within the tracking error) with the conversion, and off by the geoid height without it."""
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
    from tfnmpc_ros.core.params import Config
    from tfnmpc_ros.core.terrain.floor import floor_for_fit

    dem_file = write_dem(tmp_path / "egm96.tif", "EPSG:4326+5773")
    path = (LON0 - 0.004, LAT0, LON0 + 0.004, LAT0 + 0.002)  # 0.75 km
    errors = {}
    for datum in ("ellipsoid", ""):
        tp = dataclasses.replace(terrain(dem_file, altitude_datum=datum), waypoints=path, num_samples=41, order=20)
        cfg = Config(terrain=tp)
        fit = fit_from_params(tp)
        log = run_closed_loop(cfg, fit.model, floor=floor_for_fit(fit, tp))
        pts = fit.path.point_at(np.clip(log.x[:, 0], 0.0, fit.model.length_m))
        truth = geoid_heights(pts[:, 0], pts[:, 1]) + egm96_height_m(pts[:, 1], pts[:, 0])
        errors[datum] = float(np.median(log.x[:, 1] - truth - cfg.guidance.clearance_m))
    assert abs(errors["ellipsoid"]) <= 0.5, errors  # measured 4e-5 m
    # Unconverted, the vehicle flies the geoid heights H as if they were ellipsoidal: off by -N, here
    # 31.6 m too high (where N > 0, as in Europe, it would be that much too LOW).
    assert errors[""] == pytest.approx(-N0, abs=0.5), errors


def test_projected_dem_converts_at_each_node(tmp_path):
    """A UTM DEM in EGM96 heights (EPSG:32615+5773): its nodes are put on the geoid through pyproj."""
    import pyproj
    import rasterio
    from rasterio.transform import Affine

    e0, n0 = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32615", always_xy=True).transform(LON0, LAT0)
    with rasterio.open(tmp_path / "utm.tif", "w", driver="GTiff", width=40, height=40, count=1, dtype="float64",
                       crs="EPSG:32615+5773", transform=Affine(90.0, 0.0, e0 - 1800.0, 0.0, -90.0, n0 + 1800.0)) as ds:
        ds.write(np.full((40, 40), 150.0), 1)
    tp = TerrainParams(dem_file=str(tmp_path / "utm.tif"), waypoints=(e0 - 500, n0, e0 + 500, n0),
                       altitude_datum="ellipsoid")
    dem, plan = load_terrain_dem(tp)
    assert plan.convert and plan.dem_datum_from == "file CRS"
    assert float(dem.elevation_at(e0, n0)) == pytest.approx(150.0 + N0, abs=0.15)


def test_undeclared_dem_warns_and_require_datum_refuses(tmp_path, caplog, capsys):
    dem_file = write_dem(tmp_path / "plain.tif", "EPSG:4326")  # a 2-D CRS: no vertical datum
    with caplog.at_level(logging.WARNING, logger="tfnmpc_ros.terrain"):
        fit = fit_from_params(terrain(dem_file, altitude_datum="ellipsoid"))
    assert fit.dem.vertical_datum == "ellipsoid"  # taken to be in the vehicle's datum, unconverted
    warned = [r.getMessage() for r in caplog.records if "vertical datum" in r.getMessage()]
    assert len(warned) == 1 and str(dem_file) in warned[0] and "taken to be in the vehicle's datum" in warned[0]
    # `tfnmpc fit` writes which datum the model is in, and the warning
    out = tmp_path / "fit.json"
    assert cli.main(["fit", "--dem", str(dem_file), "--waypoints", *map(str, PATH), "-o", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["vertical_datum"] == "undeclared" and doc["datum"]["dem_vertical_datum_from"] == "undeclared"
    assert "neither in the file nor declared" in doc["datum"]["warning"]
    # terrain.require_datum: an error before flight that names the DEM file and the setting
    with pytest.raises(DatumError, match="terrain.require_datum"):
        resolve(load_dem(dem_file), terrain(dem_file, require_datum=True))
    params = tmp_path / "strict.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n      require_datum: true\n")
    rc = cli.main(["run", "--params", str(params), "--dem", str(dem_file), "--waypoints", *map(str, PATH),
                   "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 2 and str(dem_file) in err and "terrain.require_datum is true" in err
    assert not (tmp_path / "run" / "run.csv").exists()  # refused before any flight
    # declaring it is enough
    declared = terrain(dem_file, require_datum=True, vertical_datum="egm96")
    assert resolve(load_dem(dem_file), declared).dem_datum == "egm96"


def test_mismatches_name_both_datums(tmp_path):
    navd = write_dem(tmp_path / "navd88.tif", "EPSG:4326+5703")  # NAVD88 heights: no grid for them here
    with pytest.raises(DatumError) as exc:
        resolve(load_dem(navd), terrain(navd, altitude_datum="ellipsoid"))
    assert "NAVD88 height (EPSG:5703)" in str(exc.value) and "WGS 84 ellipsoidal heights" in str(exc.value)
    assert str(navd) in str(exc.value)
    # ... flown in its own datum it needs no grid
    assert resolve(load_dem(navd), terrain(navd)).model_datum == "NAVD88 height (EPSG:5703)"
    # a declared EPSG code of another vertical datum
    plain = write_dem(tmp_path / "plain.tif", "EPSG:4326")
    with pytest.raises(DatumError, match=r"EGM2008 height \(EPSG:3855\).*WGS 84 ellipsoidal"):
        resolve(load_dem(plain), terrain(plain, vertical_datum="EPSG:3855", altitude_datum="ellipsoid"))
    # the file's datum and the setting disagree
    egm = write_dem(tmp_path / "egm96.tif", "EPSG:4326+5773")
    with pytest.raises(DatumError, match=r"EGM96 geoid heights.*'ellipsoid'"):
        resolve(load_dem(egm), terrain(egm, vertical_datum="ellipsoid"))
    # an unknown name: the settings error names the value and the other datum
    with pytest.raises(ConfigError, match=r"terrain.vertical_datum = 'navd88' is not a vertical datum.*"
                                          r"terrain.altitude_datum is 'ellipsoid'"):
        TerrainParams(vertical_datum="navd88", altitude_datum="ellipsoid")
    with pytest.raises(ConfigError, match=r"EPSG:4326.*has no vertical part"):
        resolve(load_dem(plain), terrain(plain, vertical_datum="EPSG:4326"))


def test_ellipsoidal_dem_flown_in_geoid_heights(tmp_path):
    """A DEM in WGS 84 ellipsoidal heights (3-D CRS EPSG:4979) for a vehicle flying EGM96 heights: H = h - N."""
    dem_file = write_dem(tmp_path / "ell.tif", "EPSG:4979")
    plan = resolve(load_dem(dem_file), terrain(dem_file, altitude_datum="egm96"))
    assert (plan.dem_datum, plan.model_datum, plan.convert) == ("ellipsoid", "egm96", True)
    dem = load_terrain_dem(terrain(dem_file, altitude_datum="egm96"))[0]
    assert dem.elevation[60, 60] - load_dem(dem_file).elevation[60, 60] == pytest.approx(-N0, abs=0.15)
    assert not resolve(load_dem(dem_file), terrain(dem_file, altitude_datum="ellipsoid")).convert


def test_bundled_dem_says_egm96():
    plan = resolve(load_dem(TerrainParams().resolved_dem_file()), TerrainParams())
    assert (plan.dem_datum, plan.dem_datum_from, plan.convert, plan.warning) == ("egm96", "file CRS", False, "")
