"""Clearance floor: a conservative profile of the true DEM along the path (terrain safety).

The cosine series of section 2.2 smooths the terrain and misses ridge tops between its samples, so
the guidance is held off the ground by a floor taken from the DEM itself. The constraint of the
terrain-safe OCP is h_k >= h_floor(p_x,k) + h_min on every predicted state (transcription.py).

Math names:
  ds        floor spacing (m): sample i sits at downrange p_i = i ds, i = 0 .. K-1, p_{K-1} >= L
  w         lateral corridor half-width (m)
  F_i       floor value of sample i: the maximum of the bilinear DEM over the window
            [p_i - ds, p_i + ds] (clipped to [0, L]) along the path times [-w, w] across it
  delta     spacing of the points sampled in each window (m), <= ds / 4 and <= a quarter pixel
  G         upper bound of the DEM's gradient norm in the window (m/m), from the grid's cell slopes

Why it is conservative: between two samples, the linear interpolation of F_i and F_{i+1} is at least
min(F_i, F_{i+1}), and both windows cover the whole interval [p_i, p_{i+1}]. Each F_i is the largest
sampled elevation plus G delta / sqrt(2): every point of the window is within delta / sqrt(2) of a
sample point, so no point of the bilinear surface in the window lies above F_i. Beyond [0, L] the
floor is held at its end values, like the terrain reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .dem import Dem, DemError

__all__ = ["FloorProfile", "floor_profile", "floor_for_fit"]


@dataclass(frozen=True, eq=False)
class FloorProfile:
    """F_i at p_i = i * spacing_m (module docstring); `values` has K >= 2 entries."""

    spacing_m: float
    values: np.ndarray
    length_m: float
    corridor_m: float = 0.0

    def __post_init__(self) -> None:
        v = np.array(self.values, dtype=float).reshape(-1)
        if v.size < 2 or not np.all(np.isfinite(v)):
            raise ValueError(f"floor profile needs >= 2 finite values, got {v.size} "
                             f"({int(np.sum(~np.isfinite(v)))} not finite)")
        if not (math.isfinite(self.spacing_m) and self.spacing_m > 0):
            raise ValueError(f"floor spacing must be > 0 m, got {self.spacing_m!r}")
        if not (math.isfinite(self.length_m) and self.length_m > 0):
            raise ValueError(f"floor length must be > 0 m, got {self.length_m!r}")
        if (v.size - 1) * self.spacing_m < self.length_m - 1e-6 * self.spacing_m:
            raise ValueError(f"floor profile of {v.size} samples every {self.spacing_m} m does not cover "
                             f"the path length {self.length_m} m")
        v.setflags(write=False)
        object.__setattr__(self, "values", v)
        object.__setattr__(self, "spacing_m", float(self.spacing_m))
        object.__setattr__(self, "length_m", float(self.length_m))
        p_x = np.arange(v.size) * self.spacing_m  # made once: `at` runs several times per guidance tick
        p_x.setflags(write=False)
        object.__setattr__(self, "_p_x_m", p_x)

    @property
    def p_x_m(self) -> np.ndarray:
        return self._p_x_m

    def at(self, p_x) -> np.ndarray:
        """h_floor(p_x) [m], linear between samples, held beyond the ends (vectorised)."""
        return np.interp(np.asarray(p_x, dtype=float), self.p_x_m, self.values)

    def window(self, p_x: float, count: int) -> tuple[float, np.ndarray]:
        """(start_m, table) of `count` samples from just behind p_x, as the OCP takes them.

        Slots past the end repeat the last value, and the last slot holds the maximum of every sample
        from it to the end of the path, so a state predicted beyond the window still sees a floor no
        lower than the terrain it may reach.
        """
        i0 = int(min(max(math.floor(p_x / self.spacing_m) - 1, 0), self.values.size - 1))
        table = np.empty(count)
        part = self.values[i0:i0 + count]
        table[:part.size] = part
        table[part.size:] = self.values[-1]
        table[-1] = max(table[-1], float(np.max(self.values[i0 + count - 1:], initial=-np.inf)))
        return i0 * self.spacing_m, table


def _window_max(v: np.ndarray, half: int) -> np.ndarray:
    """Running maximum over v[i - half .. i + half], the ends held (scipy's maximum_filter1d with
    mode "nearest", without importing scipy.ndimage: 0.4 s of start-up)."""
    padded = np.pad(v, half, mode="edge")
    return np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1).max(axis=1)


def _cell_gradient_bound(dem: Dem, pixel_m: tuple[float, float]) -> np.ndarray:
    """Per-cell upper bound of |grad z| of the bilinear surface (m/m); shape (rows-1, cols-1)."""
    z = dem.elevation
    ex = np.abs(np.diff(z, axis=1)) / pixel_m[0]      # (rows, cols-1)
    ey = np.abs(np.diff(z, axis=0)) / pixel_m[1]      # (rows-1, cols)
    gx = np.fmax(ex[:-1, :], ex[1:, :])
    gy = np.fmax(ey[:, :-1], ey[:, 1:])
    return np.hypot(gx, gy)


def floor_profile(dem: Dem, path, spacing_m: float = 5.0, corridor_m: float = 10.0) -> FloorProfile:
    """The conservative floor of the module docstring along `path` (a terrain.HorizontalPath)."""
    if not (math.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"{dem.source}: floor spacing must be > 0 m, got {spacing_m!r}")
    if not (math.isfinite(corridor_m) and corridor_m >= 0):
        raise ValueError(f"{dem.source}: floor corridor half-width must be >= 0 m, got {corridor_m!r}")
    length = path.length_m
    sx, sy = path.frame.scales
    pixel_m = (abs(dem.dx) * sx, abs(dem.dy) * sy)
    delta = min(spacing_m / 4.0, min(pixel_m) / 4.0)
    # Stations along the path every <= delta, and offsets across it every <= delta out to +-w.
    n_along = int(math.ceil(length / delta)) + 1
    s = np.linspace(0.0, length, n_along)
    n_across = 1 if corridor_m == 0 else 2 * int(math.ceil(corridor_m / delta)) + 1
    offsets = np.linspace(-corridor_m, corridor_m, n_across)
    centre = path.point_at(s)                                         # (n_along, 2) DEM coordinates
    east, north = path.frame.forward(centre[:, 0], centre[:, 1])
    seg = np.clip(np.searchsorted(path.cumulative_m, s, side="right") - 1, 0, len(path.cumulative_m) - 2)
    tangent = path.vertices_m[seg + 1] - path.vertices_m[seg]
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    pe = east[:, None] + offsets[None, :] * normal[:, 0:1]
    pn = north[:, None] + offsets[None, :] * normal[:, 1:2]
    x, y = path.frame.inverse(pe, pn)
    # A corridor reaching past the DEM's edge is evaluated on the edge.
    xmin, xmax, ymin, ymax = dem.extent
    x, y = np.clip(x, xmin, xmax), np.clip(y, ymin, ymax)
    try:
        z = dem.elevation_at(x, y)                                    # (n_along, n_across)
    except DemError as exc:
        k = exc.point_index
        where = "" if k is None else f" at downrange {s[k // n_across]:.1f} m"
        raise DemError(f"{dem.source}: clearance floor{where}: {exc}") from exc
    rows, cols = dem.shape
    i = np.clip(np.floor((y - dem.y0) / dem.dy).astype(np.intp), 0, rows - 2)
    j = np.clip(np.floor((x - dem.x0) / dem.dx).astype(np.intp), 0, cols - 2)
    grad = _cell_gradient_bound(dem, pixel_m)[i, j]
    grad = np.where(np.isfinite(grad), grad, 0.0)
    station_max = z.max(axis=1)
    station_grad = grad.max(axis=1)
    # Window of +-ds along the path: +-half stations around each floor sample.
    half = int(math.ceil(spacing_m / (length / (n_along - 1))))
    win_max, win_grad = _window_max(station_max, half), _window_max(station_grad, half)
    step = length / (n_along - 1)
    across = 2 * corridor_m / (n_across - 1) if n_across > 1 else 0.0
    margin = win_grad * 0.5 * math.hypot(step, across)  # distance to the nearest sample point
    K = int(math.ceil(length / spacing_m - 1e-9)) + 1
    p_i = np.minimum(np.arange(K) * spacing_m, length)
    idx = np.rint(p_i / step).astype(np.intp)
    return FloorProfile(spacing_m=float(spacing_m), values=(win_max + margin)[idx], length_m=length,
                        corridor_m=float(corridor_m))


def floor_for_fit(fit, terrain_params) -> FloorProfile:
    """The floor along a terrain.TerrainFit's path with the terrain.floor_* settings of `terrain_params`."""
    return floor_profile(fit.dem, fit.path, terrain_params.floor_spacing_m, terrain_params.floor_corridor_m)
