"""Digital elevation models (DEMs) for the terrain model of paper section 2.2.

A DEM is a regular grid of terrain elevations (metres) whose grid points are spaced at regular
intervals along the East (x) and North (y) axes of a coordinate reference system (CRS).

Math names used in this module:

* ``x, y``   -- coordinates in the DEM's CRS (easting/northing in metres, or lon/lat in degrees).
* ``x_0, y_0`` -- coordinates of the pixel *centre* of ``elevation[0, 0]``.
* ``dx, dy`` -- signed grid steps: column ``j`` lies at ``x_0 + j dx``, row ``i`` at ``y_0 + i dy``
  (``dy < 0`` when row 0 is the northern edge, as in GeoTIFF and ESRI grids).
* ``r, s``   -- fractional row / column indices of a point, ``r = (y - y_0)/dy``, ``s = (x - x_0)/dx``.
* ``i, j``   -- row / column of the upper-left node of the cell holding the point (floor of r, s),
  ``t = r - i``, ``u = s - j`` its offsets in the cell. Bilinear interpolation (paper section 2.2)::

      z = (1-t)(1-u) z[i, j] + (1-t) u z[i, j+1] + t (1-u) z[i+1, j] + t u z[i+1, j+1]

* ``phi, lam`` -- geodetic latitude / longitude (radians) on the WGS84 ellipsoid.
* ``R_M, R_N`` -- meridional and prime-vertical radii of curvature of WGS84 at latitude ``phi``.

Supported files (`load_dem`):

* GeoTIFF (``.tif``/``.tiff``) read with rasterio: band 1, affine geotransform (no rotation), CRS,
  nodata -> NaN. Band scale/offset are applied.
* ESRI ASCII grid (``.asc``): header ``ncols, nrows, xllcorner|xllcenter, yllcorner|yllcenter,
  cellsize, [NODATA_value]`` then ``nrows`` rows of values, first row north. A sidecar ``.prj``
  (WKT, or the older ESRI keyword form ``Projection GEOGRAPHIC``) gives the CRS; without one the
  grid is taken as projected in metres.
* NumPy ``.npz`` in one of two layouts, both with a 2-D array ``elevation``:

  - *origin layout*: scalars ``x0, y0`` (pixel centre of ``elevation[0, 0]``) and signed steps
    ``dx, dy``. The grid is projected metres unless ``crs`` says otherwise.
  - *extent layout* of matplotlib's sample ``jacksboro_fault_dem.npz``: scalars ``xmin, xmax, ymin,
    ymax, dx, dy`` (positive steps). Row 0 is north. The two y values are the north and south
    edges in either order (in the matplotlib file ``ymin`` = 36.733 is the *top* latitude and
    ``ymax`` = 36.446 the bottom). The extent is the outer pixel edges when it spans ``ncols*dx``
    (as in the matplotlib file) or the pixel centres when it spans ``(ncols - 1)*dx``. Without a
    ``crs`` key this layout is taken as geographic WGS84 lon/lat degrees, like the matplotlib file.

  Optional keys in both layouts: ``crs`` (any string rasterio's ``CRS.from_user_input`` accepts,
  e.g. ``"EPSG:4326"``), ``nodata`` (value meaning "no data", mapped to NaN).

Projected CRSs must have metre linear units (checked with rasterio where it knows the units).
Geographic DEMs are handled in metres with `LocalFrame`, an equirectangular projection about a
reference point (see its docstring for the accuracy).
"""

from __future__ import annotations

import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["DemError", "Dem", "LocalFrame", "load_dem", "WGS84_A_M", "WGS84_F"]

WGS84_A_M = 6378137.0                 # semi-major axis [m]
WGS84_F = 1.0 / 298.257223563         # flattening [-]
_WGS84_E2 = WGS84_F * (2.0 - WGS84_F)  # first eccentricity squared [-]

# Points may lie this fraction of a pixel outside the pixel-centre extent (floating round-off of
# coordinates computed at the very edge); they are then evaluated on the edge.
_EDGE_TOLERANCE_PIXELS = 1e-9


class DemError(ValueError):
    """A DEM file or a DEM query is invalid. The message names the file and the offending value.

    For queries, `point_index` is the flat index of the first offending point (else None).
    """

    def __init__(self, message: str, point_index: int | None = None):
        super().__init__(message)
        self.point_index = point_index


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """WGS84 meridional and prime-vertical radii of curvature (R_M, R_N) in metres at `lat_deg`."""
    sin_phi = math.sin(math.radians(lat_deg))
    w2 = 1.0 - _WGS84_E2 * sin_phi * sin_phi
    r_m = WGS84_A_M * (1.0 - _WGS84_E2) / w2 ** 1.5
    r_n = WGS84_A_M / math.sqrt(w2)
    return r_m, r_n


@dataclass(frozen=True)
class LocalFrame:
    """Local metric frame (east, north in metres) about a reference point.

    Geographic (`geographic=True`): equirectangular projection tangent at (lon0, lat0)::

        east  = R_N(phi_0) cos(phi_0) (lam - lam_0)
        north = R_M(phi_0) (phi - phi_0)

    The map is affine, so straight lines in the frame are straight in lon/lat and the inverse is
    exact. Accuracy: the true local scales at latitude phi are R_N(phi) cos(phi) (east) and R_M(phi)
    (north), so a distance measured in the frame has relative error at most about
    |tan(phi_0)| * |phi - phi_0| (east) and 1.5 e^2 |sin(2 phi_0)| * |phi - phi_0| ~ 0.01 |phi - phi_0|
    (north), with |phi - phi_0| the largest latitude offset (radians) from the reference, plus a
    second-order (d / a)^2 term for the ellipsoid's curvature over the distance d. Over a path within
    +-1.5 km (north-south) of a reference at 36.6 N the bound is 1.7e-4, and for a straight line
    whose midpoint is the reference the first-order terms cancel (error ~1e-8); over the whole
    bundled Jacksboro DEM (+-0.143 deg about its centre) it is 1.9e-3. East-west lines at the
    reference latitude are exact (the parallel's arc length).

    Projected (`geographic=False`): coordinates are metres already, so the frame is the translation
    east = x - x_ref, north = y - y_ref about the reference point, held in lon0_deg, lat0_deg (the
    identity with the default reference (0, 0)).
    """

    geographic: bool
    lon0_deg: float = 0.0  # reference x: longitude (deg) if geographic, else easting (CRS metres)
    lat0_deg: float = 0.0  # reference y: latitude (deg) if geographic, else northing (CRS metres)

    def __post_init__(self) -> None:
        if self.geographic:
            if not (-90.0 < self.lat0_deg < 90.0 and math.isfinite(self.lon0_deg)):
                raise DemError(f"local frame reference ({self.lon0_deg}, {self.lat0_deg}) is not a "
                               "valid lon/lat (|lat| < 90 deg)")
            r_m, r_n = radii_of_curvature(self.lat0_deg)
            east_m_per_deg = math.radians(1.0) * r_n * math.cos(math.radians(self.lat0_deg))
            north_m_per_deg = math.radians(1.0) * r_m
        else:
            if not (math.isfinite(self.lon0_deg) and math.isfinite(self.lat0_deg)):
                raise DemError(f"local frame reference ({self.lon0_deg}, {self.lat0_deg}) is not finite")
            east_m_per_deg = north_m_per_deg = 1.0
        object.__setattr__(self, "_east_scale", east_m_per_deg)
        object.__setattr__(self, "_north_scale", north_m_per_deg)

    @property
    def scales(self) -> tuple[float, float]:
        """Metres per DEM coordinate unit along x and y (1, 1 for projected DEMs)."""
        return self._east_scale, self._north_scale

    def forward(self, x, y) -> tuple[np.ndarray, np.ndarray]:
        """DEM coordinates -> (east_m, north_m)."""
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        if not self.geographic:
            return x - self.lon0_deg, y - self.lat0_deg
        return (x - self.lon0_deg) * self._east_scale, (y - self.lat0_deg) * self._north_scale

    def inverse(self, east_m, north_m) -> tuple[np.ndarray, np.ndarray]:
        """(east_m, north_m) -> DEM coordinates."""
        east_m = np.asarray(east_m, dtype=float)
        north_m = np.asarray(north_m, dtype=float)
        if not self.geographic:
            return self.lon0_deg + east_m, self.lat0_deg + north_m
        return self.lon0_deg + east_m / self._east_scale, self.lat0_deg + north_m / self._north_scale


@dataclass(frozen=True, eq=False)
class Dem:
    """A loaded DEM. `elevation` is float64 metres (read-only), NaN where the file has no data.

    Elevations are taken as metres (the vertical unit is not converted). `source` names the file
    in messages. `crs` is the CRS as a string (None if the file has none); `geographic` is True
    for lon/lat degrees.

    Geotransform: pixel centre (x0, y0) of elevation[0, 0], signed steps (dx, dy) in CRS units.
    `vertical_datum` is the datum of the elevations once core/terrain/datum.py has resolved it ('' before,
    or when undeclared).
    """

    elevation: np.ndarray
    x0: float
    y0: float
    dx: float
    dy: float
    crs: str | None
    geographic: bool
    source: str
    vertical_datum: str = ""

    def __post_init__(self) -> None:
        z = np.array(self.elevation, dtype=np.float64)
        if z.ndim != 2 or z.shape[0] < 2 or z.shape[1] < 2:
            raise DemError(f"{self.source}: elevation grid must be 2-D with at least 2x2 points, "
                           f"got shape {z.shape}")
        for name in ("x0", "y0", "dx", "dy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise DemError(f"{self.source}: geotransform {name} must be finite, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.dx == 0.0 or self.dy == 0.0:
            raise DemError(f"{self.source}: grid steps must be non-zero, got dx={self.dx}, dy={self.dy}")
        z[~np.isfinite(z)] = np.nan
        z.setflags(write=False)
        object.__setattr__(self, "elevation", z)
        if self.geographic:
            xmin, xmax, ymin, ymax = self.extent
            if not (-90.0 <= ymin and ymax <= 90.0 and -360.0 <= xmin and xmax <= 360.0):
                raise DemError(f"{self.source}: geographic DEM extent lon [{xmin}, {xmax}], "
                               f"lat [{ymin}, {ymax}] is not valid lon/lat degrees")

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation.shape

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(xmin, xmax, ymin, ymax) of the pixel centres, the domain of `elevation_at`."""
        rows, cols = self.shape
        xs = (self.x0, self.x0 + (cols - 1) * self.dx)
        ys = (self.y0, self.y0 + (rows - 1) * self.dy)
        return min(xs), max(xs), min(ys), max(ys)

    def local_frame(self, ref_x: float | None = None, ref_y: float | None = None) -> LocalFrame:
        """Metric frame about (ref_x, ref_y) (default: the DEM centre); a translation if projected."""
        xmin, xmax, ymin, ymax = self.extent
        ref_x = 0.5 * (xmin + xmax) if ref_x is None else float(ref_x)
        ref_y = 0.5 * (ymin + ymax) if ref_y is None else float(ref_y)
        return LocalFrame(geographic=self.geographic, lon0_deg=ref_x, lat0_deg=ref_y)

    def _describe_extent(self) -> str:
        xmin, xmax, ymin, ymax = self.extent
        return f"x in [{xmin:.10g}, {xmax:.10g}], y in [{ymin:.10g}, {ymax:.10g}] ({self.crs or 'no CRS'})"

    def elevation_at(self, x, y) -> np.ndarray:
        """Bilinear interpolation of the elevation at DEM coordinates (x, y), vectorised.

        Returns an array of the broadcast shape of x and y. Raises DemError naming the first point
        that lies outside the pixel-centre extent or whose interpolation touches a nodata cell.
        """
        x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
        shape = x.shape
        x = x.ravel()
        y = y.ravel()
        rows, cols = self.shape
        s = (x - self.x0) / self.dx
        r = (y - self.y0) / self.dy
        outside = ~((s >= -_EDGE_TOLERANCE_PIXELS) & (s <= cols - 1 + _EDGE_TOLERANCE_PIXELS)
                    & (r >= -_EDGE_TOLERANCE_PIXELS) & (r <= rows - 1 + _EDGE_TOLERANCE_PIXELS))
        if outside.any():
            k = int(np.argmax(outside))
            raise DemError(f"{self.source}: point {k} at ({x[k]:.10g}, {y[k]:.10g}) lies outside the "
                           f"DEM extent {self._describe_extent()}", point_index=k)
        s = np.clip(s, 0.0, cols - 1)
        r = np.clip(r, 0.0, rows - 1)
        i = np.minimum(np.floor(r).astype(np.intp), rows - 2)
        j = np.minimum(np.floor(s).astype(np.intp), cols - 2)
        t = r - i
        u = s - j
        z = self.elevation
        total = np.zeros_like(t)
        for di, dj, weight in ((0, 0, (1 - t) * (1 - u)), (0, 1, (1 - t) * u),
                               (1, 0, t * (1 - u)), (1, 1, t * u)):
            # A corner with zero weight does not contribute, even if it holds no data.
            total += np.where(weight > 0.0, weight * z[i + di, j + dj], 0.0)
        bad = ~np.isfinite(total)
        if bad.any():
            k = int(np.argmax(bad))
            raise DemError(f"{self.source}: point {k} at ({x[k]:.10g}, {y[k]:.10g}) touches a nodata "
                           f"cell near row {int(i[k])}, column {int(j[k])}", point_index=k)
        return total.reshape(shape)


# ---------------------------------------------------------------------------------------- loading

def load_dem(path: str | os.PathLike) -> Dem:
    """Load a DEM from a GeoTIFF (.tif/.tiff), ESRI ASCII grid (.asc) or NumPy grid (.npz)."""
    path = Path(path)
    suffix = path.suffix.lower()
    loaders = {".tif": _load_geotiff, ".tiff": _load_geotiff, ".asc": _load_ascii_grid,
               ".npz": _load_npz}
    if suffix not in loaders:
        raise DemError(f"{path}: unsupported DEM file extension {path.suffix!r} "
                       f"(supported: {', '.join(sorted(loaders))})")
    if not path.exists():
        raise DemError(f"{path}: DEM file not found")
    if not path.is_file():
        raise DemError(f"{path}: DEM path is not a regular file")
    return loaders[suffix](path)


def _crs_info(crs, source: str) -> tuple[str | None, bool]:
    """(CRS string, geographic) from a rasterio CRS (or None); error if projected and not metres."""
    if crs is None:
        return None, False
    from rasterio.errors import CRSError

    name = crs.to_string() or crs.to_wkt()
    if crs.is_geographic:
        return name, True
    try:
        unit, factor = crs.linear_units_factor
    except CRSError:
        return name, False  # units unknown to rasterio: assumed metres (module docstring)
    if not math.isclose(factor, 1.0, rel_tol=1e-9):
        raise DemError(f"{source}: projected CRS {name} has linear units {unit!r} "
                       f"({factor} m); only metre CRSs are supported")
    return name, False


def _parse_crs(text: str, source: str):
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    try:
        return CRS.from_user_input(text)
    except (CRSError, ValueError, TypeError) as exc:
        raise DemError(f"{source}: cannot interpret CRS {text!r}: {exc}") from None


def _load_geotiff(path: Path) -> Dem:
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    try:
        with warnings.catch_warnings():
            # A missing geotransform is reported as a DemError below.
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            ds = rasterio.open(path)
        with ds:
            if ds.count < 1:
                raise DemError(f"{path}: GeoTIFF has no raster bands")
            band = ds.read(1, masked=True)
            transform = ds.transform
            crs = ds.crs
            scale = ds.scales[0] if ds.scales else 1.0
            offset = ds.offsets[0] if ds.offsets else 0.0
    except RasterioError as exc:
        raise DemError(f"{path}: cannot read GeoTIFF: {exc}") from None
    if transform.b != 0.0 or transform.d != 0.0:
        raise DemError(f"{path}: rotated/sheared geotransforms are not supported ({tuple(transform)[:6]})")
    if transform.is_identity:
        raise DemError(f"{path}: GeoTIFF has no geotransform")
    z = np.ma.filled(band.astype(np.float64), np.nan) * scale + offset
    crs_name, geographic = _crs_info(crs, str(path))
    return Dem(z, x0=transform.c + 0.5 * transform.a, y0=transform.f + 0.5 * transform.e,
               dx=transform.a, dy=transform.e, crs=crs_name, geographic=geographic,
               source=str(path))


_ASC_KEYS = ("ncols", "nrows", "xllcorner", "xllcenter", "yllcorner", "yllcenter", "cellsize",
             "nodata_value", "dx", "dy")


def _load_ascii_grid(path: Path) -> Dem:
    try:
        text = path.read_text(encoding="ascii", errors="strict")
    except (OSError, UnicodeDecodeError) as exc:
        raise DemError(f"{path}: cannot read ESRI ASCII grid: {exc}") from None
    lines = text.splitlines()
    header: dict[str, str] = {}
    n_header = 0
    for line in lines:
        parts = line.split()
        if not parts:
            n_header += 1
            continue
        if parts[0].lower() not in _ASC_KEYS:
            break
        if len(parts) != 2:
            raise DemError(f"{path}: malformed ESRI ASCII grid header line {line!r}")
        header[parts[0].lower()] = parts[1]
        n_header += 1

    def number(key: str, kind=float):
        try:
            value = kind(header[key])
        except KeyError:
            raise DemError(f"{path}: ESRI ASCII grid header lacks {key!r}") from None
        except ValueError:
            raise DemError(f"{path}: ESRI ASCII grid header {key} = {header[key]!r} is not a "
                           f"{kind.__name__}") from None
        if not math.isfinite(value):
            raise DemError(f"{path}: ESRI ASCII grid header {key} = {value!r} is not finite")
        return value

    ncols, nrows = number("ncols", int), number("nrows", int)
    if ncols < 2 or nrows < 2:
        raise DemError(f"{path}: ESRI ASCII grid must be at least 2x2, got ncols={ncols}, nrows={nrows}")
    if "cellsize" in header or "dx" not in header:
        step_x = step_y = number("cellsize")
    else:
        step_x, step_y = number("dx"), number("dy")
    if step_x <= 0 or step_y <= 0:
        raise DemError(f"{path}: ESRI ASCII grid cell size must be > 0, got {step_x}, {step_y}")
    if "xllcenter" in header:
        x0 = number("xllcenter")
    else:
        x0 = number("xllcorner") + 0.5 * step_x
    if "yllcenter" in header:
        y_south_centre = number("yllcenter")
    else:
        y_south_centre = number("yllcorner") + 0.5 * step_y
    try:
        values = np.array(" ".join(lines[n_header:]).split(), dtype=np.float64)
    except ValueError as exc:
        raise DemError(f"{path}: ESRI ASCII grid data is not numeric: {exc}") from None
    if values.size != nrows * ncols:
        raise DemError(f"{path}: ESRI ASCII grid holds {values.size} values, expected "
                       f"nrows*ncols = {nrows}*{ncols} = {nrows * ncols}")
    z = values.reshape(nrows, ncols)
    if "nodata_value" in header:
        z[z == number("nodata_value")] = np.nan
    crs_name, geographic = _read_prj(path.with_suffix(".prj"))
    return Dem(z, x0=x0, y0=y_south_centre + (nrows - 1) * step_y, dx=step_x, dy=-step_y,
               crs=crs_name, geographic=geographic, source=str(path))


def _read_prj(prj: Path) -> tuple[str | None, bool]:
    """CRS of an ESRI sidecar .prj: WKT, or the keyword form ('Projection GEOGRAPHIC', 'Units')."""
    if not prj.is_file():
        return None, False
    try:
        text = prj.read_text(errors="strict").strip()
    except (OSError, UnicodeDecodeError) as exc:
        raise DemError(f"{prj}: cannot read projection file: {exc}") from None
    if re.match(r"^\s*(PROJCS|GEOGCS|PROJCRS|GEOGCRS|GEODCRS|COMPD_CS|COMPOUNDCRS)\s*\[", text,
                re.IGNORECASE):
        return _crs_info(_parse_crs(text, str(prj)), str(prj))
    keywords = {}
    for line in text.splitlines():
        parts = line.split(None, 1)
        if len(parts) == 2:
            keywords[parts[0].lower()] = parts[1].strip()
    projection = keywords.get("projection", "").upper()
    if not projection:
        raise DemError(f"{prj}: projection file is neither WKT nor has a 'Projection' line")
    if projection == "GEOGRAPHIC":
        return "GEOGRAPHIC", True
    units = keywords.get("units", "METERS").upper()
    if units not in ("METERS", "METRES", "METER", "METRE", "M"):
        raise DemError(f"{prj}: projected grid units {units!r} are not metres")
    return projection, False


def _scalar(data, key: str, source: Path) -> float:
    try:
        value = float(np.asarray(data[key]).reshape(()))
    except (ValueError, TypeError):
        raise DemError(f"{source}: npz key {key!r} must be a numeric scalar, "
                       f"got {np.asarray(data[key])!r}") from None
    if not math.isfinite(value):
        raise DemError(f"{source}: npz key {key!r} must be finite, got {value!r}")
    return value


def _extent_origin(lo: float, hi: float, step: float, count: int, axis: str, source: Path) -> float:
    """Pixel-centre coordinate of the first cell from an extent that is edges or centres."""
    span = hi - lo
    if math.isclose(span, count * step, rel_tol=1e-6):
        return lo + 0.5 * step
    if math.isclose(span, (count - 1) * step, rel_tol=1e-6):
        return lo
    raise DemError(f"{source}: npz {axis} extent [{lo}, {hi}] (span {span}) matches neither "
                   f"{count} cells of d{axis}={step} (edges) nor {count - 1} steps (centres)")


def _load_npz(path: Path) -> Dem:
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = set(data.files)
            arrays = {k: data[k] for k in keys}
    except (OSError, ValueError, EOFError) as exc:
        raise DemError(f"{path}: cannot read npz file: {exc}") from None
    except Exception as exc:  # zipfile.BadZipFile and friends from a corrupt archive
        raise DemError(f"{path}: cannot read npz file: {type(exc).__name__}: {exc}") from None
    if "elevation" not in keys:
        raise DemError(f"{path}: npz file lacks the 'elevation' array (keys: {sorted(keys)})")
    z = np.asarray(arrays["elevation"])
    if z.ndim != 2 or not np.issubdtype(z.dtype, np.number):
        raise DemError(f"{path}: npz 'elevation' must be a numeric 2-D array, got {z.dtype} {z.shape}")
    z = z.astype(np.float64)
    if "nodata" in keys:
        z[z == _scalar(arrays, "nodata", path)] = np.nan
    crs_name, geographic = None, None
    if "crs" in keys:
        crs_text = str(np.asarray(arrays["crs"]).reshape(()))
        crs_name, geographic = _crs_info(_parse_crs(crs_text, str(path)), str(path))
    nrows, ncols = z.shape
    if {"x0", "y0", "dx", "dy"} <= keys:
        x0, y0 = _scalar(arrays, "x0", path), _scalar(arrays, "y0", path)
        dx, dy = _scalar(arrays, "dx", path), _scalar(arrays, "dy", path)
        geographic = bool(geographic)
    elif {"xmin", "xmax", "ymin", "ymax", "dx", "dy"} <= keys:
        dx, dy = abs(_scalar(arrays, "dx", path)), abs(_scalar(arrays, "dy", path))
        xmin, xmax = sorted((_scalar(arrays, "xmin", path), _scalar(arrays, "xmax", path)))
        ysouth, ynorth = sorted((_scalar(arrays, "ymin", path), _scalar(arrays, "ymax", path)))
        if dx == 0 or dy == 0:
            raise DemError(f"{path}: npz grid steps must be non-zero, got dx={dx}, dy={dy}")
        x0 = _extent_origin(xmin, xmax, dx, ncols, "x", path)
        y0 = -_extent_origin(-ynorth, -ysouth, dy, nrows, "y", path)  # row 0 is north
        dy = -dy
        if geographic is None:
            geographic, crs_name = True, "EPSG:4326"
    else:
        raise DemError(f"{path}: npz file needs keys x0, y0, dx, dy or xmin, xmax, ymin, ymax, dx, dy "
                       f"besides 'elevation' (has: {sorted(keys)})")
    return Dem(z, x0=x0, y0=y0, dx=dx, dy=dy, crs=crs_name, geographic=geographic, source=str(path))
