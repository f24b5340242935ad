"""Writing the canonical log: one Demonstration -> one MCAP file, byte for byte the same each time.

Boundary module. The layout (docs/log-format.md): ``/stylus/pose`` foxglove.PoseInFrame, one message a
sample (log_time = publish_time = sample time in ns, sequence = sample index); ``/tf``
foxglove.FrameTransforms world -> object/<name> at the first sample and whenever a fiducial moves or
turns (the identity rotation for a point fiducial); ``/scene/objects`` foxglove.SceneUpdate, a labelled
sphere per fiducial locked to its frame; metadata ``ripcli.demonstration``, a string map of JSON values.
Payloads are f-strings (repr is exact and json.dumps-identical). ``open_log`` is the one writer set-up,
which path_file's reproduced paths use too; the payload builders are shared with it.
"""

from __future__ import annotations

import io
import json
import os
from collections.abc import Iterable, Mapping, Sequence
from typing import IO, Any

import numpy as np

from ripcli import __version__
from ripcli.core.arrays import FloatArray, IntArray
from ripcli.core.demonstration import Demonstration
from ripcli.core.frames import IDENTITY
from ripcli.core.units import MAX_NS, NS_PER_S
from ripcli.errors import DataError
from ripcli.io.files import atomic_output
from ripcli.io.mcap.schemas import (
    FRAME_TRANSFORMS,
    METADATA_NAME,
    OBJECT_PREFIX,
    POSE_IN_FRAME,
    POSE_TOPIC,
    SCENE_TOPIC,
    SCENE_UPDATE,
    SCHEMAS,
    TF_TOPIC,
    TOOL_ORIENTATION,
    WORLD_FRAME,
)

LIBRARY = f"ripcli {__version__}"  # fixed header string: no mcap version, no clock
CHUNK_SIZE = 256 * 1024  # bytes before compression: small enough that a truncated log keeps most chunks
FIDUCIAL_RADIUS = 0.01  # m, drawn sphere radius
PAYLOAD_BLOCK = 4096  # pose payloads built at a time (~0.7 MB), not one per sample of the whole log


def sample_times_ns(demo: Demonstration) -> IntArray:
    """Absolute sample times in ns: start_ns + round(times * 1e9) (the log quantises time to 1 ns)."""
    offsets = np.rint(demo.times * NS_PER_S)
    if offsets[-1] > MAX_NS - demo.start_ns or demo.start_ns < 0:
        raise DataError(f"demonstration times {demo.start_ns} ns + {demo.duration} s do not fit MCAP's "
                        f"unsigned 64-bit ns (start_ns must be >= 0)")
    ns = demo.start_ns + offsets.astype(np.int64)
    if np.any(np.diff(ns) <= 0):
        index = int(np.flatnonzero(np.diff(ns) <= 0)[0])
        raise DataError(f"samples {index} and {index + 1} are less than 1 ns apart; the log keeps "
                        f"integer ns (resample with --rate)")
    return ns


def stamp_json(ns: int) -> str:
    sec, nsec = divmod(ns, NS_PER_S)
    return f'{{"sec":{sec},"nsec":{nsec}}}'


def _quaternion_text(q: Any) -> str:
    x, y, z, w = (float(v) for v in q)
    return f'{{"x":{x!r},"y":{y!r},"z":{z!r},"w":{w!r}}}'


IDENTITY_JSON = _quaternion_text(IDENTITY)  # '{"x":0.0,"y":0.0,"z":0.0,"w":1.0}'




def _xyz(point: Iterable[float]) -> str:
    x, y, z = (list(point) + [0.0, 0.0])[:3]
    return f'{{"x":{float(x)!r},"y":{float(y)!r},"z":{float(z)!r}}}'


def pose_payloads(ns: IntArray, positions: FloatArray, orientations: FloatArray | None = None) -> list[bytes]:
    """foxglove.PoseInFrame JSON per sample; f-strings (repr is exact and json.dumps-identical).

    ``orientations`` (n, 4) x, y, z, w: the tool's orientation on each pose (Foxglove draws its axes);
    None: the identity on every pose (a position-only log, its bytes as before)."""
    full = positions if positions.shape[1] == 3 else np.column_stack([positions, np.zeros(len(positions))])
    out = []
    if orientations is None:
        for t, (x, y, z) in zip(ns.tolist(), full.tolist(), strict=True):
            out.append(f'{{"timestamp":{stamp_json(t)},"frame_id":"{WORLD_FRAME}","pose":{{"position":'
                       f'{{"x":{x!r},"y":{y!r},"z":{z!r}}},"orientation":{IDENTITY_JSON}}}}}'.encode())
        return out
    for t, (x, y, z), (qx, qy, qz, qw) in zip(ns.tolist(), full.tolist(), orientations.tolist(), strict=True):
        out.append(f'{{"timestamp":{stamp_json(t)},"frame_id":"{WORLD_FRAME}","pose":{{"position":'
                   f'{{"x":{x!r},"y":{y!r},"z":{z!r}}},"orientation":'
                   f'{{"x":{qx!r},"y":{qy!r},"z":{qz!r},"w":{qw!r}}}}}}}'.encode())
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
    return IDENTITY_JSON if q is None else _quaternion_text(q)


def frame_transforms_payload(ns: int, moved: Mapping[str, Any]) -> bytes:
    """One FrameTransforms message; each value a position, or a (position, quaternion or None) pair."""
    pairs = {name: value if isinstance(value, tuple) else (value, None) for name, value in moved.items()}
    transforms = [f'{{"timestamp":{stamp_json(ns)},"parent_frame_id":"{WORLD_FRAME}","child_frame_id":'
                  f'{json.dumps(OBJECT_PREFIX + name)},"translation":{_xyz(p)},"rotation":{_quaternion_json(q)}}}'
                  for name, (p, q) in pairs.items()]
    return ('{"transforms":[' + ",".join(transforms) + "]}").encode()


_PALETTE = [(0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
            (0.58, 0.4, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5)]


def scene_update_payload(ns: int, names: Iterable[str]) -> bytes:
    """One labelled sphere per fiducial, frame-locked to object/<name> so /tf moves it."""
    entities = []
    for i, name in enumerate(names):
        r, g, b = _PALETTE[i % len(_PALETTE)]
        identity = json.loads(IDENTITY_JSON)
        origin = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": identity}
        label_at = {"position": {"x": 0.0, "y": 0.0, "z": 2 * FIDUCIAL_RADIUS}, "orientation": identity}
        diameter = 2 * FIDUCIAL_RADIUS
        entities.append({
            "timestamp": json.loads(stamp_json(ns)), "frame_id": OBJECT_PREFIX + name, "id": name,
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


def estimate_rate(times_ns: IntArray) -> float:
    """Hz, from the median sample interval (6 significant digits)."""
    median = float(np.median(np.diff(times_ns)))
    return float(f"{NS_PER_S / median:.6g}")


def log_metadata(demo: Demonstration, ns: IntArray) -> dict[str, str]:
    """The ``ripcli.demonstration`` record: every key sorted, every value JSON-encoded."""
    values: dict[str, Any] = {"scenario": None, "source": None, "seed": None}
    values.update(demo.metadata)
    values.setdefault("rate", estimate_rate(ns))
    values.pop("oriented_fiducials", None)  # stated by the tracks themselves, never copied from a source
    oriented = sorted(name for name, track in demo.fiducials.items() if track.oriented)
    if oriented:  # absent when there are none: logs of point fiducials keep their bytes
        values["oriented_fiducials"] = oriented
    values.pop(TOOL_ORIENTATION, None)  # stated by the trace itself, never copied from a source
    if demo.oriented:  # absent for a position-only trace (identity poses): its log keeps its bytes
        values[TOOL_ORIENTATION] = True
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


def open_log(stream: IO[bytes], metadata_name: str, metadata: Mapping[str, str],
             topics: Sequence[tuple[str, str]], schemas: Mapping[str, dict] = SCHEMAS) -> tuple[Any, dict[str, int]]:
    """A started canonical MCAP writer on ``stream`` and its channel ids by topic.

    The one set-up of every ripcli log (demonstrations, reproduced paths): zstd chunks of CHUNK_SIZE,
    every index, chunk/summary/data-section CRCs, profile "" and the fixed LIBRARY header (no clock);
    the ``metadata_name`` record first (a truncated log keeps it), then one JSON channel per
    (topic, schema name) of ``topics``, its jsonschema from ``schemas``.
    """
    from mcap.writer import CompressionType, IndexType, Writer  # here: 0.03 s that reading never needs

    writer = Writer(stream, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD,
                    index_types=IndexType.ALL, repeat_channels=True, repeat_schemas=True,
                    use_chunking=True, use_statistics=True, use_summary_offsets=True,
                    enable_crcs=True, enable_data_crcs=True)
    writer.start(profile="", library=LIBRARY)
    writer.add_metadata(metadata_name, metadata)
    channels = {}
    for topic, schema_name in topics:
        schema = json.dumps(schemas[schema_name], separators=(",", ":")).encode()
        schema_id = writer.register_schema(schema_name, "jsonschema", schema)
        channels[topic] = writer.register_channel(topic, "json", schema_id)
    return writer, channels


def encode_demonstration(stream: IO[bytes], demo: Demonstration) -> None:
    """Write ``demo`` as a canonical log to a binary stream (deterministic bytes)."""
    ns = sample_times_ns(demo)
    writer, channels = open_log(stream, METADATA_NAME, log_metadata(demo, ns),
                                ((POSE_TOPIC, POSE_IN_FRAME), (TF_TOPIC, FRAME_TRANSFORMS),
                                 (SCENE_TOPIC, SCENE_UPDATE)))
    events = _fiducial_events(demo, int(ns[0])) if demo.fiducials else []
    if demo.fiducials:
        t0 = int(ns[0])
        writer.add_message(channels[SCENE_TOPIC], t0, scene_update_payload(t0, demo.fiducials), t0, 0)
    next_sample = 0
    pose_channel = channels[POSE_TOPIC]
    for sequence, (t_event, moved) in enumerate(events + [(None, {})]):
        stop = len(ns) if t_event is None else int(np.searchsorted(ns, t_event, side="left"))
        for block in range(next_sample, stop, PAYLOAD_BLOCK):  # samples strictly before the event
            end = min(block + PAYLOAD_BLOCK, stop)  # a block's payloads at a time: memory stays flat
            for i, t, payload in zip(range(block, end), ns[block:end].tolist(),
                                     pose_payloads(ns[block:end], demo.positions[block:end],
                                                   None if demo.orientations is None
                                                   else demo.orientations[block:end]), strict=True):
                writer.add_message(pose_channel, t, payload, t, i)
        next_sample = max(next_sample, stop)
        if t_event is not None:
            writer.add_message(channels[TF_TOPIC], t_event, frame_transforms_payload(t_event, moved),
                               t_event, sequence)
    writer.finish()


def demonstration_bytes(demo: Demonstration) -> bytes:
    """The canonical log of ``demo`` in memory."""
    buffer = io.BytesIO()
    encode_demonstration(buffer, demo)
    return buffer.getvalue()



def write_demonstration(path: str | os.PathLike[str], demo: Demonstration) -> None:
    """Write ``demo`` to ``path`` as a canonical log, atomically (OutputError if it cannot)."""
    with atomic_output(path, "wb") as handle:
        encode_demonstration(handle, demo)

