"""Bounded decompression: every zstd and lz4 input ripcli reads goes through here.

Boundary helper (zstandard, and lz4 for lz4 MCAP chunks, imported when first needed). A compressed
input says how large it will be, and a crafted one lies: ``ZstdDecompressor.decompress`` allocates the
content size a frame header states, whatever ``max_output_size`` says (a 66 KB frame stating 2 GiB took
2 GiB). So every path here stream-decompresses and stops one byte past its cap: the caller gets at
most ``limit + 1`` bytes and refuses more than ``limit``.
"""

from __future__ import annotations

from typing import BinaryIO

from ripcli.io.files import READ_BLOCK, read_at_most

ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"  # a zstd frame's first bytes; never a CDR encapsulation header (00 0x)
MIN_ZSTD_WINDOW = 1 << 23  # 8 MiB: what the zstd format asks every decoder to support


def unzstd(data: bytes | memoryview, limit: int, *, max_window_size: int = 0) -> bytes:
    """The zstd frames in ``data`` decompressed, at most ``limit + 1`` bytes of them (ZstdError if damaged,
    OverCap if the first frame states more than ``limit`` bytes).

    ``max_window_size`` bounds the window a frame may ask for (0: zstd's default limit). A frame cut
    short gives what it holds.
    """
    import zstandard  # the mcap package's dependency

    claimed = stated_size(data)
    if claimed > limit:  # said before a byte is made: the caller's "over the cap" at once
        raise OverCap(f"its zstd frame states {claimed} bytes of content, over the {limit}-byte cap")
    reader = zstandard.ZstdDecompressor(max_window_size=max_window_size).stream_reader(data)
    return read_at_most(reader.read, limit + 1)


class OverCap(ValueError):
    """A compressed input whose own header states more bytes than the caller's cap."""


def stated_size(data: bytes | memoryview) -> int:
    """The content size the first zstd frame's header states (-1 when it states none or is unreadable)."""
    import zstandard

    try:
        size = zstandard.frame_content_size(bytes(data[:18]))
    except zstandard.ZstdError:
        return -1
    return size if size >= 0 else -1


def unlz4(data: bytes | memoryview, limit: int) -> bytes:
    """An lz4 frame decompressed, at most ``limit + 1`` bytes of it."""
    import lz4.frame  # the mcap package's optional dependency; only lz4 chunks need it

    return lz4.frame.LZ4FrameDecompressor().decompress(bytes(data), max_length=limit + 1)


def zstd_size_at_most(handle: BinaryIO, limit: int) -> int:
    """How many bytes the zstd frames read from ``handle`` decompress to, counted in blocks and thrown
    away (memory: one block), stopping at ``limit + 1``: the check of a file another library will
    decompress without a bound (rosbags' file-compressed bag storage). ZstdError if damaged."""
    import zstandard

    head = handle.read(18)
    if stated_size(head) > limit:
        return stated_size(head)
    handle.seek(0)
    reader = zstandard.ZstdDecompressor().stream_reader(handle)
    total = 0
    while total <= limit:
        block = reader.read(min(READ_BLOCK, limit + 1 - total))
        if not block:
            break
        total += len(block)
    return total
