"""The LASA benchmarks' metrics (bench/lasa.py) against brute force and closed forms."""

from __future__ import annotations

import itertools
from functools import cache

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bench import lasa

# --- naive references ------------------------------------------------------------------------------


def frechet_recursive(a: np.ndarray, b: np.ndarray) -> float:
    """Eiter & Mannila's recursion, memoised, straight from the definition."""
    d = lambda i, j: float(np.linalg.norm(a[i] - b[j]))  # noqa: E731

    @cache
    def c(i: int, j: int) -> float:
        if i == 0 and j == 0:
            return d(0, 0)
        if i == 0:
            return max(c(0, j - 1), d(0, j))
        if j == 0:
            return max(c(i - 1, 0), d(i, 0))
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d(i, j))

    return c(len(a) - 1, len(b) - 1)


def dtw_recursive(a: np.ndarray, b: np.ndarray) -> float:
    """The textbook O(nm) DTW recursion with Euclidean costs."""
    n, m = len(a), len(b)
    D = np.full((n + 1, m + 1), np.inf)
    D[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            D[i, j] = np.linalg.norm(a[i - 1] - b[j - 1]) + min(D[i - 1, j], D[i, j - 1], D[i - 1, j - 1])
    return float(D[n, m])


def warping_paths(n: int, m: int):
    """Every monotone warping path from (0, 0) to (n-1, m-1) with unit steps."""
    def extend(path):
        i, j = path[-1]
        if (i, j) == (n - 1, m - 1):
            yield path
            return
        for di, dj in ((1, 1), (1, 0), (0, 1)):
            if i + di < n and j + dj < m:
                yield from extend(path + [(i + di, j + dj)])
    yield from extend([(0, 0)])


def coupling_frechet(a: np.ndarray, b: np.ndarray) -> float:
    """min over couplings (warping paths) of the max pair distance: the definition itself."""
    return min(max(np.linalg.norm(a[i] - b[j]) for i, j in path) for path in warping_paths(len(a), len(b)))


paths_2d = st.integers(1, 6).flatmap(
    lambda n: arrays(np.float64, (n, 2), elements=st.floats(-10, 10, allow_nan=False, width=32)))


# --- Frechet ---------------------------------------------------------------------------------------


@given(paths_2d, paths_2d)
def test_frechet_matches_recursion(a, b):
    assert lasa.discrete_frechet(a, b) == pytest.approx(frechet_recursive(a, b), rel=1e-12, abs=1e-12)


def test_frechet_matches_coupling_definition(rng):
    for n, m in ((1, 4), (3, 3), (4, 5), (5, 2)):
        a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
        assert lasa.discrete_frechet(a, b) == pytest.approx(coupling_frechet(a, b), rel=1e-12)


def test_frechet_closed_cases():
    line = np.column_stack([np.linspace(0, 2, 5), np.zeros(5)])
    assert lasa.discrete_frechet(line, line) == 0.0
    # a parallel copy one unit up: every coupling pairs points at least 1 apart, the diagonal exactly 1
    assert lasa.discrete_frechet(line, line + [0.0, 1.0]) == pytest.approx(1.0)
    # a single point: the farthest point of the other path
    assert lasa.discrete_frechet(line, np.array([[0.0, 0.0]])) == pytest.approx(2.0)
    # the tent's apex must pair with one of the chord's two ends
    tent, chord = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.0]]), np.array([[0.0, 0.0], [2.0, 0.0]])
    assert lasa.discrete_frechet(tent, chord) == pytest.approx(np.sqrt(2.0))
    # reversing one path pairs the two start points: at least the line's length
    assert lasa.discrete_frechet(line, line[::-1]) == pytest.approx(2.0)


def test_frechet_symmetric_and_batched(rng):
    a, b = rng.normal(size=(4, 7, 2)), rng.normal(size=(4, 9, 2))
    batched = lasa.discrete_frechet(a, b)
    assert batched.shape == (4,)
    for k in range(4):
        assert batched[k] == pytest.approx(lasa.discrete_frechet(a[k], b[k]), rel=1e-12)
        assert batched[k] == pytest.approx(lasa.discrete_frechet(b[k], a[k]), rel=1e-12)


# --- DTW -------------------------------------------------------------------------------------------


@given(paths_2d, paths_2d)
def test_dtw_total_matches_recursion(a, b):
    total, pairs = lasa.dtw(a, b)
    assert total == pytest.approx(dtw_recursive(a, b), rel=1e-12, abs=1e-12)
    assert max(len(a), len(b)) <= pairs <= len(a) + len(b) - 1


def test_dtw_pairs_are_those_of_an_optimal_path(rng):
    for n, m in ((1, 3), (3, 3), (4, 5), (5, 3)):
        a, b = rng.normal(size=(n, 2)), rng.normal(size=(m, 2))
        total, pairs = lasa.dtw(a, b)
        costs = {}
        for path in warping_paths(n, m):
            cost = sum(np.linalg.norm(a[i] - b[j]) for i, j in path)
            costs.setdefault(len(path), []).append(cost)
        best = min(min(c) for c in costs.values())
        assert total == pytest.approx(best, rel=1e-12)
        assert min(costs[int(pairs)]) == pytest.approx(best, rel=1e-12)
        assert lasa.dtw_mean(a, b) == pytest.approx(total / pairs)


def test_dtw_closed_cases():
    line = np.column_stack([np.linspace(0, 3, 4), np.zeros(4)])
    total, pairs = lasa.dtw(line, line)
    assert (total, pairs) == (0.0, 4)  # the diagonal, preferred on ties
    total, pairs = lasa.dtw(line, line + [0.0, 0.5])
    assert total == pytest.approx(2.0) and pairs == 4
    assert lasa.dtw_mean(line, line + [0.0, 0.5]) == pytest.approx(0.5)
    # a repeated sample costs nothing extra: it pairs with the same point twice
    doubled = np.vstack([line[:2], line[1:]])
    total, pairs = lasa.dtw(line, doubled)
    assert total == 0.0 and pairs == 5


def test_dtw_batched(rng):
    a, b = rng.normal(size=(3, 6, 2)), rng.normal(size=(3, 8, 2))
    total, pairs = lasa.dtw(a, b)
    for k in range(3):
        t, p = lasa.dtw(a[k], b[k])
        assert total[k] == pytest.approx(t, rel=1e-12) and pairs[k] == p


# --- arc-length resampling -------------------------------------------------------------------------


def test_resample_equal_spacing_on_corners():
    # an L of legs 1 and 1: spacing 0.25 puts the corner on a sample, so chords equal arcs
    corner = np.array([[0.0, 0.0], [0.3, 0.0], [1.0, 0.0], [1.0, 0.9], [1.0, 1.0]])
    out = lasa.resample_arclength(corner, 9)
    steps = np.linalg.norm(np.diff(out, axis=0), axis=1)
    np.testing.assert_allclose(steps, 0.25, rtol=1e-12)
    np.testing.assert_array_equal(out[0], corner[0])
    np.testing.assert_array_equal(out[-1], corner[-1])
    np.testing.assert_allclose(out[4], [1.0, 0.0], atol=1e-12)


@given(st.integers(2, 40), st.integers(2, 30), st.integers(0, 2**31 - 1))
def test_resample_straight_line_equal_steps(n_in, n_out, seed):
    gen = np.random.default_rng(seed)
    u = np.sort(np.concatenate([[0.0, 1.0], gen.uniform(0, 1, n_in - 2)]))
    path = np.column_stack([3.0 * u, -2.0 * u]) + [1.0, 1.0]
    out = lasa.resample_arclength(path, n_out)
    assert out.shape == (n_out, 2)
    np.testing.assert_allclose(np.linalg.norm(np.diff(out, axis=0), axis=1), np.sqrt(13.0) / (n_out - 1),
                               rtol=1e-9)
    np.testing.assert_array_equal(out[[0, -1]], path[[0, -1]])


def test_resample_repeated_and_degenerate_points():
    path = np.array([[0.0, 0.0], [0.0, 0.0], [2.0, 0.0], [2.0, 0.0]])
    np.testing.assert_allclose(lasa.resample_arclength(path, 3), [[0, 0], [1, 0], [2, 0]])
    np.testing.assert_array_equal(lasa.resample_arclength(np.ones((3, 2)), 4), np.ones((4, 2)))
    with pytest.raises(ValueError, match="n >= 2"):
        lasa.resample_arclength(path, 1)


# --- AUC -------------------------------------------------------------------------------------------


@given(st.lists(st.integers(-5, 5), min_size=1, max_size=12), st.lists(st.integers(-5, 5), min_size=1,
                                                                         max_size=12))
def test_auc_matches_pair_count(positives, negatives):
    wins = sum(1.0 if p > q else 0.5 if p == q else 0.0 for p, q in itertools.product(positives, negatives))
    assert lasa.auc(positives, negatives) == pytest.approx(wins / (len(positives) * len(negatives)))


def test_auc_closed_cases():
    assert lasa.auc([3, 4], [1, 2]) == 1.0
    assert lasa.auc([1, 2], [3, 4]) == 0.0
    assert lasa.auc([1, 1], [1]) == 0.5
    with pytest.raises(ValueError, match="at least one"):
        lasa.auc([], [1.0])


def test_scaling_sets_split_the_large_set_into_disjoint_equal_length_sets(monkeypatch):
    """bench_characterise's "at equal length": the small sets partition the large one, so their mean
    length is the large set's mean length exactly."""
    from bench import bench_characterise

    monkeypatch.setattr(bench_characterise, "SCALING_RATE", 100.0)  # the split, not the rate, is tested
    pool, parts = bench_characterise.scaling_sets((3, 12))
    assert len(pool) == 12 and [len(p) for p in parts] == [3, 3, 3, 3]
    assert [id(d) for p in parts for d in p] == [id(d) for d in pool]  # disjoint, in order, every one
    lengths = [np.mean([d.n_samples for d in p]) for p in parts]
    assert np.mean(lengths) == pytest.approx(np.mean([d.n_samples for d in pool]), rel=1e-12)
    assert len({d.n_samples for d in pool}) > 1  # the lengths differ: the split is what makes them equal
