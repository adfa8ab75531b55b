"""Closed loops over the true ground (core/terrain/ground.py) with the range sensor and the terrain estimator in
process: what `tfnmpc run`, campaigns and benches fly when truth.ground_*, range.* or estimator.* are set.

  RangeFlight     the sim side: the range sensor (core/vehicle/range_sensor.py) over the true ground, read at
                  its instants inside each guidance interval (the interval is integrated in pieces, the same RK4
                  steps in the same order, so the flight is bit for bit the one without it); each reading goes
                  to the estimator with the true state at its instant as its pose, as the sim node publishes
                  range and state together
  GroundGuidance  the guidance side: the terrain estimator (core/terrain/estimator.py) with the path's prior;
                  each tick it fuses the readings up to the tick and hands the solve its estimate
                  (closed_loop.guidance_controller(ground=...))
  fly_over_ground the two around run_closed_loop; with neither sensor nor estimator it is run_closed_loop
                  itself (the ground model changes what is measured, not what is flown)

Knowledge variants of one flight, for the results table (docs/ground.md): "dem" (the guidance has the DEM
only), "estimator" (the DEM and the range estimator) and "perfect" (the guidance given the true ground as its
DEM: the fit, floor and DEM profile of the true ground; with the estimator on when configured, as the same
guidance).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..guidance.tick import s_to_ns
from ..terrain.estimator import TerrainEstimator
from ..terrain.ground_filter import GroundPrior, dem_profile
from ..vehicle.range_sensor import RangeSensor
from .closed_loop import guidance_controller, run_closed_loop

__all__ = ["RangeFlight", "GroundGuidance", "GroundFlight", "fly_over_ground", "prior_for_fit", "run_ground",
           "SimGround", "perfect_knowledge"]


def prior_for_fit(fit, floor) -> GroundPrior:
    """The estimator's prior of a TerrainFit and its clearance floor."""
    return GroundPrior(fit.model, floor, dem_profile(fit, floor))


class RangeFlight:
    """The range sensor in process (module docstring); `readings` keeps (t_s, p_v, h_v, beam, range_m)."""

    def __init__(self, config, ground_at, estimator: TerrainEstimator | None = None, terrain_at=None):
        self.sensor = RangeSensor(config.range, ground_at, terrain_at)
        self.estimator = estimator
        h = config.guidance.step_s / config.sim.substeps
        steps = self.sensor.period_s / h
        if abs(steps - round(steps)) > 1e-6 or round(steps) < 1:
            from ..params import ConfigError

            raise ConfigError(f"range.rate_hz = {config.range.rate_hz}: its period must be a whole number of sim "
                              f"sub-steps (guidance.step_s / sim.substeps = {h} s)")
        self.dt_ns = s_to_ns(config.guidance.step_s)
        self.readings: list[tuple] = []
        self._model = None

    def _pitch_deviation(self, x, u3) -> float:
        """The pitch off the held attitude: the truth model's own, else the offset commanded."""
        hold = getattr(self._model, "theta_hold", None)
        if hold is not None and hasattr(self._model, "extra_state"):
            return float(self._model.extra_state(x)[0]) - hold
        return float(u3[2]) if len(u3) > 2 else 0.0

    def _read(self, j: int, x, u3) -> None:
        x_g = self._model.guidance_state(x)
        stamp = j * self.sensor.period_ns
        if self.estimator is not None:
            self.estimator.add_pose(stamp, x_g)
        for r in self.sensor.read(j, float(x_g[0]), float(x_g[1]), self._pitch_deviation(x, u3)):
            self.readings.append((stamp * 1e-9, float(x_g[0]), float(x_g[1]), r.beam, r.range_m))
            if self.estimator is not None:
                self.estimator.add_reading(r)

    def start(self, model, x) -> None:
        self._model = model
        self._read(0, x, np.zeros(3))

    def advance(self, sim, x, u3, k: int, dt: float):
        """The state after tick k's interval, read at every instant in it."""
        t_ns = k * self.dt_ns
        for j in self.sensor.instants(t_ns, t_ns + self.dt_ns):
            t_j = j * self.sensor.period_ns
            if t_j > t_ns:
                x = sim.advance(x, u3, (t_j - t_ns) * 1e-9)
                t_ns = t_j
            self._read(j, x, u3)
        end = (k + 1) * self.dt_ns
        return sim.advance(x, u3, (end - t_ns) * 1e-9) if end > t_ns else x


class GroundGuidance:
    """The estimator as the closed-loop controller's `ground`: one estimate per tick, kept in `history`
    ((t_s, p_x, delta_hat, sigma, g_hat) at the tick's state)."""

    def __init__(self, estimator: TerrainEstimator, prior: GroundPrior):
        self.estimator = estimator
        estimator.set_prior(prior)
        self.history: list[tuple] = []
        self.flags: list[tuple] = []       # (dropout, stuck, mismatch) of the estimator at each tick
        self.estimates: list = []          # each tick's GroundEstimate, with keep_estimates

    keep_estimates = False

    def estimate(self, t: float, x_g):
        e = self.estimator
        est = e.estimate(s_to_ns(t), x_g)
        p = float(x_g[0])
        self.history.append((t, p, float(est.delta_at(p)), float(est.sigma_at(p)), float(est.ground_at(p))))
        self.flags.append((e.dropout, e.stuck, e.mismatch))
        if self.keep_estimates:
            self.estimates.append(est)
        return est

    def after(self, decision) -> None:
        self.estimator.pitch_offset_rad = float(decision.pitch_offset_rad)


@dataclass
class GroundFlight:
    """A flight over the true ground: the RunLog, and what the sensor and the estimator did."""

    log: object
    readings: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))   # (t, p_v, h_v, beam, range)
    estimates: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))  # (t, p, delta, sigma, g_hat)
    counters: dict = field(default_factory=dict)
    sensor_outliers: int = 0
    guidance: GroundGuidance | None = None   # the estimator's side (flags, kept estimates)

    @property
    def sensed(self) -> bool:
        """The flight had the range sensor or the estimator."""
        return bool(len(self.readings) or len(self.estimates))


class SimGround:
    """What a simulator knows of the ground: the DEM (in the vehicle's datum), the true ground of
    truth.ground_* over it (None with the ground model off) and, for a path, the ground profile along it."""

    def __init__(self, config, base_dir=None):
        from ..terrain.ground import true_ground
        from ..terrain.profile import load_terrain_dem

        self.dem, _plan = load_terrain_dem(config.terrain, base_dir)
        self.truth = true_ground(self.dem, config, base_dir)

    def along(self, waypoints):
        """The GroundProfile along the path through `waypoints` (DEM coordinates)."""
        from ..terrain.ground import GroundProfile
        from ..terrain.profile import HorizontalPath

        path = HorizontalPath.on_dem(self.dem, waypoints)
        return GroundProfile(self.dem if self.truth is None else self.truth.around(path.waypoints), path)

    def along_leg(self, origin, vertices_en):
        """The GroundProfile along a path given in the map frame about `origin` (x0, y0 in DEM coordinates),
        as a terrain model message carries it (core/mission/leg.py leg_in_map, inverted)."""
        frame = self.dem.local_frame(origin[0], origin[1])
        P = np.asarray(vertices_en, dtype=float).reshape(-1, 2)
        x, y = frame.inverse(P[:, 0], P[:, 1])
        return self.along(np.column_stack([x, y]))


def perfect_knowledge(fit, config, ground):
    """(fit, floor) of the guidance given the true ground as its DEM: the terrain model and the clearance floor
    fitted to `ground` (a GroundProfile of core/terrain/ground.py) along the same path."""
    from ..terrain.floor import floor_for_fit
    from ..terrain.profile import fit_terrain

    tp = config.terrain
    known = fit_terrain(ground.ground, fit.path.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
    return known, floor_for_fit(known, tp)


def run_ground(fit, config):
    """The ground a run flies over: the true ground of truth.ground_* along the fit's path, else the DEM's
    own profile (core/terrain/ground.py GroundProfile either way)."""
    from ..terrain.ground import GroundProfile, ground_for_fit

    return ground_for_fit(fit, config) if config.truth.ground_model else GroundProfile(fit.dem, fit.path)


def fly_over_ground(config, fit, floor, ground_at, model=None, x0=None, end_m: float | None = None,
                    tick_budget=False, on_step=None, keep_estimates: bool = False) -> GroundFlight:
    """The closed loop of `config` with the guidance given `fit` and `floor` over the true ground `ground_at`
    (p_x -> elevation), with the range sensor (range.enabled) and the estimator (estimator.enabled);
    keep_estimates: GroundFlight.guidance.estimates holds every tick's GroundEstimate (tests)."""
    if x0 is None and config.truth.ground_model:
        # the vehicle enters the path h_c above the true ground (plus sim.initial_altitude_offset_m)
        from ..guidance.trajectory import initial_guidance_state

        x0 = initial_guidance_state(config, fit.model)
        x0[1] += float(ground_at(0.0)) - float(fit.model.h_t(0.0))
    if config.estimator.enabled and floor is None:
        from ..params import ConfigError

        raise ConfigError("estimator.enabled needs the clearance floor (guidance.floor_enabled): the estimate is "
                          "kept on its samples")
    estimator = TerrainEstimator(config) if config.estimator.enabled else None
    sensor = RangeFlight(config, ground_at, estimator, fit.model.h_t) if config.range.enabled else None
    ground = GroundGuidance(estimator, prior_for_fit(fit, floor)) if estimator is not None else None
    if ground is not None:
        ground.keep_estimates = keep_estimates
    controller = guidance_controller(config, fit.model, floor, tick_budget, ground=ground)
    log = run_closed_loop(config, fit.model, controller=controller, model=model, x0=x0, end_m=end_m, floor=floor,
                          tick_budget=tick_budget, on_step=on_step, sensor=sensor)
    out = GroundFlight(log, guidance=ground)
    if sensor is not None and sensor.readings:
        out.readings, out.sensor_outliers = np.array(sensor.readings), sensor.sensor.outliers
    if ground is not None:
        out.estimates = np.array(ground.history)
        out.counters = estimator.values()
    return out
