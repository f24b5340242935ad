"""Reading a pose log: ``read_pose_log`` (any supported log), ``read_demonstration`` (a canonical one).

Boundary module; the steps are the sibling modules': the container (container.py), the one pose channel
(chosen here, one rule for every reader), its messages decoded (poses.py), the time source (header
stamps or receive times, chosen here, simulated time's first stamp of 0 kept), the fiducials from the
TF tree (tf.py), and the ``ripcli.demonstration`` metadata (JSON values, NaN and Infinity refused).
``pose_log_to_demonstration`` turns the boundary value ``PoseLog`` into a Demonstration (times in s from
the first sample).
"""

from __future__ import annotations

import os
import warnings
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Channel

from ripcli.core.arrays import FloatArray, IntArray
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.units import MAX_NS, NS_PER_S
from ripcli.errors import LogError, RipcliWarning
from ripcli.io import strict_json
from ripcli.io.mcap.container import POSE_SCHEMAS, TF_SCHEMAS, Content, load_content
from ripcli.io.mcap.poses import IDENTITY, decode_pose_cdr, decode_pose_json, decode_pose_protobuf
from ripcli.io.mcap.schemas import (
    METADATA_NAME,
    POSE_IN_FRAME,
    POSE_TOPIC,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TOOL_ORIENTATION,
    WORLD_FRAME,
)
from ripcli.io.mcap.tf import fiducial_tracks, fiducial_transforms, tool_frame_samples
from ripcli.io.quaternions import checked_orientations, stream_orientations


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
    orientations : ndarray (n, 4) float64 or None   the pose messages' quaternions (x, y, z, w) as read
                         (None: the messages have no orientation field); ``tool_orientations``: which
                         of them a log stands for
    fiducial_rotations : name -> (m, 4) quaternions (x, y, z, w) of each fiducial track's entries
                         (``log_orientations``: which of them a log stands for)
    """

    times_ns: IntArray
    positions: FloatArray
    fiducials: Mapping[str, tuple[IntArray, FloatArray]]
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


def tool_orientations(path: str | os.PathLike[str], log: PoseLog) -> FloatArray | None:
    """The tool's orientation (n, 4) a log stands for, or None (position only): in a ripcli log, the
    poses' orientations when its metadata says ``tool_orientation`` (a position-only log writes the
    identity); in a foreign one, the pose messages' unless every one is the identity or zero (the source
    measured none: ``ripcli.io.quaternions``). A zero, non-finite or non-unit one is a LogError naming
    the message."""
    if log.orientations is None:  # none in the messages, or every one the identity (decode_pose_json)
        if log.metadata and log.metadata.get(TOOL_ORIENTATION) is True and log.schema_name == POSE_IN_FRAME:
            return np.tile(IDENTITY, (len(log.times_ns), 1))
        return None
    where = lambda i: f"{path}: message {i} on {log.topic}"  # noqa: E731
    if log.metadata:
        if log.metadata.get(TOOL_ORIENTATION) is not True:
            return None
        return checked_orientations(log.orientations, where, LogError)
    return stream_orientations(log.orientations, where, LogError)


def pose_channel(path: Path, content: Content, topic: str | None) -> Channel:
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


def _encoding_note(content: Content, channel: Channel) -> str:
    """", flatbuffer encoding - read only as json/protobuf" for a pose type in an encoding not read."""
    name = content.schema_name(channel)
    if name in POSE_SCHEMAS and channel.message_encoding not in POSE_SCHEMAS[name]:
        return f", {channel.message_encoding or 'no'} encoding - read only as {'/'.join(POSE_SCHEMAS[name])}"
    return ""


def _tf_hint(content: Content) -> str:
    """A hint for a bag whose tool pose is only on /tf."""
    if any(c.topic in (TF_TOPIC, TF_STATIC_TOPIC) and c.message_encoding in TF_SCHEMAS.get(content.schema_name(c), ())
           for c in content.channels.values()):
        return "; for a tool pose on /tf, name its frame with --tool-frame"
    return ""


def _choose_times(path: Path, topic: str, log_times: IntArray, stamps: IntArray | None,
                  use_stamps: bool) -> tuple[IntArray, str]:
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


def _sim_time_start(stamps: IntArray, zero: np.ndarray, log_times: IntArray) -> bool:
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


def decode_metadata(path: Path, record: Mapping[str, str] | None) -> dict[str, Any]:
    if record is None:
        return {}
    values = {}
    for key, text in record.items():
        try:
            values[key] = strict_json.loads(text, constant=_not_a_number)  # ripcli writes no NaN
        except (ValueError, RecursionError) as exc:
            shown = key if key.isprintable() and len(key) <= 40 else repr(key[:40])
            raise LogError(f"{path}: metadata {METADATA_NAME}.{shown} is not JSON ({text[:40]!r})") from exc
    return values


def _not_a_number(name: str) -> ValueError:
    return ValueError(f"{name} is not a JSON number")


def _scan(path: Path, *, topic: str | None, salvage: bool, canonical: bool,
          tool_frame: str | None = None) -> PoseLog:
    with load_content(path, salvage=salvage) as content:  # a streamed file stays open while it is decoded
        return _read_content(path, content, topic=topic, canonical=canonical, tool_frame=tool_frame)


def _log_times_ns(path: Path, topic: str, log_list: list[int] | array) -> IntArray:
    """The messages' log times as int64 ns (a streamed channel's unsigned array viewed, not copied)."""
    if not isinstance(log_list, array):
        if log_list and max(log_list) > MAX_NS:  # a damaged record's u64 (the salvage scan reads it)
            raise LogError(f"{path}: a log time on {topic} is past {MAX_NS} ns (year 2262) - not a time ripcli reads")
        return np.array(log_list, dtype=np.int64)
    times = np.frombuffer(log_list, dtype=np.uint64)
    if len(times) and int(times.max()) > MAX_NS:
        raise LogError(f"{path}: a log time on {topic} is past {MAX_NS} ns (year 2262) - not a time ripcli reads")
    return times.view(np.int64)


def _read_content(path: Path, content: Content, *, topic: str | None, canonical: bool,
                  tool_frame: str | None) -> PoseLog:
    if canonical and not any(c.topic == POSE_TOPIC for c in content.channels.values()):
        found = ", ".join(sorted({c.topic for c in content.channels.values()})) or "no channels"
        raise LogError(f"{path}: not a ripcli demonstration log - no {POSE_TOPIC} topic (found {found}); "
                       f"convert it with `ripcli record replay`")
    use_stamps = not canonical
    orientations = None
    if tool_frame is not None:
        pose_topic, schema_name, positions, orientations, stamps, log_times, frame_id = tool_frame_samples(
            path, content, topic, tool_frame)
    else:
        channel = pose_channel(path, content, POSE_TOPIC if canonical else topic)
        pose_topic, schema_name = channel.topic, content.schema_name(channel)
        if canonical and schema_name != POSE_IN_FRAME:
            raise LogError(f"{path}: {POSE_TOPIC} is {schema_name}, not {POSE_IN_FRAME} - not a ripcli log "
                           f"(convert it with `ripcli record replay`)")
        payloads, log_list = content.messages.get(channel.id, ([], []))
        if not payloads:
            what = "truncated before any pose sample" if content.truncated else f"no messages on {pose_topic}"
            raise LogError(f"{path}: {what} - nothing to read")
        log_times = _log_times_ns(path, pose_topic, log_list)
        if channel.message_encoding == "json":
            positions, stamps, frame_id, orientations = decode_pose_json(path, pose_topic, payloads, use_stamps,
                                                                         schema_name)
        elif channel.message_encoding == "protobuf":
            positions, orientations, stamps, frame_id = decode_pose_protobuf(path, content, channel, payloads)
        else:
            positions, orientations, stamps, frame_id = decode_pose_cdr(
                path, pose_topic, schema_name, payloads, content.decoder(path))
    times_ns, time_source = _choose_times(path, pose_topic, log_times, stamps, use_stamps)
    if not np.all(times_ns[1:] > times_ns[:-1]):  # in order already (a canonical log): no copies
        order = np.argsort(times_ns, kind="stable")
        times_ns, positions = times_ns[order], positions[order]
        orientations = orientations[order] if orientations is not None else None
    repeated = np.flatnonzero(np.diff(times_ns) == 0)
    if len(repeated):
        raise LogError(f"{path}: two samples on {pose_topic} at {int(times_ns[repeated[0]])} ns "
                       f"({time_source}) - sample times must be distinct")
    if not np.all(np.isfinite(positions)):
        raise LogError(f"{path}: non-finite position on {pose_topic}")
    entries = fiducial_transforms(path, content, frame_id or WORLD_FRAME, use_stamps, tool_frame)
    tracks, rotations = fiducial_tracks(entries, int(times_ns[0]), dedupe=not canonical)
    metadata = decode_metadata(path, content.metadata.get(METADATA_NAME))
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
    header stamps when every stamp is non-zero or the only zero is simulated time's start (the first
    message, within SIM_TIME_START_INTERVALS sampling intervals of the next stamp), else log times (a
    warning says so when only some stamps are zero). Fiducials are the /tf and /tf_static children of
    the pose frame and frames a /tf_static chain joins to it ("object/" stripped; ripcli.io.mcap.tf),
    their rotations kept beside them.
    A truncated MCAP file is salvaged up to its last complete chunk, with a RipcliWarning.
    """
    return _scan(Path(path), topic=topic, salvage=salvage, canonical=False, tool_frame=tool_frame)


def _n_dims(path: Path, metadata: Mapping[str, Any]) -> int:
    n_dims = metadata.get("n_dims", 3)
    if n_dims not in (2, 3) or isinstance(n_dims, bool):
        raise LogError(f"{path}: metadata n_dims = {n_dims!r}; must be 2 or 3")
    return int(n_dims)


def pose_log_to_demonstration(path: str | os.PathLike[str], log: PoseLog, *, n_dims: int = 3,
                              metadata: Mapping[str, Any] | None = None, hand_over: bool = False) -> Demonstration:
    """A Demonstration from a PoseLog: times from the first sample, positions (n, n_dims) as logged.
    ``hand_over``: the caller drops ``log``, so its positions become the Demonstration's (made read-only,
    not copied: a long log is held once)."""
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
    tool = tool_orientations(path, log) if n_dims == 3 else None
    times = (log.times_ns - start_ns).astype(np.float64)
    times /= NS_PER_S  # in place: (t - t0) / 1e9 exactly as before, one float array made
    times.setflags(write=False)  # read-only and owned: the Demonstration takes these arrays, not copies
    if hand_over and n_dims == 3 and positions.flags.owndata:
        positions.setflags(write=False)
    try:
        return Demonstration(times=times, positions=positions if n_dims == 3 else positions[:, :n_dims],
                             fiducials=fiducials, start_ns=start_ns,
                             metadata=dict(log.metadata if metadata is None else metadata), orientations=tool)
    except ValueError as exc:
        raise LogError(f"{path}: not a usable demonstration ({exc})") from exc


def read_demonstration(path: str | os.PathLike[str]) -> Demonstration:
    """Read a canonical ripcli log (CRCs checked; truncated or foreign logs are LogErrors).

    times: float64 s from the first sample; start_ns: the first sample's log_time; positions
    (n, n_dims) m; fiducials from /tf; metadata from the ``ripcli.demonstration`` record.
    """
    path = Path(path)
    log = _scan(path, topic=None, salvage=False, canonical=True)
    return pose_log_to_demonstration(path, log, n_dims=_n_dims(path, log.metadata), hand_over=True)


