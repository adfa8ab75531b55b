"""How config/paper_scenario.yaml was chosen: a 2.7 km path over the bundled DEM steep enough that the
paper's design lets V_T drop below V_bar on the steep parts (the behaviour of the paper's Fig 3), yet
gentle enough that it still tracks.

  python scripts/find_paper_scenario.py [--candidates 400] [--seed 11] [--fly 12]

1. Seeded random straight 2.7 km paths over the DEM (campaign.random_paths), fitted with M = n = 31.
2. Keep those whose fitted model has 60-160 m of relief and whose largest crest curvature h_t'' is
   1-2.5 times the vehicle's push-over limit at V_bar (|u2_min| / (m V_bar^2)): the steep parts then
   need more push-over than the vehicle has at V_bar, so slowing down (eq 19: gamma_dot = u2 / (m V_T))
   is what the optimal guidance does.
3. Fly the paper's design (config/paper.yaml) on the `--fly` candidates with the smallest curvature
   excess and print V_T min, |h - h_r| RMS/max and the minimum clearance; we took the one with the
   lowest RMS among those whose V_T min is below V_bar - 1 m/s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tfnmpc_ros.app.campaign.runner import random_paths  # noqa: E402
from tfnmpc_ros.core.mission.closed_loop import run_closed_loop  # noqa: E402
from tfnmpc_ros.core.mission.metrics import metrics_for_run  # noqa: E402
from tfnmpc_ros.core.params import load_config  # noqa: E402
from tfnmpc_ros.core.terrain.dem import load_dem  # noqa: E402
from tfnmpc_ros.core.terrain.profile import fit_terrain  # noqa: E402
from tfnmpc_ros.core.vehicle.point_mass import input_bounds  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--candidates", type=int, default=400)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--fly", type=int, default=12)
    args = ap.parse_args()
    cfg = load_config([ROOT / "config" / "paper.yaml"])
    dem = load_dem(cfg.dem_path())
    v = cfg.vehicle
    push_over = -input_bounds(v)[0][1] / (v.mass_kg * v.nominal_speed_mps ** 2)  # 1/m
    found = []
    for wp in random_paths(dem, args.candidates, args.seed, 2700.0, 100.0):
        fit = fit_terrain(dem, wp, 31, 31)
        p = np.linspace(0.0, fit.model.length_m, 2701)
        h = fit.model.h_t(p)
        crest = -np.min(np.gradient(np.gradient(h, p), p))
        relief = float(np.ptp(h))
        if 60.0 <= relief <= 160.0 and push_over <= crest <= 2.5 * push_over:
            found.append((crest / push_over, relief, wp))
    found.sort(key=lambda f: f[0])
    print(f"{len(found)} of {args.candidates} paths pass the relief/curvature filter "
          f"(push-over limit {push_over:.2e} 1/m)")
    for ratio, relief, wp in found[: args.fly]:
        fit = fit_terrain(dem, wp, 31, 31)
        m = metrics_for_run(run_closed_loop(cfg, fit.model), fit, cfg)
        print(f"curvature x{ratio:.2f} relief {relief:5.1f} m  V_T min {m['speed_min_mps']:.2f}  "
              f"RMS {m['altitude_error_rms_m']:.2f} max {m['altitude_error_max_m']:.2f}  "
              f"clearance min {m['min_clearance_m']:.1f}  waypoints {wp.reshape(-1).tolist()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
