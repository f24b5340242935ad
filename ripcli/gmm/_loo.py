r"""Leave-one-group-out refits by downdating the M-step's sufficient statistics (eq. 8, 10, 11).

A group is one demonstration's rows. :func:`group_statistics` sums, per group, the responsibility-
weighted counts, first and second moments of one mixture; :func:`downdated_m_step` is the M-step
(eq. 8-11, then step 3's floor) on every group but one, from those totals in O(K D^2) instead of a
pass over the data. :func:`held_out_log_likelihood` and :func:`held_out_by_group` score each group
under the mixture refitted without it: the leave-one-group-out selection of ``fit_mixture``
(``groups``) and characterisation's choice of normalisation; calibration's leave-one-out refits
by :func:`downdated_m_step` (docs/design.md, "Speed").
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray
from ripcli.gmm._em import em_arrays
from ripcli.gmm._floor import check_floor, regularised_scatter
from ripcli.gmm._mixture import (
    GaussianMixture,
    block_masks,
    check_samples,
    inverse_lower,
    log_density,
    log_gaussians,
    logsumexp0,
    mixture_blocks,
    responsibilities,
    safe_log_weights,
)


@dataclass(frozen=True, eq=False)
class GroupStatistics:
    """The M-step's sufficient statistics (eq. 8, 10, 11) per group of rows, under one mixture's
    responsibilities: what :func:`downdated_m_step` subtracts a held-out group from.

    mixture : GaussianMixture           whose responsibilities (eq. 7) weigh the rows
    counts : ndarray (G, K)             sum_j p_kj over the group's rows
    sums : ndarray (G, K, D)            sum_j p_kj (x_j - mu_k)
    scatters : ndarray (G, K, D, D)     sum_j p_kj (x_j - mu_k)(x_j - mu_k)^T
    Centred at the mixture's own means mu_k, so removing a group cancels nothing large.
    """

    mixture: GaussianMixture
    counts: FloatArray
    sums: FloatArray
    scatters: FloatArray


def group_statistics(X: FloatArray, mixture: GaussianMixture, groups: Sequence[int]) -> GroupStatistics:
    """Responsibilities of ``mixture`` on X (S, D), once, summed per group (``groups``: a label
    0..G-1 per row)."""
    samples = check_samples(X, mixture.n_features)
    labels = np.asarray(groups, dtype=np.int64)
    if labels.shape != (len(samples),) or labels.min() < 0:
        raise ValueError(f"`groups` must hold one label >= 0 per row ({len(samples)}), got shape {labels.shape}.")
    return label_statistics(samples, mixture, labels, responsibilities(samples, mixture))


def _block_size(labels: NDArray[np.int64]) -> int | None:
    """m when the rows are G contiguous blocks of m rows in label order (labels 0, .., 0, 1, .., G-1;
    the pipeline stacks every piece's resampled rows so), else None."""
    n_groups = int(labels.max()) + 1
    size = len(labels) // n_groups
    return size if np.array_equal(labels, np.repeat(np.arange(n_groups), size)) else None


def label_statistics(samples: FloatArray, mixture: GaussianMixture, labels: NDArray[np.int64],
                      resp: FloatArray) -> GroupStatistics:
    """group_statistics from the responsibilities ``resp`` (S, K) the caller already has."""
    centred = samples[None, :, :] - mixture.means[:, None, :]       # (K, S, D)
    weighted = resp.T[:, :, None] * centred                         # (K, S, D)
    n_groups = int(labels.max()) + 1
    k, d = mixture.means.shape
    size = _block_size(labels)
    if size is not None:  # equal contiguous blocks (the pipeline's rows): every group in one call, with the
        # loop's arithmetic: numpy sums along a non-last axis row by row, in order, and a batched matmul is
        # one BLAS product per matrix of the same layout (checked bit for bit against the loop below)
        blocked = weighted.reshape(k, n_groups, size, d)
        counts = resp.reshape(n_groups, size, k).sum(axis=1)
        sums = np.ascontiguousarray(blocked.sum(axis=2).transpose(1, 0, 2))
        scatters = np.matmul(blocked.transpose(0, 1, 3, 2), centred.reshape(k, n_groups, size, d))
        return GroupStatistics(mixture, counts, sums, np.ascontiguousarray(scatters.transpose(1, 0, 2, 3)))
    counts = np.zeros((n_groups, k))
    sums = np.zeros((n_groups, k, d))
    scatters = np.zeros((n_groups, k, d, d))
    for g in range(n_groups):
        rows = labels == g
        counts[g] = resp[rows].sum(axis=0)
        sums[g] = weighted[:, rows].sum(axis=1)
        scatters[g] = np.matmul(weighted[:, rows].transpose(0, 2, 1), centred[:, rows])
    return GroupStatistics(mixture, counts, sums, scatters)


def group_rows(samples: FloatArray, labels: NDArray[np.int64]) -> tuple[FloatArray, int] | None:
    """Each group's rows transposed, (G, D, m), when the groups are equal contiguous blocks of m rows
    (:func:`_block_size`), with m; else None. Each group's (D, m) is C-contiguous, as its own copy."""
    size = _block_size(labels)
    if size is None:
        return None
    return np.ascontiguousarray(samples.reshape(-1, size, samples.shape[1]).transpose(0, 2, 1)), size


def remaining_moments(statistics: GroupStatistics) -> tuple[FloatArray, FloatArray, FloatArray]:
    """For every group g at once, per component, the responsibility-weighted count (G, K), mean (G, K, D)
    and unfloored covariance (G, K, D, D) of all groups but g. A component with no responsibility left
    keeps the mixture's mean and covariance (count 0)."""
    totals = statistics.counts.sum(axis=0) - statistics.counts
    empty = totals <= 0.0
    safe = np.where(empty, 1.0, totals)
    shift = (statistics.sums.sum(axis=0) - statistics.sums) / safe[:, :, None]
    scatter = (statistics.scatters.sum(axis=0) - statistics.scatters) / safe[:, :, None, None] \
        - shift[:, :, :, None] * shift[:, :, None, :]
    scatter = 0.5 * (scatter + scatter.transpose(0, 1, 3, 2))
    means = statistics.mixture.means + shift
    if empty.any():
        g, k = np.nonzero(empty)
        means[g, k] = statistics.mixture.means[k]
        scatter[g, k] = statistics.mixture.covariances[k]
    return np.maximum(totals, 0.0), means, scatter


def downdated_m_step(statistics: GroupStatistics, held_out: int, *,
                     min_eigenvalue: float | FloatArray) -> GaussianMixture:
    r"""One M-step (eq. 8-11, then step 3's floor) on every group but ``held_out``, with the
    responsibilities of ``statistics.mixture``: the same mixture as the M-step on the remaining rows,
    from the per-group statistics in O(K D^2) instead of a pass over the data.

    With E_k, s_k, C_k the remaining sums of p, p (x - mu_k) and p (x - mu_k)(x - mu_k)^T:
    pi_k = E_k / sum E, mu_k' = mu_k + s_k / E_k, Sigma_k' = C_k / E_k - (s_k / E_k)(s_k / E_k)^T.
    A component with no responsibility left keeps its mean and covariance with weight 0 (elimination,
    step 4, removes it), as in :func:`em`. Covariance entries that are exactly zero in the mixture
    (a block-diagonal structure) stay zero: the M-step takes the other entries' blocks and floors them.
    """
    check_floor(min_eigenvalue, statistics.mixture.n_features)
    n_groups = len(statistics.counts)
    if not 0 <= held_out < n_groups:
        raise ValueError(f"`held_out` must be a group in [0, {n_groups}), got {held_out}.")
    totals, means, scatter = remaining_moments(statistics)
    if not totals[held_out].sum() > 0:
        raise ValueError("no rows remain without the held-out group.")
    covariances = regularised_scatter(scatter[held_out], statistics.mixture.covariances != 0.0, min_eigenvalue)
    return GaussianMixture(totals[held_out] / totals[held_out].sum(), means[held_out], covariances)


def check_groups(groups: object, n: int) -> NDArray[np.int64]:
    labels = np.asarray(groups)
    if labels.shape != (n,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"`groups` must be {n} integer labels (one per row), got shape {labels.shape}.")
    if len(np.unique(labels)) < 2:
        raise ValueError("`groups` must hold >= 2 groups to leave one out.")
    return labels.astype(np.int64)


def group_labels(groups: object, n: int) -> NDArray[np.int64]:
    """The groups as labels 0..G-1 (in the order of their sorted values)."""
    return np.unique(check_groups(groups, n), return_inverse=True)[1].astype(np.int64)


def downdated_held_out(samples: FloatArray, labels: NDArray[np.int64], statistics: GroupStatistics,
                        min_eigenvalue: float | FloatArray) -> FloatArray:
    """Every group's downdated M-step (:func:`downdated_m_step`) at once, each scoring its own rows:
    the mean log-likelihood per sample of each group, shape (G,). ``statistics``: group_statistics of
    the samples and labels."""
    mixture = statistics.mixture
    totals, means, scatter = remaining_moments(statistics)
    n_groups, k, d = means.shape
    covariances = regularised_scatter(scatter, mixture.covariances != 0.0, min_eigenvalue)
    chol = np.linalg.cholesky(covariances.reshape(n_groups * k, d, d))
    precision = inverse_lower(chol).reshape(n_groups, k, d, d)
    log_dets = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1).reshape(n_groups, k)
    log_weights = safe_log_weights(totals / totals.sum(axis=1, keepdims=True))
    blocks = group_rows(samples, labels)
    if blocks is not None:  # equal contiguous groups: all at once, each as in the loop below
        log_joint = log_gaussians(blocks[0], means, precision, log_dets)
        return logsumexp0(log_joint + log_weights[:, :, None]).mean(axis=1)
    values = []
    for g in range(n_groups):
        log_joint = log_gaussians(np.ascontiguousarray(samples[labels == g].T), means[g], precision[g], log_dets[g])
        values.append(float(logsumexp0(log_joint + log_weights[g][:, None]).mean()))
    return np.array(values)


def held_out_by_group(X: FloatArray, groups: object, mixture: GaussianMixture, *,
                      min_eigenvalue: float | FloatArray) -> FloatArray:
    """:func:`held_out_log_likelihood` (downdate) per group, shape (G,): group g's mean log G(x) under
    ``mixture`` refitted without it, in the order of the sorted group labels."""
    samples = check_samples(X, mixture.n_features)
    labels = group_labels(groups, len(samples))
    return downdated_held_out(samples, labels, group_statistics(samples, mixture, labels), min_eigenvalue)


def held_out_log_likelihood(X: FloatArray, groups: object, mixture: GaussianMixture, *,
                            min_eigenvalue: float | FloatArray, refit: Literal["downdate", "em"] = "downdate",
                            max_iter: int = 100) -> float:
    """Leave-one-group-out mean log-likelihood per sample: for every group g, ``mixture`` refitted to the
    other groups' rows (its covariance structure kept, the floor applied), then the mean log G(x) of g's
    rows under the refit; the mean over the groups.

    ``refit="downdate"`` (default): one M-step with the mixture's responsibilities, from the per-group
    sufficient statistics (:func:`downdated_m_step`, as calibration's leave-one-out): one E-step and one
    scoring pass over the rows in all, so linear in the number of groups. ``"em"``: EM from ``mixture``
    on the other groups' rows, at most ``max_iter`` steps: a pass per step per group, quadratic in the
    number of groups; on LASA (30 shapes x 7 folds) both select the same held-out figures (docs/design.md).
    """
    samples = check_samples(X, mixture.n_features)
    labels = group_labels(groups, len(samples))
    if refit == "downdate":
        statistics = group_statistics(samples, mixture, labels)
        return float(np.mean(downdated_held_out(samples, labels, statistics, min_eigenvalue)))
    if refit != "em":
        raise ValueError(f"`refit` must be 'downdate' or 'em', got {refit!r}.")
    masks = block_masks(mixture_blocks(mixture), mixture.n_features)
    values = []
    for g in range(int(labels.max()) + 1):
        refitted = em_arrays(samples[labels != g], mixture, max_iter, 1e-6, min_eigenvalue, True, masks).mixture
        values.append(float(log_density(samples[labels == g], refitted).mean()))
    return float(np.mean(values))
