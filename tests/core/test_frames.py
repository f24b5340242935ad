"""The segment frame's roll rule (ripcli.core.frames, section 2.1.3): continuous, the same for every
demonstration of a segment and at reproduction, and the same bits one direction at a time or many at once."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ripcli.characterise.segmentation import segment_demonstrations
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import roll_reference, rotation_onto_x, rotations_onto_x


def _direction(polar: float, azimuth: float) -> np.ndarray:
    return np.array([math.sin(polar) * math.cos(azimuth), math.sin(polar) * math.sin(azimuth), math.cos(polar)])


def _angle_between_frames(a: np.ndarray, b: np.ndarray) -> float:
    """Degrees of the rotation carrying frame a onto frame b."""
    cosine = (np.trace(a @ b.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, cosine))))


def _nearby(direction: np.ndarray, degrees: float, turn: float) -> np.ndarray:
    """A unit direction ``degrees`` away from ``direction``, turned by ``turn`` about it."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(direction[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u)
    w = np.cross(direction, u)
    offset = math.cos(turn) * u + math.sin(turn) * w
    return math.cos(math.radians(degrees)) * direction + math.sin(math.radians(degrees)) * offset


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, math.pi), st.floats(0.0, 2 * math.pi), st.floats(0.0, 2 * math.pi),
       st.floats(0.9, 1.1))
def test_chords_a_degree_apart_get_frames_within_a_few_degrees(polar: float, azimuth: float, turn: float,
                                                              stretch: float) -> None:
    first = _direction(polar, azimuth)
    second = _nearby(first, 1.0, turn) * stretch
    reference = roll_reference(np.vstack([first, second]))
    a, b = rotation_onto_x(first, reference), rotation_onto_x(second, reference)
    for rotation, direction in ((a, first), (b, second)):
        np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(rotation @ direction, [np.linalg.norm(direction), 0, 0], atol=1e-12)
    assert _angle_between_frames(a, b) <= 4.5


@settings(max_examples=300, deadline=None)
@given(st.floats(0.0, math.radians(1.0)), st.floats(0.0, 2 * math.pi), st.floats(0.0, 2 * math.pi),
       st.sampled_from([1.0, -1.0]))
def test_near_vertical_chords_a_degree_apart_get_frames_within_a_few_degrees(tilt: float, azimuth: float,
                                                                             turn: float, sign: float) -> None:
    # within 1 degree of vertical, up or down: world up's perpendicular part flipped by 180 degrees here
    first = _direction(tilt, azimuth) * np.array([1.0, 1.0, sign])
    second = _nearby(first, 1.0, turn)
    reference = roll_reference(np.vstack([first, second]))
    assert _angle_between_frames(rotation_onto_x(first, reference), rotation_onto_x(second, reference)) <= 3.0


def test_world_up_keeps_the_rule_of_format_1_0() -> None:
    # no reference: up in the x-z plane, +y when vertical (what a 1.0 model file means)
    np.testing.assert_allclose(rotation_onto_x(np.array([1.0, 0.0, 0.0])), np.eye(3))
    np.testing.assert_allclose(rotation_onto_x(np.array([0.0, 0.0, 1.0]))[2], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(roll_reference(np.array([[1.0, 0.2, 0.3]])), [0.0, 0.0, 1.0])
    np.testing.assert_allclose(roll_reference(np.array([[0.01, 0.0, -1.0]])), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(roll_reference(np.array([[0.3, 0.0, -1.0]])), [0.0, 0.0, 1.0])  # 17 degrees


def _vertical_demo(tilt: np.ndarray) -> Demonstration:
    # a dip: straight down 80 mm with a 3 mm sideways bow, its chord ``tilt`` off vertical
    t = np.linspace(0.0, 1.0, 101)
    s = 0.5 - 0.5 * np.cos(np.pi * t)
    positions = np.column_stack([tilt[0] * s + 0.003 * np.sin(np.pi * s), tilt[1] * s, -0.08 * s])
    return Demonstration(times=t, positions=positions, fiducials={"start": FiducialTrack.fixed(positions[0])})


def test_near_vertical_demonstrations_share_their_lateral_frame() -> None:
    # chords 0.3-1.0 degrees from vertical in different azimuths (the line drawing's dips): on the old
    # roll rule their lateral frames differed by up to 180 degrees and the bow landed in random axes
    tilts = [0.08 * math.tan(math.radians(a)) * np.array([math.cos(b), math.sin(b)])
             for a, b in ((0.3, 0.0), (1.0, 2.0), (0.6, 4.0))]
    (segment,) = segment_demonstrations([_vertical_demo(t) for t in tilts], np.array([[0, 0, 0], [100, 100, 100]]))
    rotations = [piece.normalisation.rotation for piece in segment.pieces]
    assert max(_angle_between_frames(rotations[0], r) for r in rotations[1:]) <= 3.0
    bows = np.array([piece.positions[50, 1:] for piece in segment.pieces])  # the bow, in lateral (y, z)
    np.testing.assert_allclose(bows, np.tile(bows[0], (3, 1)), atol=2e-4)


directions = arrays(np.float64, 3, elements=st.floats(-10, 10, allow_nan=False)).filter(
    lambda v: np.linalg.norm(v) > 1e-3)


@given(st.lists(st.tuples(directions, st.sampled_from([None, "x", "z", "own"])), min_size=1, max_size=6))
def test_rotations_onto_x_at_once_are_rotation_onto_x_row_for_row_bit_for_bit(cases) -> None:
    # recognition's pieces are rotated many at once (ripcli.recognise.fast.full_piece_maps); the
    # reference parallel to the direction (or up parallel to it) takes the next candidate, as one at a time
    v = np.array([d for d, _ in cases])
    v[[r == "z" for _, r in cases]] = [0.0, 0.0, 2.0]
    references = np.array([{None: [0.0, 0.0, 1.0], "x": v[k].tolist(), "z": [0.0, 0.0, 1.0],
                            "own": [0.3, -0.2, 0.9]}[r] for k, (_, r) in enumerate(cases)])
    got = rotations_onto_x(v, references)
    assert got.shape == (len(v), 3, 3)
    for k in range(len(v)):
        assert np.array_equal(got[k], rotation_onto_x(v[k], references[k]))
    for k, rotation in enumerate(rotations_onto_x(v)):  # no references: world up, as rotation_onto_x's default
        assert np.array_equal(rotation, rotation_onto_x(v[k]))
    for k, rotation in enumerate(rotations_onto_x(v[:, :2][np.linalg.norm(v[:, :2], axis=1) > 0])):  # 2-D
        assert np.array_equal(rotation, rotation_onto_x(v[:, :2][np.linalg.norm(v[:, :2], axis=1) > 0][k]))


def test_rotations_onto_x_refuse_a_zero_direction_as_rotation_onto_x() -> None:
    with pytest.raises(ValueError, match="zero-length"):
        rotations_onto_x(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    assert rotations_onto_x(np.zeros((0, 3))).shape == (0, 3, 3)


@given(arrays(np.float64, (2, 3), elements=st.floats(-1e3, 1e3, allow_nan=False)))
def test_the_frames_cross_product_is_numpys_bit_for_bit(pair: np.ndarray) -> None:
    from ripcli.core.frames import _cross

    assert np.array_equal(_cross(pair[0], pair[1]), np.cross(pair[0], pair[1]))
