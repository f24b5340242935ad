"""Reading MCAP containers and rosbag2 bags into one ``Content``: schemas, channels, messages, metadata.

Boundary module, no decoding of payloads. ``load_content`` dispatches on what the path holds: a rosbag2
directory or a .db3 file (through ripcli.io.ros2 and rosbags), any storage file zstd-compressed (rosbag2
file compression; ripcli.io.compression bounds it), or an MCAP file, which is read here: the summary and
data-section CRCs checked, chunks walked with struct (fast, bounded, CRC checked), a file without a
usable index read record by record, and a file cut short (no footer) salvaged up to the first record
that does not check out. Only the channels of a known pose or transform type keep their payloads.

A complete, indexed MCAP file is streamed (``_load_indexed_file``): the CRCs are computed over the file
in 1 MiB blocks, and a chunk's messages are kept as the chunk's offset (with their log times), its
payloads read back a chunk at a time when the decoder asks (``Payloads.batches``), so memory does not
grow with the payloads. Any other input (a bag, a compressed or unindexed file, a file cut short) is
read into memory as before.
"""

from __future__ import annotations

import io
import os
import stat
import struct
import zlib
from array import array
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import zstandard
from mcap import records as mcap_records
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema

from ripcli.core.units import NS_PER_S
from ripcli.errors import LogError, first_line
from ripcli.io import protobuf as protobuf_io
from ripcli.io import ros2 as ros2_io
from ripcli.io.compression import MIN_ZSTD_WINDOW, ZSTD_MAGIC, OverCap, unlz4, unzstd, zstd_size_at_most
from ripcli.io.files import read_bounded, read_errors
from ripcli.io.mcap.schemas import FRAME_TRANSFORMS, POSE_IN_FRAME, POSES_IN_FRAME

MCAP_MAGIC = b"\x89MCAP0\r\n"
MAX_LOG_BYTES = 2 * 1024**3  # one demonstration; a 10-minute 1 kHz log is 37 MB
MAX_CHUNK_BYTES = 1024**3    # uncompressed; refuses a chunk header that would allocate without bound

class Payloads:
    """One channel's payloads in file order: held, or read back from their chunk when iterated.

    Sized and iterable like the list it stands for; ``batches()`` gives them a chunk at a time, so a
    decoder never holds more than one chunk's payloads.
    """

    def __init__(self, channel_id: int, read_chunk: Any = None) -> None:
        self._channel_id = channel_id
        self._read_chunk = read_chunk  # chunk offset -> {channel id: (payloads, log times)}
        self._pieces: list[list[bytes] | int] = []
        self._count = 0

    def add_chunk(self, offset: int, count: int) -> None:
        self._pieces.append(offset)
        self._count += count

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[bytes]:
        for batch in self.batches():
            yield from batch

    def __getitem__(self, index: int) -> bytes:
        if index < 0 or index >= self._count:
            raise IndexError(index)
        for batch in self.batches():
            if index < len(batch):
                return batch[index]
            index -= len(batch)
        raise IndexError(index)

    def batches(self) -> Iterator[list[bytes]]:
        for piece in self._pieces:
            yield piece if isinstance(piece, list) else self._read_chunk(piece)[self._channel_id][0]


def payload_batches(payloads: Payloads | list[bytes], size: int = 4096) -> Iterator[list[bytes]]:
    """The payloads a batch at a time: a streamed channel's chunk by chunk, a list in slices of ``size``."""
    if isinstance(payloads, Payloads):
        yield from payloads.batches()
    else:
        for start in range(0, len(payloads), size):
            yield payloads[start:start + size]


@dataclass
class Content:
    """Schemas, channels, wanted messages and metadata of one file, however it was read."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: dict[int, tuple[list[bytes] | Payloads, list[int] | array]]  # channel id -> (payloads, log times)
    metadata: dict[str, dict[str, str]]
    profile: str
    truncated: bool = False
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> messages (from statistics)
    distro: str | None = None  # ROS 2 distribution a bag names (metadata.yaml or the rosbag2 record)
    _decoder: ros2_io.Decoder | None = None
    _protobuf: protobuf_io.Decoder | None = None
    _handle: IO[bytes] | None = None  # a streamed file, open while its payloads may be read back

    def close(self) -> None:
        """Close the streamed file (payloads held in memory stay readable)."""
        if self._handle is not None:
            self._handle.close()
            self._handle = None

    def __enter__(self) -> Content:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def schema_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    def decoder(self, path: Path) -> ros2_io.Decoder:
        """The CDR decoder for this file's ROS 2 types (built once, from the definitions it carries)."""
        if self._decoder is None:
            definitions = [(s.name, s.encoding, bytes(s.data).decode("utf-8", "replace"))
                           for s in self.schemas.values() if s.encoding in ("ros2msg", "ros2idl")]
            distro = self.distro or self.metadata.get("rosbag2", {}).get("ros_distro")
            try:
                self._decoder = ros2_io.Decoder(definitions, distro)
            except ros2_io.MissingRosbags as exc:
                raise LogError(f"{path}: {exc}") from exc
            except ros2_io.Ros2Error as exc:
                raise LogError(f"{path}: {exc}") from exc
        return self._decoder

    def protobuf(self, path: Path, channel: Channel) -> tuple[protobuf_io.Decoder, Schema]:
        """The protobuf decoder (mcap-protobuf-support) and the schema of ``channel``."""
        if self._protobuf is None:
            try:
                self._protobuf = protobuf_io.Decoder()
            except protobuf_io.MissingProtobuf as exc:
                raise LogError(f"{path}: {channel.topic} is {self.schema_name(channel)} in protobuf encoding; "
                               f"{exc}") from exc
        return self._protobuf, self.schemas[channel.schema_id]


ROS2_POSE_TYPES = tuple(ros2_io.POSE_TYPES)
# schema name -> the message encodings read
POSE_SCHEMAS = {POSE_IN_FRAME: ("json", "protobuf"), POSES_IN_FRAME: ("json", "protobuf"),
                **{name: ("cdr",) for name in ROS2_POSE_TYPES}}
TF_SCHEMAS = {FRAME_TRANSFORMS: ("json", "protobuf"), ros2_io.TF_MESSAGE: ("cdr",)}
KNOWN_SCHEMAS = {**POSE_SCHEMAS, **TF_SCHEMAS}
SQLITE_MAGIC = b"SQLite format 3\x00"

def read_log_bytes(path: Path) -> bytes:
    try:
        with read_errors(path, LogError, expected="an MCAP log"):
            data = read_bounded(path, MAX_LOG_BYTES)
    except MemoryError as exc:
        raise LogError(f"{path}: too large to read into memory") from exc
    if data is None:
        raise LogError(f"{path}: over the {MAX_LOG_BYTES // 1024**3} GiB limit for one demonstration "
                       f"log (cut it into one demonstration per file)")
    return data


def _unzstd_file(path: Path, data: bytes) -> bytes:
    """A zstd-compressed storage file (rosbag2 file compression, ``*.mcap.zstd``), bounded: counted
    first (one block in memory), so a frame that inflates past the cap is refused holding nothing."""
    try:
        if zstd_size_at_most(io.BytesIO(data), MAX_LOG_BYTES) > MAX_LOG_BYTES:
            raise LogError(f"{path}: zstd-compressed, and decompresses to over the {MAX_LOG_BYTES}-byte cap "
                           f"for one log")
        out = unzstd(data, MAX_LOG_BYTES)
    except OverCap as exc:
        raise LogError(f"{path}: zstd-compressed, and {exc} for one log") from exc
    except zstandard.ZstdError as exc:
        raise LogError(f"{path}: zstd-compressed, but it does not decompress ({first_line(exc)})") from exc
    if len(out) > MAX_LOG_BYTES:
        raise LogError(f"{path}: zstd-compressed, but it does not decompress (decompresses to over "
                       f"{MAX_LOG_BYTES // 1024**3} GiB)")
    return out


def _bag_content(path: Path, bag: Path) -> Content:
    """A rosbag2 directory or .db3 file through rosbags, as the same Content an MCAP gives."""
    if bag.is_dir():
        for storage in ros2_io.storage_files(bag):
            if storage.name.endswith(".mcap"):
                check_storage_chunks(path, storage)  # rosbags decompresses its chunks without a bound
    try:
        found = ros2_io.read_bag(bag, lambda topic, msgtype: msgtype in KNOWN_SCHEMAS)
    except ros2_io.MissingRosbags as exc:
        raise LogError(f"{path}: {exc}") from exc
    except ros2_io.Ros2Error as exc:
        hint = ros2_io.salvage_hint(bag) if bag.is_dir() else ""
        raise LogError(f"{path}: not a readable rosbag2 bag ({exc}){'; ' + hint if hint else ''}") from exc
    except OSError as exc:
        raise LogError(f"{path}: cannot read the bag ({exc.strerror or exc})") from exc
    content = Content(schemas={}, channels={}, messages={}, metadata={}, profile="ros2", distro=found.distro)
    schema_ids: dict[str, int] = {}
    for topic in found.topics:
        if topic.msgtype not in schema_ids:
            schema_ids[topic.msgtype] = len(schema_ids) + 1
            content.schemas[schema_ids[topic.msgtype]] = Schema(
                id=schema_ids[topic.msgtype], name=topic.msgtype, encoding=topic.encoding,
                data=topic.definition.encode())
        channel_id = len(content.channels) + 1
        content.channels[channel_id] = Channel(id=channel_id, schema_id=schema_ids[topic.msgtype],
                                               topic=topic.topic, message_encoding="cdr", metadata={})
        if topic.payloads:
            content.messages[channel_id] = (topic.payloads, topic.log_times)
    return content


_CHUNK_FIXED = struct.Struct("<QQQI")  # message start and end time, uncompressed size, uncompressed CRC


def check_storage_chunks(path: Path, storage: Path) -> None:
    """LogError naming the bag and its storage file unless every chunk of that MCAP storage file claims
    at most MAX_CHUNK_BYTES and decompresses (through ``_decompress``, bounded by that claim) to exactly
    what it claims: rosbags, which then reads the file, decompresses each chunk without a bound. The
    records are walked from the file one at a time (one chunk in memory); anything else wrong with the
    file is left for rosbags to say."""
    try:
        with storage.open("rb") as handle:
            if handle.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
                return
            while head := handle.read(_RECORD_HEAD.size):
                if len(head) < _RECORD_HEAD.size:
                    return
                opcode, length = _RECORD_HEAD.unpack(head)
                if opcode == Opcode.FOOTER:
                    return
                if opcode != Opcode.CHUNK:
                    handle.seek(length, os.SEEK_CUR)
                    continue
                if length > MAX_LOG_BYTES:
                    raise ValueError(f"a chunk record of {length} bytes, over the {MAX_LOG_BYTES}-byte limit")
                body = handle.read(length)
                if len(body) < length:
                    return
                _check_chunk(body)
    except (ValueError, OverCap, zstandard.ZstdError, RuntimeError, struct.error) as exc:
        raise LogError(f"{path}: storage file {storage.name}: {first_line(exc)}") from exc
    except OSError as exc:
        raise LogError(f"{path}: cannot read the bag's storage file {storage.name} ({exc.strerror or exc})") from exc


def _check_chunk(body: bytes) -> None:
    """ValueError unless a chunk record's body decompresses, within its claim, to the size it claims."""
    size = _CHUNK_FIXED.unpack_from(body)[2]
    at = _CHUNK_FIXED.size
    (name_length,) = struct.unpack_from("<I", body, at)
    compression = bytes(body[at + 4:at + 4 + name_length]).decode("utf-8", "replace")
    at += 4 + name_length
    (records_length,) = struct.unpack_from("<Q", body, at)
    records = memoryview(body)[at + 8:at + 8 + records_length]
    out = _decompress(compression, records, size)
    if len(out) != size:
        raise ValueError(f"a chunk claims {size} uncompressed bytes and decompresses to "
                         f"{'more' if len(out) > size else len(out)}")


def _db3_content(path: Path, data: bytes, *, copy_needed: bool) -> Content:
    """A bare sqlite3 storage file: rosbags opens it by its .db3 name, so a copy gets one if needed."""
    import tempfile

    if not copy_needed and path.suffix.lower() == ".db3":
        return _bag_content(path, path)
    with tempfile.TemporaryDirectory(prefix="ripcli-db3-") as folder:
        copy = Path(folder) / "bag.db3"
        copy.write_bytes(data)
        return _bag_content(path, copy)


_FOOTER_SIZE = 1 + 8 + 20
_DATA_END_SIZE = 1 + 8 + 4


def _footer(data: bytes) -> tuple[int, int, int] | None:
    """(summary_start, summary_offset_start, summary_crc), or None when the file is cut short."""
    if len(data) < 2 * len(MCAP_MAGIC) + _FOOTER_SIZE or not data.endswith(MCAP_MAGIC):
        return None
    at = len(data) - len(MCAP_MAGIC) - _FOOTER_SIZE
    opcode, length = struct.unpack_from("<BQ", data, at)
    if opcode != 0x02 or length != 20:
        return None
    return struct.unpack_from("<QQI", data, at + 9)


def _check_crcs(path: Path, data: bytes, footer: tuple[int, int, int]) -> None:
    """Summary CRC (footer) and data-section CRC (DataEnd); 0 means the writer did not compute one."""
    summary_start, _, summary_crc = footer
    footer_at = len(data) - len(MCAP_MAGIC) - _FOOTER_SIZE
    if summary_crc and summary_start:
        if zlib.crc32(memoryview(data)[summary_start:footer_at + 1 + 8 + 16]) != summary_crc:
            raise LogError(f"{path}: summary CRC mismatch - the file is corrupt (re-record or restore it)")
    data_end_at = (summary_start or footer_at) - _DATA_END_SIZE
    if data_end_at > 0:
        opcode, length, data_crc = struct.unpack_from("<BQI", data, data_end_at)
        if opcode != 0x0F or length != 4:
            raise LogError(f"{path}: no DataEnd record before the summary - the file is corrupt")
        if data_crc and zlib.crc32(memoryview(data)[:data_end_at]) != data_crc:
            raise LogError(f"{path}: data CRC mismatch - the file is corrupt (re-record or restore it)")


def wanted_channel(schemas: Mapping[int, Schema], channel: Channel) -> bool:
    schema = schemas.get(channel.schema_id)
    return schema is not None and schema.name in KNOWN_SCHEMAS


def _read_indexed(data: bytes) -> Content | None:
    """Read a complete file through its summary; None when it has no usable summary."""
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    header = reader.get_header()
    summary = reader.get_summary()
    if summary is None or not summary.channels or not summary.chunk_indexes:
        return None
    content = Content(schemas=dict(summary.schemas), channels=dict(summary.channels), messages={},
                      metadata={}, profile=header.profile)
    if summary.statistics is not None:
        content.counts = dict(summary.statistics.channel_message_counts)
    for record in reader.iter_metadata():
        content.metadata.setdefault(record.name, dict(record.metadata))
    wanted = {c.id for c in content.channels.values() if wanted_channel(content.schemas, c)}
    if wanted:
        for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            _chunk_messages(data, chunk.chunk_start_offset, wanted, content.messages)
    return content


READ_BLOCK = 1 << 20  # bytes: the CRCs of a streamed file are computed a block at a time


def _read_at(handle: IO[bytes], start: int, count: int) -> bytes:
    handle.seek(start)
    return handle.read(max(count, 0))


def _crc_of(handle: IO[bytes], start: int, end: int) -> int:
    """CRC-32 of the file's bytes [start, end) (clamped to the file, as a slice would be)."""
    crc, handle_at = 0, handle.seek(start)
    remaining = end - handle_at
    while remaining > 0:
        block = handle.read(min(READ_BLOCK, remaining))
        if not block:
            break
        crc = zlib.crc32(block, crc)
        remaining -= len(block)
    return crc


def _check_file_crcs(path: Path, handle: IO[bytes], size: int, footer: tuple[int, int, int]) -> None:
    """``_check_crcs`` on an open file, read a block at a time."""
    summary_start, _, summary_crc = footer
    footer_at = size - len(MCAP_MAGIC) - _FOOTER_SIZE
    if summary_crc and summary_start:
        if _crc_of(handle, summary_start, footer_at + 1 + 8 + 16) != summary_crc:
            raise LogError(f"{path}: summary CRC mismatch - the file is corrupt (re-record or restore it)")
    data_end_at = (summary_start or footer_at) - _DATA_END_SIZE
    if data_end_at > 0:
        opcode, length, data_crc = struct.unpack_from("<BQI", _read_at(handle, data_end_at, _DATA_END_SIZE))
        if opcode != 0x0F or length != 4:
            raise LogError(f"{path}: no DataEnd record before the summary - the file is corrupt")
        if data_crc and _crc_of(handle, 0, data_end_at) != data_crc:
            raise LogError(f"{path}: data CRC mismatch - the file is corrupt (re-record or restore it)")


def _chunk_reader(handle: IO[bytes], size: int, wanted: set[int]) -> Any:
    """offset -> {channel id: (payloads, log times)} of the chunk record at that offset of the file."""
    def read(offset: int) -> dict[int, tuple[list[bytes], list[int]]]:
        head = _read_at(handle, offset, _RECORD_HEAD.size)
        _, length = _RECORD_HEAD.unpack_from(head)
        record = head + handle.read(max(min(length, size - offset - _RECORD_HEAD.size), 0))
        found: dict[int, tuple[list[bytes], list[int]]] = {}
        _chunk_messages(record, 0, wanted, found, at_file=offset)
        return found
    return read


def _read_indexed_file(handle: IO[bytes], size: int) -> Content | None:
    """``_read_indexed`` on an open file: each chunk checked once, its messages kept as its offset and
    their log times (the payloads are read back when iterated); None when there is no usable summary."""
    handle.seek(0)
    reader = make_reader(handle, validate_crcs=True)
    header = reader.get_header()
    summary = reader.get_summary()
    if summary is None or not summary.channels or not summary.chunk_indexes:
        return None
    content = Content(schemas=dict(summary.schemas), channels=dict(summary.channels), messages={},
                      metadata={}, profile=header.profile, _handle=handle)
    if summary.statistics is not None:
        content.counts = dict(summary.statistics.channel_message_counts)
    for record in reader.iter_metadata():
        content.metadata.setdefault(record.name, dict(record.metadata))
    wanted = {c.id for c in content.channels.values() if wanted_channel(content.schemas, c)}
    read_chunk = _chunk_reader(handle, size, wanted)
    for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        head = _read_at(handle, chunk.chunk_start_offset, _RECORD_HEAD.size)
        _, length = _RECORD_HEAD.unpack_from(head)
        record = head + handle.read(max(min(length, size - chunk.chunk_start_offset - _RECORD_HEAD.size), 0))
        found: dict[int, tuple[list[bytes], list[int]]] = {}
        _chunk_messages(record, 0, wanted, found, at_file=chunk.chunk_start_offset, payloads=False)
        for channel_id, (_, log_times) in found.items():
            if channel_id not in content.messages:
                content.messages[channel_id] = (Payloads(channel_id, read_chunk), array("Q"))
            payloads, kept_times = content.messages[channel_id]
            payloads.add_chunk(chunk.chunk_start_offset, len(log_times))
            kept_times.extend(log_times)
    return content


def _load_indexed_file(path: Path) -> Content | None:
    """A complete, indexed MCAP file streamed from disk; None for anything else (read into memory)."""
    try:
        handle = path.open("rb")
    except OSError:
        return None  # read_log_bytes says what is wrong
    try:
        info = os.fstat(handle.fileno())
        size = info.st_size
        if not stat.S_ISREG(info.st_mode) or size > MAX_LOG_BYTES or handle.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            handle.close()
            return None
        tail = _read_at(handle, size - 2 * len(MCAP_MAGIC) - _FOOTER_SIZE, 2 * len(MCAP_MAGIC) + _FOOTER_SIZE) \
            if size >= 2 * len(MCAP_MAGIC) + _FOOTER_SIZE else b""
        footer = _footer(tail)
        if footer is None:
            handle.close()
            return None
        _check_file_crcs(path, handle, size, footer)
        content = _read_indexed_file(handle, size)
    except LogError:
        handle.close()
        raise
    except (McapError, ValueError, struct.error, EOFError, RuntimeError, LookupError, zstandard.ZstdError,
            ArithmeticError, TypeError, AttributeError, MemoryError, OSError) as exc:  # as load_content's
        handle.close()
        raise LogError(f"{path}: corrupt MCAP ({first_line(exc)}) - re-record or restore the file") from exc
    if content is None:
        handle.close()
    return content


_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start time, end time, uncompressed size, crc
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time (publish time follows)
_MESSAGE_FIXED = 2 + 4 + 8 + 8


def _decompress(compression: str, raw: bytes | memoryview, size: int) -> bytes:
    """The chunk's records, decompressed to at most ``size + 1`` bytes whatever the frame claims
    (ripcli.io.compression streams them; the caller refuses a length other than ``size``), the zstd
    window bounded by the chunk's own claim too."""
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"a chunk claims {size} uncompressed bytes, over the {MAX_CHUNK_BYTES}-byte limit")
    if compression == "zstd":
        return unzstd(raw, size, max_window_size=max(MIN_ZSTD_WINDOW, size))
    if compression == "lz4":
        return unlz4(raw, size)
    if compression == "":
        return bytes(raw)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _chunk_messages(data: bytes, offset: int, wanted: set[int],
                    out: dict[int, tuple[list[bytes], list[int]]], *, at_file: int | None = None,
                    payloads: bool = True) -> None:
    """Append the wanted messages of the chunk record at ``offset`` of ``data`` (CRC checked) to ``out``.

    ``at_file``: where ``data`` (then one chunk record read from a file) begins in its file, for the
    messages; ``payloads=False`` collects the log times only (the payloads list stays empty).
    The mcap reader's per-record Python parsing costs ~6 us a message; walking the decompressed
    chunk with struct.unpack_from costs well under 1 us, which is what makes 600k samples load fast.
    """
    where = offset if at_file is None else at_file + offset  # the chunk's byte in the file
    opcode, length, _, _, size, crc = _CHUNK_HEAD.unpack_from(data, offset)
    if opcode != 0x06:
        raise ValueError(f"chunk index points at opcode 0x{opcode:02x}, not a chunk")
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"the chunk at byte {where} claims {size} uncompressed bytes")
    at = offset + _CHUNK_HEAD.size
    name_length = int.from_bytes(data[at:at + 4], "little")
    compression = data[at + 4:at + 4 + name_length].decode()
    at += 4 + name_length
    records_length = int.from_bytes(data[at:at + 8], "little")
    at += 8
    if at + records_length > offset + 9 + length or at + records_length > len(data):
        raise ValueError(f"chunk at byte {where} runs past its record")
    records = _decompress(compression, memoryview(data)[at:at + records_length], size)
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise ValueError(f"crc validation failed in the chunk at byte {where}")
    position, end = 0, len(records)
    record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from  # local: the loop's cost
    while position < end:
        opcode, length = record_head(records, position)
        body = position + 9
        position = body + length
        if opcode == 0x05 and length >= _MESSAGE_FIXED:
            channel_id, _, log_time = message_head(records, body)
            if channel_id in wanted:
                kept, log_times = out.get(channel_id) or out.setdefault(channel_id, ([], []))
                if payloads:
                    kept.append(records[body + _MESSAGE_FIXED:position])
                log_times.append(log_time)
        elif opcode not in _IN_CHUNK:  # a chunk holds schemas, channels and messages only
            raise ValueError(f"the chunk at byte {where} holds a record of opcode 0x{opcode:02x}")
    if position != end:
        raise ValueError(f"the last record of the chunk at byte {where} runs past the chunk")


def take_record(content: Content, record: Any) -> Message | None:
    """Put a schema, channel, metadata or header record read in file order into ``content``; a message
    is the caller's to keep or not (returned), any other record is dropped."""
    if isinstance(record, Message):
        return record
    if isinstance(record, Schema):
        content.schemas[record.id] = record
    elif isinstance(record, Channel):
        content.channels[record.id] = record
    elif isinstance(record, Metadata):
        content.metadata.setdefault(record.name, dict(record.metadata))
    elif isinstance(record, Header):
        content.profile = record.profile
    return None


def _read_stream(data: bytes, *, tolerate_truncation: bool) -> Content:
    """Read record by record from the start; with tolerate_truncation (a file with no footer), by
    the strict salvage scan, stopping at the first record that does not check out."""
    content = Content(schemas={}, channels={}, messages={}, metadata={}, profile="")
    records = _salvage_records(data, strict=not tolerate_truncation)
    try:
        for record in records:
            message = take_record(content, record)
            if message is not None:
                channel = content.channels.get(message.channel_id)
                if channel is not None and wanted_channel(content.schemas, channel):
                    bucket = content.messages.setdefault(message.channel_id, ([], []))
                    bucket[0].append(message.data)
                    bucket[1].append(message.log_time)
    except Exception:  # noqa: BLE001 - in a cut-short file any failure marks the end of what is readable
        if not tolerate_truncation:
            raise
        content.truncated = True
    return content


_RECORD_READERS = {  # every top-level record of MCAP v0 but chunks, messages and the two that end it
    Opcode.HEADER: Header.read, Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read, Opcode.MESSAGE_INDEX: mcap_records.MessageIndex.read,
    Opcode.CHUNK_INDEX: mcap_records.ChunkIndex.read, Opcode.ATTACHMENT: mcap_records.Attachment.read,
    Opcode.ATTACHMENT_INDEX: mcap_records.AttachmentIndex.read,
    Opcode.STATISTICS: mcap_records.Statistics.read, Opcode.METADATA_INDEX: mcap_records.MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: mcap_records.SummaryOffset.read,
}
_IN_CHUNK = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read}


def _exact(reader: Any, body: bytes | memoryview, opcode: int) -> Any:
    """The record in ``body``, parsed so that it uses exactly every byte (else ValueError)."""
    stream = ReadDataStream(io.BytesIO(body))
    record = Message.read(stream, len(body)) if opcode == Opcode.MESSAGE else reader(stream)
    if stream.count != len(body):
        raise ValueError(f"record 0x{opcode:02x} does not fill its {len(body)} bytes")
    return record


def _salvage_records(data: bytes, *, strict: bool = False) -> Iterator[Any]:
    """The records of a file cut short, from the start, up to the first one that does not check out.

    A linear scan stricter than the mcap StreamReader: every record must be of a known type and
    parse to exactly its stated length, and a chunk must decompress to its stated size and CRC,
    so a damaged byte ends the scan rather than, say, turning a chunk's opcode into an unknown one
    that a forward-compatible reader would skip (leaving a gap in the samples). The messages
    returned are therefore an exact prefix of the file's.

    ``strict`` reads the data section of a complete file (one with a footer but no usable index)
    the same way, up to its DataEnd: a record that does not check out is a ValueError, and records
    of unknown type are skipped as MCAP asks. (The mcap StreamReader is not used: it decompresses a
    chunk to whatever its zstd frame states, 2 GiB for a 66 KB bomb, then walks the zeros.)
    """
    position = len(MCAP_MAGIC)
    while position + _RECORD_HEAD.size <= len(data):
        opcode, length = _RECORD_HEAD.unpack_from(data, position)
        body_at = position + _RECORD_HEAD.size
        end = body_at + length
        if strict and opcode == Opcode.DATA_END:
            return
        if strict and end > len(data):
            raise ValueError(f"the record at byte {position} runs past the end of the file")
        if strict and opcode not in (*_RECORD_READERS, Opcode.CHUNK, Opcode.MESSAGE):
            position = end
            continue
        if end > len(data) or opcode not in (*_RECORD_READERS, Opcode.CHUNK, Opcode.MESSAGE):
            return  # cut inside this record, the data section ended, or damage
        try:
            records = parse_record(data, position)
        except Exception:  # noqa: BLE001 - whatever a damaged record provokes, it ends the scan
            if strict:
                raise
            return
        yield from records
        position = end
    if strict:
        raise ValueError("the data section has no DataEnd record")


def parse_record(data: bytes, position: int) -> list[Any]:
    """The records of the whole top-level record at ``position`` of ``data``: a chunk's schemas, channels
    and messages (all checked before any is given), or the one record, parsed to exactly its length
    (ValueError, struct.error or the mcap reader's error where it does not check out)."""
    opcode, length = _RECORD_HEAD.unpack_from(data, position)
    if opcode == Opcode.CHUNK:
        return list(_salvage_chunk(data, position))
    if opcode not in _RECORD_READERS and opcode != Opcode.MESSAGE:
        raise ValueError(f"opcode {opcode:#x} is not a record of the data section")
    body_at = position + _RECORD_HEAD.size
    return [_exact(_RECORD_READERS.get(opcode), memoryview(data)[body_at:body_at + length], opcode)]


def _salvage_chunk(data: bytes, offset: int) -> Iterator[Any]:
    """The schemas, channels and messages of the chunk at ``offset``, all checked before any is given."""
    opcode, length, _, _, size, crc = _CHUNK_HEAD.unpack_from(data, offset)
    at = offset + _CHUNK_HEAD.size
    name_length = int.from_bytes(data[at:at + 4], "little")
    compression = bytes(data[at + 4:at + 4 + name_length]).decode()
    at += 4 + name_length
    records_length = int.from_bytes(data[at:at + 8], "little")
    at += 8
    if at + records_length != offset + _RECORD_HEAD.size + length or size > MAX_CHUNK_BYTES:
        raise ValueError("chunk fields disagree with its length")
    records = _decompress(compression, memoryview(data)[at:at + records_length], size)
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise ValueError("chunk CRC mismatch")
    out, position = [], 0
    while position < len(records):
        opcode, length = _RECORD_HEAD.unpack_from(records, position)
        body_at = position + _RECORD_HEAD.size
        position = body_at + length
        if position > len(records) or opcode not in (*_IN_CHUNK, Opcode.MESSAGE):
            raise ValueError("a record in the chunk does not check out")
        out.append(_exact(_IN_CHUNK.get(opcode), memoryview(records)[body_at:position], opcode))
    return iter(out)


def load_content(path: Path, *, salvage: bool) -> Content:
    if ros2_io.is_bag_directory(path):
        return _bag_content(path, path)
    streamed = _load_indexed_file(path)
    if streamed is not None:
        return streamed
    data = read_log_bytes(path)
    compressed = data.startswith(ZSTD_MAGIC)
    if compressed:
        data = _unzstd_file(path, data)
    if data.startswith(SQLITE_MAGIC):
        return _db3_content(path, data, copy_needed=compressed)
    if compressed and not data.startswith(MCAP_MAGIC):
        raise LogError(f"{path}: zstd-compressed, but it does not decompress to an MCAP or sqlite3 bag "
                       f"(starts with {data[:8]!r})")
    if not data.startswith(MCAP_MAGIC):
        raise LogError(f"{path}: not an MCAP file (starts with {data[:8]!r}, not the MCAP magic)")
    footer = _footer(data)
    try:
        if footer is not None:
            _check_crcs(path, data, footer)
            content = _read_indexed(data)
            if content is not None:
                return content
            return _read_stream(data, tolerate_truncation=False)
        content = _read_stream(data, tolerate_truncation=True)
    except LogError:
        raise
    except (McapError, ValueError, struct.error, EOFError, RuntimeError, LookupError, zstandard.ZstdError,
            ArithmeticError, TypeError, AttributeError, MemoryError) as exc:  # anything a crafted file provokes
        raise LogError(f"{path}: corrupt MCAP ({first_line(exc)}) - re-record or restore the file") from exc
    content.truncated = True
    if not any(content.messages.get(c.id) for c in content.channels.values()
               if content.schema_name(c) in POSE_SCHEMAS):
        raise LogError(f"{path}: truncated MCAP (no footer) with no complete chunk of pose samples - "
                       f"nothing can be recovered (re-record it)")
    if not salvage:
        raise LogError(f"{path}: truncated MCAP (no footer) - {_recoverable(content)} are readable; "
                       f"salvage them with `ripcli record replay {path} -o FIXED.mcap`")
    return content


def _recoverable(content: Content) -> str:
    pose = [c for c in content.channels.values() if content.schema_name(c) in POSE_SCHEMAS]
    counts = [len(content.messages.get(c.id, ([], []))[1]) for c in pose]
    total = sum(counts)
    if total == 0:
        return "no pose samples"
    times = [t for c in pose for t in content.messages.get(c.id, ([], []))[1]]
    return f"{total} pose samples over {(max(times) - min(times)) / NS_PER_S:.3f} s"

