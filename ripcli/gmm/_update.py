r"""A mixture updated with new rows from stored sufficient statistics (``characterise --update``, issue 32).

Not in the paper. The M-step of eq. 8-11 needs, per component, only N_k = sum_j p_kj, the first
moment sum_j p_kj x_j and the scatter sum_j p_kj (x_j - m_k)(x_j - m_k)^T about the weighted mean
m_k: :class:`MixtureStatistics` holds them, :func:`mixture_statistics` takes them off the training
rows under the fitted mixture, and :func:`combine_statistics` adds two sets (Chan, Golub and LeVeque's
pairwise update of a scatter). :func:`incremental_em` then runs EM over the new rows with the old
rows' statistics held fixed (their responsibilities as the fit left them: the "stepwise" incremental
EM of Neal and Hinton 1998, one pass over the old data having already been made), flooring every
covariance as step 3 does and keeping each component's block structure.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.gmm._floor import check_floor, regularised_scatter
from ripcli.gmm._mixture import GaussianMixture, check_samples, log_density, responsibilities

__all__ = ["MixtureStatistics", "combine_statistics", "incremental_em", "mixture_statistics",
           "mixture_from_statistics"]


@dataclass(frozen=True, eq=False)
class MixtureStatistics:
    """Per-component sufficient statistics of the M-step (eq. 8-11).

    counts : ndarray (K,)          N_k = sum_j p_kj
    sums : ndarray (K, D)          sum_j p_kj x_j
    scatters : ndarray (K, D, D)   sum_j p_kj (x_j - m_k)(x_j - m_k)^T, m_k = sums_k / N_k
    """

    counts: FloatArray
    sums: FloatArray
    scatters: FloatArray

    def __post_init__(self) -> None:
        counts = frozen_array(self.counts, ndim=1, name="counts")
        sums = frozen_array(self.sums, ndim=2, name="sums")
        scatters = frozen_array(self.scatters, ndim=3, name="scatters")
        k, d = sums.shape
        if counts.shape != (k,) or scatters.shape != (k, d, d):
            raise ValueError(f"statistics shapes disagree: counts {counts.shape}, sums {sums.shape}, "
                             f"scatters {scatters.shape}; expected (K,), (K, D), (K, D, D).")
        if np.any(counts < 0) or not np.all(np.isfinite(scatters)) or not np.all(np.isfinite(sums)):
            raise ValueError("statistics must be finite with counts >= 0.")
        object.__setattr__(self, "counts", counts)
        object.__setattr__(self, "sums", sums)
        object.__setattr__(self, "scatters", scatters)

    @property
    def n_components(self) -> int:
        return int(self.counts.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.sums.shape[1])

    @property
    def means(self) -> FloatArray:
        """m_k, the responsibility-weighted means (K, D)."""
        return self.sums / np.maximum(self.counts, np.finfo(np.float64).tiny)[:, None]

    @property
    def n_doubles(self) -> int:
        """Doubles stored: per component N_k, the D sums and the D (D + 1) / 2 free entries of the scatter."""
        d = self.n_features
        return self.n_components * (1 + d + d * (d + 1) // 2)


def _from_responsibilities(X: FloatArray, resp: FloatArray) -> MixtureStatistics:
    counts = resp.sum(axis=0)
    sums = resp.T @ X
    means = sums / np.maximum(counts, np.finfo(np.float64).tiny)[:, None]
    centred = X[None, :, :] - means[:, None, :]
    scatters = np.einsum("sk,ksi,ksj->kij", resp, centred, centred)
    return MixtureStatistics(counts, sums, 0.5 * (scatters + scatters.transpose(0, 2, 1)))


def mixture_statistics(X: FloatArray, mixture: GaussianMixture) -> MixtureStatistics:
    """The statistics of rows X (S, D) under ``mixture``'s responsibilities (eq. 7)."""
    samples = check_samples(X, mixture.n_features)
    return _from_responsibilities(samples, responsibilities(samples, mixture))


def combine_statistics(a: MixtureStatistics, b: MixtureStatistics) -> MixtureStatistics:
    r"""a + b component by component: N = N_a + N_b, sums added, and the scatters
    C = C_a + C_b + (N_a N_b / N) (m_a - m_b)(m_a - m_b)^T (the pairwise update of a scatter)."""
    if a.counts.shape != b.counts.shape or a.sums.shape != b.sums.shape:
        raise ValueError(f"statistics of {a.n_components} and {b.n_components} components "
                         f"({a.n_features} and {b.n_features} features) cannot be added.")
    counts = a.counts + b.counts
    delta = a.means - b.means
    share = np.where(counts > 0, a.counts * b.counts / np.where(counts > 0, counts, 1.0), 0.0)
    scatters = a.scatters + b.scatters + share[:, None, None] * delta[:, :, None] * delta[:, None, :]
    return MixtureStatistics(counts, a.sums + b.sums, scatters)


def mixture_from_statistics(statistics: MixtureStatistics, template: GaussianMixture, *,
                            min_eigenvalue: float | FloatArray) -> GaussianMixture:
    """The M-step (eq. 8-11, then step 3's floor) from statistics: pi_k = N_k / sum N, mu_k = m_k,
    Sigma_k = floor(C_k / N_k) within ``template``'s block structure (entries zero there stay zero).
    A component with no count keeps the template's mean and covariance."""
    check_floor(min_eigenvalue, statistics.n_features)
    counts = statistics.counts
    live = counts > 0
    means = np.where(live[:, None], statistics.means, template.means)
    scatter = statistics.scatters / np.where(live, counts, 1.0)[:, None, None]
    covariances = regularised_scatter(scatter, template.covariances != 0.0, min_eigenvalue)
    covariances = np.where(live[:, None, None], covariances, template.covariances)
    return GaussianMixture(counts / counts.sum(), means, covariances)


def incremental_em(mixture: GaussianMixture, old: MixtureStatistics, X_new: FloatArray, *,
                   min_eigenvalue: float | FloatArray, max_iter: int = 100,
                   tol: float = 1e-8) -> tuple[GaussianMixture, MixtureStatistics]:
    """EM over the new rows with the old statistics fixed: E-step on X_new under the current mixture,
    M-step from old + new statistics; stops when the new rows' mean log-likelihood improves by less
    than ``tol`` nats. Returns the mixture and the combined statistics it was fitted to."""
    samples = check_samples(X_new, mixture.n_features)
    current, previous = mixture, -np.inf
    total = old
    for _ in range(int(max_iter)):
        total = combine_statistics(old, _from_responsibilities(samples, responsibilities(samples, current)))
        current = mixture_from_statistics(total, current, min_eigenvalue=min_eigenvalue)
        score = float(log_density(samples, current).mean())
        if score - previous < tol:
            break
        previous = score
    return current, total
