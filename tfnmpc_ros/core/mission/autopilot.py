"""The guidance's side of an autopilot link, without ROS and without MAVLink's library: where a
position report lies in the map frame, which altitude it is in, when setpoints may be streamed, what is
rejected, and what setpoint goes out.

Math names:
  lat, lon     WGS 84 latitude and longitude (degrees)
  E, N, U      the map frame (REP 105 ENU, metres) about the terrain server's map origin
  H            height above mean sea level: MAVLink's AMSL altitude, taken as EGM96 geoid heights
  h            altitude in the terrain model's vertical datum (core/terrain/datum.py); z = h - h_0
  N_g          EGM96 geoid height (core/terrain/geoid.py): h = H + N_g when the model is ellipsoidal
  v_NED        velocity north, east, down (m/s), MAVLink's order; v_map = (v_E, v_N, -v_D)
  phi, theta, psi   roll, pitch, yaw of the body (FRD) in NED (rad), as ATTITUDE reports them
  T, tau       a thrust (N) and the normalised throttle 0..1 of SET_ATTITUDE_TARGET

Datums: MAVLink's altitudes (GLOBAL_POSITION_INT.alt, SET_POSITION_TARGET_GLOBAL_INT in
MAV_FRAME_GLOBAL_INT) are above mean sea level; an autopilot takes them from its GNSS receiver's geoid
model, EGM96 here. The terrain model's heights are in `terrain.altitude_datum` (or the DEM's own, when
that is empty): EGM96 needs no conversion, the ellipsoid adds N_g, an undeclared datum is taken as
mean sea level (the terrain server warns), any other datum cannot be flown over MAVLink (an error
naming it). Terrain-relative altitudes are h - the DEM's elevation below the point, the DEM converted
into the model's datum as the terrain server does it.

The gate (StreamGate): setpoints stream only while the link is up, the vehicle armed and in the mode
named by the setting (the guided / offboard mode); with `prestream` also while armed in another mode
(PX4 accepts the offboard mode only once a setpoint stream is running). Never while disarmed. The link
is lost when no HEARTBEAT arrived for link_timeout_s; then nothing is sent, and the vehicle is left to
its autopilot's own failsafe.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..terrain.datum import EGM96, ELLIPSOID, DatumError, describe
from ..terrain.dem import Dem

MAX_ALTITUDE_M = 20000.0       # beyond: not a flight altitude (AMSL, either sign)
MAX_SPEED_MPS = 200.0          # beyond: not this vehicle's speed
INT32_UNKNOWN = 2**31 - 1      # MAVLink's "unknown" for int32 position fields
DOWNWARD = 25                  # MAV_SENSOR_ROTATION_PITCH_270: a range sensor facing down
FRAME_GLOBAL_INT = 5           # MAV_FRAME_GLOBAL_INT: altitude above mean sea level
FRAME_TERRAIN_INT = 11         # MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: altitude above the terrain
ALTITUDE_FRAMES = {"amsl": FRAME_GLOBAL_INT, "terrain": FRAME_TERRAIN_INT}
# Links, in the order the gate decides them
NO_LINK, LINK_LOST, DISARMED, OTHER_MODE, PRESTREAM, STREAMING = (
    "no_link", "link_lost", "disarmed", "other_mode", "prestream", "streaming")


class MessageRejected(ValueError):
    """A message that is malformed or out of range; `reason` is the counter it goes to."""

    def __init__(self, reason: str, detail: str):
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


# --- frames ---------------------------------------------------------------------------------------
class GeoFrame:
    """WGS 84 lon/lat <-> the map frame about `origin` (x0, y0 in DEM coordinates, h_0), through the DEM's
    own local frame (dem.LocalFrame), so a position means the same as in the terrain server's map."""

    def __init__(self, dem: Dem, origin):
        self.dem = dem
        self.origin = tuple(float(v) for v in origin)
        self.local = dem.local_frame(self.origin[0], self.origin[1])
        self._to_dem = self._from_dem = None
        if not dem.geographic:
            import pyproj

            from .area_file import dem_crs

            crs = dem_crs(dem)
            if crs is None:
                raise DatumError(f"{dem.source}: the DEM has no CRS, so MAVLink's lat/lon cannot be placed on it")
            self._to_dem = pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)
            self._from_dem = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)

    def dem_xy(self, lat, lon):
        if self._to_dem is None:
            return np.asarray(lon, float), np.asarray(lat, float)
        return tuple(np.asarray(v) for v in self._to_dem.transform(np.asarray(lon, float), np.asarray(lat, float)))

    def to_map(self, lat, lon) -> tuple[np.ndarray, np.ndarray]:
        """(E, N) in metres of a WGS 84 position."""
        return self.local.forward(*self.dem_xy(lat, lon))

    def to_latlon(self, east_m, north_m) -> tuple[np.ndarray, np.ndarray]:
        """(lat, lon) in degrees of a map-frame position."""
        x, y = self.local.inverse(east_m, north_m)
        if self._from_dem is not None:
            x, y = self._from_dem.transform(x, y)
        return np.asarray(y, float), np.asarray(x, float)

    def terrain_height(self, lat, lon) -> np.ndarray:
        """The DEM's elevation (in its converted datum, the model's) below a WGS 84 position."""
        return self.dem.elevation_at(*self.dem_xy(lat, lon))


def velocity_ned_to_map(v_ned) -> np.ndarray:
    v = np.asarray(v_ned, float)
    return np.array([v[1], v[0], -v[2]])


def velocity_map_to_ned(v_map) -> np.ndarray:
    v = np.asarray(v_map, float)
    return np.array([v[1], v[0], -v[2]])


def body_quaternion(roll: float, pitch: float, yaw_ned: float) -> np.ndarray:
    """[x, y, z, w] of the body (x forward, y left, z up, REP 103) in the map (ENU), from the FRD body's
    roll, pitch and yaw in NED: the same roll, pitch of the opposite sign (about the left axis), yaw
    pi/2 - psi (from east, counter-clockwise)."""
    half = 0.5 * np.array([roll, -pitch, 0.5 * math.pi - yaw_ned])
    cr, cp, cy = np.cos(half)
    sr, sp, sy = np.sin(half)
    # q = q_z(yaw) q_y(pitch) q_x(roll)
    return np.array([sr * cp * cy - cr * sp * sy, cr * sp * cy + sr * cp * sy,
                     cr * cp * sy - sr * sp * cy, cr * cp * cy + sr * sp * sy])


# --- datums ---------------------------------------------------------------------------------------
def check_model_datum(model_datum: str) -> str:
    """The warning for a model datum MAVLink's AMSL can be converted to ('' if none); DatumError if none."""
    if model_datum in (EGM96, ELLIPSOID):
        return ""
    if model_datum in ("", "undeclared"):
        return ("the terrain model's vertical datum is undeclared: MAVLink's AMSL altitudes are taken to be in "
                "the DEM's heights, without conversion")
    raise DatumError(f"the terrain model's heights are {describe(model_datum)}; MAVLink's AMSL altitudes "
                     f"({describe(EGM96)}) cannot be converted into them (set terrain.altitude_datum to "
                     "egm96 or ellipsoid)")


def amsl_to_model(H, lat, lon, model_datum: str) -> np.ndarray:
    """MAVLink's AMSL altitude -> the model's datum (module docstring)."""
    if model_datum == ELLIPSOID:
        from ..terrain.geoid import egm96_height_m

        return np.asarray(H, float) + egm96_height_m(lat, lon)
    return np.asarray(H, float)


def model_to_amsl(h, lat, lon, model_datum: str) -> np.ndarray:
    """Inverse of amsl_to_model."""
    if model_datum == ELLIPSOID:
        from ..terrain.geoid import egm96_height_m

        return np.asarray(h, float) - egm96_height_m(lat, lon)
    return np.asarray(h, float)


# --- thrust curve ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class ThrustCurve:
    """Thrust (N) -> throttle 0..1, linear between the points (thrust_n increasing, throttle
    non-decreasing in [0, 1]), clamped at the ends. A propeller at a fixed airspeed gives a thrust that
    grows with the square of its speed, so throttle ~ sqrt(T / T_max) is the usual first guess; measure it
    on a thrust stand and give the points."""

    thrust_n: tuple
    throttle: tuple

    def __post_init__(self) -> None:
        T, tau = np.asarray(self.thrust_n, float), np.asarray(self.throttle, float)
        if T.size < 2 or T.shape != tau.shape:
            raise ValueError(f"thrust curve needs >= 2 points of thrust and throttle alike, got {T.size} and "
                             f"{tau.size}")
        if not (np.all(np.isfinite(T)) and np.all(np.isfinite(tau))):
            raise ValueError("thrust curve points must be finite")
        if np.any(np.diff(T) <= 0):
            raise ValueError(f"thrust curve thrusts must increase, got {T.tolist()}")
        if np.any(np.diff(tau) < 0) or tau.min() < 0 or tau.max() > 1:
            raise ValueError(f"thrust curve throttles must be non-decreasing in [0, 1], got {tau.tolist()}")

    def __call__(self, thrust_n: float) -> float:
        return float(np.interp(thrust_n, self.thrust_n, self.throttle))


def square_root_curve(max_thrust_n: float, points: int = 5) -> tuple[tuple, tuple]:
    """(thrust_n, throttle) points of throttle = sqrt(T / T_max): the default curve."""
    tau = np.linspace(0.0, 1.0, points)
    return tuple(float(v) for v in max_thrust_n * tau ** 2), tuple(float(v) for v in tau)


# --- the gate -------------------------------------------------------------------------------------
@dataclass
class StreamGate:
    """When setpoints may go out (module docstring). Times are seconds of one monotonic clock."""

    guided_mode: str
    link_timeout_s: float
    prestream: bool = False
    armed: bool = False
    mode: str = ""
    last_heartbeat_s: float | None = None
    link_losses: int = 0
    _state: str = NO_LINK

    def heartbeat(self, t_s: float, armed: bool, mode: str) -> None:
        self.last_heartbeat_s, self.armed, self.mode = float(t_s), bool(armed), str(mode)

    def heartbeat_age_s(self, t_s: float) -> float:
        return math.inf if self.last_heartbeat_s is None else t_s - self.last_heartbeat_s

    def state(self, t_s: float) -> str:
        """The gate's state at t_s; a newly lost link is counted once."""
        if self.last_heartbeat_s is None:
            state = NO_LINK
        elif self.heartbeat_age_s(t_s) > self.link_timeout_s:
            state = LINK_LOST
        elif not self.armed:
            state = DISARMED
        elif self.mode.upper() == self.guided_mode.upper():
            state = STREAMING
        else:
            state = PRESTREAM if self.prestream else OTHER_MODE
        if state == LINK_LOST and self._state != LINK_LOST:
            self.link_losses += 1
        self._state = state
        return state

    def open(self, t_s: float) -> bool:
        return self.state(t_s) in (STREAMING, PRESTREAM)


# --- message validation ---------------------------------------------------------------------------
@dataclass(frozen=True)
class GlobalPosition:
    lat: float      # deg
    lon: float      # deg
    H: float        # m above mean sea level
    v_ned: tuple    # m/s


def _finite(message: str, **values) -> None:
    for name, v in values.items():
        if not math.isfinite(v):
            raise MessageRejected("non_finite", f"{message}.{name} = {v}")


def global_position(lat_e7: int, lon_e7: int, alt_mm: int, vx_cms: int, vy_cms: int, vz_cms: int) -> GlobalPosition:
    """GLOBAL_POSITION_INT's fields -> GlobalPosition; MessageRejected when out of range."""
    if lat_e7 == INT32_UNKNOWN or lon_e7 == INT32_UNKNOWN:
        raise MessageRejected("unknown_position", "GLOBAL_POSITION_INT has no position (INT32_MAX)")
    lat, lon, H = lat_e7 * 1e-7, lon_e7 * 1e-7, alt_mm * 1e-3
    if not -90.0 <= lat <= 90.0:
        raise MessageRejected("latitude_out_of_range", f"GLOBAL_POSITION_INT.lat = {lat} deg")
    if not -180.0 <= lon <= 180.0:
        raise MessageRejected("longitude_out_of_range", f"GLOBAL_POSITION_INT.lon = {lon} deg")
    if abs(H) > MAX_ALTITUDE_M:
        raise MessageRejected("altitude_out_of_range", f"GLOBAL_POSITION_INT.alt = {H} m")
    v = (vx_cms * 1e-2, vy_cms * 1e-2, vz_cms * 1e-2)
    if math.hypot(*v) > MAX_SPEED_MPS:
        raise MessageRejected("speed_out_of_range", f"GLOBAL_POSITION_INT velocity {v} m/s")
    return GlobalPosition(lat, lon, H, v)


def attitude(roll: float, pitch: float, yaw: float) -> tuple[float, float, float]:
    _finite("ATTITUDE", roll=roll, pitch=pitch, yaw=yaw)
    if abs(roll) > math.pi + 1e-6 or abs(pitch) > 0.5 * math.pi + 1e-6 or abs(yaw) > 2 * math.pi + 1e-6:
        raise MessageRejected("angle_out_of_range", f"ATTITUDE roll {roll}, pitch {pitch}, yaw {yaw} rad")
    return float(roll), float(pitch), float(yaw)


def airspeed(value: float) -> float:
    _finite("VFR_HUD", airspeed=value)
    if not 0.0 <= value <= MAX_SPEED_MPS:
        raise MessageRejected("speed_out_of_range", f"VFR_HUD.airspeed = {value} m/s")
    return float(value)


def distance(current_cm: int, min_cm: int, max_cm: int, orientation: int) -> tuple[float, float, float]:
    """DISTANCE_SENSOR -> (distance, min, max) in m; only a downward sensor measures height above ground."""
    if orientation != DOWNWARD:
        raise MessageRejected("wrong_frame", f"DISTANCE_SENSOR.orientation = {orientation}, not downward "
                                             f"({DOWNWARD}, MAV_SENSOR_ROTATION_PITCH_270)")
    if not 0 <= min_cm < max_cm:
        raise MessageRejected("out_of_range", f"DISTANCE_SENSOR min {min_cm} cm, max {max_cm} cm")
    if not min_cm <= current_cm <= max_cm:
        raise MessageRejected("out_of_range", f"DISTANCE_SENSOR.current_distance = {current_cm} cm outside "
                                              f"[{min_cm}, {max_cm}]")
    return current_cm * 1e-2, min_cm * 1e-2, max_cm * 1e-2


def target_frame(frame: int, expected: int) -> None:
    """POSITION_TARGET_GLOBAL_INT, the autopilot's echo of the target it flies: in the frame sent?"""
    if frame != expected:
        raise MessageRejected("wrong_frame", f"POSITION_TARGET_GLOBAL_INT.coordinate_frame = {frame}, the "
                                             f"setpoints are sent in {expected}")


@dataclass
class RejectCounts:
    """Rejected messages by message type and reason."""

    counts: dict = field(default_factory=dict)

    def add(self, message: str, reason: str) -> None:
        key = f"{message}.{reason}"
        self.counts[key] = self.counts.get(key, 0) + 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())


# --- the setpoint ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class Setpoint:
    """What goes to the autopilot: a position on the path, its altitude, the velocity along the prediction."""

    p_x: float            # m along the path
    h: float              # m, model datum
    lat: float
    lon: float
    altitude_m: float     # in the frame sent: AMSL, or above the terrain
    v_ned: tuple          # m/s, feed-forward
    a_ned: tuple          # m/s^2, feed-forward
    frame: int            # MAV_FRAME_*_INT


@dataclass(frozen=True)
class PathPoint:
    """A point of a predicted trajectory with its rates along the path (m, m/s, m/s^2)."""

    p_x: float
    h: float
    v_x: float
    v_h: float
    a_x: float
    a_h: float


def along_prediction(t_ns: int, stamps_ns, p_x, h) -> PathPoint:
    """The predicted trajectory (its points' stamps, p_x, h) at time t_ns, held at its ends: linear between
    its points; the acceleration from the slopes of the interval holding t and the next one, the velocity
    the interval's slope corrected by it to the time t."""
    t = (np.asarray(stamps_ns, dtype=np.int64) - int(stamps_ns[0])) * 1e-9
    if t.size < 3 or np.any(np.diff(t) <= 0):
        raise ValueError("a predicted trajectory needs >= 3 points with increasing stamps")
    p_x, h = np.asarray(p_x, float), np.asarray(h, float)
    s = min(max((int(t_ns) - int(stamps_ns[0])) * 1e-9, 0.0), float(t[-1]))
    i = min(int(np.searchsorted(t, s, side="right")) - 1, t.size - 2)
    dt = np.diff(t)
    slope = np.column_stack([np.diff(p_x), np.diff(h)]) / dt[:, None]
    j = min(i, t.size - 3)  # the pair of intervals j, j + 1
    accel = (slope[j + 1] - slope[j]) / (0.5 * (dt[j] + dt[j + 1]))
    velocity = slope[i] + accel * (s - t[i] - 0.5 * dt[i])
    return PathPoint(float(p_x[i] + slope[i, 0] * (s - t[i])), float(h[i] + slope[i, 1] * (s - t[i])),
                     float(velocity[0]), float(velocity[1]), float(accel[0]), float(accel[1]))


def setpoint(leg, geo: GeoFrame, model_datum: str, frame: str, point: PathPoint) -> Setpoint:
    """The Setpoint of a predicted point on the leg (core/mission/leg.Leg)."""
    east, north = leg.point_at(point.p_x)
    lat, lon = (float(v) for v in geo.to_latlon(east, north))
    tangent = leg.t[leg._segment(point.p_x)]
    v_map = np.array([*(point.v_x / leg.kappa * tangent), point.v_h])
    a_map = np.array([*(point.a_x / leg.kappa * tangent), point.a_h])
    if frame == "terrain":
        altitude = point.h - float(geo.terrain_height(lat, lon))
    else:
        altitude = float(model_to_amsl(point.h, lat, lon, model_datum))
    return Setpoint(p_x=point.p_x, h=point.h, lat=lat, lon=lon, altitude_m=altitude,
                    v_ned=tuple(float(v) for v in velocity_map_to_ned(v_map)),
                    a_ned=tuple(float(v) for v in velocity_map_to_ned(a_map)), frame=ALTITUDE_FRAMES[frame])
