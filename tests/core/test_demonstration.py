"""The demonstration value (ripcli.core.demonstration): shapes, frozen arrays, eq. 3, speeds, and the
message of every rejection."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ripcli.core.demonstration import Demonstration, FiducialTrack, median_speed, speeds_at


def line(n: int = 11, rate: float = 10.0, speed: float = 0.1) -> Demonstration:
    """A straight 3-D trace along x at ``speed`` m/s, sampled at ``rate`` Hz, beside a fixed cup."""
    times = np.arange(n) / rate
    positions = np.column_stack([speed * times, np.zeros(n), np.full(n, 0.1)])
    return Demonstration(times, positions, {"cup": FiducialTrack.fixed([0.5, 0.0, 0.0])}, start_ns=7)


def test_shapes_and_duration() -> None:
    demo = line()
    assert (demo.n_samples, demo.n_dims, demo.duration, demo.start_ns) == (11, 3, 1.0, 7)
    assert demo.fiducial_at("cup").shape == (11, 3)
    assert demo.fiducial_at("cup", np.array([0.0, 0.5])).shape == (2, 3)


def test_arrays_and_mappings_are_frozen() -> None:
    demo = line()
    with pytest.raises(ValueError, match="read-only"):
        demo.positions[0, 0] = 1.0
    with pytest.raises(TypeError):
        demo.fiducials["cup"] = FiducialTrack.fixed([0.0, 0.0, 0.0])  # type: ignore[index]
    with pytest.raises(TypeError):
        demo.metadata["seed"] = 1  # type: ignore[index]


def test_relative_to_is_eq_3() -> None:
    demo = line()
    np.testing.assert_array_equal(demo.relative_to("cup"), demo.positions - np.array([0.5, 0.0, 0.0]))


def test_a_moving_fiducial_is_piecewise_constant_from_each_update() -> None:
    track = FiducialTrack(np.array([0.0, 0.5]), np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]))
    np.testing.assert_array_equal(track.at(np.array([-1.0, 0.0, 0.49, 0.5, 9.0]))[:, 0], [0, 0, 0, 1, 1])
    assert not track.is_static and FiducialTrack.fixed([1.0, 2.0]).is_static
    np.testing.assert_array_equal(track.initial, [0.0, 0.0, 0.0])


def test_relative_in_frame_turns_by_the_fiducials_orientation() -> None:
    quarter = [0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4)]  # 90 degrees about z
    demo = Demonstration(np.array([0.0, 1.0]), np.array([[1.0, 0.0, 0.0], [1.0, 1.0, 0.0]]),
                         {"paper": FiducialTrack.fixed([0.0, 0.0, 0.0], quarter)})
    # the world's +x is the paper's -y, the world's +y the paper's +x
    np.testing.assert_allclose(demo.relative_in_frame("paper"), [[0.0, -1.0, 0.0], [1.0, -1.0, 0.0]], atol=1e-15)
    assert demo.fiducials["paper"].oriented and demo.fiducials["paper"].orientation_at(np.zeros(3)).shape == (3, 4)


def test_a_point_fiducial_has_no_orientation() -> None:
    with pytest.raises(ValueError, match="this fiducial is a point: it has no orientation"):
        line().fiducials["cup"].orientation_at(np.zeros(1))


def test_speeds_of_a_uniform_line_are_its_speed() -> None:
    demo = line(n=101, rate=100.0, speed=0.2)
    np.testing.assert_allclose(speeds_at(demo, [0, 50, 100]), 0.2, rtol=1e-12)
    assert median_speed(demo) == pytest.approx(0.2, rel=1e-12)


@pytest.mark.parametrize("times, positions, message", [
    ([0.0], [[0.0, 0.0]], "a demonstration needs >= 2 samples and one position per time, got 1 times and 1"),
    ([0.0, 1.0], [[0.0, 0.0]], "got 2 times and 1 positions"),
    ([0.0, 1.0], [[0.0], [1.0]], "positions must be 2-D or 3-D, got 1 columns"),
    ([0.0, 1.0], [[0.0, 0.0], [math.nan, 0.0]], "demonstration has non-finite samples"),
    ([0.0, 0.0], [[0.0, 0.0], [1.0, 0.0]], "demonstration times must be strictly increasing"),
])
def test_a_bad_demonstration_says_what_is_wrong(times, positions, message) -> None:
    with pytest.raises(ValueError, match=message):
        Demonstration(np.array(times), np.array(positions), {})


def test_a_fiducial_of_other_dimensions_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="fiducial 'cup' is 2-D but the trace is 3-D"):
        Demonstration(np.array([0.0, 1.0]), np.zeros((2, 3)), {"cup": FiducialTrack.fixed([0.0, 0.0])})


@pytest.mark.parametrize("times, positions, message", [
    ([], np.zeros((0, 3)), "a fiducial track needs >= 1 time and one position per time, got 0 times"),
    ([0.0, 0.0], np.zeros((2, 3)), "fiducial track times must be strictly increasing"),
    ([0.0], [[math.inf, 0.0, 0.0]], "fiducial track has non-finite values"),
])
def test_a_bad_fiducial_track_says_what_is_wrong(times, positions, message) -> None:
    with pytest.raises(ValueError, match=message):
        FiducialTrack(np.array(times, dtype=float), np.array(positions, dtype=float))


def test_a_track_needs_one_orientation_per_time() -> None:
    with pytest.raises(ValueError, match="one orientation per time, got 2 for 1 times"):
        FiducialTrack(np.zeros(1), np.zeros((1, 3)), np.array([[0.0, 0.0, 0.0, 1.0]] * 2))
