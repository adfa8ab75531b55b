"""colcon build of the package into a temp dir; the installed executables start and stop cleanly."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from ros_helpers import DOMAIN_ID

ROOT = Path(__file__).resolve().parents[1]
NODES = ("terrain_server", "guidance", "sim")
READY = {"terrain_server": "terrain model ready", "guidance": "terrain model:", "sim": "start:"}

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    base = tmp_path_factory.mktemp("colcon")
    proc = subprocess.run([colcon, "--log-base", str(base / "log"), "build", "--base-paths", str(ROOT),
                           "--build-base", str(base / "build"), "--install-base", str(base / "install"),
                           "--packages-select", "tfnmpc_ros"], cwd=base, capture_output=True, text=True,
                          timeout=150)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return base / "install"


def installed_env(install: Path) -> dict:
    prefix = install / "tfnmpc_ros"
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([str(prefix), sys.prefix])
    env["PYTHONPATH"] = str(prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
                            / "site-packages")
    env.pop("TFNMPC_CONFIG_DIR", None)
    env.update(ROS_DOMAIN_ID=str(DOMAIN_ID), PYTHONUNBUFFERED="1")
    return env


def test_layout_and_ament_index(install):
    lib = install / "tfnmpc_ros" / "lib" / "tfnmpc_ros"
    for name in NODES:
        assert os.access(lib / name, os.X_OK), name
    env = installed_env(install)
    code = ("from ament_index_python.packages import get_package_share_directory as g; "
            "from tfnmpc_ros.core.params import config_dir; import tfnmpc_ros; "
            "print(g('tfnmpc_ros')); print(config_dir()); print(tfnmpc_ros.__file__)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=30,
                         cwd=install).stdout.split()
    share = install / "tfnmpc_ros" / "share" / "tfnmpc_ros"
    assert Path(out[0]) == share
    assert Path(out[1]) == share / "config"
    assert str(install) in out[2]  # the installed copy, not the source tree
    for f in ("vehicle.yaml", "terrain_server.yaml", "guidance.yaml", "sim.yaml", "jacksboro_fault_dem.tif"):
        assert (share / "config" / f).is_file(), f
    assert (share / "launch" / "tfnmpc.launch.py").is_file()


def test_executables_start_and_stop_on_sigint(install, tmp_path):
    env = installed_env(install)
    share = install / "tfnmpc_ros" / "share" / "tfnmpc_ros" / "config"
    lib = install / "tfnmpc_ros" / "lib" / "tfnmpc_ros"
    procs = {}
    logs = {}
    try:
        for name in NODES:
            logs[name] = open(tmp_path / f"{name}.log", "w+")
            procs[name] = subprocess.Popen(
                [str(lib / name), "--ros-args", "--params-file", str(share / "vehicle.yaml"),
                 "--params-file", str(share / f"{name}.yaml")],
                env=env, cwd=tmp_path, stdout=logs[name], stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 30
        pending = set(NODES)
        while pending and time.monotonic() < deadline:
            for name in list(pending):
                assert procs[name].poll() is None, (tmp_path / f"{name}.log").read_text()
                if READY[name] in (tmp_path / f"{name}.log").read_text():
                    pending.discard(name)
            time.sleep(0.2)
        assert not pending, {n: (tmp_path / f"{n}.log").read_text() for n in pending}
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for name, p in procs.items():
            assert p.wait(timeout=15) == 0, (tmp_path / f"{name}.log").read_text()
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
        for f in logs.values():
            f.close()
