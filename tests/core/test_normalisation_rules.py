"""ripcli.core.normalisation against closed forms written here (section 2.1.3): the map's validation,
its scale, the FULL / TRANSLATE choice at MIN_SEGMENT_LENGTH, and the object-frame composition --
the rules mutation testing found unguarded by the segmentation tests (bench/mutation.py)."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli.core.normalisation import (
    FULL,
    MIN_SEGMENT_LENGTH,
    TRANSLATE,
    Normalisation,
    normalisation_between,
    piece_in_object_frame,
    piece_normalisation,
)


def rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_the_map_is_d_r_p_minus_origin_and_its_inverse():
    rotation = rotation_z(0.3)
    norm = Normalisation(np.array([1.0, 2.0, 3.0]), rotation, 0.25, FULL)
    points = np.array([[1.5, 2.5, 3.5], [0.0, 0.0, 0.0]])
    expected = ((points - [1.0, 2.0, 3.0]) @ rotation.T) * np.array([4.0, 1.0, 1.0])
    np.testing.assert_allclose(norm.apply(points), expected, rtol=1e-15)
    np.testing.assert_allclose(norm.invert(expected), points, rtol=1e-14, atol=1e-15)
    assert norm.origin.flags.writeable is False and norm.rotation.flags.writeable is False


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"kind": "shear"}, "normalisation kind must be 'full' or 'translate', got 'shear'."),
    ({"length": 0.0}, "normalisation length must be positive, got 0.0."),
    ({"length": -1.0}, "normalisation length must be positive, got -1.0."),
    ({"length": float("nan")}, "normalisation length must be positive, got nan."),
    ({"origin": np.zeros((1, 3))}, "`origin` must have 1 dimension(s), got shape (1, 3)."),
    ({"rotation": np.zeros(3)}, "`rotation` must have 2 dimension(s), got shape (3,)."),
])
def test_a_bad_map_is_refused_by_name(kwargs, message):
    args = {"origin": np.zeros(3), "rotation": np.eye(3), "length": 1.0, "kind": TRANSLATE, **kwargs}
    with pytest.raises(ValueError) as caught:
        Normalisation(**args)
    assert str(caught.value) == message


def test_full_above_the_least_length_translate_below_it():
    start = np.array([0.1, 0.2, 0.0])
    for length, kind in ((MIN_SEGMENT_LENGTH * 1.001, FULL), (MIN_SEGMENT_LENGTH, FULL),
                         (MIN_SEGMENT_LENGTH * 0.999, TRANSLATE)):
        end = start + np.array([0.0, length, 0.0])
        norm = normalisation_between(start, end)
        assert norm.kind == kind
        np.testing.assert_array_equal(norm.origin, start)
        if kind == FULL:
            assert norm.length == pytest.approx(length, rel=1e-12)
            np.testing.assert_allclose(norm.apply(end[None]), [[1.0, 0.0, 0.0]], atol=1e-12)
        else:
            assert norm.length == 1.0
            np.testing.assert_array_equal(norm.rotation, np.eye(3))
    assert normalisation_between(start, start + [0.0, 0.004, 0.0], min_length=0.003).kind == FULL


def test_one_anchor_translates_to_it():
    anchor = np.array([0.3, -0.1, 0.2])
    for start, end in ((anchor, None), (None, anchor)):
        norm = normalisation_between(start, end)
        assert (norm.kind, norm.length) == (TRANSLATE, 1.0)
        np.testing.assert_array_equal(norm.origin, anchor)
        np.testing.assert_array_equal(norm.rotation, np.eye(3))
    with pytest.raises(ValueError, match="at least one anchor"):
        normalisation_between(None, None)


def test_a_translate_segment_shifts_to_its_start_or_its_end():
    start, end = np.array([0.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.0])
    norm = piece_normalisation(TRANSLATE, start, end)
    assert norm.kind == TRANSLATE
    np.testing.assert_array_equal(norm.origin, start)
    np.testing.assert_array_equal(piece_normalisation(FULL, None, end).origin, end)
    np.testing.assert_array_equal(piece_normalisation(FULL, start, None).origin, start)
    full = piece_normalisation(FULL, start, end)
    assert full.kind == FULL and full.length == pytest.approx(0.1)


def test_the_roll_reference_turns_the_full_frame():
    start, end = np.zeros(3), np.array([0.1, 0.0, 0.0])
    up = piece_normalisation(FULL, start, end)
    sideways = piece_normalisation(FULL, start, end, reference=np.array([0.0, 1.0, 0.0]))
    # x is the chord either way; the new z follows the reference's part perpendicular to it
    np.testing.assert_allclose(up.rotation[0], [1.0, 0.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(up.rotation[2], [0.0, 0.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(sideways.rotation[2], [0.0, 1.0, 0.0], atol=1e-15)


def test_in_an_objects_frame_the_piece_turns_with_the_object():
    start, end = np.array([0.0, 0.0, 0.0]), np.array([0.05, 0.05, 0.0])
    points = np.array([[0.02, 0.03, 0.01], [0.05, 0.05, 0.0]])
    for kind in (FULL, TRANSLATE):
        flat = piece_normalisation(kind, start, end)
        for angle in (0.0, 0.7, -2.0):
            turn = rotation_z(angle)
            framed = piece_in_object_frame(kind, turn @ start, turn @ end, turn)
            # the same piece, carried by the object: the same normalised points
            np.testing.assert_allclose(framed.apply(points @ turn.T), flat.apply(points), atol=1e-12)
            assert framed.kind == kind
