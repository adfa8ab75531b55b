"""The whole chain here: sim <-> MAVLink <-> bridge <-> guidance (`tfnmpc mavlink --loopback`, processes, real
time) on the first 700 m of the default path, against the same path flown by the core closed loop (which the
accelerated ROS mission equals). The full default path on both vehicle models is bench/bench_mavlink.py's."""

import dataclasses
import json
import subprocess
import sys

import pytest
from ros_helpers import DOMAIN_ID, isolate_ros

from tfnmpc_ros.core.params import Config

WAYPOINTS = (-84.1585, 36.603, -84.166021, 36.601261)


def _core_max_error(model: str) -> float:
    from tfnmpc_ros.core.mission.closed_loop import run_closed_loop
    from tfnmpc_ros.core.mission.metrics import metrics_for_run
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    cfg = Config()
    cfg = cfg.replace(terrain=dataclasses.replace(cfg.terrain, waypoints=WAYPOINTS),
                      sim=dataclasses.replace(cfg.sim, model=model))
    fit = fit_from_params(cfg.terrain)
    return metrics_for_run(run_closed_loop(cfg, fit.model, floor=floor_for_fit(fit, cfg.terrain)), fit,
                           cfg)["altitude_error_max_m"]


@pytest.mark.slow
@pytest.mark.timeout(400)
def test_the_loopback_mission_flies_the_path_as_well_as_the_topics(monkeypatch, tmp_path):
    isolate_ros(monkeypatch, tmp_path, DOMAIN_ID + 50)
    out = subprocess.run([sys.executable, "-m", "tfnmpc_ros.app.cli", "mavlink", "--loopback", "--quiet",
                          "--waypoints=" + ",".join(str(v) for v in WAYPOINTS), "--out", str(tmp_path),
                          "--timeout", "300"], capture_output=True, text=True, timeout=380)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    doc = json.loads((tmp_path / "vehicle.json").read_text())
    m, counts = doc["metrics"], doc["counts"]
    assert m["reached_end"] and m["steps_below_h_min"] == 0
    # every tick of the flight had a setpoint: at least one per two periods, none rejected
    assert counts["setpoints"] >= 0.5 * m["flight_time_s"] / 0.1 and counts["rejected"] == 0
    assert counts["failsafe_steps"] <= 10  # the first steps before the first setpoint, at most
    assert m["altitude_error_max_m"] <= 2.0 * _core_max_error("point_mass") + 0.05
