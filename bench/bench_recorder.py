"""Recorder throughput: how many raw messages per second one recorder keeps up with.

    python bench/bench_recorder.py [--count 20000] [--types clock,odometry,path] [--markdown docs/performance.md]

For each message type, publishes a burst as fast as possible (publisher depth = burst, so nothing is
dropped on the sending side) first to a plain counting raw subscription (the baseline, same run),
then to the recorder, and reports both rates and their ratio. The mission's own load is about 140
messages per second of flight (50 Hz state and /clock, 10 Hz command, thrust, predicted path and the
guidance diagnostics: the default mission records about 15 400 messages in 108.8 s of flight).
--markdown FILE replaces the block bench_recorder of FILE with the table.
"""

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("ROS_DOMAIN_ID", "88")
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

import rclpy  # noqa: E402
from doc_table import write_markdown  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402

from tfnmpc_ros.bag.recorder import Recorder  # noqa: E402

NOMINAL_HZ = 140.0  # the mission's messages per second of flight (docstring)
WARM_UP = 10        # messages sent and received before the timed burst


def make(kind, i):
    if kind == "clock":
        from rosgraph_msgs.msg import Clock
        m = Clock()
        m.clock.sec = i
        return m
    if kind == "odometry":
        from nav_msgs.msg import Odometry
        m = Odometry()
        m.header.stamp.sec = i
        return m
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    m = PathMsg()
    m.poses = [PoseStamped() for _ in range(50)]
    return m


def burst(pub, msgs, received) -> tuple[float, float, int]:
    """Publish `msgs` back to back; (publish time, time until `received()` has them all, how many arrived).

    A few warm-up messages go first and must all arrive before the clock starts: the publisher seeing
    a subscription does not mean the subscriber has matched the publisher yet, and messages sent in
    between reach it only through slow reliable repair, which would measure discovery, not throughput.
    """
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    warm, n0 = msgs[:WARM_UP], received()
    t0 = time.perf_counter()
    for m in warm:
        pub.publish(m)
    while received() < n0 + len(warm) and time.perf_counter() - t0 < 60:
        time.sleep(0.005)
    n1 = received()
    t0 = time.perf_counter()
    for m in msgs:
        pub.publish(m)
    t_pub = time.perf_counter() - t0
    while received() - n1 < len(msgs) and time.perf_counter() - t0 < 120:
        time.sleep(0.005)
    return t_pub, time.perf_counter() - t0, received() - n1


def bench_type(ctx, kind: str, count: int) -> dict:
    out = Path(tempfile.mkdtemp()) / f"bench_{kind}.mcap"
    pub_node = rclpy.create_node(f"bench_pub_{kind}", context=ctx)
    msgs = [make(kind, i) for i in range(count)]
    cls = type(msgs[0])
    qos = QoSProfile(depth=count)

    # Baseline, same run: a plain rclpy raw subscription, one callback per message, that only counts.
    base_node = rclpy.create_node(f"bench_baseline_{kind}", context=ctx)
    got = [0]
    base_node.create_subscription(cls, f"/bench_base_{kind}", lambda _b: got.__setitem__(0, got[0] + 1), qos,
                                  raw=True)
    base_pub = pub_node.create_publisher(cls, f"/bench_base_{kind}", qos)
    rec = Recorder(context=ctx, output=str(out), topics=[f"/bench_{kind}"],
                   parameter_overrides=[Parameter("queue_depth", value=count)])
    pub = pub_node.create_publisher(cls, f"/bench_{kind}", qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(base_node)
    ex.add_node(rec)
    thread = threading.Thread(target=ex.spin, daemon=True)
    thread.start()
    _, t_base, n_base = burst(base_pub, msgs, lambda: got[0])
    t_pub, t_rec, n = burst(pub, msgs, lambda: rec.counts().get(f"/bench_{kind}", 0))
    ex.shutdown()
    thread.join()
    rec.close()
    r = {"type": kind, "count": count, "baseline_received": n_base, "baseline_rate": n_base / t_base,
         "recorded": n, "recorder_rate": n / t_rec, "publish_s": t_pub, "file_mb": out.stat().st_size / 1e6}
    print(f"{kind}: baseline (plain raw subscription, counting only): {n_base} in {t_base:.2f} s -> "
          f"{r['baseline_rate']:.0f} msg/s")
    print(f"{kind}: recorder: published {count} in {t_pub:.2f} s; recorded {n} after {t_rec:.2f} s -> "
          f"{r['recorder_rate']:.0f} msg/s; file {r['file_mb']:.2f} MB")
    print(f"{kind}: ratio recorder/baseline throughput: {r['recorder_rate'] / r['baseline_rate']:.2f}; "
          f"headroom over the mission's ~{NOMINAL_HZ:.0f} msg/s: {r['recorder_rate'] / NOMINAL_HZ:.0f}x")
    rec.destroy_node()
    base_node.destroy_node()
    pub_node.destroy_node()
    return r


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--types", default="clock,odometry,path", help="message types (clock, odometry, path)")
    ap.add_argument("--markdown", metavar="FILE", help="write the table into FILE's bench_recorder block")
    args = ap.parse_args()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    results = [bench_type(ctx, kind, args.count) for kind in args.types.split(",") if kind]
    rclpy.shutdown(context=ctx)
    lines = ["| message type | burst | baseline msg/s (counting subscription) | recorder msg/s | "
             "recorded (of the burst) | "
             "recorder ÷ baseline | × the mission's load |", "|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['type']} | {r['count']} | {r['baseline_rate']:.0f} | {r['recorder_rate']:.0f} | "
                     f"{r['recorded']} | {r['recorder_rate'] / r['baseline_rate']:.2f} | "
                     f"{r['recorder_rate'] / NOMINAL_HZ:.0f} |")
    table = "\n".join(lines)
    print(table)
    if args.markdown:
        write_markdown(args.markdown, {"bench_recorder": table})


if __name__ == "__main__":
    main()
