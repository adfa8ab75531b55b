"""The terrain estimator: range returns and the vehicle's states in, the ground ahead out (a GroundEstimate of
ground_filter.py, whose docstring has the equations), with the faults of docs/faults.md detected and counted.
ROS-free: the guidance node, the closed loop and the replay check each hold one and feed it alike.

Feeding (times are integer ns of one clock: the returns' and the states' stamps):
  set_prior(prior)       the terrain model, floor and DEM profile of the path flown (a new path: the bias is
                         kept, the rest of the state goes back to the prior)
  add_pose(stamp, x)     the vehicle's states [p_x, h, V_T, gamma] as they come; a return is placed at the newest
                         pose at or before its stamp, moved on by that pose's velocity
  add_reading(r)         a RangeReading (stamp, beam, range), held until fused (one not newer than its beam's
                         newest, e.g. sent again with its state, is dropped)
  estimate(stamp, x)     fuses every held reading stamped <= stamp in stamp order, runs the monitors and returns
                         the estimate at the vehicle's state x: what the solve of that tick flies over
  pitch_offset_rad       the pitch offset flown (set after each tick's decision): the beams turn with it
Each reading, beam angle beta = range.beam_angles_rad[beam] + the pitch offset (the forward beam aimed,
range.forward_aim_m = a > 0: atan2(a, h_v - h_t(p_v + a)) whatever the pitch; `beam_angle`, the sensor's too):
  +inf                   no return: counted (`no_returns`)
  finite, outside [range.min_range_m, range.max_range_m]: out of range, not used (`out_of_range`)
  repeated               the same value as the beam's last: not used (it adds nothing); stuck_count of them in a
                         row are a stuck sensor (for a sensor without noise, range.noise_m = 0, only if the height
                         predicted from the estimate moved by more than stuck_tolerance_m meanwhile): WARN,
                         counted (`stuck_readings`) until the value changes
  footprint outside the estimator's window: not used (`unplaced`, as a return older than every state)
  beyond the gate        an outlier, rejected (`outliers`); step_count outliers of one beam in a row whose
                         implied DEM errors agree within step_tolerance_m are a step of the ground (canopy, an
                         offset of the DEM): they are fused and no longer count as outliers (`steps`)
  else                   fused (`fused`)
Monitors, at each estimate (the tick's stamp):
  dropout   no valid return for dropout_warn_s: WARN; the estimate falls back to the DEM by itself (no update,
            the error decays and its uncertainty grows with the distance from the last return); `dropouts`
            counts the episodes
  mismatch  |delta_hat| at the vehicle beyond mismatch_sigmas x the DEM's stated accuracy (terrain.dem_accuracy_m;
            the prior's RMS when it is 0) for mismatch_time_s: WARN "DEM does not match the ground", and the
            floor's margin grows at mismatch_margin_rate_mps up to mismatch_margin_max_m while it lasts (0 again
            once the error is within bounds); `mismatches` counts the episodes
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, fields

import numpy as np

from .ground_filter import GroundEstimate, GroundPrior, WindowFilter

__all__ = ["RangeReading", "EstimatorCounters", "TerrainEstimator", "NO_STAMP", "ESTIMATE_KEYS", "RANGE_STAMP_KEY",
           "beam_angle"]

# The estimate's diagnostic keys (after the first estimate): the ground under the vehicle, its offset from the DEM
# and its std dev (m), and each beam's last reading (m; the forward beam's only with one)
ESTIMATE_KEYS = ("ground_m", "ground_offset_m", "ground_sigma_m", "range_main_m", "range_forward_m")
# The key of the newest reading's stamp fused by a tick (ns): the replay check fuses up to it
RANGE_STAMP_KEY = "range_stamp_ns"

NO_STAMP = -(1 << 62)
_POSES_KEPT = 512       # states held for placing returns (10 s at 50 Hz)


def beam_angle(sensor, beam: int, pitch_dev_rad: float, h_t, p_v: float, h_v: float) -> float:
    """Beam `beam`'s angle from nadir (rad, forward positive) for the vehicle at (p_v, h_v): its mounting
    (range.* `sensor`) plus the pitch's deviation from the held attitude; the forward beam aimed
    (forward_aim_m = a > 0) looks at the terrain model's ground a ahead whatever the pitch, past 90 deg where
    that ground is above the vehicle. The sensor and the estimator both take a beam's angle from here."""
    a = sensor.forward_aim_m
    if beam == 1 and a > 0.0:
        return math.atan2(a, h_v - float(h_t(p_v + a)))
    return sensor.beam_angles_rad[beam] + pitch_dev_rad


def forward_reach_m(sensor, clearance_m: float) -> float:
    """How far ahead of the vehicle the forward beam sees the ground (m; 0 without one): its aim point, or
    for a body-fixed beam where it meets level ground from h_c = clearance_m; no farther than its range."""
    if not sensor.forward_beam:
        return 0.0
    a = sensor.forward_aim_m
    reach = a if a > 0.0 else clearance_m * math.tan(min(sensor.forward_angle_rad, math.radians(89.0)))
    return min(reach, sensor.max_range_m)


@dataclass(frozen=True)
class RangeReading:
    stamp_ns: int
    beam: int           # 0 the main beam, 1 the forward beam (range.beam_angles_rad)
    range_m: float      # slant range (m); +inf: no return


@dataclass
class EstimatorCounters:
    """Running counts of the estimator (diagnostic keys: range_<name>, dem_mismatches)."""

    fused: int = 0
    outliers: int = 0
    steps: int = 0
    no_returns: int = 0
    out_of_range: int = 0
    stuck_readings: int = 0
    unplaced: int = 0      # readings older than every state held
    dropouts: int = 0
    mismatches: int = 0

    def values(self) -> dict:
        return {("dem_mismatches" if f.name == "mismatches" else f"range_{f.name}"): getattr(self, f.name)
                for f in fields(self)}


@dataclass
class _Stuck:
    value: float = math.nan
    count: int = 0
    height0_m: float = math.nan   # the predicted height when the value first repeated
    stuck: bool = False


class TerrainEstimator:
    """The estimator of the module docstring for a Config (estimator.*, range.*, terrain.dem_accuracy_m)."""

    def __init__(self, config):
        self.params, self.sensor = config.estimator, config.range
        self.accuracy_m = config.terrain.dem_accuracy_m or self.params.prior_sigma_m
        self.reach_m = forward_reach_m(self.sensor, config.guidance.clearance_m)
        self.angles = self.sensor.beam_angles_rad
        self.filter: WindowFilter | None = None
        self.prior: GroundPrior | None = None
        self.counters = EstimatorCounters()
        self.pitch_offset_rad = 0.0
        self._stamps: list[int] = []
        self._poses: list[np.ndarray] = []
        self._held: list[RangeReading] = []
        self._newest = [NO_STAMP] * len(self.angles)  # each beam's newest reading held
        self._runs: list[list[tuple]] = [[] for _ in self.angles]   # each beam's outliers in a row
        self._stuck = [_Stuck() for _ in self.angles]
        self.fused_stamp_ns = NO_STAMP       # newest reading considered (the replay fuses up to it)
        self.last_valid_ns: int | None = None
        self.started_ns: int | None = None
        self.dropout = self.mismatch = False
        self._mismatch_since: int | None = None
        self.margin_m = 0.0
        self.last: GroundEstimate | None = None

    # --- inputs ---------------------------------------------------------------------------------
    def set_prior(self, prior: GroundPrior) -> None:
        if self.filter is None or self.filter.ds != prior.spacing_m:
            self.filter = WindowFilter(self.params, prior.spacing_m)
        else:
            self.filter.reset(0.0, keep_bias=True)
        self.prior = prior
        for run in self._runs:
            run.clear()

    def add_pose(self, stamp_ns: int, x) -> None:
        stamp_ns = int(stamp_ns)
        if self._stamps and stamp_ns <= self._stamps[-1]:
            if stamp_ns == self._stamps[-1]:
                self._poses[-1] = np.asarray(x, dtype=float)
            return  # out of order: the stream's newest pose stays
        self._stamps.append(stamp_ns)
        self._poses.append(np.asarray(x, dtype=float))
        if len(self._stamps) > 2 * _POSES_KEPT:
            del self._stamps[:_POSES_KEPT], self._poses[:_POSES_KEPT]

    def add_reading(self, reading: RangeReading) -> None:
        """Hold a reading; one not newer than its beam's newest (a reading sent again) is dropped."""
        if 0 <= reading.beam < len(self.angles) and reading.stamp_ns > self._newest[reading.beam]:
            self._newest[reading.beam] = reading.stamp_ns
            self._held.append(reading)

    def _pose_at(self, stamp_ns: int):
        """(p_x, h) at stamp_ns: the newest pose at or before it, moved on by its velocity; None without one."""
        i = bisect.bisect_right(self._stamps, stamp_ns) - 1
        if i < 0:
            return None
        p_x, h, V, gamma = self._poses[i][:4]
        dt = (stamp_ns - self._stamps[i]) * 1e-9
        return p_x + V * math.cos(gamma) * dt, h + V * math.sin(gamma) * dt

    # --- fusion ---------------------------------------------------------------------------------
    def _fuse_held(self, stamp_ns: int) -> None:
        due = sorted((r for r in self._held if r.stamp_ns <= stamp_ns), key=lambda r: (r.stamp_ns, r.beam))
        if not due:
            return
        self._held = [r for r in self._held if r.stamp_ns > stamp_ns]
        for r in due:
            self._fuse(r)
        self.fused_stamp_ns = max(self.fused_stamp_ns, due[-1].stamp_ns)

    def _fuse(self, r: RangeReading) -> None:
        c, s = self.counters, self.sensor
        if not math.isfinite(r.range_m):
            c.no_returns += 1
            return
        if not s.min_range_m <= r.range_m <= s.max_range_m:
            c.out_of_range += 1
            return
        pose = self._pose_at(r.stamp_ns)
        if pose is None:
            c.unplaced += 1
            return
        p_v, h_v = pose
        self.filter.propagate(p_v)
        beta = beam_angle(self.sensor, r.beam, self.pitch_offset_rad, self.prior.terrain.h_t, p_v, h_v)
        # the predicted height matters only to a sensor without noise (_is_repeat): not computed otherwise
        repeat = self._is_repeat(r, h_v - self._ground_now(p_v) if self.sensor.noise_m == 0 else 0.0)
        if repeat:  # a value repeated adds nothing; repeated while the ground moved, the sensor is stuck
            c.stuck_readings += self._stuck[r.beam].stuck
            return
        self.last_valid_ns = r.stamp_ns
        p_m = p_v + r.range_m * math.sin(beta)
        obs = self.filter.observation(p_m)
        if obs is None:  # a footprint beyond the estimator's window
            c.unplaced += 1
            return
        idx, h, bridge = obs
        y = h_v - r.range_m * math.cos(beta) - float(self.prior.dem_at(p_m))
        var = (s.noise_m * math.cos(beta)) ** 2 + bridge
        nu, S, ph = self.filter.innovation(y, idx, h, var)
        run = self._runs[r.beam]
        if nu * nu <= self.params.gate_sigma ** 2 * S:
            self.filter.update(nu, S, ph)
            c.fused += 1
            run.clear()
            return
        c.outliers += 1
        run.append((y, p_m, idx, h, var))
        self._step(run)

    def _step(self, run: list) -> None:
        """A beam's outliers in a row: step_count of them that agree are a step of the ground."""
        p = self.params
        last = run[-p.step_count:]
        ys = [v[0] for v in last]
        if len(last) < p.step_count or max(ys) - min(ys) > p.step_tolerance_m:
            return
        f = self.filter
        mean_nu = float(np.mean([y - h @ f.z[idx] for y, _p, idx, h, _v in last]))
        f.widen(min(v[1] for v in last), mean_nu * mean_nu)
        for y, _p, idx, h, var in last:
            f.update(*f.innovation(y, idx, h, var))
        self.counters.steps += 1
        self.counters.outliers -= len(last)
        self.counters.fused += len(last)
        run.clear()

    def _ground_now(self, p_v: float) -> float:
        return float(self.prior.dem_at(p_v)) + self.filter.delta_at_vehicle(p_v)

    def _is_repeat(self, r: RangeReading, height_m: float) -> bool:
        """Whether r repeats its beam's last value exactly (then it is not fused); stuck_count of them are a stuck
        beam when the sensor is noisy (range.noise_m > 0: a working one never repeats that often), else when the
        height predicted from the estimate moved by more than stuck_tolerance_m meanwhile."""
        st = self._stuck[r.beam]
        if r.range_m != st.value:
            self._stuck[r.beam] = _Stuck(r.range_m, 1, height_m)
            return False
        st.count += 1
        if not st.stuck and st.count >= self.params.stuck_count:
            st.stuck = self.sensor.noise_m > 0 or abs(height_m - st.height0_m) > self.params.stuck_tolerance_m
        return True

    # --- output ---------------------------------------------------------------------------------
    def estimate(self, stamp_ns: int, x) -> GroundEstimate:
        """Fuse the held readings stamped <= stamp_ns, run the monitors, and the estimate for the solve."""
        if self.prior is None:
            raise ValueError("the terrain estimator has no prior (set_prior with the path's terrain model)")
        stamp_ns = int(stamp_ns)
        if self.started_ns is None:
            self.started_ns = stamp_ns
        self._fuse_held(stamp_ns)
        f = self.filter
        state = f.snapshot()
        k, smooth = self.params.floor_sigma_factor, self.params.reference_smoothing_m
        unseen = (self.params.unseen_allowance_m, self.reach_m, self.params.unseen_grade)
        est = GroundEstimate(self.prior, state, f.sigma, f.length, k, 0.0, smooth, *unseen)
        self._monitor(stamp_ns, float(est.delta_at(float(x[0]))))
        if self.margin_m:
            est = GroundEstimate(self.prior, state, f.sigma, f.length, k, self.margin_m, smooth, *unseen)
        self.last = est
        self._x = np.asarray(x, dtype=float)
        return est

    def _monitor(self, stamp_ns: int, delta_m: float) -> None:
        p = self.params
        since = self.last_valid_ns if self.last_valid_ns is not None else self.started_ns
        dropout = (stamp_ns - since) * 1e-9 > p.dropout_warn_s
        self.counters.dropouts += dropout and not self.dropout
        self.dropout = dropout
        if abs(delta_m) <= p.mismatch_sigmas * self.accuracy_m:
            self._mismatch_since, self.mismatch, self.margin_m = None, False, 0.0
            return
        if self._mismatch_since is None:
            self._mismatch_since = stamp_ns
        held_s = (stamp_ns - self._mismatch_since) * 1e-9 - p.mismatch_time_s
        if held_s >= 0:
            self.counters.mismatches += not self.mismatch
            self.mismatch = True
            self.margin_m = min(p.mismatch_margin_rate_mps * held_s, p.mismatch_margin_max_m)

    @property
    def stuck(self) -> bool:
        return any(st.stuck for st in self._stuck)

    def status(self) -> tuple[str, str]:
        """("ok" | "warn", message) of the estimator for the guidance's diagnostic."""
        why = []
        if self.mismatch:
            why.append(f"DEM does not match the ground (error {self.values()['ground_offset_m']:+.1f} m beyond "
                       f"{self.params.mismatch_sigmas:g} x {self.accuracy_m:.1f} m; floor margin "
                       f"+{self.margin_m:.1f} m)")
        if self.dropout:
            why.append("no range returns: the estimate falls back to the DEM")
        if self.stuck:
            why.append("range sensor stuck: its readings are not used")
        return ("warn" if why else "ok"), "; ".join(why)

    def values(self) -> dict:
        """The estimator's diagnostic values at the last estimate."""
        out = dict(self.counters.values(), range_dropout=self.dropout, range_stuck=self.stuck,
                   dem_mismatch=self.mismatch, ground_floor_margin_m=self.margin_m)
        out[RANGE_STAMP_KEY] = self.fused_stamp_ns
        if self.last is not None:
            p = float(self._x[0])
            values = (float(self.last.ground_at(p)), float(self.last.delta_at(p)), float(self.last.sigma_at(p)),
                      *(st.value for st in self._stuck))
            out.update(zip(ESTIMATE_KEYS, values))
        return out
