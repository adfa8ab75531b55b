#!/usr/bin/env python3
"""Build config/egm96_15.npz, the geoid grid of core/terrain/geoid.py, from a PROJ GTX grid.

The source is NGA's EGM96 15-minute geoid (public domain) as PROJ ships it in Debian's `proj-data`
package: /usr/share/proj/egm96_15.gtx (721 x 1440 float32 undulations in metres, rows from 90 S
north, columns from 180 W east). It is stored as int16 centimetres (rounding error <= 5 mm) with
its grid geometry:

    apt-get install proj-data
    python3 scripts/make_geoid_grid.py /usr/share/proj/egm96_15.gtx config/egm96_15.npz

GTX layout: a big-endian header of four float64 (south latitude, west longitude, latitude step,
longitude step, degrees) and two int32 (rows, columns), then rows x columns big-endian float32, the
southern row first.
"""

from __future__ import annotations

import argparse
import struct
from pathlib import Path

import numpy as np


def read_gtx(path: Path) -> tuple[np.ndarray, float, float, float, float]:
    raw = path.read_bytes()
    lat0, lon0, dlat, dlon = struct.unpack(">4d", raw[:32])
    rows, cols = struct.unpack(">2i", raw[32:40])
    if len(raw) != 40 + 4 * rows * cols:
        raise SystemExit(f"{path}: {len(raw)} bytes, a GTX of {rows} x {cols} needs {40 + 4 * rows * cols}")
    grid = np.frombuffer(raw[40:], dtype=">f4").reshape(rows, cols).astype(np.float64)
    return grid, lat0, lon0, dlat, dlon


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("gtx", type=Path, help="PROJ GTX grid, e.g. /usr/share/proj/egm96_15.gtx")
    ap.add_argument("out", type=Path, help="output .npz, e.g. config/egm96_15.npz")
    args = ap.parse_args()
    grid, lat0, lon0, dlat, dlon = read_gtx(args.gtx)
    if dlat != dlon or not np.all(np.isfinite(grid)) or np.abs(grid).max() > 300.0:
        raise SystemExit(f"{args.gtx}: not a global geoid grid (steps {dlat}, {dlon}, max |N| {np.abs(grid).max()})")
    n_cm = np.round(grid * 100.0).astype(np.int16)
    np.savez_compressed(args.out, n_cm=n_cm, lat0_deg=lat0, lon0_deg=lon0, step_deg=dlat,
                        model="egm96", source=f"NGA EGM96 15' geoid (public domain), from {args.gtx.name}")
    print(f"wrote {args.out}: {n_cm.shape[0]} x {n_cm.shape[1]}, N in [{grid.min():.2f}, {grid.max():.2f}] m, "
          f"rounding error max {np.abs(n_cm / 100.0 - grid).max() * 1000:.1f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
