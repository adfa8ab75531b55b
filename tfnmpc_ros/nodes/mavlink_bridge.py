"""mavlink_bridge: the guidance on an autopilot's MAVLink link (ArduPilot, PX4), through pymavlink.

From the autopilot (node.connection: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT or a serial device):
  HEARTBEAT             armed (base_mode's safety flag) and mode (pymavlink's names: GUIDED, OFFBOARD, ...):
                        the stream gate (core/mission/autopilot.StreamGate) and the link's liveness
  GLOBAL_POSITION_INT   position, AMSL altitude and velocity -> /tfnmpc/odometry (nav_msgs/Odometry in the map
                        frame about the terrain model's map origin, the altitude in the model's vertical
                        datum, sensor-data QoS), which the guidance (node.state_input = map) projects onto
                        its path; and the same projected along the path on /tfnmpc/state (for the recorder
                        and the metrics)
  ATTITUDE              the odometry's orientation
  VFR_HUD               airspeed: with node.speed_source = airspeed the odometry's velocity in the path's
                        vertical plane is scaled to it (the guidance's V_T is an airspeed)
  DISTANCE_SENSOR       downward readings -> /tfnmpc/range (sensor_msgs/Range, sensor-data QoS)
  POSITION_TARGET_GLOBAL_INT  the target the autopilot flies: a frame other than the one sent is rejected
                        and counted (the autopilot does not fly the altitude frame it is given)
To the autopilot, every 1 / node.setpoint_rate_hz s of wall time while the gate is open:
  SET_POSITION_TARGET_GLOBAL_INT  the latest /tfnmpc/predicted_path at this instant (core/mission/autopilot
                        .along_prediction): lat/lon on the path, altitude in node.altitude_frame (amsl:
                        MAV_FRAME_GLOBAL_INT, EGM96; terrain: MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, above the DEM),
                        and the prediction's velocity (NED) as feed-forward; type_mask = position and
                        velocity (acceleration, yaw and yaw rate ignored)
  SET_ATTITUDE_TARGET   with node.attitude_target: the pitch of /tfnmpc/attitude_reference on the path's
                        heading, wings level, and the throttle of /tfnmpc/thrust's T_R through the thrust curve
                        (node.thrust_curve_n -> node.thrust_curve_throttle); body rates ignored
  HEARTBEAT             1 Hz, as an onboard controller
Nothing is sent while the gate is closed (disarmed, another mode, no link); the link is lost after
node.link_timeout_s without a HEARTBEAT (ERROR on /diagnostics) and the vehicle is left to its autopilot's
failsafe. Malformed or out-of-range messages are rejected and counted by message and reason (core/mission/
autopilot.py); so are ticks without a fresh prediction (node.max_prediction_age_s).
Diagnostics: tfnmpc/mavlink_bridge every node.diagnostics_period_s and at every change of the gate.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import QuaternionStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Range
from std_msgs.msg import Float64MultiArray

from ..core.mission import autopilot as ap
from ..core.mission.leg import LegError
from ..core.params import ConfigError, param
from ..core.terrain.datum import DatumError
from ..core.terrain.dem import DemError
from ..core.terrain.profile import load_terrain_dem
from . import convert as cv
from .common import declare_node_parameters, load_node_config, overrides, run_node

NAME = "mavlink_bridge"
DIAG_NAME = "tfnmpc/mavlink_bridge"
FRAMES = tuple(ap.ALTITUDE_FRAMES)
SPEED_SOURCES = ("airspeed", "ground")
# position, velocity and acceleration; yaw (1024) and yaw rate (2048) ignored
POSITION_TARGET_MASK = 1024 | 2048
ATTITUDE_MASK = 1 | 2 | 4  # body roll, pitch, yaw rates ignored: attitude and thrust only
STREAMED = {"GLOBAL_POSITION_INT": 33, "ATTITUDE": 30, "VFR_HUD": 74, "DISTANCE_SENSOR": 132}
LEVELS = {ap.STREAMING: cv.OK, ap.PRESTREAM: cv.OK, ap.NO_LINK: cv.WARN, ap.DISARMED: cv.WARN,
          ap.OTHER_MODE: cv.WARN, ap.LINK_LOST: cv.ERROR}
_DEFAULT_CURVE = ap.square_root_curve(75.0)  # the rear rotor's T_R range of vehicle.yaml


@dataclass(frozen=True)
class MavlinkBridgeSettings:
    SECTION = "node"
    connection: str = param("udpin:0.0.0.0:14550", "pymavlink connection string: udpin:HOST:PORT (listen), "
                            "udpout:HOST:PORT (send to), tcp:HOST:PORT, or a serial device (/dev/ttyACM0)")
    baud: int = param(57600, "serial baud rate (a serial connection only)", 1200, 10000000)
    source_system: int = param(1, "MAVLink system id of the bridge (the vehicle's own, as a companion)", 1, 255)
    source_component: int = param(191, "MAVLink component id of the bridge (191: MAV_COMP_ID_ONBOARD_COMPUTER)",
                                  1, 255)
    target_system: int = param(0, "the autopilot's system id; 0: the first autopilot heard", 0, 255)
    target_component: int = param(1, "the autopilot's component id (1: MAV_COMP_ID_AUTOPILOT1)", 0, 255)
    guided_mode: str = param("GUIDED", "the mode setpoints stream in: GUIDED (ArduPilot) or OFFBOARD (PX4)")
    prestream: bool = param(False, "also stream while armed in another mode (PX4 enters OFFBOARD only with a "
                                   "stream running); never while disarmed")
    altitude_frame: str = param("amsl", "altitude of the setpoints: amsl (MAV_FRAME_GLOBAL_INT, EGM96) or terrain "
                                        "(MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, above the DEM)")
    setpoint_rate_hz: float = param(10.0, "setpoint stream rate (wall clock, Hz), >= 10", 10.0, 100.0)
    attitude_target: bool = param(False, "also send SET_ATTITUDE_TARGET: the attitude reference's pitch and "
                                         "the throttle of T_R through the thrust curve")
    thrust_curve_n: tuple = param(_DEFAULT_CURVE[0], "thrust curve: rear-rotor thrusts T_R (N), increasing")
    thrust_curve_throttle: tuple = param(_DEFAULT_CURVE[1], "thrust curve: the throttle 0..1 at each thrust "
                                                            "(default sqrt(T_R / 75 N))")
    lookahead_s: float = param(0.0, "the setpoint is the predicted state this long after now (s): 0 with an "
                                    "autopilot that flies the velocity and acceleration feed-forward; about its "
                                    "altitude loop's time constant for one that flies the target altitude only",
                               0.0, 10.0)
    link_timeout_s: float = param(1.2, "the link is lost after this long without a HEARTBEAT (wall s)", 0.0, 60.0)
    max_prediction_age_s: float = param(0.5, "no setpoint from a predicted path older than this (s)", 0.0, 60.0)
    speed_source: str = param("airspeed", "the guidance's V_T: airspeed (VFR_HUD, ground speed when it is "
                                          "older than airspeed_timeout_s) or ground (GLOBAL_POSITION_INT)")
    airspeed_timeout_s: float = param(1.0, "an airspeed older than this (wall s) is not used", 0.0, 60.0)
    request_rate_hz: float = param(50.0, "rate asked of the autopilot for GLOBAL_POSITION_INT and ATTITUDE "
                                         "(MAV_CMD_SET_MESSAGE_INTERVAL; VFR_HUD and DISTANCE_SENSOR at a fifth); "
                                         "0: ask nothing", 0.0, 1000.0)
    poll_period_s: float = param(0.005, "period of reading the link (wall s)", 0.0, 1.0)
    diagnostics_period_s: float = param(1.0, "period of the bridge diagnostic (wall s)", 0.0, 3600.0)

    def __post_init__(self) -> None:
        if self.altitude_frame not in FRAMES:
            raise ConfigError(f"node.altitude_frame must be one of {FRAMES}, got {self.altitude_frame!r}")
        if self.speed_source not in SPEED_SOURCES:
            raise ConfigError(f"node.speed_source must be one of {SPEED_SOURCES}, got {self.speed_source!r}")
        if not self.connection.strip():
            raise ConfigError("node.connection must name a link (udpin:0.0.0.0:14550, ...)")
        for name in ("link_timeout_s", "max_prediction_age_s", "airspeed_timeout_s", "poll_period_s",
                     "diagnostics_period_s"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ConfigError(f"node.{name} must be a finite number > 0, got {getattr(self, name)!r}")
        if not self.setpoint_rate_hz >= 10.0:
            raise ConfigError(f"node.setpoint_rate_hz must be >= 10, got {self.setpoint_rate_hz}")
        try:
            ap.ThrustCurve(self.thrust_curve_n, self.thrust_curve_throttle)
        except ValueError as exc:
            raise ConfigError(f"node.thrust_curve_n / node.thrust_curve_throttle: {exc}") from None


def mavutil():
    """pymavlink's mavutil, speaking MAVLink 2."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil as mu

    return mu


class MavlinkBridge(Node):
    def __init__(self, *, context=None, parameters: dict | None = None, name: str = NAME, cli_args=None):
        super().__init__(name, context=context, parameter_overrides=overrides(parameters), cli_args=cli_args)
        declare_node_parameters(self, MavlinkBridgeSettings)
        self.config, s = load_node_config(self, MavlinkBridgeSettings)
        self.settings = s
        try:
            self.dem, plan = load_terrain_dem(self.config.terrain, None)
            self.model_datum = plan.model_datum
            warning = ap.check_model_datum(self.model_datum)
        except (DemError, DatumError, ConfigError) as exc:
            raise ConfigError(f"node {name}: terrain.* / the vertical datum: {exc}") from None
        if warning:
            self.get_logger().warning(warning)
        self.curve = ap.ThrustCurve(s.thrust_curve_n, s.thrust_curve_throttle)
        self.gate = ap.StreamGate(s.guided_mode, s.link_timeout_s, s.prestream)
        self.rejected = ap.RejectCounts()
        self.received: dict[str, int] = {}
        self.sent = {"setpoints": 0, "attitude_targets": 0, "heartbeats": 0}
        self.withheld: dict[str, int] = {}   # setpoint ticks not sent, by the reason
        self.leg = self.geo = None
        self.prediction = None               # (stamps_ns, p_x, h) of the latest predicted path
        self.pitch = self.thrust_r = None
        self.att = None                      # (roll, pitch, yaw) of the last ATTITUDE
        self.airspeed = None                 # (value, wall time)
        self.target_system = s.target_system
        self.gate_state = None
        self.last_setpoint = None            # the Setpoint sent last
        self._ready = False                  # what the last HEARTBEAT said (ACTIVE: setpoints can be made)
        self._lookahead_ns = round(s.lookahead_s * 1e9)
        self.mav = mavutil().mavlink_connection(s.connection, baud=s.baud, source_system=s.source_system,
                                                source_component=s.source_component, robust_parsing=True)
        self._t0 = time.monotonic()
        self.odom_pub = self.create_publisher(Odometry, cv.MAP_ODOMETRY_TOPIC, cv.SENSOR_QOS)
        self.state_pub = self.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
        self.range_pub = self.create_publisher(Range, cv.RANGE_TOPIC, cv.SENSOR_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, 10)
        self.create_subscription(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, self._on_model, cv.LATCHED_QOS)
        self.create_subscription(Path, cv.PREDICTED_PATH_TOPIC, self._on_prediction, cv.STREAM_QOS)
        self.create_subscription(QuaternionStamped, cv.ATTITUDE_REFERENCE_TOPIC, self._on_attitude_ref, cv.STREAM_QOS)
        self.create_subscription(WrenchStamped, cv.THRUST_TOPIC, self._on_thrust, cv.STREAM_QOS)
        wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(s.poll_period_s, self._poll, clock=wall)
        self.create_timer(1.0 / s.setpoint_rate_hz, self._tick, clock=wall)
        self.create_timer(1.0, self._heartbeat, clock=wall)
        self.create_timer(s.diagnostics_period_s, self._publish_diagnostics, clock=wall)
        self._heartbeat()
        self.get_logger().info(f"mavlink bridge on {s.connection}: setpoints at {s.setpoint_rate_hz:g} Hz in "
                               f"{s.guided_mode}, altitude {s.altitude_frame}; waiting for the autopilot")

    def destroy_node(self):
        self.mav.close()
        return super().destroy_node()

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _boot_ms(self) -> int:
        return int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF

    # --- ROS inputs -----------------------------------------------------------------------------------
    def _on_model(self, msg: Float64MultiArray) -> None:
        try:
            leg = cv.decode_terrain_leg(msg)
            origin = cv.decode_terrain_origin(msg)
            datum = cv.decode_terrain_datum(msg)
            if leg is None or origin is None:
                raise ValueError("the terrain model has no map-frame path")
            if datum is not None and datum not in ("other",):
                self.model_datum = datum
            self.geo = ap.GeoFrame(self.dem, origin)
        except (ValueError, LegError, DemError, DatumError) as exc:
            self.get_logger().error(f"ignoring a terrain model: {exc}")
            return
        self.leg, self.prediction = leg, None

    def _on_prediction(self, msg: Path) -> None:
        if len(msg.poses) < 3:
            return
        stamps = np.array([cv.time_to_ns(p.header.stamp) for p in msg.poses], dtype=np.int64)
        pts = cv.path_to_points(msg)
        if np.all(np.diff(stamps) > 0) and np.all(np.isfinite(pts)):
            self.prediction = (stamps, pts[:, 0], pts[:, 2])

    def _on_attitude_ref(self, msg: QuaternionStamped) -> None:
        self.pitch = cv.quaternion_to_pitch(msg)[0]

    def _on_thrust(self, msg: WrenchStamped) -> None:
        self.thrust_r = float(msg.wrench.force.x)

    # --- the link -------------------------------------------------------------------------------------
    def _poll(self) -> None:
        for _ in range(500):
            msg = self.mav.recv_match(blocking=False)
            if msg is None:
                return
            self._handle(msg)

    def _handle(self, msg) -> None:
        kind = msg.get_type()
        self.received[kind] = self.received.get(kind, 0) + 1
        if kind == "BAD_DATA":
            self.rejected.add(kind, "bad_data")
            return
        handler = getattr(self, "_on_" + kind.lower(), None)
        if handler is None:
            return
        try:
            handler(msg)
        except ap.MessageRejected as exc:
            self.rejected.add(kind, exc.reason)
            self.get_logger().warning(f"rejected {kind}: {exc}", throttle_duration_sec=2.0)

    def _from_autopilot(self, msg) -> bool:
        s = self.settings
        if self.target_system and msg.get_srcSystem() != self.target_system:
            return False
        return not s.target_component or msg.get_srcComponent() == s.target_component

    def _on_heartbeat(self, msg) -> None:
        mu = mavutil()
        if msg.autopilot == mu.mavlink.MAV_AUTOPILOT_INVALID or msg.type == mu.mavlink.MAV_TYPE_GCS:
            return  # a ground station or another companion, not the autopilot
        if not self._from_autopilot(msg):
            return
        if not self.target_system:
            self.target_system = msg.get_srcSystem()
            self.get_logger().info(f"autopilot heard: system {self.target_system}")
        first = self.gate.last_heartbeat_s is None or self.gate_state == ap.LINK_LOST
        armed = bool(msg.base_mode & mu.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.gate.heartbeat(time.monotonic(), armed, mu.mode_string_v10(msg))
        if first:
            self._request_rates()
        self._check_gate()

    def _request_rates(self) -> None:
        rate = self.settings.request_rate_hz
        if rate <= 0:
            return
        mu = mavutil()
        for name, msg_id in STREAMED.items():
            hz = rate if name in ("GLOBAL_POSITION_INT", "ATTITUDE") else rate / 5.0
            self.mav.mav.command_long_send(self.target_system, self.settings.target_component,
                                           mu.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 1e6 / hz,
                                           0, 0, 0, 0, 0)

    def _on_global_position_int(self, msg) -> None:
        if not self._from_autopilot(msg):
            return
        pos = ap.global_position(msg.lat, msg.lon, msg.alt, msg.vx, msg.vy, msg.vz)
        if self.geo is None:
            return
        east, north = (float(v) for v in self.geo.to_map(pos.lat, pos.lon))
        h = float(ap.amsl_to_model(pos.H, pos.lat, pos.lon, self.model_datum))
        v = ap.velocity_ned_to_map(pos.v_ned)
        if self.settings.speed_source == "airspeed" and self.airspeed is not None \
                and time.monotonic() - self.airspeed[1] <= self.settings.airspeed_timeout_s:
            v = self._air_relative(v, self.airspeed[0])
        q = (ap.body_quaternion(*self.att) if self.att is not None
             else ap.body_quaternion(0.0, 0.0, math.atan2(v[0], v[1])))
        r = np.array([east, north, h - self.geo.origin[2]])
        stamp = self._now_ns()
        self.odom_pub.publish(cv.map_pose_to_odometry(r, v, q, stamp))
        try:
            self.state_pub.publish(cv.state_to_odometry(self.leg.project(r, v).x, stamp))
        except LegError:
            pass

    @staticmethod
    def _air_relative(v_map, airspeed_mps: float) -> np.ndarray:
        """v_map with its horizontal part scaled so that its magnitude is the airspeed (climb rate kept)."""
        horizontal = math.hypot(v_map[0], v_map[1])
        if horizontal < 1.0 or airspeed_mps <= abs(v_map[2]):
            return v_map
        k = math.sqrt(airspeed_mps ** 2 - v_map[2] ** 2) / horizontal
        return np.array([v_map[0] * k, v_map[1] * k, v_map[2]])

    def _on_attitude(self, msg) -> None:
        if self._from_autopilot(msg):
            self.att = ap.attitude(msg.roll, msg.pitch, msg.yaw)

    def _on_vfr_hud(self, msg) -> None:
        if self._from_autopilot(msg):
            self.airspeed = (ap.airspeed(msg.airspeed), time.monotonic())

    def _on_distance_sensor(self, msg) -> None:
        d, lo, hi = ap.distance(msg.current_distance, msg.min_distance, msg.max_distance, msg.orientation)
        self.range_pub.publish(cv.range_to_msg(d, lo, hi, self._now_ns(), infrared=msg.type != 1))

    def _on_position_target_global_int(self, msg) -> None:
        ap.target_frame(msg.coordinate_frame, ap.ALTITUDE_FRAMES[self.settings.altitude_frame])

    def ready(self) -> bool:
        """A fresh prediction on a known path: setpoints can be made (the heartbeat says ACTIVE, else STANDBY)."""
        return self.prediction is not None and self.leg is not None and \
            (self._now_ns() - int(self.prediction[0][0])) * 1e-9 <= self.settings.max_prediction_age_s

    def _heartbeat(self) -> None:
        mu = mavutil().mavlink
        self._ready = self.ready()
        self.mav.mav.heartbeat_send(mu.MAV_TYPE_ONBOARD_CONTROLLER, mu.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mu.MAV_STATE_ACTIVE if self._ready else mu.MAV_STATE_STANDBY)
        self.sent["heartbeats"] += 1

    # --- the stream ---------------------------------------------------------------------------------------
    def _check_gate(self) -> str:
        state = self.gate.state(time.monotonic())
        if state != self.gate_state:
            old, self.gate_state = self.gate_state, state
            log = self.get_logger()
            text = f"gate {old or 'start'} -> {state} (armed {self.gate.armed}, mode {self.gate.mode or '?'})"
            if LEVELS[state] == cv.OK:  # rclpy: one severity per call site
                log.info(text)
            elif LEVELS[state] == cv.WARN:
                log.warning(text)
            else:
                log.error(text)
            self._publish_diagnostics()
        return state

    def _tick(self) -> None:
        if self.ready() != self._ready:
            self._heartbeat()  # the companion's status changed: say so at once
        state = self._check_gate()
        if state not in (ap.STREAMING, ap.PRESTREAM):
            self.withheld[state] = self.withheld.get(state, 0) + 1
            return
        now = self._now_ns()
        if not self._ready:
            self.withheld["no_prediction"] = self.withheld.get("no_prediction", 0) + 1
            return
        try:
            sp = ap.setpoint(self.leg, self.geo, self.model_datum, self.settings.altitude_frame,
                             ap.along_prediction(now + self._lookahead_ns, *self.prediction))
        except (ValueError, DemError) as exc:
            self.withheld["no_setpoint"] = self.withheld.get("no_setpoint", 0) + 1
            self.get_logger().error(f"no setpoint: {exc}", throttle_duration_sec=2.0)
            return
        self._send(sp)

    def _send(self, sp) -> None:
        ts, tc = self.target_system, self.settings.target_component
        self.mav.mav.set_position_target_global_int_send(
            self._boot_ms(), ts, tc, sp.frame, POSITION_TARGET_MASK, int(round(sp.lat * 1e7)),
            int(round(sp.lon * 1e7)), sp.altitude_m, *sp.v_ned, *sp.a_ned, 0.0, 0.0)
        self.sent["setpoints"] += 1
        self.last_setpoint = sp
        if self.settings.attitude_target and self.pitch is not None and self.thrust_r is not None:
            psi = 0.5 * math.pi - self.leg.heading_at(sp.p_x)  # NED yaw of the path
            c_y, s_y = math.cos(psi / 2), math.sin(psi / 2)
            c_p, s_p = math.cos(self.pitch / 2), math.sin(self.pitch / 2)
            q = [c_y * c_p, -s_y * s_p, c_y * s_p, s_y * c_p]  # w, x, y, z: yaw then pitch, wings level
            self.mav.mav.set_attitude_target_send(self._boot_ms(), ts, tc, ATTITUDE_MASK, q, 0.0, 0.0, 0.0,
                                                  self.curve(self.thrust_r))
            self.sent["attitude_targets"] += 1

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        state = self.gate.state(now)
        values = {"gate": state, "armed": self.gate.armed, "mode": self.gate.mode, "guided_mode": self.gate.guided_mode,
                  "heartbeat_age_s": self.gate.heartbeat_age_s(now), "link_losses": self.gate.link_losses,
                  "altitude_frame": self.settings.altitude_frame, "vertical_datum": self.model_datum or "undeclared",
                  "target_system": self.target_system, "rejected": self.rejected.total,
                  **{f"sent_{k}": v for k, v in self.sent.items()},
                  **{f"withheld_{k}": v for k, v in self.withheld.items()},
                  **{f"received_{k}": v for k, v in self.received.items()},
                  **{f"rejected_{k}": v for k, v in self.rejected.counts.items()}}
        message = {ap.STREAMING: "streaming setpoints", ap.PRESTREAM: f"streaming before {self.gate.guided_mode}",
                   ap.NO_LINK: "waiting for the autopilot's HEARTBEAT", ap.DISARMED: "autopilot disarmed: no setpoints",
                   ap.OTHER_MODE: f"autopilot in {self.gate.mode}, not {self.gate.guided_mode}: no setpoints",
                   ap.LINK_LOST: f"LINK LOST: no HEARTBEAT for {self.gate.heartbeat_age_s(now):.1f} s; the autopilot's "
                                 "failsafe is in charge"}[state]
        self.diag_pub.publish(cv.diagnostic(DIAG_NAME, LEVELS[state], message, values, self._now_ns()))


def main(argv=None) -> int:
    return run_node(lambda: MavlinkBridge(), NAME, argv)


if __name__ == "__main__":
    raise SystemExit(main())
