"""Recorder in-process at our rates; the bag read back by rosbags and mcap_ros2 decodes equal.

Publishers run at the system's nominal rates (50 Hz state, 10 Hz commands/paths/diagnostics,
1 kHz /clock as in accelerated runs) and every message sent must be in the bag.
"""

import array
import dataclasses
import math
import os
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry, Path
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, QoSProfile
from ros_helpers import isolate_ros, wait_for
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension

from tfnmpc_ros.bag.recorder import DEFAULT_TOPICS, Recorder
from tfnmpc_ros.bag.schema import message_definition, type_hash

# Other runs of this suite may share the machine: spread domains over 60-89 by pid (one per
# module: +0 here, +1 signals, +2 player) and put our topics under a per-process prefix so that a
# concurrent run in the same domain cannot add messages to ours.
DOMAIN_ID = str(60 + (os.getpid() % 10) * 3)
PREFIX = f"/bagtest{os.getpid()}"
DURATION_S = 3.0
PERIODS = {  # seconds between messages
    "/tfnmpc/state": 0.02, "/tfnmpc/command": 0.1, "/tfnmpc/thrust": 0.1,
    "/tfnmpc/predicted_path": 0.1, "/tfnmpc/reference_path": 0.1, "/diagnostics": 0.1,
    "/clock": 0.001,
}
LATCHED = "/tfnmpc/terrain_model"


@pytest.fixture(autouse=True)
def ros_env(tmp_path, monkeypatch):
    isolate_ros(monkeypatch, tmp_path, DOMAIN_ID)


def stamp(msg_header, i):
    msg_header.stamp.sec, msg_header.stamp.nanosec = 1000 + i // 50, (i % 50) * 20_000_000
    msg_header.frame_id = "map"


def make_message(topic, i):
    """A message of the topic's type whose every field depends on i."""
    if topic == "/tfnmpc/state":
        m = Odometry()
        stamp(m.header, i)
        m.child_frame_id = "base_link"
        p = m.pose.pose
        p.position.x, p.position.y, p.position.z = 25.0 * i * 0.02, -3.5 + i, 120.0 + math.sin(i)
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = 0.0, 0.1, 0.0, 0.995
        m.pose.covariance = np.arange(36, dtype=float) * 0.01 + i
        m.twist.twist.linear.x, m.twist.twist.angular.z = 25.0 + 0.001 * i, -0.02 * i
        m.twist.covariance = np.full(36, 1e-3 * i)
        return m
    if topic == "/clock":
        m = Clock()
        m.clock.sec, m.clock.nanosec = i // 1000, (i % 1000) * 1_000_000
        return m
    if topic == "/diagnostics":
        m = DiagnosticArray()
        stamp(m.header, i)
        m.status = [DiagnosticStatus(
            level=bytes([i % 3]), name="tfnmpc/guidance", message=f"solve {i}",
            hardware_id="sim", values=[KeyValue(key="solve_ms", value=f"{3.5 + i:.2f}"),
                                       KeyValue(key="status", value="Solve_Succeeded")])]
        return m
    if topic in ("/tfnmpc/predicted_path", "/tfnmpc/reference_path"):
        m = Path()
        stamp(m.header, i)
        for k in range(20):
            pose = PoseStamped()
            stamp(pose.header, i + k)
            pose.pose.position.x, pose.pose.position.z = 50.0 * k + i, 100.0 + k
            pose.pose.orientation.w = 1.0
            m.poses.append(pose)
        return m
    if topic in ("/tfnmpc/command", "/tfnmpc/thrust"):
        m = WrenchStamped()
        stamp(m.header, i)
        m.wrench.force.x, m.wrench.force.z = 0.5 * i - 3.0, -0.25 * i + 1.0
        m.wrench.torque.y = 1e-3 * i
        return m
    m = Float64MultiArray()  # terrain model
    n = 4 if topic != LATCHED else 12
    m.layout.dim = [MultiArrayDimension(label="step", size=n // 2, stride=n),
                    MultiArrayDimension(label="input", size=2, stride=2)]
    m.layout.data_offset = i % 7
    m.data = [0.5 * i + k for k in range(n)]
    return m


def norm(x):
    """rclpy, rosbags and mcap_ros2 message objects -> plain nested values."""
    if hasattr(x, "get_fields_and_field_types"):
        return {k: norm(getattr(x, k)) for k in x.get_fields_and_field_types()}
    if dataclasses.is_dataclass(x):
        return {f.name: norm(getattr(x, f.name)) for f in dataclasses.fields(x)
                if not f.name.startswith("__") and not f.name.isupper()}  # constants
    if hasattr(x, "__slots__") and not isinstance(x, (str, bytes)):
        return {k: norm(getattr(x, k)) for k in x.__slots__}
    if isinstance(x, (bytes, bytearray)):
        return list(x) if len(x) != 1 else x[0]  # rclpy byte fields are bytes of length 1
    if isinstance(x, (list, tuple, array.array, np.ndarray)):
        return [norm(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    return x


def publish_at_rates(publishers, sent, duration_s):
    """Single thread, absolute schedule (no drift): round(duration/period) messages per topic."""
    start = time.monotonic()
    total = {topic: round(duration_s / period) for topic, period in PERIODS.items()}
    index = {topic: 0 for topic in PERIODS}
    while True:
        pending = [t for t in PERIODS if index[t] < total[t]]
        if not pending:
            return
        topic = min(pending, key=lambda t: index[t] * PERIODS[t])
        delay = start + index[topic] * PERIODS[topic] - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        msg = make_message(topic, index[topic])
        publishers[topic].publish(msg)
        sent[topic].append(msg)
        index[topic] += 1


def _record_our_topics(tmp_path, bag):
    """Publish every topic at its rate (and the latched one before the recorder exists) into `bag`;
    returns (messages sent per topic, the counts the recorder closed with)."""
    classes = {"/tfnmpc/state": Odometry, "/clock": Clock, "/diagnostics": DiagnosticArray,
               "/tfnmpc/predicted_path": Path, "/tfnmpc/reference_path": Path,
               "/tfnmpc/command": WrenchStamped, "/tfnmpc/thrust": WrenchStamped}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    executor = thread = recorder = node = None
    try:
        node = rclpy.create_node("roundtrip_pub", context=ctx)
        publishers = {t: node.create_publisher(classes.get(t, Float64MultiArray), PREFIX + t, 10)
                      for t in PERIODS}
        publishers[LATCHED] = node.create_publisher(
            Float64MultiArray, PREFIX + LATCHED,
            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        sent = {t: [] for t in publishers}
        # Latched before the recorder exists: it must still get it (transient_local request).
        terrain = make_message(LATCHED, 3)
        publishers[LATCHED].publish(terrain)
        sent[LATCHED].append(terrain)

        defaults = Recorder("defaults", context=ctx, output=str(tmp_path / "folder"))
        assert defaults.topic_names == list(DEFAULT_TOPICS)
        assert defaults.output_path.parent == tmp_path / "folder"
        assert defaults.output_path.name.startswith("tfnmpc_")
        assert defaults.close() == {t: 0 for t in DEFAULT_TOPICS}
        defaults.destroy_node()
        recorder = Recorder(context=ctx, output=str(bag), topics=[PREFIX + t for t in publishers])
        executor = SingleThreadedExecutor(context=ctx)
        executor.add_node(recorder)
        thread = threading.Thread(target=executor.spin, daemon=True)
        thread.start()
        for topic, pub in publishers.items():
            assert wait_for(lambda: pub.get_subscription_count() > 0), topic

        publish_at_rates(publishers, sent, DURATION_S)
        expected = {t: len(v) for t, v in sent.items()}
        assert expected["/clock"] == 3000 and expected["/tfnmpc/state"] == 150
        for pub in publishers.values():
            pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
        expected_bag = {PREFIX + t: n for t, n in expected.items()}
        assert wait_for(lambda: recorder.counts() == expected_bag), recorder.counts()
        executor.shutdown()
        thread.join(5)
        counts = recorder.close()
    finally:
        if executor is not None:
            executor.shutdown()
        if recorder is not None:
            recorder.close()
            recorder.destroy_node()
        if node is not None:
            node.destroy_node()
        rclpy.shutdown(context=ctx)
    assert counts == expected_bag  # 0 lost on loopback
    return sent, expected


def _read_with_rosbags(bag, want, types) -> None:
    """rosbags: an independent pure-Python reader, decoding with the schemas in the file."""
    from rosbags.highlevel import AnyReader

    got = {t: [] for t in want}
    with AnyReader([bag]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert set(conns) == set(want)
        for topic, conn in conns.items():
            assert conn.msgtype == types[topic]
            assert conn.ext.serialization_format == "cdr"
            durability = conn.ext.offered_qos_profiles[0].durability.name
            assert durability == ("TRANSIENT_LOCAL" if topic == PREFIX + LATCHED else "VOLATILE")
        for conn, _, raw in reader.messages():
            got[conn.topic].append(norm(reader.deserialize(raw, conn.msgtype)))
    for topic in want:
        assert got[topic] == want[topic], topic


def _read_with_mcap_ros2(bag, want) -> None:
    """mcap_ros2 decoding (dynamic decoders generated from the same schema text)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    got = {t: [] for t in want}
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            got[channel.topic].append(norm(decoded))
            assert message.publish_time <= message.log_time
    for topic in want:
        assert got[topic] == want[topic], topic


def _check_layout(bag, types, expected) -> None:
    """The layout details readers rely on."""
    from mcap.reader import make_reader

    with open(bag, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "ros2"
    for channel in summary.channels.values():
        assert channel.message_encoding == "cdr"
        assert channel.metadata["topic_type_hash"] == type_hash(types[channel.topic])
    for schema in summary.schemas.values():
        assert schema.encoding == "ros2msg"
        assert schema.data.decode() == message_definition(schema.name).text
    assert summary.statistics.message_count == sum(expected.values())
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    span = (summary.statistics.message_end_time - summary.statistics.message_start_time) * 1e-9
    assert len(summary.chunk_indexes) >= span / 1.0  # at least one chunk per second of data
    for chunk in summary.chunk_indexes:
        assert (chunk.message_end_time - chunk.message_start_time) * 1e-9 <= 1.0


def test_record_all_our_topics_and_read_back_with_independent_readers(tmp_path):
    bag = tmp_path / "run.mcap"
    sent, expected = _record_our_topics(tmp_path, bag)
    want = {PREFIX + t: [norm(m) for m in msgs] for t, msgs in sent.items()}
    types = {PREFIX + t: ty for t, ty in DEFAULT_TOPICS.items()}

    _read_with_rosbags(bag, want, types)
    _read_with_mcap_ros2(bag, want)
    _check_layout(bag, types, expected)
