"""Closed loops over a true ground that is not the DEM, with the range sensor and the terrain estimator in process
(core/mission/ground_run.py): what the estimator must show (docs/ground.md, docs/faults.md)."""

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
from tfnmpc_ros.core.mission.ground_run import fly_over_ground, run_ground
from tfnmpc_ros.core.mission.metrics import metrics_for_run
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.ground import GroundProfile, ground_for_fit
from tfnmpc_ros.core.terrain.profile import dem_elevation_along, fit_from_params

SCENARIO_S = dict(ground_bias_m=3.0, ground_error_sigma_m=5.0, ground_error_correlation_m=300.0, ground_seed=1)


@pytest.fixture(scope="module")
def course():
    config = Config()
    fit = fit_from_params(config.terrain)
    return fit, floor_for_fit(fit, config.terrain)


def configured(truth=None, sensor=True, estimator=True, **range_settings) -> Config:
    c = Config()
    return c.replace(truth=dataclasses.replace(c.truth, **(truth or {})),
                     range=dataclasses.replace(c.range, enabled=sensor, forward_beam=True, **range_settings),
                     estimator=dataclasses.replace(c.estimator, enabled=estimator))


def test_nothing_on_flies_the_loop_of_today_bit_for_bit(course):
    fit, floor = course
    config = Config()
    old = run_closed_loop(config, fit.model, floor=floor, end_m=150.0)
    new = fly_over_ground(config, fit, floor, run_ground(fit, config).at, end_m=150.0).log
    np.testing.assert_array_equal(old.x, new.x)
    np.testing.assert_array_equal(old.u, new.u)


def test_the_sensor_in_process_changes_no_flight(course):
    # reading the sensor inside each interval integrates it in pieces: the same RK4 steps in the same order
    fit, floor = course
    config = configured(sensor=True, estimator=False)
    old = run_closed_loop(config, fit.model, floor=floor, end_m=150.0)
    flight = fly_over_ground(config, fit, floor, run_ground(fit, config).at, end_m=150.0)
    np.testing.assert_array_equal(old.x, flight.log.x)
    assert len(flight.readings) == 2 * (round(flight.log.t[-1] * 25.0) + 1)   # 25 Hz, two beams
    nadir = flight.readings[flight.readings[:, 3] == 0]
    np.testing.assert_allclose(nadir[:, 4], nadir[:, 2] - dem_elevation_along(fit, nadir[:, 1]), atol=0.3)


def test_a_pure_bias_is_estimated_to_0_2_m_within_5_s(course):
    fit, floor = course
    config = configured({"ground_bias_m": 4.0})
    flight = fly_over_ground(config, fit, floor, ground_for_fit(fit, config).at, end_m=250.0, keep_estimates=True)
    t = flight.estimates[:, 0]
    assert t[-1] > 8.0
    for t_k, est, x in zip(t, flight.guidance.estimates, flight.log.x):
        if t_k >= 5.0:  # at the vehicle and as far ahead as the forward beam has seen
            ahead = x[0] + np.linspace(0.0, 80.0, 17)
            assert np.max(np.abs(est.delta_at(ahead) - 4.0)) <= 0.2, (t_k, est.delta_at(ahead))


def canopy(fit, height_m: float, start_m: float, length_m: float):
    """The DEM plus a block of canopy the DEM misses, `height_m` tall over [start_m, start_m + length_m]."""
    base = GroundProfile(fit.dem, fit.path)

    def at(p):
        p = np.asarray(p, dtype=float)
        return base.at(p) + np.where((p >= start_m) & (p <= start_m + length_m), height_m, 0.0)
    return at


def test_a_canopy_patch_the_dem_misses_is_climbed_over_with_h_min_kept(course):
    fit, floor = course
    h_min, h_c = Config().guidance.min_clearance_m, Config().guidance.clearance_m
    ground = canopy(fit, 15.0, 500.0, 200.0)   # 15 m of trees over 200 m, not in the DEM
    dem_only = fly_over_ground(configured(sensor=False, estimator=False), fit, floor, ground, end_m=800.0)
    flown = fly_over_ground(configured(), fit, floor, ground, end_m=800.0, keep_estimates=True)
    x, x_dem = flown.log.x, dem_only.log.x
    clear, clear_dem = x[:, 1] - ground(x[:, 0]), x_dem[:, 1] - ground(x_dem[:, 0])
    assert clear.min() >= h_min, clear.min()                  # h_min kept above the canopy
    top = (x[:, 0] >= 600.0) & (x[:, 0] <= 700.0)             # the patch's second half
    assert np.all(clear[top] > h_c - 2.0)                     # climbed over it, at least to the sensor height
    assert np.all(clear_dem[(x_dem[:, 0] >= 600.0) & (x_dem[:, 0] <= 700.0)] < h_c - 12.0)  # the DEM alone: 15 m
    k = int(np.argmin(np.abs(x[:, 0] - 650.0)))
    assert flown.guidance.estimates[k].delta_at(650.0) == pytest.approx(15.0, abs=0.5)
    assert flown.counters["range_steps"] >= 1               # taken as a step of the ground, not as outliers


@pytest.fixture(scope="module")
def scenario_s_runs(course):
    """Scenario S over the first 1300 m, clean and with 5 % outliers and 1 s dropouts every 20 s."""
    fit, floor = course
    out = {}
    for name, faults in (("clean", {}), ("faults", dict(outlier_probability=0.05, dropout_period_s=20.0,
                                                         dropout_duration_s=1.0))):
        config = configured(SCENARIO_S, **faults)
        ground = ground_for_fit(fit, config)
        flight = fly_over_ground(config, fit, floor, ground.at, end_m=1300.0, keep_estimates=name == "faults")
        out[name] = (flight, metrics_for_run(flight.log, fit, config, ground))
    return out


def test_outliers_are_rejected_and_counted(scenario_s_runs):
    flight, m = scenario_s_runs["faults"]
    made, counted = flight.sensor_outliers, flight.counters["range_outliers"]
    assert made > 100
    # an early return is gated out unless it falls within the gate: for the forward beam, whose footprint's ground
    # is still uncertain, about one in ten (measured 114 of 127)
    assert 0.8 * made <= counted <= made, (made, counted)
    clean = scenario_s_runs["clean"][1]
    assert m["clearance_error_rms_m"] <= 1.1 * clean["clearance_error_rms_m"]
    assert m["within_2m_share"] >= 0.9 * clean["within_2m_share"]


def test_a_dropout_falls_back_to_the_prior_and_recovers(scenario_s_runs):
    flight, _m = scenario_s_runs["faults"]
    t, sigma = flight.estimates[:, 0], flight.estimates[:, 3]
    dropout = np.array([f[0] for f in flight.guidance.flags])
    assert flight.counters["range_dropouts"] == 2                 # at 20 s and 40 s
    for start in (20.0, 40.0):
        inside = (t > start + 0.55) & (t < start + 1.0)
        assert dropout[inside].all() and not dropout[(t > start - 2.0) & (t < start)].any()
        assert not dropout[(t > start + 1.2) & (t < start + 3.0)].any()          # returns again
        # the ground 150 m ahead, beyond the forward beam's last footprints, falls back to the prior: its
        # uncertainty grows through the dropout, and the returns bring it down again
        ahead = np.array([est.sigma_at(x[0] + 150.0) for est, x in zip(flight.guidance.estimates, flight.log.x)])
        during = ahead[(t >= start) & (t < start + 1.0)]
        assert np.all(np.diff(during) > 0) and during[-1] > 1.1 * during[0]
        assert ahead[np.argmin(np.abs(t - (start + 3.0)))] < during[-1]
        assert sigma[(t >= start) & (t < start + 1.0)].max() > 1.5 * sigma[np.argmin(np.abs(t - (start - 0.2)))]


def test_the_estimator_holds_the_sensor_height_on_scenario_s(scenario_s_runs, course):
    fit, floor = course
    _flight, m = scenario_s_runs["clean"]
    config = configured(SCENARIO_S, sensor=False, estimator=False)
    ground = ground_for_fit(fit, config)
    dem_only = metrics_for_run(fly_over_ground(config, fit, floor, ground.at, end_m=1300.0).log, fit, config,
                               ground)
    assert m["clearance_error_rms_m"] < 0.5 * dem_only["clearance_error_rms_m"]
    assert m["within_2m_share"] > 0.85 > dem_only["within_2m_share"]
    assert m["min_clearance_dem_m"] < m["min_clearance_m"]   # the DEM's clearance is reported beside it
    assert math.isfinite(m["within_2m_dem_share"])


SHARED_10M = Path(__file__).resolve().parents[2] / "shared" / "dems" / "alpine_arzleralm_dem.tif"


@pytest.mark.skipif(not SHARED_10M.exists(), reason="the shared 10 m DEM is not here")
def test_a_30_m_dem_over_its_10_m_ground_with_the_estimator(tmp_path):
    """The realistic pair of scripts/make_ground_pair.py: a 10 m DEM as the ground, the same smoothed to 30 m plus
    2 m as the guidance's; an 800 m path of the Arzler Alm crop with little relief."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("pair", Path(__file__).resolve().parents[1] / "scripts" /
                                                  "make_ground_pair.py")
    pair = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(pair)
    ground_file, dem_file, rms, _worst = pair.make_pair(SHARED_10M, tmp_path)
    assert 2.0 < rms < 10.0                       # the coarse DEM is metres off the ground
    out = {}
    for name, on in (("dem", False), ("estimator", True)):
        c = configured({"ground_dem_file": str(ground_file)}, sensor=on, estimator=on)
        c = c.replace(terrain=dataclasses.replace(c.terrain, dem_file=str(dem_file), vertical_datum="egm96",
                                                  waypoints=(80170.2, 239397.0, 80933.2, 239637.4)))
        fit = fit_from_params(c.terrain)
        floor = floor_for_fit(fit, c.terrain)
        ground = ground_for_fit(fit, c)
        out[name] = metrics_for_run(fly_over_ground(c, fit, floor, ground.at).log, fit, c, ground)
    assert out["estimator"]["steps_below_h_min"] == 0 and out["estimator"]["reached_end"]
    assert out["estimator"]["clearance_error_rms_m"] < 0.6 * out["dem"]["clearance_error_rms_m"], out
    assert out["estimator"]["within_2m_share"] > out["dem"]["within_2m_share"] + 0.2
