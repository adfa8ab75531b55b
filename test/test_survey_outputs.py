"""What `tfnmpc survey` writes after a flight (app/survey_mission.write_report, app/survey_outputs.py),
from synthetic legs flown in process: the coverage raster against an independent recount from
survey_ticks.csv, the GIS files read by their own readers, the gaps and the re-fly plan that covers
them, and the re-fly's coverage added to the parent's."""

import csv
import json
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from tfnmpc_ros.app.survey_mission import write_report
from tfnmpc_ros.core.mission.coverage import SensorRule
from tfnmpc_ros.core.mission.plan_summary import plan_coverage
from tfnmpc_ros.core.mission.survey import Survey, lawnmower, survey_for_area
from tfnmpc_ros.core.mission.survey_metrics import LegTrack
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.dem import LocalFrame
from tfnmpc_ros.core.terrain.profile import dem_elevation_along, fit_terrain, load_terrain_dem

KML = {"k": "http://www.opengis.net/kml/2.2"}
CONFIG = Config()
DEM, _DATUM = load_terrain_dem(CONFIG.terrain, CONFIG.base_dir)  # EGM96 heights: the file's CRS says so
START_UTC = 1.8e9  # 2027-01-15
FIELD = [(-84.1720, 36.6095), (-84.1680, 36.6095), (-84.1680, 36.6120), (-84.1720, 36.6120)]  # 360 m x 280 m


def flown(plan, error_of, pitch_of=None, step_m=2.5, t0=0.0):
    """(fits, LegTrack per leg): each leg flown at 25 m/s, h = DEM + h_c + error_of(leg, p_x)."""
    tp = CONFIG.terrain
    fits, tracks = [], []
    for k, leg in enumerate(plan.legs):
        fit = fit_terrain(DEM, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
        p_x = np.append(np.arange(0.0, fit.model.length_m, step_m), fit.model.length_m + 0.5)
        h = dem_elevation_along(fit, p_x) + plan.survey.clearance_m + error_of(k, p_x)
        x = np.column_stack([p_x, h, np.full_like(p_x, 25.0), np.zeros_like(p_x)])
        n = len(p_x) - 1
        pitch = None if pitch_of is None else pitch_of(k, p_x)
        tracks.append(LegTrack(t_s=t0 + 100.0 * k + p_x / 25.0, x=x, u=np.zeros((n, 2)),
                               solve_time_s=np.full(n, 1e-3), pitch_rad=pitch))
        fits.append(fit)
    return fits, tracks


@pytest.fixture(scope="module")
def field():
    survey = Survey(area=np.array(FIELD), line_heading_deg=90.0, line_spacing_m=100.0, lead_in_m=50.0,
                    source="/data/fields/north.kml: survey")
    return lawnmower(survey, DEM)


@pytest.fixture(scope="module")
def flight(field, tmp_path_factory):
    """Leg 2 flown 4 m too high over p_x 150 .. 250 m, leg 3 pitched 5 deg over p_x 250 .. 330 m."""
    out = tmp_path_factory.mktemp("survey")
    fits, tracks = flown(field, lambda k, p: np.where((k == 1) & (p > 150.0) & (p < 250.0), 4.0, 0.2),
                         lambda k, p: np.where((k == 2) & (p > 250.0) & (p < 330.0), math.radians(5.0), 0.0))
    report, why = write_report(out, field, fits, tracks, CONFIG, DEM, theta_hold=0.0, start_utc_s=START_UTC)
    return out, report, why


def test_the_coverage_is_the_headline_and_fails_below_min_coverage(flight):
    out, report, why = flight
    c = report["coverage"]
    assert 0.5 < c["covered_share"] < 0.95 and c["gaps"] >= 1
    assert why.startswith("valid sensor data cover") and "survey.min_coverage = 95%" in why and not report["passed"]
    md = (out / "survey_report.md").read_text()
    assert md.splitlines()[2].startswith(f"Coverage: valid sensor data over **{c['covered_share']:.1%}** of the area")
    legs = report["legs"]
    assert [m["leg"] for m in legs] == [1, 2, 3]
    assert legs[0]["out_of_tolerance_m"] == 0.0
    assert legs[1]["out_of_tolerance_m"] == pytest.approx(100.0, abs=2 * 2.5)
    assert legs[2]["out_of_tolerance_m"] == pytest.approx(80.0, abs=2 * 2.5)


def test_the_raster_agrees_with_an_independent_recount_from_the_ticks(flight, field):
    """Recount: every tick interval of survey_ticks.csv valid at both ends (|h - h_dem - h_c| <= 2 m and
    |pitch| <= 2 deg) sweeps a rectangle 150 m wide; a cell is covered when its centre is in one."""
    import rasterio

    out, report, _ = flight
    with open(out / "survey_ticks.csv") as fh:
        rows = list(csv.DictReader(fh))
    frame = LocalFrame(True, report["local_frame"]["lon0_deg"], report["local_frame"]["lat0_deg"])
    with rasterio.open(out / "survey_coverage.tif") as ds:
        valid, in_area = ds.read(1) > 0.5, ds.read(4) > 0.5
        rr, cc = np.mgrid[0:ds.height, 0:ds.width]
        xs, ys = rasterio.transform.xy(ds.transform, rr.ravel(), cc.ravel())
    ce, cn = frame.forward(np.asarray(xs), np.asarray(ys))
    cells = np.column_stack([ce, cn])
    covered = np.zeros(len(cells), dtype=bool)
    for leg in sorted({r["leg"] for r in rows}):
        r = [row for row in rows if row["leg"] == leg]
        e, n = frame.forward(np.array([float(v["lon_deg"]) for v in r]), np.array([float(v["lat_deg"]) for v in r]))
        z = np.array([float(v["h_m"]) - float(v["h_dem_m"]) for v in r])
        pitch = np.array([float(v["pitch_offset_rad"]) for v in r])
        ok = (np.abs(z - 30.0) <= 2.0) & (np.abs(pitch) <= math.radians(2.0))
        for i in np.flatnonzero(ok[:-1] & ok[1:]):
            a, b = np.array([e[i], n[i]]), np.array([e[i + 1], n[i + 1]])
            d = b - a
            L = float(np.hypot(*d))
            if L == 0:
                continue
            t = (cells - a) @ d / L
            covered |= (t >= 0) & (t <= L) & (np.abs((cells - a) @ np.array([-d[1], d[0]]) / L) <= 75.0)
    covered = covered.reshape(valid.shape)
    assert np.sum(covered[in_area] != valid[in_area]) <= 1
    share = np.sum(covered & in_area) / np.sum(in_area)
    assert share == pytest.approx(report["coverage"]["covered_share"], abs=1.0 / np.sum(in_area))
    assert {r["leg"] for r in rows} == {"1", "2", "3"}  # numbered as in the report


def test_the_gis_files_open_without_surprises(flight, field):
    import gpxpy
    import pyogrio

    out, report, _ = flight
    root = ET.parse(out / "survey_flight.kml").getroot()
    assert root.find("k:Document/k:name", KML).text == "north.kml"  # no folders of the input's path
    folders = {f.find("k:name", KML).text: f for f in root.iter(f"{{{KML['k']}}}Folder")}
    assert {"Survey area", "Planned legs", "Flown track", "Turns", "Coverage gaps"} <= set(folders)
    ring = folders["Survey area"].find(".//k:coordinates", KML).text.split()
    np.testing.assert_allclose([[float(v) for v in c.split(",")] for c in ring][:4], FIELD, atol=1e-8)
    pm = folders["Flown track"].find("k:Placemark", KML)
    assert pm.find(".//k:altitudeMode", KML).text == "absolute"
    # the bundled DEM holds EGM96 heights, the vehicle flies in them: the KML's altitude is h itself
    z = [float(c.split(",")[2]) for c in pm.find(".//k:coordinates", KML).text.split()]
    with open(out / "survey_ticks.csv") as fh:
        first = next(csv.DictReader(fh))
    assert z[0] == pytest.approx(float(first["h_m"]), abs=0.01)
    assert len(folders["Coverage gaps"].findall("k:Placemark", KML)) == report["coverage"]["gaps"]
    assert "valid sensor data cover" in root.find("k:Document/k:description", KML).text
    with open(out / "survey_flight.gpx") as fh:
        gpx = gpxpy.parse(fh)
    points = [p for seg in gpx.tracks[0].segments for p in seg.points]
    times = [p.time.timestamp() for p in points]
    assert times[0] == pytest.approx(START_UTC) and all(b >= a for a, b in zip(times, times[1:]))
    assert points[0].elevation == pytest.approx(float(first["h_m"]), abs=0.01)
    meta, _f, geom, fields = pyogrio.raw.read(out / "gaps.geojson")
    names = list(meta["fields"])
    assert len(geom) == 1 and meta["geometry_type"] == "MultiPolygon"
    heading = float(fields[names.index("line_heading_deg")][0])
    assert heading == report["coverage"]["refly"]["line_heading_deg"]
    assert fields[names.index("parent_coverage")][0] == "survey_coverage.tif"


def test_the_refly_plan_covers_every_gap_and_raises_the_coverage(flight, tmp_path):
    out, report, _ = flight
    refly = survey_for_area(out / "gaps.geojson", DEM, CONFIG)  # as `tfnmpc survey --survey gaps.geojson` reads it
    assert len(refly.rings) == report["coverage"]["gaps"]
    assert refly.line_heading_deg == report["coverage"]["refly"]["line_heading_deg"]
    assert refly.swath_m == 150.0 and refly.lead_in_m == 50.0
    assert refly.parent_coverage == str((out / "survey_coverage.tif").resolve())
    plan = lawnmower(refly, DEM)
    cov = plan_coverage(plan)
    assert cov.complete and report["coverage"]["refly"]["gaps_covered_share"] == 1.0
    fits, tracks = flown(plan, lambda k, p: np.full_like(p, -0.3), t0=1000.0)
    again, _why = write_report(tmp_path, plan, fits, tracks, CONFIG, DEM, start_utc_s=START_UTC)
    parent = again["coverage"]["parent"]
    assert again["coverage"]["covered_share"] == 1.0
    assert parent["covered_share_before"] == pytest.approx(report["coverage"]["covered_share"])
    assert parent["covered_share_after"] == 1.0 > parent["covered_share_before"]
    assert (tmp_path / "survey_coverage_merged.tif").exists() and not (tmp_path / "gaps.geojson").exists()


def test_the_kml_altitudes_are_egm96_heights_of_an_ellipsoidal_vehicle(tmp_path):
    from tfnmpc_ros.core.mission.gis_export import FlightGeometry, TrackPiece, write_flight_files

    pts = np.array([[-84.17, 36.61], [-84.169, 36.61]])
    geom = FlightGeometry(legs=[pts], vertical_datum="ellipsoid", area=[np.array(FIELD)],
                          track=[TrackPiece(0, pts, np.zeros(2), np.array([340.0, 341.0]))])
    _gj, kml, _gpx = write_flight_files(tmp_path, "f", geom, DEM)
    coords = ET.parse(kml).getroot().find(".//k:Folder[k:name='Flown track']//k:coordinates", KML).text.split()
    z = np.array([float(c.split(",")[2]) for c in coords])
    # the geoid lies about 31 m below the ellipsoid in Tennessee (N = -31.x m): EGM96 heights are 31 m more
    assert np.all((z - [340.0, 341.0] > 29.0) & (z - [340.0, 341.0] < 33.0))
    geom = FlightGeometry(legs=[pts], vertical_datum="", track=[TrackPiece(0, pts, np.zeros(2), np.full(2, 340.0))])
    _gj, kml, _gpx = write_flight_files(tmp_path, "g", geom, DEM)
    root = ET.parse(kml).getroot()
    assert root.find(".//k:Folder[k:name='Flown track']//k:altitudeMode", KML).text == "clampToGround"
    assert "not known" in root.find(".//k:Folder[k:name='Flown track']/k:description", KML).text


def test_the_rule_of_the_report_is_the_survey_s():
    s = Survey(area=np.array(FIELD), line_heading_deg=90.0, line_spacing_m=100.0, height_tolerance_m=1.0,
               pitch_band_deg=3.0, swath_m=120.0)
    rule = SensorRule.of(s)
    assert (rule.tolerance_m, rule.swath_m) == (1.0, 120.0) and rule.pitch_band_rad == pytest.approx(math.radians(3))
    json.dumps({"rule": rule.__dict__})
