"""Following an MCAP log while it is written: a sequential reader over a growing file or a stream (``tail -f``).

Boundary module. The seeking reader (``container.load_content``) starts from the footer, which a log
being recorded does not have yet; ``McapFollower`` instead reads the records in order from the start,
remembers the offset just past the last complete record, and polls for more. Only complete records
count: a chunked file arrives in bursts of a chunk (``writer.CHUNK_SIZE`` before compression), an
unchunked one (rosbag2's ``noChunking: true``) a message at a time. The complete records so far are
kept as a valid MCAP prefix in a private temporary file (``prefix_path``, never the followed file,
which is only ever opened for reading), so the ordinary readers decode a snapshot of the log as it
stands (they salvage a file without a footer up to its last complete record).

The log ends at its footer; ``updates`` also stops after ``idle`` seconds without a new byte (a
stalled or crashed writer), or, for a stream (``-``, stdin), at its end. Every fault is a LogError
with one line naming the source: not an MCAP file, a record whose header cannot be (an unknown
opcode or an absurd length), a file that shrinks (replaced or truncated underneath), a record cut
short when the log ends (``truncated_tail``).
"""

from __future__ import annotations

import os
import select
import shutil
import struct
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from ripcli.errors import LogError
from ripcli.io.mcap.container import MAX_LOG_BYTES, MCAP_MAGIC

RECORD_HEADER = 9             # opcode (u8) + body length (u64 little-endian)
FOOTER = 0x02
MAX_OPCODE = 0x10             # MCAP's records are 0x01..0x10, 0x80..0xff for extensions; others are not records
POLL_INTERVAL = 0.02          # s between reads when nothing new has come
READ_BLOCK = 1 << 20          # bytes read at a time
STDIN = "-"


@dataclass(frozen=True)
class Update:
    """What one poll found: ``records`` new complete records (``bytes_read`` bytes in all so far); ``ended``
    the reason the log ended (``footer``, ``idle``, ``eof``) or None while it goes on."""

    records: int
    bytes_complete: int
    ended: str | None = None


class McapFollower:
    """Follow ``source`` (a path, or ``-`` for stdin) from its start. Use as a context manager."""

    def __init__(self, source: str | os.PathLike[str], *, idle: float | None = 10.0,
                 poll: float = POLL_INTERVAL, clock: Callable[[], float] = time.monotonic,
                 wait_for_file: bool = True, keep_new: bool = False) -> None:
        self.source = str(source)
        self.name = "stdin" if self.source == STDIN else self.source
        self.idle, self.poll, self.clock = idle, poll, clock
        self.wait_for_file = wait_for_file
        self.display: str | None = None  # set for a recorded live source (its URL), named in end_message
        self._handle: IO[bytes] | None = None
        self._fd: int | None = None
        self._buffer = bytearray()   # bytes read past the last complete record
        self._complete = 0           # offset just past the last complete record (the prefix's size)
        self._read = 0               # bytes read from the source
        self._records = 0
        self._footer = False
        self._eof = False
        self._dir: Path | None = None
        self._prefix: IO[bytes] | None = None
        self._new: list[bytes] | None = [] if keep_new else None  # complete records not taken yet

    # -------------------------------------------------------------------------------------- lifetime

    def __enter__(self) -> McapFollower:
        self._dir = Path(tempfile.mkdtemp(prefix="ripcli-follow-"))
        self._prefix = open(self._dir / "prefix.mcap", "wb")  # noqa: SIM115  (closed in __exit__)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._prefix is not None:
            self._prefix.close()
        if self._handle is not None and self.source != STDIN:
            self._handle.close()
        if self._dir is not None:
            shutil.rmtree(self._dir, ignore_errors=True)

    @property
    def prefix_path(self) -> Path:
        """A valid MCAP file of the complete records so far (with the footer once it came)."""
        assert self._dir is not None, "use McapFollower as a context manager"
        return self._dir / "prefix.mcap"

    def take_new(self) -> bytes:
        """The complete records that came since the last call (``keep_new``; the first starts with the magic)."""
        assert self._new is not None, "McapFollower(keep_new=True)"
        records, self._new = b"".join(self._new), []
        return records

    @property
    def bytes_complete(self) -> int:
        return self._complete

    @property
    def footer(self) -> bool:
        return self._footer

    @property
    def truncated_tail(self) -> int:
        """Bytes after the last complete record: a record cut short, when the log ended without a footer."""
        return len(self._buffer)

    # ------------------------------------------------------------------------------------------ reading

    def _open(self) -> bool:
        if self._handle is not None or self._fd is not None:
            return True
        if self.source == STDIN:
            self._fd = sys.stdin.buffer.fileno()
            return True
        try:
            self._handle = open(self.source, "rb")  # noqa: SIM115  read only: the followed file is never written
        except FileNotFoundError:
            if self.wait_for_file:
                return False
            raise LogError(f"{self.name}: no such file") from None
        except OSError as exc:
            raise LogError(f"{self.name}: cannot read ({exc.strerror or exc})") from None
        return True

    def _read_available(self) -> bytes:
        """What the source has now (b"" when nothing new); sets _eof at a stream's end."""
        if not self._open():
            return b""
        if self._fd is not None:
            ready, _, _ = select.select([self._fd], [], [], self.poll)
            if not ready:
                return b""
            data = os.read(self._fd, READ_BLOCK)
            if not data:
                self._eof = True
            return data
        assert self._handle is not None
        try:
            size = os.fstat(self._handle.fileno()).st_size
        except OSError as exc:
            raise LogError(f"{self.name}: cannot read ({exc.strerror or exc})") from None
        if size < self._read:
            raise LogError(f"{self.name}: the file shrank from {self._read} to {size} bytes while followed "
                           f"(replaced or truncated by another program)")
        return self._handle.read(min(READ_BLOCK, size - self._read)) if size > self._read else b""

    def _take_records(self) -> int:
        """Move the complete records at the front of the buffer to the prefix; the count moved."""
        buffer, moved, at = self._buffer, 0, 0
        if self._complete == 0:
            if len(buffer) < len(MCAP_MAGIC):
                if not MCAP_MAGIC.startswith(bytes(buffer)):
                    raise LogError(f"{self.name}: not an MCAP file (starts with {bytes(buffer[:8])!r})")
                return 0
            if not buffer.startswith(MCAP_MAGIC):
                raise LogError(f"{self.name}: not an MCAP file (starts with {bytes(buffer[:8])!r}, not the MCAP magic)")
            at = len(MCAP_MAGIC)
        while not self._footer and len(buffer) - at >= RECORD_HEADER:
            opcode, length = struct.unpack_from("<BQ", buffer, at)
            offset = self._complete + at
            if not (0x01 <= opcode <= MAX_OPCODE or opcode >= 0x80) or length > MAX_LOG_BYTES:
                raise LogError(f"{self.name}: corrupt MCAP at byte {offset} (opcode {opcode:#x}, length {length}): "
                               f"not a record header")
            end = at + RECORD_HEADER + length
            if end > len(buffer):
                break
            if opcode == FOOTER:
                if end + len(MCAP_MAGIC) > len(buffer):
                    break  # the closing magic is still to come
                end += len(MCAP_MAGIC)
                self._footer = True
            at, moved = end, moved + 1
        if at:
            assert self._prefix is not None
            records = bytes(buffer[:at])
            self._prefix.write(records)
            self._prefix.flush()
            if self._new is not None:
                self._new.append(records)
            del buffer[:at]
            self._complete += at
        if self._complete + len(buffer) > MAX_LOG_BYTES:
            raise LogError(f"{self.name}: more than {MAX_LOG_BYTES} bytes; one demonstration is far less")
        return moved

    def poll_once(self) -> Update:
        """Read what has come and take its complete records (no waiting beyond one select on a stream)."""
        data = self._read_available()
        if data:
            self._read += len(data)
            self._buffer += data
        moved = self._take_records()
        self._records += moved
        ended = "footer" if self._footer else "eof" if self._eof else None
        return Update(moved, self._complete, ended)

    def updates(self, abort: Callable[[], str | None] = lambda: None,
                due: Callable[[], bool] = lambda: False) -> Iterator[Update]:
        """An Update each time new complete records came, until the log ends (the last Update says why);
        ``abort()`` returning a message (the source's writer gave up) ends it with that LogError; ``due()``
        returning True asks for an Update of no new records (a consumer that put records off, now ready)."""
        last_data = self.clock()
        while True:
            failure = abort()
            if failure:
                raise LogError(failure)
            before = self._read
            update = self.poll_once()
            if self._read != before:
                last_data = self.clock()
            if update.records or update.ended:
                yield update
                if update.ended:
                    return
                continue
            if due():
                yield Update(0, self._complete)
                continue
            if self.idle is not None and self.clock() - last_data >= self.idle:
                yield Update(0, self._complete, "idle")
                return
            if self._fd is None:
                time.sleep(self.poll)

    def end_message(self, ended: str) -> str | None:
        """One line for a log that ended without its footer (None when it closed properly)."""
        if ended == "footer":
            return None
        why = {"idle": f"no new data for {self.idle:g} s", "eof": "the stream ended",
               "until": "--until reached", "interrupt": "interrupted"}.get(ended, ended)
        if ended in ("until", "interrupt"):
            return None
        if self._complete == 0 and self._handle is None and self._fd is None:
            return f"{self.name}: {why} and the file never appeared"
        if self.display is not None:  # a live server recorded to a file: no footer is expected
            return f"{self.display}: {why}; scored what came" if ended == "idle" else None
        tail = (f"; the last {self.truncated_tail} bytes are a record cut short" if self.truncated_tail else "")
        return (f"{self.name}: {why} before the log's footer (the writer stopped or crashed){tail}; "
                f"scored the {self._complete} bytes of complete records")
