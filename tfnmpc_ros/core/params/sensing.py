"""Range sensing settings: the laser altimeter the simulators fly (`range.*`, core/vehicle/range_sensor.py)
and the terrain estimator that fuses its returns with the DEM (`estimator.*`, core/terrain/estimator.py).

Both are off by default: the guidance then flies the DEM alone, as without them. `config/range_sensor.yaml`
turns both on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .base import ConfigError, check_declared, param


@dataclass(frozen=True)
class RangeParams:
    """A body-fixed laser altimeter: one beam at mount_angle_rad from nadir at the held attitude (forward
    positive), optionally a second beam tilted forward (body-fixed, or stabilised and aimed ahead); slant range
    to the true ground in the path's vertical plane, with noise, a maximum range, dropouts, outliers (early
    returns, e.g. from canopy) and a stuck fault. A reading without a return is +inf (REP 117)."""

    SECTION = "range"
    enabled: bool = param(False, "the simulators fly the laser altimeter and publish it on /tfnmpc/range")
    rate_hz: float = param(25.0, "readings per second of each beam; the period must be whole sim sub-steps "
                                 "(and, in the sim node, whole state periods)", lo=0.0, lo_open=True, hi=10000.0)
    mount_angle_rad: float = param(0.0, "angle of the main beam from nadir at the held attitude (rad, forward "
                                        "positive)", lo=-1.2, hi=1.2)
    forward_beam: bool = param(False, "a second beam, tilted forward by forward_angle_rad, to see the ground "
                                      "ahead")
    forward_angle_rad: float = param(1.2217, "angle of the second beam from nadir at the held attitude (rad, "
                                             "forward positive; 70 deg)", lo=0.0, hi=1.5)
    forward_aim_m: float = param(0.0, "> 0: the second beam is stabilised and aimed at the terrain model's ground "
                                      "this far ahead of the vehicle (m along the path; it looks up a climb that a "
                                      "body-fixed beam meets a few metres ahead); 0: body-fixed at "
                                      "forward_angle_rad", lo=0.0, hi=10000.0)
    noise_m: float = param(0.05, "std dev of the range noise (m)", lo=0.0, hi=100.0)
    min_range_m: float = param(0.5, "shortest range the sensor reports (m); a return closer is none",
                               lo=0.0, hi=10000.0)
    max_range_m: float = param(200.0, "longest range the sensor reports (m); ground farther is no return",
                               lo=0.0, lo_open=True, hi=100000.0)
    outlier_probability: float = param(0.0, "share of readings that are early returns (uniform between "
                                            "min_range_m and the true range: canopy, dust)", lo=0.0, hi=1.0)
    dropout_period_s: float = param(0.0, "a dropout (no returns) starts every this many seconds; 0 = none",
                                    lo=0.0, hi=1000000.0)
    dropout_duration_s: float = param(1.0, "length of each dropout (s)", lo=0.0, hi=1000000.0)
    stuck_at_s: float = param(-1.0, "from this time (s) the sensor repeats its last reading (a stuck sensor); "
                                    "< 0 = never", lo=-1.0, hi=1000000.0)
    stuck_duration_s: float = param(0.0, "how long the sensor stays stuck (s)", lo=0.0, hi=1000000.0)
    seed: int = param(0, "seed of the noise and the outliers, >= 0", lo=0, hi=2147483647)

    def __post_init__(self) -> None:
        check_declared(self)  # each field within its declared range (finite)
        if not self.min_range_m < self.max_range_m:
            raise ConfigError(f"range.min_range_m ({self.min_range_m}) must be < range.max_range_m "
                              f"({self.max_range_m})")
        if self.dropout_period_s and self.dropout_duration_s >= self.dropout_period_s:
            raise ConfigError(f"range.dropout_duration_s ({self.dropout_duration_s}) must be shorter than "
                              f"range.dropout_period_s ({self.dropout_period_s})")

    @property
    def beam_angles_rad(self) -> tuple[float, ...]:
        """Each beam's angle from nadir at the held attitude, the main beam first (index = beam number)."""
        return (self.mount_angle_rad, self.forward_angle_rad) if self.forward_beam else (self.mount_angle_rad,)


@dataclass(frozen=True)
class EstimatorParams:
    """The terrain estimator (core/terrain/estimator.py): the DEM's error along the path as a bias plus a
    Gauss-Markov process in downrange, fused from the range returns; the guidance's h_r and floor follow the
    estimate, the floor keeping floor_sigma_factor standard deviations of it on top of h_min."""

    SECTION = "estimator"
    enabled: bool = param(False, "the guidance fuses /tfnmpc/range with the DEM and flies over the estimate")
    bias_sigma_m: float = param(3.0, "prior std dev (m) of the DEM's bias", lo=0.0, hi=1000.0)
    bias_correlation_m: float = param(5000.0, "correlation length (m) of the bias (it falls back to the prior "
                                              "over this distance without returns), > 0", lo=0.0, lo_open=True, hi=1e7)
    error_sigma_m: float = param(5.0, "prior std dev (m) of the DEM's correlated error", lo=0.0, hi=1000.0)
    correlation_length_m: float = param(300.0, "correlation length (m) of the DEM's error along the path, > 0",
                                        lo=0.0, lo_open=True, hi=1e7)
    window_ahead_m: float = param(250.0, "the error is estimated at the floor's samples up to this far ahead of "
                                         "the vehicle (the forward beam's footprints must fall inside it)",
                                  lo=0.0, hi=100000.0)
    gate_sigma: float = param(4.0, "innovations beyond this many standard deviations are outliers (rejected "
                                   "and counted), > 0", lo=0.0, lo_open=True, hi=1000.0)
    step_count: int = param(5, "this many rejected returns in a row that agree within step_tolerance_m are "
                               "a step of the ground (canopy, a DEM offset) and are taken, >= 2", lo=2, hi=10000)
    step_tolerance_m: float = param(1.0, "spread (m) within which rejected returns agree", lo=0.0, hi=1000.0)
    floor_sigma_factor: float = param(2.0, "the clearance floor keeps this many standard deviations of the "
                                           "estimate on top of h_min, >= 0", lo=0.0, hi=100.0)
    unseen_allowance_m: float = param(0.0, "the floor keeps up to this much more (m) over ground the returns have "
                                           "not seen: room for canopy or obstacles the DEM misses, scaled at each "
                                           "point by the share of the prior's std dev the estimate still has there, "
                                           "less the climb the vehicle can still make once the forward beam sees "
                                           "that ground (unseen_grade)", lo=0.0, hi=1000.0)
    unseen_grade: float = param(0.25, "the unseen allowance is kept whole where the DEM climbs at this grade "
                                      "(rise over run) or steeper; over gentler ground it is reduced by the forward "
                                      "beam's reach times the grade to spare (without a forward beam it is kept "
                                      "whole everywhere)", lo=0.0, hi=100.0)
    reference_smoothing_m: float = param(40.0, "h_r follows the estimated ground averaged over this length (m): "
                                               "detail shorter than the vehicle can follow is left out; the floor "
                                               "is not averaged", lo=0.0, hi=10000.0)
    dropout_warn_s: float = param(0.5, "no valid return for this long (s) is a WARN (the estimate falls back "
                                       "to the DEM)", lo=0.0, hi=3600.0)
    stuck_count: int = param(10, "this many identical readings in a row are a stuck sensor (one without noise, "
                                 "range.noise_m = 0: only while the predicted range moved by more than "
                                 "stuck_tolerance_m), >= 2", lo=2, hi=100000)
    stuck_tolerance_m: float = param(0.5, "movement (m) of the predicted range that a working noise-free sensor "
                                          "follows", lo=0.0, hi=1000.0)
    mismatch_sigmas: float = param(3.0, "the estimated DEM error beyond this many times the DEM's stated "
                                        "accuracy (terrain.dem_accuracy_m, or the prior's RMS when not stated) "
                                        "is a mismatch, > 0", lo=0.0, lo_open=True, hi=1000.0)
    mismatch_time_s: float = param(5.0, "a mismatch lasting this long (s) is a WARN 'DEM does not match the "
                                        "ground' and grows the floor margin", lo=0.0, hi=3600.0)
    mismatch_margin_rate_mps: float = param(0.5, "growth of the floor margin while the DEM does not match the "
                                                 "ground (m/s)", lo=0.0, hi=1000.0)
    mismatch_margin_max_m: float = param(10.0, "largest floor margin of a DEM mismatch (m)", lo=0.0, hi=10000.0)

    def __post_init__(self) -> None:
        check_declared(self)  # each field within its declared range (finite)
        if self.bias_sigma_m == 0 and self.error_sigma_m == 0:
            raise ConfigError("estimator.bias_sigma_m and estimator.error_sigma_m cannot both be 0: the estimator "
                              "would have nothing to estimate")

    @property
    def prior_sigma_m(self) -> float:
        """RMS of the prior DEM error (bias and correlated error together)."""
        return math.hypot(self.bias_sigma_m, self.error_sigma_m)
