"""Vertical datums: which heights a DEM holds, which the vehicle flies in, and the conversion between.

Math names: ``h`` an ellipsoidal height (WGS 84, what GNSS gives), ``H`` a height above the EGM96 geoid
("mean sea level", what SRTM and most national DEMs give), ``N`` the geoid height of core/terrain/geoid.py;
h = H + N.

Datums are named `ellipsoid` (WGS 84 ellipsoidal heights, EPSG:4979), `egm96` (EGM96 geoid heights,
EPSG:5773), or, for any other vertical CRS, by its name and code, e.g. "NAVD88 height (EPSG:5703)".

The DEM's datum comes from its file's CRS where that has a vertical part (a compound CRS such as
EPSG:4326+5773, or a 3-D geographic CRS such as EPSG:4979), else from terrain.vertical_datum; a file and
a setting that disagree are an error. The vehicle's datum is terrain.altitude_datum (empty: the DEM's).
`resolve` decides, before any fit:

* DEM datum unknown: the heights are taken to be in the vehicle's datum, with a warning; with
  terrain.require_datum it is an error naming the DEM file and the setting.
* same datum, or no vehicle datum: no conversion.
* egm96 <-> ellipsoid: every DEM node converted, h = H + N(phi, lam) (`to_datum`).
* any other pair: an error naming both datums (no grid converts them).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ..params import ConfigError
from ..params.terrain import datum_setting
from .dem import Dem, DemError
from .geoid import GeoidError, egm96_height_m

__all__ = ["ELLIPSOID", "EGM96", "DatumError", "DatumPlan", "crs_datum", "setting_datum", "describe",
           "resolve", "to_datum", "dem_in_vehicle_datum", "DATUM_CODES", "datum_code", "datum_of_code",
           "egm96_heights"]

ELLIPSOID, EGM96 = "ellipsoid", "egm96"
_EPSG_OF = {EGM96: 5773, ELLIPSOID: 4979}
_LABELS = {EGM96: "EGM96 geoid heights (EPSG:5773)", ELLIPSOID: "WGS 84 ellipsoidal heights (EPSG:4979)",
           "": "undeclared"}
# The model message carries the datum as a number (nodes/convert.py): 0 = undeclared, 3 = another one.
DATUM_CODES = {"": 0, ELLIPSOID: 1, EGM96: 2}
OTHER_CODE = 3


class DatumError(DemError):
    """A vertical datum that cannot be used or converted; the message names the datums and the file."""


@dataclass(frozen=True)
class DatumPlan:
    """How the DEM's heights reach the vehicle's datum (module docstring)."""

    dem_file: str
    dem_datum: str         # '' (undeclared), egm96, ellipsoid or another datum's name
    dem_datum_from: str    # 'file CRS', 'terrain.vertical_datum' or 'undeclared'
    vehicle_datum: str     # '' = the DEM's
    model_datum: str       # the datum of the fitted model (what the vehicle's altitude must be in)
    convert: bool          # the DEM is converted node by node
    warning: str = ""      # the undeclared-datum warning, '' if none

    def as_dict(self) -> dict:
        return {"vertical_datum": self.model_datum or "undeclared",
                "dem_vertical_datum": self.dem_datum or "undeclared",
                "dem_vertical_datum_from": self.dem_datum_from, "altitude_datum": self.vehicle_datum or "the DEM's",
                "converted": self.convert, "warning": self.warning}


def describe(datum: str) -> str:
    return _LABELS.get(datum, datum)


def _vertical_of(crs):
    """(name, EPSG code or None) of the vertical part of a pyproj CRS, or None if it has none."""
    for sub in getattr(crs, "sub_crs_list", None) or []:
        if sub.is_vertical:
            return sub.name, sub.to_epsg()
    if crs.is_vertical:
        return crs.name, crs.to_epsg()
    if crs.is_geographic and len(crs.axis_info) == 3:  # 3-D geographic: ellipsoidal heights
        datum = crs.datum.name if crs.datum else crs.name
        wgs84 = crs.ellipsoid is not None and crs.ellipsoid.name == "WGS 84" and ("1984" in datum or "WGS" in datum)
        return f"{datum} ellipsoidal height", (4979 if wgs84 else crs.to_epsg())
    return None


def _named(name: str, epsg) -> str:
    for datum, code in _EPSG_OF.items():
        if epsg == code:
            return datum
    if epsg is None and "EGM96" in name.upper():
        return EGM96
    return f"{name} (EPSG:{epsg})" if epsg else name


def crs_datum(crs_text: str | None, source: str) -> str | None:
    """The vertical datum a DEM's CRS carries (egm96, ellipsoid or another's name), None if it has none."""
    if not crs_text:
        return None
    import pyproj

    try:
        crs = pyproj.CRS.from_user_input(crs_text)
    except pyproj.exceptions.CRSError:
        return None  # e.g. the ESRI keyword form 'GEOGRAPHIC': no vertical information
    vertical = _vertical_of(crs)
    return None if vertical is None else _named(*vertical)


def setting_datum(value: str, name: str) -> str:
    """A datum setting (core/params/terrain.datum_setting) as a datum: EPSG codes resolved with pyproj."""
    text = datum_setting(value, name)
    if not text.startswith("EPSG:"):
        return text
    import pyproj

    try:
        crs = pyproj.CRS.from_user_input(text)
    except pyproj.exceptions.CRSError as exc:
        raise ConfigError(f"terrain.{name} = {value!r}: unknown CRS ({exc})") from None
    vertical = _vertical_of(crs)
    if vertical is None:
        raise ConfigError(f"terrain.{name} = {value!r} ({crs.name}) has no vertical part: name a vertical "
                          "CRS (e.g. EPSG:5773 for EGM96 heights) or egm96 / ellipsoid")
    return _named(*vertical)


def resolve(dem: Dem, terrain) -> DatumPlan:
    """The DatumPlan of `dem` under TerrainParams `terrain` (module docstring); DatumError/ConfigError."""
    src = dem.source
    in_file = crs_datum(dem.crs, src)
    declared = setting_datum(terrain.vertical_datum, "vertical_datum")
    vehicle = setting_datum(terrain.altitude_datum, "altitude_datum")
    if in_file and declared and in_file != declared:
        raise DatumError(f"{src}: the DEM file's CRS says its heights are {describe(in_file)}, but "
                         f"terrain.vertical_datum = {terrain.vertical_datum!r} ({describe(declared)}): "
                         "remove the setting or correct it")
    dem_datum = in_file or declared
    came_from = "file CRS" if in_file else "terrain.vertical_datum" if declared else "undeclared"
    if not dem_datum:
        if terrain.require_datum:
            raise DatumError(f"{src}: the DEM's vertical datum is neither in the file nor declared, and "
                             "terrain.require_datum is true: set terrain.vertical_datum (egm96 or ellipsoid) "
                             "or use a DEM whose CRS carries its vertical datum")
        warning = (f"{src}: the DEM's vertical datum is neither in the file nor declared (terrain.vertical_datum); "
                   "its heights are taken to be in the vehicle's datum ("
                   + (f"terrain.altitude_datum = {vehicle}" if vehicle else "terrain.altitude_datum is empty too")
                   + ", no conversion). A wrong guess offsets the clearance by the geoid height (tens of metres); "
                   "declare it, "
                   "or set terrain.require_datum to refuse such a DEM")
        return DatumPlan(src, "", came_from, vehicle, vehicle, False, warning)
    if not vehicle or vehicle == dem_datum:
        return DatumPlan(src, dem_datum, came_from, vehicle, dem_datum, False)
    if {dem_datum, vehicle} != {EGM96, ELLIPSOID}:
        raise DatumError(f"{src}: cannot convert the DEM's heights ({describe(dem_datum)}, from the {came_from}) "
                         f"into the vehicle's terrain.altitude_datum ({describe(vehicle)}): no geoid grid "
                         f"converts between them (supported: {EGM96} <-> {ELLIPSOID})")
    return DatumPlan(src, dem_datum, came_from, vehicle, vehicle, True)


def _node_lonlat(dem: Dem) -> tuple[np.ndarray, np.ndarray]:
    """Longitude, latitude (degrees, WGS 84) of every DEM node."""
    rows, cols = dem.shape
    x = dem.x0 + dem.dx * np.arange(cols)
    y = dem.y0 + dem.dy * np.arange(rows)
    X, Y = np.meshgrid(x, y)
    if dem.geographic:
        return X, Y
    import pyproj

    try:
        to_lonlat = pyproj.Transformer.from_crs(pyproj.CRS.from_user_input(dem.crs).to_2d(), "EPSG:4326",
                                                always_xy=True)
    except (pyproj.exceptions.CRSError, TypeError) as exc:
        raise DatumError(f"{dem.source}: cannot place the DEM's nodes on the geoid: its CRS {dem.crs!r} "
                         f"is unusable ({exc})") from None
    lon, lat = to_lonlat.transform(X, Y)
    return np.asarray(lon), np.asarray(lat)


def to_datum(dem: Dem, plan: DatumPlan) -> Dem:
    """`dem` with its heights in plan.model_datum (a copy when converted; `dem` itself otherwise)."""
    if not plan.convert:
        return dataclasses.replace(dem, vertical_datum=plan.model_datum) if dem.vertical_datum != plan.model_datum \
            else dem
    lon, lat = _node_lonlat(dem)
    try:
        N = egm96_height_m(lat, lon)
    except GeoidError as exc:
        raise DatumError(f"{dem.source}: {exc}") from None
    sign = 1.0 if plan.vehicle_datum == ELLIPSOID else -1.0  # h = H + N, H = h - N
    return dataclasses.replace(dem, elevation=dem.elevation + sign * N, vertical_datum=plan.model_datum)


def dem_in_vehicle_datum(dem: Dem, terrain) -> tuple[Dem, DatumPlan]:
    """(`dem` in the vehicle's datum, its DatumPlan) for TerrainParams `terrain`."""
    plan = resolve(dem, terrain)
    return to_datum(dem, plan), plan


def datum_code(datum: str) -> int:
    return DATUM_CODES.get(datum, OTHER_CODE)


def datum_of_code(code: float) -> str:
    for name, c in DATUM_CODES.items():
        if c == code:
            return name
    return "other"


def egm96_heights(heights_m, lat_deg, lon_deg, datum: str):
    """Point heights in `datum` (egm96 or ellipsoid) as heights above the EGM96 geoid (H = h - N), the
    heights KML and GPX viewers take; None for a datum no grid converts (undeclared or another one)."""
    if datum == EGM96:
        return np.asarray(heights_m, dtype=float)
    if datum == ELLIPSOID:
        return np.asarray(heights_m, dtype=float) - egm96_height_m(lat_deg, lon_deg)
    return None
