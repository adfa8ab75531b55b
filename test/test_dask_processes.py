"""The README's Dask recipe with real processes: `dask scheduler` and `dask worker` started from the venv's
bin, `tfnmpc campaign --scheduler tcp://...` from there too, all without PYTHONPATH. They import
tfnmpc_ros through the editable install that scripts/tfnmpc.sh makes, and the deterministic table equals
the local pool's (test_campaign.py does the same with an in-process LocalCluster)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tfnmpc_ros.app.campaign import runner as campaign
from tfnmpc_ros.app.campaign.table import deterministic_table

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
WINDY = ROOT / "config" / "truth_windy.yaml"
# One run: a 300 m path on the truth model in wind with state noise (the seed reaches the worker), the
# problem shape of test_campaign.py's campaign, so the suite's compiled solver is reused. Each run costs
# ~7 s of CPU on the truth model; the processes' imports about as much again.
CAMPAIGN = f"""campaign:
  seed: 5
  params: [{WINDY}]
  paths:
    random: {{count: 1, length_m: 300.0, margin_m: 100.0}}
  seeds: 1
  settings:
    - {{name: safe}}
  require_clearance: []
"""
# The README's worker setting: the nanny's thread variables without its MALLOC_TRIM_THRESHOLD_.
PRE_SPAWN = json.dumps({k: int(v) for k, v in campaign.WORKER_ENV.items()})

# Default tier: the whole test took 35 s of CPU (pytest, 5 processes, 2 runs); 134 s wall on 2 cores at a
# load average of 11 (other test runs), so about 30 s on idle cores.
pytestmark = pytest.mark.timeout(240)


def clean_env(tmp_path: Path) -> dict:
    """What a user's shell has: no PYTHONPATH, no AMENT_PREFIX_PATH, the venv's bin first on PATH."""
    env = {"PATH": f"{BIN}{os.pathsep}/usr/local/bin{os.pathsep}/usr/bin{os.pathsep}/bin",
           "HOME": os.environ.get("HOME", str(tmp_path)), "LANG": "C.UTF-8", "MPLBACKEND": "Agg",
           "DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON": PRE_SPAWN, "PYTHONUNBUFFERED": "1"}
    if "TFNMPC_CACHE_DIR" in os.environ:  # the suite's compiled solvers (conftest.py), not code
        env["TFNMPC_CACHE_DIR"] = os.environ["TFNMPC_CACHE_DIR"]
    return env


def installed_package(env: dict, cwd: Path) -> str:
    proc = subprocess.run([str(BIN / "python"), "-c", "import tfnmpc_ros; print(tfnmpc_ros.__file__)"],
                          env=env, cwd=cwd, capture_output=True, text=True, timeout=60)
    return proc.stdout.strip() if proc.returncode == 0 else f"nowhere ({proc.stderr.strip().splitlines()[-1]})"


def stop(proc: subprocess.Popen) -> None:
    """SIGTERM to the process group (a nanny and its worker process), SIGKILL if it is still there."""
    if proc.poll() is None:
        for sig, wait_s in ((signal.SIGTERM, 15), (signal.SIGKILL, 10)):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=wait_s)
                break
            except subprocess.TimeoutExpired:
                continue
    try:
        os.killpg(proc.pid, signal.SIGKILL)  # what the leader left behind
    except ProcessLookupError:
        pass


@pytest.mark.slow
def test_dask_scheduler_and_worker_processes_give_the_local_pools_table(tmp_path):
    env = clean_env(tmp_path)
    where = installed_package(env, tmp_path)
    if where != str(ROOT / "tfnmpc_ros" / "__init__.py"):
        own_venv = Path(sys.prefix).resolve() == (ROOT / ".venv").resolve()
        message = (f"{sys.prefix} imports tfnmpc_ros without PYTHONPATH from {where}, not from {ROOT}: "
                   "scripts/tfnmpc.sh installs a tree only into its own venv")
        if own_venv:
            pytest.fail(message)
        pytest.skip(message)  # a venv shared through TFNMPC_VENV holds another tree's install
    f = tmp_path / "campaign.yaml"
    f.write_text(CAMPAIGN)
    sched_file = tmp_path / "scheduler.json"
    logs = {name: open(tmp_path / f"{name}.log", "w") for name in ("scheduler", "worker")}
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--scheduler-file", str(sched_file)],
            env=env, cwd=tmp_path, stdout=logs["scheduler"], stderr=subprocess.STDOUT, start_new_session=True))
        deadline = time.monotonic() + 60
        while not sched_file.exists() and time.monotonic() < deadline:
            assert procs[0].poll() is None, (tmp_path / "scheduler.log").read_text()
            time.sleep(0.2)
        time.sleep(0.2)  # the file is written in one go; let it close
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:"), address
        procs.append(subprocess.Popen(
            [str(BIN / "dask"), "worker", address, "--host", "127.0.0.1", "--nworkers", "1", "--nthreads", "1",
             "--no-dashboard", "--local-directory", str(tmp_path / "worker")],
            env=env, cwd=tmp_path, stdout=logs["worker"], stderr=subprocess.STDOUT, start_new_session=True))
        # the client is the installed CLI too; it waits up to 60 s for the worker to join
        proc = subprocess.run([str(BIN / "tfnmpc"), "campaign", "--campaign", str(f), "--scheduler", address,
                               "--out", str(tmp_path / "dask"), "--no-plot"],
                              env=env, cwd=tmp_path, capture_output=True, text=True, timeout=150)
        assert proc.returncode == 0, proc.stdout + proc.stderr + (tmp_path / "worker.log").read_text()
    finally:
        for p in reversed(procs):
            stop(p)
        for fh in logs.values():
            fh.close()
    worker_log = (tmp_path / "worker.log").read_text()
    assert "No module named" not in worker_log and "No module named" not in (tmp_path / "scheduler.log").read_text()
    assert campaign.main(["--campaign", str(f), "--jobs", "1", "--out", str(tmp_path / "local"), "--no-plot"]) == 0
    dask_table = deterministic_table(tmp_path / "dask" / "campaign.parquet")
    local_table = deterministic_table(tmp_path / "local" / "campaign.parquet")
    row = dask_table.to_pylist()[0]
    assert dask_table.num_rows == 1 and row["error"] == "" and row["reached_end"] and row["steps"] > 100
    assert row["model"] == "longitudinal" and row["altitude_error_rms_m"] > 0
    assert dask_table.equals(local_table)  # bit for bit: same inputs, same code, one BLAS thread each
