"""Player timing: how closely replayed messages keep the bag's intervals, and the /clock rate.

    python bench/bench_player.py [--count 200] [--rate 1.0] [--clock-hz 200] [--markdown docs/performance.md]

The sharp timing numbers live here (test_bag_player.py only checks margins that hold on a loaded
2-core machine). Writes a bag of commands at irregular intervals (10-80 ms), plays it with the
player, and prints the interval error median / max (ms) and the achieved /clock rate as a fraction of
the requested one. Baseline in the same run: the same schedule published by a plain sleep loop.
--markdown FILE replaces the block bench_player of FILE with the table.
"""

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from statistics import median

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("ROS_DOMAIN_ID", "89")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from doc_table import write_markdown  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from tfnmpc_ros.bag import qos  # noqa: E402
from tfnmpc_ros.bag.player import BagPlayer  # noqa: E402
from tfnmpc_ros.bag.writer import BagWriter  # noqa: E402

GAPS_MS = [20, 35, 50, 10, 80]
T0 = 1_700_000_000_000_000_000


def errors_ms(received, gaps_ns, rate):
    got = [b - a for a, b in zip(received, received[1:])]
    return [abs(g - w / rate) * 1e-6 for g, w in zip(got, gaps_ns[1:])]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--rate", type=float, default=1.0)
    ap.add_argument("--clock-hz", type=float, default=200.0)
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_player block")
    args = ap.parse_args()
    path = Path(tempfile.mkdtemp()) / "bench_play.mcap"
    gaps = [GAPS_MS[i % len(GAPS_MS)] * 1_000_000 for i in range(args.count)]
    with BagWriter(path) as w:
        ch = w.add_topic("/bench_cmd", "std_msgs/msg/Float64MultiArray", [qos.default_profile()])
        t = T0
        for i, g in enumerate(gaps):
            t += g
            w.write(ch, serialize_message(Float64MultiArray(data=[float(i)])), t)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    listen = rclpy.create_node("bench_listen", context=ctx)
    got, clocks, base = [], [], []
    listen.create_subscription(Float64MultiArray, "/bench_cmd", lambda m, i: got.append(i["received_timestamp"]), 1000)
    listen.create_subscription(Float64MultiArray, "/bench_base", lambda m, i: base.append(i["received_timestamp"]),
                               1000)
    listen.create_subscription(Clock, "/clock", lambda m: clocks.append(time.monotonic()), 1000)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(listen)
    threading.Thread(target=ex.spin, daemon=True).start()

    # Baseline: a plain sleep loop with the same schedule.
    node = rclpy.create_node("bench_base_pub", context=ctx)
    pub = node.create_publisher(Float64MultiArray, "/bench_base", 1000)
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    start, due = time.monotonic(), 0.0
    for i, g in enumerate(gaps):
        due += g * 1e-9 / args.rate
        time.sleep(max(0.0, start + due - time.monotonic()))
        pub.publish(Float64MultiArray(data=[float(i)]))
    time.sleep(0.5)

    player = BagPlayer(rclpy.create_node("bench_player", context=ctx), path, rate=args.rate,
                       clock_hz=args.clock_hz)
    while player.publishers["/bench_cmd"].get_subscription_count() == 0:
        time.sleep(0.01)
    t_play = time.monotonic()
    player.play()
    wall = time.monotonic() - t_play
    time.sleep(0.5)
    ex.shutdown()
    lines = ["| publisher | received | interval error median (ms) | max (ms) | median ÷ baseline's |",
             "|---|---|---|---|---|"]
    base_median = None
    for name, rx in (("plain sleep loop (baseline)", base), ("player", got)):
        e = errors_ms(rx, gaps, args.rate)
        base_median = base_median or median(e)
        print(f"{name}: {len(rx)}/{args.count} received, interval error median {median(e):.3f} ms, "
              f"max {max(e):.3f} ms, median ratio to the baseline {median(e) / base_median:.2f}")
        lines.append(f"| {name} | {len(rx)}/{args.count} | {median(e):.3f} | {max(e):.3f} | "
                     f"{median(e) / base_median:.2f} |")
    lines += ["", f"Bag of {args.count} messages at 10–80 ms intervals played at rate {args.rate}."]
    if args.clock_hz:
        print(f"/clock: {len(clocks) / wall:.1f} Hz of the requested {args.clock_hz} Hz "
              f"({len(clocks) / wall / args.clock_hz:.2f})")
        lines[-1] += (f" /clock while playing: {len(clocks) / wall:.1f} Hz of the requested {args.clock_hz:.0f} Hz "
                      f"({len(clocks) / wall / args.clock_hz:.2f}).")
    table = "\n".join(lines)
    print(table)
    if args.markdown:
        write_markdown(args.markdown, {"bench_player": table})
    rclpy.shutdown(context=ctx)


if __name__ == "__main__":
    main()
