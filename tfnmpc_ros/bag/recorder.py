"""Record topics to one .mcap file in the rosbag2 layout (what `ros2 bag record -s mcap` writes).

Run::

    recorder --ros-args -p output:=bags/ -p topics:="[/tfnmpc/state, /clock]"
    python -m tfnmpc_ros.bag.recorder --ros-args -p output:=run1.mcap

Parameters:
  output (str, "bags")       a path ending in .mcap (must not exist), or a folder in which
                             tfnmpc_<YYYYmmdd-HHMMSS>.mcap is created
  topics (str[], DEFAULT_TOPICS)  topics to record; all_topics (bool, false) records every topic
                             of the graph except /rosout
  poll_period_s (0.25)       how often the graph is checked for new publishers
  flush_period_s (0.5)       oldest unflushed message age that closes a chunk (SIGKILL loses less)
  chunk_size (262144)        uncompressed chunk size limit in bytes
  compression ("zstd")       zstd, lz4 or none
  queue_depth (1000)         depth of each raw subscription queue

A topic is subscribed as soon as the graph shows a publisher for it, with raw (serialized CDR)
delivery and a QoS that matches every publisher (transient_local if they all are, so latched
messages published before the recorder started still arrive). SIGINT and SIGTERM stop recording
and finalise the file (summary, index); message counts per topic are logged and printed. After
SIGKILL at most the last open chunk is lost; see recover.py for making such a file indexed again.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import functools
import importlib
import signal
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Iterable, Optional

import rclpy
from rclpy.exceptions import InvalidParameterValueException
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from ..core.params import check_declared, param
from ..nodes import convert as cv
from ..nodes.common import bounded_teardown, descriptor
from . import qos as qos_mod
from .schema import SchemaError, type_hash
from .writer import DEFAULT_CHUNK_SIZE, DEFAULT_FLUSH_PERIOD_S, BagWriter

__all__ = ["DEFAULT_TOPICS", "Recorder", "drain", "import_message_type", "resolve_output",
           "main"]

# Everything our package publishes, plus /diagnostics, /clock and /parameter_events (the in-flight
# parameter sets a replay applies; topic names: nodes/convert.py).
DEFAULT_TOPICS: dict[str, str] = {
    cv.STATE_TOPIC: "nav_msgs/msg/Odometry",
    cv.MAP_ODOMETRY_TOPIC: "nav_msgs/msg/Odometry",
    cv.SET_PATH_TOPIC: "nav_msgs/msg/Path",
    cv.COMMAND_TOPIC: "geometry_msgs/msg/WrenchStamped",
    cv.THRUST_TOPIC: "geometry_msgs/msg/WrenchStamped",
    cv.ATTITUDE_REFERENCE_TOPIC: "geometry_msgs/msg/QuaternionStamped",
    cv.PREDICTED_PATH_TOPIC: "nav_msgs/msg/Path",
    cv.REFERENCE_PATH_TOPIC: "nav_msgs/msg/Path",
    cv.FLOOR_PATH_TOPIC: "nav_msgs/msg/Path",
    cv.TERRAIN_MODEL_TOPIC: "std_msgs/msg/Float64MultiArray",
    cv.FLYABILITY_TOPIC: "diagnostic_msgs/msg/DiagnosticStatus",
    cv.DIAGNOSTICS_TOPIC: "diagnostic_msgs/msg/DiagnosticArray",
    cv.CLOCK_TOPIC: "rosgraph_msgs/msg/Clock",
    cv.TRUTH_STATE_TOPIC: "sensor_msgs/msg/JointState",
    cv.RANGE_TOPIC: "sensor_msgs/msg/Range",
    cv.PARAMETER_EVENTS_TOPIC: "rcl_interfaces/msg/ParameterEvent",
}
_NEVER_RECORDED = ("/rosout",)
_BATCH = 200  # messages taken per callback at most, so other topics and timers get their turn


def import_message_type(type_name: str):
    """'pkg/msg/Type' -> the generated Python class."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def resolve_output(output: str, now: Optional[datetime] = None) -> Path:
    """A .mcap path is used as is (refusing to overwrite); anything else is a folder."""
    path = Path(output).expanduser()
    if path.suffix == ".mcap":
        if path.exists():
            raise FileExistsError(f"{path} exists; choose a new file or a folder")
        return path
    stamp = (now or datetime.now()).strftime("%Y%m%d-%H%M%S")
    candidate = path / f"tfnmpc_{stamp}.mcap"
    n = 1
    while candidate.exists():
        candidate = path / f"tfnmpc_{stamp}_{n}.mcap"
        n += 1
    return candidate


class RecorderError(ValueError):
    """The recorder cannot write its output (the message names the file and the reason)."""


@dataclass(frozen=True)
class RecorderSettings:
    """Recorder parameters (ROS parameter names = field names); the one place their defaults live."""

    output: str = param("bags", "a folder (a new tfnmpc_<time>.mcap inside) or a new .mcap file")
    topics: tuple = param(tuple(DEFAULT_TOPICS), "topics to record (ignored with all_topics)")
    all_topics: bool = param(False, "record every topic in the graph")
    poll_period_s: float = param(0.25, "graph poll period for new topics (s), >= 0.01", 0.01, 3600.0)
    flush_period_s: float = param(DEFAULT_FLUSH_PERIOD_S, "a chunk is written at least this often (s): what a "
                                  "SIGKILL can lose, >= 0.01", 0.01, 3600.0)
    chunk_size: int = param(DEFAULT_CHUNK_SIZE, "MCAP chunk size (bytes)", 1, 1 << 30)
    compression: str = param("zstd", "chunk compression: zstd, lz4 or none")
    queue_depth: int = param(1000, "subscription queue depth (KEEP_LAST)", 1, 1_000_000)

    def __post_init__(self) -> None:
        if not self.output:
            raise ValueError("recorder parameter output must not be empty")
        check_declared(self)
        if self.compression not in ("zstd", "lz4", "none"):
            raise ValueError(f"recorder parameter compression must be zstd, lz4 or none, got {self.compression!r}")


@dataclass
class _Recorded:
    subscription: object
    channel_id: int
    msg_type: str
    durability: str
    publishers: int


class Recorder(Node):
    """Raw-subscribing recorder node; call close() (idempotent) to finalise the file."""

    def __init__(self, node_name: str = "recorder", *, output: Optional[str] = None,
                 topics: Optional[Iterable[str]] = None, all_topics: bool = False, **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        given = {"output": output, "topics": tuple(topics) if topics is not None else None,
                 "all_topics": all_topics or None}
        defaults = dataclasses.replace(RecorderSettings(), **{k: v for k, v in given.items() if v is not None})
        values = {}
        for f in dataclasses.fields(RecorderSettings):
            default = getattr(defaults, f.name)
            try:
                values[f.name] = self.declare_parameter(
                    f.name, list(default) if isinstance(default, tuple) else default,
                    descriptor(f.name, default, dict(f.metadata), dynamic=False)).value
            except InvalidParameterValueException:
                lo, hi = f.metadata["range"]
                raise ValueError(f"recorder parameter {f.name} must be in [{lo}, {hi}]") from None
        settings = RecorderSettings(**{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
        self.settings = settings
        output = settings.output
        # Graph names are absolute; accept "tfnmpc/state" for "/tfnmpc/state".
        self.topic_names = [t if t.startswith("/") else "/" + t for t in settings.topics if t]
        self.all_topics = settings.all_topics
        poll_period = settings.poll_period_s
        flush_period = settings.flush_period_s
        chunk_size = settings.chunk_size
        compression = settings.compression
        self.queue_depth = settings.queue_depth

        self.output_path = resolve_output(output)
        try:
            self._writer = BagWriter(self.output_path, chunk_size=chunk_size,
                                     compression=compression, flush_period_s=flush_period)
        except OSError as exc:  # unwritable folder, read-only file system, full disk at start
            raise RecorderError(f"cannot write {self.output_path}: {exc.strerror or exc}") from None
        # A write error in flight (e.g. a full disk) stops the recording, not the process: the other
        # nodes keep flying; the error is logged once and the recorder exits 1 when it is stopped.
        self.write_error: Optional[str] = None
        self.dropped = 0
        self._recorded: dict[str, _Recorded] = {}
        self._skipped: set[str] = set()  # topics we could not record (type not importable...)
        self._closed = False
        self._batch_take = True
        self._lock = threading.Lock()
        self._graph_timer = self.create_timer(poll_period, self._poll_graph)
        # Closes chunks by age even when traffic stops, bounding what a SIGKILL can lose.
        self._flush_timer = self.create_timer(min(0.1, flush_period), self._flush_if_due)
        self.get_logger().info(
            f"recording {'all topics' if self.all_topics else ', '.join(self.topic_names)} "
            f"to {self.output_path}")
        self._poll_graph()

    # -- graph ---------------------------------------------------------------------------------
    def _wanted(self, graph: dict) -> list[str]:
        if self.all_topics:
            return [t for t in graph if t not in _NEVER_RECORDED]
        return self.topic_names

    def _poll_graph(self) -> None:
        if self._closed:
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in self._wanted(graph):
            types = graph.get(topic)
            if not types or topic in self._skipped:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:  # type seen only from subscribers: nothing to match QoS against yet
                continue
            current = self._recorded.get(topic)
            if current is None:
                self._subscribe(topic, types, infos)
            elif len(infos) != current.publishers:
                self._adapt(topic, current, infos)

    def _subscribe(self, topic: str, types: list, infos: list) -> None:
        msg_type = types[0]
        if len(types) > 1:
            self.get_logger().warning(f"{topic} has several types {types}; recording {msg_type}")
        expected = DEFAULT_TOPICS.get(topic)
        if expected and expected != msg_type:
            self.get_logger().warning(f"{topic} is {msg_type}, not the expected {expected}")
        try:
            cls = import_message_type(msg_type)
            offers = [i.qos_profile for i in infos]
            hashes = {str(getattr(i, "topic_type_hash", "")) for i in infos} - {""}
            # The installed .json type description is authoritative; the graph's hash is the
            # fallback for types whose share/ files we cannot see.
            channel_id = self._writer.add_topic(
                topic, msg_type, offers,
                topic_type_hash=type_hash(msg_type) or (sorted(hashes)[0] if hashes else ""))
        except (ImportError, AttributeError, ValueError, SchemaError) as exc:
            self.get_logger().error(f"cannot record {topic} ({msg_type}): {exc}")
            self._skipped.add(topic)
            return
        request = qos_mod.request_for_offers(offers, self.queue_depth)
        sub = self._create_raw_subscription(cls, topic, channel_id, request)
        self._recorded[topic] = _Recorded(sub, channel_id, msg_type, request["durability"],
                                          len(infos))
        self.get_logger().info(
            f"subscribed {topic} [{msg_type}] {request['reliability']}/{request['durability']}")

    def _create_raw_subscription(self, cls, topic: str, channel_id: int, request: dict):
        holder: list = []  # the callback needs its subscription, which does not exist yet
        callback = functools.partial(self._on_message, channel_id, holder)
        sub = self.create_subscription(cls, topic, callback, qos_mod.to_rclpy_qos(request),
                                       raw=True)
        holder.append(sub)
        return sub

    def _adapt(self, topic: str, current: _Recorded, infos: list) -> None:
        """A publisher came or went. A transient_local subscription cannot match a volatile
        publisher, so fall back to volatile then (the channel's recorded QoS stays as first seen).
        """
        current.publishers = len(infos)
        request = qos_mod.request_for_offers([i.qos_profile for i in infos], self.queue_depth)
        if current.durability == "transient_local" and request["durability"] == "volatile":
            self.get_logger().warning(
                f"{topic}: a volatile publisher appeared; re-subscribing volatile (latched "
                f"samples of later publishers will not be fetched)")
            cls = import_message_type(current.msg_type)
            new_sub = self._create_raw_subscription(cls, topic, current.channel_id, request)
            self.destroy_subscription(current.subscription)
            current.subscription, current.durability = new_sub, "volatile"

    # -- data ----------------------------------------------------------------------------------
    def _on_message(self, channel_id: int, holder: list, data: bytes, info: dict) -> None:
        self._write(channel_id, data, info)
        # One executor turn costs far more than a take: empty the queue here while messages are
        # waiting (1 kHz /clock), so a recorder that fell behind under CPU load catches up.
        # Uses the handle the executor itself takes from; without it we take one per turn.
        if not self._batch_take or not holder:
            return
        sub = holder[0]
        try:
            for _ in range(_BATCH):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    return
                self._write(channel_id, taken[0], taken[1])
        except AttributeError:
            self._batch_take = False

    def _write(self, channel_id: int, data: bytes, info: dict) -> None:
        if self.write_error is not None:
            self.dropped += 1
            return
        # Receive time from the middleware (stamped on arrival, not when the executor got to it).
        log_time = info.get("received_timestamp") or time.time_ns()
        publish_time = info.get("source_timestamp") or log_time
        try:
            self._writer.write(channel_id, data, log_time, publish_time,
                               info.get("publication_sequence_number") or 0)
        except OSError as exc:
            self._fail(exc)

    def _flush_if_due(self) -> None:
        if self.write_error is None:
            try:
                self._writer.flush_if_due()
            except OSError as exc:
                self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        self.dropped += 1
        self.write_error = f"cannot write {self.output_path}: {exc.strerror or exc}"
        self.get_logger().error(f"{self.write_error}; recording stopped (the file so far stays readable "
                                "with `tfnmpc recover`); the other nodes are not affected")

    # -- results -------------------------------------------------------------------------------
    def counts(self) -> dict[str, int]:
        counts = {} if self.all_topics else {t: 0 for t in self.topic_names}  # show silent ones
        counts.update(self._writer.counts())
        return counts

    def close(self) -> dict[str, int]:
        """Stop recording, write summary and index, log the counts. Safe to call twice."""
        with self._lock:
            if self._closed:
                return self.counts()
            self._closed = True
        for timer in (self._graph_timer, self._flush_timer):
            timer.cancel()
        for record in self._recorded.values():
            self.destroy_subscription(record.subscription)
        try:
            self._writer.close()
        except OSError as exc:
            if self.write_error is None:
                self._fail(exc)
        counts = self.counts()
        self.get_logger().info(summary_text(self.output_path, counts))
        return counts


def drain(executor, recorder: Recorder, max_s: float = 10.0, abort=lambda: False) -> None:
    """Take what DDS already received before closing: a publisher that saw its samples
    acknowledged expects them in the bag, even if our executor had not got to them yet.
    Ends after two quiet turns (timers may interleave), max_s, or when abort() is true."""
    deadline = time.monotonic() + max_s
    idle = 0
    while idle < 2 and time.monotonic() < deadline and not abort():
        before = sum(recorder.counts().values())
        executor.spin_once(timeout_sec=0.05)
        idle = idle + 1 if sum(recorder.counts().values()) == before else 0


def summary_text(path, counts: dict) -> str:
    total = sum(counts.values())
    lines = [f"wrote {total} messages to {path}"]
    lines += [f"  {topic}: {count}" for topic, count in sorted(counts.items())]
    return "\n".join(lines)


def main(args: Optional[list] = None) -> int:
    # Our own handlers: rclpy's SIGINT handler would shut the context down under us; here a
    # signal only ends the spin loop, and the file is finalised before anything is torn down.
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    faulthandler.register(signal.SIGUSR1, all_threads=True)  # the launcher's "why are you stuck?"
    stop = threading.Event()
    received = []  # a second signal also cuts the final drain short

    def on_signal(signum, _frame):
        received.append(signum)
        stop.set()

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, on_signal)
    node = None
    executor = SingleThreadedExecutor()
    code = 0
    try:
        node = Recorder()
        executor.add_node(node)
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
        if rclpy.ok():
            drain(executor, node, abort=lambda: len(received) > 1)
    except (FileExistsError, ValueError) as exc:  # RecorderError is a ValueError
        print(f"recorder: {exc}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.close()  # the bag is complete before DDS goes; logs the per-topic counts
    if node is not None and node.write_error is not None:
        print(f"recorder: {node.write_error} ({node.dropped} messages not recorded)", file=sys.stderr)
        code = 1
    bounded_teardown(executor, node, code)
    return code


if __name__ == "__main__":
    sys.exit(main())
