"""The EGM96 geoid: its height N above the WGS 84 ellipsoid, from the bundled 15' grid.

Math names:

* ``phi, lam`` -- geodetic latitude / longitude in degrees (WGS 84).
* ``N``        -- geoid undulation: height of the EGM96 geoid above the ellipsoid (m). An ellipsoidal
  height h (GNSS) and a geoid ("mean sea level") height H of the same point obey h = H + N.
* ``phi_0, lam_0, d`` -- latitude and longitude of grid node [0, 0] and the grid step (degrees).
* ``r, s``     -- fractional row / column of a point, r = (phi - phi_0)/d, s = (lam - lam_0)/d (mod 360/d:
  the grid wraps in longitude, its last column's east neighbour is column 0).

The grid (config/egm96_15.npz, made by scripts/make_geoid_grid.py; config/README.md says where it comes
from) holds N in int16 centimetres at every 15' node from 90 S to 90 N and 180 W eastward. Between
nodes N is interpolated bilinearly, as NGA's own interpolation of its 15' grid does; NGA gives the
grid's interpolation error as a few centimetres, far below the 0.5 m that matters for a clearance.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..params import config_dir

__all__ = ["GEOID_FILE", "GeoidError", "Geoid", "load_geoid", "egm96_height_m"]

GEOID_FILE = "egm96_15.npz"


class GeoidError(ValueError):
    """The geoid grid is missing or unusable, or a point is not a valid lon/lat."""


class Geoid:
    """A global geoid grid: N(phi, lam) by bilinear interpolation, longitude wrapping."""

    def __init__(self, n_m: np.ndarray, lat0_deg: float, lon0_deg: float, step_deg: float, source: str):
        rows, cols = n_m.shape
        if abs(lat0_deg + 90.0) > 1e-9 or abs(lat0_deg + (rows - 1) * step_deg - 90.0) > 1e-9 \
                or abs(cols * step_deg - 360.0) > 1e-9:
            raise GeoidError(f"{source}: not a global grid (lat0 {lat0_deg}, step {step_deg}, {rows} x {cols})")
        self.n_m, self.lat0_deg, self.lon0_deg, self.step_deg, self.source = n_m, lat0_deg, lon0_deg, step_deg, source

    def height_m(self, lat_deg, lon_deg) -> np.ndarray:
        """N (m) at latitudes `lat_deg`, longitudes `lon_deg` (degrees, any longitude), vectorised."""
        phi, lam = np.broadcast_arrays(np.asarray(lat_deg, dtype=float), np.asarray(lon_deg, dtype=float))
        if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(lam))):
            raise GeoidError("geoid height asked at a non-finite latitude or longitude")
        if np.any(np.abs(phi) > 90.0):
            k = int(np.argmax(np.abs(phi).ravel() > 90.0))
            raise GeoidError(f"geoid height asked at latitude {phi.ravel()[k]} (outside [-90, 90])")
        rows, cols = self.n_m.shape
        d = self.step_deg
        r = np.clip((phi - self.lat0_deg) / d, 0.0, rows - 1)
        s = np.mod((lam - self.lon0_deg) / d, cols)
        i = np.minimum(np.floor(r).astype(np.intp), rows - 2)
        j = np.floor(s).astype(np.intp) % cols
        t, u = r - i, s - np.floor(s)
        j1 = (j + 1) % cols  # longitude wraps: east of the last column is column 0
        n = self.n_m
        return ((1 - t) * (1 - u) * n[i, j] + (1 - t) * u * n[i, j1]
                + t * (1 - u) * n[i + 1, j] + t * u * n[i + 1, j1])


@lru_cache(maxsize=4)
def load_geoid(path: str | None = None) -> Geoid:
    """The geoid grid in `path` (default: config/egm96_15.npz); GeoidError naming the file if unusable."""
    p = Path(path) if path else config_dir() / GEOID_FILE
    try:
        with np.load(p, allow_pickle=False) as data:
            n_m = data["n_cm"].astype(np.float64) / 100.0
            lat0, lon0, step = (float(data[k]) for k in ("lat0_deg", "lon0_deg", "step_deg"))
    except FileNotFoundError:
        raise GeoidError(f"{p}: geoid grid not found (scripts/make_geoid_grid.py builds it)") from None
    except (OSError, KeyError, ValueError) as exc:
        raise GeoidError(f"{p}: cannot read the geoid grid: {exc}") from None
    n_m.setflags(write=False)
    return Geoid(n_m, lat0, lon0, step, str(p))


def egm96_height_m(lat_deg, lon_deg) -> np.ndarray:
    """EGM96 geoid height N (m) above the WGS 84 ellipsoid at (lat, lon) in degrees."""
    return load_geoid().height_m(lat_deg, lon_deg)
