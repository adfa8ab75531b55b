"""A node whose DDS teardown hangs still exits, with its result code and its stacks in the log.

The hang seen in the field sits inside rclpy's C++ with the GIL held; a hang in a C call made through
ctypes.PyDLL (which keeps the GIL) reproduces it, one in time.sleep (which releases it) is the easy case.
"""

import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

HANGS = """
import ctypes, time
from tfnmpc_ros.nodes.common import bounded_teardown

class StuckNode:
    def destroy_node(self):
        {hang}

bounded_teardown(None, StuckNode(), 3)
print("not reached")
"""


@pytest.mark.parametrize("hang", ["time.sleep(60)", "ctypes.PyDLL(None).sleep(60)"], ids=["gil-free", "gil-held"])
def test_hung_teardown_is_bounded(hang):
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", HANGS.format(hang=hang)], cwd=ROOT, capture_output=True,
                          text=True, timeout=40)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 3, proc.stderr
    assert "Timeout (0:00:03)!" in proc.stderr
    assert "destroy_node" in proc.stderr  # the stack of the hang
    assert "not reached" not in proc.stdout
    assert elapsed < 30  # 60 s if the bound did not hold; 3.3 s plus start-up when it does


def test_a_quick_teardown_cancels_the_bound():
    quick = HANGS.format(hang="pass").replace('print("not reached")', 'time.sleep(4.0); print("went on")')
    proc = subprocess.run([sys.executable, "-c", quick], cwd=ROOT, capture_output=True, text=True, timeout=40)
    assert proc.returncode == 0, proc.stderr
    assert "went on" in proc.stdout
    assert "Timeout" not in proc.stderr


FAILS = """
import os, signal, threading
from rclpy.node import Node
from tfnmpc_ros.nodes.common import run_node

SIGNAL_AFTER_S = {signal_after_s}

def fail():
    if SIGNAL_AFTER_S is not None:  # SIGINT shortly after the error, as when rclpy tears down mid-callback
        threading.Timer(SIGNAL_AFTER_S, os.kill, (os.getpid(), signal.SIGINT)).start()
    raise RuntimeError("take failed")

def factory():
    node = Node("failing")
    node.create_timer(0.05, fail)
    return node

raise SystemExit(run_node(factory, "failing", ["failing"]))
"""


def _run_failing(signal_after_s, tmp_path):
    env = {**__import__("os").environ, "ROS_LOG_DIR": str(tmp_path), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    return subprocess.run([sys.executable, "-c", FAILS.format(signal_after_s=signal_after_s)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=60)


def test_an_error_the_shutdown_follows_is_a_clean_stop(tmp_path):
    proc = _run_failing(0.1, tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "failed:" not in proc.stdout + proc.stderr


def test_an_error_without_a_shutdown_exits_1_with_its_traceback(tmp_path):
    proc = _run_failing(None, tmp_path)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 1, out
    assert "failed: RuntimeError: take failed" in out
    assert 'in fail' in out  # the traceback names the callback
