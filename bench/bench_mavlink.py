"""The guidance through MAVLink against the same mission through the ROS topics, in real time: the default path on
the point mass and on the truth model, flown (a) by `tfnmpc mavlink --loopback` (terrain_server, guidance,
mavlink_bridge, the loopback MAVLink vehicle: sim <-> MAVLink <-> bridge <-> guidance) and (b) by
`tfnmpc mission --mode realtime --no-record` (the sim on the ROS topics). Reported: max |h - h_r| of each and
their ratio (the target: <= 2), and the setpoint period's deviation from 1 / node.setpoint_rate_hz at the
vehicle (|interval - 0.1 s|: median, p99, max over the streamed part; the target: p99 <= 20 ms).

    python bench/bench_mavlink.py [--models point_mass,longitudinal] [--markdown docs/autopilots.md]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from doc_table import write_markdown  # noqa: E402

DOMAIN = int(os.environ.get("TFNMPC_BENCH_DOMAIN", "88"))
PARAMS = {"point_mass": [], "longitudinal": ["--params-file", str(ROOT / "config" / "truth_model.yaml")]}


def _run(args: list[str]) -> tuple[str, float]:
    env = dict(os.environ, PYTHONPATH=str(ROOT), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "tfnmpc_ros.app.cli", *args, "--domain-id", str(DOMAIN)],
                         cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    if out.returncode != 0:
        print(out.stdout[-3000:], out.stderr[-3000:], file=sys.stderr)
        raise SystemExit(f"{' '.join(args[:2])} exited {out.returncode}")
    return out.stdout, time.monotonic() - t0


def _max_err(text: str) -> float:
    return float(re.findall(r"\|h - h_r\| max\s+([0-9.]+) m", text)[-1])


def measure(model: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        text, wall = _run(["mavlink", "--loopback", "--out", tmp, "--quiet", *PARAMS[model]])
        doc = json.loads((Path(tmp) / "vehicle.json").read_text())
    ros, _ = _run(["mission", "--mode", "realtime", "--no-record", "--quiet", *PARAMS[model]])
    t = np.array(doc["setpoint_arrivals_s"])
    dev = np.abs(np.diff(t) - 0.1) * 1e3
    m = doc["metrics"]
    return {"model": model, "mavlink_max": float(m["altitude_error_max_m"]),
            "ros_max": _max_err(ros), "setpoints": int(t.size), "dev_median_ms": float(np.median(dev)),
            "dev_p99_ms": float(np.percentile(dev, 99)), "dev_max_ms": float(np.max(dev)),
            "reached": bool(m.get("reached_end")), "wall_s": wall}


def table(rows) -> str:
    lines = ["| model | max \\|h − h_r\\| via MAVLink | via the ROS topics | ratio (target ≤ 2) | setpoints | "
             "period deviation median / p99 / max (target p99 ≤ 20 ms) | end reached |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['model']} | {r['mavlink_max']:.3f} m | {r['ros_max']:.3f} m | "
                     f"{r['mavlink_max'] / r['ros_max']:.2f} | {r['setpoints']} | {r['dev_median_ms']:.1f} / "
                     f"{r['dev_p99_ms']:.1f} / {r['dev_max_ms']:.1f} ms | {r['reached']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--models", default="point_mass,longitudinal")
    ap.add_argument("--markdown", type=Path, default=None)
    args = ap.parse_args(argv)
    rows = [measure(m) for m in args.models.split(",")]
    text = table(rows)
    print(text)
    print(json.dumps(rows, indent=2))
    if args.markdown:
        write_markdown(args.markdown, {"bench_mavlink": text})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
