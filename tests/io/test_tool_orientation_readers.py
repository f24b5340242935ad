"""Every reader keeps the tool's orientation when the source has it (issue 30, goal 1): CSV qx..qw and
rx..rz, ROS 2 bags written by rosbags, Foxglove logs (JSON by the mcap writer, protobuf by the SDK's
schemas); q and -q are one rotation; bad quaternions are refused naming the file and the sample;
position-only sources stay position only."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from ripcli.api import record as recording
from ripcli.errors import InputError, LogError
from ripcli.io import csv_trace
from ripcli.io import mcap as mcap_io
from tests.support.make_fixtures import (
    ODOMETRY,
    POINT_STAMPED,
    POSE_STAMPED,
    POSE_WITH_COVARIANCE_STAMPED,
    TRANSFORM_STAMPED,
    write_ros2_bag,
)

pytestmark = pytest.mark.filterwarnings("ignore:.*no fiducial file")
POSE = "geometry_msgs/msg/Pose"
N = 40
T0 = 1_700_000_000_000_000_000
TIMES = [T0 + 10_000_000 * k for k in range(N)]
POSITIONS = np.column_stack([np.linspace(0, 0.1, N), np.zeros(N), np.full(N, 0.05)])


def turning(n: int = N) -> np.ndarray:
    """Unit quaternions turning 300 deg about a tilted axis, every other one given as -q."""
    axis = np.array([0.2, -0.5, 0.8]) / np.linalg.norm([0.2, -0.5, 0.8])
    q = Rotation.from_rotvec(np.linspace(0, math.radians(300), n)[:, None] * axis).as_quat()
    return q * np.where(np.arange(n) % 2, -1.0, 1.0)[:, None]


def same_rotations(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> bool:
    """Row by row the same rotation (q or -q): |<a_i, b_i>| = 1."""
    return bool(np.allclose(np.abs(np.einsum("ij,ij->i", a, b)), 1.0, atol=atol))


def continuous(q: np.ndarray) -> bool:
    return bool(np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) >= 0))


# --- ROS 2 -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("message_type", [POSE, POSE_STAMPED, POSE_WITH_COVARIANCE_STAMPED, TRANSFORM_STAMPED,
                                          ODOMETRY])
def test_ros2_pose_types_keep_the_orientation(tmp_path: Path, message_type: str) -> None:
    expected = turning()
    path = write_ros2_bag(tmp_path / "b.mcap", topic="/tool", times_ns=TIMES, positions=POSITIONS,
                          message_type=message_type, orientations=expected)
    demo = recording.replay(path, fiducials_path=None)
    assert demo.oriented and same_rotations(demo.orientations, expected) and continuous(demo.orientations)
    assert demo.positions.tobytes() == POSITIONS.tobytes()


def test_a_tool_frame_on_tf_keeps_its_rotation(tmp_path: Path) -> None:
    expected = turning()
    path = write_ros2_bag(tmp_path / "tf.mcap", topic="/tf", times_ns=TIMES, positions=POSITIONS,
                          message_type=TRANSFORM_STAMPED, orientations=expected)
    demo = recording.replay(path, tool_frame="tool")
    assert same_rotations(demo.orientations, expected) and continuous(demo.orientations)


@pytest.mark.parametrize("message_type,orientations", [(POINT_STAMPED, None), (POSE_STAMPED, None),
                                                        (POSE_STAMPED, np.zeros((N, 4)))])
def test_position_only_bags_stay_position_only(tmp_path: Path, message_type: str,
                                               orientations: np.ndarray | None) -> None:
    """A point, every orientation the identity, or every one zero (unset): no orientation was measured."""
    path = write_ros2_bag(tmp_path / "p.mcap", topic="/tool", times_ns=TIMES, positions=POSITIONS,
                          message_type=message_type, orientations=orientations)
    assert recording.replay(path).orientations is None


@pytest.mark.parametrize("bad,message", [
    ([0.0, 0.0, 0.0, 0.0], r"is zero, no rotation"),
    ([0.0, float("nan"), 0.0, 1.0], r"has a non-finite component"),
    ([0.0, 0.0, 0.6, 0.7], r"has norm 0.921954, not 1 within 0.005"),
])
def test_a_bad_quaternion_in_a_bag_names_the_message(tmp_path: Path, bad: list, message: str) -> None:
    q = turning()
    q[7] = bad
    path = write_ros2_bag(tmp_path / "bad.mcap", topic="/tool", times_ns=TIMES, positions=POSITIONS, orientations=q)
    with pytest.raises(LogError, match=rf"^{path}: message 7 on /tool: orientation quaternion \(x, y, z, w\) = "
                                       rf"\(.*\) {message}"):
        recording.replay(path)


# --- Foxglove JSON ----------------------------------------------------------------------------------

def foxglove_json_log(path: Path, orientations: np.ndarray | None) -> Path:
    """A Foxglove-style log written by the mcap library: PoseInFrame JSON, keys in Foxglove's order."""
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("foxglove.PoseInFrame", "jsonschema", b"{}")
        channel = writer.register_channel("/hand", "json", schema)
        for i, (t, p) in enumerate(zip(TIMES, POSITIONS.tolist(), strict=True)):
            pose: dict = {"position": dict(zip("xyz", p, strict=True))}
            if orientations is not None:
                pose["orientation"] = dict(zip("xyzw", orientations[i].tolist(), strict=True))
            document = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "map", "pose": pose}
            writer.add_message(channel, log_time=t, publish_time=t, data=json.dumps(document, indent=1).encode())
        writer.finish()
    return path


def test_foxglove_json_keeps_the_orientation_and_without_one_is_position_only(tmp_path: Path) -> None:
    expected = turning()
    demo = recording.replay(foxglove_json_log(tmp_path / "o.mcap", expected))
    assert same_rotations(demo.orientations, expected) and continuous(demo.orientations)
    assert recording.replay(foxglove_json_log(tmp_path / "p.mcap", None)).orientations is None


def test_foxglove_json_with_the_orientation_in_some_messages_only_is_refused(tmp_path: Path) -> None:
    path = foxglove_json_log(tmp_path / "m.mcap", turning())
    payloads = [b'{"timestamp":{"sec":1,"nsec":0},"pose":{"position":{"x":0,"y":0,"z":0},'
                b'"orientation":{"x":0,"y":0,"z":0,"w":1}}}',
                b'{"timestamp":{"sec":2,"nsec":0},"pose":{"position":{"x":0,"y":0,"z":0}}}']
    with pytest.raises(LogError, match="message 1 on /t lacks pose.orientation but message 0 has it"):
        mcap_io.strict_pose_json(path, "/t", payloads)


def test_foxglove_protobuf_keeps_the_orientation(tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap_protobuf.writer import Writer as ProtobufWriter

    expected = turning()
    path = tmp_path / "sdk.mcap"
    with path.open("wb") as handle, ProtobufWriter(handle) as writer:
        for t, p, q in zip(TIMES, POSITIONS.tolist(), expected.tolist(), strict=True):
            message = PoseInFrame(timestamp=Timestamp(seconds=t // 10**9, nanos=t % 10**9), frame_id="world")
            message.pose.position.x, message.pose.position.y, message.pose.position.z = p
            o = message.pose.orientation
            o.x, o.y, o.z, o.w = q
            writer.write_message("/pose", message, log_time=t, publish_time=t)
    demo = recording.replay(path)
    assert same_rotations(demo.orientations, expected) and continuous(demo.orientations)


# --- CSV ---------------------------------------------------------------------------------------------

unit_quaternions = st.lists(st.tuples(*[st.floats(-1, 1, allow_nan=False)] * 4).filter(
    lambda q: 0.1 < math.sqrt(sum(v * v for v in q))), min_size=2, max_size=30)


@settings(max_examples=60, deadline=None)
@given(unit_quaternions)
def test_csv_quaternions_round_trip(tmp_path_factory: pytest.TempPathFactory, raw: list) -> None:
    q = np.array(raw) / np.linalg.norm(raw, axis=1)[:, None]
    path = tmp_path_factory.mktemp("q") / "q.csv"
    rows = [f"{k / 100!r},{k * 1e-3!r},0.0,0.0,{a!r},{b!r},{c!r},{d!r}" for k, (a, b, c, d) in enumerate(q.tolist())]
    path.write_text("t,x,y,z,qx,qy,qz,qw\n" + "\n".join(rows) + "\n")
    trace = csv_trace.read_csv_trace(path)
    assert np.allclose(trace.orientations, q, rtol=0, atol=1e-15)
    demo = recording.replay(path)
    assert same_rotations(demo.orientations, q) and continuous(demo.orientations)


def test_csv_rotation_vectors_are_read_as_scipy_reads_them(tmp_path: Path) -> None:
    rotvec = Rotation.from_quat(turning()).as_rotvec()
    path = tmp_path / "r.csv"
    path.write_text("t,x,y,z,rx,ry,rz\n" + "\n".join(f"{k / 100},{k * 1e-3},0,0,{a!r},{b!r},{c!r}"
                                                     for k, (a, b, c) in enumerate(rotvec.tolist())) + "\n")
    demo = recording.replay(path)
    assert same_rotations(demo.orientations, turning(), atol=1e-12)


def test_csv_without_orientation_columns_stays_position_only(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text("t,x,y,z,quality\n0,0,0,0,1\n0.01,0.001,0,0,1\n")
    assert csv_trace.read_csv_trace(path).orientations is None and recording.replay(path).orientations is None


@pytest.mark.parametrize("header,row,message", [
    ("t,x,y,z,qx,qy,qz,qw", "0.02,0,0,0,0,0,0,0", r"q.csv:4: orientation quaternion \(x, y, z, w\) = \(0, 0, 0, 0\) "
                                                   r"is zero"),
    ("t,x,y,z,qx,qy,qz,qw", "0.02,0,0,0,0,0,0,nan", r"q.csv:4: column 8 = 'nan' is not finite"),
    ("t,x,y,z,qx,qy,qz,qw", "0.02,0,0,0,0,0,0.1,0.9", r"q.csv:4: .* has norm 0.905539, not 1 within 0.005"),
    ("t,x,y,z,qx,qy,qw", "0.02,0,0,0,0,0,1", r"q.csv:1: header names qx, qy, qw but not qz"),
    ("t,x,y,z,qx,qy,qz,qw,rx,ry,rz", "0.02,0,0,0,0,0,0,1,0,0,0", r"q.csv:1: header names both a quaternion"),
    ("t,x,y,qx,qy,qz,qw", "0.02,0,0,0,0,0,1", r"q.csv:1: header names an orientation .* but no z"),
])
def test_csv_bad_orientations_are_named(tmp_path: Path, header: str, row: str, message: str) -> None:
    width = header.count(",") + 1
    good = ",".join(["0"] * (width - 1) + ["1"])
    path = tmp_path / "q.csv"
    path.write_text(f"{header}\n{good}\n0.01,{good.split(',', 1)[1]}\n{row}\n")
    with pytest.raises(InputError, match=message):
        recording.replay(path)


def test_csv_resampled_orientations_follow_the_geodesic(tmp_path: Path) -> None:
    """--rate: the orientation between two samples is their slerp (the midpoint's half-angle)."""
    q0 = Rotation.identity().as_quat().tolist()
    q1 = (-Rotation.from_rotvec([0, 0, math.radians(90)]).as_quat()).tolist()  # the far sign: still 45 deg
    path = tmp_path / "two.csv"
    path.write_text(f"t,x,y,z,qx,qy,qz,qw\n0,0,0,0,{','.join(map(repr, q0))}\n1,1,0,0,{','.join(map(repr, q1))}\n")
    demo = recording.replay(path, rate=2.0)
    assert demo.n_samples == 3
    middle = Rotation.from_quat(demo.orientations[1])
    assert abs(middle.magnitude() - math.radians(45)) < 1e-12
    assert np.allclose(middle.as_rotvec() / middle.magnitude(), [0, 0, 1], atol=1e-12)


def poses_in_frame_json_log(path: Path, per_message: int = 1) -> Path:
    with path.open("wb") as stream:
        writer = Writer(stream)
        writer.start()
        schema = writer.register_schema("foxglove.PosesInFrame", "jsonschema", b"{}")
        channel = writer.register_channel("/tracked", "json", schema)
        for t, p, q in zip(TIMES, POSITIONS.tolist(), turning().tolist(), strict=True):
            pose = {"position": dict(zip("xyz", p, strict=True)), "orientation": dict(zip("xyzw", q, strict=True))}
            document = {"timestamp": {"sec": t // 10**9, "nsec": t % 10**9}, "frame_id": "world",
                        "poses": [pose] * per_message}
            writer.add_message(channel, log_time=t, publish_time=t, data=json.dumps(document).encode())
        writer.finish()
    return path


def test_foxglove_poses_in_frame_of_one_pose_a_message_is_a_tool_trace(tmp_path: Path) -> None:
    demo = recording.replay(poses_in_frame_json_log(tmp_path / "one.mcap"))
    assert demo.positions.tobytes() == POSITIONS.tobytes()
    assert same_rotations(demo.orientations, turning()) and continuous(demo.orientations)
    with pytest.raises(LogError, match=r"message 0 on /tracked holds 2 poses - ripcli reads a foxglove.PosesInFrame "
                                       r"trace as one tool pose per message"):
        recording.replay(poses_in_frame_json_log(tmp_path / "two.mcap", 2))


def test_foxglove_poses_in_frame_protobuf(tmp_path: Path) -> None:
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame
    from google.protobuf.timestamp_pb2 import Timestamp
    from mcap_protobuf.writer import Writer as ProtobufWriter

    path = tmp_path / "sdk.mcap"
    with path.open("wb") as handle, ProtobufWriter(handle) as writer:
        for t, p, q in zip(TIMES, POSITIONS.tolist(), turning().tolist(), strict=True):
            message = PosesInFrame(timestamp=Timestamp(seconds=t // 10**9, nanos=t % 10**9), frame_id="world")
            pose = message.poses.add()
            pose.position.x, pose.position.y, pose.position.z = p
            pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = q
            writer.write_message("/tracked", message, log_time=t, publish_time=t)
    demo = recording.replay(path)
    assert same_rotations(demo.orientations, turning()) and demo.positions.tobytes() == POSITIONS.tobytes()
