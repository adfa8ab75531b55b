"""The survey as an autopilot mission (core/mission/mission_export.py, app/mission_export.py): waypoints within
the tolerance of the profile, the .plan against its schema, both files read back by pymavlink's loader."""

import json
import os

import jsonschema
import numpy as np
import pytest

from tfnmpc_ros.core.mission import mission_export as mx

os.environ.setdefault("MAVLINK20", "1")


def test_keep_within_keeps_the_segments_within_the_tolerance():
    s = np.linspace(0.0, 1000.0, 501)
    z = 400.0 + 20.0 * np.sin(s / 90.0) + 3.0 * np.sin(s / 13.0)
    for tol in (0.2, 1.0, 5.0):
        keep = mx.keep_within(s, z, tol)
        assert keep[0] == 0 and keep[-1] == s.size - 1 and np.all(np.diff(keep) > 0)
        assert mx.flown_deviation(s, z, keep) <= tol + 1e-9
    assert len(mx.keep_within(s, z, 5.0)) < len(mx.keep_within(s, z, 0.2))
    assert mx.keep_within(s, 2.0 * s, 0.01).tolist() == [0, s.size - 1]  # a straight profile: its ends
    with pytest.raises(ValueError, match="tolerance"):
        mx.keep_within(s, z, 0.0)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The bundled survey's first two legs, exported in both frames."""
    import dataclasses

    from tfnmpc_ros.app.mission_export import export
    from tfnmpc_ros.app.survey_mission import load_plan, survey_config
    from tfnmpc_ros.core.params import config_dir, load_config
    from tfnmpc_ros.core.terrain.profile import load_terrain_dem

    config = load_config([config_dir() / "vehicle.yaml"])
    dem, _ = load_terrain_dem(config.terrain, config.base_dir)
    plan = load_plan(config_dir() / "survey_field.yaml", dem, config)
    plan = dataclasses.replace(plan, legs=plan.legs[:2])
    out = {}
    for frame in ("amsl", "terrain"):
        d = tmp_path_factory.mktemp(frame)
        out[frame] = (d, export(d, plan, dem, survey_config(plan, config), frame, 0.5), plan, dem)
    return out


@pytest.mark.parametrize("frame", ["amsl", "terrain"])
def test_the_waypoint_file_reads_back_through_pymavlink_and_matches_the_plan(exported, frame):
    from pymavlink import mavwp

    d, summary, _plan, _dem = exported[frame]
    loader = mavwp.MAVWPLoader()
    loader.load(str(d / "survey_mission.waypoints"))
    assert loader.count() == summary["items"]
    plan = json.loads((d / "survey_mission.plan").read_text())
    jsonschema.validate(plan, mx.PLAN_SCHEMA)
    items = plan["mission"]["items"]
    assert len(items) == loader.count() - 1  # the file's item 0 is the plan's planned home position
    assert plan["mission"]["plannedHomePosition"] == pytest.approx([loader.wp(0).x, loader.wp(0).y, loader.wp(0).z],
                                                                   abs=1e-3)
    waypoints = [loader.wp(i) for i in range(1, loader.count()) if loader.wp(i).command == mx.NAV_WAYPOINT]
    assert {w.frame for w in waypoints} == {mx.FRAMES[frame]}
    for item, w in zip(items, [loader.wp(i) for i in range(1, loader.count())]):
        assert item["command"] == w.command and item["frame"] == w.frame
        assert item["params"][4:] == pytest.approx([w.x, w.y, w.z], abs=1e-3)
        assert item["doJumpId"] == w.seq
    # the .plan's items become MAVLink mission items that pymavlink packs, and its loader takes them
    from pymavlink import mavutil

    back = mavwp.MAVWPLoader()
    for item in items:
        p = item["params"]
        msg = mavutil.mavlink.MAVLink_mission_item_message(1, 1, item["doJumpId"], item["frame"], item["command"], 0,
                                                           int(item["autoContinue"]), *[v or 0.0 for v in p])
        msg.pack(mavutil.mavlink.MAVLink(None))  # raises on a field out of its type's range
        back.add(msg)
    assert back.count() == len(items)


@pytest.mark.parametrize("frame", ["amsl", "terrain"])
def test_every_waypoint_lies_on_the_profile_and_every_segment_within_the_tolerance(exported, frame):
    from tfnmpc_ros.core.mission import autopilot as ap

    d, summary, plan, dem = exported[frame]
    assert all(leg["max_deviation_m"] <= 0.5 + 1e-9 for leg in summary["legs"])
    assert summary["mav_frame"] == mx.FRAMES[frame]
    assert ("EGM96" in summary["altitude_datum"]) == (frame == "amsl")
    items = json.loads((d / "survey_mission.plan").read_text())["mission"]["items"]
    wps = [it for it in items if it["command"] == mx.NAV_WAYPOINT]
    assert len(wps) == sum(leg["waypoints"] for leg in summary["legs"])
    for it in wps:  # above the terrain: h_c +- what the optimum leaves; AMSL: that plus the ground
        lat, lon, alt = it["params"][4:]
        x, y = lon, lat  # the bundled DEM is lon/lat
        ground = float(dem.elevation_at(x, y))
        h = alt + ground if frame == "terrain" else float(ap.amsl_to_model(alt, lat, lon, dem.vertical_datum))
        assert 15.0 < h - ground < 60.0
    assert all(t["min_clearance_m"] > 10.0 for t in summary["transits"])
