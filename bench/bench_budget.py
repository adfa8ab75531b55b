"""Bounded ticks of the guidance node on the wall clock: first-command latency and per-tick response on a
steep path, with the budget (node.enforce_budget = auto: guidance.tick_budget_s per solve, path plan in
a worker process) against the baseline measured in the same run (never: unbounded solves, the plan
solved on the executor thread when the terrain model arrives).

The guidance runs in this process (SingleThreadedExecutor, fresh Context); a thread sends states at
50 Hz that follow the commands (prediction model), as a sim in another process would. The terrain model
and the first state are sent together, as when a sim starts.

  first command   wall time from sending the first state to receiving the first command (any mode),
                  and the first NMPC command
  response        per tick: the tick diagnostic's stamp (the node's clock when it published) minus the
                  stamp of the state it answers; over dt = the command came a period late

    python bench/bench_budget.py [--params config/ridge_path.yaml] [--seconds 8] [--repeats 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT)]
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="tfnmpc_bench_log_"))
DOMAIN_ID = int(os.environ.get("TFNMPC_BENCH_DOMAIN", "88"))


def fly(config, fit, mode: str, seconds: float) -> dict:
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from std_msgs.msg import Float64MultiArray

    from tfnmpc_ros.core.guidance.trajectory import initial_guidance_state
    from tfnmpc_ros.core.terrain.floor import floor_for_fit
    from tfnmpc_ros.core.vehicle.point_mass import f_d
    from tfnmpc_ros.nodes import convert as cv
    from tfnmpc_ros.nodes.guidance import Guidance

    ctx = Context()
    rclpy.init(context=ctx, domain_id=DOMAIN_ID)
    ex = SingleThreadedExecutor(context=ctx)
    g = Guidance(context=ctx, parameters={"node.enforce_budget": mode})
    drv = Node("bench_budget", context=ctx)
    ex.add_node(g)
    ex.add_node(drv)
    cmds, diags, sent = [], [], []
    drv.create_subscription(WrenchStamped, cv.COMMAND_TOPIC, lambda m: cmds.append((time.time_ns(), m)),
                            cv.STREAM_QOS)
    drv.create_subscription(DiagnosticArray, cv.DIAGNOSTICS_TOPIC, lambda m: diags.extend(
        (cv.time_to_ns(m.header.stamp), cv.diagnostic_values(s)) for s in m.status if s.name == "tfnmpc/guidance"),
        100)
    model_pub = drv.create_publisher(Float64MultiArray, cv.TERRAIN_MODEL_TOPIC, cv.LATCHED_QOS)
    state_pub = drv.create_publisher(Odometry, cv.STATE_TOPIC, cv.STREAM_QOS)
    deadline = time.monotonic() + 20
    while state_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.01)
    x = initial_guidance_state(config, fit.model)
    done = threading.Event()

    def send():
        nonlocal x
        t_prev, nxt = None, time.monotonic()
        while not done.is_set():
            stamp = time.time_ns()
            u = cv.wrench_to_vector(cmds[-1][1])[0] if cmds else np.zeros(2)
            if t_prev is not None:
                x = np.asarray(f_d(x, u, config.vehicle, (stamp - t_prev) * 1e-9)).reshape(-1)
            t_prev = stamp
            state_pub.publish(cv.state_to_odometry(x, stamp))
            sent.append(stamp)
            nxt += 0.02
            done.wait(max(0.0, nxt - time.monotonic()))

    model_pub.publish(cv.encode_terrain_model(fit.model.length_m, config.guidance.clearance_m,
                                              fit.model.coefficients, floor_for_fit(fit, config.terrain)))
    sender = threading.Thread(target=send, daemon=True)
    sender.start()
    end = time.monotonic() + 120.0  # `seconds` of flight from the first command (the baseline plans first)
    while time.monotonic() < end:
        ex.spin_once(timeout_sec=0.002)
        if cmds and end - time.monotonic() > seconds:
            end = time.monotonic() + seconds
    done.set()
    sender.join()
    counters = g.loop.counters.values()
    modes_by_stamp = dict(g.command_modes)
    ex.shutdown(timeout_sec=1.0)
    g.destroy_node()
    drv.destroy_node()
    rclpy.try_shutdown(context=ctx)
    ticks = [(stamp, v) for stamp, v in diags if "stamp_ns" in v]
    response = np.array([(stamp - int(v["stamp_ns"])) * 1e-9 for stamp, v in ticks])
    modes = [v.get("mode", "") for _s, v in ticks]
    first_nmpc = next((t for t, m in cmds if modes_by_stamp.get(cv.time_to_ns(m.header.stamp)) == "nmpc"), None)
    return {"first_command_s": (cmds[0][0] - sent[0]) * 1e-9 if cmds else float("nan"),
            "first_nmpc_s": (first_nmpc - sent[0]) * 1e-9 if first_nmpc is not None else float("nan"),
            "first_mode": modes[0] if modes else "", "response": response, "modes": modes,
            "counters": counters}


def summary(r: dict, dt: float) -> str:
    resp = r["response"] if r["response"].size else np.full(1, np.nan)
    counts = {m: r["modes"].count(m) for m in ("nmpc", "plan", "shifted", "safe")}
    return (f"first command {r['first_command_s']:.3f} s ({r['first_mode']}), first NMPC command "
            f"{r['first_nmpc_s']:.3f} s; response median "
            f"{np.median(resp):.4f} p99 {np.percentile(resp, 99):.4f} max {resp.max():.4f} s; ticks over dt "
            f"{int(np.sum(resp > dt))}/{resp.size}; modes {counts}; budget cuts {r['counters']['budget_cuts']}, "
            f"missed ticks {r['counters']['missed_ticks']}, stale ticks {r['counters']['stale_ticks']}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--params", action="append", default=None, help="params files (default: the ridge path)")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    from tfnmpc_ros.core.params import load_config
    from tfnmpc_ros.core.terrain.profile import fit_from_params

    config = load_config(args.params if args.params is not None else [str(ROOT / "config/ridge_path.yaml")])
    fit = fit_from_params(config.terrain, config.base_dir)
    dt = config.guidance.step_s
    runs = {"never": [], "auto": []}
    for _ in range(args.repeats):
        for mode in runs:  # alternate, so a change of machine load hits both alike
            runs[mode].append(fly(config, fit, mode, args.seconds))
            print(f"{mode:>5}: {summary(runs[mode][-1], dt)}", flush=True)
    first = {m: np.median([r["first_command_s"] for r in rs]) for m, rs in runs.items()}
    first_nmpc = {m: np.median([r["first_nmpc_s"] for r in rs]) for m, rs in runs.items()}
    worst = {m: np.median([r["response"].max() for r in rs]) for m, rs in runs.items()}
    late = {m: np.mean([np.mean(r["response"] > dt) for r in rs]) for m, rs in runs.items()}
    print(f"\nbudget {config.guidance.tick_budget_s * 1e3:.0f} ms, dt {dt * 1e3:.0f} ms, "
          f"medians over {args.repeats} runs")
    print(f"first command after the first state: never {first['never']:.3f} s, auto {first['auto']:.3f} s "
          f"(ratio never/auto {first['never'] / first['auto']:.1f})")
    print(f"first NMPC command: never {first_nmpc['never']:.3f} s, auto {first_nmpc['auto']:.3f} s "
          f"(ratio {first_nmpc['never'] / first_nmpc['auto']:.1f})")
    print(f"largest response: never {worst['never']:.3f} s, auto {worst['auto']:.3f} s "
          f"(ratio {worst['never'] / worst['auto']:.1f}); share of ticks over dt: never {late['never']:.1%}, "
          f"auto {late['auto']:.1%}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
