"""Recorder throughput: how many raw messages per second one recorder process keeps up with.

    python bench/bench_recorder.py [--count 20000] [--type clock|odometry|path]

Publishes a burst as fast as possible (publisher depth = burst, so nothing is dropped on the sending
side) first to a plain counting raw subscription (the baseline, same run), then to the recorder, and
reports both rates and their ratio. Our nominal load is ~1.1 kHz (1 kHz /clock in accelerated runs +
50 Hz state + 10 Hz topics).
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
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402

from tfnmpc_ros.bag.recorder import Recorder  # noqa: E402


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


def burst(pub, msgs, received) -> tuple[float, float]:
    """Publish `msgs` back to back; (publish time, time until `received()` has them all)."""
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    t0 = time.perf_counter()
    for m in msgs:
        pub.publish(m)
    t_pub = time.perf_counter() - t0
    while received() < len(msgs) and time.perf_counter() - t0 < 120:
        time.sleep(0.005)
    return t_pub, time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--type", choices=("clock", "odometry", "path"), default="clock")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp()) / "bench.mcap"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    pub_node = rclpy.create_node("bench_pub", context=ctx)
    msgs = [make(args.type, i) for i in range(args.count)]
    cls = type(msgs[0])
    qos = QoSProfile(depth=args.count)

    # Baseline, same run: a plain rclpy raw subscription, one callback per message, that only counts.
    base_node = rclpy.create_node("bench_baseline", context=ctx)
    got = [0]
    base_node.create_subscription(cls, "/bench_base", lambda _b: got.__setitem__(0, got[0] + 1), qos,
                                  raw=True)
    base_pub = pub_node.create_publisher(cls, "/bench_base", qos)
    rec = Recorder(context=ctx, output=str(out), topics=["/bench"],
                   parameter_overrides=[Parameter("queue_depth", value=args.count)])
    pub = pub_node.create_publisher(cls, "/bench", qos)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(base_node)
    ex.add_node(rec)
    thread = threading.Thread(target=ex.spin, daemon=True)
    thread.start()
    _, t_base = burst(base_pub, msgs, lambda: got[0])
    t_pub, t_rec = burst(pub, msgs, lambda: rec.counts().get("/bench", 0))
    n = rec.counts()["/bench"]
    ex.shutdown()
    thread.join()
    rec.close()
    print(f"{args.type}: baseline (plain raw subscription, counting only): {got[0]} in {t_base:.2f} s -> "
          f"{got[0] / t_base:.0f} msg/s")
    print(f"{args.type}: recorder: published {args.count} in {t_pub:.2f} s; recorded {n} after "
          f"{t_rec:.2f} s -> {n / t_rec:.0f} msg/s; file {out.stat().st_size / 1e6:.2f} MB")
    print(f"ratio recorder/baseline throughput: {(n / t_rec) / (got[0] / t_base):.2f}; "
          f"headroom over the nominal ~1.1 kHz load: {n / t_rec / 1100:.0f}x")
    rec.destroy_node()
    base_node.destroy_node()
    pub_node.destroy_node()
    rclpy.shutdown(context=ctx)


if __name__ == "__main__":
    main()
