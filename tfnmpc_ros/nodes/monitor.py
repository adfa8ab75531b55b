"""Run metrics from the ROS topics: a reusable collector plus a small monitor node.

`MetricsCollector` is ROS-free: feed it states, commands, the thrusts published with them, solve times
and the terrain model (stamps in ns), then `metrics(config, fit)` returns core `compute_metrics` for the
run, sampled at the command stamps as the core closed loop is (state x_k at each command stamp, plus the
final state). `RunMonitor` is an rclpy node that subscribes /tfnmpc/state, /tfnmpc/command,
/tfnmpc/thrust, /diagnostics and /tfnmpc/terrain_model and fills a collector. Two optional callbacks let
the app layer watch the run without ROS of its own:
  forward(topic, data)             every message of FORWARDED_TOPICS as it arrives, serialized (CDR,
                                   the bytes a bag records); the live view (app/live.py) sends them on
  on_progress(done_m, total_m, sim_s)  on every state: distance flown along the path, the path length
                                   (None before the terrain model) and the sim time since the first state
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import QuaternionStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray

from ..core.guidance.transcription import reference_altitude
from ..core.mission.metrics import compute_metrics, constrained_inputs, mode_counts, soft_speed_max
from . import convert as cv
from . import diag_keys as dk

# Deep enough that a monitor slower than the 50 Hz state stream loses nothing.
_DEEP_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)

# What the monitor forwards. The first five are its own subscriptions, re-serialized, so a forwarding
# monitor does not add a state or command subscriber (the sim counts those, node.start_subscribers);
# the others get raw subscriptions of their own, only when forwarding. /tfnmpc/odometry is not
# forwarded: the sim of a survey starts once the odometry has a subscriber, and that must be the guidance.
FORWARDED_TOPICS = (cv.STATE_TOPIC, cv.COMMAND_TOPIC, cv.DIAGNOSTICS_TOPIC, cv.TERRAIN_MODEL_TOPIC,
                    cv.THRUST_TOPIC, cv.PREDICTED_PATH_TOPIC, cv.REFERENCE_PATH_TOPIC, cv.FLOOR_PATH_TOPIC,
                    cv.TRUTH_STATE_TOPIC, cv.ATTITUDE_REFERENCE_TOPIC, cv.FLYABILITY_TOPIC, cv.RANGE_TOPIC)
_RAW_FORWARDED = {cv.PREDICTED_PATH_TOPIC: (Path, _DEEP_QOS),
                  cv.REFERENCE_PATH_TOPIC: (Path, cv.LATCHED_QOS), cv.FLOOR_PATH_TOPIC: (Path, cv.LATCHED_QOS),
                  cv.TRUTH_STATE_TOPIC: (JointState, _DEEP_QOS), cv.RANGE_TOPIC: (Range, _DEEP_QOS),
                  cv.ATTITUDE_REFERENCE_TOPIC: (QuaternionStamped, _DEEP_QOS),
                  cv.FLYABILITY_TOPIC: (DiagnosticStatus, cv.LATCHED_QOS)}


class MetricsCollector:
    def __init__(self):
        self._lock = threading.Lock()
        self.states: dict[int, np.ndarray] = {}
        self.commands: dict[int, np.ndarray] = {}
        self.thrusts: dict[int, np.ndarray] = {}  # [T_R, T_F] the guidance published with each command
        self.solve_time_s: dict[int, float] = {}
        self.modes: dict[int, str] = {}        # the guidance's mode per command stamp (its diagnostics)
        self.adjusted: dict[int, bool] = {}    # a good solve flown with another u0 than its own
        self.terrain: tuple[float, float, np.ndarray] | None = None
        self.sim_finished = False

    def add_state(self, stamp_ns: int, x) -> None:
        with self._lock:
            self.states[int(stamp_ns)] = np.asarray(x, dtype=float)

    def add_command(self, stamp_ns: int, u) -> None:
        with self._lock:
            self.commands[int(stamp_ns)] = np.asarray(u, dtype=float)

    def add_thrust(self, stamp_ns: int, thrust) -> None:
        with self._lock:
            self.thrusts[int(stamp_ns)] = np.asarray(thrust, dtype=float)

    def add_solve_time(self, stamp_ns: int, solve_time_s: float) -> None:
        with self._lock:
            self.solve_time_s[int(stamp_ns)] = float(solve_time_s)

    def add_mode(self, stamp_ns: int, mode: str, adjusted: bool = False) -> None:
        with self._lock:
            self.modes[int(stamp_ns)] = str(mode)
            self.adjusted[int(stamp_ns)] = bool(adjusted)

    def mode_counts(self, stamps) -> dict:
        """core mode_counts over the command stamps that carry a mode (none: {})."""
        with self._lock:
            known = [int(t) for t in stamps if int(t) in self.modes]
            modes = [self.modes[t] for t in known]
            adjusted = [self.adjusted.get(t, False) for t in known]
        return mode_counts(modes, adjusted) if modes else {}

    def set_terrain(self, length_m: float, clearance_m: float, coefficients) -> None:
        with self._lock:
            self.terrain = (float(length_m), float(clearance_m), np.asarray(coefficients, dtype=float))

    def aligned(self, start_ns: int | None = None, end_ns: int | None = None) -> "Aligned":
        """The samples at the command stamps, plus the final state, of the states stamped in
        [start_ns, end_ns) (all by default)."""
        with self._lock:
            states = {t: x for t, x in self.states.items()
                      if (start_ns is None or t >= start_ns) and (end_ns is None or t < end_ns)}
            commands, times, thrusts = dict(self.commands), dict(self.solve_time_s), dict(self.thrusts)
        if not states:
            raise ValueError("no state received" + ("" if start_ns is None and end_ns is None else " in the window"))
        final = max(states)
        stamps = [t for t in sorted(commands) if t in states and t < final]
        return Aligned(stamps_ns=np.array(stamps + [final], dtype=np.int64),
                       x=np.array([states[t] for t in stamps] + [states[final]]),
                       u=np.array([commands[t] for t in stamps]).reshape(-1, 2),
                       solve_time_s=np.array([times.get(t, float("nan")) for t in stamps]),
                       thrust=np.array([thrusts.get(t, (np.nan, np.nan)) for t in stamps]).reshape(-1, 2))

    def metrics(self, config, fit=None) -> dict:
        """Core metrics; h_r from the received terrain model, true DEM elevation from `fit` (core)."""
        if self.terrain is None:
            raise ValueError("no terrain model received")
        L, h_c, c = self.terrain
        a = self.aligned()
        t_s = a.stamps_ns.astype(float) * 1e-9
        p_x = a.x[:, 0]
        h_r = reference_altitude(p_x, L, h_c, c)
        if fit is not None:
            from ..core.terrain.profile import dem_elevation_along

            h_dem = dem_elevation_along(fit, p_x)
        else:
            h_dem = h_r - h_c
        # the bounds of what the guidance commanded (u in the paper's box, or the thrusts it published)
        b = constrained_inputs(config, a.x, a.u, thrust=a.thrust)
        m = compute_metrics(p_x, a.x[:, 1], a.x[:, 2], b.values, h_r, h_dem, a.solve_time_s, b.lo, b.hi,
                            config.vehicle.min_speed_mps, clearance_m=h_c,
                            min_clearance_m=config.guidance.min_clearance_m if fit is not None else None,
                            input_names=b.names, V_max=soft_speed_max(config))
        m["reached_end"] = bool(p_x[-1] >= L)
        m["flight_time_s"] = float(t_s[-1] - t_s[0])
        m.update(self.mode_counts(a.stamps_ns[:-1]))
        return m


@dataclass(frozen=True)
class Aligned:
    """A collector's samples at the command stamps: K commands, K + 1 states (the last the final one)."""

    stamps_ns: np.ndarray     # (K + 1,)
    x: np.ndarray             # (K + 1, 4)
    u: np.ndarray             # (K, 2)
    solve_time_s: np.ndarray  # (K,) NaN where not received
    thrust: np.ndarray        # (K, 2) NaN where not received


class RunMonitor(Node):
    """Subscribes the mission topics and fills `self.collector`; `forward` and `on_progress` as in the
    module docstring (called in the executor's thread; they must not block)."""

    def __init__(self, *, context=None, name: str = "tfnmpc_monitor", forward=None, on_progress=None):
        super().__init__(name, context=context)
        self.collector = MetricsCollector()
        self.missing_keys: set[tuple[str, str]] = set()  # (status name, key)
        self.forward, self.on_progress = forward, on_progress
        self._first_state: tuple[int, float] | None = None  # (stamp ns, p_x) of the first state
        self.create_subscription(Odometry, cv.STATE_TOPIC, self._on_state, _DEEP_QOS)
        self._cmd_sub = self.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, self._on_command, _DEEP_QOS)
        self.create_subscription(WrenchStamped, cv.THRUST_TOPIC, self._on_thrust, _DEEP_QOS)
        self.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, self._on_diag, _DEEP_QOS)
        self._model_sub = self.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, self._on_model,
                                                   cv.LATCHED_QOS)
        if forward is not None:
            for topic, (msg_type, qos) in _RAW_FORWARDED.items():
                self.create_subscription(msg_type, topic, lambda data, t=topic: self.forward(t, data), qos, raw=True)

    def _forward(self, topic: str, msg) -> None:
        if self.forward is not None:
            self.forward(topic, serialize_message(msg))

    def progress_distance(self, x) -> tuple[float, float | None]:
        """(distance flown along the path, its length or None): p_x from the first state, and L."""
        terrain = self.collector.terrain
        return float(x[0]) - self._first_state[1], None if terrain is None else terrain[0]

    def guidance_matched(self) -> bool:
        """True once the guidance's command and the terrain model publishers are matched (start the sim)."""
        return self._cmd_sub.get_publisher_count() >= 1 and self._model_sub.get_publisher_count() >= 1

    def _on_state(self, msg: Odometry) -> None:
        x, stamp = cv.odometry_to_state(msg)
        self.collector.add_state(stamp, x)
        self._forward(cv.STATE_TOPIC, msg)
        if self._first_state is None:
            self._first_state = (stamp, float(x[0]))
        if self.on_progress is not None:
            self.on_progress(*self.progress_distance(x), (stamp - self._first_state[0]) * 1e-9)

    def _on_command(self, msg: WrenchStamped) -> None:
        u, stamp = cv.wrench_to_vector(msg)
        self.collector.add_command(stamp, u)
        self._forward(cv.COMMAND_TOPIC, msg)

    def _on_thrust(self, msg: WrenchStamped) -> None:
        thrust, stamp = cv.wrench_to_vector(msg)
        self.collector.add_thrust(stamp, thrust)
        self._forward(cv.THRUST_TOPIC, msg)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self._forward(cv.DIAGNOSTICS_TOPIC, msg)
        G = dk.Guidance
        for status in msg.status:
            values = cv.diagnostic_values(status)
            if status.name == dk.GUIDANCE and G.STAMP_NS in values:
                stamp = int(values[G.STAMP_NS])
                if G.SOLVE_TIME_MS in values:
                    self.collector.add_solve_time(stamp, float(values[G.SOLVE_TIME_MS]) * 1e-3)
                if G.MODE in values:
                    self.collector.add_mode(stamp, values[G.MODE], values.get(G.COMMAND_ADJUSTED) == dk.TRUE)
                self._note_missing(status.name, values, G.TICK)
            elif status.name == dk.SIM and values.get(dk.Sim.FINISHED) == dk.TRUE:
                self.collector.sim_finished = True

    def _note_missing(self, name: str, values: dict, keys) -> None:
        """Keys a status lacks (nodes/diag_keys.py): logged once each and kept in `missing_keys`, so a
        writer that lost one is told apart from a run without it."""
        for key in dk.missing(values, keys):
            if (name, key) not in self.missing_keys:
                self.missing_keys.add((name, key))
                self.get_logger().error(f"a {name} status lacks the diagnostic key {key!r}: what the run's "
                                        "report needs of it is incomplete")

    def _on_model(self, msg: Float64MultiArray) -> None:
        self._forward(cv.TERRAIN_MODEL_TOPIC, msg)
        try:
            self.collector.set_terrain(*cv.decode_terrain_model(msg))
        except ValueError as exc:
            self.get_logger().error(f"invalid terrain model: {exc}")
