"""Reading our (and rosbag2's) MCAP bags without rclpy.

`read_bag(path)` yields `BagMessage(topic, msg_type, log_time_ns, data)` in log_time order, with
`data` the serialized CDR bytes; `bag_info(path)` gives topics, types, recorded QoS and counts.
A file without a footer (recorder killed) is read by a streaming pass that stops at the first
truncated record; `recover.py` rewrites such a file into a properly indexed one.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import IO, Iterable, Iterator, NamedTuple, Optional, Union

from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

from . import qos as qos_mod

__all__ = ["BagMessage", "TopicInfo", "BagInfo", "read_bag", "bag_info", "iter_records_tolerant",
           "has_summary"]

PathLike = Union[str, os.PathLike]


class BagMessage(NamedTuple):
    topic: str
    msg_type: str  # pkg/msg/Type, from the schema name
    log_time_ns: int
    data: bytes


@dataclass
class TopicInfo:
    topic: str
    msg_type: str
    offered_qos_profiles: list = field(default_factory=list)  # rosbag2 v9 dicts
    type_hash: str = ""
    message_count: int = 0


@dataclass
class BagInfo:
    topics: dict  # topic -> TopicInfo
    start_ns: int
    end_ns: int
    message_count: int
    indexed: bool  # False: no usable summary (truncated file), counts come from a full scan

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9


def iter_records_tolerant(stream: IO[bytes]) -> Iterator[object]:
    """Records of an MCAP stream in file order, stopping quietly at truncation or garbage.

    Chunks are decoded whole before their records are yielded, so a chunk cut off by a crash is
    dropped entirely and everything before it is kept.
    """
    records = StreamReader(stream, skip_magic=False, record_size_limit=1 << 30).records
    while True:
        try:
            record = next(records)
        except StopIteration:
            return
        except Exception:  # EndOfFile, struct/zstd/lz4 errors: the torn tail of a killed writer
            return
        yield record
        if isinstance(record, Footer):
            return


def has_summary(path: PathLike) -> bool:
    """True when the file ends with a footer pointing at a summary (cleanly closed)."""
    try:
        with open(path, "rb") as f:
            return make_reader(f).get_summary() is not None
    except Exception:
        return False


def _type_of(schema: Optional[Schema]) -> str:
    return schema.name if schema is not None else ""


def _topic_info(channel: Channel, schema: Optional[Schema]) -> TopicInfo:
    meta = channel.metadata or {}
    try:
        profiles = qos_mod.parse_profiles(meta.get("offered_qos_profiles"))
    except Exception:  # unreadable QoS is not a reason to refuse the data
        profiles = []
    return TopicInfo(channel.topic, _type_of(schema), profiles, meta.get("topic_type_hash", ""))


def _scan(path: PathLike):
    """Schemas, channels and messages of a possibly truncated file."""
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    with open(path, "rb") as f:
        for record in iter_records_tolerant(f):
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record
            elif isinstance(record, Message):
                messages.append(record)
    return schemas, channels, messages


def bag_info(path: PathLike) -> BagInfo:
    """Topics (type, recorded QoS, counts) and time range of a bag."""
    with open(path, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:
            summary = None
        if summary is not None and summary.statistics is not None:
            stats = summary.statistics
            topics: dict = {}
            for cid, channel in summary.channels.items():
                info = topics.get(channel.topic)
                if info is None:
                    info = topics[channel.topic] = _topic_info(
                        channel, summary.schemas.get(channel.schema_id))
                info.message_count += stats.channel_message_counts.get(cid, 0)
            return BagInfo(topics, stats.message_start_time, stats.message_end_time,
                           stats.message_count, True)
    schemas, channels, messages = _scan(path)
    topics = {}
    for channel in channels.values():
        if channel.topic not in topics:
            topics[channel.topic] = _topic_info(channel, schemas.get(channel.schema_id))
    for message in messages:
        channel = channels.get(message.channel_id)
        if channel is not None:
            topics[channel.topic].message_count += 1
    times = [m.log_time for m in messages]
    return BagInfo(topics, min(times, default=0), max(times, default=0), len(messages), False)


def read_bag(path: PathLike, topics: Optional[Iterable[str]] = None,
             start_ns: Optional[int] = None, end_ns: Optional[int] = None) -> Iterator[BagMessage]:
    """Messages of `topics` (all if None) with start_ns <= log_time < end_ns, in log_time order.

    Ties keep file order. Indexed files are streamed chunk by chunk; truncated ones are scanned
    into memory and sorted.
    """
    wanted = None if topics is None else set(topics)
    if has_summary(path):
        with open(path, "rb") as f:
            reader = make_reader(f)
            for schema, channel, message in reader.iter_messages(
                    topics=None if wanted is None else sorted(wanted), starting_at=start_ns,
                    ending_before=end_ns, log_time_order=True):
                yield BagMessage(channel.topic, _type_of(schema), message.log_time,
                                 bytes(message.data))
        return
    schemas, channels, messages = _scan(path)
    items = []
    for order, message in enumerate(messages):
        channel = channels.get(message.channel_id)
        if channel is None or (wanted is not None and channel.topic not in wanted):
            continue
        if start_ns is not None and message.log_time < start_ns:
            continue
        if end_ns is not None and message.log_time >= end_ns:
            continue
        items.append((message.log_time, order, channel, message))
    items.sort(key=lambda item: item[:2])
    for _, _, channel, message in items:
        yield BagMessage(channel.topic, _type_of(schemas.get(channel.schema_id)),
                         message.log_time, bytes(message.data))
