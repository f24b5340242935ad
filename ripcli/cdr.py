"""A small CDR (XCDR1 plain) codec for the few ROS 2 messages a stylus recording uses.

Boundary helper: bytes in, plain values out; no files. Decoders read what ROS 2 bags in MCAP hold
(message encoding ``cdr``): ``geometry_msgs/msg/PoseStamped``, ``geometry_msgs/msg/PointStamped``
and ``tf2_msgs/msg/TFMessage``. The encoders exist so tests and fixtures can write real ROS 2 bags.

Layout rules (OMG CDR as used by ROS 2 middlewares):

- a 4-byte encapsulation header: ``00 00`` big endian or ``00 01`` little endian (XCDR1 plain),
  ``00 06`` / ``00 07`` for plain XCDR2 (same layout, but nothing is aligned beyond 4 bytes), then
  2 option bytes that carry no data;
- every primitive of size n starts at an offset that is a multiple of min(n, max alignment),
  counted from the end of the encapsulation header;
- a string is a uint32 length that counts the terminating NUL, the UTF-8 bytes, then the NUL;
- a sequence is a uint32 element count followed by the elements.

``std_msgs/Header`` is ``builtin_interfaces/Time stamp`` (int32 sec, uint32 nanosec) then
``string frame_id``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

_ENCAPSULATIONS = {  # identifier -> (byte order, largest alignment)
    0x0000: (">", 8),
    0x0001: ("<", 8),
    0x0006: (">", 4),
    0x0007: ("<", 4),
}
_NAMES = {0x0002: "PL_CDR_BE", 0x0003: "PL_CDR_LE", 0x0008: "PL_CDR2_BE", 0x0009: "PL_CDR2_LE",
          0x000A: "D_CDR2_BE", 0x000B: "D_CDR2_LE"}
NS_PER_S = 1_000_000_000

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
POINT_STAMPED = "geometry_msgs/msg/PointStamped"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"


class CdrError(ValueError):
    """The bytes are not a valid CDR encoding of the expected message (caught at the boundary)."""


@dataclass(frozen=True)
class Stamped:
    """A decoded PoseStamped or PointStamped: stamp in ns, frame, position (x, y, z) in source units."""

    stamp_ns: int
    frame_id: str
    position: tuple[float, float, float]


@dataclass(frozen=True)
class Transform:
    """One geometry_msgs/TransformStamped of a TFMessage (translation in source units)."""

    stamp_ns: int
    parent_frame_id: str
    child_frame_id: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]  # x, y, z, w


class CdrReader:
    """Sequential reader over one CDR-encoded message."""

    def __init__(self, data: bytes | memoryview) -> None:
        self._data = memoryview(data)
        if len(self._data) < 4:
            raise CdrError(f"message of {len(self._data)} bytes is shorter than the CDR header")
        ident = int.from_bytes(self._data[0:2], "big")
        if ident not in _ENCAPSULATIONS:
            name = _NAMES.get(ident, f"0x{ident:04x}")
            raise CdrError(f"unsupported CDR encapsulation {name} (plain CDR/XCDR1 only)")
        self._order, self._max_align = _ENCAPSULATIONS[ident]
        self._offset = 4

    def _take(self, fmt: str, size: int) -> tuple:
        self._offset += (-(self._offset - 4)) % min(size, self._max_align)
        end = self._offset + struct.calcsize(fmt)
        if end > len(self._data):
            raise CdrError(f"message ends at byte {len(self._data)} while reading byte {end}")
        values = struct.unpack_from(self._order + fmt, self._data, self._offset)
        self._offset = end
        return values

    def uint32(self) -> int:
        return self._take("I", 4)[0]

    def int32(self) -> int:
        return self._take("i", 4)[0]

    def float64s(self, count: int) -> tuple[float, ...]:
        return self._take(f"{count}d", 8)

    def string(self) -> str:
        length = self.uint32()
        end = self._offset + length
        if end > len(self._data):
            raise CdrError(f"string of {length} bytes runs past the end of the message")
        raw = bytes(self._data[self._offset:end])
        self._offset = end
        if length == 0:  # some writers encode "" without its NUL
            return ""
        if raw[-1] != 0:
            raise CdrError("string is not NUL-terminated")
        try:
            return raw[:-1].decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError("string is not valid UTF-8") from exc

    def header(self) -> tuple[int, str]:
        """std_msgs/Header: (stamp in ns, frame_id)."""
        sec = self.int32()
        nanosec = self.uint32()
        if nanosec >= NS_PER_S:
            raise CdrError(f"header stamp nanosec {nanosec} is not below 1e9")
        return sec * NS_PER_S + nanosec, self.string()


class CdrWriter:
    """Sequential writer, the mirror of CdrReader (tests and fixtures write ROS 2 bags with it)."""

    def __init__(self, *, little_endian: bool = True, xcdr2: bool = False) -> None:
        ident = (0x0006 if xcdr2 else 0x0000) | (1 if little_endian else 0)
        self._order, self._max_align = _ENCAPSULATIONS[ident]
        self._buffer = bytearray(ident.to_bytes(2, "big") + b"\x00\x00")

    def _put(self, fmt: str, size: int, *values: object) -> None:
        self._buffer += b"\x00" * ((-(len(self._buffer) - 4)) % min(size, self._max_align))
        self._buffer += struct.pack(self._order + fmt, *values)

    def uint32(self, value: int) -> None:
        self._put("I", 4, value)

    def int32(self, value: int) -> None:
        self._put("i", 4, value)

    def float64s(self, values: tuple[float, ...] | list[float]) -> None:
        self._put(f"{len(values)}d", 8, *values)

    def string(self, value: str) -> None:
        raw = value.encode("utf-8") + b"\x00"
        self.uint32(len(raw))
        self._buffer += raw

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nanosec = divmod(stamp_ns, NS_PER_S)
        self.int32(sec)
        self.uint32(nanosec)
        self.string(frame_id)

    def getvalue(self) -> bytes:
        return bytes(self._buffer)


def decode_pose_stamped(data: bytes | memoryview) -> Stamped:
    """geometry_msgs/msg/PoseStamped -> stamp, frame, position (the orientation is read and dropped)."""
    reader = CdrReader(data)
    stamp_ns, frame_id = reader.header()
    x, y, z, *_ = reader.float64s(7)
    return Stamped(stamp_ns, frame_id, (x, y, z))


def decode_point_stamped(data: bytes | memoryview) -> Stamped:
    """geometry_msgs/msg/PointStamped -> stamp, frame, point."""
    reader = CdrReader(data)
    stamp_ns, frame_id = reader.header()
    x, y, z = reader.float64s(3)
    return Stamped(stamp_ns, frame_id, (x, y, z))


STAMPED_DECODERS = {POSE_STAMPED: decode_pose_stamped, POINT_STAMPED: decode_point_stamped}


def decode_tf_message(data: bytes | memoryview) -> list[Transform]:
    """tf2_msgs/msg/TFMessage -> its transforms in order."""
    reader = CdrReader(data)
    count = reader.uint32()
    if count > len(data):  # each transform takes far more than a byte: a corrupt count
        raise CdrError(f"TFMessage claims {count} transforms in {len(data)} bytes")
    transforms = []
    for _ in range(count):
        stamp_ns, parent = reader.header()
        child = reader.string()
        tx, ty, tz, qx, qy, qz, qw = reader.float64s(7)
        transforms.append(Transform(stamp_ns, parent, child, (tx, ty, tz), (qx, qy, qz, qw)))
    return transforms


def encode_pose_stamped(stamp_ns: int, frame_id: str, position: tuple[float, float, float],
                        orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0),
                        *, little_endian: bool = True, xcdr2: bool = False) -> bytes:
    writer = CdrWriter(little_endian=little_endian, xcdr2=xcdr2)
    writer.header(stamp_ns, frame_id)
    writer.float64s(tuple(position) + tuple(orientation))
    return writer.getvalue()


def encode_point_stamped(stamp_ns: int, frame_id: str, point: tuple[float, float, float],
                         *, little_endian: bool = True, xcdr2: bool = False) -> bytes:
    writer = CdrWriter(little_endian=little_endian, xcdr2=xcdr2)
    writer.header(stamp_ns, frame_id)
    writer.float64s(tuple(point))
    return writer.getvalue()


def encode_tf_message(transforms: list[Transform], *, little_endian: bool = True,
                      xcdr2: bool = False) -> bytes:
    writer = CdrWriter(little_endian=little_endian, xcdr2=xcdr2)
    writer.uint32(len(transforms))
    for item in transforms:
        writer.header(item.stamp_ns, item.parent_frame_id)
        writer.string(item.child_frame_id)
        writer.float64s(tuple(item.translation) + tuple(item.rotation))
    return writer.getvalue()


# ros2msg schema texts as ROS 2 bags carry them: the message, then each dependency after a
# separator line and "MSG: package/Type". Comments are left out; the fields are the real ones.
_SEPARATOR = "=" * 80
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"


def _definition(main: str, *dependencies: tuple[str, str]) -> str:
    parts = [main]
    for name, text in dependencies:
        parts.append(f"{_SEPARATOR}\nMSG: {name}\n{text}")
    return "\n".join(parts)


MESSAGE_DEFINITIONS = {
    POSE_STAMPED: _definition(
        "std_msgs/Header header\nPose pose\n",
        ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Pose", "Point position\nQuaternion orientation\n"),
        ("geometry_msgs/Point", _POINT), ("geometry_msgs/Quaternion", _QUATERNION)),
    POINT_STAMPED: _definition(
        "std_msgs/Header header\nPoint point\n",
        ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME), ("geometry_msgs/Point", _POINT)),
    TF_MESSAGE: _definition(
        "geometry_msgs/TransformStamped[] transforms\n",
        ("geometry_msgs/TransformStamped", "std_msgs/Header header\nstring child_frame_id\n"
                                           "Transform transform\n"),
        ("std_msgs/Header", _HEADER), ("builtin_interfaces/Time", _TIME),
        ("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
        ("geometry_msgs/Vector3", _POINT), ("geometry_msgs/Quaternion", _QUATERNION)),
}
