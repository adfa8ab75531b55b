"""The survey driver: an in-process RunMonitor node that sends each next leg on /tfnmpc/set_path when the
sim reports the previous one done, prints the progress of each leg and its metrics when it ends, and
cuts the monitor's samples into one track per leg (app/survey_mission.py runs it). It also keeps the
truth model's pitch (/tfnmpc/truth_state) by stamp: the sensor's attitude, for the coverage."""

from __future__ import annotations

import time

import numpy as np
from nav_msgs.msg import Path as PathMsg
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import JointState

from ..core.mission.survey_metrics import LegTrack, leg_metrics
from ..nodes import convert as cv
from ..nodes import diag_keys as dk
from ..nodes.monitor import _DEEP_QOS, RunMonitor
from .progress import console

PROGRESS_STEPS = 4  # progress lines per leg


class SurveyDriver(RunMonitor):
    """Sends the legs in order and prints the progress (module docstring)."""

    def __init__(self, plan, fits, config, *, context=None, **monitor_options):
        super().__init__(context=context, name="tfnmpc_survey", **monitor_options)
        self.plan, self.fits, self.config = plan, fits, config
        self.path_pub = self.create_publisher(PathMsg, cv.SET_PATH_TOPIC, cv.STREAM_QOS)
        self.leg_starts: dict[int, int] = {0: 0}
        self.pending: int | None = None   # leg index to send once terrain_server listens
        self.sent = {0}
        self.reported: set[int] = set()
        self.progress: dict[int, int] = {}
        self.rejected = 0
        self.modes: dict[int, str] = {}
        self.pitch: dict[int, float] = {}  # stamp -> theta of the truth model (rad)
        self.create_subscription(JointState, cv.TRUTH_STATE_TOPIC, self._on_truth, _DEEP_QOS)
        self.abort_reason: str | None = None
        self.t0 = time.monotonic()
        self.create_timer(0.1, self._send_pending, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._say(f"{len(self.plan.legs)} legs, {self.plan.surveyed_length_m / 1000:.2f} km surveyed; leg 1 of "
                  f"{len(self.plan.legs)}: {self.plan.legs[0].length_m:.0f} m")

    def _say(self, text: str) -> None:
        console(f"[survey] {text}")

    def progress_distance(self, x) -> tuple[float, float]:
        """(distance flown over the legs, their total length): the legs done plus p_x on this one."""
        k = max(self.leg_starts)
        done = sum(leg.length_m for leg in self.plan.legs[:k])
        return done + min(max(float(x[0]), 0.0), self.plan.legs[k].length_m), \
            sum(leg.length_m for leg in self.plan.legs)

    def _send_pending(self) -> None:
        if self.pending is not None and self.path_pub.get_subscription_count() >= 1:
            leg = self.plan.legs[self.pending]
            self.path_pub.publish(cv.waypoints_to_path(leg.waypoints))
            self._say(f"leg {self.pending + 1} of {len(self.plan.legs)} sent: {leg.length_m:.0f} m")
            self.pending = None

    def _on_diag(self, msg) -> None:
        super()._on_diag(msg)
        G, S, T = dk.Guidance, dk.Sim, dk.TerrainServer
        for status in msg.status:
            v = cv.diagnostic_values(status)
            if status.name == dk.GUIDANCE and G.STAMP_NS in v and G.MODE in v:
                self.modes[int(v[G.STAMP_NS])] = v[G.MODE]  # nmpc, or plan / safe after a failed solve
            if status.name == dk.TERRAIN_SERVER and int(float(v.get(T.REJECTED_PATHS, 0))) > self.rejected:
                self.rejected = int(float(v[T.REJECTED_PATHS]))
                self.abort_reason = f"terrain_server rejected a leg: {status.message}"
            if status.name != dk.SIM or S.LEGS_COMPLETED not in v:
                continue
            self._note_missing(status.name, v, S.SURVEY)
            done, between = int(v[S.LEGS_COMPLETED]), v.get(S.BETWEEN_LEGS) == dk.TRUE
            if not between and done < len(self.plan.legs) and done not in self.leg_starts:
                self.leg_starts[done] = int(v[S.LEG_START_NS])
            for k in range(done):
                if k not in self.reported:
                    self.reported.add(k)
                    self._leg_done(k)
            if between and done < len(self.plan.legs) and done not in self.sent:
                self.sent.add(done)
                self.pending = done

    def _on_truth(self, msg) -> None:
        values, stamp = cv.msg_to_truth_state(msg)
        if "theta" in values:
            self.pitch[int(stamp)] = float(values["theta"])

    def _on_state(self, msg) -> None:
        super()._on_state(msg)
        k = max(self.leg_starts)
        x, stamp = cv.odometry_to_state(msg)
        if stamp >= self.leg_starts[k]:
            self._progress(k, float(x[0]))

    def _progress(self, k: int, p_x: float) -> None:
        step = int(PROGRESS_STEPS * max(p_x, 0.0) / self.plan.legs[k].length_m)
        if 0 < step < PROGRESS_STEPS and step > self.progress.get(k, 0):
            self.progress[k] = step
            bar = "#" * (2 * step) + "-" * (2 * (PROGRESS_STEPS - step))
            self._say(f"leg {k + 1}/{len(self.plan.legs)} [{bar}] {100 * step // PROGRESS_STEPS} % "
                      f"({time.monotonic() - self.t0:.0f} s)")

    def _leg_done(self, k: int) -> None:
        try:
            m = leg_metrics_from(self.collector, self.leg_starts, k, self.plan, self.fits, self.config,
                                 self.modes)
        except (ValueError, KeyError) as exc:
            self._say(f"leg {k + 1} done (no metrics yet: {exc})")
            return
        self._say(f"leg {k + 1}/{len(self.plan.legs)} done: clearance error RMS "
                  f"{m['surveyed_clearance_error_rms_m']:.2f} m, within +-1 m {m['within_1m_dem_share']:.1%}, "
                  f"+-2 m {m['within_2m_dem_share']:.1%}, min clearance {m['min_clearance_m']:.1f} m")


def leg_tracks(collector, leg_starts: dict[int, int], count: int, modes: dict | None = None,
               pitch: dict | None = None):
    """Split the monitor's samples (at the command stamps) into one core LegTrack per leg (None for a
    leg not flown); `modes` {stamp: guidance mode} marks the fallback commands, `pitch` {stamp: theta}
    gives the pitch at the ticks (interpolated between the stamps it has; none: not recorded)."""
    known = np.array(sorted(pitch), dtype=np.int64) if pitch else None
    out = []
    for k in range(count):
        start = leg_starts.get(k)
        end = next((leg_starts[j] for j in range(k + 1, count) if j in leg_starts), None)
        try:
            a = collector.aligned(start, end) if start is not None else None
        except ValueError:  # no state of this leg
            a = None
        if a is None:
            out.append(None)
            continue
        fb = None if modes is None else np.array([modes.get(int(t), "nmpc") != "nmpc" for t in a.stamps_ns[:-1]],
                                                 dtype=bool)
        theta = None
        if known is not None:
            theta = np.interp(a.stamps_ns.astype(float), known.astype(float), [pitch[int(t)] for t in known])
        out.append(LegTrack(t_s=a.stamps_ns.astype(float) * 1e-9, x=a.x, u=a.u, solve_time_s=a.solve_time_s,
                            fallback=fb, thrust=a.thrust, pitch_rad=theta))
    return out


def leg_metrics_from(collector, leg_starts, k, plan, fits, config, modes=None) -> dict:
    track = leg_tracks(collector, leg_starts, len(plan.legs), modes)[k]
    if track is None:
        raise ValueError(f"no samples of leg {k}")
    h_ground = None
    if config.truth.ground_model:  # the true ground the sim flies over (core/terrain/ground.py)
        from ..core.terrain.ground import ground_profiles

        h_ground = ground_profiles(fits[k].dem, config, [fits[k].path])[0].at(track.x[:, 0])
    leg = plan.legs[k]
    return leg_metrics(track, fits[k], leg.surveyed_from_m, plan.survey.clearance_m, config,
                       fits[k].model.length_m - leg.lead_out_m, h_ground=h_ground)
