"""Segmentation (section 2.1.3) at its edges: which boundary pieces are movements, the segment's kind,
the 3-D roll reference and the object frame, resampling. Expected values are worked by hand: a piece
of straight-line samples has known reach, chord and normalised coordinates."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli.characterise.segmentation import (
    MIN_PIECE_STEPS,
    resample_piece,
    segment_bounds,
    segment_demonstrations,
    segment_kind,
    segment_samples,
)
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.normalisation import FULL, MIN_SEGMENT_LENGTH, TRANSLATE, Subtrajectory, normalisation_between


def demo(positions: np.ndarray, fiducials: dict | None = None) -> Demonstration:
    positions = np.asarray(positions, dtype=float)
    return Demonstration(np.arange(len(positions), dtype=float), positions,
                         fiducials or {"cup": FiducialTrack.fixed(np.zeros(positions.shape[1]))})


def along_x(steps: list[float]) -> Demonstration:
    """2-D samples at x = cumulative sum of ``steps`` (starting at 0), y = 0."""
    x = np.concatenate([[0.0], np.cumsum(steps)])
    return demo(np.column_stack([x, np.zeros_like(x)]))


def test_the_constants_the_rules_are_stated_in() -> None:
    assert MIN_PIECE_STEPS == 2 and MIN_SEGMENT_LENGTH == 0.005


def test_no_rips_is_one_segment_of_the_whole_trace() -> None:
    demos = [along_x([0.01] * 9), along_x([0.01] * 5)]
    assert segment_bounds(demos, np.zeros((0, 2))) == [(None, None)]
    assert segment_bounds(demos, []) == [(None, None)]


def test_a_boundary_piece_needs_more_than_two_steps() -> None:
    big = [0.01] * 12
    # the first RIP at sample 2 (two steps in) in one demonstration: no first segment; at 3 in both: one
    assert segment_bounds([along_x(big), along_x(big)], np.array([[2, 5], [8, 8]]))[0] == (0, 1)
    assert segment_bounds([along_x(big), along_x(big)], np.array([[3, 5], [8, 8]]))[0] == (None, 0)
    assert segment_bounds([along_x(big), along_x(big)], np.array([[5, 2], [8, 8]]))[0] == (0, 1)
    # the last RIP two steps before the end (12 steps: sample 10) in one demonstration: no last segment
    assert segment_bounds([along_x(big), along_x(big)], np.array([[5, 5], [10, 9]]))[-1] == (0, 1)
    assert segment_bounds([along_x(big), along_x(big)], np.array([[5, 5], [9, 9]]))[-1] == (1, None)
    assert segment_bounds([along_x(big), along_x(big)], np.array([[5, 5], [9, 10]]))[-1] == (0, 1)


def test_a_boundary_piece_must_leave_its_rip_by_the_minimum_length() -> None:
    # from the RIP at sample 0 the piece reaches exactly 5 mm (kept) or 4.9 mm (not)
    reach = along_x([0.0025, 0.0025, 0.0, 0.0, 0.0])           # x: 0, 2.5, 5, 5, 5, 5 mm
    short = along_x([0.0025, 0.0024, 0.0, 0.0, 0.0])
    assert segment_bounds([reach, reach], np.array([[0, 0]])) == [(0, None)]
    assert segment_bounds([reach, short], np.array([[0, 0]])) == []
    assert segment_bounds([short, reach], np.array([[0, 0]])) == []
    # and before the first RIP, measured from the RIP (the last sample of the piece), not from the start
    back = along_x([0.0, 0.0, 0.0, 0.006, 0.0])               # x: 0, 0, 0, 0, 6, 6 mm; the RIP at sample 5
    assert segment_bounds([back, back], np.array([[5, 5]])) == [(None, 0)]
    still = along_x([0.006, 0.0, 0.0, 0.0, 0.0])              # x: 0, 6, 6, 6, 6, 6; RIP at sample 5: reach 6 mm
    assert segment_bounds([still, still], np.array([[5, 5]])) == [(None, 0)]
    near = along_x([0.0, 0.0, 0.0, 0.0, 0.001])               # reach 1 mm from the RIP at sample 5
    assert segment_bounds([near, near], np.array([[5, 5]])) == []


def test_segment_kind_is_full_only_with_both_rips_and_every_chord_long_enough() -> None:
    a, b = along_x([0.001] * 10), along_x([0.0005] * 10)      # x up to 10 mm and 5 mm
    assert segment_kind([a, b], [(0, 10), (0, 10)], 0, 1) == FULL          # 5 mm: on the bar
    assert segment_kind([a, b], [(0, 10), (0, 9)], 0, 1) == TRANSLATE      # 4.5 mm
    assert segment_kind([a, b], [(0, 9), (0, 10)], 0, 1) == FULL
    assert segment_kind([a, a], [(0, 10), (0, 10)], None, 1) == TRANSLATE
    assert segment_kind([a, a], [(0, 10), (0, 10)], 0, None) == TRANSLATE


def test_pieces_are_cut_per_demonstration_and_normalised_by_their_own_anchors() -> None:
    a = along_x([0.01] * 10)                     # x = 0 .. 0.1
    b = demo(np.column_stack([np.linspace(1.0, 1.0, 13), np.linspace(0.0, 0.24, 13)]))  # y = 0 .. 0.24
    segments = segment_demonstrations([a, b], np.array([[3, 3], [7, 9]]))
    assert [(s.start_rip, s.end_rip, s.kind) for s in segments] == [
        (None, 0, TRANSLATE), (0, 1, FULL), (1, None, TRANSLATE)]
    head, middle, tail = segments
    # the head is shifted to its end RIP; the tail to its start RIP; times from the piece's first sample
    np.testing.assert_allclose(head.pieces[0].positions[:, 0], np.arange(4) * 0.01 - 0.03, atol=1e-15)
    np.testing.assert_allclose(head.pieces[1].positions[:, 1], np.arange(4) * 0.02 - 0.06, atol=1e-15)
    np.testing.assert_allclose(head.pieces[1].positions[:, 0], 0.0, atol=1e-15)
    np.testing.assert_allclose(tail.pieces[0].positions[:, 0], np.arange(4) * 0.01, atol=1e-15)
    np.testing.assert_allclose(tail.pieces[1].times, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(tail.pieces[1].positions[:, 1], [0.0, 0.02, 0.04, 0.06], atol=1e-15)
    # the middle: each piece from its start (x = 0) to its end (x = 1), evenly spaced
    np.testing.assert_allclose(middle.pieces[0].positions, np.column_stack([np.linspace(0, 1, 5), np.zeros(5)]),
                               atol=1e-12)
    np.testing.assert_allclose(middle.pieces[1].positions, np.column_stack([np.linspace(0, 1, 7), np.zeros(7)]),
                               atol=1e-12)
    np.testing.assert_allclose(middle.durations, [4.0, 6.0])
    assert middle.reference is None                      # 2-D: no roll reference


def test_a_3d_full_segment_takes_world_up_or_x_as_its_roll_reference() -> None:
    s = np.linspace(0.0, 1.0, 11)[:, None]
    flat = demo(s * [0.1, 0.0, 0.0] + s * (1 - s) * [0.0, 0.0, 0.05])        # along x, arching up
    steep = demo(s * [0.0, 0.0, 0.1] + s * (1 - s) * [0.0, 0.05, 0.0])        # vertical, bowing in y
    (segment,) = segment_demonstrations([flat, flat], np.array([[0, 0], [10, 10]]))
    np.testing.assert_array_equal(segment.reference, [0.0, 0.0, 1.0])
    np.testing.assert_allclose(segment.pieces[0].positions[5], [0.5, 0.0, 0.25 * 0.05], atol=1e-12)  # x scaled only
    (segment,) = segment_demonstrations([steep, steep], np.array([[0, 0], [10, 10]]))
    np.testing.assert_array_equal(segment.reference, [1.0, 0.0, 0.0])
    (translate,) = [s for s in segment_demonstrations([flat, flat], np.array([[0, 0]])) if s.kind == TRANSLATE]
    assert translate.reference is None


def test_a_segment_between_rips_in_one_objects_frame_is_normalised_in_it() -> None:
    half = np.sqrt(0.5)
    turned = FiducialTrack(np.array([0.0]), np.zeros((1, 3)), np.array([[0.0, half, 0.0, half]]))  # 90 deg about y
    s = np.linspace(0.0, 1.0, 11)[:, None]
    # in the world along +y, bowing towards -x; in the box's frame (R e_x = -e_z) along +y, bowing towards -z
    positions = s * [0.0, 0.1, 0.0] + s * (1 - s) * [-0.04, 0.0, 0.0]
    one = demo(positions, {"box": turned})
    world, = segment_demonstrations([one, one], np.array([[0, 0], [10, 10]]))
    own, = segment_demonstrations([one, one], np.array([[0, 0], [10, 10]]), frames=["box", "box"])
    mixed, = segment_demonstrations([one, one], np.array([[0, 0], [10, 10]]), frames=["box", None])
    # the chord turned onto +x about up (world z or the box's z): a bow towards -x lands on +y, one
    # towards -z stays on -z; the lateral coordinates stay in m (0.25 x 0.04)
    np.testing.assert_allclose(world.pieces[0].positions[5], [0.5, 0.01, 0.0], atol=1e-12)
    np.testing.assert_allclose(own.pieces[0].positions[5], [0.5, 0.0, -0.01], atol=1e-12)
    np.testing.assert_allclose(mixed.pieces[0].positions, world.pieces[0].positions, atol=1e-12)
    np.testing.assert_array_equal(own.reference, [0.0, 0.0, 1.0])
    # in the box's axes the chord is (0, 0.1, 0): the reference is read in them (vertical there: +x)
    upright = demo(s * [0.1, 0.0, 0.0] + s * (1 - s) * [0.0, 0.0, 0.04], {"box": turned})  # world x = box +z
    own, = segment_demonstrations([upright, upright], np.array([[0, 0], [10, 10]]), frames=["box", "box"])
    np.testing.assert_array_equal(own.reference, [1.0, 0.0, 0.0])
    world, = segment_demonstrations([upright, upright], np.array([[0, 0], [10, 10]]))
    np.testing.assert_array_equal(world.reference, [0.0, 0.0, 1.0])


def test_resampling_interpolates_each_coordinate_on_a_uniform_grid() -> None:
    times = np.array([0.0, 1.0, 3.0])
    positions = np.array([[0.0, 10.0], [2.0, 8.0], [2.0, 0.0]])
    piece = Subtrajectory(times, positions, normalisation_between(np.zeros(2), None))
    rows = resample_piece(piece, 4)
    np.testing.assert_allclose(rows, [[0.0, 0.0, 10.0], [1.0, 2.0, 8.0], [2.0, 2.0, 4.0], [3.0, 2.0, 0.0]])
    single = Subtrajectory(np.array([0.0]), np.array([[1.0, 2.0]]), normalisation_between(np.zeros(2), None))
    np.testing.assert_array_equal(resample_piece(single, 7), [[0.0, 1.0, 2.0]])


def test_segment_samples_stacks_every_piece_in_order() -> None:
    a = along_x([0.01] * 4)
    b = along_x([0.02] * 8)
    (segment,) = [s for s in segment_demonstrations([a, b], np.array([[0, 0]])) if s.end_rip is None]
    rows = segment_samples(segment, 3)
    assert rows.shape == (6, 3)
    np.testing.assert_allclose(rows[:, 0], [0, 2, 4, 0, 4, 8])
    np.testing.assert_allclose(rows[:, 1], [0, 0.02, 0.04, 0, 0.08, 0.16])


@pytest.mark.parametrize("n", [2, 3])
def test_segment_bounds_reads_one_column_per_demonstration(n: int) -> None:
    demos = [along_x([0.01] * 10) for _ in range(n)]
    flat = np.array([[4] * n, [6] * n]).ravel()            # a flat list reshapes to (n_rips, N)
    assert segment_bounds(demos, flat) == [(None, 0), (0, 1), (1, None)]


# --- kill tests from the mutation run (bench/mutation.py): away from the origin, at the bars, turning objects


def shifted(d: Demonstration, by: list[float]) -> Demonstration:
    return Demonstration(d.times, d.positions + np.array(by), d.fiducials)


def test_reach_is_measured_from_the_anchor_away_from_the_origin() -> None:
    reach = shifted(along_x([0.003, 0.003, 0.0, 0.0, 0.0]), [1.0, -2.0])   # reaches 6 mm from the RIP
    short = shifted(along_x([0.002, 0.002, 0.0, 0.0, 0.0]), [1.0, -2.0])   # 4 mm
    assert segment_bounds([reach, reach], np.array([[0, 0]])) == [(0, None)]
    assert segment_bounds([reach, short], np.array([[0, 0]])) == []


def test_the_reach_counts_the_pieces_last_sample_and_nothing_beyond() -> None:
    # after the RIP at sample 0 only the trace's last sample leaves it
    tail = along_x([0.0, 0.0, 0.0, 0.006])
    assert segment_bounds([tail, tail], np.array([[0, 0]])) == [(0, None)]
    # before the RIP at sample 3 nothing moves; the sample after it (outside the piece) is 1 cm away
    head = along_x([0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
    assert segment_bounds([head, head], np.array([[3, 3]])) == [(0, None)]


def test_a_two_sample_piece_is_resampled_too() -> None:
    piece = Subtrajectory(np.array([0.0, 2.0]), np.array([[0.0, 1.0], [4.0, 3.0]]),
                          normalisation_between(np.zeros(2), None))
    np.testing.assert_allclose(resample_piece(piece, 3), [[0.0, 0.0, 1.0], [1.0, 2.0, 2.0], [2.0, 4.0, 3.0]])


def test_segment_kind_at_exactly_the_minimum_length_away_from_the_origin() -> None:
    a = demo(np.array([[0.0, 1.0], [0.0, 1.0], [0.005, 1.0]]))       # a chord of exactly 5 mm, 1 m from 0
    b = demo(np.array([[0.25, 0.5], [0.25, 0.5], [0.25, 0.5 + 0.0625]]))
    assert np.linalg.norm(a.positions[2] - a.positions[0]) == 0.005
    assert segment_kind([a, b], [(0, 2), (0, 2)], 0, 1) == FULL
    c = demo(np.array([[0.0, 1.0], [0.0, 1.0], [0.00488, 1.0]]))
    assert segment_kind([b, c], [(0, 2), (0, 2)], 0, 1) == TRANSLATE
    with pytest.raises(ValueError, match="zip"):
        segment_kind([a, b], [(0, 2)], 0, 1)


def test_a_translate_segment_between_rips_is_shifted_only_though_one_chord_is_long() -> None:
    # one demonstration's chord is 3 mm: the segment is TRANSLATE, so the other's 2 cm piece is not turned
    s = np.linspace(0.0, 1.0, 6)[:, None]
    short = demo(s * [0.003, 0.0, 0.0] + [0.2, 0.1, 0.0])
    long = demo(s * [0.0, 0.02, 0.0] + [0.5, 0.5, 0.5])
    (segment,) = segment_demonstrations([short, long], np.array([[0, 0], [5, 5]]))
    assert segment.kind == TRANSLATE and segment.reference is None
    np.testing.assert_allclose(segment.pieces[1].positions, s * [0.0, 0.02, 0.0], atol=1e-15)
    half = np.sqrt(0.5)
    box = {"box": FiducialTrack(np.array([0.0]), np.zeros((1, 3)), np.array([[0.0, 0.0, half, half]]))}
    short, long = demo(short.positions, box), demo(long.positions, box)
    (segment,) = segment_demonstrations([short, long], np.array([[0, 0], [5, 5]]), frames=["box", "box"])
    # in the box's frame (90 degrees about z) +y world is +x: shifted to the start, not scaled
    np.testing.assert_allclose(segment.pieces[1].positions, s * [0.02, 0.0, 0.0], atol=1e-15)


def test_each_piece_keeps_the_map_that_made_it() -> None:
    s = np.linspace(0.0, 1.0, 11)[:, None]
    one = demo(s * [0.1, 0.05, 0.0] + s * (1 - s) * [0.0, 0.0, 0.05] + [0.3, -0.2, 1.0])
    for segment in segment_demonstrations([one, one], np.array([[2, 2], [8, 8]])):
        for piece, (first, last) in zip(segment.pieces, [(0, 2), (0, 2)] if segment.start_rip is None else
                                        [(2, 8)] * 2 if segment.end_rip == 1 else [(8, 10)] * 2, strict=True):
            np.testing.assert_allclose(piece.normalisation.apply(one.positions[first:last + 1]), piece.positions)
            np.testing.assert_allclose(piece.normalisation.invert(piece.positions), one.positions[first:last + 1],
                                       atol=1e-12)


def test_the_roll_reference_reads_the_chords_not_the_positions() -> None:
    s = np.linspace(0.0, 1.0, 11)[:, None]
    high = demo(s * [0.1, 0.0, 0.0] + s * (1 - s) * [0.0, 0.0, 0.05] + [0.0, 0.0, 2.0])   # level, 2 m up
    (segment,) = segment_demonstrations([high, high], np.array([[0, 0], [10, 10]]))
    np.testing.assert_array_equal(segment.reference, [0.0, 0.0, 1.0])
    steep = demo(s * [0.0, 0.0, 0.1] + s * (1 - s) * [0.0, 0.05, 0.0] + [2.0, 0.0, 0.0])  # vertical, 2 m aside
    (segment,) = segment_demonstrations([steep, steep], np.array([[0, 0], [10, 10]]))
    np.testing.assert_array_equal(segment.reference, [1.0, 0.0, 0.0])
    # the frame's third axis follows the reference (+x), so the bow along y is lateral (second axis)
    middle = segment.pieces[0].positions[5]
    assert middle[0] == pytest.approx(0.5) and abs(middle[1]) == pytest.approx(0.0125) and middle[2] == pytest.approx(
        0.0, abs=1e-12)


def test_the_object_frame_is_taken_at_the_pieces_start() -> None:
    # the box turns 90 degrees about z at t = 3: a segment from sample 5 sees the turned box
    half = np.sqrt(0.5)
    box = FiducialTrack(np.array([0.0, 3.0]), np.zeros((2, 3)), np.array([[0.0, 0.0, 0.0, 1.0],
                                                                           [0.0, 0.0, half, half]]))
    s = np.linspace(0.0, 1.0, 6)[:, None]
    positions = np.vstack([np.zeros((5, 3)), s * [0.0, 0.1, 0.0] + s * (1 - s) * [0.0, 0.0, 0.04]])
    one = demo(positions, {"box": box})
    own = [seg for seg in segment_demonstrations([one, one], np.array([[5, 5], [10, 10]]), frames=["box", "box"])
           if seg.start_rip == 0][0]
    # in the turned box's axes the chord (world +y) is +x and the bow stays on z
    np.testing.assert_allclose(own.pieces[0].normalisation.apply(positions[[10]]), [[1.0, 0.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(own.pieces[0].positions[3], [0.6, 0.0, 0.24 * 0.04], atol=1e-12)
    turned_x = own.pieces[0].normalisation.apply(positions[[5]] + [0.0, 0.0, 0.01])
    np.testing.assert_allclose(turned_x, [[0.0, 0.0, 0.01]], atol=1e-12)
    np.testing.assert_array_equal(own.reference, [0.0, 0.0, 1.0])


def test_without_rips_there_is_no_anchor_to_normalise_to() -> None:
    demos = [along_x([0.01] * 9), along_x([0.01] * 5)]
    with pytest.raises(ValueError, match="a segment needs at least one anchor"):
        segment_demonstrations(demos, np.zeros((0, 2)))


def test_the_roll_of_an_object_frame_segment_follows_the_box_as_it_was_at_the_pieces_start() -> None:
    # the box turns 90 degrees about world y at t = 3 (R e_x = -e_z, R e_z = e_x), and back at t = 8: a piece
    # from sample 5 along world +y bowing up is, in the box turned as it was then, along +y bowing towards -x:
    # lateral (+y once the chord is +x)
    half = np.sqrt(0.5)
    box = FiducialTrack(np.array([0.0, 3.0, 8.0]), np.zeros((3, 3)), np.array([[0.0, 0.0, 0.0, 1.0],
                                                                                [0.0, half, 0.0, half],
                                                                                [0.0, 0.0, 0.0, 1.0]]))
    s = np.linspace(0.0, 1.0, 6)[:, None]
    positions = np.vstack([np.zeros((5, 3)), s * [0.0, 0.1, 0.0] + s * (1 - s) * [0.0, 0.0, 0.04]])
    one = demo(positions, {"box": box})
    own = [seg for seg in segment_demonstrations([one, one], np.array([[5, 5], [10, 10]]), frames=["box", "box"])
           if seg.start_rip == 0][0]
    np.testing.assert_allclose(own.pieces[0].positions[3], [0.6, 0.24 * 0.04, 0.0], atol=1e-12)
    # along world x bowing up: in the box along its z (vertical there), so the reference is the box's +x,
    # the bow (box -x) lies along it: the third axis, negative
    positions = np.vstack([np.zeros((5, 3)), s * [0.1, 0.0, 0.0] + s * (1 - s) * [0.0, 0.0, 0.04]])
    one = demo(positions, {"box": box})
    own = [seg for seg in segment_demonstrations([one, one], np.array([[5, 5], [10, 10]]), frames=["box", "box"])
           if seg.start_rip == 0][0]
    np.testing.assert_array_equal(own.reference, [1.0, 0.0, 0.0])
    np.testing.assert_allclose(own.pieces[0].positions[3], [0.6, 0.0, -0.24 * 0.04], atol=1e-12)
