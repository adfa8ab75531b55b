"""Player: timing against the bag, rate factor, latching, remap/selection/offset/clock, CLI."""

import os
import subprocess
import sys
import threading
from pathlib import Path
from statistics import median

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_helpers import isolate_ros, wait_for
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray

from tfnmpc_ros.bag import qos
from tfnmpc_ros.bag.player import BagPlayer, parse_remaps, split_ros_args
from tfnmpc_ros.bag.writer import BagWriter

ROOT = Path(__file__).resolve().parents[1]
DOMAIN_ID = str(60 + (os.getpid() % 10) * 3 + 2)  # see test_bag_roundtrip.py
PREFIX = f"/bagplay{os.getpid()}"
COMMAND = PREFIX + "/tfnmpc/command"
TERRAIN = PREFIX + "/tfnmpc/terrain_model"
T0 = 1_700_000_000_000_000_000
GAPS_MS = [20, 35, 50, 10, 80]  # irregular on purpose
N = 40


@pytest.fixture(autouse=True)
def ros_env(tmp_path, monkeypatch):
    isolate_ros(monkeypatch, tmp_path, DOMAIN_ID)


@pytest.fixture()
def bag(tmp_path):
    """Commands at irregular intervals and one latched terrain model, written by BagWriter."""
    from rclpy.serialization import serialize_message

    path = tmp_path / "play.mcap"
    latched = dict(qos.default_profile(), durability="transient_local", depth=1)
    with BagWriter(path) as w:
        ter = w.add_topic(TERRAIN, "std_msgs/msg/Float64MultiArray", [latched])
        cmd = w.add_topic(COMMAND, "std_msgs/msg/Float64MultiArray", [qos.default_profile()])
        w.write(ter, serialize_message(Float64MultiArray(data=[7.0, 7.5])), T0)
        t = T0
        for i in range(N):
            t += GAPS_MS[i % len(GAPS_MS)] * 1_000_000
            w.write(cmd, serialize_message(Float64MultiArray(data=[float(i)])), t)
    return path


def bag_times():
    t, out = T0, []
    for i in range(N):
        t += GAPS_MS[i % len(GAPS_MS)] * 1_000_000
        out.append(t)
    return out


class Listener:
    """Subscriber node spun in its own thread; keeps (value, middleware receive time ns)."""

    def __init__(self, ctx, topics):
        self.node = rclpy.create_node("listener", context=ctx)
        self.got = {t: [] for t in topics}
        for topic, cls in topics.items():
            self.node.create_subscription(
                cls, topic, lambda m, info, t=topic: self.got[t].append(
                    (m, info["received_timestamp"])), 100)
        self.executor = SingleThreadedExecutor(context=ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self.executor.spin, daemon=True)
        self.thread.start()

    def close(self):
        self.executor.shutdown()
        self.thread.join(5)
        self.node.destroy_node()


def play(ctx, bag, name, wait_topics=(), **kwargs):
    node = rclpy.create_node(name, context=ctx)
    player = BagPlayer(node, bag, **kwargs)
    for topic in wait_topics:
        pub = player.publishers[topic]
        assert wait_for(lambda: pub.get_subscription_count() > 0), topic
    if player.clock_publisher is not None:
        assert wait_for(lambda: player.clock_publisher.get_subscription_count() > 0)
    return node, player, player.play()


def interval_errors_ms(received_ns, factor):
    got = [b - a for a, b in zip(received_ns, received_ns[1:])]
    times = bag_times()
    want = [(b - a) / factor for a, b in zip(times, times[1:])]
    return [abs(g - w) * 1e-6 for g, w in zip(got, want)]


def test_timing_rate_and_latched_late_subscriber(bag):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    listener = None
    nodes = []
    try:
        listener = Listener(ctx, {COMMAND: Float64MultiArray})
        results = {}
        for rate in (1.0, 2.0):
            listener.got[COMMAND].clear()
            node, player, published = play(ctx, bag, f"player_{int(rate)}", [COMMAND], rate=rate)
            nodes.append(node)
            assert published == {COMMAND: N, TERRAIN: 1}
            assert wait_for(lambda: len(listener.got[COMMAND]) == N)
            values = [m.data[0] for m, _ in listener.got[COMMAND]]
            assert values == [float(i) for i in range(N)]
            errors = interval_errors_ms([ns for _, ns in listener.got[COMMAND]], rate)
            results[rate] = (median(errors), max(errors))
            print(f"rate {rate}: interval error median {results[rate][0]:.3f} ms, "
                  f"max {results[rate][1]:.3f} ms")
        for rate, (med, worst) in results.items():
            # Margins for a loaded 2-core machine: no stall, timing of the right order. The sharp
            # numbers are measured by bench/bench_player.py.
            assert med < 10.0, (rate, med)
            assert worst < 150.0, (rate, worst)

        # The terrain model was published latched at the start; a subscriber that only now
        # appears must still get it from the (still alive) player.
        late = []
        listener.node.create_subscription(
            Float64MultiArray, TERRAIN, late.append,
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert wait_for(lambda: len(late) >= 1)
        assert list(late[0].data) == [7.0, 7.5]
    finally:
        if listener is not None:
            listener.close()
        for node in nodes:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_selection_remap_offset_and_clock(bag):
    replay = PREFIX + "/replay/command"
    clock = PREFIX + "/clock"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    listener = node = None
    try:
        listener = Listener(ctx, {replay: Float64MultiArray, clock: Clock})
        offset_s = 0.5
        node, player, published = play(
            ctx, bag, "player_remap", [COMMAND], rate=4.0, start_offset_s=offset_s,
            topics=[COMMAND], remap=parse_remaps([f"{COMMAND}:={replay}", f"/clock:={clock}"]),
            clock_hz=200.0)
        kept = [t for t in bag_times() if t >= T0 + offset_s * 1e9]
        assert published == {COMMAND: len(kept)} and TERRAIN not in player.publishers
        assert wait_for(lambda: len(listener.got[replay]) == len(kept))
        first = N - len(kept)
        assert [m.data[0] for m, _ in listener.got[replay]] == [float(i) for i in range(first, N)]
        assert wait_for(lambda: listener.got[clock] and _ns(listener.got[clock][-1]) == kept[-1])
        stamps = [_ns(item) for item in listener.got[clock]]
        assert stamps == sorted(stamps)
        # The clock runs, from the offset to the last message, in between too: bounded by what it proves
        # (order and coverage), not by its 200 Hz rate, which a loaded machine does not keep.
        assert T0 + offset_s * 1e9 <= stamps[0] < kept[-1]
        assert len({t for t in stamps if stamps[0] < t < kept[-1]}) >= 2
    finally:
        if listener is not None:
            listener.close()
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)
    with pytest.raises(ValueError):
        parse_remaps(["no-separator"])
    assert split_ros_args(["player", "b.mcap", "--remap", "/a:=/b", "--ros-args", "-r",
                           "__node:=p", "--", "--loop"]) == (
        ["b.mcap", "--remap", "/a:=/b", "--loop"], ["player", "--ros-args", "-r", "__node:=p"])


def test_loop_until_stopped(bag):
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    listener = node = thread = player = None
    try:
        listener = Listener(ctx, {COMMAND: Float64MultiArray})
        node = rclpy.create_node("player_loop", context=ctx)
        player = BagPlayer(node, bag, rate=8.0, loop=True, topics=[COMMAND])
        pub = player.publishers[COMMAND]
        assert wait_for(lambda: pub.get_subscription_count() > 0)
        thread = threading.Thread(target=player.play, daemon=True)
        thread.start()
        assert wait_for(lambda: len(listener.got[COMMAND]) >= N + 5)  # into the second pass
        player.stop()
        thread.join(5)
        assert not thread.is_alive()
        values = [m.data[0] for m, _ in listener.got[COMMAND]]
        assert values[:N + 5] == [float(i) for i in range(N)] + [0.0, 1.0, 2.0, 3.0, 4.0]
    finally:
        if player is not None:
            player.stop()
        if thread is not None:
            thread.join(5)
        if listener is not None:
            listener.close()
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)


def _ns(item):
    msg, _ = item
    return msg.clock.sec * 1_000_000_000 + msg.clock.nanosec


def test_command_line_player(bag):
    target = PREFIX + "/cli/command"
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    listener = proc = None
    try:
        listener = Listener(ctx, {target: Float64MultiArray})
        proc = subprocess.Popen(
            [sys.executable, "-m", "tfnmpc_ros.bag.player", str(bag), "--rate", "4",
             "--topics", COMMAND, "--remap", f"{COMMAND}:={target}",
             "--wait-for-subscribers", "10"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        out, _ = proc.communicate(timeout=60)
        assert proc.returncode == 0, out
        assert f"{COMMAND}: {N}" in out
        assert wait_for(lambda: len(listener.got[target]) == N)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=10)
        if listener is not None:
            listener.close()
        rclpy.shutdown(context=ctx)
