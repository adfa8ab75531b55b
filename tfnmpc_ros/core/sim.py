"""Closed-loop simulator: a pluggable vehicle model integrated with fine RK4 steps, the guidance
command held constant (zero-order hold) over each guidance interval.

Math names: x (model state), u = [u1, u2] (N), h (internal RK4 step, s), dt (guidance interval, s).

The vehicle model is an object with `nx`, `derivative(x, u)`, `guidance_state(x)` (the
[p_x, h, V_T, gamma] the guidance sees) and `initial_state(x_g)`. The default is the paper's point mass
(section 4 simulates with the same equations it predicts with); richer models (attitude loop, exact
thrust mapping, wind) plug in without touching the loop. Optional methods: `measured_state(x)` (the
state handed to the controller, e.g. with sensor noise; default guidance_state) and `extra_state(x)`
(model-specific outputs logged in RunLog.extra). `make_model(config)` picks the model named by
sim.model: "point_mass" or "longitudinal" (core/longitudinal.py, the truth model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from .model import f, rk4_step
from .params import Config, VehicleParams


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


@dataclass
class RunLog:
    """Closed-loop trajectory sampled at the guidance interval."""

    t: np.ndarray                 # (K+1,) s
    x: np.ndarray                 # (K+1, 4) guidance state [p_x, h, V_T, gamma]
    u: np.ndarray                 # (K, 2) applied commands, N
    solve_time_s: np.ndarray      # (K,)
    iterations: np.ndarray        # (K,)
    success: np.ndarray           # (K,) bool
    floor_slack_m: np.ndarray = None  # (K,) largest floor slack of each solve (0 without a floor)
    status: list = field(default_factory=list)
    reached_end: bool = False
    extra: np.ndarray | None = None   # (K+1, n) model.extra_state per tick, if the model has one


Controller = Callable[[float, np.ndarray], tuple]  # (t, x_g) -> (u, GuidanceSolution-like info)


def initial_guidance_state(config: Config, terrain) -> np.ndarray:
    """Paper section 4: x_0 = [0, h_0, V_bar, 0] with h_0 = h_t(0) + h_c."""
    h0 = float(terrain.h_t(0.0)) + config.guidance.clearance_m + config.sim.initial_altitude_offset_m
    return np.array([0.0, h0, config.sim.initial_speed_mps, config.sim.initial_flight_path_rad])


def run_closed_loop(config: Config, terrain, controller: Controller | None = None,
                    model: VehicleModel | None = None, x0=None, end_m: float | None = None,
                    floor=None) -> RunLog:
    """Fly from x0 (default: paper's initial state) until p_x reaches the end of the path.

    `terrain` is a TerrainModel (length_m, coefficients, h_t) and `floor` the clearance floor
    (floor.FloorProfile; needed by the terrain-safe guidance). The default controller is a fresh
    GuidanceOCP built from `config`, with the path plan of `terrain` and the guidance node's fallback
    (core/fallback.py): a failed solve is never flown.
    """
    if controller is None:
        from .ocp import GuidanceOCP

        from .fallback import choose_command, usable_solution
        from .plan import path_plan

        ocp = GuidanceOCP(config.vehicle, config.guidance, config.aero, config.truth.pitch_offset_rad)
        plan = path_plan(config, terrain, floor) if config.guidance.plan_enabled else None
        h_min = config.guidance.min_clearance_m
        floor_fn = (lambda p_x: floor.at(p_x) + h_min) if floor is not None else None
        last_good = [None, 0.0]  # the last good solution and its time, as the guidance node keeps them

        def controller(t, x_g):
            # As the guidance node (nodes/guidance.py): a failed solve is never flown; the last good
            # solution's plan is, while it lasts, then the safe command, and the next solve cold starts.
            sol = ocp.solve(x_g, terrain, floor=floor, plan=plan)
            u, mode = choose_command(sol, usable_solution(sol, config.vehicle), last_good[0], t - last_good[1],
                                     x_g, config.vehicle, config.guidance.step_s, floor_fn)
            if mode == "nmpc":
                last_good[:] = [sol, t]
            else:
                ocp.reset()
                if mode == "safe":
                    last_good[0] = None
            if ocp.limits is not None:
                u = np.asarray(ocp.limits.project(x_g, u), dtype=float)
            return u, sol

    model = model or make_model(config)
    dt = config.guidance.step_s
    sim = Simulator(model, dt, config.sim.substeps)
    end_m = float(terrain.length_m if end_m is None else end_m)
    x_g = initial_guidance_state(config, terrain) if x0 is None else np.asarray(x0, dtype=float)
    x = model.initial_state(x_g)
    measure = getattr(model, "measured_state", model.guidance_state)
    extra_of = getattr(model, "extra_state", None)
    extras = [] if extra_of is None else [extra_of(x)]
    max_steps = int(math.ceil(config.sim.max_time_s / dt))
    ts, xs, us, times, iters, oks, status = [0.0], [model.guidance_state(x)], [], [], [], [], []
    slacks = []
    for k in range(max_steps):
        if xs[-1][0] >= end_m:
            break
        u, info = controller(k * dt, measure(x))
        x = sim.advance(x, u, dt)
        if extra_of is not None:
            extras.append(extra_of(x))
        us.append(np.asarray(u, dtype=float))
        times.append(getattr(info, "solve_time_s", float("nan")))
        iters.append(getattr(info, "iterations", -1))
        oks.append(bool(getattr(info, "success", True)))
        status.append(str(getattr(info, "status", "")))
        slacks.append(float(getattr(info, "floor_slack_max_m", 0.0)))
        ts.append((k + 1) * dt)
        xs.append(model.guidance_state(x))
    return RunLog(t=np.array(ts), x=np.array(xs), u=np.array(us).reshape(-1, 2),
                  solve_time_s=np.array(times), iterations=np.array(iters), success=np.array(oks),
                  floor_slack_m=np.array(slacks), status=status, reached_end=bool(xs[-1][0] >= end_m),
                  extra=np.array(extras) if extra_of is not None else None)
