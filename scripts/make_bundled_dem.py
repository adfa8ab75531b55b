#!/usr/bin/env python3
"""Derive config/jacksboro_fault_dem.tif from matplotlib's sample DEM (reproducible).

Source: matplotlib/mpl-data/sample_data/jacksboro_fault_dem.npz, a 403 x 344 excerpt of the USGS
SRTM 3-arc-second DEM around the Jacksboro fault, Tennessee (public domain). Its keys are
`elevation` (int16 metres, row 0 north), `xmin`, `xmax` (west/east pixel edges, degrees), `ymin`,
`ymax` (north/south pixel edges: in this file `ymin` is the TOP latitude) and `dx`, `dy` (degrees).

Output: GeoTIFF, int16, EPSG:4326+5773 (WGS 84 lon/lat, EGM96 heights), pixel size 1/1200 deg (3 arc-seconds),
nodata -32768, deflate compression with horizontal differencing. The elevation values are copied unchanged.

Usage: python scripts/make_bundled_dem.py [--source NPZ] [--output TIF]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

NODATA = -32768
PIXEL_DEG = 1.0 / 1200.0  # 3 arc-seconds
# WGS 84 lon/lat + EGM96 heights: SRTM heights are above the EGM96 geoid, and the compound CRS says
# so in the file (core/terrain/datum.py reads it).
CRS = "EPSG:4326+5773"
REPO = Path(__file__).resolve().parents[1]


def find_source() -> Path:
    import matplotlib.cbook

    return Path(matplotlib.cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False))


def convert(source: Path, output: Path) -> None:
    import rasterio
    from rasterio.transform import Affine

    with np.load(source) as data:
        elevation = np.asarray(data["elevation"])
        west, east = float(data["xmin"]), float(data["xmax"])
        north, south = sorted((float(data["ymin"]), float(data["ymax"])), reverse=True)
        dx, dy = float(data["dx"]), float(data["dy"])
    rows, cols = elevation.shape
    for name, step in (("dx", dx), ("dy", dy)):
        if not np.isclose(step, PIXEL_DEG, rtol=1e-9):
            raise SystemExit(f"{source}: {name} = {step}, expected {PIXEL_DEG} (3 arc-seconds)")
    if not (np.isclose(east - west, cols * PIXEL_DEG, rtol=1e-9)
            and np.isclose(north - south, rows * PIXEL_DEG, rtol=1e-9)):
        raise SystemExit(f"{source}: extent does not span {cols} x {rows} pixels of {PIXEL_DEG} deg")
    if elevation.min() <= NODATA:
        raise SystemExit(f"{source}: elevation contains the nodata value {NODATA}")
    # Snap the edges to the 3-arc-second lattice (SRTM posts sit on whole arc-seconds, so the pixel
    # edges are half-pixel offsets); removes float noise of the npz values.
    west = (round(west / PIXEL_DEG - 0.5) + 0.5) * PIXEL_DEG
    north = (round(north / PIXEL_DEG - 0.5) + 0.5) * PIXEL_DEG
    profile = dict(driver="GTiff", width=cols, height=rows, count=1, dtype="int16",
                   crs=CRS, transform=Affine(PIXEL_DEG, 0.0, west, 0.0, -PIXEL_DEG, north),
                   nodata=NODATA, compress="deflate", predictor=2, zlevel=9)
    output.parent.mkdir(parents=True, exist_ok=True)
    with rasterio.open(output, "w", **profile) as ds:
        ds.write(elevation.astype(np.int16), 1)
        ds.update_tags(SOURCE="matplotlib sample_data/jacksboro_fault_dem.npz (USGS SRTM 3 arc-second, "
                              "public domain)", UNITS="metres")
    print(f"wrote {output} ({output.stat().st_size} bytes): {cols} x {rows}, "
          f"lon [{west:.6f}, {west + cols * PIXEL_DEG:.6f}], lat [{north - rows * PIXEL_DEG:.6f}, "
          f"{north:.6f}], elevation {elevation.min()}..{elevation.max()} m")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", type=Path, default=None, help="jacksboro_fault_dem.npz")
    parser.add_argument("--output", type=Path, default=REPO / "config" / "jacksboro_fault_dem.tif")
    args = parser.parse_args(argv)
    convert(args.source or find_source(), args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
