#!/usr/bin/env python3
"""Derive the two extra DEMs of config/ from public sample data (reproducible; config/README.md).

  python scripts/make_extra_dems.py --arzler ARZLER.asc --exploradores EXPLORADORES.tif [--out config]
  python scripts/make_extra_dems.py --find-paths        # choose the 2.7 km paths on the shipped crops

Inputs (data only, taken from public repositories; the sha256 of each is checked):

* ARZLER.asc: `avaframe/data/avaArzlerAlm/Inputs/dem10m.asc` of github.com/avaframe/AvaFrame, commit
  699be2d6f2fb757cffb2c2570f6ad51ba6c5b435 (branch PS_FP_generations), with its `dem10m.prj` beside
  it: an ESRI ASCII grid, 252 x 376 cells of 10 m in MGI / Austria GK West (EPSG:31254), the Arzler
  Alm above Innsbruck (Tyrol). Topography of Land Tirol (data.tirol.gv.at, CC BY 4.0).
* EXPLORADORES.tif: `data/Exploradores_ASTER/AST_L1A_00303182012144228_Z.tif` of
  github.com/GlacioHack/geoutils-data, commit 04675da10d90d2588fb0b0a3ba50b10ff7de2853: a 30 m ASTER
  stereo DEM (MMASTER) in WGS 84 / UTM zone 18S (EPSG:32718) around the Exploradores glacier, Chile.

Crops: fixed pixel windows of the inputs (WINDOWS), chosen as the largest rectangles without nodata,
so that any path inside them can be flown. The heights are copied unchanged (float32, as in the
inputs); CRS and grid stay those of the input. Output: GeoTIFF, deflate with the floating-point
predictor, nodata -9999 (none present).

--find-paths scans straight 2.7 km lines over each crop (starts every 50 m and headings every 3 deg
on the Arzler Alm, 150 m and 6 deg on the larger Exploradores crop; 100 m from the edges),
keeps those whose DEM relief along the line is within RELIEF_BAND_M and
prints the one whose fitted M = n = 31 model has the smallest largest crest curvature (the easiest
to fly), and the largest relief found on the crop.
"""

from __future__ import annotations

import argparse
import hashlib
import math
import sys
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
NODATA = -9999.0
PATH_LENGTH_M = 2700.0
RELIEF_BAND_M = (240.0, 260.0)

# name: (input sha256, EPSG code, (row_off, col_off, rows, cols), output file,
#        path scan: start spacing (m), heading step (deg); coarser on the larger crop)
WINDOWS = {
    "arzler": ("cb0e190ec15051be88d0ed453f908af51fb9692bd5a68e60e625607c88096632", 31254,
               (1, 0, 375, 251), "alpine_arzleralm_dem.tif", (50.0, 3)),
    "exploradores": ("dcb0d708d042553cdd2bb4fd82c55b5674a5e0bd6ea46f1a021b396b7d300033", 32718,
                     (5, 80, 276, 155), "patagonia_exploradores_dem.tif", (150.0, 6)),
}


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def crop(name: str, source: Path, out_dir: Path) -> Path:
    import rasterio
    from rasterio.crs import CRS
    from rasterio.windows import Window

    digest, epsg, (row, col, rows, cols), out_name, _ = WINDOWS[name]
    if sha256(source) != digest:
        raise SystemExit(f"{source}: sha256 {sha256(source)} is not the documented input {digest}")
    with rasterio.open(source) as ds:
        if ds.crs is None or ds.crs.to_epsg() != epsg:
            raise SystemExit(f"{source}: CRS {ds.crs} is not EPSG:{epsg} (is the .prj beside the .asc?)")
        window = Window(col, row, cols, rows)
        z = ds.read(1, window=window, masked=True)
        transform = ds.window_transform(window)
    if np.ma.count_masked(z):
        raise SystemExit(f"{source}: the crop window holds {np.ma.count_masked(z)} nodata cells")
    z = np.asarray(z.filled(NODATA), dtype=np.float32)
    profile = dict(driver="GTiff", width=cols, height=rows, count=1, dtype="float32",
                   crs=CRS.from_epsg(epsg), transform=transform, nodata=NODATA,
                   compress="deflate", predictor=3, zlevel=9)
    out = out_dir / out_name
    out.parent.mkdir(parents=True, exist_ok=True)
    with rasterio.open(out, "w", **profile) as dst:
        dst.write(z, 1)
    print(f"{out}: {cols} x {rows} cells of {transform.a:g} m, EPSG:{epsg}, "
          f"{float(z.min()):.1f} ... {float(z.max()):.1f} m, {out.stat().st_size} bytes")
    return out


def find_path(dem_file: Path, start_step_m: float, heading_step_deg: int) -> None:
    """Print the 2.7 km line of RELIEF_BAND_M with the gentlest fitted crests (module docstring)."""
    sys.path.insert(0, str(ROOT))
    from tfnmpc_ros.core.terrain.dem import load_dem
    from tfnmpc_ros.core.terrain.profile import fit_terrain

    warnings.filterwarnings("ignore", message=".*design matrix X has rank")  # M = n = 31 aliases one column
    dem = load_dem(dem_file)
    xmin, xmax, ymin, ymax = dem.extent
    margin = 100.0
    s = np.linspace(0.0, PATH_LENGTH_M, 541)  # 5 m steps
    candidates, most = [], 0.0
    for heading in range(0, 360, heading_step_deg):
        ex, ny = math.sin(math.radians(heading)), math.cos(math.radians(heading))
        for x0 in np.arange(xmin + margin, xmax - margin, start_step_m):
            for y0 in np.arange(ymin + margin, ymax - margin, start_step_m):
                x1, y1 = x0 + PATH_LENGTH_M * ex, y0 + PATH_LENGTH_M * ny
                if not (xmin + margin <= x1 <= xmax - margin and ymin + margin <= y1 <= ymax - margin):
                    continue
                relief = float(np.ptp(dem.elevation_at(x0 + s * ex, y0 + s * ny)))
                most = max(most, relief)
                if RELIEF_BAND_M[0] <= relief <= RELIEF_BAND_M[1]:
                    candidates.append((float(x0), float(y0), float(x1), float(y1)))
    best = None
    for x0, y0, x1, y1 in candidates:
        fit = fit_terrain(dem, [[x0, y0], [x1, y1]], 31, 31)
        p = np.linspace(0.0, fit.model.length_m, 2701)
        crest = -float(np.min(np.gradient(np.gradient(fit.model.h_t(p), p), p)))
        if best is None or crest < best[0]:
            best = (crest, float(np.ptp(fit.dense_dem_m)), [x0, y0, x1, y1])
    print(f"{dem_file.name}: {len(candidates)} lines with {RELIEF_BAND_M[0]:g}-{RELIEF_BAND_M[1]:g} m of "
          f"relief; largest relief of any line {most:.1f} m")
    if best:
        print(f"  gentlest: waypoints {[round(v, 3) for v in best[2]]}, relief {best[1]:.1f} m, "
              f"crest curvature {best[0]:.2e} 1/m")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--arzler", type=Path, help="AvaFrame's avaArzlerAlm/Inputs/dem10m.asc (its .prj beside it)")
    ap.add_argument("--exploradores", type=Path, help="geoutils-data's AST_L1A_00303182012144228_Z.tif")
    ap.add_argument("--out", type=Path, default=ROOT / "config")
    ap.add_argument("--find-paths", action="store_true", help="choose the 2.7 km paths on the crops in --out")
    args = ap.parse_args()
    if args.find_paths:
        for _, _, _, out_name, (step_m, heading_deg) in WINDOWS.values():
            find_path(args.out / out_name, step_m, heading_deg)
        return 0
    if not (args.arzler or args.exploradores):
        ap.error("give --arzler and/or --exploradores (or --find-paths)")
    if args.arzler:
        crop("arzler", args.arzler, args.out)
    if args.exploradores:
        crop("exploradores", args.exploradores, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
