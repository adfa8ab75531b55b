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
