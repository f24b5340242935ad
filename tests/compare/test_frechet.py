"""The discrete Frechet distance (ripcli.compare.frechet) against a brute force over every coupling."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import directed_hausdorff

from ripcli.compare import discrete_frechet, resample_path


def brute_force(P: np.ndarray, Q: np.ndarray) -> float:
    """The definition: the least over monotone couplings (walks from (0, 0) to (n-1, m-1) by steps
    (1,0), (0,1), (1,1)) of the largest pair distance, by memoised recursion (Eiter and Mannila)."""

    @functools.cache
    def c(i: int, j: int) -> float:
        d = float(np.linalg.norm(P[i] - Q[j]))
        if i == 0 and j == 0:
            return d
        options = [c(a, b) for a, b in ((i - 1, j), (i, j - 1), (i - 1, j - 1)) if a >= 0 and b >= 0]
        return max(d, min(options))

    return c(len(P) - 1, len(Q) - 1)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 100_000), n=st.integers(1, 9), m=st.integers(1, 9), d=st.integers(1, 3))
def test_agrees_with_the_brute_force_and_bounds(seed, n, m, d):
    rng = np.random.default_rng(seed)
    P, Q = rng.normal(size=(n, d)), rng.normal(size=(m, d))
    value = discrete_frechet(P, Q)
    assert value == pytest.approx(brute_force(P, Q), rel=1e-12)
    assert value == pytest.approx(discrete_frechet(Q, P), rel=1e-12)
    hausdorff = max(directed_hausdorff(P, Q)[0], directed_hausdorff(Q, P)[0])
    assert value >= hausdorff - 1e-12
    assert value >= max(np.linalg.norm(P[0] - Q[0]), np.linalg.norm(P[-1] - Q[-1])) - 1e-12


def test_a_slower_traversal_is_not_a_difference_but_the_order_is():
    s = np.linspace(0.0, 1.0, 50)
    path = np.stack([s, np.sin(3 * s)], axis=1)
    slow = np.stack([s**2, np.sin(3 * s**2)], axis=1)  # same curve, other pacing
    assert discrete_frechet(resample_path(path, 200), resample_path(slow, 200)) < 0.01
    reverse = path[::-1]
    assert discrete_frechet(path, reverse) == pytest.approx(np.linalg.norm(path[0] - path[-1]), rel=1e-9)
    for a, b in itertools.combinations([path, path + [0.0, 0.3]], 2):
        assert discrete_frechet(a, b) == pytest.approx(0.3, rel=1e-9)


def test_resample_is_equal_arc_length_and_keeps_the_ends():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 3.0]])
    points = resample_path(path, 5)
    np.testing.assert_allclose(points, [[0, 0], [1, 0], [1, 1], [1, 2], [1, 3]], atol=1e-12)
    assert resample_path(np.zeros((4, 3)), 7).shape == (7, 3)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match="two non-empty"):
        discrete_frechet(np.zeros((3, 2)), np.zeros((3, 3)))
