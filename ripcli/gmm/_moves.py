r"""The starts and moves of the split/merge search: steps 1, 4, 5 and 6 of section 2.1.4 (eq. 12).

Step 1, the start: :func:`initial_mixture` (and :func:`kmeans_mixture` for the sizes the search did
not reach); step 4, elimination: :func:`annihilate`; step 5, merge: :func:`bhattacharyya_distances`,
:func:`merge_candidates`, :func:`merge_components`; step 6, split: the divergence J(k) of eq. 12
between a component's samples and its own density (:func:`split_divergence_axes`,
:func:`split_divergence`, :func:`splittable_axes`) and the moment-preserving :func:`split_component`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray
from ripcli.gmm._floor import regularised_scatter
from ripcli.gmm._mixture import GaussianMixture, check_samples, inverse_lower, parameters_per_component

SPLIT_RADIUS = 2.0  # Mahalanobis radius of the points that enter eq. 12 ("within two standard deviations")
SPLIT_SCALE = (0.5, 0.8)  # children sit at mu +- u sqrt(lambda) v, u ~ U(SPLIT_SCALE)


def initial_mixture(X: FloatArray, rng: np.random.Generator, *,
                    min_eigenvalue: float | FloatArray) -> GaussianMixture:
    """Step 1: one component with its mean at a random sample and the data covariance (floored)."""
    samples = check_samples(X)
    centred = samples - samples.mean(axis=0)
    covariance = regularised_scatter((centred.T @ centred / len(samples))[None], None, min_eigenvalue)
    mean = samples[int(rng.integers(len(samples)))]
    return GaussianMixture(np.ones(1), mean[None, :], covariance)


def kmeans_mixture(X: FloatArray, n_components: int, rng: np.random.Generator, *,
                   min_eigenvalue: float | FloatArray) -> GaussianMixture:
    """A start of ``n_components`` components from k-means (``scipy.cluster.vq.kmeans2``, k-means++
    seeding from ``rng``): each cluster's share, mean and covariance (floored, step 3).

    The usual start of EM at a given size (scikit-learn's default); :func:`fit_mixture` uses it for
    the sizes beyond those its split/merge search reached. A cluster left with fewer than 2 rows is
    dropped, so the start may hold fewer components.
    """
    from scipy.cluster.vq import kmeans2  # here, not at import: scipy costs ~0.3 s (see split_divergence)

    samples = check_samples(X)
    if not 1 <= n_components <= len(samples):
        raise ValueError(f"`n_components` must be in [1, {len(samples)}], got {n_components}.")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "One of the clusters is empty": dropped below
        _, labels = kmeans2(samples, n_components, minit="++", seed=rng)
    counts = np.bincount(labels, minlength=n_components)
    kept = np.flatnonzero(counts >= 2)
    means = np.array([samples[labels == k].mean(axis=0) for k in kept])
    d = samples.shape[1]
    scatter = np.array([np.cov(samples[labels == k].T, bias=True) for k in kept]).reshape(len(kept), d, d)
    return GaussianMixture(counts[kept] / counts[kept].sum(), means, regularised_scatter(scatter, None, min_eigenvalue))


def annihilate(mixture: GaussianMixture, n_samples: float) -> tuple[GaussianMixture, tuple[int, ...]]:
    """Step 4: destroy every component with pi_i < K/S, K = :func:`parameters_per_component`.

    A component that explains fewer samples than it has parameters cannot have a covariance estimated
    from its data. The survivors' weights are renormalised. If every component falls below the
    threshold (S < K), the heaviest one survives: a mixture needs a component.
    ``n_samples`` is S, the number of independent observations (``fit_mixture``'s ``n_effective``);
    it need not be an integer. Returns the new mixture and the removed indices (ascending).
    """
    if not (math.isfinite(n_samples) and n_samples >= 1):
        raise ValueError(f"`n_samples` must be a number >= 1, got {n_samples!r}.")
    threshold = parameters_per_component(mixture.n_features) / n_samples
    keep = mixture.weights >= threshold
    if not keep.any():
        keep[int(np.argmax(mixture.weights))] = True
    removed = tuple(int(i) for i in np.flatnonzero(~keep))
    if not removed:
        return mixture, ()
    weights = mixture.weights[keep]
    return GaussianMixture(weights / weights.sum(), mixture.means[keep], mixture.covariances[keep]), removed


def bhattacharyya_distances(mixture: GaussianMixture) -> FloatArray:
    r"""Bhattacharyya distance between every pair of components, shape (K, K), zero diagonal.

    D_B = 1/8 d^T Sigma^{-1} d + 1/2 log(det Sigma / sqrt(det Sigma_i det Sigma_j)),
    d = mu_i - mu_j, Sigma = (Sigma_i + Sigma_j) / 2. The first term measures how near the means are
    (in units of the pair's average spread), the second how different the covariances are; exp(-D_B)
    is the overlap integral of the two densities. D_B is invariant to any affine change of coordinates,
    so the merge test does not depend on the units of the columns.
    """
    covs = mixture.covariances
    average = 0.5 * (covs[:, None] + covs[None, :])
    chol = np.linalg.cholesky(average)
    diff = mixture.means[:, None, :] - mixture.means[None, :, :]
    k, d = mixture.means.shape
    white = np.matmul(inverse_lower(chol.reshape(k * k, d, d)), diff.reshape(k * k, d, 1)).reshape(k, k, d)
    log_det_average = 2.0 * np.log(np.diagonal(chol, axis1=2, axis2=3)).sum(axis=2)
    log_dets = mixture.log_determinants
    distances = (np.einsum("ijd,ijd->ij", white, white) / 8.0
                 + 0.5 * (log_det_average - 0.5 * (log_dets[:, None] + log_dets[None, :])))
    np.fill_diagonal(distances, 0.0)
    return np.maximum(distances, 0.0)  # >= 0 in exact arithmetic; clip rounding


def merge_candidates(mixture: GaussianMixture, threshold: float = 0.1) -> tuple[tuple[int, int], ...]:
    """Step 5's test: disjoint pairs (i < j) with Bhattacharyya distance < ``threshold``, closest first.

    Greedy: the closest pair is taken, its members leave the pool, and so on. The default 0.1 (overlap
    exp(-0.1) = 0.90) fuses two components of equal covariance whose means are less than 0.9 standard
    deviations apart, or two with equal means whose variances along one axis differ by less than ~3.7x.
    """
    if not (math.isfinite(threshold) and threshold >= 0):
        raise ValueError(f"`merge_threshold` must be a finite number >= 0, got {threshold!r}.")
    distances = bhattacharyya_distances(mixture)
    i_upper, j_upper = np.triu_indices(mixture.n_components, k=1)
    order = np.argsort(distances[i_upper, j_upper], kind="stable")
    taken: set[int] = set()
    pairs: list[tuple[int, int]] = []
    for index in order:
        i, j = int(i_upper[index]), int(j_upper[index])
        if distances[i, j] >= threshold:
            break
        if i not in taken and j not in taken:
            pairs.append((i, j))
            taken.update((i, j))
    return tuple(pairs)


def merge_components(mixture: GaussianMixture, pairs: Sequence[tuple[int, int]]) -> GaussianMixture:
    r"""Step 5: fuse each pair (i, j) into one moment-matched component at index min(i, j).

    pi = pi_i + pi_j, mu = (pi_i mu_i + pi_j mu_j) / pi,
    Sigma = sum_{c in i,j} pi_c (Sigma_c + (mu_c - mu)(mu_c - mu)^T) / pi: the pair's own mean and
    covariance, so the fused component is positive definite whenever its parents are.
    """
    members = [index for pair in pairs for index in pair]
    k = mixture.n_components
    if any(not 0 <= index < k for index in members) or len(set(members)) != len(members):
        raise ValueError(f"merge pairs must be disjoint component indices in [0, {k}), got {list(pairs)}.")
    weights = mixture.weights.copy()
    means = mixture.means.copy()
    covs = mixture.covariances.copy()
    drop = []
    for i, j in pairs:
        keep, gone = min(i, j), max(i, j)
        total = weights[i] + weights[j]
        share = np.array([0.5, 0.5]) if total == 0 else np.array([weights[i], weights[j]]) / total
        mean = share[0] * means[i] + share[1] * means[j]
        spread = [covs[c] + np.outer(means[c] - mean, means[c] - mean) for c in (i, j)]
        covs[keep] = share[0] * spread[0] + share[1] * spread[1]
        means[keep] = mean
        weights[keep] = total
        drop.append(gone)
    kept = np.setdiff1d(np.arange(k), drop)
    covs = 0.5 * (covs + covs.transpose(0, 2, 1))
    return GaussianMixture(weights[kept] / weights[kept].sum(), means[kept], covs[kept])


def principal_axes(mixture: GaussianMixture) -> tuple[FloatArray, FloatArray]:
    """Eigen-decomposition of each covariance, largest first.

    Returns (eigenvalues (K, D) descending, eigenvectors (K, D, D) with axis a in column [:, :, a]).
    """
    eigenvalues, eigenvectors = np.linalg.eigh(mixture.covariances)
    return eigenvalues[:, ::-1].copy(), eigenvectors[:, :, ::-1].copy()


def _histogram_bins(count: int) -> int:
    """Rice's rule, ceil(2 n^(1/3)), at least 3: the n^(1/3) growth of the optimal histogram resolution
    (Scott; Freedman and Diaconis) with enough bins to show a dip between two modes."""
    return max(3, math.ceil(2.0 * count ** (1.0 / 3.0)))


def _truncated_marginal(centres: FloatArray, n_features: int) -> FloatArray:
    r"""Probability of each bin for one whitened coordinate of N(0, I_D) restricted to |z| < 2.

    The other D-1 coordinates contribute chi^2_{D-1} <= 4 - c^2, so the marginal is
    phi(c) F_{chi^2_{D-1}}(4 - c^2); evaluated at bin centres and renormalised over the bins.
    """
    from scipy import special  # here, not at import: recognition never splits, and scipy costs ~0.3 s

    density = np.exp(-0.5 * centres**2)  # the constant of phi cancels in the renormalisation
    if n_features > 1:  # chi^2_nu cdf at x is the regularised lower incomplete gamma P(nu/2, x/2)
        density = density * special.gammainc(0.5 * (n_features - 1), 0.5 * (SPLIT_RADIUS**2 - centres**2))
    return density / density.sum()


def split_divergence_axes(X: FloatArray, mixture: GaussianMixture) -> FloatArray:
    r"""Eq. 12 per component and principal axis, shape (K, D) (axes ordered as :func:`principal_axes`).

    For component k, the samples within Mahalanobis distance 2 ("within two standard deviations") are
    mapped to whitened principal coordinates z = Lambda^{-1/2} V^T (x - mu). On each axis a, f is the
    histogram of z_a on [-2, 2] with ceil(2 m^(1/3)) bins (m samples), p the component's own density
    for the same selection (the Gaussian marginal restricted to the ball, at bin centres, renormalised),
    and J_a = sum over non-empty bins f log(f / p) - (occupied - 1) / (2 m). The last term removes the
    plug-in estimator's upward bias (Miller-Madow), so sparsely covered components do not look
    non-Gaussian from sampling noise alone. One-dimensional histograms are used because a joint
    histogram in D = 3-4 dimensions would have more bins than a component has samples. A component with
    fewer than 2 samples inside gets -inf (no evidence).
    """
    samples = check_samples(X, mixture.n_features)
    eigenvalues, eigenvectors = principal_axes(mixture)
    k_count, d = mixture.means.shape
    white = np.matmul(samples[None, :, :] - mixture.means[:, None, :], eigenvectors)
    white /= np.sqrt(eigenvalues)[:, None, :]
    inside = np.einsum("knd,knd->kn", white, white) < SPLIT_RADIUS**2
    divergences = np.full((k_count, d), -np.inf)
    for k in range(k_count):
        points = white[k, inside[k]]
        m = len(points)
        if m < 2:
            continue
        bins = _histogram_bins(m)
        width = 2.0 * SPLIT_RADIUS / bins
        centres = -SPLIT_RADIUS + width * (np.arange(bins) + 0.5)
        p = _truncated_marginal(centres, d)
        index = np.clip(((points + SPLIT_RADIUS) / width).astype(np.int64), 0, bins - 1)
        counts = np.bincount((index + bins * np.arange(d)).ravel(), minlength=bins * d).reshape(d, bins)
        f = counts / m
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(counts > 0, f * np.log(f / p), 0.0)
        divergences[k] = terms.sum(axis=1) - ((counts > 0).sum(axis=1) - 1) / (2.0 * m)
    return divergences


def splittable_axes(mixture: GaussianMixture, min_eigenvalue: float | FloatArray = 0.0) -> NDArray[np.bool_]:
    """Which principal axes (K, D) can be split: the children's variance along the axis,
    lambda (1 - u^2), stays >= ``min_eigenvalue`` for every u of :func:`split_component`.

    An axis at (or near) the eigenvalue floor holds data thinner than the floor allows; its histogram
    looks far from Gaussian, but splitting along it cannot help, so it is left out.
    """
    eigenvalues, eigenvectors = principal_axes(mixture)
    if np.ndim(min_eigenvalue) == 0:
        along = min_eigenvalue
    else:  # a per-feature floor diag(f) along axis v is v^T diag(f) v
        along = np.einsum("kda,d->ka", eigenvectors**2, np.asarray(min_eigenvalue, dtype=np.float64))
    return eigenvalues * (1.0 - SPLIT_SCALE[1] ** 2) >= along


def split_divergence(X: FloatArray, mixture: GaussianMixture, *,
                     min_eigenvalue: float | FloatArray = 0.0) -> FloatArray:
    """J(k) of eq. 12, shape (K,): the sum of :func:`split_divergence_axes` over the component's
    :func:`splittable_axes` (all axes when ``min_eigenvalue`` is 0); -inf when none counts."""
    per_axis = split_divergence_axes(X, mixture)
    usable = splittable_axes(mixture, min_eigenvalue) & np.isfinite(per_axis)
    total = np.where(usable, per_axis, 0.0).sum(axis=1)
    return np.where(usable.any(axis=1), total, -np.inf)


def split_component(mixture: GaussianMixture, k: int, rng: np.random.Generator, *,
                    axis: int = 0) -> GaussianMixture:
    r"""Step 6: replace component k by two children placed randomly near it, at indices k and k + 1.

    Along principal axis ``axis`` (0 = largest eigenvalue lambda, eigenvector v), with u ~ U(0.5, 0.8):
    mu_{1,2} = mu +- u sqrt(lambda) v, Sigma_child = Sigma - u^2 lambda v v^T, pi_child = pi / 2.
    The pair keeps the parent's weight, mean and covariance (a moment-preserving split), and the
    children's covariance stays positive definite because u < 1.
    """
    if not 0 <= k < mixture.n_components:
        raise ValueError(f"split component index must be in [0, {mixture.n_components}), got {k}.")
    if not 0 <= axis < mixture.n_features:
        raise ValueError(f"split axis must be in [0, {mixture.n_features}), got {axis}.")
    eigenvalues, eigenvectors = principal_axes(mixture)
    lam, v = eigenvalues[k, axis], eigenvectors[k, :, axis]
    u = rng.uniform(*SPLIT_SCALE)
    offset = u * math.sqrt(lam) * v
    child_cov = mixture.covariances[k] - (u * u * lam) * np.outer(v, v)
    child_cov = 0.5 * (child_cov + child_cov.T)
    weights = np.concatenate([mixture.weights[:k], [mixture.weights[k] / 2] * 2, mixture.weights[k + 1 :]])
    means = np.concatenate([mixture.means[:k], [mixture.means[k] + offset, mixture.means[k] - offset],
                            mixture.means[k + 1 :]])
    covs = np.concatenate([mixture.covariances[:k], [child_cov, child_cov], mixture.covariances[k + 1 :]])
    return GaussianMixture(weights, means, covs)
