"""Write the small logs in fixtures/, byte for byte reproducibly: ``python -m tests.support.make_fixtures fixtures``.

- ``line-drawing/demo-000.mcap`` .. ``demo-002.mcap``: ``ripcli record synth --demos 3 --seed 7 --rate 100``
- ``trace.csv`` + ``trace.fiducials.json`` (its sidecar) and ``trace.mcap``, the CSV replayed
- ``geomagic-bag.mcap``: a ROS 2 bag written by rosbags (profile ros2, cdr) with
  geometry_msgs/msg/PoseStamped in mm on /Geomagic/pose and tf2_msgs/msg/TFMessage on /tf_static;
  ``geomagic.mcap``, it replayed

``write_ros2_bag`` is also what the tests use to make real ROS 2 bags (rosbags' own writer).
"""

from __future__ import annotations

import json
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ripcli.api import record as recording
from ripcli.io import mcap as mcap_io
from ripcli.simulate import scenarios

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

TRACE_START_NS = 1_712_345_678_000_000_000


def _ros2_message(typestore: Any, message_type: str, stamp_ns: int, frame_id: str, xyz: Sequence[float],
                  quaternion: Sequence[float] = (0.0, 0.0, 0.0, 1.0), child: str = "tool") -> Any:
    """A pose message of ``message_type`` built from the type store's own classes."""
    types = typestore.types
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
                                          frame_id=frame_id)
    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in quaternion)
    point = types["geometry_msgs/msg/Point"](x=x, y=y, z=z)
    orientation = types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw)
    pose = types["geometry_msgs/msg/Pose"](position=point, orientation=orientation)
    covariance = np.zeros(36)
    if message_type == "geometry_msgs/msg/Pose":  # no header: the bag's log times are the times
        return pose
    if message_type == "geometry_msgs/msg/PoseStamped":
        return types[message_type](header=header, pose=pose)
    if message_type == "geometry_msgs/msg/PointStamped":
        return types[message_type](header=header, point=point)
    if message_type == "geometry_msgs/msg/PoseWithCovarianceStamped":
        return types[message_type](header=header, pose=types["geometry_msgs/msg/PoseWithCovariance"](
            pose=pose, covariance=covariance))
    if message_type == "nav_msgs/msg/Odometry":
        zero = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        twist = types["geometry_msgs/msg/TwistWithCovariance"](
            twist=types["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=covariance)
        return types[message_type](header=header, child_frame_id=child,
                                   pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=pose,
                                                                                     covariance=covariance),
                                   twist=twist)
    if message_type == "geometry_msgs/msg/TransformStamped":
        translation = types["geometry_msgs/msg/Vector3"](x=x, y=y, z=z)
        return types[message_type](header=header, child_frame_id=child, transform=types[
            "geometry_msgs/msg/Transform"](translation=translation, rotation=orientation))
    raise ValueError(message_type)


def _tf_message(typestore: Any, transforms: Sequence[tuple[int, str, str, Sequence[float], Sequence[float]]]) -> Any:
    """tf2_msgs/msg/TFMessage of (stamp ns, parent, child, xyz, quaternion) entries."""
    items = [_ros2_message(typestore, "geometry_msgs/msg/TransformStamped", stamp, parent, xyz, q, child)
             for stamp, parent, child, xyz, q in transforms]
    return typestore.types["tf2_msgs/msg/TFMessage"](transforms=items)


def write_ros2_bag(target: Path, *, topic: str, times_ns: Sequence[int], positions: np.ndarray,
                   message_type: str = POSE_STAMPED, frame_id: str = "world",
                   stamps_ns: Sequence[int] | None = None,
                   tf_static: Mapping[str, Sequence[float]] | None = None,
                   tf: Sequence[tuple[int, str, Sequence[float]]] = (),
                   extra_pose_topics: Sequence[str] = (), little_endian: bool = True,
                   storage: str = "mcap", compression: str | None = None, directory: bool = False,
                   distro: str = "ROS2_JAZZY", orientations: np.ndarray | None = None,
                   rotations: Mapping[str, Sequence[float]] | None = None,
                   parents: Mapping[str, str] | None = None) -> Path:
    """A ROS 2 bag written by rosbags' own rosbag2 writer; the path of what was written.

    Poses go on ``topic`` (and on each of ``extra_pose_topics``) as ``message_type`` (for
    TransformStamped on /tf: a TFMessage holding the tool frame ``tool`` under ``frame_id``);
    header stamps are ``stamps_ns`` (default: the log times). ``tf_static`` children and ``tf``
    entries (time, child, xyz) hang under ``frame_id`` (``rotations``: child -> quaternion; ``parents``:
    child -> another parent frame for a ``tf_static`` child).
    ``storage`` "mcap" or "sqlite3"; ``compression`` None, "file" or "message" (zstd). With
    ``directory`` the bag directory is ``target``; else its one storage file is moved to ``target``.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
    from rosbags.typesys import Stores, get_typestore

    typestore = get_typestore(getattr(Stores, distro))
    target = Path(target)
    rotations = dict(rotations or {})
    with tempfile.TemporaryDirectory(prefix="ripcli-bag-") as scratch:
        folder = target if directory else Path(scratch) / "bag"
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(folder, version=9, storage_plugin=plugin)
        if compression:
            writer.set_compression(CompressionMode[compression.upper()], CompressionFormat.ZSTD)

        def serialise(message: Any, msgtype: str) -> bytes:
            return bytes(typestore.serialize_cdr(message, msgtype, little_endian=little_endian))

        on_tf = message_type == TRANSFORM_STAMPED and topic == "/tf"
        with writer:
            pose_type = TF_MESSAGE if on_tf else message_type
            pose_connections = [writer.add_connection(t, pose_type, typestore=typestore)
                                for t in (topic, *extra_pose_topics)]
            stamps = list(times_ns) if stamps_ns is None else list(stamps_ns)
            t0 = int(times_ns[0])
            if tf_static:
                static = writer.add_connection("/tf_static", TF_MESSAGE, typestore=typestore)
                items = [(t0, (parents or {}).get(child, frame_id), child, xyz,
                          rotations.get(child, (0.0, 0.0, 0.0, 1.0))) for child, xyz in tf_static.items()]
                writer.write(static, t0, serialise(_tf_message(typestore, items), TF_MESSAGE))
            tf_connection = None
            if tf:
                tf_connection = pose_connections[0] if on_tf else writer.add_connection(
                    "/tf", TF_MESSAGE, typestore=typestore)
            events = sorted(tf)
            quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (len(times_ns), 1)) if orientations is None \
                else np.asarray(orientations)
            for t, stamp, xyz, q in zip(times_ns, stamps, np.asarray(positions).tolist(), quaternions.tolist(),
                                        strict=True):
                while events and events[0][0] <= t and tf_connection is not None:
                    when, child, where = events.pop(0)
                    entry = (when, frame_id, child, where, rotations.get(child, (0.0, 0.0, 0.0, 1.0)))
                    writer.write(tf_connection, int(when), serialise(_tf_message(typestore, [entry]), TF_MESSAGE))
                if on_tf:
                    payload = serialise(_tf_message(typestore, [(int(stamp), frame_id, "tool", xyz, q)]),
                                        TF_MESSAGE)
                else:
                    payload = serialise(_ros2_message(typestore, message_type, int(stamp), frame_id, xyz, q),
                                        message_type)
                for connection in pose_connections:
                    writer.write(connection, int(t), payload)
        if directory:
            return target
        (stored,) = [p for p in folder.iterdir() if p.name != "metadata.yaml"]
        shutil.move(stored, target)
    return target


def trace_samples(n: int = 150, rate: float = 100.0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 3-D stroke with a little deterministic wobble: times ns (n,), positions m (n, 3)."""
    k = np.arange(n)
    times_ns = TRACE_START_NS + (k * (1e9 / rate)).astype(np.int64) + (k % 3)  # a little jitter
    s = k / (n - 1)
    wobble = np.random.default_rng(7).normal(scale=2e-4, size=(n, 3))
    positions = np.column_stack([0.1 * s, 0.05 * np.sin(np.pi * s), 0.02 + 0.01 * s]) + wobble
    return times_ns, positions


def write_trace_csv(path: Path, times_ns: np.ndarray, positions: np.ndarray) -> None:
    lines = ["t,x,y,z,button"]
    for t, (x, y, z) in zip(times_ns.tolist(), positions.tolist(), strict=True):
        sec, ns = divmod(t, 1_000_000_000)
        lines.append(f"{sec}.{ns:09d},{x!r},{y!r},{z!r},0")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


TRACE_FIDUCIALS = {"fiducials": {"start": [0.0, 0.0, 0.02], "target": [0.1, 0.0, 0.03]}}
BAG_TF = {"object/cup": (120.0, 40.0, 0.0), "object/paper": (-50.0, 10.0, 0.0)}  # mm


def build(out_dir: Path) -> list[Path]:
    """Write every fixture under ``out_dir``; the paths written, in order."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    synth_dir = out_dir / "line-drawing"
    synth_dir.mkdir(exist_ok=True)
    for index, demo in enumerate(recording.synthesise_set("line-drawing", n=3, seed=7, rate=100.0)):
        path = synth_dir / recording.demo_file_name(index)
        mcap_io.write_demonstration(path, demo)
        written.append(path)
    times_ns, positions = trace_samples()
    csv_path = out_dir / "trace.csv"
    write_trace_csv(csv_path, times_ns, positions)
    (out_dir / "trace.fiducials.json").write_text(json.dumps(TRACE_FIDUCIALS, indent=2) + "\n")
    mcap_io.write_demonstration(out_dir / "trace.mcap", recording.replay(csv_path))
    written += [csv_path, out_dir / "trace.fiducials.json", out_dir / "trace.mcap"]
    bag = write_ros2_bag(out_dir / "geomagic-bag.mcap", topic="/Geomagic/pose", times_ns=times_ns[:100],
                         positions=positions[:100] * 1000, tf_static=BAG_TF)
    replayed = recording.replay(bag, units="mm")
    mcap_io.write_demonstration(out_dir / "geomagic.mcap", replayed)
    written += [bag, out_dir / "geomagic.mcap"]
    written.append(write_new_scene(out_dir / "scenes" / "line-drawing-new.json"))
    return written


def write_new_scene(path: Path) -> Path:
    """A line-drawing scene none of the synthesised demonstrations used (make demo reproduces it)."""
    path.parent.mkdir(exist_ok=True)
    scene = scenarios.random_scene(np.random.default_rng(2026))
    fiducials = {name: [round(float(v), 4) for v in scene[name]] for name in sorted(scene)}
    path.write_text(json.dumps({"fiducials": fiducials}, indent=2) + "\n")
    return path


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m tests.support.make_fixtures OUT_DIR", file=sys.stderr)
        return 2
    for path in build(Path(argv[0])):
        print(f"{path} ({path.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
