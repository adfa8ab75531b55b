"""Cosine-series terrain model along a horizontal path (paper section 2.2).

Math names used in this module (the paper's):

* ``p_x``   -- downrange: arclength along the horizontal path from its start [m].
* ``L``     -- length of the path [m].
* ``p_hat`` -- normalised downrange p_x / L (equation 9).
* ``h_t``   -- terrain elevation [m]; ``h_t,i`` the DEM elevation at the i-th sample.
* ``M``     -- number of samples, uniformly spaced in arclength: p_x,i = (i - 1) L / (M - 1),
  i = 1..M, so the first sample is at 0 and the last at L.
* ``n``     -- order of the cosine series (n + 1 coefficients).
* ``c``     -- coefficient vector [c_0 .. c_n] of equation (10); ``k`` = 0..n its index.
* ``X``     -- M x (n + 1) design matrix of equation (11), X[i, k] = cos(k pi p_hat_i).
* ``y``     -- vector of sampled elevations [h_t,1 .. h_t,M].

The path is a polyline of waypoints in the DEM's coordinates. Its arclength is measured in metres
in the DEM's local metric frame (`tfnmpc_ros.core.terrain.dem.LocalFrame`, about the centre of the
waypoints' bounding box; the identity for projected DEMs), in which the segments are straight.

What h_t means beyond the path: the model is only fitted on 0 <= p_hat <= 1. The cosine series is
even and 2-periodic in p_hat, so evaluating it outside would mirror the terrain back. Instead, the
elevation is *held at the end value*: h_t(p_x) = series(clamp(p_x / L, 0, 1)), and the slope is 0
there. A vehicle flying past the end of the path therefore sees flat terrain at h_t(L).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from .dem import Dem, DemError, LocalFrame, load_dem
from .series import cosine_series

__all__ = ["TerrainError", "HorizontalPath", "TerrainModel", "TerrainFit", "fit_terrain",
           "fit_from_params", "load_terrain_dem", "dem_elevation_along", "design_matrix"]

LOGGER = logging.getLogger("tfnmpc_ros.terrain")

# Consecutive waypoints closer than this (in the metric frame) are duplicates and are dropped.
_DUPLICATE_WAYPOINT_M = 1e-9
# Downrange values this far outside [0, L] (round-off) are accepted by HorizontalPath.point_at.
_ARCLENGTH_TOLERANCE_M = 1e-6


class TerrainError(ValueError):
    """The terrain path, fit settings or model are invalid. The message names the value/file."""


def _waypoint_array(waypoints, source: str) -> np.ndarray:
    """(K, 2) float array of finite waypoints (a flat x0, y0, x1, y1, ... list is accepted)."""
    points = np.array(waypoints, dtype=float)
    if points.ndim == 1 and points.size % 2 == 0:
        points = points.reshape(-1, 2)
    if points.ndim != 2 or points.shape[1] != 2 or points.shape[0] < 2:
        raise TerrainError(f"{source}: waypoints must be at least two (x, y) pairs, got "
                           f"shape {np.shape(waypoints)}")
    if not np.all(np.isfinite(points)):
        raise TerrainError(f"{source}: waypoints must be finite, got {points.tolist()}")
    return points


@dataclass(frozen=True, eq=False)
class HorizontalPath:
    """Polyline through `waypoints` (K, 2) in DEM coordinates, measured in metres in `frame`."""

    waypoints: np.ndarray
    frame: LocalFrame
    source: str = "terrain path"
    vertices_m: np.ndarray = field(init=False, repr=False)
    cumulative_m: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        points = _waypoint_array(self.waypoints, self.source)
        east, north = self.frame.forward(points[:, 0], points[:, 1])
        metric = np.column_stack([east, north])
        keep = np.ones(len(points), dtype=bool)
        keep[1:] = np.linalg.norm(np.diff(metric, axis=0), axis=1) > _DUPLICATE_WAYPOINT_M
        points, metric = points[keep], metric[keep]
        if len(points) < 2:
            raise TerrainError(f"{self.source}: path has zero length (all waypoints coincide at "
                               f"{points[0].tolist()})")
        cumulative = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(metric, axis=0), axis=1))])
        for name, value in (("waypoints", points), ("vertices_m", metric), ("cumulative_m", cumulative)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def on_dem(cls, dem: Dem, waypoints) -> "HorizontalPath":
        """Path over `dem`, metric frame centred on the waypoints' bounding box; checks the extent.

        Every waypoint must lie inside the DEM's pixel-centre extent; the frame's maps are affine,
        so the whole polyline then lies inside as well.
        """
        points = _waypoint_array(waypoints, dem.source)
        xmin, xmax, ymin, ymax = dem.extent
        for k, (x, y) in enumerate(points):
            if not (xmin <= x <= xmax and ymin <= y <= ymax):
                raise TerrainError(
                    f"{dem.source}: path leaves the DEM: waypoint {k} ({x:.10g}, {y:.10g}) is outside "
                    f"the extent x in [{xmin:.10g}, {xmax:.10g}], y in [{ymin:.10g}, {ymax:.10g}]")
        lo, hi = points.min(axis=0), points.max(axis=0)
        frame = dem.local_frame(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]))
        return cls(points, frame, source=dem.source)

    @property
    def length_m(self) -> float:
        """L, the path length in metres."""
        return float(self.cumulative_m[-1])

    def point_at(self, p_x) -> np.ndarray:
        """DEM coordinates (..., 2) of the points at downrange p_x [m] (vectorised), 0 <= p_x <= L."""
        p_x = np.asarray(p_x, dtype=float)
        length = self.length_m
        bad = ~((p_x >= -_ARCLENGTH_TOLERANCE_M) & (p_x <= length + _ARCLENGTH_TOLERANCE_M))
        if np.any(bad):
            value = float(p_x[bad].ravel()[0])
            raise TerrainError(f"{self.source}: downrange {value!r} m is outside the path [0, {length}] m")
        s = np.clip(p_x, 0.0, length)
        seg = np.clip(np.searchsorted(self.cumulative_m, s, side="right") - 1, 0, len(self.cumulative_m) - 2)
        start, end = self.cumulative_m[seg], self.cumulative_m[seg + 1]
        w = ((s - start) / (end - start))[..., None]
        metric = (1.0 - w) * self.vertices_m[seg] + w * self.vertices_m[seg + 1]
        x, y = self.frame.inverse(metric[..., 0], metric[..., 1])
        return np.stack([x, y], axis=-1)

    def sample_downrange(self, count: int) -> np.ndarray:
        """`count` downrange values uniformly spaced in arclength, first 0, last L."""
        if count < 2:
            raise TerrainError(f"{self.source}: need at least 2 samples along the path, got {count}")
        p_x = np.linspace(0.0, self.length_m, count)
        p_x[-1] = self.length_m
        return p_x


def design_matrix(p_hat, order: int) -> np.ndarray:
    """X of equation (11) for normalised downrange p_hat (M,) and order n: shape (M, n + 1)."""
    p_hat = np.asarray(p_hat, dtype=float).reshape(-1)
    # eq (11)
    return np.cos(np.outer(p_hat, math.pi * np.arange(order + 1)))


@dataclass(frozen=True, eq=False)
class TerrainModel:
    """h_t(p_x) of equation (10) with coefficients c over a path of length L = `length_m`."""

    length_m: float
    coefficients: np.ndarray

    def __post_init__(self) -> None:
        c = np.array(self.coefficients, dtype=float).reshape(-1)
        if c.size < 1 or not np.all(np.isfinite(c)):
            raise TerrainError(f"terrain model coefficients must be a non-empty finite vector, got {c.tolist()}")
        length = float(self.length_m)
        if not (math.isfinite(length) and length > 0):
            raise TerrainError(f"terrain model length_m must be finite and > 0, got {self.length_m!r}")
        c.setflags(write=False)
        object.__setattr__(self, "coefficients", c)
        object.__setattr__(self, "length_m", length)

    @property
    def order(self) -> int:
        """n: the series has n + 1 coefficients."""
        return self.coefficients.size - 1

    def p_hat(self, p_x) -> np.ndarray:
        """Normalised downrange clamped to [0, 1] (elevation held at the ends, module docstring)."""
        return np.clip(np.asarray(p_x, dtype=float) / self.length_m, 0.0, 1.0)

    def h_t(self, p_x) -> np.ndarray:
        """Terrain elevation [m] at downrange p_x [m], vectorised."""
        p_hat = self.p_hat(p_x)
        return np.asarray(cosine_series(p_hat, self.coefficients, np.cos), dtype=float)

    def slope(self, p_x) -> np.ndarray:
        """dh_t/dp_x [m/m] at p_x; 0 beyond the path where the elevation is held."""
        p_x = np.asarray(p_x, dtype=float)
        p_hat = self.p_hat(p_x)
        k_pi = math.pi * np.arange(self.coefficients.size)
        dh_dp_hat = -(np.sin(p_hat[..., None] * k_pi) * (k_pi * self.coefficients)).sum(axis=-1)
        inside = (p_x >= 0.0) & (p_x <= self.length_m)
        return np.where(inside, dh_dp_hat / self.length_m, 0.0)

    def to_dict(self) -> dict[str, Any]:
        return {"length_m": self.length_m, "coefficients": [float(v) for v in self.coefficients]}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> "TerrainModel":
        try:
            return cls(length_m=float(data["length_m"]),
                       coefficients=np.asarray(data["coefficients"], dtype=float))
        except KeyError as exc:
            raise TerrainError(f"terrain model dict lacks key {exc.args[0]!r} (has {sorted(data)})") from None
        except (TypeError, ValueError) as exc:
            if isinstance(exc, TerrainError):
                raise
            raise TerrainError(f"terrain model dict is malformed: {exc}") from None


@dataclass(frozen=True, eq=False)
class TerrainFit:
    """Result of `fit_terrain`: the model, its samples and a dense check against the DEM."""

    model: TerrainModel
    path: HorizontalPath
    dem: Dem = field(repr=False)
    sample_p_x_m: np.ndarray          # (M,) downrange of the samples
    sample_h_t_m: np.ndarray          # (M,) bilinear DEM elevation at the samples (y)
    residuals_m: np.ndarray           # (M,) model - sample at the samples
    rank: int                         # numerical rank of X
    num_columns: int                  # n + 1
    check_spacing_m: float            # requested dense-check spacing bound
    dense_p_x_m: np.ndarray           # dense downrange, spacing <= check_spacing_m
    dense_dem_m: np.ndarray           # DEM elevation at dense_p_x_m
    dense_model_m: np.ndarray         # model elevation at dense_p_x_m
    rms_error_m: float                # RMS of model - DEM on the dense points
    max_error_m: float                # max |model - DEM| on the dense points

    @property
    def dense_spacing_m(self) -> float:
        return float(self.dense_p_x_m[1] - self.dense_p_x_m[0])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (output of `tfnmpc fit`)."""
        return {
            "dem_file": self.dem.source,
            "crs": self.dem.crs,
            "vertical_datum": self.dem.vertical_datum or "undeclared",
            "waypoints": [[float(x), float(y)] for x, y in self.path.waypoints],
            "length_m": self.model.length_m,
            "num_samples": int(self.sample_p_x_m.size),
            "order": self.model.order,
            "coefficients": [float(v) for v in self.model.coefficients],
            "samples": {"p_x_m": [float(v) for v in self.sample_p_x_m],
                        "h_t_m": [float(v) for v in self.sample_h_t_m]},
            "residuals_m": [float(v) for v in self.residuals_m],
            "rank": int(self.rank),
            "num_columns": int(self.num_columns),
            "rank_note": rank_note(int(self.rank), int(self.sample_p_x_m.size), self.model.order),
            "dense_check": {"spacing_m": self.dense_spacing_m, "num_points": int(self.dense_p_x_m.size),
                            "rms_error_m": self.rms_error_m, "max_error_m": self.max_error_m},
        }


def _elevation_along(dem: Dem, path: HorizontalPath, p_x: np.ndarray, what: str) -> np.ndarray:
    points = path.point_at(p_x)
    try:
        return dem.elevation_at(points[..., 0], points[..., 1])
    except DemError as exc:
        k = exc.point_index
        where = "" if k is None else f" at downrange {np.ravel(p_x)[k]:.6g} m"
        raise TerrainError(f"{dem.source}: {what}{where}: {exc}") from exc


def _check_int(value, name: str, minimum: int, source: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TerrainError(f"{source}: {name} must be an integer, got {value!r}")
    if value < minimum:
        raise TerrainError(f"{source}: {name} must be >= {minimum}, got {value}")
    return int(value)


def rank_note(rank: int, num_samples: int, order: int) -> str:
    """Why the fit's design matrix X (M rows, n + 1 columns) has rank < n + 1, and what the fit does then
    ('' at full rank)."""
    columns = order + 1
    if rank >= columns:
        return ""
    if rank == num_samples:
        return (f"terrain design matrix X has rank {rank} < {columns} columns: M = {num_samples} samples for "
                f"n + 1 = {columns} coefficients (order n = {order}) under-determine the fit, so it interpolates the "
                "samples with the minimum-norm coefficients (the paper's M = n = 31 does this; M > n gives a "
                "least-squares fit of full rank)")
    return (f"terrain design matrix X has rank {rank} < {columns} columns with M = {num_samples} samples, order "
            f"n = {order}: samples coincide or the series' columns repeat on them; the minimum-norm least-squares "
            "coefficients are used")


# (rank, M, n) already warned about: each kind of rank deficiency is said once per process (a survey fits
# many legs with one M and n), with what it means (rank_note).
_RANK_WARNED: set = set()


def _warn_rank_once(source: str, rank: int, num_samples: int, order: int) -> None:
    key = (rank, num_samples, order)
    if key not in _RANK_WARNED:
        _RANK_WARNED.add(key)
        LOGGER.warning("%s: %s (said once per process)", source, rank_note(rank, num_samples, order))


def fit_terrain(dem: Dem, waypoints, num_samples: int, order: int,
                check_spacing_m: float = 5.0) -> TerrainFit:
    """Fit the cosine series of order n = `order` to M = `num_samples` DEM samples along the path.

    Samples are taken uniformly in arclength with bilinear interpolation; the least-squares problem
    is solved by SVD (minimum-norm solution if X is rank deficient, with a warning).
    """
    num_samples = _check_int(num_samples, "num_samples (M)", 2, dem.source)
    order = _check_int(order, "order (n)", 0, dem.source)
    if not (isinstance(check_spacing_m, (int, float)) and math.isfinite(check_spacing_m)
            and check_spacing_m > 0):
        raise TerrainError(f"{dem.source}: check_spacing_m must be finite and > 0, got {check_spacing_m!r}")
    path = HorizontalPath.on_dem(dem, waypoints)
    length = path.length_m

    p_x = path.sample_downrange(num_samples)
    y = _elevation_along(dem, path, p_x, "terrain sample")
    # eq (9)
    p_hat = p_x / length
    X = design_matrix(p_hat, order)

    # Minimise ||y - X c||^2 by SVD (numpy.linalg.lstsq). The closed form of paper equation (13),
    # c = (X^T X)^-1 X^T y, is deliberately not used: forming X^T X squares the condition number, and
    # for the paper's M = n + 1 = 31 + 1 the matrix X^T X is singular (cos(29 pi p_hat) and
    # cos(31 pi p_hat) coincide on p_hat = i/30), so its inverse does not exist. Singular values
    # below rcond * s_max are treated as zero, rcond = max(M, n + 1) * machine epsilon.
    rcond = max(X.shape) * np.finfo(float).eps
    # eq (12)
    c, _, rank, _ = np.linalg.lstsq(X, y, rcond=rcond)
    rank = int(rank)
    if rank < X.shape[1]:
        _warn_rank_once(dem.source, rank, num_samples, order)
    if not np.all(np.isfinite(c)):
        raise TerrainError(f"{dem.source}: terrain fit produced non-finite coefficients {c.tolist()}")
    model = TerrainModel(length_m=length, coefficients=c)
    residuals = model.h_t(p_x) - y

    num_dense = max(2, int(math.ceil(length / check_spacing_m)) + 1)
    dense_p_x = np.linspace(0.0, length, num_dense)
    dense_dem = _elevation_along(dem, path, dense_p_x, "dense check point")
    dense_model = model.h_t(dense_p_x)
    error = dense_model - dense_dem
    rms, worst = float(np.sqrt(np.mean(error ** 2))), float(np.max(np.abs(error)))
    if not (math.isfinite(rms) and np.all(np.isfinite(residuals))):
        raise TerrainError(f"{dem.source}: terrain fit check is not finite (rms {rms})")
    arrays = [p_x, y, residuals, dense_p_x, dense_dem, dense_model]
    for a in arrays:
        a.setflags(write=False)
    return TerrainFit(model=model, path=path, dem=dem, sample_p_x_m=p_x, sample_h_t_m=y,
                      residuals_m=residuals, rank=rank, num_columns=X.shape[1],
                      check_spacing_m=float(check_spacing_m), dense_p_x_m=dense_p_x,
                      dense_dem_m=dense_dem, dense_model_m=dense_model, rms_error_m=rms,
                      max_error_m=worst)


def load_terrain_dem(params, base_dir: Path | None = None):
    """(DEM of `params` in the vehicle's vertical datum, its datum.DatumPlan); the undeclared-datum
    warning is logged. DatumError / ConfigError before any fit when the datums cannot be reconciled."""
    from .datum import dem_in_vehicle_datum

    dem, plan = dem_in_vehicle_datum(load_dem(params.resolved_dem_file(base_dir)), params)
    if plan.warning:
        LOGGER.warning("%s", plan.warning)
    return dem, plan


def fit_from_params(params, base_dir: Path | None = None) -> TerrainFit:
    """`fit_terrain` with a `TerrainParams` on its DEM (`params.resolved_dem_file(base_dir)`) converted
    into the vehicle's vertical datum (`load_terrain_dem`)."""
    dem, _plan = load_terrain_dem(params, base_dir)
    return fit_terrain(dem, params.waypoint_array(), params.num_samples, params.order,
                       params.check_spacing_m)


def dem_elevation_along(fit: TerrainFit, p_x) -> np.ndarray:
    """True (bilinear) DEM elevation at downrange p_x [m], clamped to [0, L], vectorised."""
    p_x = np.clip(np.asarray(p_x, dtype=float), 0.0, fit.path.length_m)
    return _elevation_along(fit.dem, fit.path, p_x, "DEM elevation along the path")


def waypoints_to_flat(waypoints: Sequence[Sequence[float]]) -> tuple[float, ...]:
    """(K, 2) waypoints -> the flat x0, y0, x1, y1, ... tuple of `TerrainParams.waypoints`."""
    return tuple(float(v) for v in np.asarray(waypoints, dtype=float).reshape(-1))
