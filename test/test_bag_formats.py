"""Bag file format pieces without ROS: schema text, QoS YAML, writer, reader, recovery."""

import os
import shutil
import struct
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from tfnmpc_ros.bag import qos
from tfnmpc_ros.bag.reader import bag_info, has_summary, read_bag
from tfnmpc_ros.bag.recover import main as recover_main
from tfnmpc_ros.bag.recover import recover
from tfnmpc_ros.bag.schema import (
    SEPARATOR,
    dependency_names,
    message_definition,
    msg_dependencies,
    schema_name,
    type_hash,
)
from tfnmpc_ros.bag.writer import BagWriter

OUR_TYPES = ["nav_msgs/msg/Odometry", "std_msgs/msg/Float64MultiArray", "nav_msgs/msg/Path",
             "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock"]


def cdr_float64_array(values, encapsulation=b"\x00\x01\x00\x00"):
    """Serialized std_msgs/Float64MultiArray with an empty layout (little-endian CDR)."""
    body = struct.pack("<II", 0, 0)  # layout.dim length 0, data_offset 0
    body += struct.pack("<I", len(values)) + b"\x00" * 4  # sequence length, pad to 8
    body += struct.pack(f"<{len(values)}d", *values)
    return encapsulation + body


def test_odometry_definition_lists_every_dependency_once_in_rosbag2_order():
    d = message_definition("nav_msgs/msg/Odometry")
    assert (d.name, d.encoding) == ("nav_msgs/msg/Odometry", "ros2msg")
    assert list(dependency_names(d)) == [
        "geometry_msgs/PoseWithCovariance", "geometry_msgs/Pose", "geometry_msgs/Point",
        "geometry_msgs/Quaternion", "geometry_msgs/TwistWithCovariance", "geometry_msgs/Twist",
        "geometry_msgs/Vector3", "std_msgs/Header", "builtin_interfaces/Time"]
    root = (Path(os.environ.get("VIRTUAL_ENV", "/nonexistent")) / "share/nav_msgs/msg")
    text = d.text
    assert text.startswith("# This represents an estimate of a position and velocity")
    # Each block: separator line, MSG line, then the file's text verbatim (comments included).
    assert f"\n{SEPARATOR}\nMSG: std_msgs/Header\n" in text
    assert "float64[36] covariance" in text
    if root.is_dir():
        assert text.startswith((root / "Odometry.msg").read_text())


def test_relative_names_constants_bounds_and_comments():
    text = ("# comment Foo bar\nbyte OK=0\nstring<=10 name  # bounded\nKeyValue[] values\n"
            "geometry_msgs/Point[<=3] pts\nHeader header\nfloat64[36] c\nint32 X = 5\n")
    assert msg_dependencies(text, "diagnostic_msgs") == [
        "diagnostic_msgs/KeyValue", "geometry_msgs/Point", "std_msgs/Header"]
    d = message_definition("diagnostic_msgs/msg/DiagnosticArray")
    assert list(dependency_names(d)) == ["diagnostic_msgs/DiagnosticStatus",
                                         "diagnostic_msgs/KeyValue", "std_msgs/Header",
                                         "builtin_interfaces/Time"]
    assert "byte WARN=1" in d.text


@pytest.mark.parametrize("type_name", OUR_TYPES)
def test_definitions_parse_in_independent_readers(type_name):
    from mcap_ros2._dynamic import generate_dynamic
    from rosbags.typesys import get_types_from_msg

    d = message_definition(type_name)
    types = get_types_from_msg(d.text, type_name)
    assert type_name in types
    assert type_name in generate_dynamic(type_name, d.text)
    assert type_hash(type_name).startswith("RIHS01_")
    assert schema_name(type_name.replace("/msg/", "/")) == type_name


def test_qos_yaml_uses_jazzy_names_and_infinite_durations():
    class Enum:
        def __init__(self, name):
            self.name = name

    class Dur:
        def __init__(self, ns):
            self.nanoseconds = ns

    class Profile:  # shaped like rclpy's QoSProfile from get_publishers_info_by_topic
        history, depth = Enum("UNKNOWN"), 0
        reliability, durability = Enum("RELIABLE"), Enum("TRANSIENT_LOCAL")
        liveliness = Enum("AUTOMATIC")
        deadline = lifespan = liveliness_lease_duration = Dur(qos.INFINITE_NS)
        avoid_ros_namespace_conventions = False

    text = qos.dump_profiles([Profile()])
    loaded = yaml.safe_load(text)
    assert loaded == [{
        "history": "unknown", "depth": 0, "reliability": "reliable",
        "durability": "transient_local",
        "deadline": {"sec": 9223372036, "nsec": 854775807},
        "lifespan": {"sec": 9223372036, "nsec": 854775807}, "liveliness": "automatic",
        "liveliness_lease_duration": {"sec": 9223372036, "nsec": 854775807},
        "avoid_ros_namespace_conventions": False}]
    assert list(loaded[0]) == ["history", "depth", "reliability", "durability", "deadline",
                               "lifespan", "liveliness", "liveliness_lease_duration",
                               "avoid_ros_namespace_conventions"]
    assert qos.parse_profiles(text) == loaded
    # Pre-Jazzy integer enums read the same.
    old = [{"history": 3, "depth": 0, "reliability": 1, "durability": 1, "liveliness": 1,
            "deadline": qos.INFINITE, "lifespan": qos.INFINITE,
            "liveliness_lease_duration": qos.INFINITE, "avoid_ros_namespace_conventions": False}]
    assert qos.parse_profiles(yaml.safe_dump(old)) == loaded
    # Requests and replay offers.
    assert qos.request_for_offers(loaded)["durability"] == "transient_local"
    mixed = loaded + [dict(loaded[0], durability="volatile", reliability="best_effort")]
    req = qos.request_for_offers(mixed)
    assert (req["durability"], req["reliability"]) == ("volatile", "best_effort")
    offer = qos.offer_for_replay(loaded)
    assert (offer["history"], offer["depth"], offer["durability"]) == \
        ("keep_last", 1, "transient_local")
    assert qos.offer_for_replay([])["durability"] == "volatile"


def write_sample_bag(path, n=50, dt_ns=20_000_000, flush_period_s=10.0, chunk_size=1 << 20):
    t0 = 1_700_000_000_000_000_000
    latched = dict(qos.default_profile(), durability="transient_local", depth=1)
    with BagWriter(path, flush_period_s=flush_period_s, chunk_size=chunk_size) as w:
        cmd = w.add_topic("/tfnmpc/command", "std_msgs/msg/Float64MultiArray",
                          [qos.default_profile()])
        ter = w.add_topic("/tfnmpc/terrain_model", "std_msgs/Float64MultiArray", [latched])
        w.write(ter, cdr_float64_array([9.0, 8.0]), t0)
        for i in range(n):
            w.write(cmd, cdr_float64_array([float(i)]), t0 + i * dt_ns, t0 + i * dt_ns - 1000, i)
            if i % 10 == 9:
                w.flush()
    return t0


def test_writer_output_is_a_rosbag2_mcap(tmp_path):
    from rosbags.highlevel import AnyReader

    path = tmp_path / "sample.mcap"
    t0 = write_sample_bag(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert summary.statistics.message_count == 51
        assert len(summary.chunk_indexes) >= 5  # the explicit flushes closed chunks
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        assert {s.name for s in summary.schemas.values()} == {"std_msgs/msg/Float64MultiArray"}
        assert len(summary.schemas) == 1  # one schema shared by both channels
        for channel in summary.channels.values():
            assert channel.message_encoding == "cdr"
            assert channel.metadata["topic_type_hash"].startswith("RIHS01_")
            qos.parse_profiles(channel.metadata["offered_qos_profiles"])
        meta = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        info = yaml.safe_load(meta[0].metadata["serialized_metadata"])
    assert info["version"] == 9 and info["message_count"] == 51
    assert info["starting_time"]["nanoseconds_since_epoch"] == t0
    assert info["duration"]["nanoseconds"] == 49 * 20_000_000
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    assert counts == {"/tfnmpc/command": 50, "/tfnmpc/terrain_model": 1}
    assert info["files"][0]["path"] == "sample.mcap"

    with AnyReader([path]) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns["/tfnmpc/terrain_model"].ext.offered_qos_profiles[0].durability.name == \
            "TRANSIENT_LOCAL"
        values = [reader.deserialize(raw, c.msgtype).data.tolist()
                  for c, _, raw in reader.messages(connections=[conns["/tfnmpc/command"]])]
    assert values == [[float(i)] for i in range(50)]

    msgs = list(read_bag(path))
    assert [m.log_time_ns for m in msgs] == sorted(m.log_time_ns for m in msgs)
    assert msgs[0].msg_type == "std_msgs/msg/Float64MultiArray"
    assert len(list(read_bag(path, topics=["/tfnmpc/command"], start_ns=t0 + 1))) == 49
    binfo = bag_info(path)
    assert binfo.indexed and binfo.topics["/tfnmpc/command"].message_count == 50


def test_recover_truncated_file_keeps_all_complete_chunks(tmp_path):
    from rosbags.highlevel import AnyReader

    full = tmp_path / "full.mcap"
    write_sample_bag(full, n=100)
    data = full.read_bytes()
    with open(full, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    # Cut inside the 5th chunk, as a SIGKILL during a write would.
    cut = chunks[4].chunk_start_offset + chunks[4].chunk_length // 2
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(data[:cut])
    assert not has_summary(broken)
    with pytest.raises(Exception):
        with AnyReader([broken]):
            pass
    # Readable without recovery by our own reader, too.
    assert bag_info(broken).topics["/tfnmpc/command"].message_count == 40
    fixed = tmp_path / "fixed.mcap"
    report = recover(broken, fixed)
    assert not report.had_footer
    assert report.counts == {"/tfnmpc/command": 40, "/tfnmpc/terrain_model": 1}
    with AnyReader([fixed]) as reader:
        assert reader.message_count == 41
        conn = next(c for c in reader.connections if c.topic == "/tfnmpc/terrain_model")
        assert conn.ext.offered_qos_profiles[0].durability.name == "TRANSIENT_LOCAL"
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        seqs = [m.sequence for _, c, m in reader.iter_messages() if c.topic == "/tfnmpc/command"]
    assert summary.statistics.message_count == 41 and seqs == list(range(40))
    # A complete file passes through unchanged in content; the CLI reports success.
    again = tmp_path / "again.mcap"
    assert recover_main([str(full), str(again)]) == 0
    assert bag_info(again).message_count == 101
    # Only the magic survived: nothing to recover, reported with exit status 1.
    tiny = tmp_path / "tiny.mcap"
    tiny.write_bytes(data[:8])
    assert recover_main([str(tiny), str(tmp_path / "tiny_out.mcap")]) == 1
    shutil.rmtree(tmp_path, ignore_errors=True)


def test_file_format_modules_import_without_rclpy():
    import subprocess
    import sys

    code = ("import sys; sys.modules['rclpy'] = None\n"
            "import tfnmpc_ros.bag.schema, tfnmpc_ros.bag.qos, tfnmpc_ros.bag.writer\n"
            "import tfnmpc_ros.bag.reader, tfnmpc_ros.bag.recover\n")
    root = Path(__file__).resolve().parents[1]
    subprocess.run([sys.executable, "-c", code], cwd=root, check=True, timeout=60)
