"""The bundled EGM96 geoid grid (core/terrain/geoid.py) against published EGM96 geoid heights."""

import numpy as np
import pytest

from tfnmpc_ros.core.terrain.geoid import GeoidError, egm96_height_m, load_geoid

# NGA's check points for its EGM96 15' grid: the sample output OUTINTPT.DAT that the readme of NGA's
# interpolation program INTPT.F (distributed with WW15MGH.GRD) lists for the positions of INPUT.DAT:
# latitude, longitude (0..360 E), geoid height (m). Our bilinear interpolation differs from NGA's
# by at most 0.056 m at these points (measured); the tolerance is 0.15 m.
NGA_POINTS = [
    (38.6281550, 269.7791550, -31.628),
    (-14.6212170, 305.0211140, -2.969),
    (46.8743190, 102.4487290, -43.575),
    (-23.6174460, 133.8747120, 15.871),
    (38.6254730, 359.9995000, 50.066),   # a hair west of the 0/360 seam: interpolation wraps
    (-0.4667440, 0.0023000, 17.329),
]
# MathWorks' documentation of egm96geoid (Mapping Toolbox): Mount Everest, 27.988056 N 86.925278 E,
# N = -28.7444 m. Measured difference 0.120 m (another interpolation of the same grid); tolerance 0.3 m.
EVEREST = (27.988056, 86.925278, -28.7444)


@pytest.mark.parametrize("lat, lon, n_m", NGA_POINTS)
def test_nga_check_points(lat, lon, n_m):
    assert float(egm96_height_m(lat, lon)) == pytest.approx(n_m, abs=0.15)
    # the same place written with a western longitude
    assert float(egm96_height_m(lat, lon - 360.0)) == pytest.approx(float(egm96_height_m(lat, lon)), abs=1e-9)


def test_mathworks_everest_value():
    lat, lon, n_m = EVEREST
    assert float(egm96_height_m(lat, lon)) == pytest.approx(n_m, abs=0.3)


def test_vectorised_grid_nodes_and_poles():
    g = load_geoid()
    assert g.n_m.shape == (721, 1440) and g.step_deg == 0.25
    lat = np.array([[-90.0, 90.0], [0.0, 45.0]])
    lon = np.array([[0.0, 123.0], [-180.0, 180.0]])
    n = egm96_height_m(lat, lon)
    assert n.shape == (2, 2)
    # Poles: one value whatever the longitude (NGA: -29.534 m south, 13.606 m north).
    assert n[0, 0] == pytest.approx(-29.53, abs=0.01) and n[0, 1] == pytest.approx(13.61, abs=0.01)
    assert n[1, 0] == pytest.approx(float(egm96_height_m(0.0, 180.0)), abs=1e-12)  # -180 = 180
    # The range of EGM96 N over the globe: -107 m (Indian Ocean) .. +85 m (New Guinea).
    assert g.n_m.min() == pytest.approx(-107.0, abs=0.1) and g.n_m.max() == pytest.approx(85.4, abs=0.1)


def test_bad_latitude_is_an_error():
    with pytest.raises(GeoidError, match="latitude 91"):
        egm96_height_m(91.0, 0.0)
    with pytest.raises(GeoidError, match="not found"):
        load_geoid("/nonexistent/egm96_15.npz")
