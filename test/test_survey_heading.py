"""The line heading of a survey chosen by the flyability verdict (core/mission/heading.py) and its CLI
(`tfnmpc survey --choose-heading`, `tfnmpc check --survey F --choose-heading`).

The synthetic field: a 160 m ridge running north-south (its contours along y), 100 m wide, across a
400 m square. North-south legs run along the contours on the flat either side of it; every other
heading crosses the ridge, which not even a free pitch clears. The DEM leaves 10 m beyond the lead-in
of east-west legs, too little for the diagonal legs, whose swaths reach past the square's corners
(their lead-ins start 132 m west of it): that heading has no plan. The sensor's swath equals the
spacing, so the north-south and east-west lines cover the square."""

import json
import math

import numpy as np
import pytest

from tfnmpc_ros.core.mission.heading import (
    HeadingCandidate,
    candidate_headings,
    choose,
    choose_heading,
    judge_candidates,
    plan_candidates,
)
from tfnmpc_ros.core.mission.survey import Survey, SurveyError
from tfnmpc_ros.core.mission.verdict import ESCAPE, FLYABLE, MARGINAL, UNFLYABLE, Verdict
from tfnmpc_ros.core.params import load_config
from tfnmpc_ros.core.terrain.dem import Dem

SQUARE = [[800.0, 800.0], [1200.0, 800.0], [1200.0, 1200.0], [800.0, 1200.0]]


def ridge_elevation():
    x = np.arange(690.0, 1351.0, 10.0)
    def s(v):
        return 1.0 / (1.0 + np.exp(-v / 15.0))
    z = 100.0 + 160.0 * (s(x - 950.0) - s(x - 1050.0))
    return np.tile(z, (121, 1))  # y from 1600 down to 400


def ridge_dem():
    return Dem(ridge_elevation(), 690.0, 1600.0, 10.0, -10.0, "EPSG:32633", False, "ridge")


def square_survey(heading=0.0, area=SQUARE):
    return Survey(area=np.array(area), line_heading_deg=heading, line_spacing_m=200.0, lead_in_m=100.0,
                  swath_m=200.0, source="field.yaml: survey")


def stub_verdict(level):
    return Verdict(level, 30.0, math.nan, 10.0, 2.0, 25.0)


def test_the_along_contour_heading_is_chosen_and_the_heading_off_the_dem_skipped():
    config = load_config([])
    seen = []
    choice = choose_heading(square_survey(), ridge_dem(), config, headings=(90.0, 45.0, 0.0),
                            on_leg=lambda done, total, c, k, v: seen.append((done, total, c.heading_deg, k)))
    by = {c.heading_deg: c for c in choice.candidates}
    assert choice.best.heading_deg == 0.0  # listed last: chosen by its shares, not its place
    assert by[0.0].flyable_share == 1.0 and by[0.0].unflyable_share == 0.0
    assert by[90.0].flyable_share == 0.0 and by[90.0].flyable_or_marginal_share == 0.0
    assert [v.level for v in by[90.0].verdicts] == [UNFLYABLE, UNFLYABLE]
    assert by[45.0].plan is None and "leaves the DEM" in by[45.0].skipped and "lead_in_m" in by[45.0].skipped
    assert not by[45.0].skipped.startswith("field.yaml")  # the table names the survey once
    # legs along the contours: constant x, on the flat either side of the ridge
    xs = sorted(float(leg.waypoints[0, 0]) for leg in choice.best.plan.legs)
    assert xs == pytest.approx([900.0, 1100.0]) and all(np.ptp(leg.waypoints[:, 0]) < 1e-6
                                                        for leg in choice.best.plan.legs)
    assert len(choice.best.fits) == 2 and choice.best.plan.survey.line_heading_deg == 0.0
    assert [s[0] for s in seen] == [1, 2, 3, 4] and {s[1] for s in seen} == {4}
    assert [s[2] for s in seen] == [90.0, 90.0, 0.0, 0.0]  # in the order given; the skipped one costs none
    json.dumps(choice.as_dict())  # the report stores it


def test_shares_weigh_the_surveyed_length_and_escape_counts_as_not_flyable():
    # a triangle: the legs differ in length (200 m and 400 m, each covering its swath of the slanted side),
    # so a share by leg count would differ from one by length
    triangle = [[800.0, 800.0], [1200.0, 800.0], [1200.0, 1200.0]]
    (c,) = plan_candidates(square_survey(90.0, triangle), ridge_dem_wide(), (0.0,))
    levels = iter([FLYABLE, MARGINAL])
    (judged,) = judge_candidates([c], lambda leg: (None, stub_verdict(next(levels))))
    surveyed = [leg.surveyed_m for leg in judged.plan.legs]
    assert surveyed == pytest.approx([200.0, 400.0])  # the western leg is cut short by the slanted side
    assert judged.flyable_share == pytest.approx(surveyed[0] / sum(surveyed)) and judged.flyable_share < 0.5
    assert judged.flyable_or_marginal_share == pytest.approx(1.0)
    levels = iter([ESCAPE, FLYABLE])
    (judged,) = judge_candidates([c], lambda leg: (None, stub_verdict(next(levels))))
    assert judged.flyable_or_marginal_share == pytest.approx(surveyed[1] / sum(surveyed))
    assert judged.unflyable_share == 0.0 and judged.counts()[ESCAPE] == 1


def ridge_dem_wide():
    """Flat and large: every heading of the square fits."""
    return Dem(np.full((201, 201), 100.0), 0.0, 2000.0, 10.0, -10.0, "EPSG:32633", False, "flat")


def test_ties_go_to_the_fewer_legs_then_to_the_earlier_candidate():
    dem = ridge_dem_wide()
    def all_flyable(leg):
        return (None, stub_verdict(FLYABLE))
    oblong = [[800.0, 800.0], [1200.0, 800.0], [1200.0, 1400.0], [800.0, 1400.0]]  # 400 m east, 600 m north
    cands = judge_candidates(plan_candidates(square_survey(90.0, oblong), dem, (90.0, 0.0)), all_flyable)
    assert [len(c.plan.legs) for c in cands] == [3, 2]
    assert choose(cands).best.heading_deg == 0.0
    cands = judge_candidates(plan_candidates(square_survey(90.0), dem, (90.0, 0.0)), all_flyable)
    assert choose(cands).best.heading_deg == 90.0  # equal in everything: the first listed
    # a lower unflyable share wins among equal flyable shares
    levels = iter([ESCAPE, ESCAPE, UNFLYABLE, ESCAPE])
    cands = judge_candidates(plan_candidates(square_survey(90.0), dem, (90.0, 0.0)),
                             lambda leg: (None, stub_verdict(next(levels))))
    assert choose(cands).best.heading_deg == 90.0 and cands[1].unflyable_share > 0


def test_candidate_headings_default_dedupe_and_errors():
    assert candidate_headings(square_survey(300.0)) == (300.0, 345.0, 30.0, 75.0)
    assert candidate_headings(square_survey(), [0.0, 360.0, 90.0, -270.0]) == (0.0, 90.0)
    with pytest.raises(SurveyError, match="field.yaml: survey: a candidate line heading .* nan"):
        candidate_headings(square_survey(), [0.0, float("nan")])
    skipped = [HeadingCandidate(0.0, skipped="no leg fits"), HeadingCandidate(90.0, skipped="leaves the DEM")]
    with pytest.raises(SurveyError, match="no candidate line heading gives a plan .*0 deg: no leg fits; 90 deg"):
        choose(skipped, "field.yaml: survey")


@pytest.fixture()
def field(tmp_path):
    np.savez(tmp_path / "ridge.npz", elevation=ridge_elevation(), x0=690.0, y0=1600.0, dx=10.0, dy=-10.0,
             crs="EPSG:32633")
    params = tmp_path / "ridge.yaml"
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n"
                      f"      dem_file: {tmp_path / 'ridge.npz'}\n      waypoints: [900.0, 700.0, 900.0, 1300.0]\n"
                      "      vertical_datum: EPSG:5773\n")
    survey = tmp_path / "field.yaml"
    survey.write_text("survey:\n  area: {polygon: " + json.dumps(SQUARE) + "}\n  line_heading_deg: 90\n"
                      "  line_spacing_m: 200\n  swath_m: 200\n  lead_in_m: 100\n")
    return tmp_path, params, survey


def test_survey_plan_only_prints_the_table_and_writes_the_chosen_plan(field, capsys):
    from tfnmpc_ros.app import survey_mission

    tmp, params, survey = field
    out = tmp / "out"
    rc = survey_mission.main(["--survey", str(survey), "--params-file", str(params), "--headings", "90,0,45",
                              "--plan-only", "--out", str(out)])
    text = capsys.readouterr()
    assert rc == 0, text.out + text.err
    assert "[survey] *    0.0 deg     2" in text.out and "100%" in text.out
    assert "45.0 deg  skipped: leg 0 (with lead_in_m = 100, lead_out_m = 50) leaves the DEM" in text.out
    assert "line heading 0.0 deg" in text.out and "leg verdicts" in text.err  # the progress on stderr
    legs = [np.array(f["geometry"]["coordinates"])[:, :2] for f in
            json.loads((out / "survey_plan.geojson").read_text())["features"] if f["properties"]["kind"] == "leg"]
    assert len(legs) == 2  # the chosen heading's plan: north-south lines (lon/lat), not the YAML's 90 deg
    assert all(np.ptp(leg[:, 0]) < 0.05 * np.ptp(leg[:, 1]) for leg in legs)


@pytest.mark.slow
def test_the_best_heading_unflyable_is_refused_before_takeoff_and_check_exits_1(field, capsys):
    from tfnmpc_ros.app import check, survey_mission

    tmp, params, survey = field
    rc = survey_mission.main(["--survey", str(survey), "--params-file", str(params), "--choose-heading",
                              "--headings", "45,90", "--no-record", "--quiet", "--out", str(tmp / "out")])
    text = capsys.readouterr()
    assert rc == 1, text.out + text.err
    assert "*   90.0 deg" in text.out and "REFUSED before takeoff: leg 1, leg 2 unflyable" in text.out
    # --quiet; no node
    assert "[guidance]" not in text.out and "[sim]" not in text.out and "leg verdicts" not in text.err
    assert check.main(["--params", str(params), "--survey", str(survey), "--headings", "45,90", "--quiet"]) == 1
    assert "leg 1: UNFLYABLE" in capsys.readouterr().out
    assert check.main(["--params", str(params), "--survey", str(survey), "--headings", "0,45", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "*    0.0 deg" in out and "leg 2: FLYABLE" in out


def test_the_survey_report_records_the_candidates_and_their_shares():
    from tfnmpc_ros.app.survey_mission import report_markdown

    levels = iter([FLYABLE, ESCAPE, FLYABLE, FLYABLE])
    cands = plan_candidates(square_survey(90.0), ridge_dem_wide(), (90.0, 0.0)) + [
        HeadingCandidate(45.0, skipped="leg 0 (with lead_in_m = 100.0) leaves the DEM at [0.0, 0.0]")]
    choice = choose(judge_candidates(cands, lambda leg: (None, stub_verdict(next(levels)))))
    doc = json.loads(json.dumps(choice.as_dict()))
    assert doc["chosen_heading_deg"] == 0.0
    assert [(c["heading_deg"], c.get("flyable_share"), c["chosen"]) for c in doc["candidates"]] == [
        (90.0, 0.5, False), (0.0, 1.0, True), (45.0, None, False)]
    totals = dict.fromkeys(["surveyed_length_m", "flight_time_s", "surveyed_clearance_error_rms_m",
                            "surveyed_clearance_error_max_m", "within_1m_dem_share", "within_2m_dem_share",
                            "within_2m_h_r_share", "min_clearance_m"], 0.0)
    report = {"survey": "field", "clearance_m": 30.0, "min_clearance_m": 10.0, "legs_planned": 2, "passed": True,
              "totals": dict(totals, legs_completed=2), "legs": [], "turns": [], "heading_choice": doc}
    md = report_markdown(report)
    assert "Line heading 0 deg chosen by the flyability verdict" in md
    assert "| 90 | 2 | 800 | 50% | 50% | 0% |  |" in md and "| 0 | 2 | 800 | 100% | 100% | 0% | yes |" in md
    assert "| 45 | skipped: leg 0 (with lead_in_m = 100.0) leaves the DEM" in md


def test_heading_options_are_checked(capsys):
    from tfnmpc_ros.app import check, survey_mission

    with pytest.raises(SystemExit) as exc:
        check.main(["--choose-heading"])
    assert exc.value.code == 2 and "give --survey" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        survey_mission.parse_args(["--headings", "0,east"])
    assert exc.value.code == 2 and "degrees separated by commas" in capsys.readouterr().err
    args = survey_mission.parse_args(["--headings", "0, 90"])
    assert args.choose_heading and args.headings == [0.0, 90.0]
