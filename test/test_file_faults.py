"""Bad files (README "Faults", row "Files"): a one-line error naming the problem, exit 2, no traceback.
Through the real executables: `tfnmpc fit` and the terrain_server node."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from ros_helpers import DOMAIN_ID

ROOT = Path(__file__).resolve().parents[1]
DEM = ROOT / "config" / "jacksboro_fault_dem.tif"
pytestmark = pytest.mark.timeout(120)


def run(args, cwd):
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_DOMAIN_ID=str(DOMAIN_ID))
    return subprocess.run([sys.executable, *args], env=env, cwd=cwd, capture_output=True, text=True,
                          timeout=90)


def one_line_error(proc, *needles):
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-2000:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if "error" in ln.lower()]
    assert len(lines) == 1, proc.stderr
    for n in needles:
        assert n.lower() in lines[0].lower(), (n, lines[0])


def write_npz(path, z, **extra):
    np.savez(path, elevation=z, x0=0.0, y0=1000.0, dx=10.0, dy=-10.0, **extra)
    return path


def cases(tmp):
    trunc = tmp / "truncated.tif"
    trunc.write_bytes(DEM.read_bytes()[:5000])
    wrong = tmp / "wrong.tif"
    wrong.write_text("this is not a GeoTIFF\n")
    nodata = write_npz(tmp / "nodata.npz", np.full((20, 20), np.nan))
    z = np.full((20, 20), 100.0)
    z[:, 8:12] = np.nan
    hole = write_npz(tmp / "hole.npz", z)
    flat = write_npz(tmp / "flat.npz", np.full((20, 20), 100.0))
    wp = ["--waypoints", "10", "900", "180", "850"]
    return {
        "truncated DEM": (["fit", "--dem", str(trunc)], ["truncated.tif"]),
        "wrong-format DEM": (["fit", "--dem", str(wrong)], ["wrong.tif"]),
        "all-nodata DEM": (["fit", "--dem", str(nodata), *wp], ["nodata.npz"]),
        "NaN on the path": (["fit", "--dem", str(hole), *wp], ["hole.npz"]),
        "path outside the extent": (["fit", "--dem", str(flat), "--waypoints", "10", "900", "5000", "900"],
                                    ["flat.npz", "outside"]),
    }


@pytest.mark.parametrize("case", ["truncated DEM", "wrong-format DEM", "all-nodata DEM", "NaN on the path",
                                  "path outside the extent"])
def test_bad_dem_or_path(tmp_path, case):
    args, needles = cases(tmp_path)[case]
    one_line_error(run(["-m", "tfnmpc_ros.app.cli", *args], tmp_path), *needles)


YAML = {
    "syntax": ("/**:\n  ros__parameters:\n    vehicle: {mass_kg: 18.7\n", ["bad.yaml"]),
    "type": ("/**:\n  ros__parameters:\n    vehicle:\n      mass_kg: 18\n", ["vehicle.mass_kg"]),
    "unknown key": ("/**:\n  ros__parameters:\n    guidance:\n      horizon: 20\n", ["guidance.horizon"]),
    "T_max < T_min": ("/**:\n  ros__parameters:\n    vehicle:\n      rear_thrust_max_n: -1.0\n",
                      ["vehicle.rear_thrust_min_n", "vehicle.rear_thrust_max_n"]),
    "V_min > V_bar": ("/**:\n  ros__parameters:\n    vehicle:\n      min_speed_mps: 30.0\n",
                      ["vehicle.min_speed_mps"]),
    "not a mapping": ("- 1\n- 2\n", ["bad.yaml"]),
    "python tag (safe parsing)": ("/**:\n  ros__parameters:\n    vehicle: !!python/object/apply:os.system [\"true\"]\n",
                                  ["bad.yaml"]),
}


@pytest.mark.parametrize("case", list(YAML))
def test_bad_yaml_in_the_cli(tmp_path, case):
    text, needles = YAML[case]
    (tmp_path / "bad.yaml").write_text(text)
    one_line_error(run(["-m", "tfnmpc_ros.app.cli", "fit", "--params", str(tmp_path / "bad.yaml")], tmp_path),
                   *needles)


@pytest.mark.parametrize("case", ["type", "unknown key", "T_max < T_min", "V_min > V_bar"])
def test_bad_yaml_in_a_node(tmp_path, case):
    text, needles = YAML[case]
    (tmp_path / "bad.yaml").write_text(text)
    proc = run(["-m", "tfnmpc_ros.nodes.terrain_server", "--ros-args", "--params-file",
                str(tmp_path / "bad.yaml")], tmp_path)
    one_line_error(proc, *[n for n in needles if "." in n])
