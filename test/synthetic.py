"""Synthetic terrain models for tests (no DEM needed)."""

from dataclasses import dataclass

import numpy as np

from tfnmpc_ros.core.terrain.series import cosine_series


@dataclass(frozen=True)
class SeriesTerrain:
    length_m: float
    coefficients: np.ndarray

    def h_t(self, p_x):
        return cosine_series(np.clip(np.asarray(p_x, dtype=float) / self.length_m, 0.0, 1.0),
                             self.coefficients)


def floor_of(terrain, spacing_m: float = 5.0):
    """Clearance floor of a synthetic terrain: the series is the true terrain here, sampled every 5 m."""
    from tfnmpc_ros.core.terrain.floor import FloorProfile

    count = int(np.ceil(terrain.length_m / spacing_m)) + 1
    return FloorProfile(spacing_m, terrain.h_t(np.arange(count) * spacing_m), terrain.length_m)


GENTLE = SeriesTerrain(2700.0, np.array([300.0, -10.0, 4.0, 2.0]))
# Rough enough to drive the inputs onto their bounds.
ROUGH = SeriesTerrain(2700.0, np.array([350.0, -40.0, 25.0, -15.0, 10.0, 8.0, -6.0]))


def step_dem(path, height_m: float, at_m: float = 700.0):
    """A projected .npz DEM (EPSG:32633, 10 m cells, 2 km east) with a `height_m` step of 15 m logistic
    width at x = at_m across its whole width; paths from x = 300 m east meet it at_m - 300 m in."""
    x = np.arange(0.0, 2000.0, 10.0)
    z = 100.0 + height_m / (1.0 + np.exp(-(x - at_m) / 15.0))
    np.savez(path, elevation=np.tile(z, (40, 1)), x0=0.0, y0=200.0, dx=10.0, dy=-10.0, crs="EPSG:32633")
    return path
