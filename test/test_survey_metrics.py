"""core/mission/survey_metrics.py: surveyed-stretch shares, turn clearance, failure reasons."""

import math

import numpy as np
import pytest

from tfnmpc_ros.core.mission.survey_metrics import (
    LegTrack,
    leg_metrics,
    survey_failure,
    survey_totals,
    turn_clearance,
)
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.dem import load_dem
from tfnmpc_ros.core.terrain.profile import dem_elevation_along, fit_terrain

LEG = [[-84.1720, 36.6000], [-84.1686, 36.6000]]


@pytest.fixture(scope="module")
def fit():
    tp = Config().terrain
    return fit_terrain(load_dem(Config().dem_path()), LEG, tp.num_samples, tp.order, tp.check_spacing_m)


def track_with_error(fit, error_of_p_x, h_c=30.0, step_m=2.5):
    p_x = np.arange(0.0, fit.model.length_m + step_m, step_m)
    h = dem_elevation_along(fit, p_x) + h_c + error_of_p_x(p_x)
    x = np.column_stack([p_x, h, np.full_like(p_x, 25.0), np.zeros_like(p_x)])
    k = len(p_x) - 1
    return LegTrack(t_s=p_x / 25.0, x=x, u=np.zeros((k, 2)), solve_time_s=np.full(k, 1e-3))


def test_shares_are_of_the_surveyed_distance_only(fit):
    """Error 5 m on the lead-in (first 100 m), 1.5 m on the next 100 m, 0.5 m after: the lead-in does not
    count, so within +-2 m is 100 % and within +-1 m is (L - 200) / (L - 100) up to one tick interval."""
    L, s0 = fit.model.length_m, 100.0
    tr = track_with_error(fit, lambda p: np.where(p < s0, 5.0, np.where(p < 200.0, 1.5, 0.5)))
    m = leg_metrics(tr, fit, s0, 30.0, Config())
    assert m["surveyed_length_m"] == pytest.approx(L - s0)
    assert m["within_2m_dem_share"] == pytest.approx(1.0)
    assert m["within_1m_dem_share"] == pytest.approx((L - 200.0) / (L - s0), abs=2.5 / (L - s0))
    assert m["surveyed_clearance_error_max_m"] == pytest.approx(1.5)
    assert m["min_clearance_m"] == pytest.approx(30.5, abs=1e-9)  # over the whole leg: the 0.5 m stretch
    assert m["reached_end"] and not m["below_terrain"]
    # against the fitted reference the shares differ by the fit's own error only
    assert abs(m["within_2m_h_r_share"] - 1.0) < 0.05


def test_totals_are_distance_weighted_and_a_low_leg_fails(fit):
    good = leg_metrics(track_with_error(fit, lambda p: np.zeros_like(p)), fit, 100.0, 30.0, Config())
    low = leg_metrics(track_with_error(fit, lambda p: np.where(p > 150.0, -25.0, 0.0)), fit, 100.0, 30.0, Config())
    totals = survey_totals([good, low], [])
    assert totals["within_1m_dem_share"] == pytest.approx(0.5 * (1.0 + low["within_1m_dem_share"]))
    assert totals["min_clearance_m"] == pytest.approx(5.0, abs=1e-9)
    why = survey_failure(totals, [good, low], [], Config())
    # the bound, its limit, the value, the leg and where along it
    assert why.startswith("clearance 5.00 m above the DEM below h_min 10 m on leg 2 at ")
    assert survey_failure(survey_totals([good], []), [good], [], Config()) == ""


def test_turn_clearance_samples_the_half_circle_and_fails_below_h_min():
    dem = load_dem(Config().dem_path())
    frame = dem.local_frame(-84.17, 36.60)
    end, start = (-84.1686, 36.6000), (-84.1686, 36.6009)  # 100 m north, flying east at the end
    t = turn_clearance(dem, frame, end, start, np.array([1.0, 0.0]), altitude_m=1000.0, corridor_m=10.0)
    assert t["gap_m"] == pytest.approx(100.0, rel=0.01) and t["radius_m"] == pytest.approx(0.5 * t["gap_m"])
    # the highest point of the arc region is at least the DEM at the apex, east of the leg ends
    apex = frame.inverse(*(np.array(frame.forward(*end)) + np.array([t["radius_m"], 0.5 * t["gap_m"]])))
    assert t["max_dem_m"] >= float(dem.elevation_at(*apex)) - 1e-9
    assert t["clearance_m"] == pytest.approx(1000.0 - t["max_dem_m"])
    low = dict(turn_clearance(dem, frame, end, start, np.array([1.0, 0.0]), t["max_dem_m"] + 5.0, 10.0), after_leg=0)
    totals = {"legs": 1, "legs_completed": 1}
    assert "turn after leg 1" in survey_failure(totals, [], [low], Config())
    off = dict(turn_clearance(dem, frame, end, (-84.42, 36.6), np.array([1.0, 0.0]), 1000.0, 10.0), after_leg=0)
    assert math.isnan(off["clearance_m"]) and "turn after leg 1" in survey_failure(totals, [], [off], Config())


def test_bounds_are_those_the_ocp_has(fit):
    """With guidance.input_constraints = exact the bound metrics judge the thrusts, not the paper's
    box: a climb command above the box's u2 limit that the rotors can give is no violation."""
    import dataclasses

    from tfnmpc_ros.core.vehicle.exact_limits import ExactThrustLimits
    from tfnmpc_ros.core.vehicle.point_mass import input_bounds

    cfg = Config()
    exact = cfg.replace(guidance=dataclasses.replace(cfg.guidance, input_constraints="exact", solver="ipopt"))
    tr = track_with_error(fit, lambda p: np.zeros_like(p))
    lim = ExactThrustLimits(exact.vehicle, exact.aero)
    u_hi = input_bounds(cfg.vehicle)[1]
    # T_F at its limit, T_R mid-range: u2 above the box's u2_hi at level flight (measured 35.98 N > 34.15 N)
    u = lim.pseudo_controls(tr.x[0], [20.0, lim.T_hi[1]])
    assert u[1] > u_hi[1] + 1.0
    tr = dataclasses.replace(tr, u=np.tile(u, (len(tr.u), 1)))
    assert leg_metrics(tr, fit, 100.0, 30.0, cfg)["bound_violated"]
    m = leg_metrics(tr, fit, 100.0, 30.0, exact)
    assert not m["bound_violated"] and m["max_input_violation_n"] <= 1e-6


def test_a_leg_below_v_min_is_a_note_within_the_tolerance_and_a_failure_beyond(fit):
    """V_T is a soft limit: 0.3 m/s below V_min (a gust) is reported, 1.2 m/s below fails, both messages
    naming V_T, V_min, the leg and where along it."""
    from tfnmpc_ros.core.mission.outcome import SPEED_TOLERANCE_MPS
    from tfnmpc_ros.core.mission.survey_metrics import survey_notes

    def leg(dip):
        tr = track_with_error(fit, lambda p: np.zeros_like(p))
        x = tr.x.copy()
        x[40, 2] = 22.0 - dip  # 100 m along the leg (2.5 m per tick)
        return leg_metrics(dataclasses.replace(tr, x=x), fit, 100.0, 30.0, Config())

    import dataclasses

    good, gust, slow = leg(0.0), leg(0.3), leg(SPEED_TOLERANCE_MPS + 0.2)
    assert not gust["bound_violated"] and not slow["bound_violated"]  # V_T is not a commanded bound
    assert survey_failure(survey_totals([good, gust], []), [good, gust], [], Config()) == ""
    (note,) = survey_notes([good, gust], Config())
    assert note.startswith("V_T 21.70 m/s below V_min 22 m/s on leg 2 at 100 m")
    why = survey_failure(survey_totals([good, slow], []), [good, slow], [], Config())
    assert why.startswith("V_T 20.80 m/s below V_min 22 m/s on leg 2 at 100 m") and "tolerance" in why
