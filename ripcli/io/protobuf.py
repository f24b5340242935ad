"""Foxglove protobuf messages (as the Foxglove SDK logs them) through ``mcap-protobuf-support``.

Boundary helper (extra ``ripcli[foxglove]``): payload bytes + the channel's schema (a protobuf
FileDescriptorSet, as MCAP carries it) -> plain values. Reads ``foxglove.PoseInFrame`` (the pose;
``PosesInFrame`` of one pose a message too) and ``foxglove.FrameTransforms`` (fiducials on /tf,
/tf_static); the message classes come from the schema in the file, so no generated code is needed
and any version of the schemas reads.
"""

from __future__ import annotations

from typing import Any

from ripcli.core.units import NS_PER_S, fits_int64_ns
from ripcli.errors import first_line

INSTALL = "pip install 'ripcli[foxglove]'"


class ProtobufError(ValueError):
    """A payload or schema that does not decode (the caller names the file and message)."""


class SeveralPoses(ProtobufError):
    """A foxglove.PosesInFrame holding other than one pose (args[0]: how many)."""


class MissingProtobuf(ImportError):
    """mcap-protobuf-support is not installed; the message names the install command."""


class Decoder:
    """Decodes protobuf payloads with the classes built from each schema (once per schema id)."""

    def __init__(self) -> None:
        try:
            from mcap_protobuf.decoder import DecoderFactory
        except ImportError as exc:
            raise MissingProtobuf(f"reading Foxglove protobuf logs needs mcap-protobuf-support: {INSTALL}") \
                from exc
        self._factory = DecoderFactory()
        self._decoders: dict[int, Any] = {}

    def message(self, schema: Any, payload: bytes | memoryview) -> Any:
        decode = self._decoders.get(schema.id)
        if decode is None:
            try:
                decode = self._factory.decoder_for("protobuf", schema)
            except Exception as exc:  # noqa: BLE001 - a damaged descriptor set raises assorted errors
                raise ProtobufError(f"schema {schema.name} is not a protobuf descriptor set ({first_line(exc)})") \
                    from exc
            if decode is None:
                raise ProtobufError(f"schema {schema.name} is not a protobuf schema ({schema.encoding})")
            self._decoders[schema.id] = decode
        try:
            return decode(bytes(payload))
        except Exception as exc:  # noqa: BLE001 - DecodeError and friends
            raise ProtobufError(first_line(exc)) from exc

    def pose(self, schema: Any, payload: bytes | memoryview) -> tuple[int, str, tuple, tuple]:
        """foxglove.PoseInFrame (or a PosesInFrame of one pose) -> (timestamp ns, frame_id, position xyz,
        orientation xyzw)."""
        message = self.message(schema, payload)
        try:
            if schema.name == "foxglove.PosesInFrame":
                if len(message.poses) != 1:
                    raise SeveralPoses(len(message.poses))
                pose = message.poses[0]
            else:
                pose = message.pose
            return (_stamp_ns(message.timestamp), str(message.frame_id), _xyz(pose.position),
                    _xyzw(pose.orientation))
        except AttributeError as exc:
            raise ProtobufError(f"fields do not match foxglove.PoseInFrame ({first_line(exc)})") from exc

    def transforms(self, schema: Any, payload: bytes | memoryview) -> list[tuple[int, str, str, tuple, tuple]]:
        """foxglove.FrameTransforms -> (timestamp ns, parent, child, translation, rotation) each."""
        message = self.message(schema, payload)
        try:
            return [(_stamp_ns(t.timestamp), str(t.parent_frame_id), str(t.child_frame_id), _xyz(t.translation),
                     _xyzw(t.rotation)) for t in message.transforms]
        except AttributeError as exc:
            raise ProtobufError(f"fields do not match foxglove.FrameTransforms ({first_line(exc)})") from exc


def _stamp_ns(timestamp: Any) -> int:
    seconds, nanos = int(timestamp.seconds), int(timestamp.nanos)
    if not fits_int64_ns(seconds, nanos):
        raise ProtobufError(f"timestamp {seconds} s {nanos} ns is outside 0 .. 2^63 ns")
    return seconds * NS_PER_S + nanos


def _xyz(v: Any) -> tuple[float, float, float]:
    return (float(v.x), float(v.y), float(v.z))


def _xyzw(q: Any) -> tuple[float, float, float, float]:
    return (float(q.x), float(q.y), float(q.z), float(q.w))
