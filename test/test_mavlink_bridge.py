"""The MAVLink bridge over UDP loopback against a scripted autopilot (pymavlink on a free port of 127.0.0.1):
the message set, masks, frames and datum of the setpoints, arming and mode gating, link loss, malformed
messages. Wall-clock bounds are generous multiples of the periods; the rest is ordering and counts."""

import math
import os
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from ros_helpers import NO_VERDICT, add, ros_context  # noqa: E402

from tfnmpc_ros.core.mission import autopilot as ap  # noqa: E402
from tfnmpc_ros.core.terrain.geoid import egm96_height_m  # noqa: E402
from tfnmpc_ros.nodes import convert as cv  # noqa: E402

M = mavutil.mavlink
GUIDED_PLANE = 15  # ArduPlane's GUIDED custom mode; 12 LOITER


class Autopilot:
    """A scripted autopilot on udpin:127.0.0.1:<free port>: heartbeats on demand, records what arrives."""

    def __init__(self):
        self.link = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
        self.port = self.link.port.getsockname()[1]
        self.armed, self.custom = False, GUIDED_PLANE
        self.got = []          # (monotonic time, message)
        self.beating = True
        self._next = 0.0

    def heartbeat(self):
        flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (M.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
        self.link.mav.heartbeat_send(M.MAV_TYPE_VTOL_TILTROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA, flags, self.custom,
                                     M.MAV_STATE_ACTIVE)
        return time.monotonic()

    def pump(self):
        now = time.monotonic()
        if self.beating and now >= self._next and self.link.clients:
            self.heartbeat()
            self._next = now + 0.25
        while (msg := self.link.recv_match(blocking=False)) is not None:
            self.got.append((time.monotonic(), msg))

    def setpoints(self, after=-math.inf):
        return [(t, m) for t, m in self.got if m.get_type() == "SET_POSITION_TARGET_GLOBAL_INT" and t > after]


@pytest.fixture()
def rig():
    from rclpy.qos import QoSProfile

    from tfnmpc_ros.nodes.mavlink_bridge import MavlinkBridge
    from tfnmpc_ros.nodes.terrain_server import TerrainServer

    pilot = Autopilot()
    with ros_context() as (ctx, ex, nodes):
        datum = {"terrain.altitude_datum": "ellipsoid"}
        ts = add(ex, nodes, TerrainServer(context=ctx, parameters={**NO_VERDICT, **datum}))
        bridge = add(ex, nodes, MavlinkBridge(context=ctx, parameters={
            **datum, "node.connection": f"udpout:127.0.0.1:{pilot.port}", "node.request_rate_hz": 0.0}))
        helper = add(ex, nodes, __import__("rclpy").create_node("test_pilot", context=ctx))
        seen = {"diag": [], "odom": [], "range": []}
        from diagnostic_msgs.msg import DiagnosticArray
        from nav_msgs.msg import Odometry, Path
        from sensor_msgs.msg import Range

        def on_diag(m):
            seen["diag"].extend(s for s in m.status if s.name == "tfnmpc/mavlink_bridge")

        helper.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, on_diag, 10)
        helper.create_subscription(Odometry, cv.MAP_ODOMETRY_TOPIC, lambda m: seen["odom"].append(m), cv.SENSOR_QOS)
        helper.create_subscription(Range, cv.RANGE_TOPIC, lambda m: seen["range"].append(m), cv.SENSOR_QOS)
        pred = helper.create_publisher(Path, cv.PREDICTED_PATH_TOPIC, QoSProfile(depth=10))

        def spin(seconds, until=None):
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                if until is not None and until():
                    return True
                ex.spin_once(timeout_sec=0.005)
                pilot.pump()
                if helper.get_clock().now().nanoseconds - rig.pred_ns > 0.1e9:
                    rig.publish_prediction()
            return until() if until is not None else True

        class Rig:
            pred_ns = 0

            @staticmethod
            def publish_prediction():
                now = helper.get_clock().now().nanoseconds
                t = np.arange(21) * 0.1
                Rig.pred_ns = now
                Rig.p0 = 500.0 + 25.0 * (now * 1e-9 % 10.0)
                pred.publish(cv.profile_to_path(Rig.p0 + 25.0 * t, np.full(t.size, 840.0),
                                                now + np.rint(t * 1e9).astype(np.int64)))

        rig = Rig()
        rig.bridge, rig.pilot, rig.seen, rig.spin, rig.ts = bridge, pilot, seen, spin, ts
        assert spin(30.0, lambda: bridge.leg is not None and bool(pilot.link.clients))
        yield rig
    pilot.link.close()


def test_gating_message_set_datum_and_link_loss(rig):
    b, pilot, spin = rig.bridge, rig.pilot, rig.spin
    # disarmed in GUIDED: nothing streams
    assert spin(10.0, lambda: b.withheld.get(ap.DISARMED, 0) >= 10)
    assert pilot.setpoints() == [] and b.sent["setpoints"] == 0
    # armed in LOITER: nothing streams
    pilot.armed, pilot.custom = True, 12
    pilot.heartbeat()
    assert spin(10.0, lambda: b.withheld.get(ap.OTHER_MODE, 0) >= 10)
    assert pilot.setpoints() == []
    # armed in GUIDED: the stream
    pilot.custom = GUIDED_PLANE
    t_on = pilot.heartbeat()
    assert spin(20.0, lambda: len(pilot.setpoints()) >= 30)
    got = pilot.setpoints()
    times = np.array([t for t, _m in got])
    assert np.max(np.diff(times)) < 0.5  # no gap of five periods
    for _t, m in got[5:]:
        assert m.coordinate_frame == M.MAV_FRAME_GLOBAL_INT and m.type_mask == 1024 | 2048
        assert m.target_system == 1 and m.target_component == 1
        lat, lon = m.lat_int * 1e-7, m.lon_int * 1e-7
        # the prediction is level at 840 m above the ellipsoid: AMSL is that minus the geoid height
        assert m.alt == pytest.approx(840.0 - float(egm96_height_m(lat, lon)), abs=0.01)
        east, north = b.geo.to_map(lat, lon)
        assert abs(b.leg.project([east, north, 0.0], [0.0, 0.0, 0.0]).cross_track_m) < 0.05  # on the path
        speed = math.hypot(m.vx, m.vy)
        assert speed == pytest.approx(25.0 / b.leg.kappa, rel=1e-3) and abs(m.vz) < 1e-6
        heading = b.leg.heading_at(500.0)  # ENU: the velocity is along the path
        assert math.atan2(m.vx, m.vy) == pytest.approx(heading, abs=1e-3)
    assert got[0][0] > t_on
    # leaving GUIDED: at most the setpoint of a tick already under way, then none
    pilot.custom = 12
    t_off = pilot.heartbeat()
    spin(1.0)
    late = pilot.setpoints(after=t_off)
    assert len(late) <= 1 and all(t - t_off < 0.1 for t, _m in late)
    # back in GUIDED, then disarmed: the same
    pilot.custom = GUIDED_PLANE
    pilot.heartbeat()
    assert spin(10.0, lambda: len(pilot.setpoints(after=t_off + 1.0)) >= 5)
    pilot.armed = False
    t_disarm = pilot.heartbeat()
    spin(1.0)
    assert len(pilot.setpoints(after=t_disarm)) <= 1
    # link loss: no heartbeat for node.link_timeout_s -> ERROR, nothing sent, counted once
    pilot.armed = True
    pilot.heartbeat()
    assert spin(10.0, lambda: b.gate_state == ap.STREAMING)
    pilot.beating = False
    t_last = pilot.heartbeat()
    assert spin(10.0, lambda: b.gate_state == ap.LINK_LOST)
    detected = time.monotonic()
    assert detected - t_last >= b.settings.link_timeout_s  # never early
    assert detected - t_last < b.settings.link_timeout_s + 1.0  # a tick and a generous margin
    spin(0.5)
    assert pilot.setpoints(after=detected + 0.05) == [] and b.gate.link_losses == 1
    lost = [s for s in rig.seen["diag"] if s.level == cv.ERROR]
    assert lost and "LINK LOST" in lost[-1].message


def test_malformed_messages_are_rejected_and_counted_and_good_ones_converted(rig):
    b, pilot, spin = rig.bridge, rig.pilot, rig.spin
    link = pilot.link.mav
    lat0, lon0 = 36.46, -84.30
    bad, good = 0, 0
    for k in range(5):
        link.global_position_int_send(k, 91 * 10**7, int(lon0 * 1e7), 800_000, 0, 2500, 0, 0, 0)  # lat 91
        link.global_position_int_send(k, int(lat0 * 1e7), -181 * 10**7, 800_000, 0, 2500, 0, 0, 0)
        link.attitude_send(k, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0)
        link.vfr_hud_send(math.nan, 25.0, 90, 50, 800.0, 0.0)
        link.distance_sensor_send(k, 20, 10000, 3000, 0, 0, 0, 0)              # facing forward: wrong frame
        link.position_target_global_int_send(k, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0, 0, 0, 0.0, 0, 0, 0, 0, 0, 0,
                                             0, 0)                              # not the frame sent
        bad += 6
        link.global_position_int_send(k, int(lat0 * 1e7), int(lon0 * 1e7), 800_000, 30_000, 0, 2500, 0, 9000)
        link.distance_sensor_send(k, 20, 10000, 3000, 0, 0, ap.DOWNWARD, 0)
        good += 1
    assert spin(10.0, lambda: b.rejected.total >= bad and len(rig.seen["odom"]) >= good
                and len(rig.seen["range"]) >= good)
    spin(0.3)
    c = b.rejected.counts
    assert b.rejected.total == bad
    assert c == {"GLOBAL_POSITION_INT.latitude_out_of_range": 5, "GLOBAL_POSITION_INT.longitude_out_of_range": 5,
                 "ATTITUDE.non_finite": 5, "VFR_HUD.non_finite": 5, "DISTANCE_SENSOR.wrong_frame": 5,
                 "POSITION_TARGET_GLOBAL_INT.wrong_frame": 5}
    assert len(rig.seen["odom"]) == good and len(rig.seen["range"]) == good
    odom = rig.seen["odom"][-1]
    east, north = b.geo.to_map(lat0, lon0)
    p = odom.pose.pose.position
    assert (p.x, p.y) == pytest.approx((float(east), float(north)), abs=1e-6)
    # AMSL 800 m -> the ellipsoid's 800 + N, relative to the map origin's altitude
    assert p.z == pytest.approx(800.0 + float(egm96_height_m(lat0, lon0)) - b.geo.origin[2], abs=1e-6)
    r, v, _stamp = cv.odometry_to_map_state(odom)
    assert v == pytest.approx([25.0, 0.0, 0.0], abs=1e-6)  # 25 m/s east in NED's vy
    assert rig.seen["range"][-1].range == pytest.approx(30.0)
