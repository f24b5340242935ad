"""Section 2.1.3: normalisation is invertible, puts the end at (1, 0[, 0]); segmentation cuts at RIPs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from ripcli.characterise.segmentation import resample_piece, segment_bounds, segment_demonstrations, segment_samples
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import rotation_onto_x
from ripcli.core.normalisation import FULL, TRANSLATE, normalisation_between

coordinate = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)


def points(d: int) -> st.SearchStrategy[np.ndarray]:
    return arrays(np.float64, (d,), elements=coordinate)


@given(st.sampled_from([2, 3]).flatmap(lambda d: st.tuples(points(d), points(d), arrays(
    np.float64, (5, d), elements=coordinate))))
def test_normalise_then_denormalise_is_identity(case: tuple[np.ndarray, np.ndarray, np.ndarray]) -> None:
    start, end, cloud = case
    norm = normalisation_between(start, end)
    np.testing.assert_allclose(norm.invert(norm.apply(cloud)), cloud, atol=1e-9)


@given(st.sampled_from([2, 3]).flatmap(lambda d: st.tuples(points(d), points(d))))
def test_normalised_end_is_unit_x(case: tuple[np.ndarray, np.ndarray]) -> None:
    start, end = case
    norm = normalisation_between(start, end)
    mapped = norm.apply(np.vstack([start, end]))
    np.testing.assert_allclose(mapped[0], 0.0, atol=1e-12)
    if norm.kind == FULL:
        expected = np.zeros(len(start))
        expected[0] = 1.0
        np.testing.assert_allclose(mapped[1], expected, atol=1e-9)
    else:
        assert np.linalg.norm(end - start) < 0.005


@given(points(3).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_rotation_is_proper_and_keeps_vertical_in_xz_plane(direction: np.ndarray) -> None:
    rotation = rotation_onto_x(direction)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rotation) == pytest.approx(1.0)
    np.testing.assert_allclose(rotation @ direction, [np.linalg.norm(direction), 0, 0], atol=1e-9)
    up = rotation @ np.array([0.0, 0.0, 1.0])
    horizontal = np.linalg.norm(direction[:2]) > 1e-9 * np.linalg.norm(direction)
    if horizontal:
        assert abs(up[1]) < 1e-9 and up[2] >= -1e-12  # world vertical stays in the x-z plane, pointing up


def test_only_x_is_scaled() -> None:
    norm = normalisation_between(np.zeros(3), np.array([0.2, 0.0, 0.0]))
    mapped = norm.apply(np.array([[0.1, 0.03, 0.05]]))
    np.testing.assert_allclose(mapped, [[0.5, 0.03, 0.05]])  # lateral offsets stay in metres


def test_coincident_anchors_translate_only() -> None:
    norm = normalisation_between(np.array([1.0, 2.0]), np.array([1.0, 2.001]))
    assert norm.kind == TRANSLATE
    np.testing.assert_allclose(norm.apply(np.array([[1.5, 2.5]])), [[0.5, 0.5]])


def _demo(times: np.ndarray, positions: np.ndarray) -> Demonstration:
    return Demonstration(times=times, positions=positions, fiducials={"start": FiducialTrack.fixed(positions[0])})


def _line(n: int, length: float = 0.1) -> Demonstration:
    t = np.linspace(0.0, 1.0, n)
    return _demo(t, np.column_stack([t * length, np.zeros(n)]))


def test_segment_bounds_drop_empty_ends() -> None:
    demos = [_line(10), _line(12)]
    # a RIP at sample 0 in every demonstration (the start) leaves no first segment
    assert segment_bounds(demos, np.array([[0, 0], [4, 6]])) == [(0, 1), (1, None)]
    # a RIP at the last sample leaves no last segment
    assert segment_bounds(demos, np.array([[3, 5], [9, 11]])) == [(None, 0), (0, 1)]


def test_segments_cut_at_rips_and_are_normalised() -> None:
    t = np.linspace(0.0, 1.0, 11)
    a = _demo(t, np.column_stack([t, np.sin(np.pi * t) * 0.1]))
    b = _demo(t * 1.2, np.column_stack([2.0 * t + 1.0, np.sin(np.pi * t) * 0.2 + 1.0]))
    rip_indices = np.array([[0, 0], [10, 10]])
    (segment,) = segment_demonstrations([a, b], rip_indices)
    assert (segment.start_rip, segment.end_rip, segment.kind) == (0, 1, FULL)
    for piece in segment.pieces:
        np.testing.assert_allclose(piece.positions[0], [0, 0], atol=1e-12)
        np.testing.assert_allclose(piece.positions[-1], [1, 0], atol=1e-12)
        assert piece.times[0] == 0.0
    np.testing.assert_allclose(segment.durations, [1.0, 1.2])
    np.testing.assert_allclose(segment.pieces[1].positions[5], [0.5, 0.2], atol=1e-12)


def test_last_segment_has_one_anchor_and_translates() -> None:
    t = np.linspace(0.0, 1.0, 11)
    a = _demo(t, np.column_stack([t, t ** 2]))
    b = _demo(t, np.column_stack([t + 3.0, t ** 2 - 1.0]))
    segments = segment_demonstrations([a, b], np.array([[4, 6]]))
    assert [(s.start_rip, s.end_rip, s.kind) for s in segments] == [(None, 0, TRANSLATE), (0, None, TRANSLATE)]
    first, last = segments
    np.testing.assert_allclose(first.pieces[0].positions[-1], [0, 0], atol=1e-12)  # anchored at its end RIP
    np.testing.assert_allclose(last.pieces[1].positions[0], [0, 0], atol=1e-12)
    np.testing.assert_allclose(last.pieces[1].times, t[6:] - t[6])


def test_resampled_samples_are_uniform_in_time() -> None:
    t = np.array([0.0, 0.1, 0.5, 1.0])
    a = _demo(t, np.column_stack([t, 2 * t]))
    (segment,) = segment_demonstrations([a, a], np.array([[0, 0]]))
    rows = resample_piece(segment.pieces[0], 5)
    np.testing.assert_allclose(rows[:, 0], [0, 0.25, 0.5, 0.75, 1.0])
    assert segment_samples(segment, 5).shape == (10, 3)


@given(st.floats(1e-12, 1e-3), st.floats(0.0, 2 * np.pi))
def test_rotation_stays_orthonormal_near_vertical(tilt: float, azimuth: float) -> None:
    direction = np.array([tilt * np.cos(azimuth), tilt * np.sin(azimuth), 1.0])
    rotation = rotation_onto_x(direction)
    np.testing.assert_allclose(rotation @ rotation.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(rotation @ direction, [np.linalg.norm(direction), 0, 0], atol=1e-12)


def test_an_end_segment_any_demonstration_lacks_is_dropped() -> None:
    demos = [_line(10), _line(10), _line(10)]
    # one of three demonstrations ends at the last RIP: the behaviour ends there (was kept by majority)
    assert segment_bounds(demos, np.array([[0, 0, 0], [9, 6, 5]])) == [(0, 1)]
    # every demonstration moves on for more than 2 steps and more than 5 mm: the segment is real
    assert segment_bounds(demos, np.array([[0, 0, 0], [6, 6, 5]])) == [(0, 1), (1, None)]


def test_a_dwell_before_the_first_rip_is_no_segment() -> None:
    # 4 samples within 0.1 mm of the first RIP (a start dwell, as in fixtures/line-drawing) and then a move
    t = np.linspace(0.0, 1.0, 50)
    x = np.where(np.arange(50) < 5, 1e-5 * np.arange(50), 0.002 * np.arange(50))
    demos = [_demo(t, np.column_stack([x + shift, np.zeros(50)])) for shift in (0.0, 1e-4, 2e-4)]
    assert segment_bounds(demos, np.array([[4, 3, 4], [40, 40, 40]])) == [(0, 1), (1, None)]


def test_with_two_demonstrations_a_one_sample_piece_adds_no_segment() -> None:
    demos = [_line(10), _line(10)]
    assert segment_bounds(demos, np.array([[1, 5], [9, 9]])) == [(0, 1)]
