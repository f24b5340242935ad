"""Exact DTW against an independent double loop, the warps' monotonicity and boundaries, the timing map."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ripcli.core.alignment import (
    TIMING_KNOTS,
    barycentre,
    check_timing_knots,
    dtw_paths,
    real_time,
    reference_warp,
    sequence_warp,
    timing_knots,
)


def brute_force_dtw(a: np.ndarray, b: np.ndarray) -> float:
    """The textbook recurrence, cell by cell (an independent reference)."""
    m, n = len(a), len(b)
    d = [[float("inf")] * (n + 1) for _ in range(m + 1)]
    d[0][0] = 0.0
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            cost = float(sum((a[i - 1][k] - b[j - 1][k]) ** 2 for k in range(len(a[0]))))
            d[i][j] = cost + min(d[i - 1][j - 1], d[i - 1][j], d[i][j - 1])
    return d[m][n]


@pytest.mark.parametrize("seed", range(6))
def test_dtw_cost_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(rng.integers(2, 9), 2)), rng.normal(size=(rng.integers(2, 9), 2))
    paths, costs = dtw_paths(a[None], b)
    assert costs[0] == pytest.approx(brute_force_dtw(a, b), rel=1e-12)
    path = paths[0]  # the path's own cost is the optimum
    assert ((a[path[:, 0]] - b[path[:, 1]]) ** 2).sum() == pytest.approx(costs[0], rel=1e-12)


@settings(max_examples=40, deadline=None)
@given(st.integers(2, 12), st.integers(2, 12), st.integers(0, 10_000))
def test_warps_monotone_from_end_to_end(m: int, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(m, 1)).cumsum(axis=0), rng.normal(size=(n, 1)).cumsum(axis=0)
    path = dtw_paths(a[None], b)[0][0]
    assert tuple(path[0]) == (0, 0) and tuple(path[-1]) == (m - 1, n - 1)
    assert np.all(np.diff(path, axis=0) >= 0) and np.all(np.diff(path, axis=0).sum(axis=1) >= 1)
    for warp, last, size in ((reference_warp(path, n), m - 1, n), (sequence_warp(path, m), n - 1, m)):
        assert len(warp) == size and warp[0] == 0.0 and warp[-1] == last
        assert np.all(np.diff(warp) >= 0)


def test_barycentre_undoes_a_phase_warp() -> None:
    """Circles traced with different phase warps: DBA pairs samples at one angle (their same-time mean
    with the speed varying by +-60 % shrinks, the aligned one does not)."""
    tau = np.linspace(0.0, 1.0, 80)
    circles = []
    for c in (-0.6, 0.0, 0.6):
        phase = tau + c * np.sin(2 * np.pi * tau) / (2 * np.pi)
        circles.append(np.column_stack([np.cos(2 * np.pi * phase), np.sin(2 * np.pi * phase)]))
    sequences = np.array(circles)
    template, _ = barycentre(sequences)
    assert np.linalg.norm(sequences.mean(axis=0), axis=1).min() < 0.97
    assert np.linalg.norm(template, axis=1).min() > 0.99


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3), st.floats(0.5, 5.0))
def test_timing_map_monotone_and_pinned(weights: list[float], duration: float) -> None:
    grid = np.linspace(0.0, 1.0, 50)
    fractions = np.array([grid ** (0.5 + w) for w in weights])
    knots = check_timing_knots(timing_knots(fractions))
    assert len(knots) == TIMING_KNOTS - 2
    t = real_time(knots, duration, np.linspace(0.0, duration, 200))
    assert t[0] == pytest.approx(0.0, abs=1e-12) and t[-1] == pytest.approx(duration)
    assert np.all(np.diff(t) > 0)


def test_timing_knots_refused_unless_increasing() -> None:
    with pytest.raises(ValueError, match="increase strictly"):
        check_timing_knots([0.2, 0.1, 0.5])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0.01, 1.0), min_size=TIMING_KNOTS - 1, max_size=TIMING_KNOTS - 1),
       st.floats(0.05, 10.0))
def test_timing_map_ends_exactly_at_the_duration(steps: list[float], duration: float) -> None:
    """The map's last knot time is the segment's duration bit for bit, never past it: the end RIP's
    time (start + duration) cut the joined spline at a knot 2e-16 before the last one (loop-2d-30
    seed 10 crashed in fit_spline)."""
    full = np.cumsum(steps) / np.sum(steps)
    knots = check_timing_knots(full[:-1])
    t = real_time(knots, duration, np.linspace(0.0, duration, 101))
    assert t[-1] == duration and t[0] == 0.0
    assert np.all(t <= duration)
