"""Coverage of a survey area by valid sensor data: the validity rule, the raster, the gaps.

Names (metres; the survey's local ENU frame of core/mission/survey.py unless said):
  h_c          the commanded clearance: the sensor's design height above the ground
  z_g          the sensor's height above the ground the survey is judged against (`SensorTrack
               .height_above_ground_m`): the one input the validity rule reads for the height. Today
               z_g = h - h_DEM, the altitude above the true DEM under the vehicle; a survey judged
               against another ground (a surveyed ground truth, a range sensor) passes that instead.
  e = z_g - h_c the sensor's height error
  theta'       the pitch offset from the held attitude (rad; 0 for a model without attitude: its
               sensor is taken to face the ground)
  S            the swath (survey.swath_m); a sample covers the ground within S / 2 across its track

The rule (`SensorRule`): a sample is valid when |e| <= tolerance and |theta'| <= pitch band. Along the
track a tick interval is valid when both its ends are (as the report's within-band shares count), and
it sees the ground from its start to its end along the track and S / 2 either side.

The raster (`coverage_raster`): a grid in the DEM's CRS, cells of about cell_m (S / 4 by default) in
both directions (in degrees for a geographic DEM: cell_m over the local metres per degree at the area's
centre). A cell counts as seen by a pass (a leg) when its centre is: the centre's distance along the
leg's line falls on the track and its distance across the track (from the track, interpolated at that
point) is within S / 2. Per cell:
  valid        1 when some pass saw it in a valid interval
  error        e of the pass that counts: the valid one with the smallest |e|, or, when none is valid,
               the one with the smallest |e| (NaN: never seen); interpolated along the track
  passes       how many passes saw it, valid or not
  in_area      1 when the centre lies in the area
The covered share is the share of the in-area cells that are valid; the uncovered area is the count
of in-area cells not valid times the cell's area (so it is exact to one cell). Legs are straight
lines (the survey's); a track is measured against the line from its first to its last sample.

The gaps (`gap_polygons`): the in-area cells not valid, as polygons: the union of their squares grown
by half a cell (so that a gap along the area's edge reaches it), cut to the area, holes filled (a
re-fly covers them whole).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..terrain.dem import Dem, LocalFrame

CELLS_PER_SWATH = 4.0
BANDS = ("valid", "height_error_m", "passes", "in_area")  # the GeoTIFF's bands, in order


@dataclass(frozen=True)
class SensorRule:
    """When the sensor's data count (module docstring)."""

    clearance_m: float        # h_c
    tolerance_m: float        # |e| <= tolerance_m
    pitch_band_rad: float     # |theta'| <= pitch_band_rad
    swath_m: float

    @classmethod
    def of(cls, survey) -> "SensorRule":
        return cls(survey.clearance_m, survey.height_tolerance_m, math.radians(survey.pitch_band_deg), survey.swath_m)

    def valid(self, height_above_ground_m, pitch_offset_rad) -> np.ndarray:
        e = np.asarray(height_above_ground_m, dtype=float) - self.clearance_m
        pitch = np.abs(np.asarray(pitch_offset_rad, dtype=float))
        return (np.abs(e) <= self.tolerance_m) & (pitch <= self.pitch_band_rad)

    def interval_valid(self, height_above_ground_m, pitch_offset_rad) -> np.ndarray:
        """(K - 1,): each tick interval valid at both its ends."""
        v = self.valid(height_above_ground_m, pitch_offset_rad)
        return v[:-1] & v[1:]

    def out_of_tolerance_m(self, along_m, height_above_ground_m, pitch_offset_rad, start_m: float,
                           end_m: float) -> float:
        """Length of [start_m, end_m] (along the track) flown in intervals that are not valid."""
        s = np.asarray(along_m, dtype=float)
        w = np.maximum(np.clip(s[1:], start_m, end_m) - np.clip(s[:-1], start_m, end_m), 0.0)
        return float(np.sum(w * ~self.interval_valid(height_above_ground_m, pitch_offset_rad)))


@dataclass(frozen=True)
class SensorTrack:
    """What the sensor saw along one leg: samples at the ticks."""

    leg: int                        # the leg's number (from 1, as in the reports)
    east_north_m: np.ndarray        # (K, 2) the vehicle's position, local ENU frame
    height_above_ground_m: np.ndarray  # (K,) z_g: above the ground the survey is judged against
    pitch_offset_rad: np.ndarray    # (K,) theta'


@dataclass(frozen=True)
class CoverageGrid:
    """A north-up grid in the DEM's CRS: cell (i, j) has its centre at (x0 + (j + 0.5) dx, y0 - (i + 0.5) dy)."""

    x0: float           # west edge (DEM coordinates)
    y0: float           # north edge
    dx: float           # cell width (DEM units), > 0
    dy: float           # cell height (DEM units), > 0
    shape: tuple        # (rows, cols)
    crs: str | None     # the DEM's horizontal CRS (WKT), None if it has none
    frame: LocalFrame = field(repr=False)
    cell_area_m2: float = 0.0

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) of every cell centre, DEM coordinates, arrays of `shape`."""
        rows, cols = self.shape
        return np.meshgrid(self.x0 + (np.arange(cols) + 0.5) * self.dx, self.y0 - (np.arange(rows) + 0.5) * self.dy)

    def centres_en(self) -> np.ndarray:
        x, y = self.centres()
        e, n = self.frame.forward(x, y)
        return np.stack([e, n], axis=-1)

    @property
    def transform(self):
        from affine import Affine  # rasterio's

        return Affine(self.dx, 0.0, self.x0, 0.0, -self.dy, self.y0)


def area_grid(dem: Dem, frame: LocalFrame, rings_dem, cell_m: float, margin_m: float) -> CoverageGrid:
    """The grid over the area's rings (DEM coordinates) and margin_m around them, cells of about cell_m."""
    from .area_file import dem_crs

    ex, ny = frame.scales
    pts = np.vstack([np.asarray(r, dtype=float) for r in rings_dem])
    dx, dy = cell_m / ex, cell_m / ny
    x0, x1 = pts[:, 0].min() - margin_m / ex, pts[:, 0].max() + margin_m / ex
    y0, y1 = pts[:, 1].min() - margin_m / ny, pts[:, 1].max() + margin_m / ny
    cols, rows = max(1, int(math.ceil((x1 - x0) / dx))), max(1, int(math.ceil((y1 - y0) / dy)))
    crs = dem_crs(dem)
    return CoverageGrid(float(x0), float(y1), float(dx), float(dy), (rows, cols),
                        None if crs is None else crs.to_wkt(), frame, float(dx * ex * dy * ny))


@dataclass
class CoverageMaps:
    """The raster's layers (module docstring), arrays of the grid's shape."""

    valid: np.ndarray
    error_m: np.ndarray
    passes: np.ndarray
    in_area: np.ndarray

    @property
    def covered_share(self) -> float:
        inside = int(np.sum(self.in_area))
        return float(np.sum(self.valid & self.in_area) / inside) if inside else math.nan

    def uncovered_cells(self) -> int:
        return int(np.sum(self.in_area & ~self.valid))


def in_area_mask(grid: CoverageGrid, rings_en) -> np.ndarray:
    import shapely

    from .swath import area_polygon_en

    c = grid.centres_en()
    return shapely.contains_xy(area_polygon_en(rings_en), c[..., 0], c[..., 1])


def _pass(track: SensorTrack, rule: SensorRule, cells_en: np.ndarray):
    """(seen, valid, error) of every cell for one pass (module docstring)."""
    P = np.asarray(track.east_north_m, dtype=float)
    seen = np.zeros(cells_en.shape[:-1], dtype=bool)
    if len(P) < 2:
        return seen, seen.copy(), np.full(seen.shape, np.nan)
    d = P[-1] - P[0]
    t = d / max(float(np.hypot(*d)), 1e-9)
    nrm = np.array([-t[1], t[0]])
    s_ticks = np.maximum.accumulate((P - P[0]) @ t)
    c_ticks = (P - P[0]) @ nrm
    rel = cells_en - P[0]
    s, c = rel @ t, rel @ nrm
    on = (s >= s_ticks[0]) & (s <= s_ticks[-1])
    seen[on] = np.abs(c[on] - np.interp(s[on], s_ticks, c_ticks)) <= 0.5 * rule.swath_m
    j = np.clip(np.searchsorted(s_ticks, s[seen], side="right") - 1, 0, len(P) - 2)
    ok = rule.interval_valid(track.height_above_ground_m, track.pitch_offset_rad)
    valid = np.zeros_like(seen)
    valid[seen] = ok[j]
    error = np.full(seen.shape, np.nan)
    e = np.asarray(track.height_above_ground_m, dtype=float) - rule.clearance_m
    error[seen] = np.interp(s[seen], s_ticks, e)
    return seen, valid, error


def coverage_raster(grid: CoverageGrid, tracks, rule: SensorRule, rings_en) -> CoverageMaps:
    """The coverage of the area by `tracks` (SensorTrack per pass) on `grid` (module docstring)."""
    cells = grid.centres_en()
    valid = np.zeros(grid.shape, dtype=bool)
    passes = np.zeros(grid.shape, dtype=np.int32)
    error = np.full(grid.shape, np.nan)
    score = np.full(grid.shape, np.inf)
    for track in tracks:
        seen, ok, err = _pass(track, rule, cells)
        passes += seen
        valid |= ok
        # a valid pass always beats one that is not; then the smaller |e|
        s = np.where(seen, np.abs(np.nan_to_num(err, nan=1e9)) + np.where(ok, 0.0, 1e12), np.inf)
        better = s < score
        score[better], error[better] = s[better], err[better]
    return CoverageMaps(valid, error, passes, in_area_mask(grid, rings_en))


def gap_polygons(grid: CoverageGrid, maps: CoverageMaps, rings_en) -> list:
    """The in-area cells not covered as shapely polygons in the local frame (module docstring), largest first."""
    import rasterio.features
    import shapely

    from .swath import area_polygon_en

    mask = (maps.in_area & ~maps.valid).astype(np.uint8)
    if not mask.any():
        return []
    area = area_polygon_en(rings_en)
    half = 0.5 * math.sqrt(grid.cell_area_m2)
    cells = []
    for geom, _value in rasterio.features.shapes(mask, mask=mask.astype(bool), transform=grid.transform,
                                                 connectivity=4):
        ring = np.asarray(geom["coordinates"][0], dtype=float)
        e, n = grid.frame.forward(ring[:, 0], ring[:, 1])
        cells.append(shapely.Polygon(np.column_stack([e, n])).buffer(half, join_style="mitre"))
    cut = shapely.union_all(cells).intersection(area)
    # cell corners leave collinear and near-coincident vertices: simplified at 1 cm, far below a cell
    out = [shapely.Polygon(p.exterior).simplify(0.01, preserve_topology=True) for p in getattr(cut, "geoms", [cut])
           if p.geom_type == "Polygon" and p.area > 0]
    return sorted(out, key=lambda p: -p.area)


def write_geotiff(path, grid: CoverageGrid, maps: CoverageMaps, tags: dict | None = None):
    """The raster as a 4-band float32 GeoTIFF (BANDS; NaN nodata) in the DEM's CRS."""
    import rasterio

    rows, cols = grid.shape
    data = np.stack([maps.valid.astype(np.float32), maps.error_m.astype(np.float32),
                     maps.passes.astype(np.float32), maps.in_area.astype(np.float32)])
    profile = dict(driver="GTiff", width=cols, height=rows, count=len(BANDS), dtype="float32", nodata=np.nan,
                   transform=grid.transform, compress="deflate")
    if grid.crs is not None:
        profile["crs"] = rasterio.crs.CRS.from_wkt(grid.crs)
    with rasterio.open(path, "w", **profile) as ds:
        ds.write(data)
        for i, name in enumerate(BANDS, 1):
            ds.set_band_description(i, name)
        ds.update_tags(**{k: str(v) for k, v in (tags or {}).items()})
    return path


def read_geotiff(path, frame: LocalFrame) -> tuple[CoverageGrid, CoverageMaps]:
    """A raster written by `write_geotiff` (e.g. a parent survey's, to add a re-fly to it)."""
    import rasterio

    with rasterio.open(path) as ds:
        data = ds.read()
        tr, crs = ds.transform, ds.crs
        names = tuple(ds.descriptions)
    if names != BANDS:
        raise ValueError(f"{path}: not a coverage raster (bands {names}, expected {BANDS})")
    ex, ny = frame.scales
    grid = CoverageGrid(float(tr.c), float(tr.f), float(tr.a), float(-tr.e), data.shape[1:],
                        None if crs is None else crs.to_wkt(), frame, float(tr.a * ex * -tr.e * ny))
    error = data[1].astype(float)
    return grid, CoverageMaps(data[0] > 0.5, error, np.nan_to_num(data[2]).astype(np.int32), data[3] > 0.5)


def merge(base: CoverageMaps, more: CoverageMaps) -> CoverageMaps:
    """`base` with the passes of `more` (same grid) added: a cell valid in either is valid."""
    take = more.valid & ~base.valid | (np.isnan(base.error_m) & ~np.isnan(more.error_m))
    return CoverageMaps(base.valid | more.valid, np.where(take, more.error_m, base.error_m),
                        base.passes + more.passes, base.in_area)
