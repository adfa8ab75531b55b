"""The results table of `tfnmpc truth-table` (both designs x both input-constraint variants x point
mass, truth model, truth model in wind, plus the whole-path optimum), written into a doc.

  python bench/bench_truth_table.py [--jobs J] [--paths default ridge] [--out out/truth_table]
                                    [--markdown docs/truth-model.md]

The same runs as `tfnmpc truth-table` (tfnmpc_ros/app/truth_table.py): --paths default alone is the
quicker size (half the runs; the ridge path's runs are the longer ones). --markdown FILE replaces the
block bench_truth_table of FILE with the table.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.app.truth_table import PATHS, markdown, run_table  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="worker processes (default: cores)")
    ap.add_argument("--paths", nargs="+", choices=list(PATHS), default=list(PATHS))
    ap.add_argument("--out", default="out/truth_table")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_truth_table block")
    args = ap.parse_args()
    rows = run_table(args.paths, args.jobs, Path(args.out))
    errors = [r for r in rows if r["error"]]
    if args.markdown:
        note = f"\n\n{len(rows)} runs on {args.jobs} worker processes."
        write_markdown(args.markdown, {"bench_truth_table": markdown(rows) + note})
    return 1 if errors else 0


if __name__ == "__main__":
    sys.exit(main())
