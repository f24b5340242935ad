"""The RIP search's memory: template features of any subset of samples, computed in blocks, equal to
the per-sample definition (eq. 1-3), and no full-rate track held while searching long demonstrations."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ripcli.characterise import rip_search
from ripcli.core import rips
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.frames import OBJECT, WORLD, rotation_onto_x


def moving_track(rng: np.random.Generator, duration: float, updates: int, centre: list[float],
                 oriented: bool = False) -> FiducialTrack:
    """A fiducial that jumps ``updates`` times (piecewise constant, many runs), turning if ``oriented``."""
    times = np.concatenate([[0.0], np.sort(rng.uniform(0.0, duration, updates))])
    positions = np.asarray(centre) + rng.normal(scale=0.05, size=(updates + 1, 3))
    quaternions = Rotation.random(updates + 1, random_state=rng.integers(2**32)).as_quat() if oriented else None
    return FiducialTrack(times=times, positions=positions, orientations=quaternions)


def long_demo(rng: np.random.Generator, n: int, updates: int = 300) -> Demonstration:
    times = np.arange(n) / 1000.0
    positions = 0.2 + np.cumsum(rng.normal(scale=1e-4, size=(n, 3)), axis=0)
    fiducials = {"a": moving_track(rng, times[-1], updates, [0.5, 0.0, 0.0], oriented=True),
                 "b": moving_track(rng, times[-1], updates, [0.0, 0.5, 0.0]),
                 "c": FiducialTrack.fixed([0.0, 0.0, 0.4])}
    return Demonstration(times=times, positions=positions, fiducials=fiducials, start_ns=0)


def in_force(track: FiducialTrack, times: np.ndarray) -> np.ndarray:
    """Index of the update in force at each time, by a loop (independent of the track's own lookup)."""
    return np.array([max(int(np.sum(track.times <= t)) - 1, 0) for t in times])


@pytest.mark.parametrize("samples", [None, slice(None, None, 7), slice(1234, 5678), np.array([0, 17, 16_400, 49_999])])
def test_template_features_in_blocks_equal_the_per_sample_definition(samples) -> None:
    rng = np.random.default_rng(29)
    demo = long_demo(rng, 50_000)  # > 3 blocks of FEATURE_BLOCK, 300 fiducial moves: many rotation runs
    rows = np.arange(demo.n_samples)[slice(None) if samples is None else samples]
    t, x = demo.times[rows], demo.positions[rows]
    a, b = demo.fiducials["a"], demo.fiducials["b"]
    ia, ib = in_force(a, t), in_force(b, t)

    world = rip_search.template_features(demo, rips.DISPLACEMENT, ("a",), samples=samples)
    np.testing.assert_array_equal(world, x - a.positions[ia])  # eq. 3

    own = rip_search.template_features(demo, rips.DISPLACEMENT, ("a",), frame=OBJECT, samples=samples)
    expected = Rotation.from_quat(a.orientations[ia]).inv().apply(x - a.positions[ia])
    np.testing.assert_allclose(own, expected, atol=1e-13)

    reference = np.array([1.0, 0.0, 0.0])
    pair = rip_search.template_features(demo, rips.PAIR, ("a", "b"), length=0.3, frame=WORLD,
                                        reference=reference, samples=samples)
    direction = a.positions[ia] - b.positions[ib]
    for row, (d, p, o) in enumerate(zip(direction, x, b.positions[ib], strict=True)):
        local = rotation_onto_x(d, reference) @ (p - o)
        local[0] *= 0.3 / np.linalg.norm(d)  # ref1 at x = length
        np.testing.assert_allclose(pair[row], local, atol=1e-13)


def test_extract_rips_holds_no_full_rate_track_of_long_demonstrations() -> None:
    # it held each demonstration's (n, d) feature track per template, and a pair's (n, 3, 3) rotations
    rng = np.random.default_rng(7)
    n = 400_000
    demos = [long_demo(rng, n, updates=20) for _ in range(3)]
    tracemalloc.start()
    try:
        before = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        found = rip_search.extract_rips(demos, threshold_fraction=0.01)
        peak = tracemalloc.get_traced_memory()[1] - before
    finally:
        tracemalloc.stop()
    track = n * 3 * 8  # one demonstration's full-rate (n, 3) float64 track
    assert peak < track, f"extract_rips peaked {peak / 1e6:.1f} MB above its input (one track: {track / 1e6:.1f} MB)"
    assert all(len(rip.sample_indices) == 3 for rip in found)
