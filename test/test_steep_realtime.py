"""A 5-minute real-time mission through the nodes on a steep escape path: every command on time, never
below h_min (the slow tier)."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import DOMAIN_ID
from test_steep import ENVELOPE, shared_dems

ROOT = Path(__file__).resolve().parents[1]
# A steep escape line on the Exploradores DEM: held-attitude optimum -46 m, pitch-free 11 m, steeper than
# any escape path of the steep-terrain table (docs/envelope.md: the steepest there is a bundled-DEM line at
# -20 m held). Flown there, back and there again (8.1 km of terrain profile, about 5.5 min at 25 m/s).
A, B = (634076.58, 4849158.56), (632142.79, 4848648.24)


@pytest.mark.slow
@pytest.mark.timeout(900)
@pytest.mark.xfail(strict=True, reason=(
    "not met yet: measured on a quiet 2-core machine, the real-time mission went 47 m below the terrain at 701 m "
    "(75 ticks cut on the wall clock, V_T down to 18.7 m/s), and the same course in the core loop with the "
    "budget emulated (2 cuts) kept 6.8 m, below h_min; the 96-sample fit of the 6 km polyline is 4.8 m RMS off"))
def test_five_minutes_in_real_time_on_the_steepest_escape_path(tmp_path):
    params = tmp_path / "steep.yaml"
    wp = [*A, *B, *A, *B]
    params.write_text("/**:\n  ros__parameters:\n    terrain:\n"
                      f"      dem_file: {shared_dems() / 'patagonia_exploradores_dem.tif'}\n"
                      f"      waypoints: [{', '.join(repr(v) for v in wp)}]\n"
                      "      num_samples: 96\n      order: 63\n"
                      "    sim:\n      max_time_s: 600.0\n")
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.launcher", "--mode", "realtime", "--domain-id", str(DOMAIN_ID),
           "--timeout", "720", "--quiet", "--bag-dir", str(tmp_path / "bags"), "--out", str(tmp_path / "out")]
    for f in ENVELOPE + [str(params)]:
        cmd += ["--params-file", f]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=840, cwd=tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]

    from tfnmpc_ros.bag.report import load_run, read_messages
    from tfnmpc_ros.nodes import convert as cv

    bag = next((tmp_path / "bags").glob("mission_*.mcap"))
    run = load_run(bag)
    assert run.reached_end and run.t[-1] >= 300.0, run.t[-1]   # five minutes of flight, to the end
    diags = read_messages(bag, [cv.DIAGNOSTICS_TOPIC])[cv.DIAGNOSTICS_TOPIC]
    ticks = [cv.diagnostic_values(s) for _t, arr in diags for s in arr.status if s.name == "tfnmpc/guidance"
             and "missed_ticks" in cv.diagnostic_values(s)]
    last = ticks[-1]
    late = {k: int(last[k]) for k in ("missed_ticks", "stale_ticks", "deadline_misses", "stale_solves")}
    clearance = np.array([float(v["floor_clearance_m"]) for v in ticks if "floor_clearance_m" in v])
    h_min = 10.0
    below_dem = np.array([float(v["clearance_m"]) for v in ticks if "clearance_m" in v])
    print(f"\n{len(ticks)} ticks, late {late}, cuts {last.get('budget_cuts')}, escape {last.get('escape_commands')}, "
          f"min clearance above the floor {clearance.min():.2f} m, above the terrain model {below_dem.min():.2f} m")
    assert all(v == 0 for v in late.values()), late
    assert int(last["solver_failures"]) == 0, last
    metrics = (tmp_path / "out" / "metrics.json").read_text()
    assert '"steps_below_h_min": 0' in metrics, metrics
    assert clearance.min() >= h_min - 0.5, clearance.min()
