"""Replay an .mcap bag onto live topics with its original timing.

Command line (also `python -m tfnmpc_ros.bag.player`)::

    player BAG [--rate R] [--start-offset S] [--loop] [--topics T ...] [--remap OLD:=NEW ...]
               [--clock [HZ]] [--wait-for-subscribers SEC] [--keep-alive] [--ros-args ...]

  --rate R                 playback speed factor (2.0 = twice as fast), default 1.0
  --start-offset S         skip the first S seconds of the bag
  --loop                   start over at the end, until stopped
  --topics T ...           replay only these (recorded) topics
  --remap OLD:=NEW         publish recorded topic OLD on NEW (repeatable)
  --clock [HZ]             publish /clock from the bag's log_time at HZ (default 100); a recorded
                           /clock is then not replayed
  --wait-for-subscribers SEC  before starting, wait up to SEC for every publisher to match a
                           subscriber (volatile messages sent before a match are lost)
  --keep-alive             stay up after the end (so latched topics keep serving late joiners)

Messages are published as the recorded serialized bytes (no decoding), on publishers created
with the recorded QoS from the channels' `offered_qos_profiles`, so latched (transient_local)
topics replay latched. Messages are scheduled on log_time, as `ros2 bag play` does. SIGINT and
SIGTERM stop playback. For offline tools, `read_bag` (re-exported from reader.py) yields
`(topic, msg_type, log_time_ns, data)` in time order without any ROS dependency.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Iterable, Mapping, Optional

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..nodes.common import bounded_teardown
from . import qos as qos_mod
from .reader import BagInfo, BagMessage, bag_info, read_bag
from .recorder import import_message_type

__all__ = ["BagPlayer", "BagMessage", "read_bag", "bag_info", "parse_remaps", "main"]

CLOCK_TOPIC = "/clock"


def parse_remaps(items: Iterable[str]) -> dict[str, str]:
    """['/a:=/b', ...] -> {'/a': '/b'}."""
    out = {}
    for item in items:
        old, sep, new = item.partition(":=")
        if not sep or not old or not new:
            raise ValueError(f"remap must look like OLD:=NEW, got {item!r}")
        out[old] = new
    return out


class BagPlayer:
    """Publishes a bag through `node`'s publishers; play() blocks (run it in a thread)."""

    def __init__(self, node: Node, path, *, rate: float = 1.0, start_offset_s: float = 0.0,
                 loop: bool = False, topics: Optional[Iterable[str]] = None,
                 remap: Optional[Mapping[str, str]] = None, clock_hz: float = 0.0):
        if not rate > 0:
            raise ValueError("rate must be > 0")
        if start_offset_s < 0:
            raise ValueError("start offset must be >= 0")
        self.node = node
        self.path = Path(path)
        self.rate = float(rate)
        self.loop = loop
        self.clock_hz = float(clock_hz or 0.0)
        self.info: BagInfo = bag_info(self.path)
        self.start_ns = self.info.start_ns + int(round(start_offset_s * 1e9))
        remap = dict(remap or {})
        log = node.get_logger()
        selected = list(self.info.topics) if topics is None else list(topics)
        for topic in selected:
            if topic not in self.info.topics:
                log.warning(f"{topic} is not in {self.path.name}")
        if self.clock_hz > 0 and CLOCK_TOPIC in selected:
            log.info("publishing /clock from the bag time; the recorded /clock is not replayed")
            selected.remove(CLOCK_TOPIC)
        self.publishers = {}  # recorded topic -> publisher (on the remapped name)
        for topic in selected:
            info = self.info.topics.get(topic)
            if info is None:
                continue
            try:
                cls = import_message_type(info.msg_type)
            except (ImportError, AttributeError, ValueError) as exc:
                log.error(f"cannot replay {topic} ({info.msg_type}): {exc}")
                continue
            offer = qos_mod.offer_for_replay(info.offered_qos_profiles)
            self.publishers[topic] = node.create_publisher(
                cls, remap.get(topic, topic), qos_mod.to_rclpy_qos(offer))
        self.clock_publisher = None
        if self.clock_hz > 0:
            from rosgraph_msgs.msg import Clock

            self._clock_cls = Clock
            self.clock_publisher = node.create_publisher(
                Clock, remap.get(CLOCK_TOPIC, CLOCK_TOPIC), 10)
        self.published: dict[str, int] = {t: 0 for t in self.publishers}
        self._stop = threading.Event()

    def wait_for_subscribers(self, timeout_s: float) -> bool:
        """Block until every publisher has a subscriber (True) or timeout_s passes (False)."""
        deadline = time.monotonic() + timeout_s
        pubs = list(self.publishers.values()) + ([self.clock_publisher]
                                                 if self.clock_publisher else [])
        while not all(p.get_subscription_count() > 0 for p in pubs):
            if time.monotonic() >= deadline or self._stop.wait(0.01):
                return False
        return True

    def stop(self) -> None:
        self._stop.set()

    @property
    def stopped(self) -> bool:
        return self._stop.is_set()

    def _sleep_until(self, wall: float) -> bool:
        remaining = wall - time.monotonic()
        if remaining > 0:
            return not self._stop.wait(remaining)
        return not self._stop.is_set()

    def _publish_clock(self, bag_ns: int) -> None:
        msg = self._clock_cls()
        msg.clock.sec, msg.clock.nanosec = divmod(int(bag_ns), 1_000_000_000)
        self.clock_publisher.publish(msg)

    def play(self) -> dict[str, int]:
        """Play once (or until stop() with loop); returns messages published per topic."""
        while not self._stop.is_set():
            if self._play_once() == 0 or not self.loop:  # an empty selection must not spin
                break
        self._drain()
        return dict(self.published)

    def _play_once(self) -> int:
        """One pass over the bag; returns how many messages it published."""
        topics = list(self.publishers)
        if not topics:
            return 0
        count = 0
        t0 = time.monotonic()
        scale = 1e-9 / self.rate  # bag ns -> wall seconds
        clock_period = 1.0 / self.clock_hz if self.clock_publisher else None
        next_clock = t0
        end_ns = None
        for msg in read_bag(self.path, topics=topics, start_ns=self.start_ns):
            target = t0 + (msg.log_time_ns - self.start_ns) * scale
            while clock_period is not None and next_clock <= target:
                if not self._sleep_until(next_clock):
                    return count
                self._publish_clock(self.start_ns + (next_clock - t0) * self.rate * 1e9)
                next_clock += clock_period
            if not self._sleep_until(target):
                return count
            self.publishers[msg.topic].publish(msg.data)
            self.published[msg.topic] += 1
            count += 1
            end_ns = msg.log_time_ns
        if self.clock_publisher is not None and end_ns is not None:
            self._publish_clock(end_ns)  # leave the clock at the bag's last instant
        return count

    def _drain(self) -> None:
        """Give reliable publishers a moment to deliver the tail before anyone destroys them."""
        for pub in self.publishers.values():
            try:
                pub.wait_for_all_acked(Duration(seconds=1))
            except Exception:  # not supported by every rmw; delivery is best effort then
                pass


def split_ros_args(argv: list) -> tuple[list, list]:
    """argv -> (our arguments, argv for rclpy). Our OLD:=NEW values must not reach rcl, which
    would take them for (deprecated) global remap rules, so everything outside the
    `--ros-args ... [--]` sections is ours."""
    ours, ros = [], [argv[0]] if argv else []
    in_ros = False
    for arg in argv[1:]:
        if arg == "--ros-args":
            in_ros = True
            ros.append(arg)
        elif in_ros and arg == "--":
            in_ros = False
        elif in_ros:
            ros.append(arg)
        else:
            ours.append(arg)
    return ours, ros


def main(args: Optional[list] = None) -> int:
    """Entry point; `args` is a full argv (program name first), default sys.argv."""
    argv = list(sys.argv if args is None else args)
    parser = argparse.ArgumentParser(prog="player", description="Replay an MCAP bag.")
    parser.add_argument("bag", help=".mcap file")
    parser.add_argument("-r", "--rate", type=float, default=1.0)
    parser.add_argument("-s", "--start-offset", type=float, default=0.0, metavar="S")
    parser.add_argument("-l", "--loop", action="store_true")
    parser.add_argument("--topics", nargs="+", metavar="T")
    parser.add_argument("--remap", action="append", default=[], metavar="OLD:=NEW")
    parser.add_argument("--clock", nargs="?", type=float, const=100.0, default=0.0, metavar="HZ")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="SEC")
    parser.add_argument("--keep-alive", action="store_true")
    ours, ros_argv = split_ros_args(argv)
    opts = parser.parse_args(ours)
    try:
        remaps = parse_remaps(opts.remap)
    except ValueError as exc:
        parser.error(str(exc))
    if not Path(opts.bag).is_file():
        parser.error(f"no such bag: {opts.bag}")

    rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    node = Node("player")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    result: dict = {}
    try:
        player = BagPlayer(node, opts.bag, rate=opts.rate, start_offset_s=opts.start_offset,
                           loop=opts.loop, topics=opts.topics, remap=remaps,
                           clock_hz=opts.clock)

        def run():
            if opts.wait_for_subscribers > 0 and not player.wait_for_subscribers(
                    opts.wait_for_subscribers):
                node.get_logger().warning("not every topic has a subscriber; playing anyway")
            result.update(player.play())
            if not opts.keep_alive:
                stop.set()

        worker = threading.Thread(target=run, name="bag-player", daemon=True)
        worker.start()
        # The main thread spins (discovery, parameters) and is where signals land.
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        player.stop()
        worker.join(timeout=5.0)
        total = sum(result.values())
        node.get_logger().info(f"published {total} messages from {opts.bag}")
        for topic, count in sorted(result.items()):
            print(f"  {topic}: {count}", flush=True)
    finally:
        bounded_teardown(executor, node, 0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
