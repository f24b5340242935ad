"""The CDR codec against byte layouts written out by hand, plus round trips and malformed input."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli import cdr

STAMP = 1_700_000_123 * 1_000_000_000 + 456_789


def hand_pose_stamped(order: str, ident: bytes, align8: bool) -> bytes:
    """PoseStamped laid out by hand: header, then 7 float64 at the next 8- (or 4-) aligned offset."""
    body = struct.pack(order + "iI", 1_700_000_123, 456_789) + struct.pack(order + "I", 6) + b"world\x00"
    # body is 18 bytes from the end of the encapsulation header; doubles start at 24 (XCDR1) or 20 (XCDR2)
    body += b"\x00" * (6 if align8 else 2)
    body += struct.pack(order + "7d", 0.1, -0.2, 0.3, 0.0, 0.0, 0.0, 1.0)
    return ident + b"\x00\x00" + body


@pytest.mark.parametrize(("little", "xcdr2", "order", "ident"), [
    (True, False, "<", b"\x00\x01"), (False, False, ">", b"\x00\x00"),
    (True, True, "<", b"\x00\x07"), (False, True, ">", b"\x00\x06")])
def test_pose_stamped_matches_hand_layout(little: bool, xcdr2: bool, order: str, ident: bytes) -> None:
    expected = hand_pose_stamped(order, ident, align8=not xcdr2)
    encoded = cdr.encode_pose_stamped(STAMP, "world", (0.1, -0.2, 0.3), little_endian=little, xcdr2=xcdr2)
    assert encoded == expected
    decoded = cdr.decode_pose_stamped(expected)
    assert decoded == cdr.Stamped(STAMP, "world", (0.1, -0.2, 0.3))


def test_point_stamped_layout_and_decode() -> None:
    raw = (b"\x00\x01\x00\x00" + struct.pack("<iI", 5, 7) + struct.pack("<I", 1) + b"\x00"
           + b"\x00" * 3 + struct.pack("<3d", 1.0, 2.0, 3.0))  # 13 bytes of header body -> pad to 16
    assert cdr.encode_point_stamped(5 * 10**9 + 7, "", (1.0, 2.0, 3.0)) == raw
    assert cdr.decode_point_stamped(raw) == cdr.Stamped(5 * 10**9 + 7, "", (1.0, 2.0, 3.0))


def test_empty_string_without_nul_is_accepted() -> None:
    raw = b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0) + struct.pack("<I", 0) + b"\x00" * 4 + struct.pack(
        "<3d", 1.0, 2.0, 3.0)
    assert cdr.decode_point_stamped(raw).frame_id == ""


def test_tf_message_round_trip_keeps_order() -> None:
    transforms = [cdr.Transform(STAMP, "world", "object/cup", (0.1, 0.2, 0.0), (0.0, 0.0, 0.0, 1.0)),
                  cdr.Transform(STAMP + 1, "world", "object/paper_sheet", (-1.0, 2.5, 3.0),
                                (0.5, 0.5, 0.5, 0.5))]
    for little in (True, False):
        raw = cdr.encode_tf_message(transforms, little_endian=little)
        assert cdr.decode_tf_message(raw) == transforms
    assert cdr.decode_tf_message(cdr.encode_tf_message([])) == []


@pytest.mark.parametrize(("raw", "message"), [
    (b"\x00\x01", "shorter than the CDR header"),
    (b"\x00\x03\x00\x00" + b"\x00" * 80, "PL_CDR_LE"),
    (b"\x00\x0b\x00\x00" + b"\x00" * 80, "D_CDR2_LE"),
    (b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0) + struct.pack("<I", 6) + b"world", "past the end"),
    (b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 0) + struct.pack("<I", 2) + b"ab" + b"\x00" * 56,
     "not NUL-terminated"),
    (b"\x00\x01\x00\x00" + struct.pack("<iI", 0, 2_000_000_000) + struct.pack("<I", 1) + b"\x00" * 61,
     "nanosec"),
])
def test_malformed_messages_raise_cdr_error(raw: bytes, message: str) -> None:
    with pytest.raises(cdr.CdrError, match=message):
        cdr.decode_pose_stamped(raw)


def test_truncated_doubles_and_huge_tf_count() -> None:
    full = cdr.encode_pose_stamped(STAMP, "world", (1.0, 2.0, 3.0))
    with pytest.raises(cdr.CdrError, match="while reading"):
        cdr.decode_pose_stamped(full[:-8])
    with pytest.raises(cdr.CdrError, match="claims"):
        cdr.decode_tf_message(b"\x00\x01\x00\x00" + struct.pack("<I", 10**6))


finite = st.floats(allow_nan=False, allow_infinity=False)


@given(stamp=st.integers(0, 2**31 * 10**9 - 1), frame=st.text(max_size=20).filter(lambda s: "\x00" not in s),
       xyz=st.tuples(finite, finite, finite), little=st.booleans(), xcdr2=st.booleans())
def test_pose_stamped_round_trip(stamp: int, frame: str, xyz: tuple, little: bool, xcdr2: bool) -> None:
    raw = cdr.encode_pose_stamped(stamp, frame, xyz, little_endian=little, xcdr2=xcdr2)
    decoded = cdr.decode_pose_stamped(raw)
    assert decoded.stamp_ns == stamp and decoded.frame_id == frame
    assert struct.pack("<3d", *decoded.position) == struct.pack("<3d", *xyz)  # bit-exact, -0.0 included


def test_message_definitions_name_the_real_fields() -> None:
    pose = cdr.MESSAGE_DEFINITIONS[cdr.POSE_STAMPED]
    assert pose.startswith("std_msgs/Header header\nPose pose\n")
    for line in ("MSG: std_msgs/Header", "MSG: builtin_interfaces/Time", "int32 sec", "uint32 nanosec",
                 "string frame_id", "MSG: geometry_msgs/Pose", "Point position", "Quaternion orientation"):
        assert line in pose
    tf = cdr.MESSAGE_DEFINITIONS[cdr.TF_MESSAGE]
    assert tf.startswith("geometry_msgs/TransformStamped[] transforms\n")
    assert "string child_frame_id" in tf and "Vector3 translation" in tf
    assert "=" * 80 + "\nMSG: geometry_msgs/Point\n" in cdr.MESSAGE_DEFINITIONS[cdr.POINT_STAMPED]
