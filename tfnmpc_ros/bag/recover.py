"""Rewrite a truncated MCAP bag (recorder killed, power loss) into a valid, indexed one.

Usage::

    python -m tfnmpc_ros.bag.recover in.mcap out.mcap   # or: recover(in, out) from Python

A recorder stopped by SIGKILL never writes the footer, summary and index, and readers that seek
to the footer (rosbags, `ros2 bag play`, mcap's SeekingReader) refuse the file. The data itself is
there: the recorder closes a chunk at least every flush period, so everything but the open chunk
is on disk. This tool reads the input with mcap's streaming StreamReader (which needs no footer),
stops at the first truncated or corrupt record, and copies schemas, channels (with their
`offered_qos_profiles` and type hash metadata verbatim), messages (log/publish times and sequence
numbers kept), metadata and attachments into a new file written by BagWriter, which adds a fresh
`rosbag2` metadata record, the summary and the chunk/message indexes. A file that is already
complete is simply copied, so running it on any bag is safe. Exit status 0 on success, 1 if the
input is not an MCAP file at all.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema

from . import qos as qos_mod
from .reader import iter_records_tolerant
from .schema import MessageDefinition
from .writer import BagWriter

__all__ = ["RecoveryReport", "recover", "main"]


@dataclass
class RecoveryReport:
    messages: int = 0
    counts: dict = field(default_factory=dict)  # topic -> messages recovered
    had_footer: bool = False  # the input was complete already
    start_ns: int = 0
    end_ns: int = 0
    skipped_messages: int = 0  # messages on channels whose definition was lost


def recover(src, dst, *, chunk_size: int | None = None,
            compression: str = "zstd") -> RecoveryReport:
    """Copy every intact record of `src` into a new indexed bag `dst`; returns what was kept."""
    src, dst = Path(src), Path(dst)
    if src.resolve() == dst.resolve():
        raise ValueError("recover writes a new file: output must differ from input")
    report = RecoveryReport()
    kwargs = {} if chunk_size is None else {"chunk_size": chunk_size}
    schemas: dict[int, Schema] = {}
    channel_map: dict[int, int] = {}  # input channel id -> output channel id
    writer = None
    with open(src, "rb") as stream:
        records = iter_records_tolerant(stream)
        first = next(records, None)
        if not isinstance(first, Header):
            raise ValueError(f"{src} is not an MCAP file (no header record)")
        writer = BagWriter(dst, compression=compression, **kwargs)
        try:
            for record in records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    if record.id in channel_map:
                        continue  # channels repeat in the summary of complete files
                    schema = schemas.get(record.schema_id)
                    if schema is None:
                        continue
                    definition = MessageDefinition(
                        schema.name, schema.encoding, bytes(schema.data).decode("utf-8"))
                    meta = dict(record.metadata or {})
                    profiles = meta.get("offered_qos_profiles", "")
                    try:
                        qos_mod.parse_profiles(profiles)
                    except Exception:
                        profiles = "[]"
                    channel_map[record.id] = writer.add_topic(
                        record.topic, schema.name, profiles or "[]",
                        topic_type_hash=meta.get("topic_type_hash", ""),
                        definition=definition, metadata=meta)
                elif isinstance(record, Message):
                    out_id = channel_map.get(record.channel_id)
                    if out_id is None:
                        report.skipped_messages += 1
                        continue
                    writer.write(out_id, record.data, record.log_time, record.publish_time,
                                 record.sequence)
                    report.messages += 1
                    report.start_ns = (record.log_time if report.messages == 1
                                       else min(report.start_ns, record.log_time))
                    report.end_ns = max(report.end_ns, record.log_time)
                elif isinstance(record, Metadata):
                    if record.name != "rosbag2":  # BagWriter writes a fresh, consistent one
                        writer.add_metadata(record.name, record.metadata)
                elif isinstance(record, Attachment):
                    writer.add_attachment(record.name, record.media_type, record.data,
                                          record.create_time, record.log_time)
                elif isinstance(record, Footer):
                    report.had_footer = True
        finally:
            report.counts = writer.close()
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m tfnmpc_ros.bag.recover",
        description="Rewrite a truncated MCAP bag (e.g. recorder killed) into a valid indexed one.")
    parser.add_argument("input", help="possibly truncated .mcap file")
    parser.add_argument("output", help="new .mcap file to write")
    parser.add_argument("--compression", choices=("zstd", "lz4", "none"), default="zstd")
    args = parser.parse_args(argv)
    try:
        report = recover(args.input, args.output, compression=args.compression)
    except (OSError, ValueError) as exc:
        print(f"recover: {exc}", file=sys.stderr)
        return 1
    state = "complete" if report.had_footer else "truncated"
    span = max(0, report.end_ns - report.start_ns) * 1e-9
    print(f"recover: input was {state}; wrote {report.messages} messages over {span:.3f} s "
          f"to {args.output}")
    for topic, count in sorted(report.counts.items()):
        print(f"  {topic}: {count}")
    if report.skipped_messages:
        print(f"  ({report.skipped_messages} messages without a channel definition dropped)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
