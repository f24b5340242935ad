"""A canonical log read as it grows (``recognise --follow``): each batch of complete records parsed once.

Boundary module. Re-reading the prefix of a followed log costs O(log) per update (about 20 s for an
hour at 1 kHz, so the verdict latency grew with the log). ``GrowingLog`` takes the bytes of each batch
of complete records from ``McapFollower`` (``take_new``), parses only those (a chunk decompressed and
walked once, with the salvage scan's checks), decodes the new pose payloads with the offline decoder
and drops them, and keeps the /tf messages (a canonical log writes one per fiducial event) and the
metadata record. ``take`` then gives the new samples and the fiducials so far: O(new samples) per
update, and nothing held but what the consumer keeps (the live recogniser holds the samples).

It holds only where the offline reader (``api.live.read_snapshot``) reads the log the same way: the
one pose channel is /pose, PoseInFrame in JSON, the ``ripcli.demonstration`` record is there, each
stamp equals its log time, times increase, positions are finite (and z = 0 in a 2-D log). Anything
else sets ``fallback`` (the reason) and the caller re-reads the prefix as before; a record that does
not check out ends the scan, as the salvage reader ends there. The final verdict is always the offline
reader's on the whole log; tests check each ``take`` against ``read_snapshot`` of the same prefix.
"""

from __future__ import annotations

import struct
from array import array
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import FiducialTrack
from ripcli.core.units import NS_PER_S
from ripcli.errors import RipcliError
from ripcli.io.mcap import container
from ripcli.io.mcap.container import POSE_SCHEMAS, Content
from ripcli.io.mcap.follow import RECORD_HEADER
from ripcli.io.mcap.poses import decode_pose_json
from ripcli.io.mcap.reader import PoseLog, decode_metadata, log_orientations, pose_channel
from ripcli.io.mcap.schemas import METADATA_NAME, POSE_IN_FRAME, POSE_TOPIC, WORLD_FRAME
from ripcli.io.mcap.tf import fiducial_tracks, fiducial_transforms


@dataclass(frozen=True, eq=False)
class Samples:
    """What a ``take`` found: the new samples (times in s from the log's first sample, as the offline
    reader computes them), the fiducials so far, and the log's start, metadata and dimension."""

    times: FloatArray
    positions: FloatArray
    fiducials: dict[str, FiducialTrack]
    start_ns: int
    metadata: dict[str, Any]
    n_dims: int
    beyond: bool = False  # samples past ``until`` came (and were dropped): the log is done


class GrowingLog:
    """The records of one canonical log as they come (``feed``), its new samples on request (``take``)."""

    def __init__(self, path: Path) -> None:
        self.path = path                      # the name errors and the offline reader would give
        self.fallback: str | None = None      # why this log must be re-read instead (None: it need not)
        self.stopped = False                  # the scan ended (DataEnd, or a record that does not check out)
        self._started = False
        self._content = Content(schemas={}, channels={}, messages={}, metadata={}, profile="")
        self._pose: int | None = None         # the pose channel's id
        self._payloads: list[bytes] = []      # pose payloads not decoded yet
        self._log_times = array("Q")          # ... and their log times
        self._tf_count = 0                    # /tf messages when the fiducials were last made
        self._fiducials: dict[str, FiducialTrack] = {}
        self._decoded: dict[str, Any] | None = None  # the metadata record, once it came and decoded
        self._start_ns: int | None = None
        self._last_ns = -1
        self._frame_id = ""
        self.n_samples = 0

    # ------------------------------------------------------------------------------------------ records

    def feed(self, data: bytes) -> None:
        """Parse ``data``: whole records, the first batch starting with the MCAP magic."""
        at = 0
        if not self._started and data:
            self._started = True
            at = len(container.MCAP_MAGIC) if data.startswith(container.MCAP_MAGIC) else 0
        while not self.stopped and at + RECORD_HEADER <= len(data):
            opcode, length = struct.unpack_from("<BQ", data, at)
            end = at + RECORD_HEADER + length
            if opcode == container.Opcode.DATA_END or end > len(data):
                self.stopped = True  # the summary after DataEnd repeats what came; a cut record ends it
                break
            try:
                records = container.parse_record(data, at)
            except Exception:  # noqa: BLE001 - as the salvage scan: a record that does not check out ends it
                self.stopped = True
                break
            for record in records:
                self._add(record)
            at = end

    def _add(self, record: Any) -> None:
        content = self._content
        message = container.take_record(content, record)
        if message is None:
            return
        if message.channel_id == self._pose:
            self._payloads.append(message.data)
            self._log_times.append(message.log_time)
            return
        channel = content.channels.get(message.channel_id)
        if channel is None or not container.wanted_channel(content.schemas, channel):
            return
        if content.schema_name(channel) in POSE_SCHEMAS:
            self._choose_pose()
            if message.channel_id == self._pose:
                self._add(message)
            return
        bucket = content.messages.setdefault(message.channel_id, ([], []))
        bucket[0].append(message.data)
        bucket[1].append(message.log_time)

    def _choose_pose(self) -> None:
        """The pose channel, chosen as the offline reader chooses it (the one channel of a pose type)."""
        try:
            channel = pose_channel(self.path, self._content, None)
        except RipcliError as exc:
            self.fallback = f"the pose channel: {exc}"
            return
        if (channel.topic, self._content.schema_name(channel), channel.message_encoding) != \
                (POSE_TOPIC, POSE_IN_FRAME, "json"):
            self.fallback = f"not a canonical log ({channel.topic}, {channel.message_encoding})"
            return
        if self._pose is not None and self._pose != channel.id:
            self.fallback = "a second pose channel"
            return
        self._pose = channel.id

    # ------------------------------------------------------------------------------------------ samples

    def take(self, until: float | None = None) -> Samples | None:
        """The samples since the last ``take`` (at most up to ``until`` s of log time), or None while the
        log has none or when ``fallback`` is set (then the caller re-reads)."""
        if self.fallback is not None:
            return None
        metadata = self._metadata()
        if metadata is None:
            return None
        n_dims = metadata.get("n_dims", 3)
        n_dims = int(n_dims) if n_dims in (2, 3) else 3
        ns = np.frombuffer(self._log_times, dtype=np.uint64).view(np.int64).copy()
        payloads, self._payloads, self._log_times = self._payloads, [], array("Q")
        positions = self._decode(payloads, ns, n_dims)
        if positions is None:
            return None
        if self._start_ns is None:
            if not len(ns):
                return None
            self._start_ns = int(ns[0])
        times = (ns - self._start_ns).astype(np.float64)
        times /= NS_PER_S  # as pose_log_to_demonstration: (t - t0) / 1e9, element by element
        beyond = False
        if until is not None and len(times) and times[-1] > until:  # as api.live._trimmed cuts the whole log
            keep = max(int(np.searchsorted(times, until, side="right")), 2 - self.n_samples)
            times, positions, beyond = times[:keep], positions[:keep], True
        self.n_samples += len(times)
        return Samples(times=times, positions=positions[:, :n_dims], fiducials=self._fiducial_tracks(metadata),
                       start_ns=self._start_ns, metadata=metadata, n_dims=n_dims, beyond=beyond)

    def _metadata(self) -> dict[str, Any] | None:
        """The ``ripcli.demonstration`` record, decoded once (the first record of that name is the one read)."""
        if self._decoded is not None:
            return self._decoded
        record = self._content.metadata.get(METADATA_NAME)
        if record is None:
            if self._pose is not None and self._payloads:
                self.fallback = f"no {METADATA_NAME} record before the samples (not a canonical log)"
            return None
        try:
            metadata = decode_metadata(self.path, record)
        except RipcliError as exc:
            self.fallback = str(exc)
            return None
        if not metadata:
            self.fallback = f"an empty {METADATA_NAME} record (the offline reader replays such a log)"
            return None
        self._decoded = metadata
        return metadata

    def _decode(self, payloads: list[bytes], ns: np.ndarray, n_dims: int) -> FloatArray | None:
        """The payloads' positions, checked as the offline reader checks the whole log (else fallback)."""
        if not payloads:
            return np.empty((0, 3))
        try:
            positions, stamps, frame_id, _ = decode_pose_json(self.path, POSE_TOPIC, payloads, True)
        except RipcliError as exc:
            self.fallback = str(exc)
            return None
        if not np.array_equal(stamps, ns):
            self.fallback = "a header stamp differs from its log time (not a canonical log)"
        elif ns[0] <= self._last_ns or np.any(np.diff(ns) <= 0):
            self.fallback = "samples out of time order"
        elif not np.all(np.isfinite(positions)):
            self.fallback = "a non-finite position"
        elif n_dims == 2 and np.any(positions[:, 2] != 0):
            self.fallback = "n_dims = 2 with z != 0"
        if self.fallback is not None:
            return None
        if self._last_ns < 0:
            self._frame_id = frame_id
        self._last_ns = int(ns[-1])
        return positions

    def _fiducial_tracks(self, metadata: dict[str, Any]) -> dict[str, FiducialTrack]:
        """The fiducials as the offline reader makes them, remade only when new /tf messages came."""
        count = sum(len(log_times) for _, log_times in self._content.messages.values())
        if count == self._tf_count and (self._fiducials or not count):
            return self._fiducials
        assert self._start_ns is not None
        entries = fiducial_transforms(self.path, self._content, self._frame_id or WORLD_FRAME, True, None)
        tracks, rotations = fiducial_tracks(entries, self._start_ns, dedupe=True)
        oriented = log_orientations(PoseLog(times_ns=np.empty(0, np.int64), positions=np.empty((0, 3)),
                                            fiducials=tracks, topic=POSE_TOPIC, schema_name=POSE_IN_FRAME,
                                            frame_id=self._frame_id, time_source="header.stamp",
                                            metadata=metadata, fiducial_rotations=rotations))
        n_dims = int(metadata["n_dims"]) if metadata.get("n_dims") in (2, 3) else 3
        try:
            self._fiducials = {name: FiducialTrack(times=(times_ns - self._start_ns) / NS_PER_S,
                                                   positions=points[:, :n_dims], orientations=oriented.get(name))
                               for name, (times_ns, points) in tracks.items()}
        except ValueError as exc:  # the offline reader's LogError; the re-read says it
            self.fallback = f"a fiducial on /tf: {exc}"
        self._tf_count = count
        return self._fiducials
