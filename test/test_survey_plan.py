"""The plan before flight: lead-ins sized from the whole-path optimum on the model flown
(core/mission/lead_in.py) and the plan summary and swath check of `tfnmpc survey --plan-only`."""

import dataclasses
import json

import numpy as np
import pytest

from tfnmpc_ros.app import survey_mission
from tfnmpc_ros.app.survey_mission import load_plan, survey_config
from tfnmpc_ros.core.mission.lead_in import size_lead_ins
from tfnmpc_ros.core.params import config_dir, load_config
from tfnmpc_ros.core.terrain.profile import load_terrain_dem

CONFIG_DIR = config_dir()
FIELD = CONFIG_DIR / "survey_field.yaml"


def flight_config(*extra):
    files = [CONFIG_DIR / n for n in ("vehicle.yaml", "guidance.yaml", "sim.yaml", "terrain_server.yaml")]
    return load_config([f for f in files if f.exists()] + [CONFIG_DIR / e for e in extra])


@pytest.mark.slow
def test_the_real_airframe_gets_the_lead_ins_it_needs_at_the_area_s_edge():
    """With its attitude held the airframe cannot come within the tolerance of h_c over the first 100 m of
    legs 1, 3 and 7 of the bundled field (flown: out of it over 193 m, 258 m and 50 m of the area). Sized
    from the optimum, every leg starts where it can, whatever speed the turn before it keeps."""
    from tfnmpc_ros.core.mission.coverage import SensorRule
    from tfnmpc_ros.core.mission.lead_in import forecast_leg, start_speeds

    config = flight_config("truth_model.yaml", "envelope.yaml")
    dem, _ = load_terrain_dem(config.terrain, config.base_dir)
    plan = load_plan(FIELD, dem, config)
    config = survey_config(plan, config)
    sized, forecasts = size_lead_ins(plan, dem, config)
    lead_ins = [leg.surveyed_from_m for leg in sized.legs]
    assert lead_ins[0] == 150.0 and lead_ins[2] >= 150.0 and lead_ins[6] >= 150.0 and max(lead_ins) <= 800.0
    for k in (0, 2, 6):
        (first, run), (_longest, zero) = forecasts[k].tried_m[0], forecasts[k].tried_m[-1]
        assert first == 100.0 and run > 40.0 and zero == 0.0, forecasts[k].tried_m
    # leg 1 starts from the sim's initial state: 212 m of its first 100 m-lead-in stretch out of tolerance
    assert forecasts[0].tried_m[0][1] == pytest.approx(212.0, abs=30.0)
    assert all(f.start_run_m == 0.0 and f.out_of_tolerance_m == 0.0 and f.in_tolerance_share == 1.0
               for f in forecasts)
    # leg 3 with a 150 m lead-in is fine at the forecast speed but not at the fastest planned (a descent
    # ends leg 2 at 29.5 m/s in flight): the sizing takes the worst
    assert start_speeds(config, forecasts[2].x0)[1:] == (22.0, 29.5)
    from tfnmpc_ros.core.mission.survey import with_lead_in
    from tfnmpc_ros.core.terrain.profile import fit_terrain

    tp = config.terrain
    leg = with_lead_in(sized, 2, 150.0, dem)
    fit = fit_terrain(dem, leg.waypoints, tp.num_samples, tp.order, tp.check_spacing_m)
    x0 = forecasts[2].x0.copy()
    x0[1] = max(x0[1], fit.model.h_t(0.0) + 30.0)
    fast = forecast_leg(config, SensorRule.of(plan.survey), fit, 2, 150.0, np.array([0.0, x0[1], 29.5, 0.0]))
    assert fast.start_run_m > 100.0
    for a, b in zip(plan.legs, sized.legs):  # the surveyed stretch is the same, the start moves back
        np.testing.assert_allclose(a.waypoints[1], b.waypoints[1], atol=1e-12)
        assert b.length_m - b.surveyed_from_m == pytest.approx(a.length_m - a.surveyed_from_m)
    # the turn after leg 2 is the climb-and-hold from the optimum's last state of leg 2
    assert forecasts[2].x0[1] == pytest.approx(max(forecasts[1].x_end[1], forecasts[2].fit.model.h_t(0.0) + 30.0))
    fixed, kept = size_lead_ins(dataclasses.replace(plan, survey=dataclasses.replace(plan.survey, size_lead_in=False)),
                                dem, config)
    assert [leg.surveyed_from_m for leg in fixed.legs] == [100.0] * 7
    assert kept[0].out_of_tolerance_m > 100.0  # the 100 m lead-in leaves the start of leg 1 out of tolerance


@pytest.mark.slow
def test_plan_only_prints_the_summary_and_refuses_a_plan_with_gaps(tmp_path, capsys):
    narrow = tmp_path / "narrow.yaml"
    narrow.write_text(FIELD.read_text().replace("lead_in_m: 100.0", "lead_in_m: 100.0\n  swath_m: 60.0\n"
                                                                    "  size_lead_in: false"))
    out = tmp_path / "out"
    rc = survey_mission.main(["--survey", str(narrow), "--plan-only", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 1, text
    assert "[survey] the swaths (60 m) leave" in text and "REFUSED: the plan leaves" in text
    assert "around lon -84.1" in text and "--allow-gaps" in text
    doc = json.loads((out / "survey_plan.json").read_text())
    # 8 lines 100 m apart (the outermost 25 m inside the 750 m wide field, within half a swath of its
    # edges) with a 60 m swath: 40 m between every two uncovered, 5 m of each outer swath beyond the field
    assert len(doc["legs"]) == 8
    assert doc["totals"]["plan_coverage"] == pytest.approx((8 * 60.0 - 2 * 5.0) / 750.0, abs=1e-6)
    assert survey_mission.main(["--survey", str(narrow), "--plan-only", "--allow-gaps", "--out", str(out),
                                "--quiet"]) == 0
    capsys.readouterr()
    rc = survey_mission.main(["--survey", str(FIELD), "--plan-only", "--out", str(out), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "swaths cover 100.00% of the area, expected coverage 100.0%" in text
    doc = json.loads((out / "survey_plan.json").read_text())
    assert [m["leg"] for m in doc["legs"]] == list(range(1, 8)) and {m["verdict"] for m in doc["legs"]} == {"flyable"}
    t = doc["totals"]
    # 7 legs of 1.2 km with their lead-ins and 50 m lead-outs, and 6 half circles from a leg's end to the
    # next one's lead-in start on the same side of the area (100 m across, lead-in - lead-out along)
    lead_ins = [m["lead_in_m"] for m in doc["legs"]]
    assert {m["lead_out_m"] for m in doc["legs"]} == {50.0}
    turns = sum(0.5 * np.pi * np.hypot(100.0, a - 50.0) for a in lead_ins[1:])
    assert t["turns_m"] == pytest.approx(turns, rel=2e-3)
    assert t["distance_m"] == pytest.approx(7 * 1250.0 + sum(lead_ins) + turns, rel=2e-3)
    assert t["flight_time_s"] == pytest.approx(t["distance_m"] / 25.0, rel=0.05)
    assert t["expected_coverage"] == 1.0 and t["plan_coverage"] == 1.0
    md = (out / "survey_plan.md").read_text()
    assert "| 1 | 1350 | 1200 | 100 |" in md and "flyable | 100.0% | 0 |" in md
    assert (out / "survey_plan_map.png").stat().st_size > 50_000
