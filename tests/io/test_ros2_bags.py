"""ROS 2 bags as ROS 2 writes them: written by rosbags' own rosbag2 writer, replayed exactly.

Every layout rosbag2 produces (a bag directory or its storage file alone; sqlite3 or mcap; no,
file or message compression) and every pose message type ripcli reads, through the real
``ripcli record replay``: each sample, its ns time and every fiducial come back bit for bit.
"""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from ripcli.api import record as recording
from ripcli.cli import cli
from ripcli.errors import LogError
from ripcli.io import mcap as mcap_io
from ripcli.io.compression import ZSTD_MAGIC
from tests.support.make_fixtures import (
    ODOMETRY,
    POINT_STAMPED,
    POSE_STAMPED,
    POSE_WITH_COVARIANCE_STAMPED,
    TRANSFORM_STAMPED,
    write_ros2_bag,
)

N = 40
T0 = 1_712_345_678_123_456_789  # ns: the last digits catch any float rounding of times
TIMES = [T0 + 10_000_000 * k + (k % 3) for k in range(N)]  # 100 Hz with ns jitter
STAMPS = [t - 1_000 for t in TIMES]  # header stamps differ from receive times: stamps win
POSITIONS = np.random.default_rng(13).normal(scale=0.05, size=(N, 3))
TF_STATIC = {"object/cup": (0.1, 0.2, 0.0), "object/paper": (-0.05, 0.01, 0.0)}
TF = [(TIMES[10], "object/box", (0.3, 0.3, 0.3)), (TIMES[20] + 5, "object/box", (0.4, 0.3, 0.3))]
ROTATIONS = {"object/cup": (0.0, 0.0, 0.7071067811865476, 0.7071067811865476)}


def run(*args: object, stdin: str | None = None) -> Result:
    return CliRunner().invoke(cli, [str(a) for a in args], input=stdin)


def write_bag(tmp_path: Path, name: str, **options: object) -> Path:
    options.setdefault("topic", "/phantom/pose")
    options.setdefault("times_ns", TIMES)
    options.setdefault("stamps_ns", STAMPS)
    options.setdefault("positions", POSITIONS)
    options.setdefault("tf_static", TF_STATIC)
    options.setdefault("tf", TF)
    options.setdefault("rotations", ROTATIONS)
    return write_ros2_bag(tmp_path / name, **options)


def check_exact(demo: recording.Demonstration, positions: np.ndarray = POSITIONS) -> None:
    """Every sample, its ns time, and every fiducial (static, and the one that moves on /tf)."""
    assert demo.n_samples == N
    assert demo.start_ns == STAMPS[0]
    assert (demo.start_ns + np.rint(demo.times * 1e9).astype(np.int64)).tolist() == STAMPS
    assert demo.positions.tobytes() == positions.tobytes()
    assert sorted(demo.fiducials) == ["box", "cup", "paper", "start"]
    assert demo.fiducials["cup"].positions.tolist() == [[0.1, 0.2, 0.0]]
    assert demo.fiducials["paper"].positions.tolist() == [[-0.05, 0.01, 0.0]]
    box = demo.fiducials["box"]  # first seen later: there from the start; then it moves at TF[1]
    assert box.positions.tolist() == [[0.3, 0.3, 0.3], [0.4, 0.3, 0.3]]
    assert np.rint(box.times * 1e9).astype(np.int64).tolist() == [0, TIMES[20] + 5 - STAMPS[0]]
    assert demo.fiducials["start"].positions.tobytes() == positions[:1].tobytes()


LAYOUTS = [(storage, directory, compression) for storage in ("mcap", "sqlite3") for directory in (True, False)
           for compression in (None, "file", "message")]


@pytest.mark.parametrize(("storage", "directory", "compression"), LAYOUTS,
                         ids=[f"{s}-{'dir' if d else 'file'}-{c or 'plain'}" for s, d, c in LAYOUTS])
def test_every_rosbag2_layout_replays_exactly(tmp_path: Path, storage: str, directory: bool,
                                              compression: str | None) -> None:
    suffix = {"mcap": ".mcap", "sqlite3": ".db3"}[storage] + (".zstd" if compression == "file" else "")
    name = "bag" if directory else f"bag{suffix}"
    bag = write_bag(tmp_path, name, storage=storage, compression=compression, directory=directory)
    assert bag.is_dir() == directory
    if directory:
        stored = sorted(p.name for p in bag.iterdir())
        assert stored == sorted(["metadata.yaml", f"bag{suffix}"])
    out = tmp_path / "out.mcap"
    result = run("record", "replay", bag, "-o", out, "--json")
    assert result.exit_code == 0, result.output
    summary = json.loads(result.stdout)
    assert summary["logs"][0]["samples"] == N and summary["logs"][0]["start_ns"] == STAMPS[0]
    demo = mcap_io.read_demonstration(out)
    check_exact(demo)
    assert demo.metadata["topic"] == "/phantom/pose" and demo.metadata["time_source"] == "header.stamp"
    assert demo.metadata["input_format"] == "ros2"


@pytest.mark.parametrize("message_type", [POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED, POINT_STAMPED,
                                          TRANSFORM_STAMPED, ODOMETRY])
@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_every_pose_message_type_replays_exactly(tmp_path: Path, message_type: str, storage: str) -> None:
    bag = write_bag(tmp_path, "bag", message_type=message_type, storage=storage, directory=True)
    log = mcap_io.read_pose_log(bag)
    assert log.schema_name == message_type and log.topic == "/phantom/pose"
    check_exact(recording.replay(bag))


def test_big_endian_cdr_and_every_distro_store(tmp_path: Path) -> None:
    for distro in ("ROS2_HUMBLE", "ROS2_IRON", "ROS2_JAZZY", "ROS2_FOXY"):
        bag = write_bag(tmp_path, f"{distro}.mcap", little_endian=False, distro=distro)
        check_exact(recording.replay(bag))


def test_tool_frame_on_tf_is_the_pose_and_keeps_its_rotation(tmp_path: Path) -> None:
    """TransformStamped of the tool frame on /tf (as a tracker publishes it): --tool-frame reads it."""
    angles = np.linspace(0.0, 1.0, N)
    quaternions = np.column_stack([np.zeros(N), np.zeros(N), np.sin(angles / 2), np.cos(angles / 2)])
    bag = write_bag(tmp_path, "tf.db3", topic="/tf", message_type=TRANSFORM_STAMPED, storage="sqlite3",
                    orientations=quaternions)
    with pytest.raises(LogError, match="no pose topic; .*for a tool pose on /tf, name its frame with --tool-frame"):
        mcap_io.read_pose_log(bag)
    log = mcap_io.read_pose_log(bag, tool_frame="tool")
    assert log.topic == "/tf:tool" and log.frame_id == "world"
    assert log.orientations.tobytes() == quaternions.tobytes()
    assert "tool" not in log.fiducials  # the tool is the pose, not a fiducial
    assert log.fiducial_rotations["cup"].tolist() == [list(ROTATIONS["object/cup"])]
    assert log.fiducial_rotations["paper"].tolist() == [[0.0, 0.0, 0.0, 1.0]]
    out = tmp_path / "tf.mcap"
    result = run("record", "replay", bag, "--tool-frame", "tool", "-o", out)
    assert result.exit_code == 0, result.output
    check_exact(mcap_io.read_demonstration(out))
    result = run("record", "replay", bag, "--tool-frame", "stylus", "-o", out)
    assert result.exit_code == 1
    assert "no transform of frame stylus on /tf; child frames: object/box, tool" in result.stderr


def test_a_frame_that_moves_with_the_tool_is_named_in_a_warning(tmp_path: Path) -> None:
    """A robot link on /tf (8 cm above the tool at every pose) is read as a fiducial, as every /tf frame
    is; the warning says it moves with the tool. The box, moved once by hand, gets none."""
    wrist = [(t, "wrist", tuple(p + [0.0, 0.0, 0.08])) for t, p in zip(TIMES, POSITIONS, strict=True)]
    bag = write_bag(tmp_path, "wrist.mcap", tf=[*TF, *wrist])
    result = run("record", "replay", bag, "-o", tmp_path / "out.mcap")
    assert result.exit_code == 0, result.output
    warned = [line for line in result.stderr.splitlines() if "moves with the tool" in line]
    assert len(warned) == 1 and "fiducial 'wrist' moves with the tool" in warned[0]
    assert "within 0.0 mm" in warned[0] and "'box'" not in result.stderr
    assert "wrist" in recording.replay(bag).fiducials  # still recorded: the warning only says what it is
    quiet = run("record", "replay", write_bag(tmp_path, "plain.mcap"), "-o", tmp_path / "plain-out.mcap")
    assert quiet.exit_code == 0 and "moves with the tool" not in quiet.stderr


def test_a_static_chain_is_composed_and_an_orphan_frame_is_named(tmp_path: Path) -> None:
    """world -> table (turned 90 degrees about z) -> object/mug on /tf_static: the mug is where tf2 puts
    it, R_table (0.1, 0, 0.7) + (1, 0, 0) = (1, 0.1, 0.7), turned as the table is. A mug under a frame
    nothing joins to the pose frame is not read, and a warning names it (it used to vanish silently)."""
    quarter = (0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5))
    shelf = {**TF_STATIC, "table": (1.0, 0.0, 0.0), "object/mug": (0.1, 0.0, 0.7)}
    bag = write_bag(tmp_path, "chain.mcap", tf_static=shelf, rotations={**ROTATIONS, "table": quarter},
                    parents={"object/mug": "table"})
    result = run("record", "replay", bag, "-o", tmp_path / "out.mcap")
    assert result.exit_code == 0, result.output
    assert "not under the pose frame" not in result.stderr
    mug = recording.replay(bag).fiducials["mug"]
    np.testing.assert_allclose(mug.positions, [[1.0, 0.1, 0.7]], atol=1e-12)
    np.testing.assert_allclose(mug.orientations, [quarter], atol=1e-12)
    orphan = write_bag(tmp_path, "orphan.mcap", tf_static=shelf, parents={"object/mug": "shelf"})
    warned = run("record", "replay", orphan, "-o", tmp_path / "orphan-out.mcap")
    assert warned.exit_code == 0, warned.output
    assert ("1 /tf frame(s) not under the pose frame 'world' are not read as fiducials: object/mug (under "
            "shelf)") in warned.stderr
    assert "mug" not in recording.replay(orphan).fiducials


def test_message_compressed_storage_file_taken_out_of_its_directory(tmp_path: Path) -> None:
    """The zstd frames of a message-compressed bag are recognised without metadata.yaml."""
    bag = write_bag(tmp_path, "bag", compression="message", directory=True)
    alone = tmp_path / "alone.mcap"
    shutil.copy(bag / "bag.mcap", alone)
    check_exact(recording.replay(alone))


def test_rosbag2_fixture_still_reads_as_before() -> None:
    """fixtures/geomagic.mcap was the replay of the hand-encoded bag; rosbags' bag replays to it byte for byte."""
    fixtures = Path(__file__).resolve().parents[2] / "fixtures"
    demo = recording.replay(fixtures / "geomagic-bag.mcap", units="mm")
    assert mcap_io.demonstration_bytes(demo) == (fixtures / "geomagic.mcap").read_bytes()


def test_bad_bags_are_one_line_errors(tmp_path: Path) -> None:
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    with pytest.raises(LogError, match=r"broken: not a readable rosbag2 bag \(.*\)$"):
        mcap_io.read_pose_log(broken)
    plain = tmp_path / "plain"
    plain.mkdir()
    result = run("record", "replay", plain, "-o", tmp_path / "x.mcap")
    assert result.exit_code == 1
    assert "plain: is a directory, not a trace (a rosbag2 bag directory holds metadata.yaml)" in result.stderr
    zipped = tmp_path / "junk.mcap.zstd"
    zipped.write_bytes(ZSTD_MAGIC + b"\x00" * 20)
    with pytest.raises(LogError, match="junk.mcap.zstd: zstd-compressed, but it does not decompress"):
        mcap_io.read_pose_log(zipped)


def test_missing_rosbags_names_the_install_command(tmp_path: Path, hide_package) -> None:
    """Without the extra, a bag is refused with the command that installs it (rosbags hidden from import)."""
    bag = write_bag(tmp_path, "bag.mcap")
    hide_package("rosbags")
    with pytest.raises(LogError, match=r"bag.mcap: reading ROS 2 bags needs the rosbags library: "
                                       r"pip install 'ripcli\[ros2\]'"):
        mcap_io.read_pose_log(bag)


def test_a_truncated_bag_directory_names_the_storage_file_that_salvages_it(tmp_path: Path) -> None:
    """A recorder killed mid-run: rosbags refuses the directory (it said only "File end magic is invalid."),
    while the storage file alone goes through ripcli's MCAP reader and is salvaged; the error names it."""
    n = 20_000  # over 1 MB of poses: rosbags writes 1 MB chunks, and salvage keeps the complete ones
    times = [T0 + 10_000_000 * k for k in range(n)]
    bag = write_ros2_bag(tmp_path / "bag", topic="/phantom/pose", times_ns=times, positions=np.zeros((n, 3)),
                         directory=True)
    storage = bag / "bag.mcap"
    storage.write_bytes(storage.read_bytes()[: storage.stat().st_size * 3 // 4])
    result = run("record", "replay", bag, "-o", tmp_path / "whole.mcap")
    assert result.exit_code == 1
    assert re.fullmatch(rf"ripcli: error: {re.escape(str(bag))}: not a readable rosbag2 bag \(.+\); pass its "
                        rf"storage file {re.escape(str(storage))} to salvage what was recorded\n", result.stderr)
    result = run("record", "replay", storage, "-o", tmp_path / "salvaged.mcap")
    assert result.exit_code == 0, result.output
    assert "truncated MCAP; recovered" in result.stderr
    assert 0 < mcap_io.read_demonstration(tmp_path / "salvaged.mcap").n_samples < n


def test_a_bag_directory_without_metadata_names_its_storage_file(tmp_path: Path) -> None:
    """rosbag2 writes metadata.yaml as recording ends: a killed recorder leaves the storage file alone
    (it was "is a directory, not a trace")."""
    bag = write_bag(tmp_path, "bag", directory=True)
    (bag / "metadata.yaml").unlink()
    result = run("record", "replay", bag, "-o", tmp_path / "x.mcap")
    assert result.exit_code == 1
    assert result.stderr == (f"ripcli: error: {bag}: is a directory, not a trace (a rosbag2 bag directory holds "
                             f"metadata.yaml; for a bag a killed recorder left without it, pass its storage file "
                             f"{bag / 'bag.mcap'} to salvage what was recorded)\n")
    check_exact(recording.replay(bag / "bag.mcap"))


def test_a_zstd_frame_stating_a_huge_size_is_read_only_up_to_its_cap() -> None:
    """zstandard's decompress allocates the content size a frame states, whatever max_output_size says;
    the one bounded decompressor streams, so a message frame over the cap costs the cap, not the claim."""
    import zstandard

    from ripcli.io.compression import OverCap, unzstd

    frame = zstandard.ZstdCompressor().compress(bytes(65 * 1024**2))  # states 65 MiB, ~2 KB on disk
    assert zstandard.frame_content_size(frame) == 65 * 1024**2
    with pytest.raises(OverCap, match="states 68157440 bytes of content, over the 1024-byte cap"):
        unzstd(frame, 1024)  # refused from its header, before a byte is made
    unstated = zstandard.ZstdCompressor(write_content_size=False).compress(bytes(65 * 1024**2))
    assert len(unzstd(unstated, 1024)) == 1025  # a frame that states nothing: read to the cap + 1
    assert unzstd(frame, 65 * 1024**2) == bytes(65 * 1024**2)
