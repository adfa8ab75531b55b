"""Swath coverage of a plan (core/mission/swath.py, plan_summary.py), the validity rule and the coverage
raster (core/mission/coverage.py), checked against independent counts."""

import math

import numpy as np
import pytest
import shapely
from matplotlib.path import Path as MplPath

from tfnmpc_ros.core.mission import swath
from tfnmpc_ros.core.mission.coverage import (
    SensorRule,
    SensorTrack,
    area_grid,
    coverage_raster,
    gap_polygons,
    merge,
    read_geotiff,
    write_geotiff,
)
from tfnmpc_ros.core.mission.plan_summary import plan_coverage, rings_en
from tfnmpc_ros.core.mission.survey import Survey, SurveyPlan, _intervals, lawnmower, make_leg, surveyed_stretch_en
from tfnmpc_ros.core.params import Config
from tfnmpc_ros.core.terrain.dem import load_dem

DEM = load_dem(Config().dem_path())
CENTRE = (-84.1700, 36.6110)
FRAME = DEM.local_frame(*CENTRE)
# a 5-vertex field with a narrow southern tip (local metres about CENTRE): 600 m wide in the north,
# a tip 500 m long whose sides close at about 22 deg
TIP_EN = np.array([[-300.0, 300.0], [300.0, 300.0], [120.0, 0.0], [0.0, -500.0], [-100.0, 0.0]])


def dem_ring(en):
    x, y = FRAME.inverse(en[:, 0], en[:, 1])
    return np.column_stack([x, y])


def tip_survey(**kw):
    return Survey(**dict(dict(area=dem_ring(TIP_EN), line_heading_deg=90.0, line_spacing_m=100.0, swath_m=150.0,
                              source="tip.kml: survey"), **kw))


def uncovered_by_sampling(plan, step_m=2.5):
    """Independent count: points of a fine grid inside the area outside every surveyed stretch's swath
    (the stretch swept by a sensor line S wide across it: along it within the stretch, across within S/2)."""
    ring = rings_en(plan)[0]
    lo, hi = ring.min(axis=0), ring.max(axis=0)
    g = np.stack(np.meshgrid(np.arange(lo[0], hi[0], step_m) + step_m / 2,
                             np.arange(lo[1], hi[1], step_m) + step_m / 2), axis=-1).reshape(-1, 2)
    g = g[MplPath(ring).contains_points(g)]
    covered = np.zeros(len(g), dtype=bool)
    for leg in plan.legs:
        a, b = surveyed_stretch_en(leg)
        d = b - a
        t = ((g - a) @ d) / (d @ d)
        across = np.hypot(*(g - (a + t[:, None] * d)).T)
        covered |= (t >= 0.0) & (t <= 1.0) & (across <= 0.5 * plan.survey.swath_m)
    return float(np.sum(~covered)) * step_m ** 2, g[~covered]


def centre_line_plan(survey):
    """The legs a plan without swath gets: each line's interval inside the area, nothing grown."""
    t, n = swath.axes(survey.line_heading_deg)
    P = np.column_stack(FRAME.forward(survey.area[:, 0], survey.area[:, 1]))
    u, w = P @ t, P @ n
    legs = []
    for w_k in swath.line_offsets(w.min(), w.max(), survey.line_spacing_m, 0.0):
        for a, b in _intervals(u, w, w_k):
            legs.append(make_leg(len(legs), a * t + w_k * n, b * t + w_k * n, survey.lead_in_m, FRAME, DEM))
    return SurveyPlan(survey=survey, frame=DEM.local_frame(*survey.area.mean(axis=0)), legs=legs)


def test_a_tip_no_leg_covers_is_reported_before_flight_and_the_swath_plan_covers_it():
    cell_m2 = (150.0 / 4) ** 2
    old = centre_line_plan(tip_survey())
    cov = plan_coverage(old)
    sampled, points = uncovered_by_sampling(old)
    assert cov.uncovered_m2 > 2 * cell_m2 and not cov.complete
    assert cov.uncovered_m2 == pytest.approx(sampled, abs=cell_m2)  # to within one cell of the raster
    # some of it is the tip: south of the southernmost line's swath
    assert any(g.centroid_en[1] < -300.0 for g in cov.gaps)
    assert np.min(points[:, 1]) < -400.0
    new = lawnmower(tip_survey(), DEM)
    cov = plan_coverage(new)
    sampled, _ = uncovered_by_sampling(new)
    assert cov.complete and cov.uncovered_m2 == 0.0 and sampled < cell_m2
    assert cov.covered_share == 1.0 and cov.lead_in_over_area_m < 1.0
    # the swath's lines: the outermost within S/2 of the edges, spacing kept
    w = sorted(float(leg.vertices_m[0, 1]) for leg in new.legs)
    assert np.allclose(np.diff(w), 100.0) and w[-1] >= 300.0 - 75.0 and w[0] <= -500.0 + 75.0


def test_a_swath_narrower_than_the_spacing_leaves_strips_between_the_lines():
    plan = lawnmower(tip_survey(swath_m=80.0), DEM)
    cov = plan_coverage(plan)
    sampled, points = uncovered_by_sampling(plan)
    assert cov.uncovered_m2 == pytest.approx(sampled, abs=(80.0 / 4) ** 2)
    # the strips lie half-way between the lines
    line_w = np.array(sorted(float(leg.vertices_m[0, 1]) for leg in plan.legs))
    dist = np.min(np.abs(points[:, 1][:, None] - line_w[None, :]), axis=1)
    assert np.all(dist >= 40.0 - 1.0)


def test_the_rule_reads_the_height_above_ground_and_the_pitch():
    rule = SensorRule(clearance_m=30.0, tolerance_m=2.0, pitch_band_rad=math.radians(2.0), swath_m=100.0)
    z = np.array([30.0, 31.9, 32.1, 28.1, 27.9, 30.0])
    pitch = np.radians([0.0, 0.0, 0.0, 1.9, 0.0, 2.1])
    assert rule.valid(z, pitch).tolist() == [True, True, False, True, False, False]
    assert rule.interval_valid(z, pitch).tolist() == [True, False, False, False, False]
    s = np.arange(6) * 10.0
    assert rule.out_of_tolerance_m(s, z, pitch, 5.0, 50.0) == pytest.approx(40.0)


def one_leg(error_of_s, pitch_of_s=None, length_m=600.0, step_m=2.5, east0=-300.0, north=0.0, leg=1):
    s = np.arange(0.0, length_m + step_m, step_m)
    en = np.column_stack([east0 + s, np.full_like(s, north)])
    pitch = np.zeros_like(s) if pitch_of_s is None else pitch_of_s(s)
    return s, SensorTrack(leg, en, 30.0 + error_of_s(s), pitch)


def square_rings(half=200.0):
    return [np.array([[-half, -60.0], [half, -60.0], [half, 60.0], [-half, 60.0]])]


def test_a_stretch_flown_out_of_tolerance_leaves_exactly_that_stretch_uncovered():
    """One leg east along north = 0 over a 400 m x 120 m field; 3.5 m too high from 80 m to 180 m east of
    its start (s = 380 .. 480 of the leg), pitched 5 deg over s = 520 .. 560 (past the field: no effect)."""
    rule = SensorRule(30.0, 2.0, math.radians(2.0), swath_m=150.0)
    s, track = one_leg(lambda s: np.where((s > 380.0) & (s < 480.0), 3.5, 0.3),
                       lambda s: np.where((s > 520.0) & (s < 560.0), math.radians(5.0), 0.0))
    rings = square_rings()
    grid = area_grid(DEM, FRAME, [dem_ring(r) for r in rings], 150.0 / 4, 150.0)
    maps = coverage_raster(grid, [track], rule, rings)
    cell = 150.0 / 4
    c = grid.centres_en()
    bad = maps.in_area & ~maps.valid
    assert bad.any()
    # the uncovered cells are those whose centre lies along the bad stretch (east 80 .. 180), to one cell
    assert c[bad][:, 0].min() >= 80.0 - cell and c[bad][:, 0].max() <= 180.0 + cell
    inside = maps.in_area & (c[..., 0] > 80.0 + cell) & (c[..., 0] < 180.0 - cell)
    assert np.all(bad[inside])
    assert maps.uncovered_cells() * grid.cell_area_m2 == pytest.approx(100.0 * 120.0, abs=2 * cell * 120.0)
    assert np.all(maps.passes[maps.in_area] == 1)
    # the error layer holds e where seen: 3.5 inside the stretch, 0.3 elsewhere
    assert np.nanmax(maps.error_m) == pytest.approx(3.5) and np.nanmin(maps.error_m) == pytest.approx(0.3)
    (gap,) = gap_polygons(grid, maps, rings)
    assert gap.bounds[0] == pytest.approx(80.0, abs=1.5 * cell)
    assert gap.bounds[2] == pytest.approx(180.0, abs=1.5 * cell)
    assert gap.contains(shapely.box(80.0, -60.0, 180.0, 60.0).buffer(-1.0))  # it holds the whole stretch's swath
    assert gap.bounds[1] == pytest.approx(-60.0, abs=1e-6) and gap.bounds[3] == pytest.approx(60.0, abs=1e-6)
    # a second pass, in tolerance over the stretch, covers it; the first's gap is gone
    _s, again = one_leg(lambda s: np.full_like(s, -0.5), leg=2, length_m=200.0, east0=50.0)
    both = coverage_raster(grid, [track, again], rule, rings)
    assert both.covered_share == 1.0 and both.passes[inside].min() == 2
    np.testing.assert_array_equal(merge(maps, coverage_raster(grid, [again], rule, rings)).valid, both.valid)


def test_the_geotiff_reads_back_with_rasterio(tmp_path):
    import rasterio

    rule = SensorRule(30.0, 2.0, math.radians(2.0), swath_m=150.0)
    _s, track = one_leg(lambda s: np.where(s > 400.0, 5.0, 0.0))
    rings = square_rings()
    grid = area_grid(DEM, FRAME, [dem_ring(r) for r in rings], 37.5, 150.0)
    maps = coverage_raster(grid, [track], rule, rings)
    path = write_geotiff(tmp_path / "c.tif", grid, maps, {"covered_share": maps.covered_share})
    with rasterio.open(path) as ds:
        assert ds.count == 4 and ds.descriptions == ("valid", "height_error_m", "passes", "in_area")
        assert ds.crs.to_epsg() == 4326  # the bundled DEM's horizontal CRS
        assert ds.res[0] * FRAME.scales[0] == pytest.approx(37.5) and ds.res[1] * FRAME.scales[1] == pytest.approx(37.5)
        valid = ds.read(1)
        x, y = ds.xy(0, 0)  # a cell centre, DEM coordinates
        assert float(ds.tags()["covered_share"]) == pytest.approx(maps.covered_share)
    np.testing.assert_array_equal(valid > 0.5, maps.valid)
    cx, cy = grid.centres()
    assert (x, y) == pytest.approx((cx[0, 0], cy[0, 0]))
    g2, m2 = read_geotiff(path, FRAME)
    np.testing.assert_array_equal(m2.valid, maps.valid) and np.testing.assert_array_equal(m2.in_area, maps.in_area)
    assert g2.shape == grid.shape and g2.cell_area_m2 == pytest.approx(grid.cell_area_m2)
