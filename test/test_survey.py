"""core/mission/survey.py: survey description, validation errors and lawnmower legs."""

import math

import numpy as np
import pytest

from tfnmpc_ros.core.mission.survey import Survey, SurveyError, lawnmower, load_survey
from tfnmpc_ros.core.params import DEFAULT_DEM_FILE, config_dir
from tfnmpc_ros.core.terrain.dem import Dem, load_dem

CENTER = (-84.17, 36.60)  # on the bundled DEM, near the default path


@pytest.fixture(scope="module")
def dem():
    return load_dem(config_dir() / DEFAULT_DEM_FILE)


def write(tmp_path, text):
    p = tmp_path / "survey.yaml"
    p.write_text(text)
    return p


def rectangle_yaml(heading=90.0, spacing=50.0, width=400.0, length=800.0, extra=""):
    return f"""survey:
  area:
    rectangle: {{center: [{CENTER[0]}, {CENTER[1]}], width_m: {width}, length_m: {length}}}
  line_heading_deg: {heading}
  line_spacing_m: {spacing}
  clearance_m: 30
  min_clearance_m: 10
  speed_mps: 25
  lead_in_m: 100
{extra}"""


@pytest.mark.parametrize("heading", [90.0, 30.0])
def test_rectangle_gives_parallel_alternating_legs_at_the_spacing(tmp_path, dem, heading):
    survey = load_survey(write(tmp_path, rectangle_yaml(heading=heading)), dem)
    plan = lawnmower(survey, dem)
    assert len(plan.legs) == 8  # 400 m wide / 50 m
    psi = math.radians(heading)
    t, n = np.array([math.sin(psi), math.cos(psi)]), np.array([math.cos(psi), -math.sin(psi)])
    w = [float(np.mean(leg.vertices_m @ n)) for leg in plan.legs]
    np.testing.assert_allclose(np.diff(w), 50.0, atol=1e-6)
    for k, leg in enumerate(plan.legs):
        d = leg.vertices_m[1] - leg.vertices_m[0]
        assert abs(float(d @ n)) < 1e-6  # along the heading
        assert float(d @ t) * (1 if k % 2 == 0 else -1) > 0  # boustrophedon
        assert leg.length_m == pytest.approx(800.0 + 100.0 + 50.0, abs=1e-6)  # lead-in and lead-out
        assert leg.surveyed_m == pytest.approx(800.0, abs=1e-6)
        assert np.linalg.norm(d) == pytest.approx(leg.length_m, abs=1e-6)
    assert plan.surveyed_length_m == pytest.approx(8 * 800.0, abs=1e-5)
    # the waypoints are DEM coordinates on the DEM
    xmin, xmax, ymin, ymax = dem.extent
    for leg in plan.legs:
        assert np.all((leg.waypoints[:, 0] > xmin) & (leg.waypoints[:, 0] < xmax))


def test_concave_area_gives_two_legs_on_a_line(dem):
    # A U shape (projected 10 m grid DEM): lines across both arms give two legs each.
    dem = Dem(np.zeros((201, 201)), 0.0, 2000.0, 10.0, -10.0, None, False, "flat")
    U = [[100, 100], [1900, 100], [1900, 1900], [1300, 1900], [1300, 700], [700, 700], [700, 1900], [100, 1900]]
    plan = lawnmower(Survey(area=U, line_heading_deg=90.0, line_spacing_m=100.0, lead_in_m=0.0), dem)
    by_line = {}
    for leg in plan.legs:
        by_line.setdefault(round(float(leg.vertices_m[0, 1]), 3), []).append(leg)
    counts = sorted(len(v) for v in by_line.values())
    assert counts[0] == 1 and counts[-1] == 2
    assert plan.surveyed_length_m == pytest.approx(1800 * 6 + 1200 * 12, rel=0.01)


@pytest.mark.parametrize("change, match", [
    (dict(spacing=0.0), "line_spacing_m must be > 0"),
    (dict(spacing=-5.0), "line_spacing_m must be > 0"),
    (dict(extra="  swath_m: 0\n"), "swath_m must be > 0"),
    (dict(extra="  min_coverage: 1.5\n"), r"min_coverage must be a share in \[0, 1\]"),
    (dict(extra="  size_lead_in: maybe\n"), "size_lead_in must be true or false"),
    (dict(width=0.0), "width_m must be > 0"),
    (dict(extra="  turn: teleport\n"), "turn must be one of"),
    (dict(extra="  spacing: 3\n"), r"unknown field\(s\) \['spacing'\]"),
    (dict(extra="  coordinates: utm\n"), "coordinates must be dem or lonlat"),
])
def test_survey_errors_name_the_file_and_field(tmp_path, dem, change, match):
    path = write(tmp_path, rectangle_yaml(**change))
    with pytest.raises(SurveyError, match=match) as err:
        lawnmower(load_survey(path, dem), dem)
    assert str(path) in str(err.value)


def test_self_intersecting_polygon_and_area_outside_the_dem(tmp_path, dem):
    lo, la = CENTER
    bowtie = f"[[{lo}, {la}], [{lo + 0.01}, {la + 0.01}], [{lo + 0.01}, {la}], [{lo}, {la + 0.01}]]"
    path = write(tmp_path, f"survey:\n  area: {{polygon: {bowtie}}}\n  line_heading_deg: 0\n  line_spacing_m: 50\n")
    with pytest.raises(SurveyError, match="intersects itself"):
        load_survey(path, dem)
    far = f"[[{lo}, {la}], [{lo + 1.0}, {la}], [{lo + 1.0}, {la + 0.01}], [{lo}, {la + 0.01}]]"
    path = write(tmp_path, f"survey:\n  area: {{polygon: {far}}}\n  line_heading_deg: 0\n  line_spacing_m: 50\n")
    with pytest.raises(SurveyError, match="vertex 1 .* is outside the DEM"):
        lawnmower(load_survey(path, dem), dem)
    missing = write(tmp_path, "survey:\n  line_heading_deg: 0\n  line_spacing_m: 50\n")
    with pytest.raises(SurveyError, match="field 'area' is missing"):
        load_survey(missing, dem)
    projected = Dem(np.zeros((10, 10)), 0.0, 100.0, 10.0, -10.0, "EPSG:32616", False, "utm")
    path = write(tmp_path, rectangle_yaml(extra="  coordinates: lonlat\n"))
    with pytest.raises(SurveyError, match="needs a geographic DEM"):
        load_survey(path, projected)


def test_climb_and_hold_turn_climbs_to_the_entry_height_and_never_descends():
    from tfnmpc_ros.core.mission.survey import climb_and_hold

    gap, duration, x0 = climb_and_hold([600.0, 0.0], [600.0, 100.0], [1300.0, 380.0, 25.0, 0.02], 395.0)
    assert gap == pytest.approx(100.0) and duration == pytest.approx(math.pi * 50.0 / 25.0)
    np.testing.assert_array_equal(x0, [0.0, 395.0, 25.0, 0.0])  # climbs to the entry height, level
    _g, _d, x0 = climb_and_hold([600.0, 0.0], [600.0, 100.0], [1300.0, 410.0, 26.0, 0.0], 395.0)
    np.testing.assert_array_equal(x0, [0.0, 410.0, 26.0, 0.0])  # holds a higher altitude


def test_a_vertex_repeated_in_the_drawing_is_dropped_not_called_a_self_intersection():
    ring = [[0.0, 0.0], [100.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0], [0.0, 0.0]]
    s = Survey(area=ring, line_heading_deg=90.0, line_spacing_m=50.0)
    assert s.area.tolist() == [[0.0, 0.0], [100.0, 0.0], [100.0, 100.0], [0.0, 100.0]]
    with pytest.raises(SurveyError, match="intersects itself"):
        Survey(area=[[0.0, 0.0], [100.0, 100.0], [100.0, 0.0], [0.0, 100.0]], line_heading_deg=90.0,
               line_spacing_m=50.0)
