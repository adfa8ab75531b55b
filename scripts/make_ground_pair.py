#!/usr/bin/env python3
"""A realistic DEM pair for truth.ground_dem_file (docs/ground.md): a 10 m DEM as the true ground, and the same
DEM smoothed, resampled to 30 m and shifted by a bias as the guidance's DEM, the way a coarse global DEM stands to
the ground.

  python scripts/make_ground_pair.py [--dem ../shared/dems/alpine_arzleralm_dem.tif] [--out out/ground_pair]
                                     [--cell 3] [--smooth-m 30.0] [--bias-m 2.0]

Writes OUT/ground_10m.tif (the input's heights, unchanged) and OUT/dem_30m.tif: a Gaussian low-pass of the input
with a standard deviation of --smooth-m metres (what a coarser sensor's footprint averages away), then the mean of
each --cell x --cell block of cells (a 30 m grid from 10 m cells, pixel-aligned with the input's), plus --bias-m.
Both keep the input's CRS. Fly them with

  terrain.dem_file: OUT/dem_30m.tif      truth.ground_dem_file: OUT/ground_10m.tif

(the default input is the 10 m Arzler Alm crop of /work/shared/dems, Land Tirol, CC BY 4.0; any projected DEM in
metres works). Prints the RMS and the largest difference between the two along the 30 m grid.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def coarse(z: np.ndarray, cell: int, smooth_px: float) -> np.ndarray:
    """Gaussian low-pass (std smooth_px cells), then the mean of every cell x cell block (edges cut)."""
    from scipy.ndimage import gaussian_filter

    low = gaussian_filter(z, smooth_px, mode="nearest") if smooth_px > 0 else z
    rows, cols = (z.shape[0] // cell) * cell, (z.shape[1] // cell) * cell
    return low[:rows, :cols].reshape(rows // cell, cell, cols // cell, cell).mean(axis=(1, 3))


def make_pair(dem_path: Path, out: Path, cell: int = 3, smooth_m: float = 30.0, bias_m: float = 2.0):
    """(ground path, DEM path, RMS of DEM - ground at the coarse cells' centres, largest |difference|)."""
    import rasterio
    from rasterio.transform import Affine

    with rasterio.open(dem_path) as src:
        z = src.read(1, masked=True).filled(np.nan).astype(np.float64)
        profile, transform = src.profile, src.transform
    if np.isnan(z).any():
        raise SystemExit(f"{dem_path}: the input has nodata cells; crop it first")
    out.mkdir(parents=True, exist_ok=True)
    ground_path, dem30_path = out / "ground_10m.tif", out / "dem_30m.tif"
    profile.update(dtype="float32", nodata=-9999.0, compress="deflate")
    with rasterio.open(ground_path, "w", **profile) as dst:
        dst.write(z.astype(np.float32), 1)
    z30 = coarse(z, cell, smooth_m / abs(transform.a)) + bias_m
    t30 = transform * Affine.scale(cell, cell)
    with rasterio.open(dem30_path, "w", **dict(profile, width=z30.shape[1], height=z30.shape[0], transform=t30)) as dst:
        dst.write(z30.astype(np.float32), 1)
    centres = z[cell // 2::cell, cell // 2::cell][:z30.shape[0], :z30.shape[1]]
    diff = z30 - centres
    return ground_path, dem30_path, float(np.sqrt(np.mean(diff ** 2))), float(np.max(np.abs(diff)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--dem", type=Path, default=ROOT.parent / "shared" / "dems" / "alpine_arzleralm_dem.tif")
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "ground_pair")
    ap.add_argument("--cell", type=int, default=3, help="input cells per coarse cell along each axis")
    ap.add_argument("--smooth-m", type=float, default=30.0, help="std dev of the Gaussian low-pass (m)")
    ap.add_argument("--bias-m", type=float, default=2.0, help="added to the coarse DEM (m)")
    args = ap.parse_args(argv)
    ground, dem, rms, worst = make_pair(args.dem, args.out, args.cell, args.smooth_m, args.bias_m)
    print(f"wrote {ground} (the true ground) and {dem} (the guidance's DEM): DEM - ground RMS {rms:.2f} m, "
          f"max {worst:.2f} m at the coarse cells")
    return 0


if __name__ == "__main__":
    sys.exit(main())
