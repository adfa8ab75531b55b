"""Tests of tfnmpc_ros.core.terrain.profile: path geometry, sampling, least-squares cosine fit, errors."""

from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest

from tfnmpc_ros.core.params import DEFAULT_DEM_FILE, TerrainParams, config_dir
from tfnmpc_ros.core.terrain.dem import Dem, DemError, load_dem, radii_of_curvature
from tfnmpc_ros.core.terrain.profile import (
    HorizontalPath,
    TerrainError,
    TerrainModel,
    dem_elevation_along,
    design_matrix,
    fit_from_params,
    fit_terrain,
)
from tfnmpc_ros.core.terrain.series import cosine_series

BUNDLED = config_dir() / DEFAULT_DEM_FILE
# The chosen default path over the bundled DEM (lon, lat), see config/README.md.
DEFAULT_PATH = ((-84.1585, 36.6030), (-84.18750668, 36.596293504))
DEFAULT_FLAT = tuple(v for point in DEFAULT_PATH for v in point)


@pytest.fixture(scope="module")
def bundled():
    return load_dem(BUNDLED)


@pytest.fixture(scope="module")
def default_fit(bundled):
    return fit_terrain(bundled, DEFAULT_PATH, num_samples=31, order=31, check_spacing_m=5.0)


def vincenty_m(lon1, lat1, lon2, lat2):
    """Geodesic distance on WGS84 (Vincenty's inverse formula), metres. Reference for the tests."""
    a, f = 6378137.0, 1 / 298.257223563
    b = a * (1 - f)
    u1 = math.atan((1 - f) * math.tan(math.radians(lat1)))
    u2 = math.atan((1 - f) * math.tan(math.radians(lat2)))
    dlon = lam = math.radians(lon2 - lon1)
    for _ in range(200):
        sin_lam, cos_lam = math.sin(lam), math.cos(lam)
        sin_sigma = math.hypot(math.cos(u2) * sin_lam,
                               math.cos(u1) * math.sin(u2) - math.sin(u1) * math.cos(u2) * cos_lam)
        cos_sigma = math.sin(u1) * math.sin(u2) + math.cos(u1) * math.cos(u2) * cos_lam
        sigma = math.atan2(sin_sigma, cos_sigma)
        sin_alpha = math.cos(u1) * math.cos(u2) * sin_lam / sin_sigma
        cos2_alpha = 1 - sin_alpha ** 2
        cos_2sm = cos_sigma - 2 * math.sin(u1) * math.sin(u2) / cos2_alpha if cos2_alpha else 0.0
        cc = f / 16 * cos2_alpha * (4 + f * (4 - 3 * cos2_alpha))
        prev, lam = lam, dlon + (1 - cc) * f * sin_alpha * (
            sigma + cc * sin_sigma * (cos_2sm + cc * cos_sigma * (-1 + 2 * cos_2sm ** 2)))
        if abs(lam - prev) < 1e-14:
            break
    u_sq = cos2_alpha * (a * a - b * b) / (b * b)
    big_a = 1 + u_sq / 16384 * (4096 + u_sq * (-768 + u_sq * (320 - 175 * u_sq)))
    big_b = u_sq / 1024 * (256 + u_sq * (-128 + u_sq * (74 - 47 * u_sq)))
    d_sigma = big_b * sin_sigma * (cos_2sm + big_b / 4 * (
        cos_sigma * (-1 + 2 * cos_2sm ** 2)
        - big_b / 6 * cos_2sm * (-3 + 4 * sin_sigma ** 2) * (-3 + 4 * cos_2sm ** 2)))
    return b * big_a * (sigma - d_sigma)


def haversine_m(lon1, lat1, lon2, lat2, radius_m=6371008.8):
    p1, p2 = math.radians(lat1), math.radians(lat2)
    h = math.sin((p2 - p1) / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(math.radians(lon2 - lon1) / 2) ** 2
    return 2 * radius_m * math.asin(math.sqrt(h))


def test_vincenty_reference_is_right():
    # One degree of longitude / latitude at the equator on WGS84 (standard values).
    assert vincenty_m(0, 0, 1, 0) == pytest.approx(111319.4908, abs=1e-3)
    assert vincenty_m(0, 0, 0, 1) == pytest.approx(110574.3886, abs=1e-3)


# ----------------------------------------------------------------------------- geographic lengths

def _geographic_grid():
    lon = -84.25 + 0.001 * np.arange(101)
    lat = 36.65 - 0.001 * np.arange(101)
    z = 300.0 + 100.0 * (lon[None, :] + 84.25) + 50.0 * (lat[:, None] - 36.55)
    return z, lon, lat


@pytest.fixture(scope="module")
def geographic_files(tmp_path_factory):
    import rasterio
    from rasterio.transform import Affine

    d = tmp_path_factory.mktemp("geo")
    z, lon, lat = _geographic_grid()
    np.savez(d / "geo.npz", elevation=z, xmin=lon[0] - 0.0005, xmax=lon[-1] + 0.0005,
             ymin=lat[0] + 0.0005, ymax=lat[-1] - 0.0005, dx=0.001, dy=0.001)  # matplotlib layout
    with rasterio.open(d / "geo.tif", "w", driver="GTiff", width=101, height=101, count=1,
                       dtype="float64", crs="EPSG:4326",
                       transform=Affine(0.001, 0.0, lon[0] - 0.0005, 0.0, -0.001, lat[0] + 0.0005)) as ds:
        ds.write(z, 1)
    return {"npz": d / "geo.npz", "tif": d / "geo.tif"}


@pytest.mark.parametrize("kind", ["npz", "tif"])
@pytest.mark.parametrize("end", [(1 / 60, 0.0), (0.0, 1 / 60), (1 / 60, 1 / 60), (-0.02, 0.035)])
def test_geographic_path_length_in_metres(geographic_files, kind, end):
    dem = load_dem(geographic_files[kind])
    assert dem.geographic
    start = (-84.21, 36.58)
    stop = (start[0] + end[0], start[1] + end[1])
    path = HorizontalPath.on_dem(dem, [start, stop])
    geodesic = vincenty_m(*start, *stop)
    # Local-frame length vs the WGS84 geodesic: relative error < 1e-7 (frame centred on the line).
    assert path.length_m == pytest.approx(geodesic, rel=1e-7)
    # Sanity against a spherical haversine: agrees to the sphere's 0.5 % shape error.
    assert path.length_m == pytest.approx(haversine_m(*start, *stop), rel=5e-3)


def test_default_path_length_and_geodesic(bundled):
    path = HorizontalPath.on_dem(bundled, DEFAULT_PATH)
    assert path.length_m == pytest.approx(2700.0, abs=0.01)
    assert path.length_m == pytest.approx(vincenty_m(*DEFAULT_PATH[0], *DEFAULT_PATH[1]), abs=1e-3)


# ------------------------------------------------------------------------------------ path

def test_path_geometry_multisegment():
    dem = Dem(np.zeros((3, 3)), 0.0, 200.0, 100.0, -100.0, None, False, "mem")
    path = HorizontalPath.on_dem(dem, [(0, 0), (0, 0), (30, 40), (30, 40), (30, 140)])
    assert path.waypoints.shape == (3, 2)  # duplicated consecutive waypoints dropped
    assert path.length_m == pytest.approx(150.0, abs=1e-12)
    np.testing.assert_allclose(path.point_at([0.0, 25.0, 50.0, 100.0, 150.0]),
                               [[0, 0], [15, 20], [30, 40], [30, 90], [30, 140]], atol=1e-12)
    p_x = path.sample_downrange(7)
    assert p_x[0] == 0.0 and p_x[-1] == path.length_m
    np.testing.assert_allclose(np.diff(p_x), 25.0, atol=1e-12)
    with pytest.raises(TerrainError, match=r"downrange 150.5 m is outside the path \[0, 150.0\] m"):
        path.point_at(150.5)


# ------------------------------------------------------------------------------------- fit

def test_cosine_series_equals_the_direct_sum_in_numpy_and_casadi():
    """The one-cosine (Clenshaw) evaluation of eq (10) against sum_k c_k cos(k pi p_hat), order 63."""
    import casadi as ca

    rng = np.random.default_rng(3)
    c = rng.normal(0.0, 20.0, 64) / (1.0 + np.arange(64))
    c[0] = 400.0
    p_hat = np.linspace(0.0, 1.0, 1001)
    direct = (c[:, None] * np.cos(np.arange(64)[:, None] * math.pi * p_hat[None, :])).sum(axis=0)
    tol = 64 * np.finfo(float).eps * np.abs(c).sum()
    np.testing.assert_allclose(cosine_series(p_hat, c), direct, rtol=0, atol=tol)
    s, cs = ca.SX.sym("s"), ca.SX.sym("c", 64)
    f = ca.Function("h_t", [s, cs], [cosine_series(s, cs, ca.cos)])
    np.testing.assert_allclose(np.asarray(f(p_hat[None, :], c)).reshape(-1), direct, rtol=0, atol=tol)
    assert cosine_series(0.3, c[:1]) == c[0]  # a constant fit


@pytest.mark.parametrize("geographic", [False, True])
def test_fit_recovers_known_cosine_series(geographic):
    """DEM built from a known series along a straight path; samples land on grid nodes."""
    length, num_samples, order = 3000.0, 31, 8
    c_true = np.array([320.0, -25.0, 12.0, -6.0, 4.0, 2.5, -1.5, 1.0, 0.5])
    node_m = 50.0  # grid spacing along the path, divides the sample spacing 100 m
    cols = int(length / node_m) + 5
    if geographic:
        lat0 = 36.6
        r_m, r_n = radii_of_curvature(lat0)
        dx = node_m / (math.radians(1.0) * r_n * math.cos(math.radians(lat0)))
        dy = -node_m / (math.radians(1.0) * r_m)
        x_start, y_row = -84.2, lat0
    else:
        dx, dy, x_start, y_row = node_m, -node_m, 1000.0, 5000.0
    x0 = x_start - 2 * dx
    along = (x0 + dx * np.arange(cols) - x_start) / dx * node_m  # metres from the path start
    row = cosine_series(np.clip(along / length, 0.0, 1.0), c_true)
    dem = Dem(np.tile(row, (5, 1)), x0, y_row - 2 * dy, dx, dy,
              "EPSG:4326" if geographic else None, geographic, "series-dem")
    end = x_start + length / node_m * dx
    fit = fit_terrain(dem, [(x_start, y_row), (end, y_row)], num_samples, order)
    assert fit.model.length_m == pytest.approx(length, rel=1e-9)
    assert fit.rank == order + 1 == fit.num_columns
    np.testing.assert_allclose(fit.model.coefficients, c_true, rtol=0, atol=1e-6)
    p_x = np.linspace(0.0, length, 301)
    np.testing.assert_allclose(fit.model.h_t(p_x), cosine_series(p_x / length, c_true), rtol=0, atol=1e-6)
    np.testing.assert_allclose(fit.residuals_m, 0.0, atol=1e-6)


def test_paper_setting_is_rank_deficient_and_interpolates(bundled, caplog, monkeypatch):
    from tfnmpc_ros.core.terrain import profile

    monkeypatch.setattr(profile, "_RANK_WARNED", set())  # as in a fresh process
    with caplog.at_level(logging.WARNING, logger="tfnmpc_ros.terrain"):
        fit = fit_terrain(bundled, DEFAULT_PATH, num_samples=31, order=31)
        fit_terrain(bundled, DEFAULT_PATH[::-1], num_samples=31, order=31)  # a second leg of a survey
    assert fit.rank == 31 and fit.num_columns == 32
    records = [r for r in caplog.records if r.name == "tfnmpc_ros.terrain" and r.levelno == logging.WARNING]
    assert len(records) == 1  # once per process, with what it means
    text = records[0].getMessage()
    assert "rank 31 < 32 columns" in text and "jacksboro_fault_dem.tif" in text
    assert "M = 31 samples for n + 1 = 32 coefficients" in text and "minimum-norm" in text
    assert fit.to_dict()["rank_note"] == profile.rank_note(31, 31, 31) != ""  # and in `tfnmpc fit`'s JSON
    # The minimum-norm solution passes through all 31 samples (tolerance 1e-6 m).
    np.testing.assert_allclose(fit.model.h_t(fit.sample_p_x_m), fit.sample_h_t_m, rtol=0, atol=1e-6)
    assert np.max(np.abs(fit.residuals_m)) < 1e-6
    # Minimum norm: the two aliased columns (k = 29, 31) share their combined weight equally.
    assert fit.model.coefficients[29] == pytest.approx(fit.model.coefficients[31], abs=1e-6)


def test_full_rank_fit_emits_no_warning(bundled, caplog):
    with caplog.at_level(logging.WARNING, logger="tfnmpc_ros.terrain"):
        fit = fit_terrain(bundled, DEFAULT_PATH, num_samples=61, order=31)
    assert fit.rank == 32
    assert not [r for r in caplog.records if r.name == "tfnmpc_ros.terrain"]


def test_fit_quality_on_bundled_dem(default_fit):
    fit = default_fit
    assert fit.model.length_m == pytest.approx(2700.0, abs=0.01)
    assert fit.sample_p_x_m.shape == fit.sample_h_t_m.shape == fit.residuals_m.shape == (31,)
    assert fit.sample_p_x_m[0] == 0.0 and fit.sample_p_x_m[-1] == fit.model.length_m
    spacing = np.diff(fit.dense_p_x_m)
    assert spacing.max() <= 5.0 + 1e-9 and np.allclose(spacing, spacing[0])
    assert fit.dense_p_x_m[0] == 0.0 and fit.dense_p_x_m[-1] == pytest.approx(fit.model.length_m)
    error = fit.dense_model_m - fit.dense_dem_m
    assert fit.rms_error_m == pytest.approx(np.sqrt(np.mean(error ** 2)), rel=1e-12)
    assert fit.max_error_m == pytest.approx(np.abs(error).max(), rel=1e-12)
    assert 0.0 < fit.rms_error_m <= fit.max_error_m
    # Measured 0.30 m RMS / 1.0 m max; bounds leave margin but catch a broken fit.
    assert fit.rms_error_m < 1.0 and fit.max_error_m < 3.0
    # A realistic but flyable profile: 30-120 m relief, model slope under 8 %.
    relief = fit.dense_dem_m.max() - fit.dense_dem_m.min()
    assert 30.0 <= relief <= 120.0
    assert np.abs(fit.model.slope(fit.dense_p_x_m)).max() < 0.08
    doc = json.loads(json.dumps(fit.to_dict()))
    assert doc["length_m"] == pytest.approx(fit.model.length_m)
    assert doc["rank"] == 31 and doc["num_columns"] == 32 and len(doc["coefficients"]) == 32
    assert len(doc["samples"]["p_x_m"]) == len(doc["residuals_m"]) == 31
    assert doc["dense_check"]["max_error_m"] == pytest.approx(fit.max_error_m)
    assert doc["dense_check"]["spacing_m"] <= 5.0


def test_dense_spacing_follows_check_spacing(bundled):
    fit = fit_terrain(bundled, DEFAULT_PATH, num_samples=31, order=20, check_spacing_m=7.3)
    assert np.diff(fit.dense_p_x_m).max() <= 7.3 and fit.dense_p_x_m.size == math.ceil(2700 / 7.3) + 1


def test_fit_from_params(tmp_path):
    fit = fit_from_params(TerrainParams(waypoints=DEFAULT_FLAT))
    assert fit.rank == 31 and fit.model.length_m == pytest.approx(2700.0, abs=0.01)
    assert fit.dem.source.endswith(DEFAULT_DEM_FILE)


def test_design_matrix_shape_and_aliasing():
    p_hat = np.arange(31) / 30
    X = design_matrix(p_hat, 31)
    assert X.shape == (31, 32)
    np.testing.assert_allclose(X[:, 0], 1.0)
    np.testing.assert_allclose(X[:, 29], X[:, 31], atol=1e-12)  # the aliased pair


# ----------------------------------------------------------------------------------- model

def test_model_beyond_path_holds_end_values_and_slope():
    model = TerrainModel(2000.0, np.array([100.0, 10.0, -5.0, 2.0]))
    assert model.h_t(-50.0) == pytest.approx(model.h_t(0.0))
    assert model.h_t(2500.0) == pytest.approx(model.h_t(2000.0))
    assert model.slope(-1.0) == 0.0 and model.slope(2001.0) == 0.0
    p_x = np.linspace(10.0, 1990.0, 50)
    step = 1e-3
    numeric = (model.h_t(p_x + step) - model.h_t(p_x - step)) / (2 * step)
    np.testing.assert_allclose(model.slope(p_x), numeric, rtol=0, atol=1e-7)
    assert model.h_t(np.zeros((2, 3))).shape == (2, 3)


def test_model_dict_round_trip():
    model = TerrainModel(2700.0, np.array([300.0, -4.0, 1.5]))
    back = TerrainModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert back.length_m == model.length_m
    np.testing.assert_array_equal(back.coefficients, model.coefficients)
    with pytest.raises(TerrainError, match=r"lacks key 'coefficients'"):
        TerrainModel.from_dict({"length_m": 1.0})
    with pytest.raises(TerrainError, match=r"length_m must be finite and > 0, got -1.0"):
        TerrainModel.from_dict({"length_m": -1.0, "coefficients": [1.0]})
    with pytest.raises(TerrainError, match=r"finite vector"):
        TerrainModel(10.0, np.array([1.0, np.nan]))


def test_dem_elevation_along_clamps(default_fit):
    fit = default_fit
    length = fit.model.length_m
    values = dem_elevation_along(fit, [-20.0, 0.0, length, length + 30.0])
    assert values[0] == values[1] and values[2] == values[3]
    np.testing.assert_allclose(dem_elevation_along(fit, fit.dense_p_x_m), fit.dense_dem_m, atol=1e-9)


# ------------------------------------------------------------------------------- bad inputs

def test_path_leaving_extent(bundled):
    with pytest.raises(TerrainError) as info:
        fit_terrain(bundled, [(-84.2, 36.6), (-84.0, 36.6)], 31, 31)
    msg = str(info.value)
    assert "jacksboro_fault_dem.tif" in msg and "waypoint 1 (-84, 36.6)" in msg and "outside" in msg


def test_nodata_on_path(tmp_path):
    z = np.full((5, 40), 100.0)
    z[:, 20] = np.nan
    np.savez(tmp_path / "hole.npz", elevation=z, x0=0.0, y0=40.0, dx=10.0, dy=-10.0)
    dem = load_dem(tmp_path / "hole.npz")
    with pytest.raises(TerrainError) as info:
        fit_terrain(dem, [(0.0, 20.0), (390.0, 20.0)], 4, 2)
    msg = str(info.value)
    assert "hole.npz" in msg and "nodata" in msg and "downrange" in msg
    # Sampled with only 2 points the hole is missed, but the dense check catches it at 200 m.
    with pytest.raises(TerrainError, match=r"hole\.npz: dense check point at downrange 19\d\.?\d* m"):
        fit_terrain(dem, [(0.0, 20.0), (390.0, 20.0)], 2, 0)


@pytest.mark.parametrize("num_samples, order, pattern", [
    (1, 3, r"num_samples \(M\) must be >= 2, got 1"),
    (0, 3, r"num_samples \(M\) must be >= 2, got 0"),
    (31, -1, r"order \(n\) must be >= 0, got -1"),
    (31.0, 3, r"num_samples \(M\) must be an integer, got 31.0"),
])
def test_bad_sample_count_or_order(bundled, num_samples, order, pattern):
    with pytest.raises(TerrainError, match=r"jacksboro_fault_dem\.tif: " + pattern):
        fit_terrain(bundled, DEFAULT_PATH, num_samples, order)


def test_bad_check_spacing(bundled):
    with pytest.raises(TerrainError, match=r"check_spacing_m must be finite and > 0, got 0.0"):
        fit_terrain(bundled, DEFAULT_PATH, 31, 31, check_spacing_m=0.0)


def test_zero_length_path(bundled):
    with pytest.raises(TerrainError, match=r"jacksboro_fault_dem\.tif: path has zero length .*-84\.2"):
        fit_terrain(bundled, [(-84.2, 36.6), (-84.2, 36.6), (-84.2, 36.6)], 31, 31)


def test_too_few_waypoints(bundled):
    with pytest.raises(TerrainError, match=r"at least two \(x, y\) pairs"):
        fit_terrain(bundled, [(-84.2, 36.6)], 31, 31)


@pytest.mark.parametrize("name, content, pattern", [
    ("missing.tif", None, r"missing\.tif: DEM file not found"),
    ("corrupt.tif", b"II*\x00garbage", r"corrupt\.tif: cannot read GeoTIFF"),
    ("corrupt.npz", b"not a zip", r"corrupt\.npz: cannot read npz file"),
    ("elev.xyz", b"1 2 3", r"elev\.xyz: unsupported DEM file extension '\.xyz'"),
])
def test_bad_dem_files_via_params(tmp_path, name, content, pattern):
    path = tmp_path / name
    if content is not None:
        path.write_bytes(content)
    params = TerrainParams(dem_file=str(path), waypoints=DEFAULT_FLAT)
    with pytest.raises(DemError, match=pattern):
        fit_from_params(params)


def test_unreadable_file(tmp_path):
    import os

    path = tmp_path / "locked.asc"
    path.write_text("ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3 4\n")
    path.chmod(0)
    try:
        if os.access(path, os.R_OK):  # running as root: permissions are not enforced
            pytest.skip("file permissions not enforced for this user")
        with pytest.raises(DemError, match=r"locked\.asc: cannot read ESRI ASCII grid"):
            load_dem(path)
    finally:
        path.chmod(0o644)
