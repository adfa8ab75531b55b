"""A node whose DDS teardown hangs still exits, with its result code and its stacks in the log."""

import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

HANGS = """
import time
from tfnmpc_ros.nodes.common import _bounded_teardown

class StuckNode:
    def destroy_node(self):
        time.sleep(60)

_bounded_teardown(None, StuckNode(), "stuck", 3)
print("not reached")
"""


def test_hung_teardown_is_bounded():
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", HANGS], cwd=ROOT, capture_output=True, text=True, timeout=30)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 3
    assert "teardown took longer than 3.0 s" in proc.stderr
    assert "destroy_node" in proc.stderr  # the stack of the hang
    assert "not reached" not in proc.stdout
    assert elapsed < 20
