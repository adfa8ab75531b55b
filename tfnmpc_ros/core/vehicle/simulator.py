"""Vehicle simulator: a pluggable vehicle model integrated with fine RK4 steps, the command held
constant (zero-order hold) over each guidance interval.

Math names: x (model state), u = [u1, u2] (N), h (internal RK4 step, s), dt (guidance interval, s).

The vehicle model is an object with `nx`, `derivative(x, u)`, `guidance_state(x)` (the
[p_x, h, V_T, gamma] the guidance sees) and `initial_state(x_g)`. The default is the paper's point mass
(section 4 simulates with the same equations it predicts with); richer models (attitude loop, exact
thrust mapping, wind) plug in without touching the loop. Optional methods: `measured_state(x)` (the
state handed to the controller, e.g. with sensor noise; default guidance_state) and `extra_state(x)`
(model-specific outputs logged in RunLog.extra). `make_model(config)` picks the model named by
sim.model: "point_mass" or "longitudinal" (vehicle/longitudinal.py, the truth model).
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from ..params import Config, VehicleParams
from .point_mass import f, rk4_step


class VehicleModel(Protocol):
    nx: int

    def derivative(self, x: np.ndarray, u: np.ndarray) -> np.ndarray: ...

    def guidance_state(self, x: np.ndarray) -> np.ndarray: ...

    def initial_state(self, x_g: np.ndarray) -> np.ndarray: ...


class PointMassModel:
    """Translational point mass driven directly by the pseudo-controls."""

    nx = 4

    def __init__(self, vehicle: VehicleParams):
        self.m = vehicle.mass_kg

    def derivative(self, x, u):
        # eq (16)-(19): the simulation model of the paper's section 4
        return f(x, u, self.m)

    def guidance_state(self, x):
        return np.asarray(x, dtype=float).copy()

    def initial_state(self, x_g):
        return np.asarray(x_g, dtype=float).copy()


def make_model(config: Config) -> VehicleModel:
    """The VehicleModel selected by config.sim.model."""
    if config.sim.model == "longitudinal":
        from .longitudinal import LongitudinalModel

        return LongitudinalModel(config)
    return PointMassModel(config.vehicle)


class Simulator:
    """Integrates a VehicleModel with a fixed internal RK4 step h = dt / substeps."""

    def __init__(self, model: VehicleModel, step_s: float, substeps: int):
        self.model = model
        self.h = step_s / substeps
        self.step_s = step_s
        self.substeps = substeps

    def advance(self, x, u, duration_s: float) -> np.ndarray:
        """State after `duration_s` (a whole number of internal steps) with u held constant."""
        n = round(duration_s / self.h)
        if n < 0 or not math.isclose(n * self.h, duration_s, rel_tol=0, abs_tol=1e-9):
            raise ValueError(f"duration {duration_s} s is not a multiple of the internal step {self.h} s")
        x = np.asarray(x, dtype=float)
        u = np.asarray(u, dtype=float)
        for _ in range(n):
            x = rk4_step(self.model.derivative, x, u, self.h)
        return x
