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


# ------------------------------------------------------------------ split and merge on statistics (restructure)

from ripcli.gmm import MixtureStatistics, merge_statistics, restructure, split_statistics  # noqa: E402


def _stats_of(X: np.ndarray) -> MixtureStatistics:
    """One component's statistics of rows X by numpy's moments (an independent reference)."""
    mean = X.mean(axis=0)
    return MixtureStatistics(np.array([len(X)], float), X.sum(axis=0)[None], ((X - mean).T @ (X - mean))[None])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_split_statistics_are_the_halves_of_a_gaussian_cut_along_its_principal_axis(seed):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(3, 3))
    cov = A @ A.T + 0.1 * np.eye(3)
    X = rng.multivariate_normal(rng.normal(size=3), cov, size=200_000)
    parent = _stats_of(X)
    values, vectors = np.linalg.eigh(parent.scatters[0] / len(X))
    side = (X - X.mean(axis=0)) @ vectors[:, -1] > 0  # the numpy halves, cut by the hyperplane
    split = split_statistics(parent, 0)
    assert split.n_components == 2
    for k, half in ((0, X[side]), (1, X[~side])):  # child 0 on the +v side
        ref = _stats_of(half)
        assert split.counts[k] == pytest.approx(ref.counts[0], rel=0.01)
        np.testing.assert_allclose(split.means[k], ref.means[0], atol=0.02 * np.sqrt(values[-1]))
        np.testing.assert_allclose(split.scatters[k] / split.counts[k], ref.scatters[0] / ref.counts[0],
                                   atol=0.02 * values[-1])
    back = combine_statistics(MixtureStatistics(split.counts[:1], split.sums[:1], split.scatters[:1]),
                              MixtureStatistics(split.counts[1:], split.sums[1:], split.scatters[1:]))
    np.testing.assert_allclose(back.scatters[0], parent.scatters[0], rtol=1e-10)
    np.testing.assert_allclose(back.sums[0], parent.sums[0], rtol=1e-10)


def test_merge_statistics_are_numpys_moments_of_the_union_and_keep_the_others_in_order():
    rng = np.random.default_rng(4)
    parts = [rng.normal(size=(n, 2)) + 3 * k for k, n in enumerate((20, 35, 50))]
    stats = MixtureStatistics(np.array([len(p) for p in parts], float), np.stack([p.sum(axis=0) for p in parts]),
                              np.stack([_stats_of(p).scatters[0] for p in parts]))
    merged = merge_statistics(stats, 2, 0)
    ref = _stats_of(np.vstack([parts[0], parts[2]]))
    assert merged.n_components == 2
    np.testing.assert_allclose(merged.scatters[0], ref.scatters[0], rtol=1e-10)
    np.testing.assert_allclose(merged.means[0], ref.means[0], rtol=1e-10)
    np.testing.assert_allclose(merged.scatters[1], stats.scatters[1])
    with pytest.raises(ValueError, match="cannot be merged"):
        merge_statistics(stats, 1, 1)
    with pytest.raises(ValueError, match="cannot be split"):
        split_statistics(stats, 3)


FLOOR2 = np.full(2, 1e-6)


@pytest.mark.parametrize("seed", range(5))
def test_restructure_splits_a_component_over_two_clusters_that_new_rows_confirm(seed):
    rng = np.random.default_rng(seed)
    centres = np.array([[-4.0, 0.0], [4.0, 0.0]])
    old_rows = np.vstack([rng.normal(size=(150, 2)) + c for c in centres])
    one_fit = one(old_rows.mean(axis=0), np.cov(old_rows.T, bias=True))  # K too small, as a 3-piece fit chose
    new = [np.vstack([rng.normal(size=(60, 2)) + c for c in centres])]
    before = float(log_density(new[0], one_fit).mean())
    mixture, stats, moves = restructure(one_fit, _stats_of(old_rows), new, min_eigenvalue=FLOOR2)
    assert moves >= 1 and mixture.n_components >= 2
    assert float(log_density(new[0], mixture).mean()) > before + 0.1
    assert stats.counts.sum() == pytest.approx(300.0)
    assert mixture.means[:, 0].min() < -2.0 and mixture.means[:, 0].max() > 2.0  # one child on each cluster


@pytest.mark.parametrize("seed", range(5))
def test_restructure_leaves_a_gaussian_alone_and_merges_a_needless_split(seed):
    rng = np.random.default_rng(seed)
    old_rows = rng.normal(size=(400, 2)) * [3.0, 1.0]
    new = [rng.normal(size=(400, 2)) * [3.0, 1.0]]
    single = one(old_rows.mean(axis=0), np.cov(old_rows.T, bias=True))
    mixture, _, moves = restructure(single, _stats_of(old_rows), new, min_eigenvalue=FLOOR2)
    assert moves == 0 and mixture is single
    halves = split_statistics(_stats_of(old_rows), 0)  # a needless split of one Gaussian: merged back
    two = mixture_from_statistics(halves, GaussianMixture(np.full(2, 0.5), halves.means, np.stack([np.eye(2)] * 2)),
                                  min_eigenvalue=FLOOR2)
    merged, stats, moves = restructure(two, halves, new, min_eigenvalue=FLOOR2)
    assert moves >= 1 and merged.n_components == 1


@pytest.mark.parametrize("seed", range(3))
def test_restructure_keeps_each_components_block_structure(seed):
    rng = np.random.default_rng(seed)
    old_rows = np.column_stack([rng.normal(size=300), np.r_[rng.normal(size=150) - 4, rng.normal(size=150) + 4],
                                rng.normal(size=300)])
    cov = np.cov(old_rows.T, bias=True)
    cov[0, 1:] = cov[1:, 0] = 0.0  # time independent of space: a block-diagonal component
    single = one(old_rows.mean(axis=0), cov)
    new = [np.column_stack([rng.normal(size=100), np.r_[rng.normal(size=50) - 4, rng.normal(size=50) + 4],
                            rng.normal(size=100)])]
    mixture, _, moves = restructure(single, _stats_of(old_rows), new, min_eigenvalue=np.full(3, 1e-6))
    assert moves >= 1
    np.testing.assert_array_equal(mixture.covariances[:, 0, 1:], 0.0)
    assert np.all(mixture.covariances[:, 1, 2] != 0.0)


@pytest.mark.parametrize("seed", range(4))
def test_restructure_as_a_bic_test_splits_only_on_enough_evidence(seed):
    rng = np.random.default_rng(seed)
    centres = np.array([[-1.5, 0.0], [1.5, 0.0]])  # two overlapping clusters: a split gains a little per row
    old_rows = np.vstack([rng.normal(size=(150, 2)) + c for c in centres])
    one_fit = one(old_rows.mean(axis=0), np.cov(old_rows.T, bias=True))
    new = [np.vstack([rng.normal(size=(60, 2)) + c for c in centres])]
    plain = restructure(one_fit, _stats_of(old_rows), new, min_eigenvalue=FLOOR2, max_moves=1)
    gain = float(log_density(new[0], plain[0]).mean() - log_density(new[0], one_fit).mean())
    assert plain[2] == 1 and gain > 0
    k = 1 + 2 + 3  # a split's new free parameters in 2-D: a weight, a mean, a covariance
    # the BIC's threshold: gain * n > k / 2 log n; below the n where they meet no split, above it the split
    ns = np.logspace(0.3, 6, 400)
    meet = ns[np.argmax(gain * ns > 0.5 * k * np.log(ns))]
    few = restructure(one_fit, _stats_of(old_rows), new, min_eigenvalue=FLOOR2, max_moves=1, n_effective=meet / 1.5)
    many = restructure(one_fit, _stats_of(old_rows), new, min_eigenvalue=FLOOR2, max_moves=1, n_effective=meet * 1.5)
    assert few[2] == 0 and few[0] is one_fit
    assert many[2] == 1 and many[0].n_components == 2


def test_restructure_as_a_bic_test_merges_a_needless_split_on_little_evidence():
    rng = np.random.default_rng(9)
    old_rows = rng.normal(size=(400, 2)) * [3.0, 1.0]
    new = [rng.normal(size=(40, 2)) * [3.0, 1.0]]
    halves = split_statistics(_stats_of(old_rows), 0)
    two = mixture_from_statistics(halves, GaussianMixture(np.full(2, 0.5), halves.means, np.stack([np.eye(2)] * 2)),
                                  min_eigenvalue=FLOOR2)
    merged, _, moves = restructure(two, halves, new, min_eigenvalue=FLOOR2, n_effective=8.0)
    assert moves == 1 and merged.n_components == 1
