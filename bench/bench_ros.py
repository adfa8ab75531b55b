"""The guidance through ROS: state->command latency, command period jitter, the accelerated
mission's speed, guidance node RSS. Runs `tfnmpc mission` as users do (terrain_server, guidance, sim
as processes, no recorder) with an observer node in this process.

  realtime     a short path (the first --realtime-m metres of the default path) in real time. The
               observer hears every /tfnmpc/state and /tfnmpc/command; latency = arrival of the
               command stamped t_k - arrival of the state stamped t_k (both at the observer: one DDS
               hop to the guidance, the solve, one hop back). Period jitter = |interval between
               commands - guidance.step_s|. Baseline of the same run: the same jitter of the states the
               commands answer (the sim's 10 Hz ticks as they arrive), i.e. what the guidance is handed.
  accelerated  the whole default path with /clock (lockstep): simulated seconds per wall second
               between the first and the last /clock message the observer hears.

Guidance RSS: VmHWM / VmRSS of the guidance process, read from /proc while it runs.

    python bench/bench_ros.py [--modes realtime,accelerated] [--realtime-m 800] [--markdown docs/performance.md]

--markdown FILE replaces the block bench_ros of FILE with this run's table.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]

from doc_table import write_markdown  # noqa: E402

from tfnmpc_ros.core.params import DEFAULT_WAYPOINTS  # noqa: E402

DOMAIN_ID = int(os.environ.get("TFNMPC_BENCH_DOMAIN", "87"))


def proc_status_kb(pid: int) -> dict:
    out = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(("VmRSS", "VmHWM")):
                out[line.split(":")[0]] = int(line.split()[1])
    except OSError:
        pass
    return out


def find_pid(module: str) -> int | None:
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if module.encode() in cmd and str(os.getpid()).encode() not in cmd:
                return int(d.name)
    return None


class Observer:
    """States, commands and /clock with their arrival times (time.monotonic_ns)."""

    def __init__(self):
        import rclpy
        from geometry_msgs.msg import WrenchStamped
        from nav_msgs.msg import Odometry
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        from tfnmpc_ros.nodes import convert as cv

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=DOMAIN_ID, signal_handler_options=None)
        self.node = Node("bench_observer", context=self.ctx)
        self.states, self.commands, self.clock = {}, [], []
        t = time.monotonic_ns
        self.node.create_subscription(Odometry, cv.STATE_TOPIC,
                                      lambda m: self.states.setdefault(cv.time_to_ns(m.header.stamp), t()),
                                      cv.STATE_SUB_QOS)
        self.node.create_subscription(WrenchStamped, cv.COMMAND_TOPIC,
                                      lambda m: self.commands.append((cv.time_to_ns(m.header.stamp), t())),
                                      cv.STREAM_QOS)
        self.node.create_subscription(Clock, cv.CLOCK_TOPIC,
                                      lambda m: self.clock.append((cv.time_to_ns(m.clock), t())), cv.CLOCK_QOS)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            while self.ctx.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:  # shutdown race
            pass

    def close(self):
        self.ctx.try_shutdown()
        self.thread.join(timeout=5.0)
        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()


def run_mission(mode: str, extra_args: list[str], env: dict, timeout_s: float) -> dict:
    obs = Observer()
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.cli", "mission", "--mode", mode, "--no-record", "--no-metrics",
           "--domain-id", str(DOMAIN_ID), *extra_args]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines, rss = [], {}
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    pid = None
    while proc.poll() is None and time.monotonic() - t0 < timeout_s:
        pid = pid or find_pid("tfnmpc_ros.nodes.guidance")
        if pid:
            st = proc_status_kb(pid)
            if st:
                rss = {"VmHWM_kB": max(rss.get("VmHWM_kB", 0), st.get("VmHWM", 0)), "VmRSS_kB": st.get("VmRSS", 0)}
        time.sleep(0.2)
    if proc.poll() is None:
        proc.terminate()
    rc = proc.wait(timeout=30)
    reader.join(timeout=5)
    wall = time.monotonic() - t0
    obs.close()
    return {"rc": rc, "wall_s": wall, "rss": rss, "states": obs.states, "commands": obs.commands,
            "clock": obs.clock, "log": "".join(lines)}


def pct(a, q):
    return float(np.percentile(a, q)) if len(a) else float("nan")


def realtime_stats(res: dict, dt_ns: int) -> dict:
    states, cmds = res["states"], sorted(res["commands"], key=lambda c: c[1])
    lat = [(arr - states[stamp]) * 1e-6 for stamp, arr in cmds if stamp in states]
    arrivals = np.array([arr for _s, arr in cmds], dtype=float)
    jitter = np.abs(np.diff(arrivals) - dt_ns) * 1e-6
    ticks = np.array(sorted(states[stamp] for stamp, _arr in cmds if stamp in states), dtype=float)
    base = np.abs(np.diff(ticks) - dt_ns) * 1e-6
    return {"commands": len(cmds),
            "latency_ms": {"median": pct(lat, 50), "p99": pct(lat, 99), "max": max(lat, default=np.nan)},
            "jitter_ms": {"median": pct(jitter, 50), "p99": pct(jitter, 99), "max": float(jitter.max(initial=np.nan))},
            "sim_tick_jitter_ms": {"median": pct(base, 50), "p99": pct(base, 99)}}


def markdown(report: dict, realtime_m: float) -> str:
    lines = ["| measure | value | baseline (same run) |", "|---|---|---|"]
    rt = report.get("realtime")
    if rt:
        lat, jit, base = rt["latency_ms"], rt["jitter_ms"], rt["sim_tick_jitter_ms"]
        lines += [f"| state→command latency, real time ({realtime_m:.0f} m, {rt['commands']} commands) | median "
                  f"{lat['median']:.2f} ms, p99 {lat['p99']:.2f} ms, max {lat['max']:.0f} ms | – |",
                  f"| command period jitter \\|Δt − 100 ms\\| | median {jit['median']:.2f} ms, p99 {jit['p99']:.2f} ms"
                  f" | the states the commands answer: median {base['median']:.2f} ms, p99 {base['p99']:.2f} ms "
                  f"(p99 ratio {jit['p99'] / base['p99']:.2f}) |",
                  f"| guidance RSS, real time | peak {rt['guidance_rss'].get('VmHWM_kB', 0) / 1024:.0f} MiB | – |"]
    acc = report.get("accelerated")
    if acc:
        lines += [f"| accelerated mission, whole default path | {acc['sim_s']:.1f} s of flight in "
                  f"{acc['flight_wall_s']:.1f}"
                  f" s of wall time; the whole command {acc['command_wall_s']:.1f} s with start-up | "
                  f"{acc['speedup']:.1f}× real time |",
                  f"| guidance RSS, accelerated | peak {acc['guidance_rss'].get('VmHWM_kB', 0) / 1024:.0f} MiB | – |"]
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--modes", default="realtime,accelerated")
    ap.add_argument("--realtime-m", type=float, default=800.0, help="length of the real-time path (m)")
    ap.add_argument("--params-file", action="append", default=[], help="extra params file for every node")
    ap.add_argument("--json", default=str(ROOT / "out" / "bench_ros.json"))
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_ros block")
    args = ap.parse_args()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=tempfile.mkdtemp(prefix="bench_ros_log_"))
    common = [a for f in args.params_file for a in ("--params-file", f)]
    report = {"load_avg_start": os.getloadavg()}
    dt_ns = 100_000_000
    if "realtime" in args.modes:
        (x0, y0, x1, y1) = DEFAULT_WAYPOINTS
        from tfnmpc_ros.core.params import load_config
        from tfnmpc_ros.core.terrain.profile import fit_from_params

        full = fit_from_params(load_config().terrain).model.length_m
        f = min(1.0, args.realtime_m / full)
        wp = f"{x0},{y0},{x0 + f * (x1 - x0)},{y0 + f * (y1 - y0)}"
        res = run_mission("realtime", [*common, f"--waypoints={wp}"], env, timeout_s=600)
        st = realtime_stats(res, dt_ns)
        st.update(rc=res["rc"], wall_s=res["wall_s"], guidance_rss=res["rss"])
        report["realtime"] = st
        print(f"\nrealtime mission ({args.realtime_m:.0f} m, rc {res['rc']}, {st['commands']} commands):")
        print(f"  state->command latency  median {st['latency_ms']['median']:.2f} ms, "
              f"p99 {st['latency_ms']['p99']:.2f} ms, "
              f"max {st['latency_ms']['max']:.2f} ms")
        print(f"  command period jitter   median {st['jitter_ms']['median']:.3f} ms, "
              f"p99 {st['jitter_ms']['p99']:.3f} ms "
              f"(the sim's own 10 Hz ticks as heard: p99 {st['sim_tick_jitter_ms']['p99']:.3f} ms)")
        print(f"  guidance RSS            peak {res['rss'].get('VmHWM_kB', 0) / 1024:.0f} MiB")
    if "accelerated" in args.modes:
        res = run_mission("accelerated", common, env, timeout_s=900)
        clk = res["clock"]
        sim_s = (clk[-1][0] - clk[0][0]) * 1e-9 if len(clk) > 1 else float("nan")
        wall_s = (clk[-1][1] - clk[0][1]) * 1e-9 if len(clk) > 1 else float("nan")
        acc = {"rc": res["rc"], "sim_s": sim_s, "flight_wall_s": wall_s, "speedup": sim_s / wall_s,
               "command_wall_s": res["wall_s"], "guidance_rss": res["rss"], "commands": len(res["commands"])}
        report["accelerated"] = acc
        print(f"\naccelerated mission (rc {res['rc']}): {sim_s:.1f} s simulated in {wall_s:.2f} s of wall time "
              f"= {acc['speedup']:.1f}x real time; whole command {res['wall_s']:.1f} s (start-up included)")
        print(f"  guidance RSS peak {res['rss'].get('VmHWM_kB', 0) / 1024:.0f} MiB")
    report["load_avg_end"] = os.getloadavg()
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(report, indent=1))
    print(f"\nJSON: {args.json}")
    if args.markdown:
        write_markdown(args.markdown, {"bench_ros": markdown(report, args.realtime_m)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
