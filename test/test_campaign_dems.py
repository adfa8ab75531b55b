"""`tfnmpc campaign` over several DEMs (campaign.dems, app/campaign/spec.py): validation, seeds, paths on
projected DEMs, a tiny two-DEM campaign. The two extra DEMs are synthetic hills written here in two
projected CRSs (Austria GK West, EPSG:31254, 10 m; UTM 18S, EPSG:32718, 30 m)."""

import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from tfnmpc_ros.app.campaign import runner as campaign
from tfnmpc_ros.app.campaign.spec import (
    dem_key,
    expand_groups,
    expand_runs,
    load_campaign,
    path_groups,
    random_paths,
    spec_lines,
)
from tfnmpc_ros.app.campaign.table import COLUMNS
from tfnmpc_ros.core.terrain.dem import load_dem
from tfnmpc_ros.core.terrain.profile import HorizontalPath

CONFIG = Path(__file__).resolve().parents[1] / "config"
ALPINE, PATAGONIA = "steep_gk_west.tif", "hills_utm18s.tif"
BUNDLED = "jacksboro_fault_dem.tif"
# (CRS, west, north, pixel m, columns, rows, relief m) of the synthetic DEMs
SYNTHETIC = {ALPINE: ("EPSG:31254", 79800.0, 241950.0, 10.0, 251, 375, 900.0),
             PATAGONIA: ("EPSG:32718", 620000.0, 4818280.0, 30.0, 155, 276, 600.0)}


def write_synthetic_dem(path: Path, crs: str, west: float, north: float, pixel_m: float, cols: int,
                        rows: int, relief_m: float) -> None:
    """Smooth hills (a few km wavelengths) of the given relief in a projected CRS."""
    import rasterio
    from rasterio.transform import from_origin

    y, x = np.mgrid[0:rows, 0:cols] * pixel_m
    z = 1000.0 + 0.25 * relief_m * (np.sin(x / 700.0) + np.cos(y / 900.0) + np.sin((x + y) / 1300.0) + 1.0)
    with rasterio.open(path, "w", driver="GTiff", width=cols, height=rows, count=1, dtype="float32", crs=crs,
                       transform=from_origin(west, north, pixel_m, pixel_m)) as dst:
        dst.write(z.astype("float32"), 1)


@pytest.fixture
def dems(tmp_path):
    """The bundled DEM and the two synthetic projected ones beside the campaign files of a test."""
    shutil.copy(CONFIG / BUNDLED, tmp_path / BUNDLED)
    for name, spec in SYNTHETIC.items():
        write_synthetic_dem(tmp_path / name, *spec)
    return tmp_path


def write(folder: Path, text: str, name: str = "campaign.yaml") -> Path:
    p = folder / name
    p.write_text(text)
    return p


BASE = f"""campaign:
  seed: 1
  dems: [{ALPINE}, {PATAGONIA}]
  paths:
    random: {{count: 2, length_m: 300.0}}
  settings:
    - {{name: a}}
"""


@pytest.mark.parametrize("text, field, message", [
    (BASE.replace(f"[{ALPINE}, {PATAGONIA}]", ALPINE), "campaign.dems", "must be a non-empty list"),
    (BASE.replace(f"[{ALPINE}, {PATAGONIA}]", "[]"), "campaign.dems", "must be a non-empty list"),
    (BASE.replace(PATAGONIA, "nowhere.tif"), "campaign.dems[1]", "no such file"),
    (BASE.replace(PATAGONIA, "notadem.tif"), "campaign.dems[1]", "'notadem.tif' is not a readable DEM"),
    (BASE.replace(PATAGONIA, "copy.tif"), "campaign.dems[1]", "'copy.tif' has the same contents as campaign.dems[0]"),
    (BASE.replace(f"[{ALPINE}, {PATAGONIA}]", f"[{{fil: {ALPINE}}}]"), "campaign.dems[0].fil", "unknown field"),
    (BASE.replace(f"[{ALPINE}, {PATAGONIA}]", "[{paths: {random: {count: 1, length_m: 300.0}}}]"),
     "campaign.dems[0].file", "missing"),
    (BASE.replace("random: {count: 2, length_m: 300.0}", "waypoints: [[[0.0, 0.0], [1.0, 1.0]]]"),
     "campaign.paths.waypoints", "polylines lie on one DEM"),
    (BASE.replace("random: {count: 2, length_m: 300.0}", "survey: survey.yaml"), "campaign.paths.survey",
     "cannot be flown with campaign.dems"),
    (BASE.replace("  paths:\n    random: {count: 2, length_m: 300.0}\n", ""), "campaign.dems[0].paths",
     "missing (campaign.paths is not given)"),
    (BASE.replace(PATAGONIA, f"{{file: {PATAGONIA}, paths: {{grid: {{rows: 0, cols: 1, length_m: 300.0}}}}}}"),
     "campaign.dems[1].paths.grid.rows", "must be >= 1"),
    (BASE.replace("{name: a}", "{name: a, overrides: {terrain.dem_file: x.tif}}"),
     "campaign.settings[0].overrides.terrain.dem_file", "is set by campaign.dems (or the params)"),
], ids=["not-a-list", "empty", "missing-file", "not-a-dem", "same-contents", "entry-unknown-field",
        "entry-without-file", "waypoints-need-a-dem", "no-survey", "no-paths", "own-paths-checked", "reserved"])
def test_campaign_dems_errors_name_the_file_and_the_field(dems, capsys, text, field, message):
    (dems / "notadem.tif").write_text("not a GeoTIFF\n")
    shutil.copy(dems / ALPINE, dems / "copy.tif")
    write(dems, "survey:\n  area: {rectangle: {center: [81000.0, 240000.0], width_m: 200, length_m: 400}}\n"
                "  line_heading_deg: 90\n  line_spacing_m: 50\n", "survey.yaml")
    f = write(dems, text)
    assert campaign.main(["--campaign", str(f), "--out", str(dems / "out")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"tfnmpc campaign: error: {f}: {field}"), err
    assert message in err and err.count("\n") == 1
    assert not (dems / "out").exists()  # nothing flown, nothing written


def test_a_dems_own_polyline_off_that_dem_is_an_input_error(dems, capsys):
    # an Arzler Alm point (EPSG:31254 metres) given to the Patagonian DEM (EPSG:32718)
    own = f"{{file: {PATAGONIA}, paths: {{waypoints: [[[81000.0, 240000.0], [81300.0, 240000.0]]]}}}}"
    f = write(dems, BASE.replace(PATAGONIA, own))
    assert campaign.main(["--campaign", str(f), "--out", str(dems / "out")]) == 2
    err = capsys.readouterr().err
    assert f"error: {f}: campaign.dems[1].paths.waypoints[0]: point 0 [81000.0, 240000.0] is outside the DEM" in err


def _runs(folder: Path, text: str, name: str) -> list[dict]:
    spec = load_campaign(write(folder, text, name))
    return expand_groups(spec, path_groups(spec, load_dem))


def _by_dem(tasks) -> dict:
    """{dem: [(waypoints, seed, config_sha), ...]} of expanded runs."""
    out: dict = {}
    for t in tasks:
        out.setdefault(t["dem"], []).append((t["waypoints"].tolist(), t["seed"], t["config_sha"]))
    return out


def test_adding_reordering_or_renaming_dems_keeps_every_dems_paths_and_seeds(dems):
    two = _by_dem(_runs(dems, BASE + "  seeds: 2\n", "two.yaml"))
    assert set(two) == {ALPINE, PATAGONIA} and all(len(v) == 4 for v in two.values())
    three = _by_dem(_runs(dems, BASE.replace(f"[{ALPINE}, {PATAGONIA}]", f"[{PATAGONIA}, {BUNDLED}, {ALPINE}]")
                          + "  seeds: 2\n", "three.yaml"))
    assert three[ALPINE] == two[ALPINE] and three[PATAGONIA] == two[PATAGONIA]
    # the key is the file's contents: a renamed copy draws the same paths and seeds
    shutil.copy(dems / ALPINE, dems / "renamed.tif")
    renamed = _by_dem(_runs(dems, BASE.replace(ALPINE, "renamed.tif") + "  seeds: 2\n", "renamed.yaml"))
    assert [(w, s) for w, s, _ in renamed["renamed.tif"]] == [(w, s) for w, s, _ in two[ALPINE]]
    assert dem_key(dems / "renamed.tif") == dem_key(dems / ALPINE) != dem_key(dems / PATAGONIA)
    # runs are numbered DEM by DEM; path counts on across them
    tasks = _runs(dems, BASE + "  seeds: 2\n", "two.yaml")
    assert [(t["run"], t["path"], t["replicate"], t["dem"]) for t in tasks[::2]] == [
        (0, 0, 0, ALPINE), (2, 1, 0, ALPINE), (4, 2, 0, PATAGONIA), (6, 3, 0, PATAGONIA)]
    assert len({t["seed"] for t in tasks}) == 8  # every (DEM, path, replicate) its own seed
    assert all(t["config"].dem_path() == dems / t["dem"] for t in tasks)


def test_the_params_dem_listed_first_keeps_the_runs_of_the_campaign_without_dems(dems):
    single = BASE.replace(f"  dems: [{ALPINE}, {PATAGONIA}]\n", "") + "  seeds: 2\n"
    spec = load_campaign(write(dems, single, "single.yaml"))
    alone = expand_runs(spec, spec_lines(spec, load_dem(spec.config.dem_path())))
    multi = _runs(dems, BASE.replace(f"[{ALPINE}, {PATAGONIA}]", f"[{BUNDLED}, {ALPINE}]") + "  seeds: 2\n",
                  "multi.yaml")
    keys = ("run", "path", "replicate", "seed", "setting", "dem", "config_sha")
    assert [tuple(t[k] for k in keys) for t in multi[:len(alone)]] == [tuple(t[k] for k in keys) for t in alone]
    assert all(np.array_equal(a["waypoints"], b["waypoints"]) for a, b in zip(alone, multi))
    assert {t["dem"] for t in multi[len(alone):]} == {ALPINE}


def test_random_and_grid_paths_on_a_projected_dem_lie_on_it_with_their_length(dems):
    dem = load_dem(dems / ALPINE)
    xmin, xmax, ymin, ymax = dem.extent
    for line in random_paths(dem, 20, 5, 800.0, 100.0):
        assert HorizontalPath.on_dem(dem, line).length_m == pytest.approx(800.0, abs=1e-6)
        assert np.all((line[:, 0] >= xmin + 100) & (line[:, 0] <= xmax - 100))
        assert np.all((line[:, 1] >= ymin + 100) & (line[:, 1] <= ymax - 100))
    frame = dem.local_frame(81000.0, 240000.0)  # a translation about the reference for a projected DEM
    assert [float(v) for v in frame.forward(81010.0, 239990.0)] == [10.0, -10.0]
    assert [float(v) for v in frame.inverse(10.0, -10.0)] == [81010.0, 239990.0]


@pytest.mark.timeout(300)
def test_a_two_dem_campaign_gives_rows_and_a_summary_for_both_dems(dems, capsys):
    # one 300 m path per DEM, one seed, one setting: two runs
    f = write(dems, BASE.replace("count: 2", "count: 1") + "  require_clearance: []\n")
    assert campaign.main(["--campaign", str(f), "--jobs", "2", "--out", str(dems / "out"), "--no-plot"]) == 0
    out = capsys.readouterr().out
    rows = pq.read_table(dems / "out" / "campaign.parquet").to_pylist()
    assert [(r["run"], r["path"], r["dem"]) for r in rows] == [(0, 0, ALPINE), (1, 1, PATAGONIA)]
    for r in rows:
        assert r["error"] == "" and r["reached_end"] and r["length_m"] == pytest.approx(300.0, abs=0.1)
        assert r["relief_m"] > 5.0  # both DEMs are hilly: no 300 m line is flat
    header = (dems / "out" / "campaign.csv").read_text().splitlines()[0]
    assert header == ",".join(COLUMNS) and ",dem," in header
    assert f"DEM {ALPINE}:" in out and f"DEM {PATAGONIA}:" in out
