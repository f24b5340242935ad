"""Sufficient statistics and incremental EM (ripcli.gmm._update) against numpy's moments."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ripcli.gmm import (
    GaussianMixture,
    combine_statistics,
    incremental_em,
    log_density,
    mixture_from_statistics,
    mixture_statistics,
    responsibilities,
)

TINY = np.full(3, 1e-12)  # a floor below every variance here: the M-step's moments unfloored


def one(mean, cov) -> GaussianMixture:
    return GaussianMixture(np.ones(1), np.atleast_2d(mean), np.asarray(cov)[None])


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(2, 60), m=st.integers(2, 60))
def test_combined_statistics_are_the_statistics_of_the_union(seed, n, m):
    rng = np.random.default_rng(seed)
    mixture = GaussianMixture(np.array([0.4, 0.6]), rng.normal(size=(2, 3)), np.stack([np.eye(3), 2 * np.eye(3)]))
    A, B = rng.normal(size=(n, 3)), rng.normal(size=(m, 3)) + 1.0
    both = combine_statistics(mixture_statistics(A, mixture), mixture_statistics(B, mixture))
    r = responsibilities(np.vstack([A, B]), mixture)  # numpy's weighted moments of the union, directly
    X = np.vstack([A, B])
    for k in range(2):
        w = r[:, k]
        mean = (w[:, None] * X).sum(axis=0) / w.sum()
        scatter = ((X - mean).T * w) @ (X - mean)
        assert both.counts[k] == pytest.approx(w.sum(), rel=1e-12)
        np.testing.assert_allclose(both.sums[k], (w[:, None] * X).sum(axis=0), rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(both.scatters[k], scatter, rtol=1e-9, atol=1e-9)


def test_one_component_updated_is_the_maximum_likelihood_gaussian_of_all_rows(rng):
    old, new = rng.normal(size=(200, 3)) * [1.0, 2.0, 0.5], rng.normal(size=(50, 3)) + [0.5, 0.0, 1.0]
    start = one(old.mean(axis=0), np.cov(old.T, bias=True))
    updated, total = incremental_em(start, mixture_statistics(old, start), new, min_eigenvalue=TINY)
    every = np.vstack([old, new])
    np.testing.assert_allclose(updated.means[0], every.mean(axis=0), rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(updated.covariances[0], np.cov(every.T, bias=True), rtol=1e-6, atol=1e-9)
    assert total.counts[0] == pytest.approx(250.0)


def test_an_update_raises_the_new_rows_likelihood_and_keeps_blocks_and_floor(rng):
    means = np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 0.0]])
    covs = np.stack([np.diag([1.0, 1.0, 0.2]), np.diag([0.5, 0.5, 0.2])])
    covs[0, 0, 1] = covs[0, 1, 0] = 0.3  # block structure: (0, 1) together, 2 alone
    mixture = GaussianMixture(np.array([0.5, 0.5]), means, covs)
    old = np.vstack([rng.multivariate_normal(means[k], covs[k], size=300) for k in range(2)])
    stats = mixture_statistics(old, mixture)
    new = rng.multivariate_normal([0.8, 0.8, 0.0], covs[0], size=200)
    floor = np.array([0.3, 0.3, 0.3])
    updated, _ = incremental_em(mixture, stats, new, min_eigenvalue=floor)
    assert log_density(new, updated).mean() > log_density(new, mixture).mean()
    assert np.all(updated.covariances[:, :2, 2] == 0.0)  # the zero block stays zero
    assert np.all(np.linalg.eigvalsh(updated.covariances / np.sqrt(np.outer(floor, floor))) >= 1 - 1e-9)
    again = mixture_from_statistics(stats, mixture, min_eigenvalue=floor)
    assert again.n_components == 2 and abs(again.weights.sum() - 1.0) < 1e-12
