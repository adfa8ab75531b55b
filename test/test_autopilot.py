"""The ROS-free parts of the autopilot link (core/mission/autopilot.py) and the loopback vehicle's autopilot
loops (core/vehicle/autopilot_loops.py)."""

import math

import numpy as np
import pytest

from tfnmpc_ros.core.mission import autopilot as ap
from tfnmpc_ros.core.mission.leg import Leg, rotate
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.geoid import egm96_height_m
from tfnmpc_ros.core.terrain.profile import load_terrain_dem
from tfnmpc_ros.core.vehicle.autopilot_loops import AutopilotLoops
from tfnmpc_ros.core.vehicle.simulator import PointMassModel, Simulator


@pytest.fixture(scope="module")
def geo():
    dem, _plan = load_terrain_dem(Config().terrain)
    x0, y0 = -84.30, 36.46
    return ap.GeoFrame(dem, (x0, y0, float(dem.elevation_at(x0, y0))))


def test_the_geo_frame_is_the_dem_local_frame_and_round_trips(geo):
    east, north = geo.to_map(36.47, -84.29)
    assert east > 0 and north > 0 and math.hypot(east, north) < 2000
    lat, lon = geo.to_latlon(east, north)
    assert abs(lat - 36.47) < 1e-9 and abs(lon + 84.29) < 1e-9
    assert np.allclose(geo.local.forward(-84.29, 36.47), (east, north))


def test_amsl_is_converted_into_the_models_datum_by_the_geoid_height():
    lat, lon = 36.46, -84.30
    N = float(egm96_height_m(lat, lon))
    assert -40 < N < -20  # Tennessee: the geoid lies below the ellipsoid
    assert float(ap.amsl_to_model(500.0, lat, lon, "ellipsoid")) == pytest.approx(500.0 + N)
    assert float(ap.model_to_amsl(500.0 + N, lat, lon, "ellipsoid")) == pytest.approx(500.0)
    assert float(ap.amsl_to_model(500.0, lat, lon, "egm96")) == 500.0
    assert ap.check_model_datum("egm96") == "" and "undeclared" in ap.check_model_datum("")
    with pytest.raises(ap.DatumError, match="NAVD88"):
        ap.check_model_datum("NAVD88 height (EPSG:5703)")


def test_velocities_and_attitude_go_from_ned_to_enu():
    assert ap.velocity_ned_to_map([1.0, 2.0, -3.0]).tolist() == [2.0, 1.0, 3.0]
    assert ap.velocity_map_to_ned(ap.velocity_ned_to_map([1.0, 2.0, -3.0])).tolist() == [1.0, 2.0, -3.0]
    # nose up 0.1 rad, heading north-east (NED yaw pi/4): the body's x axis points up and north-east
    q = ap.body_quaternion(0.0, 0.1, math.pi / 4)
    nose = rotate(q, [1.0, 0.0, 0.0])
    assert nose[2] == pytest.approx(math.sin(0.1)) and nose[0] == pytest.approx(nose[1])
    left = rotate(ap.body_quaternion(0.2, 0.0, 0.0), [0.0, 1.0, 0.0])  # heading north, right wing down
    assert left[2] > 0  # the left wing goes up


def test_the_thrust_curve_interpolates_and_is_validated():
    curve = ap.ThrustCurve(*ap.square_root_curve(75.0))
    assert curve(0.0) == 0.0 and curve(75.0) == 1.0 and curve(100.0) == 1.0
    assert curve(75.0 / 4) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="increase"):
        ap.ThrustCurve((0.0, 10.0, 5.0), (0.0, 0.5, 1.0))
    with pytest.raises(ValueError, match="throttles"):
        ap.ThrustCurve((0.0, 10.0), (0.0, 1.5))


def test_the_gate_opens_only_armed_in_the_guided_mode_and_closes_on_link_loss():
    g = ap.StreamGate("GUIDED", link_timeout_s=1.2)
    assert g.state(0.0) == ap.NO_LINK and not g.open(0.0)
    g.heartbeat(0.0, armed=False, mode="GUIDED")
    assert g.state(0.1) == ap.DISARMED
    g.heartbeat(1.0, armed=True, mode="LOITER")
    assert g.state(1.1) == ap.OTHER_MODE
    g.heartbeat(2.0, armed=True, mode="guided")
    assert g.open(2.1) and g.open(3.19)
    assert g.state(3.21) == ap.LINK_LOST and not g.open(3.3) and g.link_losses == 1
    assert g.state(5.0) == ap.LINK_LOST and g.link_losses == 1  # counted once
    g.heartbeat(6.0, armed=True, mode="GUIDED")
    assert g.open(6.0)
    pre = ap.StreamGate("OFFBOARD", 1.2, prestream=True)
    pre.heartbeat(0.0, armed=True, mode="POSCTL")
    assert pre.state(0.1) == ap.PRESTREAM
    pre.heartbeat(0.2, armed=False, mode="POSCTL")
    assert not pre.open(0.3)  # never while disarmed


@pytest.mark.parametrize("fields, reason", [
    ((91 * 10**7, 0, 0, 0, 0, 0), "latitude_out_of_range"),
    ((0, -181 * 10**7, 0, 0, 0, 0), "longitude_out_of_range"),
    ((ap.INT32_UNKNOWN, 0, 0, 0, 0, 0), "unknown_position"),
    ((0, 0, 30_000_000, 0, 0, 0), "altitude_out_of_range"),
    ((0, 0, 0, 30000, 0, 0), "speed_out_of_range"),
])
def test_bad_positions_are_rejected_with_their_reason(fields, reason):
    with pytest.raises(ap.MessageRejected) as exc:
        ap.global_position(*fields)
    assert exc.value.reason == reason


def test_other_messages_are_checked():
    for bad in ((math.nan, 0.0, 0.0), (0.0, math.inf, 0.0)):
        with pytest.raises(ap.MessageRejected, match="non_finite"):
            ap.attitude(*bad)
    with pytest.raises(ap.MessageRejected, match="non_finite"):
        ap.airspeed(math.nan)
    with pytest.raises(ap.MessageRejected, match="wrong_frame"):
        ap.distance(1000, 20, 5000, 0)  # facing forward
    with pytest.raises(ap.MessageRejected, match="out_of_range"):
        ap.distance(6000, 20, 5000, ap.DOWNWARD)
    assert ap.distance(3000, 20, 5000, ap.DOWNWARD) == (30.0, 0.2, 50.0)
    with pytest.raises(ap.MessageRejected, match="wrong_frame"):
        ap.target_frame(6, ap.FRAME_GLOBAL_INT)
    p = ap.global_position(364_600_000, -843_000_000, 801_500, 100, -200, 50)
    assert (p.lat, p.lon, p.H, *p.v_ned) == pytest.approx((36.46, -84.3, 801.5, 1.0, -2.0, 0.5))


def test_a_setpoint_is_the_prediction_at_its_time_with_its_rates(geo):
    t = np.array([0.0, 0.1, 0.2, 0.3])
    stamps = (1_000_000_000 + t * 1e9).astype(np.int64)
    p_x = 25.0 * t + 0.5 * 1.0 * t ** 2          # a_x = 1 m/s^2
    h = 800.0 + 2.0 * t - 0.5 * 3.0 * t ** 2      # a_h = -3 m/s^2
    pt = ap.along_prediction(int(stamps[0] + 0.15e9), stamps, p_x, h)
    assert pt.a_x == pytest.approx(1.0) and pt.a_h == pytest.approx(-3.0)
    assert pt.v_x == pytest.approx(25.15) and pt.v_h == pytest.approx(2.0 - 0.45)
    assert pt.p_x == pytest.approx(25 * 0.15 + 0.5 * 0.15 ** 2, abs=2e-3)
    leg = Leg([[0.0, 0.0], [0.0, 1000.0]], origin_altitude_m=geo.origin[2])  # due north from the origin
    sp = ap.setpoint(leg, geo, "ellipsoid", "amsl", pt)
    assert sp.frame == ap.FRAME_GLOBAL_INT
    assert sp.v_ned[0] == pytest.approx(pt.v_x) and abs(sp.v_ned[1]) < 1e-9 and sp.v_ned[2] == pytest.approx(-pt.v_h)
    assert sp.altitude_m == pytest.approx(pt.h - float(egm96_height_m(sp.lat, sp.lon)))
    above = ap.setpoint(leg, geo, "ellipsoid", "terrain", pt)
    assert above.frame == ap.FRAME_TERRAIN_INT
    assert above.altitude_m == pytest.approx(pt.h - float(geo.terrain_height(above.lat, above.lon)))


def test_the_autopilot_loops_track_a_climbing_setpoint_and_hold_when_it_stops():
    cfg = Config()
    loops, sim = AutopilotLoops(cfg.vehicle), Simulator(PointMassModel(cfg.vehicle), 0.1, 10)
    x, err = np.array([0.0, 100.0, 25.0, 0.0]), []
    for k in range(1000):
        t = 0.02 * k
        if k % 5 == 0 and t < 8.0:  # 10 Hz, a 1.5 m/s climb, then silence
            loops.setpoint(t, 25.0 * t, 100.0 + 1.5 * t, 25.0, 1.5)
        x = sim.advance(x, loops.command(t, x), 0.02)
        if 3.0 < t < 8.0:
            err.append(x[1] - (100.0 + 1.5 * (t + 0.02)))
    assert max(abs(e) for e in err) < 0.3
    assert not loops.active(20.0) and abs(x[3]) < 0.005  # held level after the timeout
    assert loops.hold == pytest.approx(100.0 + 1.5 * 8.9, abs=1.0) and abs(x[1] - loops.hold) < 1.0

