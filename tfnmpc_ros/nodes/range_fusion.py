"""The guidance node's terrain estimator (estimator.enabled): /tfnmpc/range in, the estimated ground of each
solve out. The estimator itself is core/terrain/estimator.py, the same the closed loop and the replay check feed;
this class subscribes, decodes and logs.

  on_state(stamp, x)        every state the guidance takes (the poses returns are placed at)
  on_model(msg, model, floor, changed)   a terrain model: a new one gives the estimator its prior (the DEM
                            profile of the message; an older terrain server's model without one: the series)
  ground_for(stamp, x)      fuses the returns stamped <= the state's and returns the GroundEstimate the session
                            solves over; a change of the estimator's status (no returns, stuck, DEM mismatch) is
                            logged (WARN) once
  after(decision)           the pitch offset flown: the beams turn with it
  values(), status          the diagnostic values (range_*, ground_*, dem_mismatch) and ("ok" | "warn", why)
  waiting(stamp, sim_time)  lockstep on sim time: the sim publishes each reading just before the state of the same
                            stamp, but two topics are not delivered in order; a solve from a state waits for
                            every beam's reading of the last reading instant at or before the state's stamp (at
                            most RANGE_WAIT_S of wall time, then it goes on without it, counted
                            `range_waits_timed_out`), so every command comes from the same readings as in the core
                            closed loop. On the wall clock nothing waits.
"""

from __future__ import annotations

import time

from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Range

from ..core.terrain.estimator import TerrainEstimator
from ..core.terrain.ground_filter import GroundPrior
from . import convert as cv

RANGE_WAIT_S = 0.05  # wall time a lockstep solve waits for the reading of its state's stamp


class RangeFusion:
    def __init__(self, node, config):
        self.node, self.estimator = node, TerrainEstimator(config)
        self.status = ("ok", "")
        self.bad_ranges = self.waits_timed_out = 0
        self.period_ns = int(round(1e9 / config.range.rate_hz))
        self.newest_ns = [-(1 << 62)] * len(config.range.beam_angles_rad)  # each beam's newest reading
        self._wait = None  # (stamp waited for, wall time the wait started, its timer)
        self._given_up = None  # the stamp whose reading did not come in time
        self.sub = node.create_subscription(Range, cv.RANGE_TOPIC, self._on_range, cv.RANGE_SUB_QOS)

    def _on_range(self, msg: Range) -> None:
        try:
            reading = cv.range_to_reading(msg)
            self.estimator.add_reading(reading)
            beam = reading.beam
            if beam < len(self.newest_ns):
                self.newest_ns[beam] = max(self.newest_ns[beam], reading.stamp_ns)
            if self._wait is not None and min(self.newest_ns) >= self._wait[0]:
                self.node._try_solve()  # the reading a deferred solve waited for
        except ValueError as exc:
            self.bad_ranges += 1
            self.node.get_logger().error(f"rejected range reading ({exc}); rejected so far: {self.bad_ranges}",
                                         throttle_duration_sec=2.0)

    def on_state(self, stamp: int, x) -> None:
        self.estimator.add_pose(stamp, x)

    def on_model(self, msg, model, floor, changed: bool) -> None:
        if floor is None or not (changed or self.estimator.prior is None):
            return
        dem = cv.decode_terrain_dem_profile(msg)
        if dem is None:
            dem = model.h_t(floor.p_x_m)
            self.node.get_logger().warning("the terrain model carries no DEM profile: the terrain estimator takes "
                                           "the fitted series as the DEM")
        self.estimator.set_prior(GroundPrior(model, floor, dem))

    def ground_for(self, stamp: int, x):
        if self.estimator.prior is None:
            return None
        ground = self.estimator.estimate(stamp, x)
        status = self.estimator.status()
        if status != self.status:
            log = self.node.get_logger()
            if status[1]:
                log.warning(f"terrain estimator: {status[1]}")
            else:
                log.info("terrain estimator: range returns fused normally again")
        self.status = status
        return ground

    def waiting(self, stamp: int, sim_time: bool) -> bool:
        """Whether the solve from the state stamped `stamp` waits for that instant's reading (module doc)."""
        due = stamp - stamp % self.period_ns  # the last reading instant at or before the state
        if (not sim_time or min(self.newest_ns) >= due or stamp == self._given_up
                or self.sub.get_publisher_count() == 0):
            self._end_wait()
            return False
        if self._wait is None or self._wait[0] != due:
            self._end_wait()
            timer = self.node.create_timer(RANGE_WAIT_S, self.node._try_solve,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
            self._wait = (due, time.monotonic(), timer)
            return True
        if time.monotonic() - self._wait[1] < RANGE_WAIT_S:
            return True
        self.waits_timed_out += 1
        self._given_up = stamp
        self._end_wait()
        return False

    def _end_wait(self) -> None:
        if self._wait is not None:
            self.node.destroy_timer(self._wait[2])
            self._wait = None

    def after(self, decision) -> None:
        self.estimator.pitch_offset_rad = float(decision.pitch_offset_rad)

    def values(self) -> dict:
        return dict(self.estimator.values(), bad_ranges=self.bad_ranges, range_waits_timed_out=self.waits_timed_out)
