"""Pose messages -> arrays: Foxglove PoseInFrame as JSON or protobuf, and the ROS 2 pose types as CDR.

Boundary module. JSON payloads go through one regex over all of them when every message has the canonical
layout (``fast_pose_json``, exact: the same floats ``json.loads`` gives), else through the strict
per-message decoder (``strict_pose_json``), which names the message that is wrong; tests check that the
two agree. The fast one runs a batch of payloads at a time (a chunk's: ``payload_batches``) into arrays
allocated once, so no per-sample object outlives its batch; the strict one streams them message by
message. CDR payloads are decoded by ripcli.io.ros2 (rosbags), protobuf ones by ripcli.io.protobuf.
``field_at``, ``number_at`` and ``stamp_at`` are the checked field reads the /tf decoder shares.
"""

from __future__ import annotations

import re
import warnings
from itertools import chain
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel

from ripcli.core.arrays import FloatArray, IntArray
from ripcli.core.units import MAX_NS, NS_PER_S, fits_int64_ns
from ripcli.errors import LogError, RipcliWarning, first_line
from ripcli.io import protobuf as protobuf_io
from ripcli.io import ros2 as ros2_io
from ripcli.io import strict_json
from ripcli.io.mcap.container import Content, Payloads, payload_batches
from ripcli.io.mcap.schemas import POSE_IN_FRAME, POSES_IN_FRAME

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])  # x, y, z, w

MAX_STAMP_SEC = MAX_NS // NS_PER_S  # the largest whole second of an int64 ns time

_NUM = rb"(-?(?:0|[1-9][0-9]*)(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?)"
_INT = rb"(0|[1-9][0-9]{0,9})"
_NAME = rb'"((?:[\x20\x21\x23-\x5b\x5d-\x7e])*)"'  # printable ASCII, no quote or backslash: no escapes
# the whole of a canonical payload, as ripcli's writer lays it out (ripcli.io.mcap.writer): a payload this
# matches from its first byte to its last is one JSON object with each key once, so json.loads reads it
# to the same numbers; any other payload (whitespace, key order, escapes, text around it) goes strict
_CANONICAL = re.compile(
    rb'^\{"timestamp":\{"sec":' + _INT + rb',"nsec":' + _INT + rb'\},"frame_id":' + _NAME
    + rb',"pose":\{"position":\{"x":' + _NUM + rb',"y":' + _NUM + rb',"z":' + _NUM
    + rb'\},"orientation":\{"x":' + _NUM + rb',"y":' + _NUM + rb',"z":' + _NUM + rb',"w":' + _NUM
    + rb"\}\}\}$", re.MULTILINE)


def fast_pose_json(payloads: list[bytes],
                   want_stamps: bool) -> tuple[FloatArray, IntArray | None, FloatArray] | None:
    """(positions, stamps, orientations x, y, z, w) by one regex over all payloads; None unless every
    payload is, whole, the canonical layout.

    The fast path shadows ``strict_pose_json`` and must give its verdict: it takes only payloads that
    are, from first byte to last, the writer's canonical object (so they are JSON, each key once, the
    stamp checked as the strict decoder checks it), and float() of a JSON number token is the value
    json.loads gives. Anything else returns None and the strict decoder reads it (tests check the two
    agree on hostile payloads).
    """
    n = len(payloads)
    joined = b"\n".join(payloads)
    if joined.count(b"\n") != n - 1:  # a newline inside a payload would let one payload hold two lines
        return None
    matches = _CANONICAL.findall(joined)
    if len(matches) != n:
        return None
    positions = np.fromiter(map(float, chain.from_iterable(m[3:6] for m in matches)), dtype=np.float64,
                            count=3 * n)
    orientations = np.fromiter(map(float, chain.from_iterable(m[6:10] for m in matches)), dtype=np.float64,
                               count=4 * n)
    pairs = np.fromiter(map(int, chain.from_iterable(m[:2] for m in matches)), dtype=np.int64,
                        count=2 * n).reshape(n, 2)
    sec, nsec = pairs[:, 0], pairs[:, 1]  # fits_int64_ns, for every message at once (before sec * 1e9 wraps)
    if not np.all(np.isfinite(positions)) or not np.all(np.isfinite(orientations)) or np.any(nsec >= NS_PER_S) or \
            np.any(sec > MAX_STAMP_SEC) or np.any((sec == MAX_STAMP_SEC) & (nsec > MAX_NS % NS_PER_S)):
        return None  # the strict decoder says which message
    stamps = pairs[:, 0] * NS_PER_S + pairs[:, 1] if want_stamps else None
    return positions.reshape(n, 3), stamps, orientations.reshape(n, 4)


def field_at(document: Any, *keys: str) -> Any:
    for key in keys:
        if not isinstance(document, dict) or key not in document:
            raise KeyError(".".join(keys))
        document = document[key]
    return document


def number_at(document: Any, *keys: str) -> float:
    value = field_at(document, *keys)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise KeyError(".".join(keys))
    try:
        return float(value)
    except OverflowError:  # an integer literal with hundreds of digits: the finiteness check refuses it
        return float("inf")


def stamp_at(document: Any, key: str) -> int:
    sec, nsec = field_at(document, key, "sec"), field_at(document, key, "nsec")
    valid = all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in (sec, nsec))
    if not valid or not fits_int64_ns(sec, nsec):
        raise KeyError(f"{key}.sec/nsec")
    return sec * NS_PER_S + nsec


def _one_pose(path: Path, topic: str, i: int, document: Any, schema_name: str) -> Any:
    """The message's pose: ``pose`` of a PoseInFrame, the only one of a PosesInFrame's ``poses``."""
    if schema_name != POSES_IN_FRAME:
        return document
    poses = field_at(document, "poses")
    if not isinstance(poses, list):
        raise KeyError("poses")
    if len(poses) != 1:
        raise LogError(f"{path}: message {i} on {topic} holds {len(poses)} poses - ripcli reads a "
                       f"{POSES_IN_FRAME} trace as one tool pose per message")
    return {"pose": poses[0]}


def strict_pose_json(path: Path, topic: str, payloads: list[bytes],
                     schema_name: str = POSE_IN_FRAME) -> tuple[FloatArray, IntArray, str, FloatArray | None]:
    """(positions, stamps, first frame, orientations x, y, z, w or None), message by message.

    ``pose.orientation`` is optional (hand-made logs leave it out): all messages have one, or none
    (orientations None); a log where only some have one is refused, the first without one named."""
    positions = np.empty((len(payloads), 3))
    orientations = np.empty((len(payloads), 4))
    stamps = np.empty(len(payloads), dtype=np.int64)
    frame_id = ""
    with_orientation: bool | None = None
    for i, payload in enumerate(payloads):
        try:
            document = strict_json.loads(payload, duplicate=strict_json.duplicate_key)
            pose = _one_pose(path, topic, i, document, schema_name)
            positions[i] = [number_at(pose, "pose", "position", axis) for axis in "xyz"]
            stamps[i] = stamp_at(document, "timestamp")
            has = "orientation" in pose["pose"]  # a dict: number_at read pose.position
            if has:
                orientations[i] = [number_at(pose, "pose", "orientation", axis) for axis in "xyzw"]
            if i == 0:
                frame_id = str(document.get("frame_id", ""))
        except LogError:
            raise
        except (ValueError, UnicodeDecodeError) as exc:
            raise LogError(f"{path}: message {i} on {topic} is not JSON ({first_line(exc)})") from exc
        except KeyError as exc:
            raise LogError(f"{path}: message {i} on {topic} is not a {schema_name} "
                           f"(missing or invalid {exc.args[0]})") from exc
        if with_orientation is None:
            with_orientation = has
        elif has != with_orientation:
            raise LogError(f"{path}: message {i} on {topic} {'has' if has else 'lacks'} pose.orientation but "
                           f"message 0 {'lacks' if has else 'has'} it - a pose stream carries the orientation "
                           f"in every message or in none")
    if not with_orientation or np.all(orientations == IDENTITY):  # as decode_pose_json's fast path gives it
        return positions, stamps, frame_id, None
    return positions, stamps, frame_id, orientations


def decode_pose_json(path: Path, topic: str, payloads: list[bytes] | Payloads, want_stamps: bool,
                     schema_name: str = POSE_IN_FRAME) -> tuple[FloatArray, IntArray | None, str, FloatArray | None]:
    """(positions, stamps, first frame, orientations or None): the fast decoder a batch at a time; the
    strict one over every message if it declines any batch (and for a PosesInFrame stream). The fast
    decoder gives None for the orientations when every pose's is exactly the identity (0, 0, 0, 1), what
    a position-only log writes (``reader.tool_orientations`` reads None so)."""
    if schema_name != POSE_IN_FRAME:
        return strict_pose_json(path, topic, payloads, schema_name)  # type: ignore[arg-type]
    n = len(payloads)
    positions = np.empty((n, 3))
    orientations = None  # until a pose is not the identity: a position-only log's (n, 4) is never held
    stamps = np.empty(n, dtype=np.int64) if want_stamps else None
    frame_id, at = "", 0
    for batch in payload_batches(payloads):
        fast = fast_pose_json(batch, want_stamps)
        if fast is None:
            return strict_pose_json(path, topic, payloads)
        positions[at:at + len(batch)] = fast[0]
        if orientations is None and not np.all(fast[2] == IDENTITY):
            orientations = np.empty((n, 4))
            orientations[:at] = IDENTITY
        if orientations is not None:
            orientations[at:at + len(batch)] = fast[2]
        if stamps is not None:
            stamps[at:at + len(batch)] = fast[1]
        if at == 0:
            match = _CANONICAL.match(batch[0])
            frame_id = match.group(3).decode("ascii") if match else ""
        at += len(batch)
    return positions, stamps, frame_id, orientations


def decode_pose_cdr(path: Path, topic: str, schema_name: str, payloads: list[bytes],
                    decoder: ros2_io.Decoder) -> tuple[FloatArray, FloatArray, IntArray, str]:
    """(positions, orientations (x, y, z, w), header stamps, first frame) of ROS 2 pose messages."""
    positions = np.empty((len(payloads), 3))
    orientations = np.empty((len(payloads), 4))
    stamps = np.empty(len(payloads), dtype=np.int64)
    frames: set[str] = set()
    first_frame = ""
    for i, payload in enumerate(payloads):
        try:
            message = decoder.pose(payload, schema_name)
        except ros2_io.CompressionError as exc:  # the compression, not the message's fields
            raise LogError(f"{path}: message {i} on {topic}: {exc}") from exc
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


def decode_pose_protobuf(path: Path, content: Content, channel: Channel,
                         payloads: list[bytes]) -> tuple[FloatArray, FloatArray, IntArray, str]:
    """(positions, orientations, timestamps, first frame) of foxglove.PoseInFrame protobuf messages."""
    decoder, schema = content.protobuf(path, channel)
    positions = np.empty((len(payloads), 3))
    orientations = np.empty((len(payloads), 4))
    stamps = np.empty(len(payloads), dtype=np.int64)
    frame_id = ""
    for i, payload in enumerate(payloads):
        try:
            stamp, frame, position, orientation = decoder.pose(schema, payload)
        except protobuf_io.SeveralPoses as exc:
            raise LogError(f"{path}: message {i} on {channel.topic} holds {exc.args[0]} poses - ripcli reads a "
                           f"{POSES_IN_FRAME} trace as one tool pose per message") from exc
        except protobuf_io.ProtobufError as exc:
            raise LogError(f"{path}: message {i} on {channel.topic} is not a valid {schema.name} ({exc})") from exc
        positions[i], orientations[i], stamps[i] = position, orientation, stamp
        frame_id = frame if i == 0 else frame_id
    return positions, orientations, stamps, frame_id
