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
from ripcli.gmm._mixture import GaussianMixture, check_samples, free_parameters, log_density, responsibilities

__all__ = ["MixtureStatistics", "combine_statistics", "incremental_em", "merge_statistics", "mixture_statistics",
           "mixture_from_statistics", "restructure", "split_statistics"]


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


def split_statistics(statistics: MixtureStatistics, k: int) -> MixtureStatistics:
    r"""Component k's statistics split in two along the principal axis of its scatter (the split of
    section 2.1.4, made on statistics): its rows taken as Gaussian with covariance Sigma = C_k / N_k and
    cut by the hyperplane through m_k normal to Sigma's leading eigenvector v (eigenvalue lambda), each
    half holds N_k / 2 rows with mean m_k +- sqrt(2 lambda / pi) v and covariance Sigma - (2 / pi) lambda v v^T
    (the half-normal's moments). The two halves' statistics add back to component k's exactly
    (``combine_statistics``). The children take places k and K (the others keep theirs)."""
    K = statistics.n_components
    if not 0 <= k < K:
        raise ValueError(f"component {k} of {K} cannot be split.")
    n = float(statistics.counts[k])
    if n <= 0:
        raise ValueError(f"component {k} has no count to split.")
    sigma = statistics.scatters[k] / n
    values, vectors = np.linalg.eigh(0.5 * (sigma + sigma.T))
    lam, v = max(float(values[-1]), 0.0), vectors[:, -1]
    shift = np.sqrt(2.0 * lam / np.pi) * v
    half_scatter = 0.5 * n * (sigma - (2.0 / np.pi) * lam * np.outer(v, v))
    mean = statistics.means[k]
    counts = np.append(statistics.counts, 0.5 * n)
    counts[k] = 0.5 * n
    sums = np.vstack([statistics.sums, 0.5 * n * (mean - shift)])
    sums[k] = 0.5 * n * (mean + shift)
    scatters = np.concatenate([statistics.scatters, half_scatter[None]], axis=0)
    scatters[k] = half_scatter
    return MixtureStatistics(counts, sums, scatters)


def merge_statistics(statistics: MixtureStatistics, i: int, j: int) -> MixtureStatistics:
    """Components i and j's statistics pooled into one (exact: the pairwise update of a scatter), at
    place min(i, j); the other components keep their order."""
    K = statistics.n_components
    if i == j or not (0 <= i < K and 0 <= j < K):
        raise ValueError(f"components {i} and {j} of {K} cannot be merged.")
    a, b = sorted((i, j))
    pair = combine_statistics(
        MixtureStatistics(statistics.counts[a:a + 1], statistics.sums[a:a + 1], statistics.scatters[a:a + 1]),
        MixtureStatistics(statistics.counts[b:b + 1], statistics.sums[b:b + 1], statistics.scatters[b:b + 1]))
    keep = [c for c in range(K) if c != b]
    counts, sums, scatters = (statistics.counts[keep].copy(), statistics.sums[keep].copy(),
                              statistics.scatters[keep].copy())
    counts[a], sums[a], scatters[a] = pair.counts[0], pair.sums[0], pair.scatters[0]
    return MixtureStatistics(counts, sums, scatters)


def restructure(mixture: GaussianMixture, old: MixtureStatistics, pieces: list[FloatArray], *,
                min_eigenvalue: float | FloatArray, margin: float = 0.0,
                max_moves: int | None = None,
                n_effective: float | None = None) -> tuple[GaussianMixture, MixtureStatistics, int]:
    """Split and merge moves on the old statistics (``split_statistics``, ``merge_statistics``), each
    judged by the new pieces it has not seen: greedily, the move that most raises the new rows' mean
    log-likelihood under the M-step of the moved statistics is made while it gains more than ``margin``
    nats/row (a prediction, as leave-one-piece-out selection judges a size; the new rows are not fitted
    until ``incremental_em`` runs after). Returns the mixture, the statistics and the moves made.

    ``n_effective`` (the new pieces' independent observations) makes each move a BIC test on the new
    pieces: the gain in their total log-likelihood, mean gain x ``n_effective``, must exceed half the
    change in free parameters times log(``n_effective``) (a split adds 1 + D + D (D + 1) / 2, a merge
    removes as many, so a merge that costs the new rows a little is made); None: the unpenalised rule."""
    X = check_samples(np.vstack(pieces), mixture.n_features)

    def split_shape(shape: FloatArray, k: int) -> FloatArray:  # children keep the parent's block structure
        return np.concatenate([shape, shape[k:k + 1]], axis=0)

    def merge_shape(shape: FloatArray, i: int, j: int) -> FloatArray:
        a, b = sorted((i, j))
        merged = np.delete(shape, b, axis=0)
        d = shape.shape[1]  # two block structures: their union need not be one, so the merge is full
        same = np.array_equal(shape[a] != 0.0, shape[b] != 0.0)
        merged[a] = shape[a] if same else np.eye(d) + 0.5 * np.ones((d, d))
        return merged

    def score(stats: MixtureStatistics, shape: FloatArray) -> tuple[float, GaussianMixture]:
        k = stats.n_components
        template = GaussianMixture(np.full(k, 1.0 / k), stats.means, shape)
        fitted = mixture_from_statistics(stats, template, min_eigenvalue=min_eigenvalue)
        return float(log_density(X, fitted).mean()), fitted

    def penalised(value: float, model: GaussianMixture, base: float, base_model: GaussianMixture) -> float:
        gain = value - base
        if n_effective is None:
            return gain
        penalty = 0.5 * (free_parameters(model) - free_parameters(base_model)) * np.log(n_effective)
        return gain - penalty / n_effective

    current, shape, fitted = old, mixture.covariances.copy(), mixture
    best = float(log_density(X, mixture).mean())
    moves, limit = 0, (2 * old.n_components + 2 if max_moves is None else int(max_moves))
    while moves < limit:
        K = current.n_components
        candidates = [(split_statistics(current, k), split_shape(shape, k)) for k in range(K) if current.counts[k] > 0]
        candidates += [(merge_statistics(current, i, j), merge_shape(shape, i, j))
                       for i in range(K) for j in range(i + 1, K)]
        if not candidates:
            break
        scored = []
        for c, sh in candidates:
            try:
                scored.append(score(c, sh))
            except ValueError:  # a moved component the floor cannot make positive definite: not a move
                scored.append((-np.inf, mixture))
        gains = [penalised(v, m, best, fitted) if np.isfinite(v) else -np.inf for v, m in scored]
        top = int(np.argmax(gains))
        if gains[top] <= margin:
            break
        (current, shape), (best, fitted) = candidates[top], scored[top]
        moves += 1
    return fitted, current, moves
