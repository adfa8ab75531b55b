"""Message <-> array conversions and topic/QoS definitions shared by every tfnmpc_ros node.

Frames: `tfnmpc_path` is the path frame (x = downrange p_x along the horizontal path, y = 0,
z = altitude h; metres, REP 103, z up). `base_link` is the vehicle; it holds attitude (the point-mass
model has none), so base_link is aligned with tfnmpc_path and velocities are the same in both.

Topics (reliable unless marked best effort; the guidance subscribes /tfnmpc/state best effort, see
STATE_SUB_QOS, which matches reliable and best-effort publishers alike):
  /tfnmpc/state           nav_msgs/Odometry           volatile depth 10   sim -> guidance
      pose.position.x = p_x, .z = h (m); orientation identity;
      twist.linear.x = V_T cos(gamma), .z = V_T sin(gamma) (m/s); stamp = sim time of the state
      (truth model: V_T and gamma are air-relative, so in wind this is the air-relative velocity)
  /tfnmpc/odometry        nav_msgs/Odometry           best effort (sensor data), volatile depth 5: the
      vehicle in the map frame (REP 105, ENU about terrain_server's node.map_origin); guidance
      node.state_input = map
  /tfnmpc/command         geometry_msgs/WrenchStamped volatile depth 10   guidance -> sim
      frame tfnmpc_velocity: force.x = u1 along the velocity, .z = u2 normal to it (N); stamp = stamp of
      the state it was computed from
  /tfnmpc/thrust          geometry_msgs/WrenchStamped volatile depth 10   force.x = T_R, .z = T_F (N)
  /tfnmpc/attitude_reference  geometry_msgs/QuaternionStamped  volatile depth 10   guidance -> sim (the
      attitude hold): the pitch theta_ref = theta_hold + dtheta of base_link in tfnmpc_path, a rotation
      by theta_ref about -y (nose up positive, as the velocity frame's gamma); same stamp as the command
  /tfnmpc/predicted_path  nav_msgs/Path               volatile depth 10   N+1 predicted states
  /tfnmpc/reference_path  nav_msgs/Path               transient_local 1   h_r = h_t + h_c along the path
  /tfnmpc/terrain_model   std_msgs/Float64MultiArray  transient_local 1   [L, h_c, c_0 .. c_n, ds, F_0 .. F_K-1,
      x0, y0, h_0, E_0, N_0 .., datum]: model, floor, map origin, the path in the map frame and the
      vertical datum of the heights (encode_terrain_model)
  /tfnmpc/floor_path      nav_msgs/Path               transient_local 1   h_floor (z) every ds along the path
  /tfnmpc/flyability      diagnostic_msgs/DiagnosticStatus  transient_local 1: the flyability verdict
      (core/mission/verdict.py) of the terrain model published; STALE while it is being computed
  /tfnmpc/set_path        nav_msgs/Path               volatile depth 10   new waypoints (DEM coordinates)
  /tfnmpc/range           sensor_msgs/Range           best effort (sensor data), volatile depth 5: height above
      ground from a downward range sensor (the MAVLink bridge's DISTANCE_SENSOR), m
  /tfnmpc/truth_state     sensor_msgs/JointState      volatile depth 10   sim, truth model only: stamp =
      that of the /tfnmpc/state it goes with; name[] = theta, q, delta_e, T_R, T_F, alpha, wind_x,
      wind_h; position[] = their values (rad, rad/s, rad, N, N, rad, m/s, m/s; true, noise-free)
  /tfnmpc/range           sensor_msgs/Range           volatile depth 10   sim (range.enabled) -> guidance (estimator),
      recorder: one message per beam and reading, frame RANGE_FRAMES[beam] (the main beam, the forward beam),
      stamp = the sim time of the reading (that of a /tfnmpc/state), range in m (+inf: no return, REP 117),
      radiation_type INFRARED (a laser), min_range / max_range / variance of range.*
  /diagnostics            diagnostic_msgs/DiagnosticArray
  /clock                  rosgraph_msgs/Clock         (sim, accelerated mode)
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, QuaternionStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState, Range
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from ..core.guidance.tick import STAMP_TOL_NS, s_to_ns  # noqa: F401 - one definition, re-exported

PATH_FRAME = "tfnmpc_path"
# Local ENU map frame (REP 105): x east, y north, z up (m) about terrain_server's node.map_origin.
MAP_FRAME = "map"
BODY_FRAME = "base_link"
# The command's frame: u1 acts along the velocity vector, u2 normal to it (model.py: V_T' = u1 / m,
# gamma' = u2 / (m V_T)). x = along the velocity, z = normal to it in the vertical plane, up; it is
# tfnmpc_path rotated by the flight-path angle gamma about -y. Not base_link.
VELOCITY_FRAME = "tfnmpc_velocity"

STATE_TOPIC = "/tfnmpc/state"
MAP_ODOMETRY_TOPIC = "/tfnmpc/odometry"
COMMAND_TOPIC = "/tfnmpc/command"
THRUST_TOPIC = "/tfnmpc/thrust"
ATTITUDE_REFERENCE_TOPIC = "/tfnmpc/attitude_reference"
PREDICTED_PATH_TOPIC = "/tfnmpc/predicted_path"
REFERENCE_PATH_TOPIC = "/tfnmpc/reference_path"
TERRAIN_MODEL_TOPIC = "/tfnmpc/terrain_model"
FLOOR_PATH_TOPIC = "/tfnmpc/floor_path"
FLYABILITY_TOPIC = "/tfnmpc/flyability"
SET_PATH_TOPIC = "/tfnmpc/set_path"
TRUTH_STATE_TOPIC = "/tfnmpc/truth_state"
RANGE_TOPIC = "/tfnmpc/range"
DIAGNOSTICS_TOPIC = "/diagnostics"
CLOCK_TOPIC = "/clock"
# Every node's parameter changes (rclpy's ParameterEvent, one per accepted set): recorded so that a replay
# applies the guidance's in-flight parameter sets.
PARAMETER_EVENTS_TOPIC = "/parameter_events"

STREAM_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)
# The guidance's state subscription: best effort matches reliable *and* best-effort publishers
# (autopilot bridges and sensor drivers publish odometry with the sensor-data profile).
STATE_SUB_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)
# Map-frame odometry as autopilots and sensor drivers send it: the sensor-data profile (rclpy's
# qos_profile_sensor_data: best effort, volatile, depth 5).
SENSOR_QOS = QoSProfile(depth=5, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
# Latched: a late subscriber still gets the current terrain model / reference profile.
# The guidance's range subscription: best effort (matches every publisher), deep enough for the readings of
# several ticks (two beams at up to 50 Hz).
RANGE_SUB_QOS = QoSProfile(depth=50, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT,
                           durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
CLOCK_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE)

# Stamps closer than STAMP_TOL_NS are the same instant (ns round-off of float seconds); s_to_ns rounds
# seconds to ns. Both come from core/guidance/tick.py, where the guidance's tick bookkeeping uses them.


# --- time -------------------------------------------------------------------------------------
def ns_to_time(t_ns: int) -> Time:
    t_ns = int(t_ns)
    return Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def time_to_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


# --- state ------------------------------------------------------------------------------------
def state_to_odometry(x, stamp_ns: int) -> Odometry:
    """x = [p_x, h, V_T, gamma] -> Odometry in tfnmpc_path."""
    p_x, h, V_T, gamma = (float(v) for v in x)
    msg = Odometry()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = PATH_FRAME
    msg.child_frame_id = BODY_FRAME
    msg.pose.pose.position.x = p_x
    msg.pose.pose.position.z = h
    msg.pose.pose.orientation.w = 1.0
    msg.twist.twist.linear.x = V_T * math.cos(gamma)
    msg.twist.twist.linear.z = V_T * math.sin(gamma)
    return msg


def odometry_to_state(msg: Odometry) -> tuple[np.ndarray, int]:
    """Odometry -> ([p_x, h, V_T, gamma], stamp_ns)."""
    vx, vz = msg.twist.twist.linear.x, msg.twist.twist.linear.z
    x = np.array([msg.pose.pose.position.x, msg.pose.pose.position.z, math.hypot(vx, vz), math.atan2(vz, vx)])
    return x, time_to_ns(msg.header.stamp)


def odometry_to_map_state(msg: Odometry) -> tuple[np.ndarray, np.ndarray, int]:
    """Odometry in a local ENU map frame (REP 105) -> (position, velocity in the map frame, stamp_ns).

    The twist of nav_msgs/Odometry is expressed in child_frame_id (the body); it is rotated into the
    map frame by the pose's orientation (core.leg.rotate)."""
    from ..core.mission.leg import rotate

    p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist.linear
    velocity = rotate([q.x, q.y, q.z, q.w], [v.x, v.y, v.z])
    return np.array([p.x, p.y, p.z]), velocity, time_to_ns(msg.header.stamp)


def map_state_to_odometry(r, v_map, yaw: float, stamp_ns: int) -> Odometry:
    """Map-frame position r (E, N, U) and velocity v_map -> Odometry in MAP_FRAME, oriented by yaw,
    with the twist in base_link as nav_msgs/Odometry defines it (inverse of odometry_to_map_state)."""
    from ..core.mission.leg import yaw_quaternion

    return map_pose_to_odometry(r, v_map, yaw_quaternion(yaw), stamp_ns)


def map_pose_to_odometry(r, v_map, q, stamp_ns: int) -> Odometry:
    """Map-frame position r, velocity v_map and orientation q = [x, y, z, w] (body -> map) -> Odometry in
    MAP_FRAME with the twist in base_link."""
    from ..core.mission.leg import rotate

    v_body = rotate([-q[0], -q[1], -q[2], q[3]], v_map)
    msg = Odometry()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = MAP_FRAME
    msg.child_frame_id = BODY_FRAME
    p = msg.pose.pose.position
    p.x, p.y, p.z = (float(c) for c in r)
    o = msg.pose.pose.orientation
    o.x, o.y, o.z, o.w = (float(c) for c in q)
    t = msg.twist.twist.linear
    t.x, t.y, t.z = (float(c) for c in v_body)
    return msg


def range_to_msg(distance_m: float, min_m: float, max_m: float, stamp_ns: int, infrared: bool = True,
                 field_of_view_rad: float = 0.05) -> Range:
    """An autopilot's downward range reading (m) -> sensor_msgs/Range in the main beam's frame
    (RANGE_FRAMES[0]: the terrain estimator fuses it as it does the sim's main beam)."""
    msg = Range()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = RANGE_FRAMES[0]
    msg.radiation_type = Range.INFRARED if infrared else Range.ULTRASOUND
    msg.field_of_view = float(field_of_view_rad)
    msg.min_range, msg.max_range, msg.range = float(min_m), float(max_m), float(distance_m)
    return msg


# --- truth-model extra states ---------------------------------------------------------------
def truth_state_to_msg(names, values, stamp_ns: int) -> JointState:
    """Named extra states of the truth model -> JointState (name[], position[]), frame base_link."""
    msg = JointState()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = BODY_FRAME
    msg.name = [str(n) for n in names]
    msg.position = [float(v) for v in values]
    return msg


def msg_to_truth_state(msg: JointState) -> tuple[dict, int]:
    """JointState -> ({name: value}, stamp_ns)."""
    return dict(zip(msg.name, (float(v) for v in msg.position))), time_to_ns(msg.header.stamp)


# --- range sensor ----------------------------------------------------------------------------
# The frame of each beam (core RangeReading.beam): body-fixed, x along the beam (at range.mount_angle_rad and
# range.forward_angle_rad from nadir at the held attitude, forward positive).
RANGE_FRAMES = ("tfnmpc_range", "tfnmpc_range_forward")
RANGE_FIELD_OF_VIEW_RAD = 0.003  # a laser's beam divergence: the footprint is a point at these ranges


def reading_to_range(reading, sensor) -> Range:
    """A core RangeReading (stamp, beam, range) -> sensor_msgs/Range with the limits of range.* `sensor`."""
    msg = Range()
    msg.header.stamp = ns_to_time(reading.stamp_ns)
    msg.header.frame_id = RANGE_FRAMES[reading.beam]
    msg.radiation_type = Range.INFRARED
    msg.field_of_view = RANGE_FIELD_OF_VIEW_RAD
    msg.min_range, msg.max_range = float(sensor.min_range_m), float(sensor.max_range_m)
    msg.range = float(reading.range_m)
    msg.variance = float(sensor.noise_m) ** 2
    return msg


def range_to_reading(msg: Range):
    """sensor_msgs/Range -> a core RangeReading; ValueError for a frame that is none of RANGE_FRAMES."""
    from ..core.terrain.estimator import RangeReading

    if msg.header.frame_id not in RANGE_FRAMES:
        raise ValueError(f"range frame {msg.header.frame_id!r} is none of {RANGE_FRAMES}")
    return RangeReading(time_to_ns(msg.header.stamp), RANGE_FRAMES.index(msg.header.frame_id), float(msg.range))


# --- command / thrust -------------------------------------------------------------------------
def vector_to_wrench(v, stamp_ns: int, frame_id: str = BODY_FRAME) -> WrenchStamped:
    """[a, b] -> WrenchStamped with force.x = a, force.z = b (N)."""
    msg = WrenchStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.wrench.force.x = float(v[0])
    msg.wrench.force.z = float(v[1])
    return msg


def wrench_to_vector(msg: WrenchStamped) -> tuple[np.ndarray, int]:
    return np.array([msg.wrench.force.x, msg.wrench.force.z]), time_to_ns(msg.header.stamp)


def pitch_to_quaternion(theta: float, stamp_ns: int) -> QuaternionStamped:
    """Pitch theta (rad, nose up) -> QuaternionStamped in tfnmpc_path: a rotation by theta about -y."""
    msg = QuaternionStamped()
    msg.header.stamp = ns_to_time(stamp_ns)
    msg.header.frame_id = PATH_FRAME
    msg.quaternion.y = -math.sin(0.5 * float(theta))
    msg.quaternion.w = math.cos(0.5 * float(theta))
    return msg


def quaternion_to_pitch(msg: QuaternionStamped) -> tuple[float, int]:
    """QuaternionStamped -> (pitch theta in rad, nose up; stamp_ns): the rotation's angle about -y
    (a roll or yaw part, which this longitudinal guidance never commands, is ignored)."""
    q = msg.quaternion
    return -2.0 * math.atan2(q.y, q.w), time_to_ns(msg.header.stamp)


# --- paths ------------------------------------------------------------------------------------
def profile_to_path(p_x, h, stamps_ns, frame_id: str = PATH_FRAME) -> Path:
    """Points (p_x, 0, h) in the path frame; `stamps_ns` one per point or a single header stamp."""
    p_x = np.asarray(p_x, dtype=float).reshape(-1)
    h = np.asarray(h, dtype=float).reshape(-1)
    stamps = np.broadcast_to(np.asarray(stamps_ns, dtype=np.int64), p_x.shape)
    msg = Path()
    msg.header.frame_id = frame_id
    msg.header.stamp = ns_to_time(int(stamps[0]) if stamps.size else 0)
    for x, z, t in zip(p_x, h, stamps):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.header.stamp = ns_to_time(int(t))
        pose.pose.position.x = float(x)
        pose.pose.position.z = float(z)
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


class PathBuffer:
    """A Path of poses allocated once and refilled in place: the same message as `profile_to_path`
    for a publisher of a fixed-size profile at 10 Hz (the guidance's predicted path), at a fraction of
    the cost (no message construction per tick; rclpy serializes on publish, so reuse is safe)."""

    def __init__(self, n: int, frame_id: str = PATH_FRAME):
        self.msg = profile_to_path(np.zeros(n), np.zeros(n), 0, frame_id)
        self._stamps = [pose.header.stamp for pose in self.msg.poses]
        self._points = [pose.pose.position for pose in self.msg.poses]

    def fill(self, p_x, h, stamps_ns) -> Path:
        if len(p_x) != len(self._points):
            raise ValueError(f"PathBuffer of {len(self._points)} poses given {len(p_x)} points")
        for point, stamp, x, z, t in zip(self._points, self._stamps, np.asarray(p_x, float).tolist(),
                                         np.asarray(h, float).tolist(), np.asarray(stamps_ns).tolist()):
            point.x, point.z = x, z
            stamp.sec, stamp.nanosec = divmod(int(t), 1_000_000_000)
        self.msg.header.stamp = self._stamps[0]
        return self.msg


def path_to_points(msg: Path) -> np.ndarray:
    """(K, 3) positions of a Path's poses."""
    return np.array([[p.pose.position.x, p.pose.position.y, p.pose.position.z] for p in msg.poses],
                    dtype=float).reshape(-1, 3)


def waypoints_to_path(waypoints, frame_id: str = "dem") -> Path:
    """(K, 2) DEM-coordinate waypoints -> Path for /tfnmpc/set_path (position.x/.y)."""
    msg = Path()
    msg.header.frame_id = frame_id
    for x, y in np.asarray(waypoints, dtype=float).reshape(-1, 2):
        pose = PoseStamped()
        pose.header.frame_id = frame_id
        pose.pose.position.x = float(x)
        pose.pose.position.y = float(y)
        pose.pose.orientation.w = 1.0
        msg.poses.append(pose)
    return msg


# --- terrain model ----------------------------------------------------------------------------
_MODEL_LABELS = ["length_m", "clearance_m", "coefficients"]
_FLOOR_LABELS = ["floor_spacing_m", "floor"]
_LEG_LABELS = ["map_origin", "leg_en_m"]
_DATUM_LABELS = ["vertical_datum"]
_DEM_LABELS = ["dem_profile"]
# Every layout a terrain model message has had: older bags stay decodable.
_LAYOUTS = (_MODEL_LABELS, _MODEL_LABELS + _FLOOR_LABELS, _MODEL_LABELS + _FLOOR_LABELS + _LEG_LABELS,
            _MODEL_LABELS + _FLOOR_LABELS + _LEG_LABELS + _DATUM_LABELS,
            _MODEL_LABELS + _FLOOR_LABELS + _LEG_LABELS + _DATUM_LABELS + _DEM_LABELS)


def encode_terrain_model(length_m: float, clearance_m: float, coefficients, floor=None,
                         leg=None, vertical_datum: str | None = None, dem_profile=None) -> Float64MultiArray:
    """data = [L, h_c, c_0 .. c_n], then with a clearance floor (core.floor.FloorProfile)
    [ds, F_0 .. F_{K-1}], then with the path in the map frame (`leg` = (origin (x0, y0, h_0), vertices
    (J, 2) east/north in metres)) [x0, y0, h_0, E_0, N_0 .. E_{J-1}, N_{J-1}], then with the vertical
    datum the model (and h_0) is in [code] (core/terrain/datum.py DATUM_CODES: 0 undeclared, 1 WGS 84
    ellipsoid, 2 EGM96 geoid, 3 another datum, named on /diagnostics), then with `dem_profile` the DEM's
    elevation at the floor's samples [d_0 .. d_{K-1}] (the terrain estimator's prior); labelled layout dims.
    Model, floor and path geometry travel in one message, so a subscriber always switches all at once."""
    from ..core.terrain.datum import datum_code

    c = [float(v) for v in np.asarray(coefficients, dtype=float).reshape(-1)]
    groups = [("length_m", [float(length_m)]), ("clearance_m", [float(clearance_m)]), ("coefficients", c)]
    if floor is not None:
        groups += [("floor_spacing_m", [float(floor.spacing_m)]), ("floor", [float(v) for v in floor.values])]
    if leg is not None:
        if floor is None:
            raise ValueError("a terrain model with a map-frame path needs its floor too")
        origin, vertices = leg
        groups += [("map_origin", [float(v) for v in origin]),
                   ("leg_en_m", [float(v) for v in np.asarray(vertices, dtype=float).reshape(-1)])]
    if vertical_datum is not None:
        if leg is None:
            raise ValueError("a terrain model with a vertical datum needs its floor and map-frame path too")
        groups += [("vertical_datum", [float(datum_code(vertical_datum))])]
    if dem_profile is not None:
        d = [float(v) for v in np.asarray(dem_profile, dtype=float).reshape(-1)]
        if vertical_datum is None or len(d) != len(floor.values):
            raise ValueError("a terrain model's DEM profile needs the vertical datum and one value per floor sample")
        groups += [("dem_profile", d)]
    msg = Float64MultiArray()
    total = sum(len(v) for _l, v in groups)
    for label, values in groups:
        msg.layout.dim.append(MultiArrayDimension(label=label, size=len(values), stride=total))
        total -= len(values)
    msg.layout.data_offset = 0
    msg.data = [v for _l, values in groups for v in values]
    return msg


def _terrain_layout(msg: Float64MultiArray) -> dict[str, np.ndarray]:
    """{label: values} of a terrain model message; ValueError naming what is wrong."""
    labels = [d.label for d in msg.layout.dim]
    if labels not in _LAYOUTS:
        raise ValueError(f"terrain model layout labels must be {_MODEL_LABELS} (+ {_FLOOR_LABELS} "
                         f"(+ {_LEG_LABELS})), got {labels}")
    data = np.asarray(msg.data, dtype=float)
    sizes = [int(d.size) for d in msg.layout.dim]
    if sizes[2] < 1 or data.size != sum(sizes) or sizes[:2] != [1, 1] or (len(sizes) > 3 and sizes[3] != 1):
        raise ValueError(f"terrain model has {data.size} values, layout says {dict(zip(labels, sizes))}")
    if len(sizes) > 5 and (sizes[5] != 3 or sizes[6] < 4 or sizes[6] % 2):
        raise ValueError(f"terrain model map_origin needs 3 values and leg_en_m an even count >= 4, "
                         f"got {sizes[5]} and {sizes[6]}")
    if len(sizes) > 7 and sizes[7] != 1:
        raise ValueError(f"terrain model vertical_datum needs 1 value, got {sizes[7]}")
    if len(sizes) > 8 and sizes[8] != sizes[4]:
        raise ValueError(f"terrain model dem_profile needs one value per floor sample ({sizes[4]}), got {sizes[8]}")
    if not np.all(np.isfinite(data)) or data[0] <= 0:
        raise ValueError(f"terrain model must be finite with L > 0, got L = {data[0]}")
    out, i = {}, 0
    for label, n in zip(labels, sizes):
        out[label] = data[i:i + n].copy()
        i += n
    return out


def decode_terrain_model(msg: Float64MultiArray) -> tuple[float, float, np.ndarray]:
    """Inverse of encode_terrain_model -> (L, h_c, c). Raises ValueError if malformed."""
    d = _terrain_layout(msg)
    return float(d["length_m"][0]), float(d["clearance_m"][0]), d["coefficients"]


def decode_terrain_floor(msg: Float64MultiArray):
    """The clearance floor (core.floor.FloorProfile) of a terrain model message, or None if it has none."""
    from ..core.terrain.floor import FloorProfile

    d = _terrain_layout(msg)
    if "floor" not in d:
        return None
    return FloorProfile(spacing_m=float(d["floor_spacing_m"][0]), values=d["floor"], length_m=float(d["length_m"][0]))


def decode_terrain_datum(msg: Float64MultiArray) -> str | None:
    """The vertical datum of a terrain model message ('' undeclared, ellipsoid, egm96, other), None for a
    message from before the datum was sent."""
    from ..core.terrain.datum import datum_of_code

    d = _terrain_layout(msg)
    return datum_of_code(float(d["vertical_datum"][0])) if "vertical_datum" in d else None


def decode_terrain_origin(msg: Float64MultiArray) -> tuple[float, float, float] | None:
    """The map origin (x0, y0 in DEM coordinates, h_0) of a terrain model message, None if it has none."""
    d = _terrain_layout(msg)
    return tuple(float(v) for v in d["map_origin"]) if "map_origin" in d else None


def decode_terrain_dem_profile(msg: Float64MultiArray) -> np.ndarray | None:
    """The DEM's elevation at the floor's samples of a terrain model message, None if it has none."""
    d = _terrain_layout(msg)
    return d.get("dem_profile")


def decode_terrain_leg(msg: Float64MultiArray):
    """The path in the map frame (core.leg.Leg, p_x scaled to the model's L), or None if it has none."""
    from ..core.mission.leg import Leg

    d = _terrain_layout(msg)
    if "leg_en_m" not in d:
        return None
    origin = d["map_origin"]
    return Leg(d["leg_en_m"].reshape(-1, 2), origin_altitude_m=float(origin[2]), name="terrain model path",
               path_length_m=float(d["length_m"][0]))


# --- diagnostics ------------------------------------------------------------------------------
OK, WARN, ERROR, STALE = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR, DiagnosticStatus.STALE


def _fmt(value) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def diagnostic_status(name: str, level, message: str, values: dict) -> DiagnosticStatus:
    """One status named `name`, its values as strings (floats in full precision)."""
    status = DiagnosticStatus(level=level, name=name, message=message, hardware_id="tfnmpc")
    status.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return status


def diagnostic(name: str, level, message: str, values: dict, stamp_ns: int) -> DiagnosticArray:
    """A DiagnosticArray with one status named `name` (e.g. tfnmpc/guidance)."""
    arr = DiagnosticArray()
    arr.header.stamp = ns_to_time(stamp_ns)
    arr.status = [diagnostic_status(name, level, message, values)]
    return arr


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}
