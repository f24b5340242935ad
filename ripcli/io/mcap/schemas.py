"""The Foxglove well-known JSON schemas of ripcli's logs, and the topic and frame names they use.

Boundary module, standard library only: ``SCHEMAS`` (foxglove.PoseInFrame, FrameTransforms, SceneUpdate,
with the primitives ripcli draws spelled out) and the builders other writers of Foxglove-style logs
reuse (``object_schema``, ``time_schema``, ``array_schema``, ``pose_schema``: path_file's PosesInFrame).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType

from ripcli.core.units import NS_PER_S

POSE_TOPIC = "/stylus/pose"
TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
SCENE_TOPIC = "/scene/objects"
METADATA_NAME = "ripcli.demonstration"
WORLD_FRAME = "world"
OBJECT_PREFIX = "object/"
POSE_IN_FRAME = "foxglove.PoseInFrame"
POSES_IN_FRAME = "foxglove.PosesInFrame"  # read as a tool trace when each message holds one pose
FRAME_TRANSFORMS = "foxglove.FrameTransforms"
SCENE_UPDATE = "foxglove.SceneUpdate"
TOOL_ORIENTATION = "tool_orientation"  # metadata key: true when /stylus/pose's orientations are the tool's


def _number() -> dict:
    return {"type": "number"}


def object_schema(title: str, properties: dict[str, dict], description: str = "") -> dict:
    schema = {"title": title, "type": "object", "properties": properties, "required": list(properties)}
    if description:
        schema["description"] = description
    return schema


def time_schema() -> dict:
    return {"type": "object", "title": "time", "required": ["sec", "nsec"], "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1}}}


def _vector3(title: str = "foxglove.Vector3") -> dict:
    return object_schema(title, {"x": _number(), "y": _number(), "z": _number()})


def _quaternion() -> dict:
    return object_schema("foxglove.Quaternion", {"x": _number(), "y": _number(), "z": _number(), "w": _number()})


def pose_schema() -> dict:
    return object_schema("foxglove.Pose", {"position": _vector3(), "orientation": _quaternion()})


def _color() -> dict:
    return object_schema("foxglove.Color", {"r": _number(), "g": _number(), "b": _number(), "a": _number()})


def array_schema(items: dict) -> dict:
    return {"type": "array", "items": items}


def _pose_in_frame_schema() -> dict:
    return object_schema(POSE_IN_FRAME, {"timestamp": time_schema(), "frame_id": {"type": "string"},
                                         "pose": pose_schema()},
                         "A timestamped pose for an object or reference frame in 3D space")


def _frame_transforms_schema() -> dict:
    transform = object_schema("foxglove.FrameTransform", {
        "timestamp": time_schema(), "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _vector3(), "rotation": _quaternion()})
    return object_schema(FRAME_TRANSFORMS, {"transforms": array_schema(transform)},
                         "An array of FrameTransform messages")


def _scene_update_schema() -> dict:
    """SceneUpdate with the primitives ripcli draws spelled out; the others are declared as arrays."""
    sized = {"pose": pose_schema(), "size": _vector3(), "color": _color()}
    text = object_schema("foxglove.TextPrimitive", {
        "pose": pose_schema(), "billboard": {"type": "boolean"}, "font_size": _number(),
        "scale_invariant": {"type": "boolean"}, "color": _color(), "text": {"type": "string"}})
    entity = object_schema("foxglove.SceneEntity", {
        "timestamp": time_schema(), "frame_id": {"type": "string"}, "id": {"type": "string"},
        "lifetime": {"type": "object", "title": "duration", "required": ["sec", "nsec"], "properties": {
            "sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0, "maximum": NS_PER_S - 1}}},
        "frame_locked": {"type": "boolean"},
        "metadata": array_schema(object_schema("foxglove.KeyValuePair", {"key": {"type": "string"},
                                                                          "value": {"type": "string"}})),
        "arrows": {"type": "array"},
        "cubes": array_schema(object_schema("foxglove.CubePrimitive", sized)),
        "spheres": array_schema(object_schema("foxglove.SpherePrimitive", sized)),
        "cylinders": {"type": "array"}, "lines": {"type": "array"}, "triangles": {"type": "array"},
        "texts": array_schema(text), "models": {"type": "array"}})
    deletion = {"title": "foxglove.SceneEntityDeletion", "type": "object",
                "required": ["timestamp", "type", "id"],
                "properties": {"timestamp": time_schema(), "type": {"type": "integer", "enum": [0, 1]},
                               "id": {"type": "string"}}}
    return object_schema(SCENE_UPDATE, {"deletions": array_schema(deletion), "entities": array_schema(entity)},
                         "An update to the entities displayed in a 3D scene")


SCHEMAS: Mapping[str, dict] = MappingProxyType({
    POSE_IN_FRAME: _pose_in_frame_schema(),
    FRAME_TRANSFORMS: _frame_transforms_schema(),
    SCENE_UPDATE: _scene_update_schema(),
})
