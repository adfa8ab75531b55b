"""Terrain settings: the DEM, the horizontal path, the fit (M, n) and the clearance floor."""

from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

from .base import DEFAULT_DEM_FILE, ConfigError, check_declared, config_dir, param

# Default 2.7 km path over the bundled DEM (lon, lat pairs in EPSG:4326), see config/README.md.
DEFAULT_WAYPOINTS = (-84.1585, 36.603, -84.18750668, 36.596293504)

# Vertical datums by name (core/terrain/datum.py converts between them); EPSG:<code> names any other
# vertical CRS (accepted, but no grid converts it: flying over it in another datum is an error).
DATUM_NAMES = ("egm96", "ellipsoid")
_EPSG = re.compile(r"^epsg:\d+$")


def datum_setting(value: str, name: str, other: str = "") -> str:
    """The canonical form of a datum setting ('' | egm96 | ellipsoid | EPSG:<code>); ConfigError naming
    the setting, its value and `other` (the datum it is to be compared with) otherwise."""
    text = value.strip().lower()
    if text in ("", *DATUM_NAMES):
        return text
    if _EPSG.match(text):
        return text.upper()
    raise ConfigError(f"terrain.{name} = {value!r} is not a vertical datum (use egm96, ellipsoid, EPSG:<code> "
                      f"of a vertical CRS, or empty){other}")


@dataclass(frozen=True)
class TerrainParams:
    """Terrain model of paper section 2.2: DEM, horizontal path, sample count M, series order n."""

    SECTION = "terrain"
    dem_file: str = param(
        DEFAULT_DEM_FILE,
        "DEM file (GeoTIFF, .asc, .npz); relative names resolve against the params file's folder, then "
        'config/')
    # Flat list x0, y0, x1, y1, ... in the DEM's coordinate reference system (ROS parameters have no
    # nested arrays). Geographic DEMs take lon, lat in degrees.
    waypoints: tuple = param(
        DEFAULT_WAYPOINTS,
        "horizontal path: flat list x0, y0, x1, y1, ... in the DEM's CRS (lon, lat for geographic DEMs)")
    num_samples: int = param(31, 'M: DEM samples along the path for the fit, eq (11)', lo=2, hi=100000)
    order: int = param(31, 'n: order of the cosine series, eq (10)', lo=0, hi=1000)
    check_spacing_m: float = param(
        5.0,
        'spacing of the dense fit check against the DEM (m), > 0',
        lo=0.0, hi=100000.0, lo_open=True)
    # Clearance floor (floor.py): the true DEM along the path every floor_spacing_m, each sample the
    # maximum over +-floor_spacing_m along the path and +-floor_corridor_m across it.
    floor_spacing_m: float = param(
        5.0,
        'spacing of the clearance-floor samples along the path (m), > 0',
        lo=0.0, hi=100000.0, lo_open=True)
    floor_corridor_m: float = param(
        10.0,
        'half-width across the path over which each floor sample takes the DEM maximum (m)',
        lo=0.0, hi=100000.0)
    # Vertical datums (core/terrain/datum.py): the DEM's heights are converted into the vehicle's
    # altitude datum before the fit, h_ellipsoid = h_geoid + N (EGM96 geoid height N).
    vertical_datum: str = param(
        "",
        "vertical datum of the DEM's heights, used when its file's CRS carries none: egm96 (EGM96 geoid, "
        "'mean sea level', e.g. SRTM), ellipsoid (WGS 84 ellipsoidal heights) or EPSG:<code> of a vertical "
        "CRS; empty = undeclared: taken to be the vehicle's datum, with a warning")
    altitude_datum: str = param(
        "",
        "vertical datum of the vehicle's altitude (odometry z, state h): ellipsoid (GNSS heights) or egm96 "
        "(an autopilot's MSL altitude); the terrain server converts the DEM into it before the fit; "
        "empty = the DEM's datum (no conversion, as in simulation)")
    # The DEM's own stated accuracy (docs/ground.md has values per common source): the flyability verdict
    # keeps it on top of its margin, and the terrain estimator's DEM-mismatch check compares with it.
    dem_accuracy_m: float = param(
        0.0,
        "stated vertical accuracy of the DEM (m, RMSE; docs/ground.md lists common sources): widens the "
        "flyability verdict's margin and scales the DEM-mismatch check; 0 = not stated", lo=0.0, hi=1000.0)
    require_datum: bool = param(
        False,
        "refuse to start (before flight) when the DEM's vertical datum is neither in its file nor declared "
        "in terrain.vertical_datum")

    def __post_init__(self) -> None:
        check_declared(self)
        object.__setattr__(self, "waypoints", tuple(float(v) for v in self.waypoints))
        if len(self.waypoints) % 2 or len(self.waypoints) < 4:
            raise ConfigError(
                "terrain.waypoints must hold at least two x, y pairs (an even count >= 4), "
                f"got {len(self.waypoints)} values")
        if not all(math.isfinite(v) for v in self.waypoints):
            raise ConfigError(f"terrain.waypoints must be finite, got {self.waypoints}")
        if not self.dem_file:
            raise ConfigError("terrain.dem_file must not be empty")
        for name, other in (("vertical_datum", "altitude_datum"), ("altitude_datum", "vertical_datum")):
            value = getattr(self, name)
            if not isinstance(value, str):
                raise ConfigError(f"terrain.{name} must be a string, got {value!r}")
            mine = datum_setting(value, name, f"; terrain.{other} is {getattr(self, other)!r}")
            object.__setattr__(self, name, mine)

    def waypoint_array(self):
        import numpy as np

        return np.asarray(self.waypoints, dtype=float).reshape(-1, 2)

    def resolved_dem_file(self, base: Path | None = None) -> Path:
        """Absolute DEM path: as given if absolute, else relative to `base`, else the config dir."""
        p = Path(os.path.expanduser(self.dem_file))
        if p.is_absolute():
            return p
        if base is not None and (base / p).exists():
            return base / p
        return config_dir() / p
