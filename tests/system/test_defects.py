"""Defects found by probing the CLI as a hostile user (issue 10), each pinned by a test that failed before.

Every test runs the real command -- in a subprocess where the old behaviour was a hang, a kernel
kill or machine-sized memory, so that a regression fails here instead of taking the suite down
(each such subprocess runs with a 4 GiB address-space limit and a timeout). The numbered sections
follow the issue; docs/reliability.md says which promise each one holds.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import os
import re
import shutil
import signal
import socket
import stat
import struct
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import lz4.frame
import numpy as np
import pytest
import zstandard
from click.testing import CliRunner, Result
from mcap.data_stream import RecordBuilder
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Message, Schema
from mcap.writer import IndexType, Writer

from ripcli.cli import cli
from ripcli.errors import LogError, ModelFileError, SceneError, TraceError
from ripcli.io import csv_trace as csv_io
from ripcli.io import mcap as mcap_io
from ripcli.io import scene
from ripcli.io.model_file import load_model
from tests.support.environment import RIPCLI
from tests.support.processes import StillRunning, measured_run, memory_cap

ROOT = Path(__file__).resolve().parents[2]
LOGS = sorted((ROOT / "fixtures" / "line-drawing").glob("demo-*.mcap"))
SCENE = ROOT / "fixtures" / "scenes" / "line-drawing-new.json"
ADDRESS_SPACE = 4 * 1024**3  # a regression must fail the test, not exhaust the machine


def invoke(*args: object) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args])


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@contextlib.contextmanager
def deadline(seconds: int) -> Iterator[None]:
    """Fail, rather than hang, an in-process call that once looped (SIGALRM; main thread only)."""
    def expire(signum: int, frame: object) -> None:
        raise TimeoutError(f"still running after {seconds} s")
    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


@dataclass(frozen=True)
class Run:
    code: int
    stdout: str
    stderr: str
    seconds: float       # wall clock
    cpu_seconds: float   # user + system of the command alone (wait4)
    peak_rss: int        # bytes, of the command alone (wait4)

    @property
    def lines(self) -> list[str]:
        return [line for line in self.stderr.splitlines() if line.strip()]


def run_measured(args: list[object], tmp_path: Path, *, timeout: float = 60.0) -> Run:
    """The installed ripcli in a subprocess, with its own CPU time and peak RSS (tests.support.processes)."""
    started = time.perf_counter()
    try:
        run = measured_run([*RIPCLI, *args], address_space=ADDRESS_SPACE, timeout=timeout)
    except StillRunning as exc:
        pytest.fail(f"ripcli {exc}")
    return Run(run.code, run.stdout.decode(errors="replace"), run.stderr.decode(errors="replace"),
               time.perf_counter() - started, run.cpu_seconds, run.peak_rss)


@pytest.fixture(scope="module")
def model(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("model") / "model.json"
    made = invoke("-q", "characterise", *LOGS, "-o", path, "--iterations", "2", "--em-iterations", "20")
    assert made.exit_code == 0, made.output
    return path


def write_trace(path: Path, rows: list[tuple[float, ...]], header: str = "t,x,y") -> Path:
    path.write_text(header + "\n" + "\n".join(",".join(repr(v) for v in row) for row in rows) + "\n")
    return path


# ----------------------------------------------------- 1. a library's warning hung the CLI (growing memory)
def test_a_missing_glyph_warning_is_one_line_and_the_plot_of_a_cjk_fiducial_succeeds(tmp_path: Path) -> None:
    """matplotlib warns for each glyph DejaVu Sans lacks; showing that warning inside the
    recording context appended it to the list being shown, forever (~57 MB/s)."""
    trace = write_trace(tmp_path / "trace.csv", [(0.0, 0.0, 0.0), (0.1, 0.01, 0.01), (0.2, 0.02, 0.01),
                                                 (0.3, 0.03, 0.0)])
    (tmp_path / "trace.fiducials.json").write_text(json.dumps({"fiducials": {"墨杯": [0.1, 0.0]}}))
    assert invoke("-q", "record", "replay", trace, "-o", tmp_path / "u.mcap").exit_code == 0
    run = run_measured(["plot", tmp_path / "u.mcap", "--kind", "demos", "-o", tmp_path / "u.png"], tmp_path)
    assert run.code == 0, run.stderr
    assert (tmp_path / "u.png").read_bytes().startswith(b"\x89PNG")
    warned = [line for line in run.lines if line.startswith("ripcli: warning: ")]
    assert warned and all("missing from font" in line for line in warned), run.stderr
    assert len(warned) == len(set(warned)) <= 2  # one line per missing glyph (墨, 杯), each once
    assert all(line.startswith(("ripcli: warning: ", "wrote ")) for line in run.lines), run.stderr


def test_a_numpy_overflow_warning_is_one_line_and_the_command_ends(tmp_path: Path) -> None:
    """Positions near 1e300 m overflow numpy's arithmetic (RuntimeWarning) in characterise."""
    logs = []
    for i in range(2):
        rows = [(0.0, 1e300, 0.0), (0.1, -1e300, 0.01 * (i + 1)), (0.2, 1e300, 0.01), (0.3 + 0.05 * i, 0.03, 0.0)]
        trace = write_trace(tmp_path / f"big{i}.csv", rows)
        assert invoke("-q", "record", "replay", trace, "-o", tmp_path / f"big{i}.mcap").exit_code == 0
        logs.append(tmp_path / f"big{i}.mcap")
    run = run_measured(["characterise", *logs, "-o", tmp_path / "m.json"], tmp_path)
    foreign = [line for line in run.lines if line.startswith("ripcli: warning: RuntimeWarning: overflow")]
    assert len(foreign) == len(set(foreign)) >= 1, run.stderr
    assert "Traceback" not in run.stderr and run.code in (0, 1)


def test_foreign_warnings_are_shown_once_each_as_one_printable_line() -> None:
    """The shell's warning router, on a library warning repeated, one with a newline and an
    escape, and ripcli's own (shown every time)."""
    from ripcli.cli.common import shown_warnings
    from ripcli.errors import RipcliWarning

    @cli.command("warn-test-only", hidden=True)
    def noisy() -> None:
        with shown_warnings():
            # three places, so the "default" action's once-per-location registry lets all through
            warnings.warn("Glyph 22696 missing", UserWarning, stacklevel=1)
            warnings.warn("Glyph 22696 missing", UserWarning, stacklevel=1)
            warnings.warn("Glyph 22696 missing", UserWarning, stacklevel=1)
            warnings.warn("two\nlines \x1b[2J", RuntimeWarning, stacklevel=1)
            warnings.warn("ours", RipcliWarning, stacklevel=1)
            warnings.warn("ours", RipcliWarning, stacklevel=1)

    try:
        with deadline(20):
            result = invoke("warn-test-only")
    finally:
        cli.commands.pop("warn-test-only")
    assert result.exit_code == 0, result.output
    lines = result.stderr.splitlines()
    assert [line.split(" (")[0] for line in lines] == [
        "ripcli: warning: UserWarning: Glyph 22696 missing",
        "ripcli: warning: RuntimeWarning: two lines \\x1b[2J",
        "ripcli: warning: ours", "ripcli: warning: ours"]
    assert re.fullmatch(rf".* \({Path(__file__).name}:\d+\)", lines[0]), lines[0]


# ------------------------------------------------------------- 2. -o of the wrong kind replaced the file
@pytest.mark.parametrize(("command", "target", "fragment"), [
    ("characterise", "c.mcap", "c.mcap: unsupported model format (.mcap); use .json."),
    ("record replay", "model.json", "model.json: unsupported log format (.json); use .mcap."),
    ("reproduce", "path.png", "path.png: unsupported output format (.png); use .csv, .json or .mcap."),
    ("plot", "figure.json", "figure.json: unsupported figure format (.json); use .png or .svg."),
])
def test_output_of_the_wrong_kind_is_refused_and_the_file_kept(model: Path, tmp_path: Path, command: str,
                                                               target: str, fragment: str) -> None:
    victim = tmp_path / target
    shutil.copyfile(LOGS[0] if target.endswith(".mcap") else model, victim)
    if target.endswith(".png"):
        victim.write_bytes(b"\x89PNG a figure")
    before = digest(victim)
    args = {
        "characterise": ["characterise", *LOGS[:2], "-o", victim],
        "record replay": ["record", "replay", ROOT / "fixtures" / "trace.csv", "-o", victim],
        "reproduce": ["reproduce", model, "--fiducials", SCENE, "-o", victim],
        "plot": ["plot", *LOGS[:1], "--kind", "demos", "-o", victim],
    }[command]
    result = invoke(*args)
    assert result.exit_code == 1, result.output
    assert result.stderr.strip() == f"ripcli: error: {tmp_path}/{fragment}"
    assert digest(victim) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == [target]  # and no temporary file


# ------------------------------------------------------------- 3. -o replaced device nodes and FIFOs
def _mknod(path: Path, kind: int, device: tuple[int, int]) -> Path:
    try:
        os.mknod(path, kind | 0o666, os.makedev(*device))
    except PermissionError:
        pytest.skip("mknod needs root (CAP_MKNOD)")
    return path


def test_a_character_device_stays_a_device(model: Path, tmp_path: Path) -> None:
    """A private null device (1, 3) in tmp_path, never the real /dev: written through, no rename."""
    for name, args in [("null", ["characterise", *LOGS[:2], "--iterations", "1", "--em-iterations", "5"]),
                       ("null.mcap", ["record", "replay", ROOT / "fixtures" / "trace.csv"]),
                       ("null.csv", ["reproduce", model, "--fiducials", SCENE])]:
        node = _mknod(tmp_path / name, stat.S_IFCHR, (1, 3))
        result = invoke("-q", *args, "-o", node)
        assert result.exit_code == 0, result.output
        assert stat.S_ISCHR(node.lstat().st_mode) and node.lstat().st_rdev == os.makedev(1, 3), name
    assert sorted(p.name for p in tmp_path.iterdir()) == ["null", "null.csv", "null.mcap"]


def _read_fifo(fifo: Path, into: list[bytes]) -> threading.Thread:
    def drain() -> None:
        with fifo.open("rb") as handle:
            into.append(handle.read())
    thread = threading.Thread(target=drain, daemon=True)
    thread.start()
    return thread


def test_a_fifo_and_a_symlink_to_it_stay_and_carry_the_output(tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    link = tmp_path / "model.json"
    link.symlink_to(fifo)
    received: list[bytes] = []
    reader = _read_fifo(fifo, received)
    result = invoke("-q", "characterise", *LOGS[:2], "-o", link, "--iterations", "1", "--em-iterations", "5")
    reader.join(timeout=30)
    assert result.exit_code == 0, result.output
    assert stat.S_ISFIFO(fifo.lstat().st_mode) and link.is_symlink()
    copy = tmp_path / "received.json"
    copy.write_bytes(received[0])
    assert load_model(copy).name == "model"
    # an MCAP log through a FIFO: a complete file the official reader takes
    received.clear()
    reader = _read_fifo(fifo, received)
    (tmp_path / "log.mcap").symlink_to(fifo)
    assert invoke("-q", "record", "replay", ROOT / "fixtures" / "trace.csv", "-o", tmp_path / "log.mcap",
                  "--fiducials", ROOT / "fixtures" / "trace.fiducials.json").exit_code == 0
    reader.join(timeout=30)
    assert stat.S_ISFIFO(fifo.lstat().st_mode)
    assert sum(1 for _ in make_reader(io.BytesIO(received[0]), validate_crcs=True).iter_messages()) > 10


def test_block_devices_and_sockets_are_refused(tmp_path: Path) -> None:
    """Major 240 is for local/experimental use: no driver behind it, so nothing could be written."""
    block = _mknod(tmp_path / "disk.json", stat.S_IFBLK, (240, 0))
    result = invoke("characterise", *LOGS[:2], "-o", block)
    assert result.exit_code == 1
    assert result.stderr.strip() == (f"ripcli: error: {block}: is a block device; ripcli writes regular files, "
                                     f"character devices and FIFOs only (give a file name).")
    assert stat.S_ISBLK(block.lstat().st_mode)
    sock_path = tmp_path / "s.mcap"
    server = socket.socket(socket.AF_UNIX)
    try:
        server.bind(str(sock_path))
        result = invoke("record", "replay", ROOT / "fixtures" / "trace.csv", "-o", sock_path)
    finally:
        server.close()
    assert result.exit_code == 1 and f"{sock_path}: is a socket" in result.stderr
    assert stat.S_ISSOCK(sock_path.lstat().st_mode)


def test_a_failed_command_sends_nothing_to_a_fifo(tmp_path: Path) -> None:
    """The output is collected first: a command that fails half-way writes no partial model."""
    fifo = tmp_path / "m.json"
    os.mkfifo(fifo)
    result = invoke("characterise", LOGS[0], "-o", fifo)  # one demonstration: refused
    assert result.exit_code == 1 and "at least 2 demonstrations" in result.stderr
    reader_fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # would see data had any been written
    try:
        assert os.read(reader_fd, 10) == b""
    finally:
        os.close(reader_fd)


# ------------------------------------------------------------------------- 4. decompression bombs
BOMB_BYTES = 2 * 1024**3


def zstd_rle_frame(total: int, *, single_segment: bool) -> bytes:
    """A zstd frame stating ``total`` bytes of content, made of 128 KiB RLE blocks of zeros
    (4 bytes each): 2 GiB in 64 KB. Single-segment frames also declare a window of ``total``."""
    frame = bytearray(struct.pack("<I", 0xFD2FB528))
    if single_segment:
        frame.append(0b1110_0000)          # 8-byte content size, single segment
    else:
        frame += bytes([0b1100_0000, (20 - 10) << 3])  # 8-byte content size; window 1 MiB
    frame += struct.pack("<Q", total)
    block = 128 * 1024
    sizes = [block] * (total // block) + ([total % block] if total % block else [])
    for i, size in enumerate(sizes):
        last = int(i == len(sizes) - 1)
        frame += (last | (1 << 1) | (size << 3)).to_bytes(3, "little") + b"\0"  # RLE block of one byte
    return bytes(frame)


def lz4_zeros_frame(total: int) -> bytes:
    compressor = lz4.frame.LZ4FrameCompressor(content_checksum=False)
    parts, zeros = [compressor.begin(source_size=total)], bytes(1 << 24)
    for _ in range(total // len(zeros)):
        parts.append(compressor.compress(zeros))
    return b"".join(parts + [compressor.flush()])


def bomb_log(compression: str, frame: bytes, claimed: int, layout: str) -> bytes:
    """An MCAP without CRCs whose one chunk claims ``claimed`` uncompressed bytes around ``frame``.

    layout "cut": magic, header, the chunk (no footer: the salvage scan); "indexed": a complete
    file whose summary indexes the chunk, after a real chunk of pose samples; "unindexed": the
    same with no chunk index (read record by record).
    """
    out = RecordBuilder()
    out.write(mcap_io.MCAP_MAGIC)
    Header(profile="", library="bomb").write(out)
    schema = Schema(id=1, name=mcap_io.POSE_IN_FRAME, encoding="jsonschema", data=b"{}")
    channel = Channel(id=1, topic=mcap_io.POSE_TOPIC, message_encoding="json", schema_id=1, metadata={})
    chunks = []
    if layout != "cut":
        inner = RecordBuilder()
        schema.write(inner)
        channel.write(inner)
        for i in range(5000):
            t = 1_000_000_000 + i * 1_000_000
            payload = (f'{{"timestamp":{{"sec":1,"nsec":{i * 1_000_000}}},"frame_id":"world","pose":{{"position":'
                       f'{{"x":{i / 1e4!r},"y":0.0,"z":0.0}},"orientation":{{"x":0,"y":0,"z":0,"w":1}}}}}}')
            Message(channel_id=1, sequence=i, log_time=t, publish_time=t, data=payload.encode()).write(inner)
        records = inner.end()
        chunks.append((Chunk(compression="", data=records, message_start_time=1_000_000_000,
                             message_end_time=5_999_000_000, uncompressed_crc=0,
                             uncompressed_size=len(records)), 1_000_000_000))
    chunks.append((Chunk(compression=compression, data=frame, message_start_time=6_000_000_000,
                         message_end_time=6_000_000_000, uncompressed_crc=0, uncompressed_size=claimed),
                   6_000_000_000))
    indexes = []
    for chunk, start in chunks:
        offset = out.count
        chunk.write(out)
        indexes.append(ChunkIndex(chunk_length=out.count - offset, chunk_start_offset=offset,
                                  compression=chunk.compression, compressed_size=len(chunk.data),
                                  message_end_time=chunk.message_end_time, message_index_length=0,
                                  message_index_offsets={}, message_start_time=start,
                                  uncompressed_size=chunk.uncompressed_size))
    if layout == "cut":
        return out.end()
    DataEnd(data_section_crc=0).write(out)
    summary_start = out.count
    schema.write(out)
    channel.write(out)
    if layout == "indexed":
        for index in indexes:
            index.write(out)
    Footer(summary_start=summary_start, summary_offset_start=0, summary_crc=0).write(out)
    out.write(mcap_io.MCAP_MAGIC)
    return out.end()


BOMBS = {  # name -> (compression, frame builder, claimed size)
    "zstd 2 GiB claiming 1000": ("zstd", lambda: zstd_rle_frame(BOMB_BYTES, single_segment=False), 1000),
    "zstd 2 GiB single segment": ("zstd", lambda: zstd_rle_frame(BOMB_BYTES, single_segment=True), 1000),
    "zstd claiming 2^40": ("zstd", lambda: zstd_rle_frame(BOMB_BYTES, single_segment=False), 2**40),
    "lz4 512 MiB claiming 1000": ("lz4", lambda: lz4_zeros_frame(512 * 1024**2), 1000),
}


@pytest.fixture(scope="module")
def frames() -> dict[str, bytes]:
    return {name: build() for name, (_, build, _) in BOMBS.items()}


def test_the_bomb_frames_are_what_they_claim(frames: dict[str, bytes]) -> None:
    assert len(frames["zstd 2 GiB claiming 1000"]) < 70_000
    assert zstandard.frame_content_size(frames["zstd 2 GiB claiming 1000"]) == BOMB_BYTES
    head = zstandard.ZstdDecompressor().stream_reader(frames["zstd 2 GiB claiming 1000"]).read(1 << 20)
    assert head == bytes(1 << 20)  # it does inflate: zeros, as far as one cares to read
    assert lz4.frame.get_frame_info(frames["lz4 512 MiB claiming 1000"])["content_size"] == 512 * 1024**2


@pytest.mark.parametrize("layout", ["cut", "indexed", "unindexed"])
@pytest.mark.parametrize("bomb", sorted(BOMBS))
def test_a_decompression_bomb_fails_fast_in_the_readers(frames: dict[str, bytes], tmp_path: Path,
                                                        bomb: str, layout: str) -> None:
    """Both log readers, on every path (salvage scan, index, record by record): an error in < 2 s."""
    compression, _, claimed = BOMBS[bomb]
    path = tmp_path / "bomb.mcap"
    path.write_bytes(bomb_log(compression, frames[bomb], claimed, layout))
    for read in (mcap_io.read_pose_log, mcap_io.read_demonstration):
        started = time.process_time()  # CPU time: a loaded machine does not stretch it (deadline: wall)
        with memory_cap(), deadline(20), warnings.catch_warnings(), pytest.raises(LogError) as caught:
            warnings.simplefilter("ignore")
            read(path)
        assert time.process_time() - started < 2.0, (read.__name__, time.process_time() - started)
        assert str(caught.value).startswith(f"{path}: ") and "Memory" not in str(caught.value), caught.value
        if layout == "cut":
            assert "nothing can be recovered" in str(caught.value)
        else:
            assert "corrupt MCAP" in str(caught.value)


@pytest.mark.parametrize("layout", ["cut", "unindexed"])  # the issue's two files; "indexed" in-process above
def test_a_decompression_bomb_costs_recognise_and_replay_little(model: Path, frames: dict[str, bytes],
                                                                tmp_path: Path, layout: str) -> None:
    """The issue's figures: 2.2 GB and 422 s (recognise), a hang (record replay). Now one line,
    exit 1, under 300 MB peak and 2 s of the command's own CPU time."""
    bomb = "zstd 2 GiB claiming 1000"
    path = tmp_path / "bomb.mcap"
    path.write_bytes(bomb_log("zstd", frames[bomb], 1000, layout))
    for args in (["recognise", path, "-m", model], ["record", "replay", path, "-o", tmp_path / "out.mcap"]):
        run = run_measured(args, tmp_path)
        assert run.code == 1, run.stderr
        errors = [line for line in run.lines if line.startswith("ripcli: error: ")]
        assert errors and errors[0].startswith(f"ripcli: error: {path}: "), run.stderr
        assert run.peak_rss < 300 * 1024**2, f"{args[0]}: peak RSS {run.peak_rss / 1024**2:.0f} MB"
        assert run.cpu_seconds < 2.0 + startup_cpu(tmp_path), f"{args[0]}: {run.cpu_seconds:.2f} s of CPU"
    assert not (tmp_path / "out.mcap").exists()


_STARTUP: list[float] = []


def startup_cpu(tmp_path: Path) -> float:
    """The CPU time ripcli takes to start and fail on a missing file (imports), measured once."""
    if not _STARTUP:
        _STARTUP.append(run_measured(["recognise", tmp_path / "absent.mcap", "-m", tmp_path / "absent.json"],
                                     tmp_path).cpu_seconds)
    return _STARTUP[0]


def test_a_log_reads_under_an_address_space_limit() -> None:
    """Found while building the caps above: reading a 35 KB log allocated its 2 GiB limit up front
    (read(limit + 1)), so under `ulimit -v` every log was "too large to read into memory"."""
    with memory_cap(512 * 1024**2):
        assert mcap_io.read_demonstration(LOGS[0]).n_samples > 500


def test_a_complete_log_without_an_index_still_reads_exactly(tmp_path: Path) -> None:
    """The record-by-record path no longer uses the mcap StreamReader; it reads the same samples."""
    demo = mcap_io.read_demonstration(LOGS[0])
    buffer = io.BytesIO()
    writer = Writer(buffer, index_types=IndexType.NONE, use_chunking=True, use_summary_offsets=False,
                    use_statistics=False, repeat_channels=False, repeat_schemas=False)
    writer.start(profile="", library="no index")
    schema = writer.register_schema(mcap_io.POSE_IN_FRAME, "jsonschema", b"{}")
    channel = writer.register_channel(mcap_io.POSE_TOPIC, "json", schema)
    for sequence, (t, payload) in enumerate(zip(mcap_io.sample_times_ns(demo).tolist(),
                                                mcap_io.pose_payloads(mcap_io.sample_times_ns(demo),
                                                                       demo.positions), strict=True)):
        writer.add_message(channel, t, payload, t, sequence)
    writer.finish()
    path = tmp_path / "noindex.mcap"
    path.write_bytes(buffer.getvalue())
    summary = make_reader(io.BytesIO(buffer.getvalue())).get_summary()
    assert summary is None or not summary.chunk_indexes
    log = mcap_io.read_pose_log(path)
    assert not log.truncated and log.positions.tobytes() == demo.positions.tobytes()


def test_a_chunk_of_zeros_within_its_claim_is_refused_not_walked(tmp_path: Path) -> None:
    """100 MB of zeros, honestly claimed: 11 million opcode-0 records, which a chunk cannot hold."""
    zeros = 100 * 1024**2
    frame = zstd_rle_frame(zeros, single_segment=False)
    path = tmp_path / "zeros.mcap"
    path.write_bytes(bomb_log("zstd", frame, zeros, "indexed"))
    started = time.process_time()  # CPU time: a loaded machine does not stretch it (deadline: wall)
    with memory_cap(), deadline(20), pytest.raises(LogError, match="holds a record of opcode 0x00"):
        mcap_io.read_pose_log(path)
    assert time.process_time() - started < 2.0


# ---------------------------------------------------------------- 5. --rate 1e9 allocated 12 GB
def test_an_absurd_resampling_rate_is_refused_before_allocating(tmp_path: Path) -> None:
    run = run_measured(["record", "replay", ROOT / "fixtures" / "trace.csv", "-o", tmp_path / "r.mcap",
                        "--rate", "1e9"], tmp_path)
    assert run.code == 1, run.stderr
    assert len(run.lines) == 1 and run.lines[0].startswith(f"ripcli: error: {ROOT / 'fixtures' / 'trace.csv'}: ")
    assert "over the limit of 1e+07 samples in one log (at most " in run.lines[0]
    assert run.peak_rss < 300 * 1024**2
    assert not (tmp_path / "r.mcap").exists()


def test_the_highest_rate_the_message_quotes_is_accepted(tmp_path: Path) -> None:
    trace = write_trace(tmp_path / "t.csv", [(0.0, 0.0, 0.0), (0.0001, 0.001, 0.0)])
    refused = invoke("record", "replay", trace, "-o", tmp_path / "r.mcap", "--rate", "2e11")
    assert refused.exit_code == 1
    highest = float(refused.stderr.split("(at most ")[1].split(" Hz")[0])
    assert highest == pytest.approx(1e11)
    assert invoke("-q", "record", "replay", trace, "-o", tmp_path / "r.mcap", "--rate", "1e9").exit_code == 0
    assert mcap_io.read_demonstration(tmp_path / "r.mcap").n_samples == 100_001


# ------------------------------------------------------ 6. out-of-range options were internal errors
@pytest.mark.parametrize(("args", "fragment"), [
    (["characterise", *LOGS[:2], "--seed", "-1"], "Invalid value for '--seed': -1 is not in the range x>=0"),
    (["reproduce", "MODEL", "--fiducials", SCENE, "--simulate", "--seed", "-1"],
     "Invalid value for '--seed': -1 is not in the range x>=0"),
    (["reproduce", "MODEL", "--fiducials", SCENE, "--min-radius", "1e300"],
     "Invalid value for '--min-radius': 1e+300 is not in the range 0.0<x<=1000000.0"),
    (["recognise", LOGS[0], "-m", "MODEL", "--threshold", "nan"], "'--threshold': nan is not a finite number"),
    (["recognise", LOGS[0], "-m", "MODEL", "--threshold", "inf"], "'--threshold': inf is not a finite number"),
    (["recognise", LOGS[0], "-m", "MODEL", "--threshold", "-inf"], "'--threshold': -inf is not a finite number"),
])
def test_out_of_range_options_are_usage_errors(model: Path, tmp_path: Path, args: list, fragment: str) -> None:
    args = [model if a == "MODEL" else a for a in args]
    result = invoke(*args, "-o", tmp_path / "out.json") if args[0] != "recognise" else invoke(*args, "--json")
    assert result.exit_code == 2, result.output
    assert fragment in result.stderr and "internal error" not in result.stderr
    assert list(tmp_path.iterdir()) == []


def test_a_least_radius_beyond_any_scene_is_refused_by_the_library_too(model: Path) -> None:
    """The curvature penalty squared a Python float past 1e154 (OverflowError) for 1e300 m; the
    library takes what the CLI takes, up to the largest scene, and costs stay finite there."""
    from ripcli.errors import InputError
    from ripcli.reproduce import ReproductionConfig, check_scene_fiducials, reproduce

    with pytest.raises(InputError, match=r"min_radius must be within \(0, 1e\+06\] m, got 1e\+300 m"):
        ReproductionConfig(min_radius=1e300)
    document = load_model(model)
    fiducials = check_scene_fiducials(document, scene.read_scene(SCENE).fiducials)
    result = reproduce(document, fiducials, config=ReproductionConfig(points=5, min_radius=1e6))
    assert np.all(np.isfinite(result.rip_positions))


# ------------------------------------------------------------------- 7. --json must be strict JSON
def _strict(text: str) -> object:
    def refuse(name: str) -> None:
        raise ValueError(f"{name} in --json output")
    return json.loads(text, parse_constant=refuse)


def test_every_json_output_parses_strictly(model: Path, tmp_path: Path) -> None:
    outputs = {
        "characterise": invoke("characterise", *LOGS, "-o", tmp_path / "m.json", "--iterations", "1",
                               "--em-iterations", "5", "--json"),
        "recognise": invoke("recognise", *LOGS, tmp_path / "absent.mcap", "-m", model, "--json"),
        "recognise --threshold": invoke("recognise", LOGS[0], "-m", model, "--threshold", "-1e308", "--json"),
        "inspect": invoke("inspect", model, "--json"),
        "reproduce": invoke("reproduce", model, "--fiducials", SCENE, "-o", tmp_path / "p.csv", "--json",
                            "--points", "5"),
    }
    for name, result in outputs.items():
        assert result.exit_code in (0, 1, 3), (name, result.output)
        assert isinstance(_strict(result.stdout), dict), name


def test_json_text_turns_non_finite_numbers_into_null() -> None:
    from ripcli.cli.common import json_text

    text = json_text({"a": float("nan"), "b": [1.0, float("inf"), {"c": -float("inf")}], "d": (2, "x")})
    assert _strict(text) == {"a": None, "b": [1.0, None, {"c": None}], "d": [2, "x"]}


# --------------------------------------------------------- 8. two channels on one pose topic: one rule
def two_channel_log(path: Path) -> Path:
    with path.open("wb") as handle:
        writer = Writer(handle)
        writer.start(profile="", library="tests")
        schema = writer.register_schema(mcap_io.POSE_IN_FRAME, "jsonschema", b"{}")
        channels = [writer.register_channel(mcap_io.POSE_TOPIC, "json", schema) for _ in range(2)]
        for i in range(40):
            t = 1_000_000_000 + i * 10_000_000
            payload = (f'{{"timestamp":{{"sec":1,"nsec":{i * 10_000_000}}},"frame_id":"world","pose":{{"position":'
                       f'{{"x":{i / 100},"y":0.0,"z":0.0}},"orientation":{{"x":0,"y":0,"z":0,"w":1}}}}}}')
            writer.add_message(channels[i % 2], t, payload.encode(), t, i)
        writer.finish()
    return path


def test_two_channels_on_one_pose_topic_are_refused_by_every_reader(model: Path, tmp_path: Path) -> None:
    log = two_channel_log(tmp_path / "two.mcap")
    message = f"{log}: 2 channels carry /stylus/pose (ids 1, 2)"
    for read in (mcap_io.read_demonstration, mcap_io.read_pose_log,
                 lambda p: mcap_io.read_pose_log(p, topic="/stylus/pose")):
        with pytest.raises(LogError, match=r"2 channels carry /stylus/pose \(ids 1, 2\)"):
            read(log)
    recognised = invoke("recognise", log, "-m", model, "--json")
    assert recognised.exit_code == 1 and message in recognised.stderr
    for extra in ([], ["--topic", "/stylus/pose"]):
        replayed = invoke("record", "replay", log, "-o", tmp_path / "out.mcap", *extra)
        assert replayed.exit_code == 1 and message in replayed.stderr
    assert not (tmp_path / "out.mcap").exists()


# --------------------------------------------------------------------------------- 9. smaller ones
def test_an_obstacle_on_a_rip_names_the_scene_file(model: Path, tmp_path: Path) -> None:
    document = json.loads(SCENE.read_text())
    document["obstacles"] = [{"sphere": {"centre": document["fiducials"]["start"], "radius": 0.01}}]
    path = tmp_path / "blocked.json"
    path.write_text(json.dumps(document))
    for args in (["reproduce", model, "--fiducials", path, "-o", tmp_path / "p.csv"],
                 ["plot", model, "--kind", "reproduction", "--fiducials", path, "-o", tmp_path / "f.png"]):
        result = invoke(*args)
        assert result.exit_code == 1, result.output
        assert result.stderr.startswith(f"ripcli: error: {path}: obstacles[0]"), result.stderr
        assert "contains RIP" in result.stderr


@pytest.mark.parametrize("name", ["\u202eevil", "cup\u200b", "a\u2066b\u2069", "\ufeffstart"])
def test_format_characters_in_names_are_refused_like_control_characters(model: Path, tmp_path: Path,
                                                                       name: str) -> None:
    fiducials = tmp_path / "trace.fiducials.json"
    fiducials.write_text(json.dumps({"fiducials": {name: [0.1, 0.0, 0.0]}}))
    result = invoke("record", "replay", ROOT / "fixtures" / "trace.csv", "--fiducials", fiducials,
                    "-o", tmp_path / "out.mcap")
    assert result.exit_code == 1
    assert result.stderr.startswith(f"ripcli: error: {fiducials}: fiducial name ")
    assert "format characters" in result.stderr and name not in result.stderr  # shown escaped
    document = json.loads(model.read_text())
    document["name"] = name
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(document))
    with pytest.raises(ModelFileError, match="format characters"):
        load_model(edited)


@pytest.mark.parametrize("command", ["recognise", "reproduce"])
def test_control_and_format_characters_in_paths_are_escaped_in_messages(model: Path, tmp_path: Path,
                                                                       command: str) -> None:
    """A path from the command line is echoed in the error: an ESC there would colour the terminal, a
    U+202E reverse the rest of the line, a newline split it; all three reach stderr escaped."""
    weird = tmp_path / "red\x1b[31m\u202etxt.\nmcap"
    args = [weird, "-m", model] if command == "recognise" else [model, "--fiducials", weird, "-o",
                                                               tmp_path / "p.csv"]
    result = invoke(command, *args)
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ripcli: error: ")
    assert "\x1b" not in result.stderr and "\u202e" not in result.stderr
    assert "red\\x1b[31m\\u202etxt.\\x0amcap" in lines[0]


def test_a_key_given_twice_in_a_scene_file_is_refused(model: Path, tmp_path: Path) -> None:
    path = tmp_path / "twice.json"
    path.write_text('{"fiducials": {"start": [0.05, -0.05, 0.17], "ink_cup": [0.13, -0.06, 0.0], '
                    '"paper": [-0.04, 0.05, 0.0], "ink_cup": [9.0, 9.0, 0.0]}}')
    with pytest.raises(SceneError, match=r"twice.json: key 'ink_cup' appears twice in one object"):
        scene.read_scene(path)
    result = invoke("reproduce", model, "--fiducials", path, "-o", tmp_path / "p.csv")
    assert result.exit_code == 1
    assert result.stderr.strip() == (f"ripcli: error: {path}: key 'ink_cup' appears twice in one object "
                                     f"(give each once)")


def test_a_cell_beyond_the_header_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "extra.csv"
    path.write_text("t,x,y\n0,0,0\n0.1,0.01,0.02,0.5\n")
    with pytest.raises(TraceError) as caught:
        csv_io.read_trace_csv(path)
    assert str(caught.value) == (f"{path}:3: row has 4 cells, the header names 3 columns (a value under no "
                                 f"column would be lost; name it in the header)")
    path.write_text("t,x,y\n0,0,0,\n0.1,0.01,0.02, \n")  # an empty trailing cell holds no value
    assert csv_io.read_trace_csv(path)[1].tolist() == [[0.0, 0.0], [0.01, 0.02]]


def test_a_ctrl_c_as_the_process_exits_is_130_and_one_line(tmp_path: Path) -> None:
    """A real characterise run, and a real SIGINT sent as its process exits (from an atexit
    callback, i.e. after the output's rename and click's exit). Python's own exit restored
    SIGINT's default action while BLAS threads still ran, so a Ctrl-C there killed the process
    (-2, no message) or was printed as an ignored traceback; now it is 130 and one line."""
    out = tmp_path / "m.json"
    argv = ["ripcli", "-q", "characterise", *map(str, LOGS), "-o", str(out), "--iterations", "1",
            "--em-iterations", "5"]
    code = ("import atexit, os, signal, sys\n"
            "from ripcli.cli import main\n"
            "atexit.register(lambda: os.kill(os.getpid(), signal.SIGINT))\n"
            f"sys.argv = {argv!r}\n"
            "main()\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 130, (done.returncode, done.stderr)
    assert [line for line in done.stderr.splitlines() if not line.startswith("ripcli: warning: ")] == [
        "ripcli: interrupted"]
    assert load_model(out).name == "m"  # the output was complete before the signal


def test_the_exit_code_passes_through_when_nothing_interrupts(model: Path, tmp_path: Path) -> None:
    code = ("import sys\n"
            "from ripcli.cli import main\n"
            "sys.argv = ['ripcli', 'inspect', sys.argv[1], '--json']\n"
            "main()\n")
    done = subprocess.run([sys.executable, "-c", code, str(model)], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and _strict(done.stdout)["name"] == "model", done.stderr  # stdout flushed
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "absent.json")], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 1 and done.stderr.startswith("ripcli: error: "), done.stderr
    usage = subprocess.run([sys.executable, "-c", code.replace("'--json'", "'--nope'"), str(model)],
                           capture_output=True, text=True, timeout=120)
    assert usage.returncode == 2 and "No such option '--nope'" in usage.stderr
