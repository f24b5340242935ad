"""ROS 2 messages and bags through ``rosbags``, the pure-Python rosbag2 reader (extra ``ripcli[ros2]``).

Boundary helper: no ripcli types, plain values out. Two jobs:

- ``read_bag``: the connections and messages of a rosbag2 recording that ``mcap_io`` does not read
  itself: a bag directory (``metadata.yaml`` + storage files, sqlite3 or mcap, file- or
  message-compressed, split into several files), or a bare ``.db3`` storage file;
- ``Decoder``: CDR payloads -> stamp, frame and pose, with the type store built from the message
  definitions the bag carries (ros2msg or ros2idl), or, for a bag without them, the store of the
  bag's ROS 2 distribution (``ros_distro`` in metadata.yaml; else the latest). Message-compressed
  payloads (zstd frames) are decompressed first, so a storage file taken out of such a bag reads too.

The pose message types: geometry_msgs Pose (no header: log times), PoseStamped,
PoseWithCovarianceStamped, PointStamped, TransformStamped, nav_msgs Odometry (each but PointStamped
with the tool's orientation); tf2_msgs TFMessage on /tf and /tf_static.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ripcli.core import frames
from ripcli.core.units import NS_PER_S
from ripcli.errors import first_line
from ripcli.io.compression import ZSTD_MAGIC, OverCap, unzstd

INSTALL = "pip install 'ripcli[ros2]'"
MAX_MESSAGE_BYTES = 64 * 1024**2  # one decompressed message: a pose is ~100 bytes

POSE = "geometry_msgs/msg/Pose"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POSE_WITH_COVARIANCE_STAMPED = "geometry_msgs/msg/PoseWithCovarianceStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"

IDENTITY = tuple(float(v) for v in frames.IDENTITY)  # x, y, z, w: a point has no orientation


def _vector(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _quaternion(q: Any) -> tuple[float, float, float, float]:
    return (float(q.x), float(q.y), float(q.z), float(q.w))


# type -> message -> (position, orientation x, y, z, w); a point has no orientation
POSE_TYPES: Mapping[str, Callable[[Any], tuple[tuple, tuple]]] = {
    POSE: lambda m: (_vector(m.position), _quaternion(m.orientation)),  # no header: log times, no frame
    POSE_STAMPED: lambda m: (_vector(m.pose.position), _quaternion(m.pose.orientation)),
    POSE_WITH_COVARIANCE_STAMPED: lambda m: (_vector(m.pose.pose.position), _quaternion(m.pose.pose.orientation)),
    POINT_STAMPED: lambda m: (_vector(m.point), IDENTITY),
    TRANSFORM_STAMPED: lambda m: (_vector(m.transform.translation), _quaternion(m.transform.rotation)),
    ODOMETRY: lambda m: (_vector(m.pose.pose.position), _quaternion(m.pose.pose.orientation)),
}


class Ros2Error(ValueError):
    """A payload or a bag rosbags cannot read (the caller names the file)."""


class MissingRosbags(ImportError):
    """rosbags is not installed; the message names the install command."""


def _rosbags() -> Any:
    try:
        import rosbags.rosbag2
        import rosbags.typesys
    except ImportError as exc:
        raise MissingRosbags(f"reading ROS 2 bags needs the rosbags library: {INSTALL}") from exc
    return rosbags


@dataclass(frozen=True)
class Stamped:
    """One pose message: header stamp (ns), frame, position and orientation in source units."""

    stamp_ns: int
    frame_id: str
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    child_frame_id: str = ""


def _stamp_ns(header: Any) -> int:
    sec, nanosec = int(header.stamp.sec), int(header.stamp.nanosec)
    if not 0 <= nanosec < NS_PER_S:
        raise Ros2Error(f"header stamp nanosec {nanosec} is not below 1e9")
    return sec * NS_PER_S + nanosec


def store_name(distro: str | None) -> str:
    """The rosbags type store of a ROS 2 distribution ("humble" -> ROS2_HUMBLE; unknown -> LATEST)."""
    stores = _rosbags().typesys.Stores
    name = f"ROS2_{(distro or '').strip().upper()}"
    return name if name in stores.__members__ else "LATEST"


class Decoder:
    """CDR payloads -> values, with the types of the bag's own definitions (else the distro's store)."""

    def __init__(self, definitions: Iterable[tuple[str, str, str]], distro: str | None = None) -> None:
        """``definitions``: (message type, format "ros2msg"/"ros2idl", text) as the bag carries them."""
        typesys = _rosbags().typesys
        types: dict[str, Any] = {}
        for msgtype, encoding, text in definitions:
            if not text.strip():
                continue
            try:
                if encoding == "ros2idl":
                    types.update(typesys.get_types_from_idl(text))
                else:
                    types.update(typesys.get_types_from_msg(text, msgtype))
            except Exception as exc:  # noqa: BLE001 - whatever a malformed definition provokes
                raise Ros2Error(f"the message definition of {msgtype} does not parse ({first_line(exc)})") from exc
        self.distro = distro
        self.typestore = typesys.get_typestore(getattr(typesys.Stores, store_name(distro)))
        try:
            self.typestore.register(types)
        except Exception as exc:  # noqa: BLE001 - a definition that contradicts the store
            raise Ros2Error(f"the bag's message definitions do not register ({first_line(exc)})") from exc

    def knows(self, msgtype: str) -> bool:
        return msgtype in self.typestore.fielddefs

    def message(self, payload: bytes | memoryview, msgtype: str) -> Any:
        data = bytes(payload)
        if data[:4] == ZSTD_MAGIC:  # a message-compressed bag's storage file read on its own
            data = _unzstd(data)
        try:
            return self.typestore.deserialize_cdr(data, msgtype)
        except Exception as exc:  # noqa: BLE001 - rosbags raises assorted errors on bad bytes
            raise Ros2Error(first_line(exc)) from exc

    def pose(self, payload: bytes | memoryview, msgtype: str) -> Stamped:
        message = self.message(payload, msgtype)
        try:
            position, orientation = POSE_TYPES[msgtype](message)
            child = str(getattr(message, "child_frame_id", ""))
            if msgtype == POSE:  # a bare Pose: a stamp of 0 (the reader takes the log times) and no frame
                return Stamped(0, "", position, orientation, child)
            return Stamped(_stamp_ns(message.header), str(message.header.frame_id), position, orientation, child)
        except (AttributeError, TypeError) as exc:
            raise Ros2Error(f"fields do not match {msgtype} ({first_line(exc)})") from exc

    def transforms(self, payload: bytes | memoryview) -> list[Stamped]:
        """A TFMessage: each TransformStamped, child frame in ``child_frame_id``."""
        message = self.message(payload, TF_MESSAGE)
        try:
            return [Stamped(_stamp_ns(t.header), str(t.header.frame_id), _vector(t.transform.translation),
                            _quaternion(t.transform.rotation), str(t.child_frame_id))
                    for t in message.transforms]
        except (AttributeError, TypeError) as exc:
            raise Ros2Error(f"fields do not match {TF_MESSAGE} ({first_line(exc)})") from exc


class CompressionError(Ros2Error):
    """A message's or storage file's zstd compression is damaged or decompresses past its cap: said
    as such, not as the message's fields."""


def _unzstd(data: bytes) -> bytes:
    import zstandard  # the mcap package's dependency

    try:
        out = unzstd(data, MAX_MESSAGE_BYTES)
    except OverCap as exc:
        raise CompressionError(f"zstd-compressed, and {exc} for one message") from exc
    except zstandard.ZstdError as exc:
        raise CompressionError(f"zstd-compressed, but it does not decompress ({first_line(exc)})") from exc
    if len(out) > MAX_MESSAGE_BYTES:
        raise CompressionError(f"zstd-compressed, and decompresses to over the {MAX_MESSAGE_BYTES}-byte cap "
                               f"for one message")
    return out


MAX_STORAGE_BYTES = 2 * 1024**3  # one decompressed storage file, as ripcli.io.mcap's MAX_LOG_BYTES


def check_compressed_storage(directory: Path) -> None:
    """CompressionError naming the file unless every zstd-compressed storage file of a bag directory
    (rosbag2 file compression) decompresses to at most MAX_STORAGE_BYTES (counted, not kept)."""
    import zstandard

    from ripcli.io.compression import zstd_size_at_most

    for storage in storage_files(directory):
        if not storage.name.endswith(".zstd"):
            continue
        with storage.open("rb") as handle:
            try:
                size = zstd_size_at_most(handle, MAX_STORAGE_BYTES)
            except zstandard.ZstdError as exc:
                raise CompressionError(f"{storage.name}: zstd-compressed, but it does not decompress "
                                       f"({first_line(exc)})") from exc
        if size > MAX_STORAGE_BYTES:
            raise CompressionError(f"{storage.name}: zstd-compressed, and decompresses to over the "
                                   f"{MAX_STORAGE_BYTES}-byte cap for one storage file")


@dataclass(frozen=True)
class BagTopic:
    """One topic of a bag: type, its definition as stored, payloads and receive times (ns)."""

    topic: str
    msgtype: str
    encoding: str  # "ros2msg", "ros2idl" or "" (no definition stored)
    definition: str
    payloads: list[bytes]
    log_times: list[int]


@dataclass(frozen=True)
class Bag:
    """What ``read_bag`` found: the topics (all of them; payloads only where wanted) and the distro."""

    topics: list[BagTopic]
    distro: str | None
    storage: str        # "sqlite3" or "mcap"
    compression: str    # "", "file" or "message"


def read_bag(path: str | os.PathLike[str], wanted: Callable[[str, str], bool]) -> Bag:
    """A rosbag2 directory or bare .db3 file, decompressed; payloads of the (topic, type)s ``wanted``.

    Ros2Error (one line, no file name) for a bag rosbags refuses; OSErrors pass through.
    """
    rosbag2 = _rosbags().rosbag2
    path = Path(path)
    if path.is_dir():
        check_compressed_storage(path)  # before rosbags decompresses it, without a bound
    try:
        with rosbag2.Reader(path) as reader:
            meta = reader.storage.metadata if hasattr(reader, "storage") else reader.metadata
            if getattr(meta, "compression_mode", None) == "message":
                # rosbags would zstd.decompress each payload without a bound; handed over compressed,
                # they go through Decoder.message and ripcli.io.compression (MAX_MESSAGE_BYTES each)
                holder = reader.storage if hasattr(reader, "storage") else reader
                holder.metadata = meta._replace(compression_mode=None)
            files = storage_files(path) if path.is_dir() else [path]
            storage = "mcap" if any(p.name.endswith((".mcap", ".mcap.zstd")) for p in files) else "sqlite3"
            topics, by_id = [], {}
            for connection in reader.connections:
                msgdef = connection.msgdef
                encoding = {"MSG": "ros2msg", "IDL": "ros2idl"}.get(getattr(msgdef.format, "name", ""), "")
                topic = BagTopic(connection.topic, connection.msgtype, encoding, msgdef.data if encoding else "",
                                 [], [])
                topics.append(topic)
                if wanted(connection.topic, connection.msgtype):
                    by_id[connection.id] = topic
            selected = [c for c in reader.connections if c.id in by_id]
            if selected:
                for connection, timestamp, data in reader.messages(connections=selected):
                    bucket = by_id[connection.id]
                    bucket.payloads.append(bytes(data))
                    bucket.log_times.append(int(timestamp))
            return Bag(topics, getattr(meta, "ros_distro", None) or None, storage,
                       getattr(meta, "compression_mode", None) or "")
    except (OSError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - ReaderError, YAML, sqlite, zstd errors of a damaged bag
        raise Ros2Error(first_line(exc)) from exc


STORAGE_SUFFIXES = (".mcap", ".db3", ".mcap.zstd", ".db3.zstd")


def storage_files(directory: Path) -> list[Path]:
    """The rosbag2 storage files in a bag directory, by name ([] if it cannot be listed)."""
    try:
        return sorted(p for p in directory.iterdir() if p.name.endswith(STORAGE_SUFFIXES) and p.is_file())
    except OSError:
        return []


def salvage_hint(directory: Path) -> str:
    """``"pass its storage file DIR/x.mcap to salvage ..."`` for a bag directory that does not read as a
    whole (a recorder killed mid-run leaves a truncated storage file and no metadata.yaml); "" if the
    directory holds no storage file. The file alone goes through ripcli's own MCAP reader, which
    salvages a truncated file."""
    files = storage_files(directory)
    if len(files) == 1:
        return f"pass its storage file {files[0]} to salvage what was recorded"
    shown = ", ".join(map(str, files[:3])) + (", ..." if len(files) > 3 else "")
    return f"pass one of its storage files ({shown}) to salvage what it recorded" if files else ""


def is_bag_directory(path: Path) -> bool:
    return path.is_dir() and (path / "metadata.yaml").is_file()
