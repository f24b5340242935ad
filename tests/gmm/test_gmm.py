"""Gaussian mixtures and the split/merge EM of section 2.1.4 (ripcli.gmm)."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from ripcli import gmm
from ripcli.errors import ConvergenceWarning
from ripcli.gmm import GaussianMixture

# ------------------------------------------------------------------------------------------------
# data
# ------------------------------------------------------------------------------------------------


def random_mixture(rng: np.random.Generator, k: int = 3, d: int = 3) -> GaussianMixture:
    a = rng.normal(size=(k, d, d))
    covs = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(d)
    weights = rng.uniform(0.2, 1.0, size=k)
    return GaussianMixture(weights / weights.sum(), rng.normal(scale=2.0, size=(k, d)), covs)


def blobs(rng: np.random.Generator, n_per: int = 150) -> np.ndarray:
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    return np.vstack([c + rng.normal(scale=[0.6, 0.4], size=(n_per, 2)) for c in centres])


def trajectories(rng: np.random.Generator, n_demos: int = 3, period: float = 0.03) -> np.ndarray:
    """(t, x, y, z) samples of normalised subtrajectories: time in s, then 3 coordinates."""
    rows = []
    for _ in range(n_demos):
        duration = 3.0 * rng.uniform(0.8, 1.2)
        t = np.arange(0.0, duration, period)
        s = t / duration
        s = s + 0.05 * np.sin(np.pi * s) * rng.normal()
        amplitude = rng.uniform(0.8, 1.2)
        y = 0.3 * amplitude * np.sin(np.pi * s) + 0.01 * rng.normal(size=s.size)
        z = 0.2 * amplitude * np.sin(2 * np.pi * s) + 0.01 * rng.normal(size=s.size)
        rows.append(np.column_stack([t, s, y, z]))
    return np.vstack(rows)


def two_routes(rng: np.random.Generator, n_demos: int = 6) -> np.ndarray:
    """(t, x, y) curves from (0, 0) to (1, 0), half bulging to y = +0.4, half to y = -0.4."""
    rows = []
    for i in range(n_demos):
        duration = 3.0 * rng.uniform(0.9, 1.1)
        t = np.arange(0.0, duration, 0.03)
        s = t / duration
        sign = 1.0 if i % 2 == 0 else -1.0
        y = sign * 0.4 * np.sin(np.pi * s) * rng.uniform(0.9, 1.1) + 0.01 * rng.normal(size=s.size)
        rows.append(np.column_stack([t, s, y]))
    return np.vstack(rows)


def kmeans_plus_plus(X: np.ndarray, k: int, rng: np.random.Generator, lloyd: int = 10) -> GaussianMixture:
    """A k-means-like start: k-means++ seeding, a few Lloyd steps, per-cluster covariances."""
    centres = [X[rng.integers(len(X))]]
    for _ in range(1, k):
        d2 = np.min(((X[:, None, :] - np.array(centres)[None]) ** 2).sum(-1), axis=1)
        centres.append(X[rng.choice(len(X), p=d2 / d2.sum())])
    centres = np.array(centres)
    for _ in range(lloyd):
        labels = np.argmin(((X[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
        centres = np.array([X[labels == j].mean(0) if np.any(labels == j) else centres[j] for j in range(k)])
    labels = np.argmin(((X[:, None, :] - centres[None]) ** 2).sum(-1), axis=1)
    covs = []
    for j in range(k):
        members = X[labels == j]
        cov = np.cov(members.T, bias=True) if len(members) > 1 else np.zeros((X.shape[1],) * 2)
        covs.append(cov + 1e-2 * np.eye(X.shape[1]))
    weights = np.bincount(labels, minlength=k) + 1.0
    return GaussianMixture(weights / weights.sum(), centres, np.array(covs))


# ------------------------------------------------------------------------------------------------
# densities (eq. 6-7)
# ------------------------------------------------------------------------------------------------


def test_log_component_densities_match_scipy(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=4, d=3)
    X = rng.normal(scale=3.0, size=(200, 3))
    expected = np.column_stack([multivariate_normal(mixture.means[k], mixture.covariances[k]).logpdf(X)
                                for k in range(4)])
    got = gmm.log_component_densities(X, mixture)
    assert got.shape == (200, 4)
    np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(gmm.log_density(X, mixture),
                               logsumexp(expected + np.log(mixture.weights), axis=1), rtol=1e-10, atol=1e-10)


def test_responsibilities_sum_to_one_even_far_from_every_component(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=3, d=2)
    X = np.vstack([rng.normal(size=(50, 2)), [[1e3, -1e3], [5e2, 5e2]]])  # far: exp(log N) underflows
    resp = gmm.responsibilities(X, mixture)
    assert resp.shape == (52, 3)
    assert np.all(np.isfinite(resp)) and np.all(resp >= 0)
    np.testing.assert_allclose(resp.sum(axis=1), 1.0, atol=1e-12)
    log_joint = gmm.log_component_densities(X, mixture) + np.log(mixture.weights)
    np.testing.assert_allclose(resp[:50], np.exp(log_joint[:50] - logsumexp(log_joint[:50], axis=1,
                                                                            keepdims=True)), atol=1e-12)


def test_zero_weight_component_is_allowed_and_ignored(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=2, d=2)
    padded = GaussianMixture(np.r_[mixture.weights, 0.0], np.vstack([mixture.means, [[9.0, 9.0]]]),
                             np.concatenate([mixture.covariances, np.eye(2)[None]]))
    X = rng.normal(size=(20, 2))
    np.testing.assert_allclose(gmm.log_density(X, padded), gmm.log_density(X, mixture), rtol=1e-12)
    assert np.all(gmm.responsibilities(X, padded)[:, 2] == 0.0)


# ------------------------------------------------------------------------------------------------
# EM (eq. 7-11) and the floor (step 3)
# ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("accelerate", [False, True])
def test_em_never_lowers_the_likelihood(rng: np.random.Generator, accelerate: bool) -> None:
    X = trajectories(rng)
    Z = (X - X.mean(0)) / X.std(0)
    start = kmeans_plus_plus(Z, 5, rng, lloyd=1)
    result = gmm.em(Z, start, max_iter=400, tol=1e-9, min_eigenvalue=1e-2, accelerate=accelerate)
    assert result.history.shape == (result.n_iter + 1,)
    assert np.all(np.diff(result.history) >= -1e-10)
    assert result.log_likelihood == result.history[-1]
    np.testing.assert_allclose(gmm.log_density(Z, result.mixture).mean(), result.log_likelihood, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(result.mixture.covariances) >= 1e-2 * (1 - 1e-9))


def test_accelerated_em_reaches_the_same_fixed_point_in_fewer_steps(rng: np.random.Generator) -> None:
    X = trajectories(rng)
    Z = (X - X.mean(0)) / X.std(0)
    start = kmeans_plus_plus(Z, 4, rng, lloyd=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        plain = gmm.em(Z, start, max_iter=3000, tol=1e-10, min_eigenvalue=1e-2)
    fast = gmm.em(Z, start, max_iter=3000, tol=1e-10, min_eigenvalue=1e-2, accelerate=True)
    assert fast.converged
    assert fast.n_iter < plain.n_iter
    assert fast.log_likelihood >= plain.log_likelihood - 1e-6


def test_m_step_matches_the_sample_moments_for_one_component(rng: np.random.Generator) -> None:
    X = rng.normal(size=(300, 3)) @ np.array([[2.0, 0.0, 0.0], [0.5, 1.0, 0.0], [0.0, 0.3, 0.2]])
    start = GaussianMixture(np.ones(1), X[:1], np.eye(3)[None])
    with pytest.warns(ConvergenceWarning):
        result = gmm.em(X, start, max_iter=1, min_eigenvalue=1e-12)
    np.testing.assert_allclose(result.mixture.means[0], X.mean(0), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(result.mixture.covariances[0], np.cov(X.T, bias=True), rtol=1e-10, atol=1e-14)
    assert result.mixture.weights[0] == 1.0
    again = gmm.em(X, result.mixture, max_iter=5, min_eigenvalue=1e-12)  # a fixed point: stops at once
    assert again.converged and again.n_iter == 1


def test_em_output_is_the_weighted_closed_form_for_two_components(rng: np.random.Generator) -> None:
    X = rng.normal(size=(80, 2))
    start = random_mixture(rng, k=2, d=2)
    resp = gmm.responsibilities(X, start)
    with pytest.warns(ConvergenceWarning):
        result = gmm.em(X, start, max_iter=1, min_eigenvalue=1e-12)
    totals = resp.sum(0)
    np.testing.assert_allclose(result.mixture.weights, totals / len(X), rtol=1e-12)  # eq. 9
    means = resp.T @ X / totals[:, None]  # eq. 10
    np.testing.assert_allclose(result.mixture.means, means, rtol=1e-10, atol=1e-12)
    for k in range(2):  # eq. 11
        centred = X - means[k]
        expected = (resp[:, k, None] * centred).T @ centred / totals[k]
        np.testing.assert_allclose(result.mixture.covariances[k], expected, rtol=1e-10, atol=1e-12)


@st.composite
def covariance_stacks(draw: st.DrawFn) -> np.ndarray:
    k = draw(st.integers(1, 4))
    d = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(k, d, d)))
    scales = 10.0 ** rng.uniform(-6, 2, size=(k, d))
    return (q * scales[:, None, :]) @ q.transpose(0, 2, 1)


@given(covs=covariance_stacks(), floor=st.floats(1e-4, 1.0))
def test_floor_eigenvalues_raises_only_what_is_below(covs: np.ndarray, floor: float) -> None:
    covs = 0.5 * (covs + covs.transpose(0, 2, 1))
    floored = gmm.floor_eigenvalues(covs, floor)
    before = np.linalg.eigvalsh(covs)
    after = np.linalg.eigvalsh(floored)
    scale = np.abs(before).max(axis=1, keepdims=True)
    assert np.all(after >= floor - 1e-12 * np.maximum(scale, 1.0))
    np.testing.assert_allclose(after, np.maximum(before, floor), atol=1e-10 * max(1.0, float(scale.max())))
    above = before[:, 0] > floor * (1 + 1e-6)
    assert np.array_equal(floored[above], covs[above])  # bit for bit


def test_floor_eigenvalues_keeps_eigenvectors_and_validates(rng: np.random.Generator) -> None:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    cov = (q * np.array([1e-6, 0.5, 2.0])) @ q.T
    floored = gmm.floor_eigenvalues(cov[None], 1e-2)[0]
    np.testing.assert_allclose(floored @ q[:, 0], 1e-2 * q[:, 0], atol=1e-14)
    np.testing.assert_allclose(floored @ q[:, 2], 2.0 * q[:, 2], atol=1e-13)
    with pytest.raises(ValueError, match="min_eigenvalue"):
        gmm.floor_eigenvalues(cov[None], 0.0)
    with pytest.raises(ValueError, match=re.escape("(K, D, D)")):
        gmm.floor_eigenvalues(cov, 1e-2)


# ------------------------------------------------------------------------------------------------
# elimination (step 4), merge (step 5), split (step 6)
# ------------------------------------------------------------------------------------------------


def test_annihilate_removes_tiny_components_and_renormalises(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=4, d=2)
    # D = 2: 2 + 3 = 5 parameters per component; S = 100 -> threshold 0.05
    weights = np.array([0.5, 0.04, 0.4, 0.06])
    mixture = GaussianMixture(weights, mixture.means, mixture.covariances)
    assert gmm.parameters_per_component(2) == 5
    reduced, removed = gmm.annihilate(mixture, 100)
    assert removed == (1,)
    np.testing.assert_allclose(reduced.weights, np.array([0.5, 0.4, 0.06]) / 0.96)
    np.testing.assert_array_equal(reduced.means, mixture.means[[0, 2, 3]])
    same, none = gmm.annihilate(mixture, 10_000)
    assert none == () and same is mixture


def test_annihilate_keeps_the_heaviest_when_every_component_is_too_small(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=3, d=3)  # 9 parameters each; S = 5 -> threshold 1.8 > every weight
    reduced, removed = gmm.annihilate(mixture, 5)
    heaviest = int(np.argmax(mixture.weights))
    assert reduced.n_components == 1 and len(removed) == 2 and heaviest not in removed
    np.testing.assert_array_equal(reduced.means[0], mixture.means[heaviest])
    assert reduced.weights[0] == 1.0


def mixture_moments(mixture: GaussianMixture) -> tuple[np.ndarray, np.ndarray]:
    mean = mixture.weights @ mixture.means
    spread = mixture.means - mean
    cov = np.einsum("k,kij->ij", mixture.weights, mixture.covariances) + np.einsum(
        "k,ki,kj->ij", mixture.weights, spread, spread)
    return mean, cov


def test_merge_fuses_two_identical_components(rng: np.random.Generator) -> None:
    base = random_mixture(rng, k=2, d=3)
    far = base.means[1] + 50.0
    mixture = GaussianMixture(np.array([0.3, 0.3, 0.4]), np.vstack([base.means[0], base.means[0], far]),
                              np.stack([base.covariances[0], base.covariances[0], base.covariances[1]]))
    distances = gmm.bhattacharyya_distances(mixture)
    assert distances[0, 1] == pytest.approx(0.0, abs=1e-12)
    assert distances[0, 2] > 10.0
    pairs = gmm.merge_candidates(mixture, threshold=0.1)
    assert pairs == ((0, 1),)
    merged = gmm.merge_components(mixture, pairs)
    assert merged.n_components == 2
    np.testing.assert_allclose(merged.weights, [0.6, 0.4])
    np.testing.assert_allclose(merged.means[0], base.means[0])
    np.testing.assert_allclose(merged.covariances[0], base.covariances[0], rtol=1e-12)
    X = rng.normal(size=(30, 3))
    np.testing.assert_allclose(gmm.log_density(X, merged), gmm.log_density(X, mixture), rtol=1e-12)


def test_merge_preserves_the_pair_moments_and_skips_distinct_pairs(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=3, d=2)
    merged = gmm.merge_components(mixture, [(2, 0)])
    assert merged.n_components == 2
    pair = GaussianMixture(mixture.weights[[0, 2]] / mixture.weights[[0, 2]].sum(), mixture.means[[0, 2]],
                           mixture.covariances[[0, 2]])
    mean, cov = mixture_moments(pair)
    np.testing.assert_allclose(merged.means[0], mean)
    np.testing.assert_allclose(merged.covariances[0], cov)
    np.testing.assert_allclose(mixture_moments(merged)[1], mixture_moments(mixture)[1], rtol=1e-10)
    separated = GaussianMixture(np.array([0.5, 0.5]), np.array([[0.0, 0.0], [3.0, 0.0]]),
                                np.stack([np.eye(2)] * 2))
    assert gmm.bhattacharyya_distances(separated)[0, 1] == pytest.approx(9.0 / 8.0)
    assert gmm.merge_candidates(separated, threshold=0.1) == ()
    with pytest.raises(ValueError, match="disjoint"):
        gmm.merge_components(mixture, [(0, 1), (1, 2)])


def test_bhattacharyya_distance_is_affine_invariant(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=3, d=3)
    scaled = gmm.affine_mixture(mixture, np.array([10.0, 0.1, 3.0]), np.array([5.0, -2.0, 0.0]))
    np.testing.assert_allclose(gmm.bhattacharyya_distances(scaled), gmm.bhattacharyya_distances(mixture),
                               rtol=1e-9, atol=1e-12)


def test_split_puts_children_near_the_parent_and_keeps_its_moments(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=3, d=3)
    split = gmm.split_component(mixture, 1, rng)
    assert split.n_components == 4
    np.testing.assert_array_equal(split.means[[0, 3]], mixture.means[[0, 2]])
    assert split.weights[1] == split.weights[2] == mixture.weights[1] / 2
    parent = GaussianMixture(np.ones(1), mixture.means[1:2], mixture.covariances[1:2])
    for child in (1, 2):
        white = np.linalg.solve(parent.cholesky[0], split.means[child] - parent.means[0])
        assert 0.5 - 1e-12 <= np.linalg.norm(white) <= 0.8 + 1e-12  # u sqrt(lambda) along the major axis
    children = GaussianMixture(np.array([0.5, 0.5]), split.means[1:3], split.covariances[1:3])
    mean, cov = mixture_moments(children)
    np.testing.assert_allclose(mean, parent.means[0], atol=1e-12)
    np.testing.assert_allclose(cov, parent.covariances[0], rtol=1e-10, atol=1e-12)
    eigenvalues, eigenvectors = gmm.principal_axes(parent)
    offset = split.means[1] - parent.means[0]
    np.testing.assert_allclose(abs(offset @ eigenvectors[0, :, 0]), np.linalg.norm(offset), rtol=1e-10)
    assert np.all(np.diff(eigenvalues[0]) <= 0)


def test_split_draws_from_the_generator_it_is_given(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=2, d=2)
    a = gmm.split_component(mixture, 0, np.random.default_rng(3))
    b = gmm.split_component(mixture, 0, np.random.default_rng(3))
    c = gmm.split_component(mixture, 0, np.random.default_rng(4))
    assert np.array_equal(a.means, b.means)
    assert not np.array_equal(a.means, c.means)


def test_split_divergence_prefers_the_bimodal_component(rng: np.random.Generator) -> None:
    gaussian = rng.normal(size=(600, 3)) * [1.0, 0.5, 0.5]
    bimodal = np.vstack([rng.normal(size=(300, 3)) * 0.3 + [1.5, 0.0, 0.0],
                         rng.normal(size=(300, 3)) * 0.3 - [1.5, 0.0, 0.0]]) + [20.0, 0.0, 0.0]
    X = np.vstack([gaussian, bimodal])
    fitted = []
    for part in (gaussian, bimodal):
        fitted.append((part.mean(0), np.cov(part.T, bias=True)))
    mixture = GaussianMixture(np.array([0.5, 0.5]), np.array([m for m, _ in fitted]),
                              np.array([c for _, c in fitted]))
    J = gmm.split_divergence(X, mixture)
    per_axis = gmm.split_divergence_axes(X, mixture)
    assert J.shape == (2,) and per_axis.shape == (2, 3)
    assert abs(J[0]) < 0.05  # a Gaussian sample: near zero after the bias correction
    assert J[1] > J[0] + 0.2
    assert int(np.argmax(per_axis[1])) == 0  # the bimodal axis is the major one


def test_split_divergence_of_a_component_without_samples_is_minus_infinity() -> None:
    mixture = GaussianMixture(np.array([0.5, 0.5]), np.array([[0.0], [100.0]]), np.ones((2, 1, 1)))
    J = gmm.split_divergence(np.linspace(-1.0, 1.0, 50)[:, None], mixture)
    assert np.isfinite(J[0]) and J[1] == -np.inf


# ------------------------------------------------------------------------------------------------
# fit_mixture (steps 1-8)
# ------------------------------------------------------------------------------------------------


def test_three_separated_blobs_give_three_components(rng: np.random.Generator) -> None:
    X = blobs(rng)
    fit = gmm.fit_mixture(X, rng=rng)
    assert fit.n_components == 3
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    order = np.argsort([np.argmin(np.linalg.norm(centres - m, axis=1)) for m in fit.mixture.means])
    np.testing.assert_allclose(fit.mixture.means[order], centres, atol=0.15)
    np.testing.assert_allclose(fit.mixture.weights, 1 / 3, atol=1e-3)


def test_one_elongated_blob_gives_one_component(rng: np.random.Generator) -> None:
    angle = 0.6
    rotation = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    X = (rng.normal(size=(600, 2)) * [5.0, 0.2]) @ rotation.T
    fit = gmm.fit_mixture(X, rng=rng)
    assert fit.n_components == 1
    np.testing.assert_allclose(fit.mixture.means[0], X.mean(0), atol=1e-12)
    # the sample covariance, floored in standardised units: the minor axis (correlation 0.997) is raised
    offset, scale = gmm.column_scaling(X)
    floored = gmm.floor_eigenvalues(np.cov(((X - offset) / scale).T, bias=True)[None], 1e-2)[0]
    np.testing.assert_allclose(fit.mixture.covariances[0], floored * np.outer(scale, scale), rtol=1e-9)


def test_two_routes_give_a_bimodal_density_across_the_routes(rng: np.random.Generator) -> None:
    X = two_routes(rng)
    fit = gmm.fit_mixture(X, rng=rng)
    assert fit.n_components >= 2
    t_mid = 1.5
    on_route = gmm.conditional_log_density(np.array([[0.5, 0.4], [0.5, -0.4]]), fit.mixture,
                                           np.array([t_mid, t_mid]))
    between = gmm.conditional_log_density(np.array([[0.5, 0.0]]), fit.mixture, np.array([t_mid]))
    assert np.all(on_route > between[0] + 3.0)  # > 20x more likely on either route than between them


def test_fit_is_not_worse_than_plain_em_from_a_kmeans_start(rng: np.random.Generator) -> None:
    X = trajectories(rng)
    fit = gmm.fit_mixture(X, rng=rng)
    offset, scale = gmm.column_scaling(X)
    Z = (X - offset) / scale
    plain = []
    for _ in range(5):
        start = kmeans_plus_plus(Z, fit.n_components, rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            result = gmm.em(Z, start, min_eigenvalue=1e-2)
        plain.append(gmm.log_density(X, gmm.affine_mixture(result.mixture, scale, offset)).mean())
    assert fit.log_likelihood >= np.median(plain) - 0.05  # nats per sample


def test_fit_returns_the_best_mixture_by_its_criterion(rng: np.random.Generator) -> None:
    X = trajectories(rng)
    seen = []
    fit = gmm.fit_mixture(X, rng=rng, callback=seen.append)
    assert [p.iteration for p in seen] == list(range(1, len(seen) + 1))
    assert len(fit.history) == len(seen) and fit.moves == tuple(p.move for p in seen)
    assert fit.criterion == min(p.criterion for p in fit.history)
    assert fit.history[fit.best_iteration - 1].criterion == fit.criterion
    assert fit.criterion_name == "bic"
    assert fit.criterion == pytest.approx(gmm.bic(X, fit.mixture), rel=1e-12)
    assert fit.log_likelihood == pytest.approx(gmm.log_density(X, fit.mixture).mean(), rel=1e-12)
    assert fit.n_components == fit.mixture.n_components
    assert fit.stop_reason in {"max_outer", "patience", "exhausted", "no move"}
    assert seen[0].n_components == 1 and "split 0" in seen[0].move
    assert all(p.best_criterion <= p.criterion for p in seen)


def test_fit_runs_every_outer_iteration_without_patience_or_reverts(rng: np.random.Generator) -> None:
    X = rng.uniform(size=(400, 2))  # room for a split at every iteration
    fit = gmm.fit_mixture(X, rng=rng, max_outer=10, patience=None, revert_worse=False)
    assert len(fit.history) == 10 and fit.stop_reason == "max_outer"
    assert [p.n_components for p in fit.history[:4]] == [1, 2, 3, 4]  # the paper's loop keeps splitting
    assert fit.history[-1].move == "none"  # no split on the last iteration
    assert fit.criterion == min(p.criterion for p in fit.history)


def test_fit_with_bic(rng: np.random.Generator) -> None:
    X = blobs(rng, n_per=80)
    fit = gmm.fit_mixture(X, rng=rng, criterion="bic")
    assert fit.criterion_name == "bic" and fit.n_components == 3
    assert fit.criterion == pytest.approx(gmm.bic(X, fit.mixture), rel=1e-12)


def test_fit_is_deterministic_for_a_seeded_generator() -> None:
    X = trajectories(np.random.default_rng(11))
    a = gmm.fit_mixture(X, rng=np.random.default_rng(5))
    b = gmm.fit_mixture(X, rng=np.random.default_rng(5))
    for name in ("weights", "means", "covariances"):
        assert np.array_equal(getattr(a.mixture, name), getattr(b.mixture, name))
    assert a.moves == b.moves and a.criterion == b.criterion
    # known good cost (571 EM steps in 18 outer iterations when written): a slower change shows up here
    assert sum(p.em_iterations for p in a.history) <= 700


def test_fit_does_not_depend_on_column_units(rng: np.random.Generator) -> None:
    X = blobs(rng, n_per=80)
    scale = np.array([1000.0, 0.001])
    a = gmm.fit_mixture(X, rng=np.random.default_rng(2))
    b = gmm.fit_mixture(X * scale, rng=np.random.default_rng(2))
    assert a.n_components == b.n_components
    np.testing.assert_allclose(b.mixture.means, a.mixture.means * scale, rtol=1e-6)
    np.testing.assert_allclose(b.mixture.weights, a.mixture.weights, rtol=1e-6)


def test_fit_handles_a_constant_column_and_one_feature(rng: np.random.Generator) -> None:
    X = np.column_stack([rng.normal(size=200), np.full(200, 0.25)])
    fit = gmm.fit_mixture(X, rng=rng)
    np.testing.assert_allclose(fit.mixture.means[:, 1], 0.25)
    np.testing.assert_allclose(fit.mixture.covariances[:, 1, 1], 1e-2)  # the floor, std of 1 in that column
    one = np.r_[rng.normal(-4, 1, 300), rng.normal(4, 1, 300)][:, None]
    assert gmm.fit_mixture(one, rng=rng).n_components == 2
    tiny = gmm.fit_mixture(rng.normal(size=(5, 4)), rng=rng)  # fewer samples than parameters
    assert tiny.n_components == 1 and tiny.stop_reason == "no move"


def test_fit_warns_when_em_runs_out_of_iterations(rng: np.random.Generator) -> None:
    X = blobs(rng, n_per=50)
    with pytest.warns(ConvergenceWarning, match="max_em=1"):
        fit = gmm.fit_mixture(X, rng=rng, max_em=1, max_outer=4)
    assert not fit.converged
    with pytest.warns(ConvergenceWarning, match="max_iter=2"):
        result = gmm.em(X, random_mixture(rng, k=2, d=2), max_iter=2, tol=0.0)
    assert not result.converged and result.n_iter == 2


def test_fit_validates_its_options(rng: np.random.Generator) -> None:
    X = blobs(rng, n_per=20)
    with pytest.raises(ValueError, match="criterion"):
        gmm.fit_mixture(X, rng=rng, criterion="aic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="patience"):
        gmm.fit_mixture(X, rng=rng, patience=0)
    with pytest.raises(ValueError, match=">= 2 samples"):
        gmm.fit_mixture(X[:1], rng=rng)
    with pytest.raises(ValueError, match="non-finite"):
        gmm.fit_mixture(np.where(X > 5, np.nan, X), rng=rng)


# ------------------------------------------------------------------------------------------------
# GaussianMixture validation
# ------------------------------------------------------------------------------------------------


def test_mixture_is_read_only_float64_with_cached_factors(rng: np.random.Generator) -> None:
    mixture = GaussianMixture([0.25, 0.75], [[0, 0], [1, 1]], [np.eye(2), 2 * np.eye(2)])
    assert mixture.means.dtype == np.float64 and not mixture.means.flags.writeable
    assert mixture.n_components == 2 and mixture.n_features == 2
    assert mixture.cholesky is mixture.cholesky and not mixture.cholesky.flags.writeable
    np.testing.assert_allclose(mixture.log_determinants, [0.0, 2 * np.log(2.0)])
    np.testing.assert_allclose(mixture.precision_cholesky[1], np.eye(2) / np.sqrt(2.0))


@pytest.mark.parametrize(("weights", "means", "covs", "message"), [
    ([0.5, 0.4], [[0.0], [1.0]], [[[1.0]], [[1.0]]], "`weights` must sum to 1 (within 1e-09), got 0.9"),
    ([1.5, -0.5], [[0.0], [1.0]], [[[1.0]], [[1.0]]], "`weights` must be >= 0, got -0.5 at component 1"),
    ([1.0], [[0.0, 0.0]], [[[1.0, 0.0], [0.0, -1.0]]], "`covariances[0]` must be positive definite"),
    ([1.0], [[0.0, 0.0]], [[[1.0, 0.5], [0.0, 1.0]]], "`covariances[0]` must be symmetric"),
    ([0.5, 0.5], [[0.0, 0.0]], [[[1.0, 0.0], [0.0, 1.0]]], "mixture shapes disagree"),
    ([1.0], [0.0, 0.0], [[[1.0, 0.0], [0.0, 1.0]]], "`means` must have 2 dimension(s)"),
    ([1.0], [[np.nan]], [[[1.0]]], "`means` has non-finite values"),
])
def test_mixture_validation_messages(weights: object, means: object, covs: object, message: str) -> None:
    with pytest.raises(ValueError, match=re.escape(message)):
        GaussianMixture(weights, means, covs)  # type: ignore[arg-type]


def test_density_inputs_are_checked(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=2, d=3)
    with pytest.raises(ValueError, match="has 2 features but the mixture has 3"):
        gmm.log_density(np.zeros((4, 2)), mixture)
    with pytest.raises(ValueError, match="2-D array"):
        gmm.log_density(np.zeros(3), mixture)


# ------------------------------------------------------------------------------------------------
# conditioning and regression
# ------------------------------------------------------------------------------------------------


def test_regress_matches_the_conditional_gaussian_for_one_component(rng: np.random.Generator) -> None:
    a = rng.normal(size=(4, 4))
    cov = a @ a.T + 0.5 * np.eye(4)
    mean = rng.normal(size=4)
    mixture = GaussianMixture(np.ones(1), mean[None], cov[None])
    inputs = rng.normal(size=(7, 2))
    got_mean, got_cov = gmm.regress(mixture, inputs, input_dims=(0, 2))
    i, o = [0, 2], [1, 3]
    gain = cov[np.ix_(o, i)] @ np.linalg.inv(cov[np.ix_(i, i)])
    expected_mean = mean[o] + (inputs - mean[i]) @ gain.T
    expected_cov = cov[np.ix_(o, o)] - gain @ cov[np.ix_(i, o)]
    np.testing.assert_allclose(got_mean, expected_mean, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(got_cov, np.broadcast_to(expected_cov, (7, 2, 2)), rtol=1e-10, atol=1e-12)


def test_condition_agrees_with_joint_over_marginal(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=3, d=3)
    t = 0.7
    conditional = gmm.condition(mixture, [t], input_dims=(0,))
    assert conditional.n_features == 2
    outputs = rng.normal(size=(25, 2))
    np.testing.assert_allclose(gmm.log_density(outputs, conditional),
                               gmm.conditional_log_density(outputs, mixture, np.full(25, t)), rtol=1e-9)
    mean, cov = gmm.regress(mixture, np.array([t]))
    moments = mixture_moments(conditional)
    np.testing.assert_allclose(mean[0], moments[0], rtol=1e-10)
    np.testing.assert_allclose(cov[0], moments[1], rtol=1e-10)


def test_regress_follows_the_mean_path_of_the_demonstrations(rng: np.random.Generator) -> None:
    demos = [trajectories(rng, n_demos=1) for _ in range(5)]
    fit = gmm.fit_mixture(np.vstack(demos), rng=rng)
    times = np.linspace(0.2, 2.0, 7)  # every demonstration lasts >= 2.4 s
    mean, cov = gmm.regress(fit.mixture, times)
    assert mean.shape == (7, 3) and cov.shape == (7, 3, 3)
    demo_mean = np.mean([[np.interp(times, d[:, 0], d[:, c]) for c in (1, 2, 3)] for d in demos], axis=0).T
    np.testing.assert_allclose(mean, demo_mean, atol=0.03)  # amplitudes are 0.3 and 0.2
    assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_sample_reproduces_the_mixture_moments(rng: np.random.Generator) -> None:
    mixture = random_mixture(rng, k=2, d=2)
    draws = gmm.sample(mixture, 400_000, rng)
    mean, cov = mixture_moments(mixture)
    np.testing.assert_allclose(draws.mean(0), mean, atol=0.05)
    np.testing.assert_allclose(np.cov(draws.T), cov, rtol=0.05, atol=0.05)


def test_mixture_from_responsibilities_is_the_weighted_moments_floored() -> None:
    rng = np.random.default_rng(7)
    X = rng.normal(size=(200, 3))
    resp = rng.dirichlet(np.ones(2), size=200)
    got = gmm.mixture_from_responsibilities(X, resp, min_eigenvalue=1e-3)
    for k in range(2):
        w = resp[:, k]
        mean = w @ X / w.sum()
        np.testing.assert_allclose(got.means[k], mean, rtol=1e-12)
        np.testing.assert_allclose(got.covariances[k], np.cov(X.T, aweights=w, bias=True), rtol=1e-10)
    np.testing.assert_allclose(got.weights, resp.sum(axis=0) / 200, rtol=1e-12)
    with pytest.raises(ValueError, match="weight on every component"):
        gmm.mixture_from_responsibilities(X, np.column_stack([np.ones(200), np.zeros(200)]), min_eigenvalue=1e-3)


# --- keep="last": section 2.1.4 as written keeps the last mixture -----------------------------------


def _three_blobs(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal(size=(150, 2)), rng.normal(size=(150, 2)) + [4, 0],
                      rng.normal(size=(150, 2)) + [0, 5]])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_papers_loop_keeps_the_last_mixture_not_the_best(seed: int) -> None:
    X = _three_blobs(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        last = gmm.fit_mixture(X, rng=np.random.default_rng(seed), max_outer=20, patience=None,
                               revert_worse=False, keep="last")
        best = gmm.fit_mixture(X, rng=np.random.default_rng(seed), max_outer=20, patience=None,
                               revert_worse=False)
    assert len(last.history) == 20 and last.stop_reason == "max_outer"  # every iteration runs
    assert [p.criterion for p in last.history] == [p.criterion for p in best.history]  # the same search
    final = last.history[-1]
    assert last.best_iteration == 20 and last.n_components == final.n_components
    assert last.criterion == final.criterion
    assert float(np.mean(gmm.log_density(X, last.mixture))) == pytest.approx(final.log_likelihood, rel=1e-12)
    # the default keeps the best criterion seen, which the paper's loop does not
    assert best.criterion == min(p.criterion for p in best.history)
    assert best.best_iteration < 20 and best.n_components != last.n_components


def test_keep_last_refuses_what_chooses_among_iterations() -> None:
    X = _three_blobs(0)
    with pytest.raises(ValueError, match="keep='last'"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), keep="last", groups=np.repeat([0, 1, 2], 150))
    with pytest.raises(ValueError, match="keep='last'"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), keep="last", covariance="select")
    with pytest.raises(ValueError, match="`keep` must be 'best' or 'last'"):
        gmm.fit_mixture(X, rng=np.random.default_rng(0), keep="first")  # type: ignore[arg-type]
