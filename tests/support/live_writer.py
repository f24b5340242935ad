"""A recorder in another process: re-writes an MCAP log's messages with the ``mcap`` writer at the log's own rate.

    python -m tests.support.live_writer SOURCE.mcap TARGET.mcap [--unchunked] [--chunk-size B] [--speed X]
        [--crash-after N] [--cut-after N] [--stall-after N --stall S] [--stdout]

Messages are written in log-time order, each when its log time comes (divided by ``--speed``), flushed
as they are written (a chunked writer flushes a chunk when it is full). Faults: ``--crash-after N``
exits without the footer after N messages (a killed recorder: the open chunk is lost); ``--cut-after
N`` also writes the first half of one more record (a record cut short) before exiting;
``--stall-after N`` pauses S seconds. ``--stdout`` writes the stream to stdout instead of TARGET.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer


class _Counted:
    """A pipe as the writer wants a stream: it asks where it is (tell) for its indexes."""

    def __init__(self, raw) -> None:
        self.raw, self.position = raw, 0

    def write(self, data: bytes) -> int:
        self.raw.write(data)
        self.position += len(data)
        return len(data)

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        self.raw.flush()


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("source")
    parser.add_argument("target")
    parser.add_argument("--unchunked", action="store_true")
    parser.add_argument("--chunk-size", type=int, default=4096)
    parser.add_argument("--speed", type=float, default=1.0)
    parser.add_argument("--crash-after", type=int, default=None)
    parser.add_argument("--cut-after", type=int, default=None)
    parser.add_argument("--stall-after", type=int, default=None)
    parser.add_argument("--stall", type=float, default=0.0)
    parser.add_argument("--stdout", action="store_true")
    parser.add_argument("--ready", default=None, help="a file to create once the header is written")
    args = parser.parse_args(argv)
    with open(args.source, "rb") as handle:
        reader = make_reader(handle)
        header = reader.get_header()
        metadata = list(reader.iter_metadata())
        messages = list(reader.iter_messages(log_time_order=True))
    stream = _Counted(sys.stdout.buffer) if args.stdout else open(args.target, "wb")  # noqa: SIM115
    writer = Writer(stream, chunk_size=args.chunk_size, compression=CompressionType.ZSTD,
                    index_types=IndexType.ALL, use_chunking=not args.unchunked, enable_crcs=True)
    writer.start(profile=header.profile, library="live_writer")
    for record in metadata:
        writer.add_metadata(record.name, record.metadata)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    stream.flush()
    if args.ready:
        open(args.ready, "w").close()
    start_wall, start_log = time.monotonic(), messages[0][2].log_time if messages else 0
    for count, (schema, channel, message) in enumerate(messages):
        if count == args.crash_after:
            stream.flush()
            os._exit(0)
        if count == args.cut_after:
            stream.flush()
            stream.write(b"\x05" + (200).to_bytes(8, "little") + b"\x00" * 50)  # a message record cut short
            stream.flush()
            os._exit(0)
        if count == args.stall_after:
            time.sleep(args.stall)
            start_wall += args.stall
        due = start_wall + (message.log_time - start_log) / 1e9 / args.speed
        delay = due - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        if schema is not None and schema.id not in schema_ids:
            schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
        if channel.id not in channel_ids:
            channel_ids[channel.id] = writer.register_channel(channel.topic, channel.message_encoding,
                                                              schema_ids.get(channel.schema_id, 0),
                                                              dict(channel.metadata))
        writer.add_message(channel_ids[channel.id], message.log_time, message.data, message.publish_time,
                           message.sequence)
        stream.flush()
    writer.finish()
    stream.flush()
    if not args.stdout:
        stream.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
