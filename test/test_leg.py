"""core/mission/leg.py: a map-frame (ENU) state projected onto a survey leg."""

import math

import numpy as np
import pytest

from tfnmpc_ros.core.mission.leg import Leg, LegError, rotate


def test_straight_leg_projection_and_cross_track_sign():
    # A leg heading north-east from (100, 200), map origin 350 m above the datum.
    heading = math.radians(30.0)  # from east, counter-clockwise
    t = np.array([math.cos(heading), math.sin(heading)])
    n = np.array([-t[1], t[0]])  # left of the direction of travel
    leg = Leg([[100.0, 200.0], (np.array([100.0, 200.0]) + 1000.0 * t).tolist()], origin_altitude_m=350.0)
    assert leg.length_m == pytest.approx(1000.0)
    for along, left, up in ((0.0, 0.0, 30.0), (400.0, 12.5, 40.0), (999.0, -7.0, 10.0)):
        r = np.concatenate([np.array([100.0, 200.0]) + along * t + left * n, [up]])
        v = np.concatenate([24.0 * t + 1.5 * n, [2.0]])
        s = leg.project(r, v)
        assert s.p_x == pytest.approx(along, abs=1e-9)
        assert s.cross_track_m == pytest.approx(left, abs=1e-9)  # left is positive
        assert s.h == pytest.approx(350.0 + up)
        assert s.V_T == pytest.approx(math.hypot(24.0, 2.0))   # the cross-track 1.5 m/s is not speed
        assert s.gamma == pytest.approx(math.atan2(2.0, 24.0))
        assert s.cross_speed_mps == pytest.approx(1.5)
        np.testing.assert_allclose(s.x, [s.p_x, s.h, s.V_T, s.gamma])


def test_before_the_start_and_past_the_end_continue_along_the_leg():
    leg = Leg([[0.0, 0.0], [500.0, 0.0]])
    assert leg.project([-30.0, 2.0, 0.0], [25.0, 0.0, 0.0]).p_x == pytest.approx(-30.0)
    end = leg.project([540.0, -3.0, 0.0], [25.0, 0.0, 0.0])
    assert end.p_x == pytest.approx(540.0) and end.cross_track_m == pytest.approx(-3.0)
    # flying the leg backwards: negative along-track speed gives gamma near pi
    back = leg.project([100.0, 0.0, 0.0], [-25.0, 0.0, 0.0])
    assert back.V_T == pytest.approx(25.0) and abs(back.gamma) == pytest.approx(math.pi)


def test_polyline_leg_is_continuous_at_the_corner_and_keeps_the_sign():
    # East 300 m, then north 200 m (a left turn).
    leg = Leg([[0.0, 0.0], [300.0, 0.0], [300.0, 200.0]])
    assert leg.length_m == pytest.approx(500.0)
    first = leg.project([150.0, 5.0, 0.0], [25.0, 0.0, 0.0])
    assert (first.segment, first.p_x, first.cross_track_m) == (0, pytest.approx(150.0), pytest.approx(5.0))
    second = leg.project([290.0, 120.0, 0.0], [0.0, 25.0, 0.0])  # 10 m west of the northbound segment
    assert second.segment == 1 and second.p_x == pytest.approx(420.0)
    assert second.cross_track_m == pytest.approx(10.0)  # west of a northbound leg is its left
    assert second.V_T == pytest.approx(25.0) and second.gamma == pytest.approx(0.0)
    right = leg.project([310.0, 120.0, 0.0], [0.0, 25.0, 0.0])
    assert right.cross_track_m == pytest.approx(-10.0)
    # Outside the corner (south-east of it) the closest point is the corner itself: p_x = 300 m.
    for d in (0.5, 2.0, 20.0):
        assert leg.project([300.0 + d, -d, 0.0], [0.0, 25.0, 0.0]).p_x == pytest.approx(300.0)
    # Inside it the closest point switches segments on the bisector, where p_x jumps by 2 d for a
    # right-angle turn (module docstring): at most 4 m for a vehicle within 2 m of the corner.
    for d in (0.5, 2.0):
        a = leg.project([300.0 - d, d + 1e-6, 0.0], [0.0, 25.0, 0.0])
        b = leg.project([300.0 - d - 1e-6, d, 0.0], [0.0, 25.0, 0.0])
        assert (a.segment, b.segment) == (1, 0)
        assert abs(a.p_x - b.p_x) == pytest.approx(2 * d, abs=1e-5)
    np.testing.assert_allclose(leg.point_at(420.0), [300.0, 120.0])
    np.testing.assert_allclose(leg.point_at(-10.0), [-10.0, 0.0])


def test_body_velocity_rotated_into_the_map_frame():
    yaw = math.radians(90.0)  # body x points north
    q = [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]
    np.testing.assert_allclose(rotate(q, [25.0, 0.0, 1.0]), [0.0, 25.0, 1.0], atol=1e-12)
    pitch = math.radians(10.0)  # nose up about body y (ENU / FLU: a negative y rotation)
    q = [0.0, -math.sin(pitch / 2), 0.0, math.cos(pitch / 2)]
    np.testing.assert_allclose(rotate(q, [25.0, 0.0, 0.0]), [25 * math.cos(pitch), 0.0, 25 * math.sin(pitch)],
                               atol=1e-12)
    np.testing.assert_allclose(rotate([0, 0, 0, 2.0], [1.0, 2.0, 3.0]), [1.0, 2.0, 3.0])  # normalised
    with pytest.raises(LegError, match="not a rotation"):
        rotate([0, 0, 0, 0], [1.0, 0.0, 0.0])


@pytest.mark.parametrize("vertices, match", [
    ([[0.0, 0.0]], ">= 2 vertices"),
    ([[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]], ">= 2 vertices"),
    ([[0.0, 0.0], [math.nan, 1.0]], "finite"),
    ([[0.0, 0.0], [10.0, 0.0], [10.0, 0.0]], "segment 1 .* zero length"),
])
def test_bad_legs_are_rejected_with_the_value(vertices, match):
    with pytest.raises(LegError, match=match):
        Leg(vertices, name="leg 3")
    with pytest.raises(LegError, match="leg 3"):
        Leg(vertices, name="leg 3")


def test_bad_state_is_rejected():
    leg = Leg([[0.0, 0.0], [100.0, 0.0]])
    with pytest.raises(LegError, match="3 finite values"):
        leg.project([1.0, 2.0], [1.0, 0.0, 0.0])
    with pytest.raises(LegError, match="3 finite values"):
        leg.project([1.0, 2.0, math.inf], [1.0, 0.0, 0.0])


def test_map_odometry_through_the_leg_gives_the_guidance_state():
    """nav_msgs/Odometry in the map frame (body twist, REP 105) -> the guidance's [p_x, h, V_T, gamma]."""
    from nav_msgs.msg import Odometry

    from tfnmpc_ros.nodes import convert as cv

    yaw, gamma = math.radians(90.0), math.radians(4.0)  # flying north, climbing 4 deg
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "map", "base_link"
    msg.header.stamp = cv.ns_to_time(12_300_000_000)
    msg.pose.pose.position.x, msg.pose.pose.position.y, msg.pose.pose.position.z = -3.0, 250.0, 42.0
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    msg.twist.twist.linear.x, msg.twist.twist.linear.z = 25.0 * math.cos(gamma), 25.0 * math.sin(gamma)
    r, v, stamp = cv.odometry_to_map_state(msg)
    assert stamp == 12_300_000_000
    np.testing.assert_allclose(v, [0.0, 25.0 * math.cos(gamma), 25.0 * math.sin(gamma)], atol=1e-12)
    s = Leg([[0.0, 0.0], [0.0, 1000.0]], origin_altitude_m=300.0).project(r, v)
    np.testing.assert_allclose(s.x, [250.0, 342.0, 25.0, gamma], atol=1e-12)
    assert s.cross_track_m == pytest.approx(3.0)  # 3 m west of a northbound leg: left


def test_map_state_is_the_inverse_of_project_and_p_x_is_scaled_to_the_fitted_length():
    # A polyline leg whose fitted path measures 0.1 % longer than its map-frame image (kappa).
    leg = Leg([[0.0, 0.0], [300.0, 0.0], [500.0, 150.0]], origin_altitude_m=250.0, path_length_m=550.55)
    assert leg.kappa == pytest.approx(550.55 / 550.0)
    assert leg.length_m == pytest.approx(550.55)
    for p_x, e_y in [(10.0, 0.0), (150.0, 7.5), (420.0, -12.0), (550.55, 0.0)]:
        x = np.array([p_x, 400.0, 25.0, 0.05])
        r, v = leg.map_state(x, cross_track_m=e_y)
        s = leg.project(r, v)
        np.testing.assert_allclose(s.x, x, rtol=0, atol=1e-9)
        assert s.cross_track_m == pytest.approx(e_y, abs=1e-9)
        assert r[2] == pytest.approx(400.0 - 250.0)
    assert leg.point_at(550.55) == pytest.approx([500.0, 150.0])
    assert leg.heading_at(100.0) == pytest.approx(0.0) and leg.heading_at(500.0) == pytest.approx(math.atan2(150, 200))
    with pytest.raises(LegError, match="not the same path"):
        Leg([[0.0, 0.0], [100.0, 0.0]], path_length_m=200.0)


def test_map_origin_and_leg_in_map_on_the_bundled_dem():
    from tfnmpc_ros.core.mission.leg import leg_in_map, map_origin
    from tfnmpc_ros.core.params import Config
    from tfnmpc_ros.core.terrain.dem import load_dem
    from tfnmpc_ros.core.terrain.profile import fit_terrain

    dem = load_dem(Config().dem_path())
    x0, y0, h0 = map_origin(dem)
    xmin, xmax, ymin, ymax = dem.extent
    assert (x0, y0) == (0.5 * (xmin + xmax), 0.5 * (ymin + ymax))
    assert h0 == pytest.approx(float(dem.elevation_at(x0, y0)))
    with pytest.raises(LegError, match="outside the DEM"):
        map_origin(dem, (0.0, 0.0))
    tp = Config().terrain
    fit = fit_terrain(dem, tp.waypoint_array(), tp.num_samples, tp.order, tp.check_spacing_m)
    leg = leg_in_map(dem, (x0, y0, h0), fit.path.waypoints, fit.model.length_m)
    # the fitted length and the map image agree to the local frame's accuracy (dem.LocalFrame: 1.9e-3)
    assert abs(leg.kappa - 1.0) < 2e-3 and leg.length_m == pytest.approx(fit.model.length_m)
