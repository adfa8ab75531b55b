"""The true ground (core/terrain/ground.py), the laser altimeter (core/vehicle/range_sensor.py) and the terrain
estimator's faults (core/terrain/estimator.py), without a closed loop."""

import dataclasses
import math

import numpy as np
import pytest

from tfnmpc_ros.core.params import Config, ConfigError, load_config
from tfnmpc_ros.core.params.sensing import EstimatorParams, RangeParams
from tfnmpc_ros.core.terrain.dem import DemError
from tfnmpc_ros.core.terrain.estimator import RangeReading, TerrainEstimator, beam_angle
from tfnmpc_ros.core.terrain.floor import floor_for_fit
from tfnmpc_ros.core.terrain.ground import TrueGround, _Field, ground_dem, ground_for_fit
from tfnmpc_ros.core.terrain.ground_filter import GroundPrior, dem_profile
from tfnmpc_ros.core.terrain.profile import dem_elevation_along, fit_from_params
from tfnmpc_ros.core.vehicle.range_sensor import RangeSensor, slant_range

SCENARIO_S = dict(ground_bias_m=3.0, ground_error_sigma_m=5.0, ground_error_correlation_m=300.0, ground_seed=1)


@pytest.fixture(scope="module")
def fit():
    return fit_from_params(Config().terrain)


def with_truth(**truth) -> Config:
    c = Config()
    return c.replace(truth=dataclasses.replace(c.truth, **truth))


def test_ground_model_off_is_the_dem_itself(fit):
    config = Config()
    assert not config.truth.ground_model
    assert ground_dem(fit.dem, config, fit.path.waypoints) is fit.dem
    p = np.linspace(0.0, fit.model.length_m, 500)
    np.testing.assert_array_equal(ground_for_fit(fit, config).at(p), dem_elevation_along(fit, p))


def test_the_lattice_reproduces_the_dem_bilinear_surface(fit):
    # a field too small to matter: only the sub-lattice's interpolation of the DEM is seen
    g = ground_for_fit(fit, with_truth(ground_error_sigma_m=1e-12))
    assert g.ground is not fit.dem and g.ground.dx == pytest.approx(fit.dem.dx / math.ceil(74.4 / 5.0), rel=0.1)
    p = np.linspace(0.0, fit.model.length_m, 3000)
    assert np.max(np.abs(g.at(p) - dem_elevation_along(fit, p))) < 1e-6


def test_bias_alone_shifts_the_source_grid(fit):
    g = ground_for_fit(fit, with_truth(ground_bias_m=-7.5))
    p = np.linspace(0.0, fit.model.length_m, 200)
    np.testing.assert_allclose(g.at(p) - dem_elevation_along(fit, p), -7.5, atol=1e-9)


def test_error_field_has_its_rms_and_its_correlation_length():
    f = _Field.draw(5.0, 300.0, seed=3)
    east = np.arange(0.0, 30000.0, 10.0)
    north = np.arange(0.0, 20000.0, 500.0)          # 40 lines 500 m apart
    v = f.on_lattice(east, north)                   # (40, 3000)
    assert np.sqrt(np.mean(v ** 2)) == pytest.approx(5.0, rel=0.15)
    lag = 30                                        # 300 m: the correlation falls to exp(-1)
    corr = np.mean(v[:, :-lag] * v[:, lag:]) / np.mean(v ** 2)
    assert corr == pytest.approx(math.exp(-1.0), abs=0.1)


def test_same_seed_same_ground_whatever_the_box(fit):
    config = with_truth(**SCENARIO_S)
    tg = TrueGround(fit.dem, config.truth)
    wp = fit.path.waypoints
    a = tg.around(wp, margin_m=300.0)
    b = TrueGround(fit.dem, config.truth).around(wp[:1], margin_m=800.0)  # another box around the start
    pts = fit.path.point_at(np.linspace(0.0, 400.0, 50))
    np.testing.assert_allclose(a.elevation_at(pts[:, 0], pts[:, 1]), b.elevation_at(pts[:, 0], pts[:, 1]), atol=1e-9)
    other = TrueGround(fit.dem, dataclasses.replace(config.truth, ground_seed=2)).around(wp)
    assert np.max(np.abs(other.elevation_at(pts[:, 0], pts[:, 1]) - a.elevation_at(pts[:, 0], pts[:, 1]))) > 1.0


def test_patches_cover_their_share_with_their_height(fit):
    g = ground_for_fit(fit, with_truth(ground_patch_height_m=15.0, ground_patch_share=0.2, ground_seed=4))
    z = g.ground.elevation
    src = TrueGround(fit.dem, with_truth(ground_error_sigma_m=1e-12).truth).around(fit.path.waypoints)
    diff = z - src.elevation
    assert set(np.unique(np.round(diff, 6))) <= {0.0, 15.0}
    assert np.mean(diff > 7.5) == pytest.approx(0.2, abs=0.05)


def _npz(path, z, x0=0.0, y0=1000.0, dx=10.0, dy=-10.0, crs="EPSG:32633"):
    np.savez(path, elevation=z, x0=x0, y0=y0, dx=dx, dy=dy, crs=crs)
    return path


def test_a_second_dem_is_the_true_ground_and_must_share_the_crs(tmp_path):
    x = np.arange(0.0, 1000.0, 10.0)
    dem = _npz(tmp_path / "dem.npz", np.tile(100.0 + 0.0 * x, (100, 1)))
    lidar = _npz(tmp_path / "lidar.npz", np.tile(100.0 + 3.0 * np.sin(x / 50.0), (100, 1)))
    config = load_config([])
    terrain = dataclasses.replace(config.terrain, dem_file=str(dem), waypoints=(100.0, 500.0, 900.0, 500.0))
    config = config.replace(terrain=terrain, truth=dataclasses.replace(config.truth, ground_dem_file=str(lidar)))
    fit = fit_from_params(config.terrain)
    g = ground_for_fit(fit, config)
    p = np.linspace(0.0, 800.0, 81)
    np.testing.assert_allclose(g.at(p), 100.0 + 3.0 * np.sin((100.0 + p) / 50.0), atol=0.05)
    wrong = _npz(tmp_path / "wrong.npz", np.tile(100.0 + 0.0 * x, (100, 1)), crs="EPSG:32634")
    bad = config.replace(truth=dataclasses.replace(config.truth, ground_dem_file=str(wrong)))
    with pytest.raises(DemError, match="CRS of the guidance's DEM"):
        ground_for_fit(fit, bad)


def test_ground_settings_are_validated():
    with pytest.raises(ConfigError, match="ground_patch_share"):
        with_truth(ground_patch_share=0.95)
    with pytest.raises(ConfigError, match="ground_error_correlation_m"):
        with_truth(ground_error_correlation_m=0.0)
    with pytest.raises(ConfigError, match="min_range_m"):
        RangeParams(min_range_m=300.0)
    with pytest.raises(ConfigError, match="dropout_duration_s"):
        RangeParams(dropout_period_s=1.0, dropout_duration_s=2.0)
    with pytest.raises(ConfigError, match="cannot both be 0"):
        EstimatorParams(bias_sigma_m=0.0, error_sigma_m=0.0)


# --- the sensor ----------------------------------------------------------------------------------------
def flat(z0=100.0):
    return lambda p: np.full(np.shape(p), z0)


def test_slant_range_of_nadir_and_tilted_beams():
    assert slant_range(flat(), 0.0, 130.0, 0.0, 200.0) == pytest.approx(30.0)
    beta = math.radians(70.0)
    assert slant_range(flat(), 0.0, 130.0, beta, 200.0) == pytest.approx(30.0 / math.cos(beta), abs=1e-3)
    # a 20 m step 40 m ahead: the beam, 40 cot(70 deg) = 14.6 m down there, hits its face; a 10 m one it passes
    # over, to land on its top 20 m down, 20 tan(70 deg) = 54.9 m ahead
    for height, ahead in ((20.0, 40.0), (10.0, 20.0 * math.tan(beta))):
        step = lambda p, z=100.0 + height: np.where(np.asarray(p) >= 40.0, z, 100.0)  # noqa: E731
        r = slant_range(step, 0.0, 130.0, beta, 200.0)
        assert r * math.sin(beta) == pytest.approx(ahead, abs=0.05)
    assert math.isinf(slant_range(flat(), 0.0, 330.0, 0.0, 200.0))       # beyond the maximum range
    assert math.isinf(slant_range(flat(), 0.0, 130.0, 1.5, 200.0))       # grazing: no ground within range


def test_sensor_faults_dropouts_stuck_and_outliers_as_set():
    p = RangeParams(enabled=True, rate_hz=25.0, noise_m=0.0, dropout_period_s=2.0, dropout_duration_s=0.5,
                    stuck_at_s=5.0, stuck_duration_s=1.0, outlier_probability=0.1, seed=2)
    s = RangeSensor(p, flat())
    heights = 130.0 + np.arange(200) * 0.1   # climbing, so that a stuck value differs from the truth
    out = [s.read(j, 0.0, h, 0.0)[0].range_m for j, h in enumerate(heights)]
    t = np.arange(200) * 0.04
    dropout = (t >= 2.0) & (t % 2.0 < 0.5)
    assert all(math.isinf(v) for v in np.array(out)[dropout & ~((t >= 5.0) & (t < 6.0))])
    stuck = np.array(out)[(t >= 5.0) & (t < 6.0)]
    assert len(set(stuck.tolist())) == 1
    clean = ~dropout & ~((t >= 5.0) & (t < 6.0))
    early = np.array(out)[clean] < heights[clean] - 100.0 - 1e-3
    assert early.sum() == s.outliers > 0 and early.mean() == pytest.approx(0.1, abs=0.06)
    again = RangeSensor(p, flat())
    assert [again.read(j, 0.0, h, 0.0)[0].range_m for j, h in enumerate(heights)] == out  # seeded



def test_an_aimed_forward_beam_looks_up_a_climb_that_a_body_fixed_one_meets_close_ahead():
    slope = math.tan(math.radians(35.0))
    ramp = lambda p: 100.0 + slope * np.maximum(np.asarray(p, dtype=float), 0.0)  # noqa: E731
    h_v = float(ramp(0.0)) + 20.0
    fixed = RangeParams(enabled=True, forward_beam=True, noise_m=0.0)
    aimed = dataclasses.replace(fixed, forward_aim_m=150.0)
    # the body-fixed beam, 20 deg below the horizon, meets the 35 deg slope 20 / (tan 20 + tan 35) ahead
    r = RangeSensor(fixed, ramp).read(0, 0.0, h_v, 0.0)[1].range_m
    assert r * math.sin(fixed.forward_angle_rad) == pytest.approx(20.0 / (0.36397 + slope), abs=0.05)
    # aimed at the terrain model's ground 150 m ahead (the model is the ground here): it lands there, looking
    # up past the horizon, whatever the pitch
    for pitch in (0.0, 0.3):
        beta = beam_angle(aimed, 1, pitch, ramp, 0.0, h_v)
        assert beta > math.pi / 2
        r = RangeSensor(aimed, ramp, ramp).read(0, 0.0, h_v, pitch)[1].range_m
        assert r * math.sin(beta) == pytest.approx(150.0, abs=0.05)
    # the main beam is not aimed: nadir, the pitch turns it
    assert beam_angle(aimed, 0, 0.3, ramp, 0.0, h_v) == pytest.approx(0.3)

# --- the estimator, fed directly ---------------------------------------------------------------------------
def estimator_over(fit, config):
    floor = floor_for_fit(fit, config.terrain)
    est = TerrainEstimator(config)
    est.set_prior(GroundPrior(fit.model, floor, dem_profile(fit, floor)))
    return est


def fly_straight(est, ground, sensor_params, seconds: float, h_above_dem: float, fit, dt_s: float = 0.1):
    """The vehicle at 25 m/s along the path at DEM + h_above_dem, the estimator fed the sensor's readings and
    estimated every tick; the estimator's (dropout, stuck, mismatch) and delta_hat at the vehicle per tick."""
    sensor = RangeSensor(sensor_params, ground.at, fit.model.h_t)
    out = []
    for j in range(int(seconds * sensor_params.rate_hz) + 1):
        t = j * sensor.period_s
        p = 25.0 * t
        x = np.array([p, float(dem_elevation_along(fit, p)) + h_above_dem, 25.0, 0.0])
        est.add_pose(j * sensor.period_ns, x)
        for r in sensor.read(j, p, x[1], 0.0):
            est.add_reading(r)
        if j % round(dt_s * sensor_params.rate_hz) == 0:
            e = est.estimate(j * sensor.period_ns, x)
            out.append((t, est.dropout, est.stuck, est.mismatch, float(e.delta_at(p)), est.margin_m))
    return np.array(out)


def test_out_of_range_and_no_return_readings_are_counted_not_used(fit):
    config = Config()
    est = estimator_over(fit, config)
    est.add_pose(0, np.array([0.0, 400.0, 25.0, 0.0]))
    for k, r in enumerate((math.inf, 500.0, 0.1, math.inf)):
        est.add_reading(RangeReading(k + 1, 0, r))
    est.estimate(10, np.array([0.0, 400.0, 25.0, 0.0]))
    c = est.counters
    assert (c.no_returns, c.out_of_range, c.fused) == (2, 2, 0)


def test_dem_mismatch_warns_on_a_wrong_dem_and_the_floor_margin_grows(fit):
    # the DEM 30 m above the ground: heights in the wrong datum (the EGM96 geoid is -32 m here)
    config = with_truth(ground_bias_m=-30.0)
    est = estimator_over(fit, config)
    run = fly_straight(est, ground_for_fit(fit, config), RangeParams(enabled=True, forward_beam=True), 12.0, 60.0,
                       fit)
    t, mismatch, margin = run[:, 0], run[:, 3].astype(bool), run[:, 5]
    assert not mismatch[t < config.estimator.mismatch_time_s].any()
    assert mismatch[t >= config.estimator.mismatch_time_s + 1.0].all()
    assert est.counters.mismatches == 1 and est.status()[0] == "warn"
    assert "DEM does not match the ground" in est.status()[1]
    assert np.all(np.diff(margin[t > 6.0]) >= 0) and margin[-1] > 2.0
    assert run[-1, 4] == pytest.approx(-30.0, abs=0.5)   # and the estimate follows the ground


def test_dem_mismatch_does_not_warn_on_the_scenario_s_field(fit):
    config = with_truth(**SCENARIO_S)
    est = estimator_over(fit, config)
    run = fly_straight(est, ground_for_fit(fit, config), RangeParams(enabled=True, forward_beam=True),
                       fit.model.length_m / 25.0, 30.0, fit)
    assert not run[:, 3].any() and est.counters.mismatches == 0
    assert np.ptp(run[:, 4]) > 10.0   # the field was there, and followed


def test_the_estimator_places_an_aimed_beams_returns_where_the_sensor_aimed_them(fit):
    # a pure bias seen by the aimed forward beam alone (the main beam's returns too close to count): every return is
    # fused (none off by an angle the sensor and the estimator disagree on) and the bias is found, ahead too
    config = with_truth(ground_bias_m=-6.0)
    config = config.replace(range=RangeParams(enabled=True, forward_beam=True, forward_aim_m=150.0, min_range_m=40.0))
    est = estimator_over(fit, config)
    run = fly_straight(est, ground_for_fit(fit, config), config.range, 6.0, 30.0, fit)
    c = est.counters
    assert c.outliers == 0 and c.fused == c.no_returns == 6.0 * config.range.rate_hz + 1
    p_v = 25.0 * run[-1, 0]
    assert float(est.last.delta_at(p_v + 150.0)) == pytest.approx(-6.0, abs=0.2)


def test_the_floor_keeps_the_unseen_allowance_only_over_ground_not_yet_seen(fit):
    config = with_truth(**SCENARIO_S)
    sensor = RangeParams(enabled=True, forward_beam=True)
    margins = {}
    for allowance in (0.0, 15.0):
        c = config.replace(estimator=dataclasses.replace(config.estimator, unseen_allowance_m=allowance))
        est = estimator_over(fit, c)
        fly_straight(est, ground_for_fit(fit, c), sensor, 8.0, 30.0, fit)
        p_v = 25.0 * 8.0
        margins[allowance] = est.last.floor_margin_at(np.array([p_v, p_v + 2000.0]))
    extra = margins[15.0] - margins[0.0]
    assert extra[0] < 1.0              # over the ground the beams see, about nothing
    assert extra[1] > 0.8 * 15.0       # far ahead of every return, nearly all of it


def test_the_unseen_allowance_is_kept_whole_on_steep_climbs_and_spared_where_the_beam_leaves_climb(fit):
    # a DEM profile flat, then climbing at grades 0.2 and 0.3: with the forward beam aimed 150 m ahead the vehicle
    # can still climb 150 m x (0.25 - grade) over what the beam finds, so the 20 m allowance is spared on the
    # flat, reduced on the gentle climb and kept whole on the steep one; without a forward beam it is kept whole
    floor = floor_for_fit(fit, Config().terrain)
    p = floor.p_x_m
    grade = np.select([(p > 800.0) & (p <= 1300.0), (p > 1300.0) & (p <= 1800.0)], [0.2, 0.3], 0.0)
    dem = np.concatenate([[0.0], np.cumsum(grade[1:] * np.diff(p))])
    at = np.array([400.0, 1050.0, 1550.0])
    kept = {}
    for name, sensor in (("aimed", RangeParams(enabled=True, forward_beam=True, forward_aim_m=150.0)),
                         ("nadir", RangeParams(enabled=True))):
        c = Config()
        c = c.replace(range=sensor, estimator=dataclasses.replace(c.estimator, enabled=True, unseen_allowance_m=20.0))
        est = TerrainEstimator(c)
        est.set_prior(GroundPrior(fit.model, floor, dem))
        kept[name] = est.estimate(0, np.array([0.0, 30.0, 25.0, 0.0])).unseen_allowance_at(at)
    assert kept["aimed"] == pytest.approx([0.0, 20.0 - 150.0 * 0.05, 20.0], abs=1e-6)
    assert kept["nadir"] == pytest.approx([20.0, 20.0, 20.0])


def test_a_stuck_sensor_is_detected_and_its_readings_are_not_used(fit):
    config = with_truth(**SCENARIO_S)
    est = estimator_over(fit, config)
    sensor = RangeParams(enabled=True, noise_m=0.05, stuck_at_s=3.0, stuck_duration_s=2.0)
    run = fly_straight(est, ground_for_fit(fit, config), sensor, 8.0, 30.0, fit)
    t, stuck = run[:, 0], run[:, 2].astype(bool)
    assert stuck[(t > 3.0 + 0.5) & (t < 5.0)].all() and not stuck[t < 3.0].any() and not stuck[t > 5.2].any()
    assert est.counters.stuck_readings > 30
    assert est.values()["range_stuck"] is False     # working again at the end


def test_the_dem_accuracy_widens_the_verdict_margin_and_the_line_says_so(fit):
    from tfnmpc_ros.core.mission.verdict import FLYABLE, MARGINAL, Verdict, verdict

    line = Verdict(FLYABLE, 29.2, math.nan, 10.0, 8.0, 25.0, dem_accuracy_m=6.0).line()
    assert line == "path: FLYABLE: held-attitude optimum keeps 29.2 m (h_min 10 m + margin 2 m + DEM accuracy 6.0 m)"
    assert "DEM accuracy" not in Verdict(FLYABLE, 29.2, math.nan, 10.0, 2.0, 25.0).line()
    c = Config()
    stated = c.replace(terrain=dataclasses.replace(c.terrain, dem_accuracy_m=18.0))
    floor = floor_for_fit(fit, c.terrain)
    plain, wide = verdict(c, fit, floor), verdict(stated, fit, floor)
    assert plain.level == FLYABLE and wide.min_clearance_m == pytest.approx(plain.min_clearance_m)
    assert wide.margin_m == pytest.approx(plain.margin_m + 18.0)
    # the default path keeps about 29 m: flyable with 2 m of margin, marginal once 18 m of DEM error are stated
    assert wide.level == MARGINAL and "DEM accuracy 18.0 m" in wide.line()


def test_survey_legs_are_measured_against_the_true_ground():
    from tfnmpc_ros.core.mission.survey_metrics import LegTrack, leg_metrics
    from tfnmpc_ros.core.terrain.dem import load_dem
    from tfnmpc_ros.core.terrain.ground import ground_profiles
    from tfnmpc_ros.core.terrain.profile import fit_terrain

    tp = Config().terrain
    dem = load_dem(Config().dem_path())
    legs = [fit_terrain(dem, wp, tp.num_samples, tp.order, tp.check_spacing_m)
            for wp in ([[-84.1720, 36.6000], [-84.1686, 36.6000]], [[-84.1686, 36.6010], [-84.1720, 36.6010]])]
    config = with_truth(ground_bias_m=4.0)
    grounds = ground_profiles(dem, config, [f.path for f in legs])
    for fit, ground in zip(legs, grounds):
        p = np.arange(0.0, fit.model.length_m, 2.5)
        x = np.column_stack([p, dem_elevation_along(fit, p) + 30.0, np.full_like(p, 25.0), np.zeros_like(p)])
        track = LegTrack(t_s=p / 25.0, x=x, u=np.zeros((len(p) - 1, 2)), solve_time_s=np.full(len(p) - 1, 1e-3))
        over_dem = leg_metrics(track, fit, 0.0, 30.0, config)
        over_ground = leg_metrics(track, fit, 0.0, 30.0, config, h_ground=ground.at(p))
        assert over_dem["min_clearance_m"] - over_ground["min_clearance_m"] == pytest.approx(4.0, abs=1e-6)
        assert over_dem["within_2m_dem_share"] == 1.0 and over_ground["within_2m_dem_share"] == 0.0
