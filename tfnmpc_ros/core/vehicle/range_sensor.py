"""The laser altimeter the simulators fly (range.*): body-fixed beams, their slant range to the true ground.

Math names:
  p_v, h_v        the vehicle's downrange and altitude (m, the true state)
  beta            a beam's angle from nadir (rad, forward positive): its mounting at the held attitude
                  (range.beam_angles_rad) plus the pitch's deviation from the held attitude (the truth model's
                  theta - theta_hold; for the point mass, which has no attitude, the pitch offset commanded);
                  the forward beam aimed (range.forward_aim_m = a > 0), atan2(a, h_v - h_t(p_v + a)) over the
                  guidance's terrain model h_t (terrain/estimator.py beam_angle: the estimator's angle too)
  g(p)            the true ground along the path (core/terrain/ground.py GroundProfile.at)
  r               the slant range: the first r >= 0 with h_v - r cos(beta) <= g(p_v + r sin(beta)), the beam
                  in the path's vertical plane. Nadir (beta = 0): r = h_v - g(p_v). Otherwise the beam is
                  marched in steps of at most STEP_M of its ground track, the first step that crosses the
                  ground marched again at REFINE points and the crossing taken linear between the two around it
                  (the ground is bilinear on its lattice of metres, so the error is far below a millimetre).
Readings at t_j = j / range.rate_hz, every beam at each; a reading is, in this order:
  stuck      within [stuck_at_s, stuck_at_s + stuck_duration_s): the last reading before it, repeated
  dropout    within the first dropout_duration_s of every dropout_period_s (after the first period): +inf
  outlier    with probability outlier_probability: uniform in [min_range_m, r) (an early return: canopy, dust)
  else       r + N(0, noise_m^2)
  and +inf when the result is beyond max_range_m or below min_range_m (no return); a reading is a float32, as
  sensor_msgs/Range carries it.
The draws come from one generator seeded by range.seed, a fixed number per reading, so a run's readings depend
on its states only: the core loop and the sim node give the same readings for the same flight.
"""

from __future__ import annotations

import math

import numpy as np

from ..terrain.estimator import RangeReading, beam_angle

__all__ = ["RangeSensor", "slant_range", "STEP_M"]

STEP_M = 2.0          # largest step of a tilted beam's ground track while marching (m)
REFINE = 65           # points of the second march inside the step that crossed (3 cm apart)


def slant_range(ground_at, p_v: float, h_v: float, beta: float, max_range_m: float) -> float:
    """r of the module docstring (inf when the beam meets no ground within max_range_m)."""
    if abs(beta) < 1e-9:
        r = h_v - float(ground_at(p_v))
        return r if 0.0 <= r <= max_range_m else math.inf
    c, s = math.cos(beta), math.sin(beta)
    reach = max_range_m * abs(s)
    n = max(2, math.ceil(reach / STEP_M) + 1)
    track = np.linspace(0.0, reach, n)                    # |ground track| along the beam
    sign = 1.0 if s > 0 else -1.0
    drop = track * c / abs(s)                              # the beam's fall over that track
    gap = h_v - drop - np.asarray(ground_at(p_v + sign * track), dtype=float)
    below = np.flatnonzero(gap <= 0.0)
    if below.size == 0:
        return math.inf
    k = int(below[0])
    if k == 0:
        return 0.0
    # the crossing inside [track[k-1], track[k]]: marched again at REFINE points, then linear between two
    fine = np.linspace(track[k - 1], track[k], REFINE)
    gap = h_v - fine * c / abs(s) - np.asarray(ground_at(p_v + sign * fine), dtype=float)
    i = max(int(np.flatnonzero(gap <= 0.0)[0]), 1) if np.any(gap <= 0.0) else REFINE - 1
    g0, g1 = gap[i - 1], gap[i]
    hit = fine[i - 1] + (fine[i] - fine[i - 1]) * (g0 / (g0 - g1) if g0 != g1 else 1.0)
    return float(hit) / abs(s)


class RangeSensor:
    """The sensor of the module docstring over a ground profile (callable p -> g(p), vectorised); an aimed
    forward beam needs the terrain model's h_t (`terrain_at`) too."""

    def __init__(self, params, ground_at, terrain_at=None):
        self.params, self.ground_at, self.terrain_at = params, ground_at, terrain_at
        self.period_ns = int(round(1e9 / params.rate_hz))
        self.period_s = self.period_ns * 1e-9
        self.rng = np.random.default_rng(np.random.SeedSequence([params.seed, 3]))
        self.last = [math.inf] * len(params.beam_angles_rad)
        self.outliers = 0        # readings made outliers (for tests and benches)

    def instants(self, t0_ns: int, t1_ns: int) -> range:
        """Reading indices j with t0 < t_j <= t1 (t_j = j period, ns)."""
        return range(t0_ns // self.period_ns + 1, t1_ns // self.period_ns + 1)

    def _faulty(self, t_s: float, beam: int) -> float | None:
        p = self.params
        if p.stuck_at_s >= 0 and p.stuck_at_s <= t_s < p.stuck_at_s + p.stuck_duration_s:
            return self.last[beam]
        if p.dropout_period_s > 0 and t_s >= p.dropout_period_s and t_s % p.dropout_period_s < p.dropout_duration_s:
            return math.inf
        return None

    def read(self, j: int, p_v: float, h_v: float, pitch_dev_rad: float) -> list[RangeReading]:
        """Every beam's reading at t_j for the vehicle at (p_v, h_v) with its pitch deviation."""
        p, stamp = self.params, j * self.period_ns
        t_s = stamp * 1e-9
        out = []
        for beam in range(len(p.beam_angles_rad)):
            u_out, u_val, noise = self.rng.uniform(), self.rng.uniform(), self.rng.standard_normal()
            value = self._faulty(t_s, beam)
            if value is None:
                beta = beam_angle(p, beam, pitch_dev_rad, self.terrain_at, p_v, h_v)
                r = slant_range(self.ground_at, p_v, h_v, beta, p.max_range_m)
                if math.isfinite(r) and u_out < p.outlier_probability:
                    value = p.min_range_m + u_val * max(r - p.min_range_m, 0.0)
                    self.outliers += 1
                else:
                    value = r + p.noise_m * noise
                if not p.min_range_m <= value <= p.max_range_m:
                    value = math.inf
                value = float(np.float32(value))  # what sensor_msgs/Range carries
            self.last[beam] = value
            out.append(RangeReading(stamp, beam, value))
        return out
