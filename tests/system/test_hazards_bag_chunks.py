"""A ROS 2 bag directory's MCAP storage chunks go through ripcli's bounded decompressor first: rosbags'
own reader decompresses each chunk with no bound (`zstd.decompress(data)`), whatever the chunk claims."""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np
import pytest

from ripcli.errors import LogError
from ripcli.io import mcap as mcap_io
from ripcli.io.mcap.container import MAX_CHUNK_BYTES
from tests.support.make_fixtures import write_ros2_bag
from tests.support.processes import memory_cap

MAGIC = b"\x89MCAP0\r\n"


def zeros_frame(total: int) -> bytes:
    """A zstd frame of ``total`` zero bytes in 128 KiB RLE blocks (4 bytes each), no content size stated."""
    frame = bytearray(struct.pack("<I", 0xFD2FB528)) + bytes([0, (20 - 10) << 3])
    block = 128 * 1024
    sizes = [block] * (total // block) + ([total % block] if total % block else [])
    for i, size in enumerate(sizes):
        frame += (int(i == len(sizes) - 1) | (1 << 1) | (size << 3)).to_bytes(3, "little") + b"\0"
    return bytes(frame)


def record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def string(text: str) -> bytes:
    return struct.pack("<I", len(text)) + text.encode()


def storage_with_chunk(claim: int, records: bytes) -> bytes:
    """An MCAP file (no summary: read sequentially) of a header and one zstd chunk claiming ``claim`` bytes."""
    chunk = struct.pack("<QQQI", 0, 10**9, claim, 0) + string("zstd") + struct.pack("<Q", len(records)) + records
    return (MAGIC + record(0x01, string("ros2") + string("hostile")) + record(0x06, chunk)
            + record(0x0F, struct.pack("<I", 0)) + record(0x02, struct.pack("<QQI", 0, 0, 0)) + MAGIC)


CHUNKS = {  # (claimed uncompressed size, what the frame gives)
    "claims 1000, gives past the chunk limit": (1000, MAX_CHUNK_BYTES + (1 << 20)),
    "claims past the chunk limit": (2**40, 4096),
}


@pytest.mark.parametrize("case", sorted(CHUNKS))
def test_a_bag_directorys_mcap_chunk_is_bounded_before_rosbags_reads_it(tmp_path: Path, case: str) -> None:
    claim, gives = CHUNKS[case]
    bag = write_ros2_bag(tmp_path / "bag", topic="/pose", times_ns=[10**9 + 10**7 * k for k in range(20)],
                         positions=np.zeros((20, 3)), storage="mcap", compression=None, directory=True)
    storage = next(bag.glob("*.mcap"))
    storage.write_bytes(storage_with_chunk(claim, zeros_frame(gives)))
    with memory_cap(512 * 1024**2), warnings.catch_warnings(), pytest.raises(LogError) as caught:
        warnings.simplefilter("ignore")
        mcap_io.read_pose_log(bag)
    message = str(caught.value)
    assert message.startswith(f"{bag}: storage file {storage.name}: a chunk claims {claim} uncompressed bytes"), message
    assert "\n" not in message
