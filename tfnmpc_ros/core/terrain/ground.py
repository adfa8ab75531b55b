"""The true ground: what the vehicle flies over, when it is not the guidance's DEM (truth.ground_*).

A DEM is not the ground: its heights carry an absolute error of metres, correlated over hundreds of
metres, and it misses what is smaller than its cells or above the bare earth (canopy, hedges, berms). Every
simulator (the closed loop, the sim node, campaigns, surveys) flies over the true ground of this module, and
the run metrics measure clearance and sensor height against it; the guidance is given the DEM only.

Math names:
  z_dem(x, y)    the guidance's DEM (bilinear), x, y in its coordinates; (e, n) metres in the DEM's local
                 frame about its centre (dem.LocalFrame: fixed per DEM, so the ground does not depend on the
                 path flown over it)
  z_src(x, y)    the source of the ground: the DEM itself, or truth.ground_dem_file (a lidar DEM of the area)
  z(x, y)        the true ground:  z = z_src + b + f(e, n) + c(e, n)
  b              truth.ground_bias_m
  f              a Gaussian random field of RMS sigma and exponential covariance sigma^2 exp(-r / l)
                 (truth.ground_error_sigma_m, truth.ground_error_correlation_m): along any straight line a
                 first-order Gauss-Markov process of correlation length l. Drawn as M random Fourier features,
                 f(q) = sigma sqrt(2 / M) sum_m cos(k_m . q + phi_m), phi_m uniform on [0, 2 pi) and k_m from
                 the field's spectral density, the bivariate Cauchy law of scale 1 / l
                 (k = g / (l |w|), g ~ N(0, I_2), w ~ N(0, 1)); its mean square over the plane is sigma^2.
  c              patches (canopy, obstacles) the DEM misses: flat-topped discs of diameter D and height H
                 (truth.ground_patch_size_m, _height_m) whose centres are a Poisson process of density
                 lambda = -ln(1 - s) / (pi D^2 / 4), so that a share s (truth.ground_patch_share) of the area
                 is covered; drawn tile by tile on a fixed lattice of T = TILE_M squares, each tile from
                 its own seed (truth.ground_seed, tile indices), so any part of the plane has the same patches
  K_x, K_y       sub-cells per source cell: the true ground is held on the lattice of z_src's grid split into
                 K_x x K_y sub-cells of at most GRID_M (bilinear between its nodes). A bilinear surface is
                 bilinear on every sub-cell, so without f and c the lattice reproduces z_src exactly.

`TrueGround.around(points, margin_m)` rasterises the true ground over the box of `points` (DEM coordinates)
grown by `margin_m` into a core.terrain.dem.Dem in the DEM's CRS, so that fit, floor, path profile and
clearance work on it as on a DEM ("perfect knowledge" is the guidance given it as its DEM). With the ground
model off (`truth.ground_model` false) `ground_dem` returns the guidance's DEM itself: runs are unchanged bit
for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .dem import Dem, DemError, load_dem

__all__ = ["TrueGround", "GroundProfile", "ground_dem", "ground_for_fit", "ground_profiles", "true_ground", "GRID_M",
           "TILE_M", "FEATURES"]

GRID_M = 5.0          # largest sub-cell of the ground's lattice (m)
TILE_M = 500.0        # side of the patch lattice's tiles (m)
FEATURES = 512        # random Fourier features of the error field
MARGIN_M = 300.0      # the box of a path is grown by this (m): the floor corridor and the range beams' reach


def _rng(*key: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(k) for k in key]))


@dataclass(frozen=True)
class _Field:
    """f of the module docstring: wave vectors (M, 2) in 1/m, phases (M,), amplitude sigma sqrt(2 / M)."""

    k: np.ndarray
    phi: np.ndarray
    amplitude: float

    @classmethod
    def draw(cls, sigma_m: float, length_m: float, seed: int) -> "_Field":
        rng = _rng(seed, 1)
        g = rng.standard_normal((FEATURES, 2))
        w = np.abs(rng.standard_normal(FEATURES))
        k = g / (length_m * np.maximum(w, 1e-12))[:, None]
        return cls(k, rng.uniform(0.0, 2.0 * math.pi, FEATURES), sigma_m * math.sqrt(2.0 / FEATURES))

    def on_lattice(self, east: np.ndarray, north: np.ndarray) -> np.ndarray:
        """f on the tensor lattice north (R,) x east (C,) -> (R, C): cos(a + b) = Re(e^{ia} e^{ib}) splits each
        feature into a row and a column factor, so the lattice is one complex matrix product."""
        rows = np.exp(1j * (np.outer(north, self.k[:, 1]) + self.phi))   # (R, M)
        cols = np.exp(1j * np.outer(east, self.k[:, 0]))                  # (C, M)
        return self.amplitude * (rows @ cols.T).real


class TrueGround:
    """The true ground of `truth` (TruthParams) over the guidance's `dem` (module docstring)."""

    def __init__(self, dem: Dem, truth, source: Dem | None = None):
        self.dem, self.truth = dem, truth
        self.source = dem if source is None else source
        if (self.source.crs or "") != (dem.crs or "") or self.source.geographic != dem.geographic:
            raise DemError(f"{self.source.source}: truth.ground_dem_file must be in the CRS of the guidance's DEM "
                           f"({dem.crs or 'no CRS'}), got {self.source.crs or 'no CRS'}")
        self.frame = dem.local_frame()  # about the DEM's centre: fixed, whatever the path
        self.field = (_Field.draw(truth.ground_error_sigma_m, truth.ground_error_correlation_m, truth.ground_seed)
                      if truth.ground_error_sigma_m > 0 else None)
        self.patches = truth.ground_patch_height_m != 0.0 and truth.ground_patch_share > 0.0
        self._cache: dict = {}

    @property
    def smooth(self) -> bool:
        """No field and no patches: the ground is the source grid itself (plus the bias)."""
        return self.field is None and not self.patches

    def around(self, points, margin_m: float = MARGIN_M) -> Dem:
        """The true ground over the box of `points` ((K, 2) DEM coordinates) grown by margin_m, as a Dem."""
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        sx, sy = self.frame.scales
        box = (pts[:, 0].min() - margin_m / sx, pts[:, 0].max() + margin_m / sx,
               pts[:, 1].min() - margin_m / sy, pts[:, 1].max() + margin_m / sy)
        if self.smooth:
            return self._shifted_source()
        rows, cols = self._window(box)
        key = (rows, cols)
        if key not in self._cache:
            self._cache = {key: self._raster(rows, cols)}  # one box at a time: a new path replaces it
        return self._cache[key]

    def _shifted_source(self) -> Dem:
        src, b = self.source, self.truth.ground_bias_m
        if b == 0.0:
            return src
        return Dem(src.elevation + b, x0=src.x0, y0=src.y0, dx=src.dx, dy=src.dy, crs=src.crs,
                   geographic=src.geographic, source=f"{src.source} + ground model",
                   vertical_datum=src.vertical_datum)

    def _substeps(self) -> tuple[int, int]:
        sx, sy = self.frame.scales
        size = min(GRID_M, self.truth.ground_patch_size_m / 4.0) if self.patches else GRID_M
        return (max(1, math.ceil(abs(self.source.dx) * sx / size)),
                max(1, math.ceil(abs(self.source.dy) * sy / size)))

    def _window(self, box) -> tuple[tuple[int, int], tuple[int, int]]:
        """The source cells (row range, column range) covering the box, clipped to the source grid."""
        src = self.source
        nrows, ncols = src.shape
        xmin, xmax, ymin, ymax = box
        c = sorted(((xmin - src.x0) / src.dx, (xmax - src.x0) / src.dx))
        r = sorted(((ymin - src.y0) / src.dy, (ymax - src.y0) / src.dy))
        c0, c1 = max(0, math.floor(c[0])), min(ncols - 1, math.ceil(c[1]))
        r0, r1 = max(0, math.floor(r[0])), min(nrows - 1, math.ceil(r[1]))
        if c1 - c0 < 1 or r1 - r0 < 1:
            raise DemError(f"{src.source}: the true ground's box {box} lies outside the DEM")
        return (r0, r1), (c0, c1)

    def _raster(self, rows, cols) -> Dem:
        src = self.source
        kx, ky = self._substeps()
        (r0, r1), (c0, c1) = rows, cols
        jj = c0 + np.arange((c1 - c0) * kx + 1) / kx   # fractional source columns of the lattice
        ii = r0 + np.arange((r1 - r0) * ky + 1) / ky
        x = src.x0 + jj * src.dx
        y = src.y0 + ii * src.dy
        X, Y = np.meshgrid(x, y)
        z = src.elevation_at(X, Y) + self.truth.ground_bias_m
        east, north = self.frame.forward(X, Y)  # affine: east depends on x only, north on y only
        if self.field is not None:
            z = z + self.field.on_lattice(east[0], north[:, 0])
        if self.patches:
            z = z + self._patch_heights(east, north)
        return Dem(z, x0=float(x[0]), y0=float(y[0]), dx=src.dx / kx, dy=src.dy / ky, crs=src.crs,
                   geographic=src.geographic, source=f"{src.source} + ground model", vertical_datum=src.vertical_datum)

    def _patch_heights(self, east: np.ndarray, north: np.ndarray) -> np.ndarray:
        """c at the lattice nodes: H inside any patch's disc, else 0."""
        t = self.truth
        radius = 0.5 * t.ground_patch_size_m
        density = -math.log(1.0 - t.ground_patch_share) / (math.pi * radius * radius)
        inside = np.zeros(east.shape, dtype=bool)
        ti = range(math.floor((east.min() - radius) / TILE_M), math.floor((east.max() + radius) / TILE_M) + 1)
        tj = range(math.floor((north.min() - radius) / TILE_M), math.floor((north.max() + radius) / TILE_M) + 1)
        for a in ti:
            for b in tj:
                rng = _rng(t.ground_seed, 2, a + (1 << 20), b + (1 << 20))
                n = rng.poisson(density * TILE_M * TILE_M)
                for ce, cn in TILE_M * (np.array([a, b]) + rng.uniform(0.0, 1.0, (n, 2))):
                    near = (np.abs(east - ce) <= radius) & (np.abs(north - cn) <= radius)
                    if near.any():
                        inside |= near & ((east - ce) ** 2 + (north - cn) ** 2 <= radius * radius)
        return np.where(inside, t.ground_patch_height_m, 0.0)


@dataclass(frozen=True, eq=False)
class GroundProfile:
    """A ground Dem along a terrain.HorizontalPath: `at(p_x)` is its elevation under downrange p_x (held at
    the path's ends, as the terrain model)."""

    ground: Dem
    path: object

    def at(self, p_x) -> np.ndarray:
        p_x = np.clip(np.asarray(p_x, dtype=float), 0.0, self.path.length_m)
        pts = self.path.point_at(p_x)
        return self.ground.elevation_at(pts[..., 0], pts[..., 1])


def ground_profiles(dem: Dem, config, paths) -> list:
    """The ground along each terrain.HorizontalPath of `paths` (a survey's legs) from one TrueGround: the DEM's
    own profiles with the ground model off."""
    ground = true_ground(dem, config, config.base_dir)
    return [GroundProfile(dem if ground is None else ground.around(p.waypoints), p) for p in paths]


def true_ground(dem: Dem, config, base_dir: Path | None = None) -> TrueGround | None:
    """The TrueGround of config.truth over `dem` (the guidance's DEM, in the vehicle's datum), or None with
    the ground model off. truth.ground_dem_file is read and converted into the vehicle's datum like the DEM."""
    truth = config.truth
    if not truth.ground_model:
        return None
    source = None
    if truth.ground_dem_file:
        import dataclasses

        from .datum import dem_in_vehicle_datum

        tp = dataclasses.replace(config.terrain, dem_file=truth.ground_dem_file)
        source, _plan = dem_in_vehicle_datum(load_dem(tp.resolved_dem_file(base_dir)), tp)
    return TrueGround(dem, truth, source)


def ground_dem(dem: Dem, config, points, base_dir: Path | None = None) -> Dem:
    """The true ground around `points` (DEM coordinates) as a Dem; `dem` itself with the ground model off."""
    ground = true_ground(dem, config, base_dir)
    return dem if ground is None else ground.around(points)


def ground_for_fit(fit, config) -> GroundProfile:
    """The true ground along a terrain.TerrainFit's path (the DEM's own profile with the ground model off)."""
    return GroundProfile(ground_dem(fit.dem, config, fit.path.waypoints, config.base_dir), fit.path)
