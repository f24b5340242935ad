"""Demonstration logs in MCAP: the canonical ripcli format, and the foreign pose logs it replays.

Boundary module. The canonical log (docs/log-format.md) is one demonstration per file: profile
"", JSON messages with Foxglove's well-known schemas so Foxglove opens it as is:

- ``/stylus/pose``      foxglove.PoseInFrame, one message per sample, metres, frame "world";
                        log_time = publish_time = sample time (ns), sequence = sample index;
- ``/tf``               foxglove.FrameTransforms, world -> object/<name>, at the first sample and
                        whenever a fiducial moves; the rotation is the fiducial's orientation
                        (identity for a point fiducial; metadata ``oriented_fiducials`` lists the
                        fiducials whose rotation is real, so a round trip keeps points points);
- ``/scene/objects``    foxglove.SceneUpdate, a labelled sphere per fiducial, locked to its frame;
- metadata ``ripcli.demonstration``: string map of JSON-encoded values (scenario, units, rate,
  frames, source, seed, n_dims, ripcli_version, and the rest of Demonstration.metadata).

Written with zstd chunks, every index, chunk/summary/data-section CRCs, atomically, and byte for
byte the same for the same Demonstration (no clock; the header names ripcli and its version).
Reading checks all three CRCs. Foreign logs (``read_pose_log``) are ROS 2 bags or Foxglove-style
JSON logs. ROS 2 bags are MCAP files (read here, CDR decoded by ``ros2_io`` through rosbags), bag
directories and .db3 files (read by rosbags), or any of those files zstd-compressed (rosbag2's file
compression); docs/log-format.md lists the message types.
"""

from __future__ import annotations

import io
import json
import os
import re
import struct
import warnings
import zlib
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from itertools import chain, repeat
from operator import contains
from pathlib import Path
from types import MappingProxyType
from typing import IO, Any

import numpy as np
import zstandard
from mcap import records as mcap_records
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Header, Message, Metadata, Schema
from numpy.typing import NDArray

from ripcli import __version__
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.errors import DataError, LogError, RipcliWarning
from ripcli.io import protobuf as protobuf_io
from ripcli.io import ros2 as ros2_io
from ripcli.io.files import atomic_output, read_bounded, read_errors

POSE_TOPIC = "/stylus/pose"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
SCENE_TOPIC = "/scene/objects"
METADATA_NAME = "ripcli.demonstration"
WORLD_FRAME = "world"
OBJECT_PREFIX = "object/"
POSE_IN_FRAME = "foxglove.PoseInFrame"
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
SCENE_UPDATE = "foxglove.SceneUpdate"
LIBRARY = f"ripcli {__version__}"  # fixed header string: no mcap version, no clock
CHUNK_SIZE = 256 * 1024  # bytes before compression: small enough that a truncated log keeps most chunks
NS_PER_S = 1_000_000_000
MCAP_MAGIC = b"\x89MCAP0\r\n"
MAX_LOG_BYTES = 2 * 1024**3  # one demonstration; a 10-minute 1 kHz log is 37 MB
MAX_CHUNK_BYTES = 1024**3    # uncompressed; refuses a chunk header that would allocate without bound
MAX_STAMP_SEC = (2**63 - 1) // 1_000_000_000  # int64 ns
FIDUCIAL_RADIUS = 0.01  # m, drawn sphere radius

Int64Array = NDArray[np.int64]
FloatArray = NDArray[np.float64]


# --------------------------------------------------------------------------- JSON schemas
def _number() -> dict:
    return {"type": "number"}


def _object(title: str, properties: dict[str, dict], description: str = "") -> dict:
    schema = {"title": title, "type": "object", "properties": properties, "required": list(properties)}
    if description:
        schema["description"] = description
    return schema


def _time() -> dict:
    return {"type": "object", "title": "time", "required": ["sec", "nsec"], "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1}}}


def _vector3(title: str = "foxglove.Vector3") -> dict:
    return _object(title, {"x": _number(), "y": _number(), "z": _number()})


def _quaternion() -> dict:
    return _object("foxglove.Quaternion", {"x": _number(), "y": _number(), "z": _number(), "w": _number()})


def _pose() -> dict:
    return _object("foxglove.Pose", {"position": _vector3(), "orientation": _quaternion()})


def _color() -> dict:
    return _object("foxglove.Color", {"r": _number(), "g": _number(), "b": _number(), "a": _number()})


def _array(items: dict) -> dict:
    return {"type": "array", "items": items}


def _pose_in_frame_schema() -> dict:
    return _object(POSE_IN_FRAME, {"timestamp": _time(), "frame_id": {"type": "string"}, "pose": _pose()},
                   "A timestamped pose for an object or reference frame in 3D space")


def _frame_transforms_schema() -> dict:
    transform = _object("foxglove.FrameTransform", {
        "timestamp": _time(), "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _vector3(), "rotation": _quaternion()})
    return _object(FRAME_TRANSFORMS, {"transforms": _array(transform)}, "An array of FrameTransform messages")


def _scene_update_schema() -> dict:
    """SceneUpdate with the primitives ripcli draws spelled out; the others are declared as arrays."""
    sized = {"pose": _pose(), "size": _vector3(), "color": _color()}
    text = _object("foxglove.TextPrimitive", {
        "pose": _pose(), "billboard": {"type": "boolean"}, "font_size": _number(),
        "scale_invariant": {"type": "boolean"}, "color": _color(), "text": {"type": "string"}})
    entity = _object("foxglove.SceneEntity", {
        "timestamp": _time(), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": {"type": "object", "title": "duration", "required": ["sec", "nsec"], "properties": {
            "sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1}}},
        "frame_locked": {"type": "boolean"},
        "metadata": _array(_object("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                              "value": {"type": "string"}})),
        "arrows": {"type": "array"},
        "cubes": _array(_object("foxglove.CubePrimitive", sized)),
        "spheres": _array(_object("foxglove.SpherePrimitive", sized)),
        "cylinders": {"type": "array"}, "lines": {"type": "array"}, "triangles": {"type": "array"},
        "texts": _array(text), "models": {"type": "array"}})
    deletion = {"title": "foxglove.SceneEntityDeletion", "type": "object",
                "required": ["timestamp", "type", "id"],
                "properties": {"timestamp": _time(), "type": {"type": "integer", "enum": [0, 1]},
                               "id": {"type": "string"}}}
    return _object(SCENE_UPDATE, {"deletions": _array(deletion), "entities": _array(entity)},
                   "An update to the entities displayed in a 3D scene")


SCHEMAS: Mapping[str, dict] = MappingProxyType({
    POSE_IN_FRAME: _pose_in_frame_schema(),
    FRAME_TRANSFORMS: _frame_transforms_schema(),
    SCENE_UPDATE: _scene_update_schema(),
})


# --------------------------------------------------------------------------- writing
def sample_times_ns(demo: Demonstration) -> Int64Array:
    """Absolute sample times in ns: start_ns + round(times * 1e9) (the log quantises time to 1 ns)."""
    offsets = np.rint(demo.times * NS_PER_S)
    if offsets[-1] >= 2**63 - demo.start_ns or demo.start_ns < 0:
        raise DataError(f"demonstration times {demo.start_ns} ns + {demo.duration} s do not fit MCAP's "
                        f"unsigned 64-bit ns (start_ns must be >= 0)")
    ns = demo.start_ns + offsets.astype(np.int64)
    if np.any(np.diff(ns) <= 0):
        index = int(np.flatnonzero(np.diff(ns) <= 0)[0])
        raise DataError(f"samples {index} and {index + 1} are less than 1 ns apart; the log keeps "
                        f"integer ns (resample with --rate)")
    return ns


def _stamp(ns: int) -> str:
    sec, nsec = divmod(ns, NS_PER_S)
    return f'{{"sec":{sec},"nsec":{nsec}}}'


_IDENTITY = '{"x":0.0,"y":0.0,"z":0.0,"w":1.0}'


def _xyz(point: Iterable[float]) -> str:
    x, y, z = (list(point) + [0.0, 0.0])[:3]
    return f'{{"x":{float(x)!r},"y":{float(y)!r},"z":{float(z)!r}}}'


def _pose_payloads(ns: Int64Array, positions: FloatArray) -> list[bytes]:
    """foxglove.PoseInFrame JSON per sample; f-strings (repr is exact and json.dumps-identical)."""
    full = positions if positions.shape[1] == 3 else np.column_stack([positions, np.zeros(len(positions))])
    out = []
    for t, (x, y, z) in zip(ns.tolist(), full.tolist(), strict=True):
        out.append(f'{{"timestamp":{_stamp(t)},"frame_id":"{WORLD_FRAME}","pose":{{"position":'
                   f'{{"x":{x!r},"y":{y!r},"z":{z!r}}},"orientation":{_IDENTITY}}}}}'.encode())
    return out


def _fiducial_events(demo: Demonstration, start_ns: int) -> list[tuple[int, dict[str, tuple]]]:
    """(log time, name -> (position, quaternion or None)) for the first sample (every fiducial) and
    each later move or turn."""
    events: dict[int, dict[str, tuple]] = {start_ns: {}}
    for name, track in demo.fiducials.items():
        rotations = track.orientations if track.oriented else [None] * len(track.times)
        events[start_ns][name] = (track.at(np.zeros(1))[0], rotations[0])
        for t, position, rotation in zip(track.times.tolist(), track.positions, rotations, strict=True):
            if t > 0:
                events.setdefault(start_ns + int(np.rint(t * NS_PER_S)), {})[name] = (position, rotation)
    return sorted(events.items())


def _quaternion_json(q: FloatArray | None) -> str:
    if q is None:
        return _IDENTITY
    x, y, z, w = (float(v) for v in q)
    return f'{{"x":{x!r},"y":{y!r},"z":{z!r},"w":{w!r}}}'


def _frame_transforms_payload(ns: int, moved: Mapping[str, Any]) -> bytes:
    """One FrameTransforms message; each value a position, or a (position, quaternion or None) pair."""
    pairs = {name: value if isinstance(value, tuple) else (value, None) for name, value in moved.items()}
    transforms = [f'{{"timestamp":{_stamp(ns)},"parent_frame_id":"{WORLD_FRAME}","child_frame_id":'
                  f'{json.dumps(OBJECT_PREFIX + name)},"translation":{_xyz(p)},"rotation":{_quaternion_json(q)}}}'
                  for name, (p, q) in pairs.items()]
    return ('{"transforms":[' + ",".join(transforms) + "]}").encode()


_PALETTE = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
            (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5)]


def _scene_update_payload(ns: int, names: Iterable[str]) -> bytes:
    """One labelled sphere per fiducial, frame-locked to object/<name> so /tf moves it."""
    entities = []
    for i, name in enumerate(names):
        r, g, b = _PALETTE[i % len(_PALETTE)]
        identity = json.loads(_IDENTITY)
        origin = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": identity}
        label_at = {"position": {"x": 0.0, "y": 0.0, "z": 2 * FIDUCIAL_RADIUS}, "orientation": identity}
        diameter = 2 * FIDUCIAL_RADIUS
        entities.append({
            "timestamp": json.loads(_stamp(ns)), "frame_id": OBJECT_PREFIX + name, "id": name,
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": True,
            "metadata": [{"key": "fiducial", "value": name}],
            "arrows": [], "cubes": [],
            "spheres": [{"pose": origin, "size": {"x": diameter, "y": diameter, "z": diameter},
                         "color": {"r": r, "g": g, "b": b, "a": 1.0}}],
            "cylinders": [], "lines": [], "triangles": [],
            "texts": [{"pose": label_at, "billboard": True, "font_size": 14.0, "scale_invariant": True,
                       "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}, "text": name}],
            "models": []})
    return json.dumps({"deletions": [], "entities": entities}, separators=(",", ":")).encode()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON")


def estimate_rate(times_ns: Int64Array) -> float:
    """Hz, from the median sample interval (6 significant digits)."""
    median = float(np.median(np.diff(times_ns)))
    return float(f"{NS_PER_S / median:.6g}")


def log_metadata(demo: Demonstration, ns: Int64Array) -> dict[str, str]:
    """The ``ripcli.demonstration`` record: every key sorted, every value JSON-encoded."""
    values: dict[str, Any] = {"scenario": None, "source": None, "seed": None}
    values.update(demo.metadata)
    values.setdefault("rate", estimate_rate(ns))
    values.pop("oriented_fiducials", None)  # stated by the tracks themselves, never copied from a source
    oriented = sorted(name for name, track in demo.fiducials.items() if track.oriented)
    if oriented:  # absent when there are none: logs of point fiducials keep their bytes
        values["oriented_fiducials"] = oriented
    values.update({
        "units": "m", "n_dims": demo.n_dims, "ripcli_version": __version__,
        "frames": {"positions": WORLD_FRAME, "fiducials": {n: OBJECT_PREFIX + n for n in demo.fiducials}}})
    encoded = {}
    for key in sorted(values):
        try:
            encoded[str(key)] = json.dumps(values[key], sort_keys=True, separators=(",", ":"),
                                           allow_nan=False, default=_json_default)
        except (TypeError, ValueError) as exc:
            raise DataError(f"metadata {key!r} = {values[key]!r} cannot be stored as JSON ({exc})") from exc
    return encoded


def encode_demonstration(stream: IO[bytes], demo: Demonstration) -> None:
    """Write ``demo`` as a canonical log to a binary stream (deterministic bytes)."""
    from mcap.writer import CompressionType, IndexType, Writer  # here: 0.03 s that reading never needs

    ns = sample_times_ns(demo)
    writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                    index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                    use_chunking=True, use_statistics=True, use_summary_offsets=True,
                    enable_crcs=True, enable_data_crcs=True)
    writer.start(profile="", library=LIBRARY)
    writer.add_metadata(METADATA_NAME, log_metadata(demo, ns))  # first, so a truncated log keeps it
    channels = {}
    for topic, schema_name in ((POSE_TOPIC, POSE_IN_FRAME), (TF_TOPIC, FRAME_TRANSFORMS),
                               (SCENE_TOPIC, SCENE_UPDATE)):
        schema = json.dumps(SCHEMAS[schema_name], separators=(",", ":")).encode()
        schema_id = writer.register_schema(schema_name, "jsonschema", schema)
        channels[topic] = writer.register_channel(topic, "json", schema_id)
    events = _fiducial_events(demo, int(ns[0])) if demo.fiducials else []
    if demo.fiducials:
        t0 = int(ns[0])
        writer.add_message(channels[SCENE_TOPIC], t0, _scene_update_payload(t0, demo.fiducials), t0, 0)
    payloads = _pose_payloads(ns, demo.positions)
    next_sample = 0
    pose_channel = channels[POSE_TOPIC]
    for sequence, (t_event, moved) in enumerate(events + [(None, {})]):
        stop = len(ns) if t_event is None else int(np.searchsorted(ns, t_event, side="left"))
        for i in range(next_sample, stop):  # samples strictly before the event
            t = int(ns[i])
            writer.add_message(pose_channel, t, payloads[i], t, i)
        next_sample = max(next_sample, stop)
        if t_event is not None:
            writer.add_message(channels[TF_TOPIC], t_event, _frame_transforms_payload(t_event, moved),
                               t_event, sequence)
    writer.finish()


def demonstration_bytes(demo: Demonstration) -> bytes:
    """The canonical log of ``demo`` in memory."""
    buffer = io.BytesIO()
    encode_demonstration(buffer, demo)
    return buffer.getvalue()


# the pieces other writers of Foxglove-style logs build on (path_io's reproduced paths)
object_schema, time_schema, array_schema, pose_schema = _object, _time, _array, _pose
IDENTITY_JSON = _IDENTITY
stamp_json, pose_payloads = _stamp, _pose_payloads
frame_transforms_payload, scene_update_payload = _frame_transforms_payload, _scene_update_payload


def write_demonstration(path: str | os.PathLike[str], demo: Demonstration) -> None:
    """Write ``demo`` to ``path`` as a canonical log, atomically (OutputError if it cannot)."""
    with atomic_output(path, "wb") as handle:
        encode_demonstration(handle, demo)


# --------------------------------------------------------------------------- reading: containers
@dataclass(frozen=True, eq=False)
class PoseLog:
    """The pose trace and fiducials of one log, in the log's own units (boundary value).

    times_ns : ndarray (n,) int64        ns, absolute, strictly increasing
    positions : ndarray (n, 3) float64   source units (m for canonical logs)
    fiducials : name -> (times_ns (m,) int64 absolute, positions (m, 3) float64)
    topic, schema_name : the pose channel read
    frame_id : the pose messages' frame
    time_source : "log_time" or "header.stamp"
    metadata : decoded ``ripcli.demonstration`` record ({} for a foreign log)
    profile : MCAP header profile ("" or "ros2", ...)
    truncated : True when the file was cut short and this is what could be recovered
    orientations : ndarray (n, 4) float64 or None   the pose messages' quaternions (x, y, z, w), ROS 2
    fiducial_rotations : name -> (m, 4) quaternions (x, y, z, w) of each fiducial track's entries
                         (``log_orientations``: which of them a log stands for)
    """

    times_ns: Int64Array
    positions: FloatArray
    fiducials: Mapping[str, tuple[Int64Array, FloatArray]]
    topic: str
    schema_name: str
    frame_id: str
    time_source: str
    metadata: Mapping[str, Any] = field(default_factory=dict)
    profile: str = ""
    truncated: bool = False
    orientations: FloatArray | None = None
    fiducial_rotations: Mapping[str, FloatArray] = field(default_factory=dict)


def log_orientations(log: PoseLog) -> dict[str, FloatArray]:
    """The fiducials' orientations a log stands for: every /tf rotation of a foreign log (ROS 2 and
    Foxglove transforms carry one); in a ripcli log only those of the fiducials its metadata lists as
    ``oriented_fiducials`` (the others are points, written with the identity)."""
    if log.metadata:
        listed = log.metadata.get("oriented_fiducials", [])
        names = set(listed) if isinstance(listed, list) else set()
        return {name: q for name, q in log.fiducial_rotations.items() if name in names}
    out = {}
    for name, q in log.fiducial_rotations.items():
        norms = np.linalg.norm(q, axis=1)
        if np.all(np.isfinite(norms)) and np.all(norms > 1e-12):
            out[name] = q
        else:  # an unset (all-zero) rotation in a hand-made bag: the position is still good
            warnings.warn(f"fiducial {name!r}: a /tf rotation is zero or non-finite; taking it as a point "
                          f"(orientation unknown)", RipcliWarning, stacklevel=2)
    return out


@dataclass
class _Content:
    """Schemas, channels, wanted messages and metadata of one file, however it was read."""

    schemas: dict[int, Schema]
    channels: dict[int, Channel]
    messages: dict[int, tuple[list[bytes], list[int]]]  # channel id -> (payloads, log times)
    metadata: dict[str, dict[str, str]]
    profile: str
    truncated: bool = False
    counts: dict[int, int] = field(default_factory=dict)  # channel id -> messages (from statistics)
    distro: str | None = None  # ROS 2 distribution a bag names (metadata.yaml or the rosbag2 record)
    _decoder: ros2_io.Decoder | None = None
    _protobuf: protobuf_io.Decoder | None = None

    def schema_name(self, channel: Channel) -> str:
        schema = self.schemas.get(channel.schema_id)
        return schema.name if schema is not None else ""

    def decoder(self, path: Path) -> ros2_io.Decoder:
        """The CDR decoder for this file's ROS 2 types (built once, from the definitions it carries)."""
        if self._decoder is None:
            definitions = [(s.name, s.encoding, bytes(s.data).decode("utf-8", "replace"))
                           for s in self.schemas.values() if s.encoding in ("ros2msg", "ros2idl")]
            distro = self.distro or self.metadata.get("rosbag2", {}).get("ros_distro")
            try:
                self._decoder = ros2_io.Decoder(definitions, distro)
            except ros2_io.MissingRosbags as exc:
                raise LogError(f"{path}: {exc}") from exc
            except ros2_io.Ros2Error as exc:
                raise LogError(f"{path}: {exc}") from exc
        return self._decoder

    def protobuf(self, path: Path, channel: Channel) -> tuple[protobuf_io.Decoder, Schema]:
        """The protobuf decoder (mcap-protobuf-support) and the schema of ``channel``."""
        if self._protobuf is None:
            try:
                self._protobuf = protobuf_io.Decoder()
            except protobuf_io.MissingProtobuf as exc:
                raise LogError(f"{path}: {channel.topic} is {self.schema_name(channel)} in protobuf encoding; "
                               f"{exc}") from exc
        return self._protobuf, self.schemas[channel.schema_id]


ROS2_POSE_TYPES = tuple(ros2_io.POSE_TYPES)
# schema name -> the message encodings read
POSE_SCHEMAS = {POSE_IN_FRAME: ("json", "protobuf"), **{name: ("cdr",) for name in ROS2_POSE_TYPES}}
TF_SCHEMAS = {FRAME_TRANSFORMS: ("json", "protobuf"), ros2_io.TF_MESSAGE: ("cdr",)}
KNOWN_SCHEMAS = {**POSE_SCHEMAS, **TF_SCHEMAS}
SQLITE_MAGIC = b"SQLite format 3\x00"


def _read_bytes(path: Path) -> bytes:
    try:
        with read_errors(path, LogError, expected="an MCAP log"):
            data = read_bounded(path, MAX_LOG_BYTES)
    except MemoryError as exc:
        raise LogError(f"{path}: too large to read into memory") from exc
    if data is None:
        raise LogError(f"{path}: over the {MAX_LOG_BYTES // 1024**3} GiB limit for one demonstration "
                       f"log (cut it into one demonstration per file)")
    return data


def _unzstd_file(path: Path, data: bytes) -> bytes:
    """A zstd-compressed storage file (rosbag2 file compression, ``*.mcap.zstd``), bounded."""
    try:
        return _unzstd_bounded(data)
    except zstandard.ZstdError as exc:
        raise LogError(f"{path}: zstd-compressed, but it does not decompress ({_describe(exc)})") from exc


def _unzstd_bounded(data: bytes) -> bytes:
    out, size = [], 0
    for block in zstandard.ZstdDecompressor().read_to_iter(io.BytesIO(data)):
        size += len(block)
        if size > MAX_LOG_BYTES:
            raise zstandard.ZstdError(f"decompresses to over {MAX_LOG_BYTES // 1024**3} GiB")
        out.append(block)
    return b"".join(out)


def _bag_content(path: Path, bag: Path) -> _Content:
    """A rosbag2 directory or .db3 file through rosbags, as the same _Content an MCAP gives."""
    try:
        found = ros2_io.read_bag(bag, lambda topic, msgtype: msgtype in KNOWN_SCHEMAS)
    except ros2_io.MissingRosbags as exc:
        raise LogError(f"{path}: {exc}") from exc
    except ros2_io.Ros2Error as exc:
        hint = ros2_io.salvage_hint(bag) if bag.is_dir() else ""
        raise LogError(f"{path}: not a readable rosbag2 bag ({exc}){'; ' + hint if hint else ''}") from exc
    except OSError as exc:
        raise LogError(f"{path}: cannot read the bag ({exc.strerror or exc})") from exc
    content = _Content(schemas={}, channels={}, messages={}, metadata={}, profile="ros2", distro=found.distro)
    schema_ids: dict[str, int] = {}
    for topic in found.topics:
        if topic.msgtype not in schema_ids:
            schema_ids[topic.msgtype] = len(schema_ids) + 1
            content.schemas[schema_ids[topic.msgtype]] = Schema(
                id=schema_ids[topic.msgtype], name=topic.msgtype, encoding=topic.encoding,
                data=topic.definition.encode())
        channel_id = len(content.channels) + 1
        content.channels[channel_id] = Channel(id=channel_id, schema_id=schema_ids[topic.msgtype],
                                               topic=topic.topic, message_encoding="cdr", metadata={})
        if topic.payloads:
            content.messages[channel_id] = (topic.payloads, topic.log_times)
    return content


def _db3_content(path: Path, data: bytes, *, copy_needed: bool) -> _Content:
    """A bare sqlite3 storage file: rosbags opens it by its .db3 name, so a copy gets one if needed."""
    import tempfile

    if not copy_needed and path.suffix.lower() == ".db3":
        return _bag_content(path, path)
    with tempfile.TemporaryDirectory(prefix="ripcli-db3-") as folder:
        copy = Path(folder) / "bag.db3"
        copy.write_bytes(data)
        return _bag_content(path, copy)


_FOOTER_SIZE = 1 + 8 + 20
_DATA_END_SIZE = 1 + 8 + 4


def _footer(data: bytes) -> tuple[int, int, int] | None:
    """(summary_start, summary_offset_start, summary_crc), or None when the file is cut short."""
    if len(data) < 2 * len(MCAP_MAGIC) + _FOOTER_SIZE or not data.endswith(MCAP_MAGIC):
        return None
    at = len(data) - len(MCAP_MAGIC) - _FOOTER_SIZE
    opcode, length = struct.unpack_from("<BQ", data, at)
    if opcode != 0x02 or length != 20:
        return None
    return struct.unpack_from("<QQI", data, at + 9)


def _check_crcs(path: Path, data: bytes, footer: tuple[int, int, int]) -> None:
    """Summary CRC (footer) and data-section CRC (DataEnd); 0 means the writer did not compute one."""
    summary_start, _, summary_crc = footer
    footer_at = len(data) - len(MCAP_MAGIC) - _FOOTER_SIZE
    if summary_crc and summary_start:
        if zlib.crc32(memoryview(data)[summary_start:footer_at + 1 + 8 + 16]) != summary_crc:
            raise LogError(f"{path}: summary CRC mismatch - the file is corrupt (re-record or restore it)")
    data_end_at = (summary_start or footer_at) - _DATA_END_SIZE
    if data_end_at > 0:
        opcode, length, data_crc = struct.unpack_from("<BQI", data, data_end_at)
        if opcode != 0x0F or length != 4:
            raise LogError(f"{path}: no DataEnd record before the summary - the file is corrupt")
        if data_crc and zlib.crc32(memoryview(data)[:data_end_at]) != data_crc:
            raise LogError(f"{path}: data CRC mismatch - the file is corrupt (re-record or restore it)")


def _wanted(schemas: Mapping[int, Schema], channel: Channel) -> bool:
    schema = schemas.get(channel.schema_id)
    return schema is not None and schema.name in KNOWN_SCHEMAS


def _read_indexed(data: bytes) -> _Content | None:
    """Read a complete file through its summary; None when it has no usable summary."""
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    header = reader.get_header()
    summary = reader.get_summary()
    if summary is None or not summary.channels or not summary.chunk_indexes:
        return None
    content = _Content(schemas=dict(summary.schemas), channels=dict(summary.channels), messages={},
                       metadata={}, profile=header.profile)
    if summary.statistics is not None:
        content.counts = dict(summary.statistics.channel_message_counts)
    for record in reader.iter_metadata():
        content.metadata.setdefault(record.name, dict(record.metadata))
    wanted = {c.id for c in content.channels.values() if _wanted(content.schemas, c)}
    if wanted:
        for chunk in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            _chunk_messages(data, chunk.chunk_start_offset, wanted, content.messages)
    return content


_CHUNK_HEAD = struct.Struct("<BQQQQI")  # opcode, length, start time, end time, uncompressed size, crc
_RECORD_HEAD = struct.Struct("<BQ")
_MESSAGE_HEAD = struct.Struct("<HIQ")  # channel id, sequence, log time (publish time follows)
_MESSAGE_FIXED = 2 + 4 + 8 + 8


_MIN_ZSTD_WINDOW = 1 << 23  # 8 MiB: what the zstd format asks every decoder to support


def _decompress(compression: str, raw: bytes | memoryview, size: int) -> bytes:
    """The chunk's records, decompressed to at most ``size + 1`` bytes whatever the frame claims.

    ``ZstdDecompressor.decompress`` allocates what the frame header states, not ``max_output_size``:
    a 66 KB frame stating 2 GiB took 2 GiB. Streaming reads stop one byte past the chunk's own
    claim (the caller refuses a length other than ``size``), and the zstd window is bounded too.
    """
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"a chunk claims {size} uncompressed bytes, over the {MAX_CHUNK_BYTES}-byte limit")
    if compression == "zstd":
        window = max(_MIN_ZSTD_WINDOW, size)
        reader = zstandard.ZstdDecompressor(max_window_size=window).stream_reader(raw)
        return _read_at_most(reader.read, size + 1)
    if compression == "lz4":
        import lz4.frame  # the mcap package's optional dependency; only lz4 chunks need it

        decompressor = lz4.frame.LZ4FrameDecompressor()
        return decompressor.decompress(bytes(raw), max_length=size + 1)
    if compression == "":
        return bytes(raw)
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _read_at_most(read: Any, limit: int) -> bytes:
    parts, total = [], 0
    while total < limit:
        part = read(limit - total)
        if not part:
            break
        parts.append(part)
        total += len(part)
    return b"".join(parts)


def _chunk_messages(data: bytes, offset: int, wanted: set[int],
                    out: dict[int, tuple[list[bytes], list[int]]]) -> None:
    """Append the wanted messages of the chunk record at ``offset`` (CRC checked) to ``out``.

    The mcap reader's per-record Python parsing costs ~6 us a message; walking the decompressed
    chunk with struct.unpack_from costs well under 1 us, which is what makes 600k samples load fast.
    """
    opcode, length, _, _, size, crc = _CHUNK_HEAD.unpack_from(data, offset)
    if opcode != 0x06:
        raise ValueError(f"chunk index points at opcode 0x{opcode:02x}, not a chunk")
    if size > MAX_CHUNK_BYTES:
        raise ValueError(f"the chunk at byte {offset} claims {size} uncompressed bytes")
    at = offset + _CHUNK_HEAD.size
    name_length = int.from_bytes(data[at:at + 4], "little")
    compression = data[at + 4:at + 4 + name_length].decode()
    at += 4 + name_length
    records_length = int.from_bytes(data[at:at + 8], "little")
    at += 8
    if at + records_length > offset + 9 + length or at + records_length > len(data):
        raise ValueError(f"chunk at byte {offset} runs past its record")
    records = _decompress(compression, memoryview(data)[at:at + records_length], size)
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise ValueError(f"crc validation failed in the chunk at byte {offset}")
    position, end = 0, len(records)
    record_head, message_head = _RECORD_HEAD.unpack_from, _MESSAGE_HEAD.unpack_from  # local: the loop's cost
    while position < end:
        opcode, length = record_head(records, position)
        body = position + 9
        position = body + length
        if opcode == 0x05 and length >= _MESSAGE_FIXED:
            channel_id, _, log_time = message_head(records, body)
            if channel_id in wanted:
                payloads, log_times = out.get(channel_id) or out.setdefault(channel_id, ([], []))
                payloads.append(records[body + _MESSAGE_FIXED:position])
                log_times.append(log_time)
        elif opcode not in _IN_CHUNK:  # a chunk holds schemas, channels and messages only
            raise ValueError(f"the chunk at byte {offset} holds a record of opcode 0x{opcode:02x}")
    if position != end:
        raise ValueError(f"the last record of the chunk at byte {offset} runs past the chunk")


def _read_stream(data: bytes, *, tolerate_truncation: bool) -> _Content:
    """Read record by record from the start; with tolerate_truncation (a file with no footer), by
    the strict salvage scan, stopping at the first record that does not check out."""
    content = _Content(schemas={}, channels={}, messages={}, metadata={}, profile="")
    records = _salvage_records(data, strict=not tolerate_truncation)
    try:
        for record in records:
            if isinstance(record, Schema):
                content.schemas[record.id] = record
            elif isinstance(record, Channel):
                content.channels[record.id] = record
            elif isinstance(record, Message):
                channel = content.channels.get(record.channel_id)
                if channel is not None and _wanted(content.schemas, channel):
                    bucket = content.messages.setdefault(record.channel_id, ([], []))
                    bucket[0].append(record.data)
                    bucket[1].append(record.log_time)
            elif isinstance(record, Metadata):
                content.metadata.setdefault(record.name, dict(record.metadata))
            elif isinstance(record, Header):
                content.profile = record.profile
    except Exception:  # noqa: BLE001 - in a cut-short file any failure marks the end of what is readable
        if not tolerate_truncation:
            raise
        content.truncated = True
    return content


_RECORD_READERS = {  # every top-level record of MCAP v0 but chunks, messages and the two that end it
    Opcode.HEADER: Header.read, Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
    Opcode.METADATA: Metadata.read, Opcode.MESSAGE_INDEX: mcap_records.MessageIndex.read,
    Opcode.CHUNK_INDEX: mcap_records.ChunkIndex.read, Opcode.ATTACHMENT: mcap_records.Attachment.read,
    Opcode.ATTACHMENT_INDEX: mcap_records.AttachmentIndex.read,
    Opcode.STATISTICS: mcap_records.Statistics.read, Opcode.METADATA_INDEX: mcap_records.MetadataIndex.read,
    Opcode.SUMMARY_OFFSET: mcap_records.SummaryOffset.read,
}
_IN_CHUNK = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read}


def _exact(reader: Any, body: bytes | memoryview, opcode: int) -> Any:
    """The record in ``body``, parsed so that it uses exactly every byte (else ValueError)."""
    stream = ReadDataStream(io.BytesIO(body))
    record = Message.read(stream, len(body)) if opcode == Opcode.MESSAGE else reader(stream)
    if stream.count != len(body):
        raise ValueError(f"record 0x{opcode:02x} does not fill its {len(body)} bytes")
    return record


def _salvage_records(data: bytes, *, strict: bool = False) -> Iterator[Any]:
    """The records of a file cut short, from the start, up to the first one that does not check out.

    A linear scan stricter than the mcap StreamReader: every record must be of a known type and
    parse to exactly its stated length, and a chunk must decompress to its stated size and CRC,
    so a damaged byte ends the scan rather than, say, turning a chunk's opcode into an unknown one
    that a forward-compatible reader would skip (leaving a gap in the samples). The messages
    returned are therefore an exact prefix of the file's.

    ``strict`` reads the data section of a complete file (one with a footer but no usable index)
    the same way, up to its DataEnd: a record that does not check out is a ValueError, and records
    of unknown type are skipped as MCAP asks. (The mcap StreamReader is not used: it decompresses a
    chunk to whatever its zstd frame states, 2 GiB for a 66 KB bomb, then walks the zeros.)
    """
    position = len(MCAP_MAGIC)
    while position + _RECORD_HEAD.size <= len(data):
        opcode, length = _RECORD_HEAD.unpack_from(data, position)
        body_at = position + _RECORD_HEAD.size
        end = body_at + length
        if strict and opcode == Opcode.DATA_END:
            return
        if strict and end > len(data):
            raise ValueError(f"the record at byte {position} runs past the end of the file")
        if strict and opcode not in (*_RECORD_READERS, Opcode.CHUNK, Opcode.MESSAGE):
            position = end
            continue
        if end > len(data) or opcode not in (*_RECORD_READERS, Opcode.CHUNK, Opcode.MESSAGE):
            return  # cut inside this record, the data section ended, or damage
        try:
            if opcode == Opcode.CHUNK:
                records = list(_salvage_chunk(data, position))
            else:
                records = [_exact(_RECORD_READERS.get(opcode), memoryview(data)[body_at:end], opcode)]
        except Exception:  # noqa: BLE001 - whatever a damaged record provokes, it ends the scan
            if strict:
                raise
            return
        yield from records
        position = end
    if strict:
        raise ValueError("the data section has no DataEnd record")


def _salvage_chunk(data: bytes, offset: int) -> Iterator[Any]:
    """The schemas, channels and messages of the chunk at ``offset``, all checked before any is given."""
    opcode, length, _, _, size, crc = _CHUNK_HEAD.unpack_from(data, offset)
    at = offset + _CHUNK_HEAD.size
    name_length = int.from_bytes(data[at:at + 4], "little")
    compression = bytes(data[at + 4:at + 4 + name_length]).decode()
    at += 4 + name_length
    records_length = int.from_bytes(data[at:at + 8], "little")
    at += 8
    if at + records_length != offset + _RECORD_HEAD.size + length or size > MAX_CHUNK_BYTES:
        raise ValueError("chunk fields disagree with its length")
    records = _decompress(compression, memoryview(data)[at:at + records_length], size)
    if len(records) != size or (crc and zlib.crc32(records) != crc):
        raise ValueError("chunk CRC mismatch")
    out, position = [], 0
    while position < len(records):
        opcode, length = _RECORD_HEAD.unpack_from(records, position)
        body_at = position + _RECORD_HEAD.size
        position = body_at + length
        if position > len(records) or opcode not in (*_IN_CHUNK, Opcode.MESSAGE):
            raise ValueError("a record in the chunk does not check out")
        out.append(_exact(_IN_CHUNK.get(opcode), memoryview(records)[body_at:position], opcode))
    return iter(out)


def _load_content(path: Path, *, salvage: bool) -> _Content:
    if ros2_io.is_bag_directory(path):
        return _bag_content(path, path)
    data = _read_bytes(path)
    compressed = data.startswith(ros2_io.ZSTD_MAGIC)
    if compressed:
        data = _unzstd_file(path, data)
    if data.startswith(SQLITE_MAGIC):
        return _db3_content(path, data, copy_needed=compressed)
    if compressed and not data.startswith(MCAP_MAGIC):
        raise LogError(f"{path}: zstd-compressed, but it does not decompress to an MCAP or sqlite3 bag "
                       f"(starts with {data[:8]!r})")
    if not data.startswith(MCAP_MAGIC):
        raise LogError(f"{path}: not an MCAP file (starts with {data[:8]!r}, not the MCAP magic)")
    footer = _footer(data)
    try:
        if footer is not None:
            _check_crcs(path, data, footer)
            content = _read_indexed(data)
            if content is not None:
                return content
            return _read_stream(data, tolerate_truncation=False)
        content = _read_stream(data, tolerate_truncation=True)
    except LogError:
        raise
    except (McapError, ValueError, struct.error, EOFError, RuntimeError, LookupError, zstandard.ZstdError,
            ArithmeticError, TypeError, AttributeError, MemoryError) as exc:  # anything a crafted file provokes
        raise LogError(f"{path}: corrupt MCAP ({_describe(exc)}) - re-record or restore the file") from exc
    content.truncated = True
    if not any(content.messages.get(c.id) for c in content.channels.values()
               if content.schema_name(c) in POSE_SCHEMAS):
        raise LogError(f"{path}: truncated MCAP (no footer) with no complete chunk of pose samples - "
                       f"nothing can be recovered (re-record it)")
    if not salvage:
        raise LogError(f"{path}: truncated MCAP (no footer) - {_recoverable(content)} are readable; "
                       f"salvage them with `ripcli record replay {path} -o FIXED.mcap`")
    return content


def _describe(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0][:120]


def _recoverable(content: _Content) -> str:
    pose = [c for c in content.channels.values() if content.schema_name(c) in POSE_SCHEMAS]
    counts = [len(content.messages.get(c.id, ([], []))[1]) for c in pose]
    total = sum(counts)
    if total == 0:
        return "no pose samples"
    times = [t for c in pose for t in content.messages.get(c.id, ([], []))[1]]
    return f"{total} pose samples over {(max(times) - min(times)) / NS_PER_S:.3f} s"


# --------------------------------------------------------------------------- reading: decoding
_NUM = rb"(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?)"
_POSITION = re.compile(rb'"pose":\{"position":\{"x":' + _NUM + rb',"y":' + _NUM + rb',"z":' + _NUM + rb"\}")
_TIMESTAMP = re.compile(rb'"timestamp":\{"sec":([0-9]{1,10}),"nsec":([0-9]{1,9})\}')  # else strict


def _fast_pose_json(payloads: list[bytes], want_stamps: bool) -> tuple[FloatArray, Int64Array | None] | None:
    """One regex over all payloads; None unless every message has exactly one canonical position.

    Exact: the regex admits only JSON number tokens, and float() of such a token is the value
    json.loads gives. Any other layout falls back to the strict per-message decoder.
    """
    n = len(payloads)
    joined = b"\n".join(payloads)
    if joined.count(b'"position"') != n or not all(map(contains, payloads, repeat(b'"position"'))):
        return None
    matches = _POSITION.findall(joined)
    if len(matches) != n:
        return None
    positions = np.fromiter(map(float, chain.from_iterable(matches)), dtype=np.float64, count=3 * n)
    stamps = None
    if want_stamps:
        if joined.count(b'"timestamp"') != n or not all(map(contains, payloads, repeat(b'"timestamp"'))):
            return None
        found = _TIMESTAMP.findall(joined)
        if len(found) != n:
            return None
        pairs = np.array([(int(s), int(ns)) for s, ns in found], dtype=np.int64).reshape(n, 2)
        if np.any(pairs[:, 1] >= NS_PER_S) or np.any(pairs[:, 0] > MAX_STAMP_SEC):
            return None  # the strict decoder says which message
        stamps = pairs[:, 0] * NS_PER_S + pairs[:, 1]
    return positions.reshape(n, 3), stamps


def _field(document: Any, *keys: str) -> Any:
    for key in keys:
        if not isinstance(document, dict) or key not in document:
            raise KeyError(".".join(keys))
        document = document[key]
    return document


def _number_field(document: Any, *keys: str) -> float:
    value = _field(document, *keys)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise KeyError(".".join(keys))
    try:
        return float(value)
    except OverflowError:  # an integer literal with hundreds of digits: the finiteness check refuses it
        return float("inf")


def _stamp_field(document: Any, key: str) -> int:
    sec, nsec = _field(document, key, "sec"), _field(document, key, "nsec")
    valid = all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (sec, nsec))
    if not valid or nsec >= NS_PER_S or sec * NS_PER_S + nsec > 2**63 - 1:
        raise KeyError(f"{key}.sec/nsec")
    return sec * NS_PER_S + nsec


def _strict_pose_json(path: Path, topic: str, payloads: list[bytes]) -> tuple[FloatArray, Int64Array, str]:
    positions = np.empty((len(payloads), 3))
    stamps = np.empty(len(payloads), dtype=np.int64)
    frame_id = ""
    for i, payload in enumerate(payloads):
        try:
            document = json.loads(payload)
            positions[i] = [_number_field(document, "pose", "position", axis) for axis in "xyz"]
            stamps[i] = _stamp_field(document, "timestamp")
            if i == 0:
                frame_id = str(document.get("frame_id", ""))
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogError(f"{path}: message {i} on {topic} is not JSON ({_describe(exc)})") from exc
        except KeyError as exc:
            raise LogError(f"{path}: message {i} on {topic} is not a {POSE_IN_FRAME} "
                           f"(missing or invalid {exc.args[0]})") from exc
    return positions, stamps, frame_id


def _decode_pose_json(path: Path, topic: str, payloads: list[bytes],
                      want_stamps: bool) -> tuple[FloatArray, Int64Array | None, str]:
    fast = _fast_pose_json(payloads, want_stamps)
    if fast is None:
        return _strict_pose_json(path, topic, payloads)
    match = re.search(rb'"frame_id":"((?:[^"\\]|\\.)*)"', payloads[0])
    frame_id = json.loads(b'"' + match.group(1) + b'"') if match else ""
    return fast[0], fast[1], frame_id


def _decode_pose_cdr(path: Path, topic: str, schema_name: str, payloads: list[bytes],
                     decoder: ros2_io.Decoder) -> tuple[FloatArray, FloatArray, Int64Array, str]:
    """(positions, orientations (x, y, z, w), header stamps, first frame) of ROS 2 pose messages."""
    positions = np.empty((len(payloads), 3))
    orientations = np.empty((len(payloads), 4))
    stamps = np.empty(len(payloads), dtype=np.int64)
    frames: set[str] = set()
    first_frame = ""
    for i, payload in enumerate(payloads):
        try:
            message = decoder.pose(payload, schema_name)
        except ros2_io.Ros2Error as exc:
            raise LogError(f"{path}: message {i} on {topic} is not a valid {schema_name} ({exc})") from exc
        positions[i] = message.position
        orientations[i] = message.orientation
        stamps[i] = message.stamp_ns
        if i == 0:
            first_frame = message.frame_id
        frames.add(message.frame_id)
    if len(frames) > 1:
        warnings.warn(f"{path}: {topic} poses are in several frames ({', '.join(sorted(frames))}); "
                      f"positions are used as given", RipcliWarning, stacklevel=3)
    return positions, orientations, stamps, first_frame


def _decode_pose_protobuf(path: Path, content: _Content, channel: Channel,
                          payloads: list[bytes]) -> tuple[FloatArray, FloatArray, Int64Array, str]:
    """(positions, orientations, timestamps, first frame) of foxglove.PoseInFrame protobuf messages."""
    decoder, schema = content.protobuf(path, channel)
    positions = np.empty((len(payloads), 3))
    orientations = np.empty((len(payloads), 4))
    stamps = np.empty(len(payloads), dtype=np.int64)
    frame_id = ""
    for i, payload in enumerate(payloads):
        try:
            stamp, frame, position, orientation = decoder.pose(schema, payload)
        except protobuf_io.ProtobufError as exc:
            raise LogError(f"{path}: message {i} on {channel.topic} is not a valid {schema.name} ({exc})") from exc
        positions[i], orientations[i], stamps[i] = position, orientation, stamp
        frame_id = frame if i == 0 else frame_id
    return positions, orientations, stamps, frame_id


@dataclass(frozen=True)
class _TransformEntry:
    time_ns: int
    name: str
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float] = ros2_io.IDENTITY


def _fiducial_name(parent: str, child: str, frame_id: str) -> str | None:
    """object/<name> under the pose frame -> name; other frames are not fiducials."""
    return _fiducial_label(child) if parent.lstrip("/") == frame_id.lstrip("/") else None


def _fiducial_label(child: str) -> str | None:
    """A frame's name as a fiducial's: without a leading '/' and an "object/" prefix (None if empty)."""
    child = child.lstrip("/")
    return child.removeprefix(OBJECT_PREFIX) or None


def _transforms(path: Path, content: _Content, frame_id: str, use_stamps: bool,
                tool_frame: str | None = None) -> list[_TransformEntry]:
    entries, elsewhere, links = [], {}, {}
    for channel in content.channels.values():
        schema_name = content.schema_name(channel)
        if channel.message_encoding not in TF_SCHEMAS.get(schema_name, ()) or \
                channel.topic not in (TF_TOPIC, TF_STATIC_TOPIC):
            continue
        static = channel.topic == TF_STATIC_TOPIC
        payloads, log_times = content.messages.get(channel.id, ([], []))
        for i, (payload, log_time) in enumerate(zip(payloads, log_times, strict=True)):
            try:
                items = _decode_transforms(path, content, channel, payload)
            except (ValueError, KeyError, TypeError) as exc:  # ros2_io.Ros2Error is a ValueError
                raise LogError(f"{path}: message {i} on {channel.topic} is not a valid {schema_name} "
                               f"({_describe(exc)})") from exc
            for stamp, parent, child, translation, rotation in items:
                if tool_frame is not None and child.lstrip("/") == tool_frame.lstrip("/"):
                    continue  # the tool itself, read as the pose
                if static:
                    links[child.lstrip("/")] = (parent.lstrip("/"), translation, rotation)
                name = _fiducial_name(parent, child, frame_id)
                if name is None:
                    elsewhere.setdefault(child.lstrip("/"), parent.lstrip("/"))
                    continue
                when = 0 if static else (stamp if use_stamps and stamp else log_time)
                entries.append(_TransformEntry(when, name, translation, rotation))
    for child in [c for c in elsewhere if c in links]:  # world -> table -> cup, all static: composed
        composed = _static_chain(child, links, frame_id.lstrip("/"))
        if composed is not None and (name := _fiducial_label(child)) is not None:
            entries.append(_TransformEntry(0, name, *composed))
            del elsewhere[child]
    _warn_frames_elsewhere(path, elsewhere, frame_id)
    return entries


MAX_TF_DEPTH = 32  # static links followed up from a frame before giving up (a cycle, or no way to the root)


def _static_chain(child: str, links: Mapping[str, tuple[str, tuple, tuple]],
                  root: str) -> tuple[tuple[float, float, float], tuple[float, float, float, float]] | None:
    """The pose (translation, rotation x y z w) of ``child`` in ``root`` through /tf_static links
    (child -> (parent, translation, rotation)) alone, composed as tf2 does; None if they do not reach
    ``root``. scipy's Rotation composes the quaternions (x y z w, as ROS orders them)."""
    from scipy.spatial.transform import Rotation

    chain, frame = [], child
    while frame != root:
        if frame not in links or len(chain) == MAX_TF_DEPTH:
            return None
        parent, translation, rotation = links[frame]
        chain.append((translation, rotation))
        frame = parent
    position, orientation = np.zeros(3), Rotation.identity()
    for translation, rotation in reversed(chain):  # from the root down: x_parent = R x_child + t
        position = position + orientation.apply(np.asarray(translation, dtype=np.float64))
        orientation = orientation * Rotation.from_quat(np.asarray(rotation, dtype=np.float64))
    x, y, z = (float(v) for v in position)
    qx, qy, qz, qw = (float(v) for v in orientation.as_quat())
    return (x, y, z), (qx, qy, qz, qw)


def _warn_frames_elsewhere(path: Path, elsewhere: Mapping[str, str], frame_id: str) -> None:
    """One warning naming the /tf frames that no chain of /tf_static links joins to the pose frame (a
    robot link moving on /tf, a frame under another root): they are not read as fiducials, and would
    otherwise vanish from the log without a word."""
    if not elsewhere:
        return
    listed = ", ".join(f"{child} (under {parent})" for child, parent in sorted(elsewhere.items())[:5])
    more = f" and {len(elsewhere) - 5} more" if len(elsewhere) > 5 else ""
    warnings.warn(f"{path}: {len(elsewhere)} /tf frame(s) not under the pose frame {frame_id.lstrip('/')!r} "
                  f"are not read as fiducials: {listed}{more} (ripcli reads the pose frame's children and frames "
                  f"joined to it by /tf_static; publish the objects so, or give their positions with --fiducials)",
                  RipcliWarning, stacklevel=4)


def _decode_transforms(path: Path, content: _Content, channel: Channel,
                       payload: bytes) -> list[tuple[int, str, str, tuple, tuple]]:
    """(stamp ns, parent, child, translation, rotation x y z w) of each transform in a message."""
    if content.schema_name(channel) == ros2_io.TF_MESSAGE:
        return [(t.stamp_ns, t.frame_id, t.child_frame_id, t.position, t.orientation)
                for t in content.decoder(path).transforms(payload)]
    if channel.message_encoding == "protobuf":
        decoder, schema = content.protobuf(path, channel)
        return decoder.transforms(schema, payload)
    document = json.loads(payload)
    out = []
    for item in _field(document, "transforms"):
        translation = tuple(_number_field(item, "translation", axis) for axis in "xyz")
        rotation = tuple(_number_field(item, "rotation", axis) for axis in "xyzw") \
            if isinstance(item, dict) and "rotation" in item else ros2_io.IDENTITY
        out.append((_stamp_field(item, "timestamp"), str(_field(item, "parent_frame_id")),
                    str(_field(item, "child_frame_id")), translation, rotation))
    return out


def _fiducial_tracks(entries: list[_TransformEntry], start_ns: int,
                     dedupe: bool) -> tuple[dict[str, tuple], dict[str, FloatArray]]:
    """(name -> (times_ns, positions (m, 3)), name -> rotations (m, 4)); updates before the first
    sample collapse onto it. A pose is one (position, rotation): a turn alone is an update too."""
    by_name: dict[str, list[_TransformEntry]] = {}
    for entry in sorted(entries, key=lambda e: e.time_ns):  # stable: file order breaks ties
        by_name.setdefault(entry.name, []).append(entry)
    tracks, rotations = {}, {}
    for name, items in by_name.items():
        times: list[int] = []
        poses: list[tuple[tuple, tuple]] = []
        for entry in items:
            when = max(entry.time_ns, start_ns)
            pose = (entry.position, entry.rotation)
            if times and times[-1] == when:
                poses[-1] = pose
            elif not (dedupe and poses and poses[-1] == pose):
                times.append(when)
                poses.append(pose)
        if times[0] > start_ns:  # a fiducial first seen later is taken to be there from the start
            times[0] = start_ns
        tracks[name] = (np.array(times, dtype=np.int64), np.array([p for p, _ in poses], dtype=np.float64))
        rotations[name] = np.array([q for _, q in poses], dtype=np.float64)
    return tracks, rotations


def _pose_channel(path: Path, content: _Content, topic: str | None) -> Channel:
    """The one pose channel: ``topic``'s, or the only pose-typed one (or the only /stylus/pose).

    One rule for every reader (recognise, characterise, plot, record replay): a topic that two
    channels carry is refused, never silently read from one of them.
    """
    channels = list(content.channels.values())
    if topic is not None:
        matching = [c for c in channels if c.topic == topic]
        if not matching:
            found = ", ".join(sorted({c.topic for c in channels})) or "no channels"
            raise LogError(f"{path}: no topic {topic}; found {found}")
        _one_channel(path, topic, matching)
        channel = matching[0]
        name = content.schema_name(channel)
        if name in POSE_SCHEMAS and channel.message_encoding not in POSE_SCHEMAS[name]:
            raise LogError(f"{path}: {topic} is {name} in {channel.message_encoding or 'no'} encoding; "
                           f"ripcli reads {name} as {' or '.join(POSE_SCHEMAS[name])} only")
        if name not in POSE_SCHEMAS:
            raise LogError(f"{path}: {topic} carries unsupported message type {name or '(none)'} "
                           f"({channel.message_encoding}); supported: {_supported()}{_tf_hint(content)}")
        return channel
    candidates = [c for c in channels
                  if c.message_encoding in POSE_SCHEMAS.get(content.schema_name(c), ())]
    canonical = [c for c in candidates if c.topic == POSE_TOPIC]
    _one_channel(path, POSE_TOPIC, canonical)
    if len(candidates) == 1 or len(canonical) == 1:
        return (canonical or candidates)[0]
    if not candidates:
        found = ", ".join(f"{c.topic} ({content.schema_name(c) or 'no schema'}"
                          f"{_encoding_note(content, c)})"
                          for c in sorted(channels, key=lambda c: c.topic)) or "no channels"
        raise LogError(f"{path}: no pose topic; found {found} (use --topic; supported types: "
                       f"{_supported()}){_tf_hint(content)}")
    if len({c.topic for c in candidates}) == 1:
        _one_channel(path, candidates[0].topic, candidates)
    listed = ", ".join(f"{c.topic} ({content.schema_name(c)})"
                       for c in sorted(candidates, key=lambda c: c.topic))
    raise LogError(f"{path}: several pose topics: {listed} (choose one with --topic)")


def _one_channel(path: Path, topic: str, matching: list[Channel]) -> None:
    if len(matching) > 1:
        ids = ", ".join(str(c.id) for c in sorted(matching, key=lambda c: c.id))
        raise LogError(f"{path}: {len(matching)} channels carry {topic} (ids {ids}) - a log holds one pose "
                       f"stream per topic; split the log, or re-record it with one channel per topic")


def _supported() -> str:
    return ", ".join(f"{k} ({'/'.join(v)})" for k, v in POSE_SCHEMAS.items())


def _encoding_note(content: _Content, channel: Channel) -> str:
    """", flatbuffer encoding - read only as json/protobuf" for a pose type in an encoding not read."""
    name = content.schema_name(channel)
    if name in POSE_SCHEMAS and channel.message_encoding not in POSE_SCHEMAS[name]:
        return f", {channel.message_encoding or 'no'} encoding - read only as {'/'.join(POSE_SCHEMAS[name])}"
    return ""


def _tf_hint(content: _Content) -> str:
    """A hint for a bag whose tool pose is only on /tf."""
    if any(c.topic in (TF_TOPIC, TF_STATIC_TOPIC) and c.message_encoding in TF_SCHEMAS.get(content.schema_name(c), ())
           for c in content.channels.values()):
        return "; for a tool pose on /tf, name its frame with --tool-frame"
    return ""


def _tool_frame_samples(path: Path, content: _Content, topic: str | None,
                        tool_frame: str) -> tuple[str, str, FloatArray, FloatArray, Int64Array, Int64Array, str]:
    """The pose as the /tf transforms of ``tool_frame``: (topic, schema, positions, rotations,
    header stamps, log times, parent frame)."""
    wanted = topic or TF_TOPIC
    channels = [c for c in content.channels.values() if c.topic == wanted]
    if not channels:
        found = ", ".join(sorted({c.topic for c in content.channels.values()})) or "no channels"
        raise LogError(f"{path}: no topic {wanted} for --tool-frame {tool_frame}; found {found}")
    channel = channels[0]
    schema_name = content.schema_name(channel)
    if channel.message_encoding not in TF_SCHEMAS.get(schema_name, ()):
        raise LogError(f"{path}: {wanted} carries {schema_name or '(no schema)'}, not a transform list "
                       f"({', '.join(TF_SCHEMAS)}) - --tool-frame reads the tool pose from /tf")
    payloads, log_list = content.messages.get(channel.id, ([], []))
    rows, children = [], set()
    for i, (payload, log_time) in enumerate(zip(payloads, log_list, strict=True)):
        try:
            items = _decode_transforms(path, content, channel, payload)
        except (ValueError, KeyError, TypeError) as exc:
            raise LogError(f"{path}: message {i} on {wanted} is not a valid {schema_name} "
                           f"({_describe(exc)})") from exc
        for stamp, parent, child, translation, rotation in items:
            children.add(child)
            if child.lstrip("/") == tool_frame.lstrip("/"):
                rows.append((stamp, log_time, parent, translation, rotation))
    if not rows:
        listed = ", ".join(sorted(children)) or "none"
        raise LogError(f"{path}: no transform of frame {tool_frame} on {wanted}; child frames: {listed}")
    parents = sorted({r[2] for r in rows})
    if len(parents) > 1:
        raise LogError(f"{path}: frame {tool_frame} hangs under several parents on {wanted} "
                       f"({', '.join(parents)}); positions would mix frames")
    stamps = np.array([r[0] for r in rows], dtype=np.int64)
    log_times = np.array([r[1] for r in rows], dtype=np.int64)
    positions = np.array([r[3] for r in rows], dtype=np.float64)
    rotations = np.array([r[4] for r in rows], dtype=np.float64)
    return f"{wanted}:{tool_frame}", schema_name, positions, rotations, stamps, log_times, parents[0]


def _choose_times(path: Path, topic: str, log_times: Int64Array, stamps: Int64Array | None,
                  use_stamps: bool) -> tuple[Int64Array, str]:
    if not use_stamps or stamps is None:
        return log_times, "log_time"
    if np.array_equal(stamps, log_times):  # a canonical log: a stamp of 0 is then a real t = 0
        return stamps, "header.stamp"
    zero = stamps == 0
    if not np.any(zero) or _sim_time_start(stamps, zero, log_times):
        return stamps, "header.stamp"
    if not np.all(zero):
        warnings.warn(f"{path}: {int(zero.sum())} of {len(zero)} messages on {topic} have a zero header "
                      f"stamp; using log_time for all", RipcliWarning, stacklevel=3)
    return log_times, "log_time"


def _sim_time_start(stamps: Int64Array, zero: np.ndarray, log_times: Int64Array) -> bool:
    """A zero stamp is an unset one, except on the first message received, alone, one sampling
    interval or so before the next stamp: simulated time (use_sim_time) starts at 0, and a bag recorded
    from the start of a simulation has one stamp of 0 (its other stamps had been thrown away for
    receive times, up to 7 ms off at 100 Hz)."""
    if int(zero.sum()) != 1 or int(np.argmax(zero)) != int(np.argmin(log_times)) or len(stamps) < 3:
        return False
    rest = np.sort(stamps[~zero])
    interval = float(np.median(np.diff(rest)))
    return interval > 0 and rest[0] <= SIM_TIME_START_INTERVALS * interval


SIM_TIME_START_INTERVALS = 10  # a first stamp of 0 is sim time's start if the next comes within this many intervals


def _decode_metadata(path: Path, record: Mapping[str, str] | None) -> dict[str, Any]:
    if record is None:
        return {}
    values = {}
    for key, text in record.items():
        try:
            values[key] = json.loads(text, parse_constant=_no_constant)  # ripcli writes no NaN
        except (ValueError, RecursionError) as exc:
            shown = key if key.isprintable() and len(key) <= 40 else repr(key[:40])
            raise LogError(f"{path}: metadata {METADATA_NAME}.{shown} is not JSON ({text[:40]!r})") from exc
    return values


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


def _scan(path: Path, *, topic: str | None, salvage: bool, canonical: bool,
          tool_frame: str | None = None) -> PoseLog:
    content = _load_content(path, salvage=salvage)
    if canonical and not any(c.topic == POSE_TOPIC for c in content.channels.values()):
        found = ", ".join(sorted({c.topic for c in content.channels.values()})) or "no channels"
        raise LogError(f"{path}: not a ripcli demonstration log - no {POSE_TOPIC} topic (found {found}); "
                       f"convert it with `ripcli record replay`")
    use_stamps = not canonical
    orientations = None
    if tool_frame is not None:
        pose_topic, schema_name, positions, orientations, stamps, log_times, frame_id = _tool_frame_samples(
            path, content, topic, tool_frame)
    else:
        channel = _pose_channel(path, content, POSE_TOPIC if canonical else topic)
        pose_topic, schema_name = channel.topic, content.schema_name(channel)
        if canonical and schema_name != POSE_IN_FRAME:
            raise LogError(f"{path}: {POSE_TOPIC} is {schema_name}, not {POSE_IN_FRAME} - not a ripcli log "
                           f"(convert it with `ripcli record replay`)")
        payloads, log_list = content.messages.get(channel.id, ([], []))
        if not payloads:
            what = "truncated before any pose sample" if content.truncated else f"no messages on {pose_topic}"
            raise LogError(f"{path}: {what} - nothing to read")
        log_times = np.array(log_list, dtype=np.int64)
        if channel.message_encoding == "json":
            positions, stamps, frame_id = _decode_pose_json(path, pose_topic, payloads, use_stamps)
        elif channel.message_encoding == "protobuf":
            positions, orientations, stamps, frame_id = _decode_pose_protobuf(path, content, channel, payloads)
        else:
            positions, orientations, stamps, frame_id = _decode_pose_cdr(
                path, pose_topic, schema_name, payloads, content.decoder(path))
    times_ns, time_source = _choose_times(path, pose_topic, log_times, stamps, use_stamps)
    order = np.argsort(times_ns, kind="stable")
    times_ns, positions = times_ns[order], positions[order]
    orientations = orientations[order] if orientations is not None else None
    repeated = np.flatnonzero(np.diff(times_ns) == 0)
    if len(repeated):
        raise LogError(f"{path}: two samples on {pose_topic} at {int(times_ns[repeated[0]])} ns "
                       f"({time_source}) - sample times must be distinct")
    if not np.all(np.isfinite(positions)):
        raise LogError(f"{path}: non-finite position on {pose_topic}")
    entries = _transforms(path, content, frame_id or WORLD_FRAME, use_stamps, tool_frame)
    tracks, rotations = _fiducial_tracks(entries, int(times_ns[0]), dedupe=not canonical)
    metadata = _decode_metadata(path, content.metadata.get(METADATA_NAME))
    if content.truncated:
        span = (times_ns[-1] - times_ns[0]) / NS_PER_S
        warnings.warn(f"{path}: truncated MCAP; recovered {len(times_ns)} samples on {pose_topic} "
                      f"spanning {span:.3f} s (the rest is lost)", RipcliWarning, stacklevel=3)
    return PoseLog(times_ns=times_ns, positions=positions, fiducials=tracks, topic=pose_topic,
                   schema_name=schema_name, frame_id=frame_id, time_source=time_source, metadata=metadata,
                   profile=content.profile, truncated=content.truncated, orientations=orientations,
                   fiducial_rotations=rotations)


def read_pose_log(path: str | os.PathLike[str], *, topic: str | None = None, salvage: bool = True,
                  tool_frame: str | None = None) -> PoseLog:
    """The pose trace and fiducials of a ROS 2 bag or Foxglove-style MCAP (LogError names the file).

    ``path`` is an MCAP file, a rosbag2 directory, a .db3 file, or one of those files zstd-compressed.
    The pose topic is ``topic`` or the one channel of a supported type (POSE_SCHEMAS), or, with
    ``tool_frame``, the /tf transforms (``topic`` or /tf) whose child is that frame; times are
    header stamps when every stamp is non-zero, else log times. Fiducials are the /tf and
    /tf_static children of the pose frame ("object/" stripped), their rotations kept beside them.
    A truncated MCAP file is salvaged up to its last complete chunk, with a RipcliWarning.
    """
    return _scan(Path(path), topic=topic, salvage=salvage, canonical=False, tool_frame=tool_frame)


def _n_dims(path: Path, metadata: Mapping[str, Any]) -> int:
    n_dims = metadata.get("n_dims", 3)
    if n_dims not in (2, 3) or isinstance(n_dims, bool):
        raise LogError(f"{path}: metadata n_dims = {n_dims!r}; must be 2 or 3")
    return int(n_dims)


def pose_log_to_demonstration(path: str | os.PathLike[str], log: PoseLog, *, n_dims: int = 3,
                              metadata: Mapping[str, Any] | None = None) -> Demonstration:
    """A Demonstration from a PoseLog: times from the first sample, positions (n, n_dims) as logged."""
    path = Path(path)
    positions = log.positions
    if n_dims == 2 and np.any(log.positions[:, 2] != 0):
        index = int(np.flatnonzero(log.positions[:, 2] != 0)[0])
        raise LogError(f"{path}: n_dims = 2 but sample {index} has z = {log.positions[index, 2]!r}")
    start_ns = int(log.times_ns[0])
    fiducials = {}
    oriented = log_orientations(log)
    for name, (times_ns, points) in log.fiducials.items():
        try:
            fiducials[name] = FiducialTrack(times=(times_ns - start_ns) / NS_PER_S, positions=points[:, :n_dims],
                                            orientations=oriented.get(name))
        except ValueError as exc:
            raise LogError(f"{path}: fiducial {name!r} on /tf: {exc}") from exc
    try:
        return Demonstration(times=(log.times_ns - start_ns) / NS_PER_S, positions=positions[:, :n_dims],
                             fiducials=fiducials, start_ns=start_ns,
                             metadata=dict(log.metadata if metadata is None else metadata))
    except ValueError as exc:
        raise LogError(f"{path}: not a usable demonstration ({exc})") from exc


def read_demonstration(path: str | os.PathLike[str]) -> Demonstration:
    """Read a canonical ripcli log (CRCs checked; truncated or foreign logs are LogErrors).

    times: float64 s from the first sample; start_ns: the first sample's log_time; positions
    (n, n_dims) m; fiducials from /tf; metadata from the ``ripcli.demonstration`` record.
    """
    path = Path(path)
    log = _scan(path, topic=None, salvage=False, canonical=True)
    return pose_log_to_demonstration(path, log, n_dims=_n_dims(path, log.metadata))

