"""The TF tree: fiducials from /tf and /tf_static, and a tool pose read from /tf (``--tool-frame``).

Boundary module. A fiducial is a child frame of the pose frame ("object/" and a leading "/" dropped),
or a frame that a chain of /tf_static links joins to it (composed as tf2 does); frames under other roots
are named in one warning. Transforms are decoded from FrameTransforms (JSON or protobuf) or TFMessage
(CDR); ``fiducial_tracks`` turns the entries into one (times, positions, rotations) track a fiducial.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from mcap.records import Channel

from ripcli.core.arrays import FloatArray, IntArray
from ripcli.errors import LogError, RipcliWarning, first_line
from ripcli.io import ros2 as ros2_io
from ripcli.io.mcap.container import TF_SCHEMAS, Content
from ripcli.io.mcap.poses import field_at, number_at, stamp_at
from ripcli.io.mcap.schemas import OBJECT_PREFIX, TF_STATIC_TOPIC, TF_TOPIC


@dataclass(frozen=True)
class TransformEntry:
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


def fiducial_transforms(path: Path, content: Content, frame_id: str, use_stamps: bool,
                        tool_frame: str | None = None) -> list[TransformEntry]:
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
                items = decode_transforms(path, content, channel, payload)
            except (ValueError, KeyError, TypeError) as exc:  # ros2_io.Ros2Error is a ValueError
                raise LogError(f"{path}: message {i} on {channel.topic} is not a valid {schema_name} "
                               f"({first_line(exc)})") from exc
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
                entries.append(TransformEntry(when, name, translation, rotation))
    for child in [c for c in elsewhere if c in links]:  # world -> table -> cup, all static: composed
        composed = _static_chain(child, links, frame_id.lstrip("/"))
        if composed is not None and (name := _fiducial_label(child)) is not None:
            entries.append(TransformEntry(0, name, *composed))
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


def decode_transforms(path: Path, content: Content, channel: Channel,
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
    for item in field_at(document, "transforms"):
        translation = tuple(number_at(item, "translation", axis) for axis in "xyz")
        rotation = tuple(number_at(item, "rotation", axis) for axis in "xyzw") \
            if isinstance(item, dict) and "rotation" in item else ros2_io.IDENTITY
        out.append((stamp_at(item, "timestamp"), str(field_at(item, "parent_frame_id")),
                    str(field_at(item, "child_frame_id")), translation, rotation))
    return out


def fiducial_tracks(entries: list[TransformEntry], start_ns: int,
                    dedupe: bool) -> tuple[dict[str, tuple], dict[str, FloatArray]]:
    """(name -> (times_ns, positions (m, 3)), name -> rotations (m, 4)); updates before the first
    sample collapse onto it. A pose is one (position, rotation): a turn alone is an update too."""
    by_name: dict[str, list[TransformEntry]] = {}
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

def tool_frame_samples(path: Path, content: Content, topic: str | None,
                       tool_frame: str) -> tuple[str, str, FloatArray, FloatArray, IntArray, IntArray, str]:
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
    rows, children, moving = [], set(), {}
    for i, (payload, log_time) in enumerate(zip(payloads, log_list, strict=True)):
        try:
            items = decode_transforms(path, content, channel, payload)
        except (ValueError, KeyError, TypeError) as exc:
            raise LogError(f"{path}: message {i} on {wanted} is not a valid {schema_name} "
                           f"({first_line(exc)})") from exc
        for stamp, parent, child, translation, rotation in items:
            children.add(child)
            if child.lstrip("/") == tool_frame.lstrip("/"):
                rows.append((stamp, log_time, parent, translation, rotation))
            else:
                moving.setdefault(child.lstrip("/"), parent.lstrip("/"))
    if not rows:
        listed = ", ".join(sorted(children)) or "none"
        raise LogError(f"{path}: no transform of frame {tool_frame} on {wanted}; child frames: {listed}")
    parents = sorted({r[2] for r in rows})
    if len(parents) > 1:
        raise LogError(f"{path}: frame {tool_frame} hangs under several parents on {wanted} "
                       f"({', '.join(parents)}); positions would mix frames")
    if (parent := parents[0].lstrip("/")) in moving:  # tool -> wrist -> base, the wrist moving on /tf
        raise LogError(f"{path}: frame {tool_frame} hangs under {parent}, which itself moves on {wanted} (under "
                       f"{moving[parent]}); ripcli reads a tool pose in a fixed frame and does not compose "
                       f"moving /tf chains - record the tool's pose in {moving[parent]} (or pass the pose topic)")
    stamps = np.array([r[0] for r in rows], dtype=np.int64)
    log_times = np.array([r[1] for r in rows], dtype=np.int64)
    positions = np.array([r[3] for r in rows], dtype=np.float64)
    rotations = np.array([r[4] for r in rows], dtype=np.float64)
    return f"{wanted}:{tool_frame}", schema_name, positions, rotations, stamps, log_times, parents[0]

