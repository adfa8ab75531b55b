"""MCAP writer in the rosbag2 layout (no rclpy needed).

What makes a file a rosbag2 MCAP: header profile `ros2`; one schema per type named `pkg/msg/Type`
with the complete `ros2msg` text (see schema.py); channels with message encoding `cdr` and metadata
`offered_qos_profiles` (qos.py) and `topic_type_hash`; log_time = receive time and publish_time =
send time in ns since the epoch; and, at close, a metadata record `rosbag2` whose
`serialized_metadata` is the BagMetadata YAML (version 9) that rosbag2 itself writes there.

Durability: data is zstd-compressed in chunks; a chunk is closed when it reaches `chunk_size`
bytes or when its oldest message is `flush_period_s` old, and the file is flushed to the OS at
each chunk. A process killed with SIGKILL therefore loses only the open chunk (< flush_period_s
plus the caller's timer period), and recover.py turns the footerless file into an indexed one.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Optional, Union

import yaml
from mcap import __version__ as MCAP_VERSION
from mcap.writer import CompressionType, Writer

from . import qos as qos_mod
from .schema import MessageDefinition, message_definition, schema_name, type_hash

__all__ = ["BagWriter", "TopicRecord", "LIBRARY", "DEFAULT_CHUNK_SIZE", "DEFAULT_FLUSH_PERIOD_S"]

LIBRARY = f"tfnmpc_ros.bag 0.1.0; mcap-python {MCAP_VERSION}"
# Our nominal traffic is ~0.1-0.3 MB/s uncompressed, so 256 KiB keeps a chunk at about <= 1 s of
# data; in accelerated runs the size limit closes chunks sooner still.
DEFAULT_CHUNK_SIZE = 256 * 1024
DEFAULT_FLUSH_PERIOD_S = 0.5
_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                "none": CompressionType.NONE, "": CompressionType.NONE}


@dataclass
class TopicRecord:
    """One channel of the bag and what we counted on it."""

    channel_id: int
    topic: str
    msg_type: str  # pkg/msg/Type
    offered_qos_profiles: list = field(default_factory=list)
    type_hash: str = ""
    message_count: int = 0


class BagWriter:
    """Writes one rosbag2-compatible .mcap file. Thread-safe; close() is idempotent."""

    def __init__(self, path: Union[str, os.PathLike], *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 compression: str = "zstd", flush_period_s: float = DEFAULT_FLUSH_PERIOD_S,
                 rosbag2_metadata: bool = True, library: str = LIBRARY):
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of zstd, lz4, none; got {compression!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.flush_period_s = float(flush_period_s)
        self._rosbag2_metadata = rosbag2_metadata
        self._lock = threading.Lock()
        self._stream = open(self.path, "wb")
        self._writer = Writer(self._stream, chunk_size=int(chunk_size),
                              compression=_COMPRESSION[compression])
        self._writer.start(profile="ros2", library=library)
        self._stream.flush()  # a header on disk at once: even an early SIGKILL leaves a bag
        self._schemas: dict[tuple, int] = {}
        self._topics: dict[int, TopicRecord] = {}
        self._pending_since: Optional[float] = None  # monotonic time of oldest unflushed message
        self._start_ns: Optional[int] = None
        self._end_ns: Optional[int] = None
        self.closed = False

    # -- setup ---------------------------------------------------------------------------------
    def add_topic(self, topic: str, msg_type: str, offered_qos_profiles: Iterable[Any] = (), *,
                  topic_type_hash: Optional[str] = None,
                  definition: Optional[MessageDefinition] = None,
                  metadata: Optional[Mapping[str, str]] = None) -> int:
        """Register a channel; returns its id for write().

        `offered_qos_profiles` are rclpy QoSProfiles or rosbag2 dicts, or an already serialised
        YAML string (kept verbatim). `definition` defaults to the installed .msg files;
        `metadata` replaces the generated channel metadata entirely (recovery copies it as is).
        """
        msg_type = schema_name(msg_type)
        if definition is None:
            definition = message_definition(msg_type)
        if topic_type_hash is None:
            topic_type_hash = type_hash(msg_type) or ""
        if isinstance(offered_qos_profiles, str):
            qos_yaml = offered_qos_profiles
            profiles = qos_mod.parse_profiles(qos_yaml)
        else:
            profiles = [qos_mod.profile_to_dict(p) for p in offered_qos_profiles]
            qos_yaml = qos_mod.dump_profiles(profiles)
        if metadata is None:
            metadata = {"offered_qos_profiles": qos_yaml, "topic_type_hash": topic_type_hash}
        with self._lock:
            self._check_open()
            key = (definition.name, definition.encoding, definition.text)
            schema_id = self._schemas.get(key)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    name=definition.name, encoding=definition.encoding, data=definition.data)
                self._schemas[key] = schema_id
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding="cdr", schema_id=schema_id, metadata=dict(metadata))
            self._topics[channel_id] = TopicRecord(channel_id, topic, msg_type, profiles,
                                                   topic_type_hash)
        return channel_id

    # -- data ----------------------------------------------------------------------------------
    def write(self, channel_id: int, data: bytes, log_time_ns: int,
              publish_time_ns: Optional[int] = None, sequence: int = 0) -> None:
        log_time_ns = int(log_time_ns)
        publish_time_ns = log_time_ns if not publish_time_ns else int(publish_time_ns)
        with self._lock:
            if self.closed:
                return  # a callback racing with shutdown: nothing sensible to do with it
            record = self._topics[channel_id]
            self._writer.add_message(channel_id=channel_id, log_time=log_time_ns, data=data,
                                     publish_time=publish_time_ns,
                                     sequence=int(sequence) & 0xFFFFFFFF)  # uint32 in MCAP
            record.message_count += 1
            if self._start_ns is None or log_time_ns < self._start_ns:
                self._start_ns = log_time_ns
            if self._end_ns is None or log_time_ns > self._end_ns:
                self._end_ns = log_time_ns
            now = time.monotonic()
            if self._pending_since is None:
                self._pending_since = now
            elif now - self._pending_since >= self.flush_period_s:
                self._flush_locked()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A named key/value metadata record (the name `rosbag2` is written by close())."""
        with self._lock:
            self._check_open()
            self._writer.add_metadata(name, dict(data))

    def add_attachment(self, name: str, media_type: str, data: bytes, create_time_ns: int = 0,
                       log_time_ns: int = 0) -> None:
        with self._lock:
            self._check_open()
            self._writer.add_attachment(create_time_ns, log_time_ns, name, media_type, data)

    def flush_if_due(self) -> bool:
        """Close the open chunk if its oldest message is flush_period_s old (call from a timer)."""
        with self._lock:
            if self.closed or self._pending_since is None:
                return False
            if time.monotonic() - self._pending_since < self.flush_period_s:
                return False
            self._flush_locked()
            return True

    def flush(self) -> None:
        with self._lock:
            if not self.closed:
                self._flush_locked()

    def _flush_locked(self) -> None:
        self._writer.flush()  # finalises the chunk (with its message indexes) and the stream
        self._pending_since = None

    # -- results -------------------------------------------------------------------------------
    @property
    def topics(self) -> list[TopicRecord]:
        with self._lock:
            return list(self._topics.values())

    def counts(self) -> dict[str, int]:
        """Messages written per topic (topics registered twice are summed)."""
        out: dict[str, int] = {}
        for record in self.topics:
            out[record.topic] = out.get(record.topic, 0) + record.message_count
        return out

    def close(self) -> dict[str, int]:
        """Write the rosbag2 metadata, summary and index; returns counts per topic."""
        with self._lock:
            if not self.closed:
                try:
                    if self._rosbag2_metadata:
                        self._writer.add_metadata(
                            "rosbag2", {"serialized_metadata": self._serialized_metadata()})
                    self._writer.finish()
                    self._stream.flush()
                    os.fsync(self._stream.fileno())
                finally:
                    self._stream.close()
                    self.closed = True
        return self.counts()

    def __enter__(self) -> "BagWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_open(self) -> None:
        if self.closed:
            raise ValueError(f"{self.path} is closed")

    def _serialized_metadata(self) -> str:
        """BagMetadata v9 as rosbag2_storage's YAML encoder lays it out (all fields present)."""
        start = self._start_ns or 0
        duration = (self._end_ns - start) if self._end_ns is not None else 0
        total = sum(r.message_count for r in self._topics.values())
        name = self.path.name
        info = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": [
                {"topic_metadata": {
                    "name": r.topic, "type": r.msg_type, "serialization_format": "cdr",
                    "offered_qos_profiles": r.offered_qos_profiles,
                    "type_description_hash": r.type_hash},
                 "message_count": r.message_count}
                for r in self._topics.values()],
            "compression_format": "",  # chunk compression is storage-level, not rosbag2's
            "compression_mode": "",
            "relative_file_paths": [name],
            "files": [{"path": name, "starting_time": {"nanoseconds_since_epoch": start},
                       "duration": {"nanoseconds": duration}, "message_count": total}],
            "custom_data": {},
            "ros_distro": os.environ.get("ROS_DISTRO", "jazzy"),
        }
        return yaml.safe_dump(info, sort_keys=False, default_flow_style=False)
