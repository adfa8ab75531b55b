"""GIS in and out: survey areas from GeoJSON, KML and GeoPackage (core/mission/area_file.py) and the
flight as GeoJSON, KML and GPX (core/mission/gis_export.py), each read back with an independent reader."""

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from tfnmpc_ros.core.mission.area_file import AreaFileError, read_area
from tfnmpc_ros.core.mission.gis_export import FlightGeometry, TrackPiece, write_flight_files
from tfnmpc_ros.core.mission.survey import SurveyError, lawnmower, load_survey, survey_for_area
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.dem import load_dem

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
DEM = load_dem(CONFIG / "jacksboro_fault_dem.tif")
KML_NS = {"k": "http://www.opengis.net/kml/2.2"}
# a 400 m x 310 m field inside the bundled DEM, lon/lat (counter-clockwise)
FIELD = [(-84.172, 36.609), (-84.1675, 36.609), (-84.1675, 36.6118), (-84.172, 36.6118)]


def feature(coords, name="field", kind="Polygon"):
    geometry = {"type": kind, "coordinates": [[*coords, coords[0]]] if kind == "Polygon" else coords}
    return {"type": "Feature", "properties": {"name": name}, "geometry": geometry}


def geojson(path, *features):
    path.write_text(json.dumps({"type": "FeatureCollection", "features": list(features)}))
    return path


def test_shipped_area_files_are_the_survey_yaml_field():
    yaml_plan = lawnmower(load_survey(CONFIG / "survey_field.yaml", DEM), DEM)
    for name in ("survey_area.geojson", "survey_area.kml"):
        survey = survey_for_area(CONFIG / name, DEM, Config())
        plan = lawnmower(survey, DEM)
        assert survey.line_heading_deg == pytest.approx(90.0, abs=1e-3)  # the field's long axis runs east
        assert len(plan.legs) == len(yaml_plan.legs) == 7
        for a, b in zip(plan.legs, yaml_plan.legs):
            np.testing.assert_allclose(a.waypoints, b.waypoints, atol=1e-6)  # degrees: < 0.1 m


def test_geopackage_in_a_projected_crs_is_reprojected(tmp_path):
    import pyogrio.raw
    import pyproj
    import shapely

    utm = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:32616", always_xy=True)
    e, n = utm.transform(*np.array(FIELD).T)
    wkb = np.array([shapely.to_wkb(shapely.Polygon(np.column_stack([e, n])))], dtype=object)
    pyogrio.raw.write(tmp_path / "field.gpkg", wkb, [np.array(["field"], dtype=object)], ["name"], driver="GPKG",
                      geometry_type="Polygon", crs="EPSG:32616", layer="areas")
    np.testing.assert_allclose(read_area(tmp_path / "field.gpkg", DEM), FIELD, atol=1e-8)


def test_bad_area_files_name_the_file_layer_and_feature(tmp_path):
    two = geojson(tmp_path / "two.geojson", feature(FIELD, "north"),
                  feature([(x, y - 0.004) for x, y in FIELD], "south"))
    with pytest.raises(AreaFileError, match=r"two.geojson: 2 polygons \(two/north, two/south\) and no choice"):
        read_area(two, DEM)
    np.testing.assert_allclose(read_area(two, DEM, feature="south")[:, 1].min(), 36.605, atol=1e-9)
    np.testing.assert_allclose(read_area(two, DEM, feature=0)[:, 1].min(), 36.609, atol=1e-9)
    with pytest.raises(AreaFileError, match=r"no feature 'east' \(features: \['north', 'south'\]\)"):
        read_area(two, DEM, feature="east")
    with pytest.raises(AreaFileError, match="no layer 'fields'"):
        read_area(two, DEM, layer="fields")
    bowtie = geojson(tmp_path / "bowtie.geojson", feature([FIELD[0], FIELD[2], FIELD[1], FIELD[3]], "bow"))
    with pytest.raises(AreaFileError, match=r"bowtie.geojson: layer 'bowtie', feature 0 \('bow'\): "
                                            r"the polygon is not simple: Self-intersection"):
        read_area(bowtie, DEM)
    line = geojson(tmp_path / "line.geojson", feature(FIELD, "drawn", kind="LineString"))
    with pytest.raises(AreaFileError, match=r"feature 0 \('drawn'\): an open line, not a closed polygon"):
        read_area(line, DEM)
    empty = geojson(tmp_path / "empty.geojson", {"type": "Feature", "properties": {"name": "blank"}, "geometry": None})
    with pytest.raises(AreaFileError, match=r"feature 0 \('blank'\): the geometry is empty"):
        read_area(empty, DEM)
    holed = {"type": "Feature", "properties": {"name": "ring"}, "geometry": {"type": "Polygon", "coordinates": [
        [*FIELD, FIELD[0]], [(-84.171, 36.610), (-84.170, 36.610), (-84.170, 36.611), (-84.171, 36.610)]]}}
    with pytest.raises(AreaFileError, match=r"has 1 hole"):
        read_area(geojson(tmp_path / "holed.geojson", holed), DEM)
    with pytest.raises(AreaFileError, match="not found"):
        read_area(tmp_path / "none.kml", DEM)


def test_survey_yaml_names_an_area_file(tmp_path):
    geojson(tmp_path / "fields.geojson", feature(FIELD, "north"), feature([(x, y - 0.004) for x, y in FIELD], "south"))
    (tmp_path / "s.yaml").write_text("survey:\n  area_file: fields.geojson\n  feature: north\n"
                                     "  line_heading_deg: 90.0\n  line_spacing_m: 100.0\n  lead_in_m: 50.0\n")
    plan = lawnmower(load_survey(tmp_path / "s.yaml", DEM), DEM)
    assert len(plan.legs) == 3 and plan.survey.area[:, 1].min() == pytest.approx(36.609, abs=1e-9)
    (tmp_path / "bad.yaml").write_text("survey:\n  area_file: fields.geojson\n  line_heading_deg: 90.0\n"
                                       "  line_spacing_m: 100.0\n")
    with pytest.raises(SurveyError, match=r"bad.yaml: survey.area_file: .*fields.geojson: 2 polygons"):
        load_survey(tmp_path / "bad.yaml", DEM)


def _lonlat(xy):
    return np.asarray(xy, dtype=float)  # the bundled DEM is WGS 84 lon/lat already


def test_flight_files_read_back_with_independent_readers(tmp_path):
    import gpxpy
    import shapely.geometry

    plan = lawnmower(survey_for_area(CONFIG / "survey_area.geojson", DEM, Config()), DEM)
    legs = [leg.waypoints for leg in plan.legs[:2]]
    # a flown track along leg 1: 0.5 m above h_c for its first half, 3 m for its second
    s = np.linspace(0.0, 1.0, 101)[:, None]
    pts = legs[0][0] + s * (legs[0][1] - legs[0][0])
    err = np.where(s[:, 0] < 0.5, 0.5, 3.0)
    geom = FlightGeometry(legs=legs, surveyed_from_m=[100.0, 100.0], vertical_datum="egm96",
                          track=[TrackPiece(0, pts, err, np.full(len(s), 400.0))],
                          turns=[np.array([legs[0][1], legs[1][0]])])
    gj, kml, gpx_path = write_flight_files(tmp_path, "flight", geom, DEM)
    # GeoJSON with json + shapely
    feats = json.loads(gj.read_text())["features"]
    legs_back = [shapely.geometry.shape(f["geometry"]) for f in feats if f["properties"]["kind"] == "leg"]
    for line, leg in zip(legs_back, legs):
        np.testing.assert_allclose(np.asarray(line.coords), _lonlat(leg), atol=1e-8)
    track = [f for f in feats if f["properties"]["kind"] == "track"]
    assert {round(f["properties"]["clearance_error_m"], 1) for f in track} >= {0.5, 3.0}
    assert sum(shapely.geometry.shape(f["geometry"]).length for f in track) == pytest.approx(
        float(np.hypot(*(legs[0][1] - legs[0][0]))), rel=1e-6)
    # KML with xml.etree: leg coordinates, and the track coloured by its error
    root = ET.parse(kml).getroot()
    folders = {f.find("k:name", KML_NS).text: f for f in root.iter(f"{{{KML_NS['k']}}}Folder")}
    assert set(folders) == {"Planned legs", "Flown track", "Turns"}
    for pm, leg in zip(folders["Planned legs"].findall("k:Placemark", KML_NS), legs):
        text = pm.find(".//k:coordinates", KML_NS).text.split()
        np.testing.assert_allclose([[float(v) for v in c.split(",")] for c in text], _lonlat(leg), atol=1e-8)
    styles = {pm.find("k:styleUrl", KML_NS).text for pm in folders["Flown track"].findall("k:Placemark", KML_NS)}
    # green (< 1 m) and orange (2 .. 5 m); the piece across the step averages both (yellow)
    assert {"#track0", "#track2"} <= styles <= {"#track0", "#track1", "#track2"}
    colour = {st.get("id"): st.find(".//k:color", KML_NS).text for st in root.iter(f"{{{KML_NS['k']}}}Style")}
    assert colour["track0"] != colour["track2"]
    # GPX with gpxpy: routes are the planned legs; the track's elevation is above the geoid (EGM96 as flown)
    with open(gpx_path) as fh:
        gpx = gpxpy.parse(fh)
    for route, leg in zip(gpx.routes, legs):
        np.testing.assert_allclose([[p.longitude, p.latitude] for p in route.points], _lonlat(leg), atol=1e-8)
    flown = next(t for t in gpx.tracks if t.name == "flown")
    assert len(flown.segments[0].points) == 101 and flown.segments[0].points[0].elevation == pytest.approx(400.0)


@pytest.mark.slow
def test_survey_command_plans_from_the_shipped_area_file(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.cli", "survey", "--survey", str(CONFIG / "survey_area.geojson"),
           "--plan-only", "--out", str(tmp_path / "out")]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "[survey] 7 legs planned over" in proc.stdout and "line heading 90.0 deg, spacing 100 m" in proc.stdout
    feats = json.loads((tmp_path / "out" / "survey_plan.geojson").read_text())["features"]
    assert sum(f["properties"]["kind"] == "leg" for f in feats) == 7
    assert sum(f["properties"]["kind"] == "turn" for f in feats) == 6
    assert (tmp_path / "out" / "survey_plan.kml").stat().st_size > 0 and (tmp_path / "out" / "survey_plan.gpx").exists()
    # an area file with two polygons and no choice: an input error naming the file
    geojson(tmp_path / "two.geojson", feature(FIELD, "north"), feature([(x, y - 0.004) for x, y in FIELD], "south"))
    proc = subprocess.run([*cmd[:5], str(tmp_path / "two.geojson"), "--plan-only"], env=env, capture_output=True,
                          text=True, timeout=120, cwd=tmp_path)
    assert proc.returncode == 2 and "two.geojson: 2 polygons" in proc.stderr, proc.stderr


def _kml(path, placemarks):
    marks = "".join(
        f"<Placemark><name>{name}</name><Polygon><outerBoundaryIs><LinearRing><coordinates>"
        + " ".join(f"{x},{y},0" for x, y in [*coords, coords[0]])
        + "</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>" for name, coords in placemarks)
    path.write_text(f'<?xml version="1.0" encoding="UTF-8"?><kml xmlns="http://www.opengis.net/kml/2.2">'
                    f"<Document>{marks}</Document></kml>")
    return path


def test_a_kml_of_two_polygons_names_the_feature_option_and_names_match_ignoring_case(tmp_path):
    south = [(x, y - 0.004) for x, y in FIELD]
    two = _kml(tmp_path / "two.kml", [("North Field", FIELD), ("South Field", south)])
    with pytest.raises(AreaFileError, match=r"2 polygons .* name one with --feature \(and --layer if needed\), "
                                            r"or feature: \(layer:\) in a survey YAML"):
        read_area(two, DEM)
    np.testing.assert_allclose(read_area(two, DEM, feature="south field")[:, 1].min(), 36.605, atol=1e-9)
    np.testing.assert_allclose(read_area(two, DEM, feature="South Field")[:, 1].min(), 36.605, atol=1e-9)
    # ignoring case only when that leaves one: "north" and "North" are two features, "NORTH" neither
    both = geojson(tmp_path / "both.geojson", feature(FIELD, "north"), feature(south, "North"))
    np.testing.assert_allclose(read_area(both, DEM, feature="North")[:, 1].min(), 36.605, atol=1e-9)
    with pytest.raises(AreaFileError, match=r"2 features match 'NORTH'.*--layer"):
        read_area(both, DEM, feature="NORTH")


def test_check_takes_the_feature_of_an_area_file_as_survey_does(tmp_path, capsys):
    from tfnmpc_ros.app import check

    two = _kml(tmp_path / "two.kml", [("North Field", FIELD), ("South Field", [(x, y - 0.004) for x, y in FIELD])])
    assert check.main(["--survey", str(two)]) == 2
    assert "name one with --feature" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # --feature without an area file to choose in
        check.main(["--feature", "north field"])
    assert check.main(["--survey", str(two), "--feature", "north field"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in lines] == ["leg 1", "leg 2", "leg 3"], lines  # the 400 m x 310 m field
