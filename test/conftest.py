import os
import sys
from pathlib import Path

# Tests import the package from the source tree; installed copies must not shadow it.
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("MPLBACKEND", "Agg")
# Compiled solver libraries (core/guidance/solvers.py) of the suite's problem shapes: kept under out/ (ignored by
# git), so the user's cache is not touched and a second run compiles nothing. Node processes inherit it.
os.environ.setdefault("TFNMPC_CACHE_DIR", str(ROOT / "out" / "test_solver_cache"))

# Slow tier: long soaks, the >= 10 000-case property runs and the longest end-to-end flights (a
# lighter test of the same behaviour stays in the normal suite). Off by default; TFNMPC_SLOW=1 turns it on
# (README "Tests"). Tests marked `slow` are skipped otherwise; property tests read SLOW for their size.
SLOW = os.environ.get("TFNMPC_SLOW", "") not in ("", "0")


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: long soak / property runs / longest end-to-end flights; "
                                       "run with TFNMPC_SLOW=1")


def pytest_collection_modifyitems(config, items):
    if SLOW:
        return
    import pytest

    skip = pytest.mark.skip(reason="slow tier: set TFNMPC_SLOW=1")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
