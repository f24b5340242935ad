"""Foxglove SDK protobuf logs (foxglove.PoseInFrame, foxglove.FrameTransforms), written by the
official protobuf writer (mcap-protobuf-support) with the official schemas, replayed exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.timestamp_pb2 import Timestamp
from mcap_protobuf.writer import Writer

from ripcli.api import record as recording
from ripcli.errors import LogError
from ripcli.io import mcap as mcap_io

N = 30
T0 = 1_700_000_000_000_000_007
TIMES = [T0 + 5_000_000 * k + k % 2 for k in range(N)]
POSITIONS = np.random.default_rng(5).normal(scale=0.1, size=(N, 3))


def stamp(ns: int) -> Timestamp:
    return Timestamp(seconds=ns // 10**9, nanos=ns % 10**9)


def write_log(path: Path, *, topic: str = "/stylus/pose") -> Path:
    with path.open("wb") as handle, Writer(handle) as writer:
        transforms = FrameTransforms()
        for child, xyz in {"object/cup": (0.1, 0.2, 0.3), "stylus_base": (0.0, 0.0, 1.0)}.items():
            item = transforms.transforms.add()
            item.CopyFrom(FrameTransform(timestamp=stamp(TIMES[0]), parent_frame_id="world", child_frame_id=child))
            item.translation.x, item.translation.y, item.translation.z = xyz
            item.rotation.w = 1.0
        writer.write_message("/tf_static", transforms, log_time=TIMES[0], publish_time=TIMES[0])
        for t, (x, y, z) in zip(TIMES, POSITIONS.tolist(), strict=True):
            message = PoseInFrame(timestamp=stamp(t), frame_id="world")
            message.pose.position.x, message.pose.position.y, message.pose.position.z = x, y, z
            message.pose.orientation.w = 1.0
            writer.write_message(topic, message, log_time=t + 100, publish_time=t)
    return path


def test_protobuf_pose_in_frame_replays_exactly(tmp_path: Path) -> None:
    path = write_log(tmp_path / "sdk.mcap")
    log = mcap_io.read_pose_log(path)
    assert log.schema_name == "foxglove.PoseInFrame" and log.time_source == "header.stamp"
    assert log.times_ns.tolist() == TIMES and log.positions.tobytes() == POSITIONS.tobytes()
    assert log.orientations[:, 3].tolist() == [1.0] * N
    demo = recording.replay(path)
    assert demo.start_ns == TIMES[0] and demo.positions.tobytes() == POSITIONS.tobytes()
    assert sorted(demo.fiducials) == ["cup", "start", "stylus_base"]
    assert demo.fiducials["cup"].positions.tolist() == [[0.1, 0.2, 0.3]]
    assert recording.read_trace(path).kind == "foxglove"


def test_without_the_extra_the_encoding_and_the_install_are_named(tmp_path: Path, hide_package) -> None:
    path = write_log(tmp_path / "sdk.mcap", topic="/hand")
    hide_package("mcap_protobuf")
    with pytest.raises(LogError, match=r"sdk.mcap: /hand is foxglove.PoseInFrame in protobuf encoding; reading "
                                       r"Foxglove protobuf logs needs mcap-protobuf-support: "
                                       r"pip install 'ripcli\[foxglove\]'"):
        mcap_io.read_pose_log(path)


def test_an_encoding_not_read_is_named_not_contradicted(tmp_path: Path) -> None:
    """A pose type in an encoding ripcli does not decode: the message says which encoding, and what is read."""
    from mcap.writer import Writer as McapWriter

    path = tmp_path / "flat.mcap"
    with path.open("wb") as handle:
        writer = McapWriter(handle)
        writer.start(profile="", library="test")
        schema = writer.register_schema("foxglove.PoseInFrame", "flatbuffer", b"\x00")
        channel = writer.register_channel("/stylus/pose", "flatbuffer", schema)
        writer.add_message(channel, 1, b"\x00\x00\x00\x00", 1, 0)
        writer.finish()
    with pytest.raises(LogError) as info:
        mcap_io.read_pose_log(path)
    message = str(info.value)
    assert "no pose topic; found /stylus/pose (foxglove.PoseInFrame, flatbuffer encoding - read only as " \
           "json/protobuf)" in message
    assert "supported types: foxglove.PoseInFrame (json/protobuf), foxglove.PosesInFrame (json/protobuf), " \
           "geometry_msgs/msg/Pose (cdr), geometry_msgs/msg/PoseStamped (cdr)" in message
    with pytest.raises(LogError, match="/stylus/pose is foxglove.PoseInFrame in flatbuffer encoding; ripcli reads "
                                       "foxglove.PoseInFrame as json or protobuf only"):
        mcap_io.read_pose_log(path, topic="/stylus/pose")
