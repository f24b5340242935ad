r"""Model selection: the criteria behind steps 7-8 of section 2.1.4, and covariance-structure selection.

The paper's stopping rule is imprecise; :func:`fit_mixture` keeps the best mixture by a criterion:
:func:`bic` or :func:`message_length` (Figueiredo and Jain 2002, eq. 15). Each component's
covariance structure, full or block-diagonal (a departure from the paper; docs/design.md), is chosen
either by BIC inside EM (:func:`select_structure`) or by leave-one-group-out likelihood with the
responsibilities held fixed (:func:`cross_validated_structure`, from the downdated group statistics
of :mod:`._loo`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.gmm._em import Parameters, check_iteration_options, e_step
from ripcli.gmm._floor import regularised_scatter
from ripcli.gmm._loo import group_labels, group_rows, label_statistics, remaining_moments
from ripcli.gmm._mixture import (
    Blocks,
    GaussianMixture,
    block_partitions,
    check_samples,
    covariance_parameters,
    free_parameters,
    inverse_lower,
    log_density,
    log_gaussians,
    parameters_per_component,
    partition_masks,
    responsibilities,
)

Criterion = Literal["mml", "bic"]


# --------------------------------------------------------------------------------------------------
# Criteria (lower is better)
# --------------------------------------------------------------------------------------------------


def _message_length(total_log_lik: float, mixture: GaussianMixture, n: int) -> float:
    n_par = parameters_per_component(mixture.n_features)
    alive = mixture.weights[mixture.weights > 0]
    k = len(alive)
    return float(-total_log_lik + 0.5 * n_par * np.log(n * alive / 12.0).sum()
                 + 0.5 * k * math.log(n / 12.0) + 0.5 * k * (n_par + 1))


def _bic(total_log_lik: float, mixture: GaussianMixture, n: float) -> float:
    return float(-2.0 * total_log_lik + free_parameters(mixture) * math.log(n))


def message_length(X: FloatArray, mixture: GaussianMixture) -> float:
    r"""Minimum message length of Figueiredo and Jain (2002, eq. 15), nats; lower is better.

    L = -log p(X | theta) + (N/2) sum_{k: pi_k > 0} log(S pi_k / 12) + (k/2) log(S / 12) + k (N + 1) / 2,
    N = :func:`parameters_per_component`, k = number of components with pi_k > 0, S = len(X).
    """
    samples = check_samples(X, mixture.n_features)
    return _message_length(float(log_density(samples, mixture).sum()), mixture, len(samples))


def bic(X: FloatArray, mixture: GaussianMixture) -> float:
    """Bayesian information criterion, -2 log p(X | theta) + P log S with P = :func:`free_parameters`
    (K N + K - 1 for full covariances); lower is better (scikit-learn's convention)."""
    samples = check_samples(X, mixture.n_features)
    return _bic(float(log_density(samples, mixture).sum()), mixture, len(samples))


CRITERIA: dict[str, Callable[[float, GaussianMixture, int], float]] = {"mml": _message_length,
                                                                        "bic": _bic}


# --------------------------------------------------------------------------------------------------
# Covariance structure selection (block-diagonal structures, by BIC or held out)
# --------------------------------------------------------------------------------------------------


def _structure_m_step(X: FloatArray, XT: FloatArray, resp: FloatArray, means: FloatArray,
                      covariances: FloatArray, min_eigenvalue: float | FloatArray, masks: FloatArray,
                      penalties: FloatArray, scale: float) -> tuple[Parameters, FloatArray]:
    """Eq. 8-11 and, per component, the block structure (one of ``masks``, (P, D, D)) minimising
    -2 Q_k scale + penalty: E_k (log det Sigma_P + tr(Sigma_P^{-1} S_k)) scale + penalties[P], with
    Sigma_P the floored blocks of eq. 11's S_k. Returns the parameters and the chosen penalties (K,)."""
    totals = resp.sum(axis=1)
    empty = totals <= 0.0
    safe = np.where(empty, 1.0, totals)
    new_means = (resp @ X) / safe[:, None]
    centred = XT[None, :, :] - new_means[:, :, None]
    scatter = np.matmul(centred * resp[:, None, :], centred.transpose(0, 2, 1)) / safe[:, None, None]
    scatter = 0.5 * (scatter + scatter.transpose(0, 2, 1))
    k, d = new_means.shape
    n_masks = len(masks)
    floored = regularised_scatter(np.broadcast_to(scatter[:, None], (k, n_masks, d, d)), masks, min_eigenvalue)
    log_dets = 2.0 * np.log(np.diagonal(np.linalg.cholesky(floored), axis1=2, axis2=3)).sum(axis=2)
    traces = np.trace(np.linalg.solve(floored, np.broadcast_to(scatter[:, None], floored.shape)), axis1=2, axis2=3)
    choice = np.argmin(totals[:, None] * (log_dets + traces) * scale + penalties[None, :], axis=1)
    new_covs = floored[np.arange(k), choice]
    if empty.any():
        new_means[empty] = means[empty]
        new_covs[empty] = covariances[empty]
    return (totals / totals.sum(), new_means, new_covs), penalties[choice]


def select_structure(X: FloatArray, mixture: GaussianMixture, *, min_eigenvalue: float | FloatArray,
                     n_effective: float | None = None, max_iter: int = 500, tol: float = 1e-6) -> GaussianMixture:
    r"""Each component's covariance structure chosen by BIC: EM over the parameters *and* the structure.

    The structures are the block-diagonal ones (:func:`block_partitions`, the full covariance among
    them): a block structure says which features vary together, e.g. ((t, x), (y,), (z,)) for a
    movement whose sideways spread does not change with its progress. Its BIC charges
    :func:`covariance_parameters` per component instead of D (D + 1) / 2.

    E-step as eq. 7; the M-step maximises the expected complete-data log-likelihood minus BIC's
    penalty jointly: per component, every structure's maximum-likelihood covariance (the blocks of
    eq. 11's, floored block by block: the exact constrained M-step) is scored by
    E_k (log det Sigma + tr(Sigma^{-1} S_k)) n / S + (free entries) log n, and the lowest wins. Since
    the penalty depends on the structure only, EM's argument carries over: BIC never rises from one
    step to the next, so the result is at least as good by BIC as ``mixture`` (``n_effective`` is BIC's
    n, as in :func:`fit_mixture`; None: the number of rows S). Stops when BIC falls by at most
    2 n ``tol`` (``tol`` in nats per sample, as :func:`em`). Returns covariances with exact zeros
    between blocks (:func:`mixture_blocks` reads the structure back).
    """
    samples = check_samples(X, mixture.n_features)
    check_iteration_options(max_iter=max_iter, tol=tol, min_eigenvalue=min_eigenvalue)
    evidence = float(len(samples) if n_effective is None else n_effective)
    if not (math.isfinite(evidence) and evidence >= 1):
        raise ValueError(f"`n_effective` must be a number >= 1, got {n_effective!r}.")
    d = mixture.n_features
    partitions = block_partitions(d)
    masks = partition_masks(d)
    log_n = math.log(evidence)
    penalties = np.array([covariance_parameters(p) for p in partitions], dtype=np.float64) * log_n
    XT = np.ascontiguousarray(samples.T)
    theta: Parameters = (mixture.weights, mixture.means, mixture.covariances)
    resp, log_lik = e_step(XT, *theta)
    value = -2.0 * evidence * log_lik + free_parameters(mixture) * log_n
    fixed = (mixture.n_components * (d + 1) - 1) * log_n  # means and weights: the same in every structure
    for _ in range(max_iter):
        theta, chosen = _structure_m_step(samples, XT, resp, theta[1], theta[2], min_eigenvalue, masks,
                                          penalties, evidence / len(samples))
        resp, log_lik = e_step(XT, *theta)
        new_value = -2.0 * evidence * log_lik + float(chosen.sum()) + fixed
        if value - new_value <= 2.0 * evidence * tol:
            break
        value = new_value
    return GaussianMixture(*theta)


StructureVote = Literal["all-but-one", "majority"]
STRUCTURE_VOTES = ("all-but-one", "majority")


def cross_validated_structure(X: FloatArray, groups: object, mixture: GaussianMixture, *,
                              min_eigenvalue: float | FloatArray,
                              vote: StructureVote = "all-but-one") -> tuple[Blocks, ...]:
    r"""Each component's block structure by leave-one-group-out likelihood, responsibilities held fixed.

    With the responsibilities r of ``mixture`` fixed, components decouple: for every group g (a
    demonstration) and structure P, component k's M-step on the other groups (weighted mean, the
    floored blocks of its weighted covariance) scores g's rows by sum_j r_jk log N(x_j | mu, Sigma_P).
    Of the structures that beat the full covariance on at least G - 1 of the G groups (and the full
    covariance itself), the one with the highest total over the groups wins (ties: the coarser,
    listed first): a total alone is carried by one odd group's gain (docs/design.md). Closed form,
    linear in the rows: the other groups' moments come from the per-group sufficient statistics
    (:func:`group_statistics`, downdated as in :func:`downdated_m_step`), each row is scored once per
    structure; K x groups x 15 small factorisations for D = 4.

    ``vote`` is how many groups a coarser structure must win on: "all-but-one" (G - 1, the default),
    or "majority" (at least half). G - 1 of G is a bar that rises with the number of demonstrations
    (2 of 3, 11 of 12): with more demonstrations the full covariance wins by default, and the model
    grows by its couplings alone (docs/design.md, "Size against the number of demonstrations:
    where the doubles go"); at G = 3 the two votes agree.
    """
    if vote not in STRUCTURE_VOTES:
        raise ValueError(f"`vote` must be one of {', '.join(STRUCTURE_VOTES)}, got {vote!r}.")
    samples = check_samples(X, mixture.n_features)
    labels = group_labels(groups, len(samples))
    d = mixture.n_features
    partitions = block_partitions(d)
    masks = partition_masks(d)
    resp = responsibilities(samples, mixture)  # (n, K): the fixed weights and the statistics' own
    statistics = label_statistics(samples, mixture, labels, resp)
    _, means, scatter = remaining_moments(statistics)  # (G, K, D), (G, K, D, D)
    n_groups, k = means.shape[:2]
    trial = regularised_scatter(np.broadcast_to(scatter[:, :, None], (n_groups, k, len(masks), d, d)), masks,
                         min_eigenvalue)  # every group, component and structure
    chol = np.linalg.cholesky(trial.reshape(-1, d, d))
    log_dets = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1).reshape(n_groups, k * len(masks))
    precision = inverse_lower(chol).reshape(n_groups, k * len(masks), d, d)
    centres = np.repeat(means, len(masks), axis=1)  # (G, K P, D)
    per_group = np.zeros((n_groups, k, len(partitions)))
    blocks = group_rows(samples, labels)
    if blocks is not None:  # equal contiguous groups: every group's log-densities in one batched call
        log_n = log_gaussians(blocks[0], centres, precision, log_dets).reshape(n_groups, k, len(masks), -1)
    for g in range(n_groups):
        if blocks is None:
            test = labels == g
            scores = log_gaussians(np.ascontiguousarray(samples[test].T), centres[g], precision[g],
                                    log_dets[g]).reshape(k, len(masks), -1)
            weights = resp[test]
        else:  # the same (K, P, m) and (m, K) layouts as the copies above
            scores, weights = log_n[g], resp[g * blocks[1]:(g + 1) * blocks[1]]
        per_group[g] = np.einsum("kpj,jk->kp", scores, weights)
    wins = (per_group > per_group[..., :1]).sum(axis=0)  # (K, P): groups on which P beats full
    agreed = wins >= n_groups - 1 if vote == "all-but-one" else 2 * wins >= n_groups
    agreed[:, 0] = True  # the full covariance is always a candidate
    total = np.where(agreed, per_group.sum(axis=0), -np.inf)
    return tuple(partitions[int(b)] for b in np.argmax(total, axis=1))
