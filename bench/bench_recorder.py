"""Recorder throughput: how many raw messages per second one recorder process keeps up with.

    python bench/bench_recorder.py [--count 20000] [--type clock|odometry|path]

Publishes a burst as fast as possible (publisher depth = burst, so nothing is dropped on the
sending side), then reports how long the recorder needed to write all of them. Our nominal
load is ~1.1 kHz (1 kHz /clock in accelerated runs + 50 Hz state + 10 Hz topics).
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


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=20000)
    ap.add_argument("--type", choices=("clock", "odometry", "path"), default="clock")
    args = ap.parse_args()
    out = Path(tempfile.mkdtemp()) / "bench.mcap"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    pub_node = rclpy.create_node("bench_pub", context=ctx)
    msg = make(args.type, 0)
    pub = pub_node.create_publisher(type(msg), "/bench", QoSProfile(depth=args.count))
    rec = Recorder(context=ctx, output=str(out), topics=["/bench"],
                   parameter_overrides=[Parameter("queue_depth", value=args.count)])
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(rec)
    thread = threading.Thread(target=ex.spin, daemon=True)
    thread.start()
    while pub.get_subscription_count() == 0:
        time.sleep(0.01)
    msgs = [make(args.type, i) for i in range(args.count)]
    t0 = time.perf_counter()
    for m in msgs:
        pub.publish(m)
    t_pub = time.perf_counter() - t0
    while rec.counts()["/bench"] < args.count and time.perf_counter() - t0 < 120:
        time.sleep(0.005)
    t_rec = time.perf_counter() - t0
    n = rec.counts()["/bench"]
    ex.shutdown()
    thread.join()
    rec.close()
    print(f"{args.type}: published {args.count} in {t_pub:.2f} s; recorded {n} after "
          f"{t_rec:.2f} s -> {n / t_rec:.0f} msg/s; file {out.stat().st_size / 1e6:.2f} MB")
    rec.destroy_node()
    pub_node.destroy_node()
    rclpy.shutdown(context=ctx)


if __name__ == "__main__":
    main()
