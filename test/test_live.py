"""The live view (app/live.py) and the Foxglove layout (config/foxglove_layout.json).

A short mission flies with `--live`; a WebSocket client speaking the Foxglove protocol connects, takes
the advertised channels, subscribes to each and must receive a message on every one, with the
recorder's schema and the ROS 2 CDR encoding, so the layout that opens the bag opens the live view.
The layout's message paths are checked against the ROS message definitions of the bag's topics.
"""

import asyncio
import json
import os
import queue
import re
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from rclpy.serialization import deserialize_message
from ros_helpers import DOMAIN_ID
from test_system import SHORT_WAYPOINTS

from tfnmpc_ros.bag.recorder import DEFAULT_TOPICS, import_message_type
from tfnmpc_ros.bag.schema import message_definition
from tfnmpc_ros.core.terrain.estimator import ESTIMATE_KEYS

websockets = pytest.importorskip("websockets")

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = ROOT / "config" / "foxglove_layout.json"
# What a point-mass mission publishes, all forwarded (nodes/monitor.py FORWARDED_TOPICS; the truth
# state only exists with the truth model).
EXPECTED_TOPICS = {"/tfnmpc/state", "/tfnmpc/command", "/tfnmpc/thrust", "/tfnmpc/predicted_path",
                   "/tfnmpc/reference_path", "/tfnmpc/floor_path", "/tfnmpc/terrain_model", "/diagnostics",
                   "/tfnmpc/attitude_reference"}
_TOKEN = re.compile(r'\.([A-Za-z_][A-Za-z0-9_]*)|\[(:|\d+)\]|\{([A-Za-z_][A-Za-z0-9_]*)=="([^"]*)"\}')
_NUMERIC = {"double", "float", "int8", "uint8", "int16", "uint16", "int32", "uint32", "int64", "uint64",
            "boolean", "octet"}


def _element(field_type: str) -> tuple[str, bool]:
    """(element type, is a sequence) of a rosidl field type such as 'sequence<geometry_msgs/PoseStamped>'."""
    m = re.fullmatch(r"sequence<([^,>]+)(?:, \d+)?>|([^\[]+)\[\d+\]", field_type)
    return ((m.group(1) or m.group(2)), True) if m else (field_type, False)


def _fields(type_name: str) -> dict:
    """{field: rosidl type} of 'pkg/msg/Type' or 'pkg/Type'."""
    pkg, name = type_name.replace("/msg/", "/").split("/")
    return import_message_type(f"{pkg}/msg/{name}").get_fields_and_field_types()


def resolve(path: str) -> tuple[str, str, list]:
    """(topic, type of the value, [(field, value) filters]) of a Foxglove message path on our topics;
    AssertionError naming the part that does not exist in the topic's ROS message."""
    topic, _, rest = path.partition(".")
    assert topic in DEFAULT_TOPICS, f"{path}: {topic} is not one of our topics"
    rest = "." + rest
    tokens = list(_TOKEN.finditer(rest))
    assert "".join(t.group(0) for t in tokens) == rest, f"{path}: cannot parse"
    current, in_sequence, filters = DEFAULT_TOPICS[topic], False, []
    for t in tokens:
        name, index, key, value = t.groups()
        if index is not None or key is not None:
            assert in_sequence or key is not None, f"{path}: {t.group(0)} on a non-sequence"
            in_sequence = False
            if key is not None:
                assert key in _fields(current), f"{path}: {current} has no field {key} to filter on"
                filters.append((key, value))
            continue
        assert not in_sequence, f"{path}: .{name} on a sequence (index it first)"
        fields = _fields(current)
        assert name in fields, f"{path}: {current} has no field {name}"
        current, in_sequence = _element(fields[name])
    return topic, current, filters


def layout_paths(doc: dict) -> list[str]:
    out = []
    for panel, config in doc["configById"].items():
        if panel.startswith("Plot!"):
            out += [p["value"] for p in config["paths"]]
            if "xAxisPath" in config:
                out.append(config["xAxisPath"]["value"])
    return out


def _guidance_keys(doc: dict) -> set[str]:
    """The diagnostic keys of the tfnmpc/guidance status that the layout plots."""
    keys = set()
    for path in layout_paths(doc):
        _topic, _type, filters = resolve(path)
        if ("name", "tfnmpc/guidance") in filters:
            keys |= {v for k, v in filters if k == "key"}
    return keys


def test_layout_paths_exist_in_the_bag_messages():
    doc = json.loads(LAYOUT.read_text())
    panels = set(doc["configById"])

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(doc["layout"])) == sorted(panels)  # every configured panel is placed, once
    types = {p.split("!")[0] for p in panels}
    assert {"Plot", "DiagnosticSummary", "DiagnosticStatusPanel"} <= types
    paths = layout_paths(doc)
    assert len(paths) >= 14
    for path in paths:
        _topic, value_type, _filters = resolve(path)
        assert value_type in _NUMERIC or path.endswith(".value"), f"{path}: {value_type} is not a number"
    titles = {c.get("foxglovePanelTitle") for c in doc["configById"].values()}
    for what in ("Altitude and reference vs downrange", "Clearance", "Speed", "Rotor thrusts", "Solve time"):
        assert what in titles
    for panel in ("DiagnosticSummary!summary", "DiagnosticStatusPanel!guidance"):
        assert doc["configById"][panel]["topicToRender"] == "/diagnostics"
    assert {"p_x_m", "h_m", "h_r_m", "clearance_m", "floor_clearance_m", "V_T_mps", "solve_time_ms",
            *ESTIMATE_KEYS} == _guidance_keys(doc)


def test_the_path_checker_rejects_wrong_fields():
    for bad in ("/tfnmpc/state.pose.position.x",                       # Odometry.pose is PoseWithCovariance
                "/tfnmpc/predicted_path.poses.pose.position.x",        # a sequence needs [:]
                "/tfnmpc/no_such_topic.data",
                '/diagnostics.status[:]{nam=="tfnmpc/guidance"}.level'):
        with pytest.raises(AssertionError):
            resolve(bad)
    assert resolve("/tfnmpc/state.pose.pose.position.x")[1] == "double"


# --- the live server during a mission ------------------------------------------------------------

def _lines(proc, out: queue.Queue) -> None:
    for line in proc.stdout:
        out.put(line)
    out.put(None)


async def _client(url: str, deadline: float) -> tuple[dict, dict]:
    """Connect, subscribe every advertised channel; ({topic: channel}, {topic: first payload})
    once every expected topic (and a guidance diagnostic with the profile values) has arrived."""
    channels, first, by_sub, diag = {}, {}, {}, None
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1", "foxglove.websocket.v1"],
                                  max_size=None, open_timeout=10) as ws:
        assert ws.subprotocol in ("foxglove.sdk.v1", "foxglove.websocket.v1")
        info = json.loads(await asyncio.wait_for(ws.recv(), 10))
        assert info["op"] == "serverInfo", info
        while not (EXPECTED_TOPICS <= set(first) and diag is not None):
            left = deadline - time.monotonic()
            assert left > 0, f"channels {sorted(channels)}, data on {sorted(first)}, guidance diagnostic {diag}"
            msg = await asyncio.wait_for(ws.recv(), left)
            if isinstance(msg, str):
                op = json.loads(msg)
                if op["op"] == "advertise":
                    subs = []
                    for ch in op["channels"]:
                        channels[ch["topic"]] = ch
                        by_sub[len(by_sub) + 1] = ch["topic"]
                        subs.append({"id": len(by_sub), "channelId": ch["id"]})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            opcode, sub_id, _log_time = struct.unpack_from("<BIQ", msg)
            assert opcode == 1, opcode  # messageData
            topic, payload = by_sub[sub_id], msg[13:]
            first.setdefault(topic, payload)
            if topic == "/diagnostics" and diag is None:
                arr = deserialize_message(payload, import_message_type("diagnostic_msgs/msg/DiagnosticArray"))
                diag = next(({kv.key for kv in s.values} for s in arr.status
                             if s.name == "tfnmpc/guidance" and any(kv.key == "p_x_m" for kv in s.values)), None)
    first["guidance_keys"] = diag
    return channels, first


@pytest.mark.slow
@pytest.mark.timeout(720)
def test_live_view_streams_every_topic_with_the_bag_schema(tmp_path):
    env = dict(os.environ, PYTHONPATH=str(ROOT), PYTHONUNBUFFERED="1")
    cmd = [sys.executable, "-m", "tfnmpc_ros.app.launcher", "--domain-id", str(DOMAIN_ID), "--timeout", "400",
           "--waypoints=" + ",".join(repr(v) for v in SHORT_WAYPOINTS), "--live", "--live-port", "0", "--quiet"]
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc, lines), daemon=True).start()
    seen = []
    try:
        deadline = time.monotonic() + 120  # hang guards (here and below), not timing
        url = None
        while url is None:
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, "".join(seen)
            seen.append(line)
            m = re.search(r"live view: Foxglove WebSocket server on (ws://127\.0\.0\.1:\d+)", line)
            url = m and m.group(1)
        assert len(seen) == 1, "".join(seen)  # the address is the first line
        channels, first = asyncio.run(_client(url, time.monotonic() + 300))
        rc = proc.wait(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    while (line := lines.get(timeout=10)) is not None:
        seen.append(line)
    out = "".join(seen)
    assert rc == 0, out[-4000:]
    assert set(channels) <= set(DEFAULT_TOPICS) and EXPECTED_TOPICS <= set(channels), sorted(channels)
    for topic, ch in channels.items():
        definition = message_definition(DEFAULT_TOPICS[topic])
        assert (ch["encoding"], ch["schemaEncoding"], ch["schemaName"]) == ("cdr", "ros2msg", definition.name)
        assert ch["schema"] == definition.text, topic
    # the payloads are ROS 2 CDR of the bag's types
    state = deserialize_message(first["/tfnmpc/state"], import_message_type("nav_msgs/msg/Odometry"))
    assert state.header.frame_id == "tfnmpc_path" and state.pose.pose.position.z > 0
    ref = deserialize_message(first["/tfnmpc/reference_path"], import_message_type("nav_msgs/msg/Path"))
    assert len(ref.poses) > 10 and ref.poses[-1].pose.position.x == pytest.approx(300.0, abs=1.0)
    # every guidance value the layout plots is in the guidance's diagnostic
    # (the terrain estimator's only with it: this mission flies without)
    assert _guidance_keys(json.loads(LAYOUT.read_text())) - set(ESTIMATE_KEYS) <= first["guidance_keys"], \
        first["guidance_keys"]
    # the same schemas as the recorded bag, topic for topic
    from mcap.reader import make_reader

    bag = next((tmp_path / "bags").glob("mission_*.mcap"))
    with open(bag, "rb") as fh:
        summary = make_reader(fh).get_summary()
    bag_schema = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    bag_encoding = {c.topic: c.message_encoding for c in summary.channels.values()}
    for topic, ch in channels.items():
        if topic not in first:  # advertised from the start, no data in this run (truth_state)
            continue
        assert bag_encoding[topic] == ch["encoding"]
        assert (bag_schema[topic].name, bag_schema[topic].encoding, bag_schema[topic].data.decode()) == \
            (ch["schemaName"], ch["schemaEncoding"], ch["schema"])


def test_live_port_in_use_is_a_clear_error():
    from tfnmpc_ros.app.live import LiveError, LiveView

    first = LiveView(0)
    try:
        with pytest.raises(LiveError, match=f"127.0.0.1:{first.port}"):
            LiveView(first.port)
        with pytest.raises(LiveError, match="--live-port must be in 0..65535"):
            LiveView(70000)
    finally:
        first.close()


def test_the_live_address_is_the_first_line_of_the_output(tmp_path, capsys):
    """The view starts before anything else the launcher does (here: a params file it refuses), so the
    address to connect to is the first line, as docs/live-view.md says."""
    from tfnmpc_ros.app import launcher

    bad = tmp_path / "bad.yaml"
    bad.write_text("/**:\n  ros__parameters:\n    guidance:\n      clearance_m: 20000.0\n")
    rc = launcher.main(["--live", "--live-port", "0", "--quiet", "--no-record", "--params-file", str(bad)])
    out, err = capsys.readouterr()
    assert rc == 2 and "clearance_m = 20000.0 is outside its range" in err
    lines = out.splitlines()
    assert re.match(r"\[mission\] live view: Foxglove WebSocket server on ws://127\.0\.0\.1:\d+ ", lines[0]), out
    assert "live view closed" in lines[-1]
