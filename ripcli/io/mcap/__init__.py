"""Demonstration logs in MCAP: the canonical ripcli format, and the foreign pose logs it replays.

Boundary subpackage (docs/log-format.md). The canonical log is one demonstration per file, profile "",
JSON messages with Foxglove's well-known schemas so that Foxglove opens it as is: ``/stylus/pose``
(foxglove.PoseInFrame, a message a sample, metres, frame "world"; the tool's orientation when the
demonstration has one, metadata ``tool_orientation`` true, else the identity), ``/tf`` (foxglove.FrameTransforms,
world -> object/<name>; metadata ``oriented_fiducials`` lists the fiducials whose rotation is real, so
a round trip keeps points points), ``/scene/objects`` (foxglove.SceneUpdate) and the metadata record
``ripcli.demonstration``. It is written with zstd chunks, every index and all three CRCs, atomically,
and byte for byte the same for the same Demonstration; reading checks the CRCs. Foreign logs
(``read_pose_log``) are ROS 2 bags (MCAP files, bag directories, .db3 files, or any of those files
zstd-compressed; CDR decoded through rosbags) and Foxglove-style logs (JSON or protobuf).

Modules, one concern each: ``schemas`` (the JSON schemas, topic and frame names), ``writer`` (the
canonical writer, ``open_log``), ``container`` (MCAP records, CRCs, salvage, bag dispatch), ``poses``
(pose messages -> arrays), ``tf`` (fiducials from the TF tree), ``reader`` (the pose channel, the time
source, ``read_pose_log`` / ``read_demonstration``).
"""

from ripcli.io.mcap.container import (
    KNOWN_SCHEMAS,
    MAX_CHUNK_BYTES,
    MAX_LOG_BYTES,
    MCAP_MAGIC,
    POSE_SCHEMAS,
    ROS2_POSE_TYPES,
    SQLITE_MAGIC,
    TF_SCHEMAS,
    Content,
    load_content,
)
from ripcli.io.mcap.poses import decode_pose_json, fast_pose_json, strict_pose_json
from ripcli.io.mcap.reader import (
    PoseLog,
    log_orientations,
    pose_log_to_demonstration,
    read_demonstration,
    read_pose_log,
    tool_orientations,
)
from ripcli.io.mcap.schemas import (
    FRAME_TRANSFORMS,
    METADATA_NAME,
    OBJECT_PREFIX,
    POSE_IN_FRAME,
    POSE_TOPIC,
    SCENE_TOPIC,
    SCENE_UPDATE,
    SCHEMAS,
    TF_STATIC_TOPIC,
    TF_TOPIC,
    TOOL_ORIENTATION,
    WORLD_FRAME,
    array_schema,
    object_schema,
    pose_schema,
    time_schema,
)
from ripcli.io.mcap.writer import (
    CHUNK_SIZE,
    IDENTITY_JSON,
    LIBRARY,
    demonstration_bytes,
    encode_demonstration,
    estimate_rate,
    frame_transforms_payload,
    log_metadata,
    open_log,
    pose_payloads,
    sample_times_ns,
    scene_update_payload,
    stamp_json,
    write_demonstration,
)

__all__ = [
    "CHUNK_SIZE", "FRAME_TRANSFORMS", "IDENTITY_JSON", "KNOWN_SCHEMAS", "LIBRARY", "MAX_CHUNK_BYTES",
    "MAX_LOG_BYTES", "MCAP_MAGIC", "METADATA_NAME", "OBJECT_PREFIX", "POSE_IN_FRAME", "POSE_SCHEMAS",
    "POSE_TOPIC", "ROS2_POSE_TYPES", "SCENE_TOPIC", "SCENE_UPDATE", "SCHEMAS", "SQLITE_MAGIC", "TF_SCHEMAS",
    "TF_STATIC_TOPIC", "TF_TOPIC", "TOOL_ORIENTATION", "WORLD_FRAME", "Content", "PoseLog", "array_schema",
    "decode_pose_json",
    "demonstration_bytes", "encode_demonstration", "estimate_rate", "fast_pose_json", "frame_transforms_payload",
    "load_content", "log_metadata", "log_orientations", "object_schema", "open_log", "pose_log_to_demonstration",
    "pose_payloads", "pose_schema", "read_demonstration", "read_pose_log", "sample_times_ns",
    "scene_update_payload", "stamp_json", "strict_pose_json", "time_schema", "tool_orientations", "write_demonstration",
]
