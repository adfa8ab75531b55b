"""Tests of tfnmpc_ros.core.terrain.dem: loading the three DEM formats, bilinear sampling, metric frame."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from tfnmpc_ros.core.params import DEFAULT_DEM_FILE, config_dir
from tfnmpc_ros.core.terrain.dem import Dem, DemError, LocalFrame, load_dem, radii_of_curvature

# Planar test surface z = A + B (x - X_REF) + C (y - Y_REF) on a projected (metre) grid.
A, B, C = 250.0, 0.013, -0.021
X_REF, Y_REF = 500000.0, 4000000.0
X0, Y0, STEP = 500015.0, 4000435.0, 30.0   # pixel centre of [0, 0]; row 0 north
ROWS, COLS = 15, 20
BUNDLED = config_dir() / DEFAULT_DEM_FILE


def planar_grid() -> np.ndarray:
    x = X0 + STEP * np.arange(COLS)
    y = Y0 - STEP * np.arange(ROWS)
    return A + B * (x[None, :] - X_REF) + C * (y[:, None] - Y_REF)


def planar(x, y):
    return A + B * (np.asarray(x) - X_REF) + C * (np.asarray(y) - Y_REF)


def write_geotiff(path: Path, z: np.ndarray, x0: float, y0: float, dx: float, dy: float,
                  crs: str | None = "EPSG:32616", nodata=None, dtype="float64") -> Path:
    import rasterio
    from rasterio.transform import Affine

    transform = Affine(dx, 0.0, x0 - 0.5 * dx, 0.0, dy, y0 - 0.5 * dy)
    with rasterio.open(path, "w", driver="GTiff", width=z.shape[1], height=z.shape[0], count=1,
                       dtype=dtype, crs=crs, transform=transform, nodata=nodata) as ds:
        ds.write(z.astype(dtype), 1)
    return path


def write_asc(path: Path, z: np.ndarray, corner: bool = True, nodata=None) -> Path:
    rows, cols = z.shape
    if corner:
        origin = f"xllcorner {X0 - STEP / 2!r}\nyllcorner {Y0 - (rows - 1) * STEP - STEP / 2!r}\n"
    else:
        origin = f"xllcenter {X0!r}\nyllcenter {Y0 - (rows - 1) * STEP!r}\n"
    header = f"ncols {cols}\nnrows {rows}\n{origin}cellsize {STEP!r}\n"
    if nodata is not None:
        header += f"NODATA_value {nodata}\n"
    body = "\n".join(" ".join(f"{v:.17g}" for v in row) for row in z)
    path.write_text(header + body + "\n")
    return path


def random_points(rng, n=200):
    xmin, xmax = X0, X0 + (COLS - 1) * STEP
    ymin, ymax = Y0 - (ROWS - 1) * STEP, Y0
    x = rng.uniform(xmin, xmax, n)
    y = rng.uniform(ymin, ymax, n)
    # Include the four corners and edge points exactly.
    x = np.concatenate([x, [xmin, xmax, xmin, xmax, 0.5 * (xmin + xmax)]])
    y = np.concatenate([y, [ymin, ymin, ymax, ymax, ymax]])
    return x, y


@pytest.fixture(scope="module")
def planar_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("planar")
    z = planar_grid()
    return {
        "tif": write_geotiff(d / "planar.tif", z, X0, Y0, STEP, -STEP),
        "asc_corner": write_asc(d / "planar.asc", z, corner=True),
        "asc_center": write_asc(d / "planar_center.asc", z, corner=False),
        "npz_origin": _save_npz(d / "planar.npz", elevation=z, x0=X0, y0=Y0, dx=STEP, dy=-STEP),
        "npz_extent": _save_npz(d / "planar_extent.npz", elevation=z, crs="EPSG:32616",
                                xmin=X0 - STEP / 2, xmax=X0 + (COLS - 0.5) * STEP,
                                ymin=Y0 + STEP / 2, ymax=Y0 - (ROWS - 0.5) * STEP, dx=STEP, dy=STEP),
    }


def _save_npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


@pytest.mark.parametrize("kind", ["tif", "asc_corner", "asc_center", "npz_origin", "npz_extent"])
def test_bilinear_is_exact_on_planar_dem(planar_files, kind):
    dem = load_dem(planar_files[kind])
    assert dem.shape == (ROWS, COLS)
    assert not dem.geographic
    assert dem.x0 == pytest.approx(X0, abs=1e-9) and dem.y0 == pytest.approx(Y0, abs=1e-9)
    assert dem.dx == pytest.approx(STEP) and dem.dy == pytest.approx(-STEP)
    x, y = random_points(np.random.default_rng(1))
    # Bilinear interpolation reproduces a plane exactly (tolerance 1e-9 m).
    np.testing.assert_allclose(dem.elevation_at(x, y), planar(x, y), rtol=0, atol=1e-9)
    # Vectorised: output keeps the broadcast shape.
    assert dem.elevation_at(x.reshape(-1, 5), y.reshape(-1, 5)).shape == (len(x) // 5, 5)
    assert dem.elevation_at(X0, Y0).shape == ()


def test_grid_nodes_returned_exactly(planar_files):
    dem = load_dem(planar_files["tif"])
    z = planar_grid()
    i, j = 7, 11
    assert dem.elevation_at(X0 + j * STEP, Y0 - i * STEP) == pytest.approx(z[i, j], abs=1e-12)


def test_geotiff_crs_and_units(planar_files):
    dem = load_dem(planar_files["tif"])
    assert dem.crs == "EPSG:32616" and not dem.geographic
    assert dem.source == str(planar_files["tif"])


def test_projected_crs_in_feet_is_rejected(tmp_path):
    path = write_geotiff(tmp_path / "feet.tif", planar_grid(), X0, Y0, STEP, -STEP, crs="EPSG:2274")
    with pytest.raises(DemError, match=r"feet\.tif.*US survey foot"):
        load_dem(path)


def test_nodata_maps_to_nan_in_all_formats(tmp_path):
    z = planar_grid()
    z[3, 4] = -9999.0
    dems = [
        load_dem(write_geotiff(tmp_path / "nd.tif", z, X0, Y0, STEP, -STEP, nodata=-9999.0)),
        load_dem(write_asc(tmp_path / "nd.asc", z, nodata=-9999)),
        load_dem(_save_npz(tmp_path / "nd.npz", elevation=z, x0=X0, y0=Y0, dx=STEP, dy=-STEP,
                           nodata=-9999.0)),
    ]
    for dem in dems:
        assert np.isnan(dem.elevation[3, 4]) and np.isfinite(dem.elevation).sum() == z.size - 1
        with pytest.raises(DemError, match=r"point 0 .* nodata .*row 3, column 4") as info:
            dem.elevation_at(X0 + 4.5 * STEP, Y0 - 3.2 * STEP)
        assert dem.source in str(info.value) and info.value.point_index == 0
        # A corner with zero weight does not contaminate the result.
        assert dem.elevation_at(X0 + 5 * STEP, Y0 - 3 * STEP) == pytest.approx(
            planar(X0 + 5 * STEP, Y0 - 3 * STEP), abs=1e-9)


def test_point_outside_extent_names_point_and_extent(planar_files):
    dem = load_dem(planar_files["npz_origin"])
    x = np.array([X0 + 10.0, X0 - 0.5])  # second point is half a metre west of the extent
    y = np.array([Y0 - 10.0, Y0 - 10.0])
    with pytest.raises(DemError) as info:
        dem.elevation_at(x, y)
    msg = str(info.value)
    assert "planar.npz" in msg and "point 1" in msg and "500014.5" in msg and "outside" in msg
    assert "[500015, 500585]" in msg and info.value.point_index == 1


def test_ascii_prj_sidecar_geographic(tmp_path):
    z = np.arange(12.0).reshape(3, 4)
    text = ("ncols 4\nnrows 3\nxllcorner -84.2\nyllcorner 36.5\ncellsize 0.001\n"
            + "\n".join(" ".join(str(v) for v in row) for row in z))
    (tmp_path / "geo.asc").write_text(text)
    (tmp_path / "geo.prj").write_text("Projection    GEOGRAPHIC\nDatum         WGS84\nUnits DD\n")
    dem = load_dem(tmp_path / "geo.asc")
    assert dem.geographic and dem.dx == pytest.approx(0.001) and dem.dy == pytest.approx(-0.001)
    assert dem.x0 == pytest.approx(-84.1995) and dem.y0 == pytest.approx(36.5025)
    (tmp_path / "wkt.asc").write_text(text)
    from rasterio.crs import CRS
    (tmp_path / "wkt.prj").write_text(CRS.from_epsg(4326).to_wkt())
    assert load_dem(tmp_path / "wkt.asc").geographic
    (tmp_path / "utm.asc").write_text(text.replace("-84.2", "500000").replace("36.5", "4000000"))
    (tmp_path / "utm.prj").write_text(CRS.from_epsg(32616).to_wkt())
    assert not load_dem(tmp_path / "utm.asc").geographic


def test_matplotlib_sample_layout_matches_bundled_geotiff():
    cbook = pytest.importorskip("matplotlib.cbook")
    sample = Path(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False))
    npz, tif = load_dem(sample), load_dem(BUNDLED)
    assert npz.geographic and tif.geographic and tif.crs == "EPSG:9707"  # EPSG:4326+5773, EGM96 heights
    np.testing.assert_array_equal(npz.elevation, tif.elevation)
    for name in ("x0", "y0", "dx", "dy"):
        assert getattr(npz, name) == pytest.approx(getattr(tif, name), abs=1e-9), name
    # Row 0 is north: ymin (36.733) of the sample is the north edge, half a pixel above row 0.
    assert tif.y0 == pytest.approx(36.73291666666667 - 0.5 / 1200, abs=1e-9)
    assert tif.dx == pytest.approx(1 / 1200, rel=1e-12) and tif.dy == pytest.approx(-1 / 1200, rel=1e-12)


def test_bundled_geotiff_format():
    import rasterio

    with rasterio.open(BUNDLED) as ds:
        assert ds.dtypes == ("int16",) and ds.nodata == -32768 and ds.crs.to_epsg() == 9707
        assert ds.compression is not None and ds.compression.value.lower() == "deflate"
        assert (ds.width, ds.height) == (403, 344)
    assert 50_000 < BUNDLED.stat().st_size < 400_000


def test_extent_layout_with_centre_coordinates(tmp_path):
    z = planar_grid()
    path = _save_npz(tmp_path / "centres.npz", elevation=z, crs="EPSG:32616", xmin=X0,
                     xmax=X0 + (COLS - 1) * STEP, ymin=Y0, ymax=Y0 - (ROWS - 1) * STEP, dx=STEP, dy=STEP)
    dem = load_dem(path)
    assert dem.x0 == pytest.approx(X0) and dem.y0 == pytest.approx(Y0)
    bad = _save_npz(tmp_path / "inconsistent.npz", elevation=z, xmin=0.0, xmax=1.0, ymin=0.0,
                    ymax=1.0, dx=STEP, dy=STEP)
    with pytest.raises(DemError, match=r"inconsistent\.npz.*x extent \[0.0, 1.0\]"):
        load_dem(bad)


# ------------------------------------------------------------------------------- bad files

def test_missing_file(tmp_path):
    with pytest.raises(DemError, match=r"nothere\.tif: DEM file not found"):
        load_dem(tmp_path / "nothere.tif")


def test_directory_is_not_a_dem(tmp_path):
    (tmp_path / "dir.tif").mkdir()
    with pytest.raises(DemError, match=r"dir\.tif: DEM path is not a regular file"):
        load_dem(tmp_path / "dir.tif")


def test_unsupported_extension(tmp_path):
    path = tmp_path / "dem.hgt"
    path.write_bytes(b"\0" * 16)
    with pytest.raises(DemError, match=r"dem\.hgt: unsupported DEM file extension '\.hgt'"):
        load_dem(path)


@pytest.mark.parametrize("name, content, pattern", [
    ("bad.tif", b"this is not a tiff", r"bad\.tif: cannot read GeoTIFF"),
    ("bad.npz", b"PK\x03\x04 truncated zip", r"bad\.npz: cannot read npz file"),
    ("bad.asc", b"ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3\n4 5\n",
     r"bad\.asc: .*holds 5 values, expected nrows\*ncols = 2\*3 = 6"),
    ("header.asc", b"ncols three\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 3 4 5 6\n",
     r"header\.asc: .*ncols = 'three' is not a int"),
    ("nosize.asc", b"ncols 3\nnrows 2\nxllcorner 0\nyllcorner 0\n1 2 3 4 5 6\n",
     r"nosize\.asc: ESRI ASCII grid header lacks 'cellsize'"),
    ("binary.asc", b"\xff\xfe\x00\x01", r"binary\.asc: cannot read ESRI ASCII grid"),
    ("text.asc", b"ncols 2\nnrows 2\nxllcorner 0\nyllcorner 0\ncellsize 1\n1 2 x 4\n",
     r"text\.asc: ESRI ASCII grid data is not numeric"),
])
def test_corrupt_files(tmp_path, name, content, pattern):
    path = tmp_path / name
    path.write_bytes(content)
    with pytest.raises(DemError, match=pattern):
        load_dem(path)


def test_npz_missing_keys_and_bad_crs(tmp_path):
    z = planar_grid()
    with pytest.raises(DemError, match=r"nokeys\.npz: npz file needs keys"):
        load_dem(_save_npz(tmp_path / "nokeys.npz", elevation=z))
    with pytest.raises(DemError, match=r"noelev\.npz: npz file lacks the 'elevation' array"):
        load_dem(_save_npz(tmp_path / "noelev.npz", z=z))
    with pytest.raises(DemError, match=r"badcrs\.npz: cannot interpret CRS 'EPSG:nope'"):
        load_dem(_save_npz(tmp_path / "badcrs.npz", elevation=z, x0=X0, y0=Y0, dx=STEP, dy=-STEP,
                           crs="EPSG:nope"))
    with pytest.raises(DemError, match=r"tiny\.npz: elevation grid must be 2-D with at least 2x2"):
        load_dem(_save_npz(tmp_path / "tiny.npz", elevation=z[:1], x0=X0, y0=Y0, dx=STEP, dy=-STEP))


@pytest.mark.filterwarnings("ignore::rasterio.errors.NotGeoreferencedWarning")
def test_geotiff_without_georeferencing_is_rejected(tmp_path):
    import rasterio

    path = tmp_path / "plain.tif"
    with rasterio.open(path, "w", driver="GTiff", width=4, height=3, count=1, dtype="float32") as ds:
        ds.write(np.zeros((3, 4), dtype="float32"), 1)
    with pytest.raises(DemError, match=r"plain\.tif: GeoTIFF has no geotransform"):
        load_dem(path)


# ----------------------------------------------------------------------------- metric frame

def test_local_frame_round_trip_and_identity():
    frame = LocalFrame(geographic=True, lon0_deg=-84.2, lat0_deg=36.6)
    lon = np.array([-84.25, -84.2, -84.1])
    lat = np.array([36.55, 36.6, 36.7])
    east, north = frame.forward(lon, lat)
    back = frame.inverse(east, north)
    np.testing.assert_allclose(back[0], lon, rtol=0, atol=1e-12)
    np.testing.assert_allclose(back[1], lat, rtol=0, atol=1e-12)
    assert east[1] == 0.0 and north[1] == 0.0
    ident = LocalFrame(geographic=False)
    assert ident.scales == (1.0, 1.0)
    np.testing.assert_array_equal(ident.forward(lon, lat)[0], lon)


def test_radii_of_curvature_known_values():
    # WGS84: R_M = R_N = a at the equator for R_N; R_M(0) = a (1 - e^2) = 6335439.327 m.
    r_m, r_n = radii_of_curvature(0.0)
    assert r_n == pytest.approx(6378137.0, abs=1e-6)
    assert r_m == pytest.approx(6335439.327, abs=1e-3)
    r_m, r_n = radii_of_curvature(90.0 - 1e-12)
    assert r_m == pytest.approx(r_n, rel=1e-12)  # both equal the polar radius of curvature a^2 / b


def test_frame_error_bound_off_reference():
    """A 1-arc-minute east-west line 0.1 deg north of the reference: documented first-order bound."""
    lat0, dlat = 36.6, 0.1
    frame = LocalFrame(geographic=True, lon0_deg=-84.2, lat0_deg=lat0)
    east, north = frame.forward([-84.2, -84.2 + 1 / 60], [lat0 + dlat, lat0 + dlat])
    measured = math.hypot(east[1] - east[0], north[1] - north[0])
    r_m, r_n = radii_of_curvature(lat0 + dlat)
    true_parallel = r_n * math.cos(math.radians(lat0 + dlat)) * math.radians(1 / 60)
    relative = abs(measured - true_parallel) / true_parallel
    bound = abs(math.tan(math.radians(lat0))) * math.radians(dlat)
    assert relative <= 1.05 * bound and relative > 0.5 * bound


def test_dem_rejects_invalid_geotransform():
    with pytest.raises(DemError, match=r"mem: grid steps must be non-zero"):
        Dem(np.zeros((2, 2)), 0.0, 0.0, 0.0, -1.0, None, False, "mem")
    with pytest.raises(DemError, match=r"mem: geographic DEM extent"):
        Dem(np.zeros((2, 2)), 10.0, 95.0, 1.0, -1.0, "EPSG:4326", True, "mem")


def test_bilinear_is_exact_on_the_saddle_z_equals_xy():
    """A plane cannot tell bilinear from triangle or other linear schemes; z = x y can: bilinear
    interpolation is exact on it, linear-on-triangles is off by |dx dy| / 4 at a cell centre."""
    from tfnmpc_ros.core.terrain.dem import Dem

    x0, y0, dx, dy, rows, cols = 100.0, 500.0, 10.0, -10.0, 12, 15
    xc = x0 + dx * np.arange(cols)
    yc = y0 + dy * np.arange(rows)
    z = np.outer(yc, xc)  # z[i, j] = y_i * x_j
    dem = Dem(elevation=z, x0=x0, y0=y0, dx=dx, dy=dy, crs=None, geographic=False, source="saddle")
    rng = np.random.default_rng(7)
    x = rng.uniform(xc[0], xc[-1], 500)
    y = rng.uniform(yc[-1], yc[0], 500)
    np.testing.assert_allclose(dem.elevation_at(x, y), x * y, rtol=0, atol=1e-6)
    # at a cell centre the mean of either diagonal's ends differs from x y by |dx dy| / 4 = 25 m^2
    cx, cy = x0 + 3.5 * dx, y0 + 4.5 * dy
    assert float(dem.elevation_at(cx, cy)) == pytest.approx(cx * cy, abs=1e-6)
    diag = 0.5 * ((x0 + 3 * dx) * (y0 + 4 * dy) + (x0 + 4 * dx) * (y0 + 5 * dy))
    assert abs(diag - cx * cy) == pytest.approx(abs(dx * dy) / 4)
