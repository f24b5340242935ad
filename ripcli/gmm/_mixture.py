r"""The mixture value of section 2.1.4 (eq. 6) and what is read off it.

:class:`GaussianMixture` (weights, means, covariances; validated, read-only, its Cholesky factors
cached), the parameter counts of step 4 and of the criteria (:func:`parameters_per_component`,
:func:`free_parameters`), block-diagonal covariance structures (:data:`Blocks`, a departure from the
paper; docs/design.md), the log densities of eq. 6 and the responsibilities of eq. 7 in log space,
and affine changes of coordinates (:func:`column_scaling`, :func:`affine_mixture`: ``fit_mixture``
works on standardised columns). The batched kernels here (``log_gaussians``, ``normalised_log_joint``, ...)
serve EM, the leave-one-out scores and regression alike (recognition repeats ``log_density``'s
operations in its order, so its scores are bit-identical to it).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray, frozen_array

LOG_2PI = math.log(2.0 * math.pi)
WEIGHT_SUM_TOLERANCE = 1e-9  # |sum(weights) - 1| allowed by GaussianMixture
SYMMETRY_TOLERANCE = 1e-8  # max |C - C^T| relative to max |C| allowed per covariance


# --------------------------------------------------------------------------------------------------
# The mixture value (eq. 6)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class GaussianMixture:
    r"""A Gaussian mixture with full covariances, G(x) = sum_i pi_i N(x | mu_i, Sigma_i) (paper eq. 6).

    weights : ndarray of shape (n_components,)                         pi_i >= 0, summing to 1
    means : ndarray of shape (n_components, n_features)                units of the data
    covariances : ndarray of shape (n_components, n_features, n_features)
        symmetric positive definite, units of the data squared

    All three are read-only float64 copies. Invalid input raises ValueError naming the field.
    """

    weights: FloatArray
    means: FloatArray
    covariances: FloatArray

    def __post_init__(self) -> None:
        weights = frozen_array(self.weights, ndim=1, name="weights")
        means = frozen_array(self.means, ndim=2, name="means")
        covariances = frozen_array(self.covariances, ndim=3, name="covariances")
        k, d = means.shape
        if k == 0 or d == 0:
            raise ValueError(f"a mixture needs >= 1 component and >= 1 feature, got `means` of shape "
                             f"{means.shape}.")
        if weights.shape != (k,) or covariances.shape != (k, d, d):
            raise ValueError(f"mixture shapes disagree: `weights` {weights.shape}, `means` {means.shape}, "
                             f"`covariances` {covariances.shape}; expected (K,), (K, D), (K, D, D).")
        for name, array in (("weights", weights), ("means", means), ("covariances", covariances)):
            if not np.all(np.isfinite(array)):
                raise ValueError(f"`{name}` has non-finite values.")
        if np.any(weights < 0):
            raise ValueError(f"`weights` must be >= 0, got {weights.min():.6g} at component "
                             f"{int(np.argmin(weights))}.")
        total = float(weights.sum())
        if abs(total - 1.0) > WEIGHT_SUM_TOLERANCE:
            raise ValueError(f"`weights` must sum to 1 (within {WEIGHT_SUM_TOLERANCE:g}), got {total:.12g}; "
                             f"divide them by their sum.")
        asymmetry = np.abs(covariances - covariances.transpose(0, 2, 1)).max(axis=(1, 2))
        scale = np.maximum(np.abs(covariances).max(axis=(1, 2)), np.finfo(np.float64).tiny)
        bad = np.flatnonzero(asymmetry > SYMMETRY_TOLERANCE * scale)
        if bad.size:
            raise ValueError(f"`covariances[{bad[0]}]` must be symmetric, got max |C - C^T| = "
                             f"{asymmetry[bad[0]]:.3g}.")
        object.__setattr__(self, "weights", weights)
        object.__setattr__(self, "means", means)
        object.__setattr__(self, "covariances", covariances)
        self.cholesky  # noqa: B018 - computing the cached factor is the positive-definiteness check

    @property
    def n_components(self) -> int:
        return int(self.means.shape[0])

    @property
    def n_features(self) -> int:
        return int(self.means.shape[1])

    @cached_property
    def cholesky(self) -> FloatArray:
        """Lower Cholesky factors L_k, Sigma_k = L_k L_k^T, shape (K, D, D), read-only."""
        try:
            factor = np.linalg.cholesky(self.covariances)
        except np.linalg.LinAlgError:
            factor = None
        if factor is None or not np.all(np.diagonal(factor, axis1=1, axis2=2) > 0):
            eigenvalues = np.linalg.eigvalsh(self.covariances)[:, 0]
            k = int(np.argmin(eigenvalues))
            raise ValueError(f"`covariances[{k}]` must be positive definite, got smallest eigenvalue "
                             f"{eigenvalues[k]:.3g}; floor the eigenvalues (floor_eigenvalues) or drop "
                             f"the component.")
        factor.setflags(write=False)
        return factor

    @cached_property
    def precision_cholesky(self) -> FloatArray:
        """P_k = L_k^{-1} (lower triangular) so that Sigma_k^{-1} = P_k^T P_k, shape (K, D, D), read-only."""
        inverse = inverse_lower(self.cholesky)
        inverse.setflags(write=False)
        return inverse

    @cached_property
    def log_determinants(self) -> FloatArray:
        """log det Sigma_k = 2 sum log diag L_k, shape (K,), read-only."""
        values = 2.0 * np.log(np.diagonal(self.cholesky, axis1=1, axis2=2)).sum(axis=1)
        values.setflags(write=False)
        return values


def parameters_per_component(n_features: int) -> int:
    """Free parameters of one full-covariance component: D means + D(D+1)/2 covariances.

    This is the paper's K of step 4 and Figueiredo and Jain's N (the weight is counted separately).
    """
    return n_features + n_features * (n_features + 1) // 2


# --------------------------------------------------------------------------------------------------
# Covariance structure: block-diagonal components (a departure from the paper; docs/design.md)
# --------------------------------------------------------------------------------------------------

Blocks = tuple[tuple[int, ...], ...]  # a partition of the features, e.g. ((0, 1), (2,), (3,)): t-x coupled


def block_partitions(n_features: int) -> tuple[Blocks, ...]:
    """Every partition of the features into blocks, the full covariance first (Bell numbers: 2, 5, 15
    partitions for D = 2, 3, 4). Blocks are ascending and ordered by their first feature."""
    partitions: list[list[list[int]]] = [[]]
    for feature in range(n_features):
        partitions = [p[:i] + [p[i] + [feature]] + p[i + 1:] for p in partitions for i in range(len(p))] + \
                     [p + [[feature]] for p in partitions]
    found = sorted((tuple(tuple(b) for b in p) for p in partitions), key=len)
    return tuple(found)


def block_mask(blocks: Blocks, n_features: int) -> NDArray[np.bool_]:
    """(D, D) True where a covariance with these blocks may be non-zero."""
    mask = np.zeros((n_features, n_features), dtype=bool)
    for block in blocks:
        mask[np.ix_(block, block)] = True
    return mask


def covariance_blocks(covariance: FloatArray) -> Blocks:
    """The finest partition of the features such that every entry of ``covariance`` (D, D) between two
    blocks is exactly zero (the connected components of its non-zero pattern). A full covariance has
    one block; a diagonal one D blocks."""
    d = covariance.shape[0]
    linked = np.asarray(covariance) != 0
    label = list(range(d))
    for i in range(d):
        for j in range(i + 1, d):
            if linked[i, j] or linked[j, i]:
                old, new = label[j], label[i]
                label = [new if value == old else value for value in label]
    blocks: dict[int, list[int]] = {}
    for feature, value in enumerate(label):
        blocks.setdefault(value, []).append(feature)
    return tuple(tuple(block) for block in sorted(blocks.values()))


def mixture_blocks(mixture: GaussianMixture) -> tuple[Blocks, ...]:
    """:func:`covariance_blocks` of every component."""
    return tuple(covariance_blocks(covariance) for covariance in mixture.covariances)


def covariance_parameters(blocks: Blocks) -> int:
    """Free entries of a covariance with these blocks: b (b + 1) / 2 per block of b features."""
    return sum(len(block) * (len(block) + 1) // 2 for block in blocks)


def free_parameters(mixture: GaussianMixture) -> int:
    """Free parameters of the mixture: per component D means and its covariance's free entries, and
    K - 1 weights (they sum to 1). For full covariances K N + K - 1 (N = parameters_per_component)."""
    d = mixture.n_features
    return sum(d + covariance_parameters(blocks) for blocks in mixture_blocks(mixture)) + mixture.n_components - 1


def block_masks(blocks: Sequence[Blocks], n_features: int) -> FloatArray:
    return np.array([block_mask(b, n_features) for b in blocks], dtype=np.float64)


@functools.cache
def partition_masks(n_features: int) -> FloatArray:
    """The masks of every :func:`block_partitions` structure (P, D, D), built once per D (read-only)."""
    masks = block_masks(block_partitions(n_features), n_features)
    masks.setflags(write=False)
    return masks


# --------------------------------------------------------------------------------------------------
# Densities (eq. 6-7)
# --------------------------------------------------------------------------------------------------


def inverse_lower(lower: FloatArray) -> FloatArray:
    """P = L^{-1} for a stack of lower-triangular Cholesky factors L (K, D, D); P is lower triangular.

    One batched LAPACK call for all components (a loop of ``solve_triangular`` costs ~10 us per
    component, which the EM loop cannot afford); a lower-triangle mask clears rounding above the diagonal.
    """
    inverse = np.linalg.inv(lower)
    inverse *= _lower_mask(lower.shape[-1])
    return inverse


@functools.cache
def _lower_mask(n_features: int) -> FloatArray:
    mask = np.tril(np.ones((n_features, n_features)))
    mask.setflags(write=False)
    return mask


def log_gaussians(XT: FloatArray, means: FloatArray, precision_chol: FloatArray,
                   log_dets: FloatArray) -> FloatArray:
    """log N(x_j | mu_k, Sigma_k) as a (K, n) array, from the samples transposed, XT of shape (D, n).

    ||L_k^{-1}(x - mu_k)||^2 = ||P_k x - P_k mu_k||^2 for all k at once: one (K D, D) x (D, n) product.
    Samples run along the last (contiguous) axis so every elementwise loop is n long, not D long.
    Leading axes batch independent sets (XT (G, D, n), means (G, K, D), ... -> (G, K, n)): every set
    gets the same products and sums, in the same order, as a call of its own.
    """
    *batch, k, d = means.shape
    white = precision_chol.reshape(*batch, k * d, d) @ XT
    white -= np.matmul(precision_chol, means[..., None]).reshape(*batch, k * d, 1)
    white *= white
    mahalanobis = white.reshape(*batch, k, d, -1).sum(axis=-2)
    return -0.5 * ((d * LOG_2PI) + log_dets[..., None] + mahalanobis)


def logsumexp0(values: FloatArray) -> FloatArray:
    """log sum_k exp(values[..., k, j]) over axis -2 (axis 0 of a (K, n) array), with the max shifted
    out so nothing overflows."""
    peak = values.max(axis=-2)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    return peak + np.log(np.exp(values - peak[..., None, :]).sum(axis=-2))


def normalised_log_joint(log_joint: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eq. 7 from log pi_k + log N (K, n), overwritten: the responsibilities (K, n) and log G(x_j) (n,).
    One exp serves both (numpy's exp is most of an E-step's time)."""
    peak = log_joint.max(axis=0)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    log_joint -= peak
    resp = np.exp(log_joint, out=log_joint)
    total = resp.sum(axis=0)
    resp /= total
    return resp, peak + np.log(total)


def safe_log_weights(weights: FloatArray) -> FloatArray:
    """log pi_k, with log 0 = -inf for a component that has lost all its weight (a valid value here)."""
    out = np.full(weights.shape, -np.inf)
    return np.log(weights, out=out, where=weights > 0)


def check_samples(X: object, n_features: int | None = None, name: str = "X") -> FloatArray:
    samples = np.asarray(X, dtype=np.float64)
    if samples.ndim != 2 or samples.shape[0] == 0:
        raise ValueError(f"`{name}` must be a 2-D array (n_samples, n_features) with >= 1 row, got shape "
                         f"{samples.shape}.")
    if n_features is not None and samples.shape[1] != n_features:
        raise ValueError(f"`{name}` has {samples.shape[1]} features but the mixture has {n_features}.")
    if not np.all(np.isfinite(samples)):
        raise ValueError(f"`{name}` has non-finite values.")
    return samples


def log_component_densities(X: FloatArray, mixture: GaussianMixture) -> FloatArray:
    r"""log N(x_j | mu_k, Sigma_k) for every sample and component, shape (n_samples, n_components).

    With Sigma_k = L_k L_k^T, log N = -1/2 (D log 2pi + 2 sum log diag L_k + ||L_k^{-1}(x - mu_k)||^2);
    the triangular inverse L_k^{-1} (forward substitution, cached on the mixture) replaces Sigma_k^{-1}.
    """
    samples = check_samples(X, mixture.n_features)
    values = log_gaussians(samples.T, mixture.means, mixture.precision_cholesky, mixture.log_determinants)
    return np.ascontiguousarray(values.T)


def log_density(X: FloatArray, mixture: GaussianMixture) -> FloatArray:
    """log G(x_j), eq. 6, shape (n_samples,): logsumexp over log pi_k + log N(x_j | mu_k, Sigma_k)."""
    samples = check_samples(X, mixture.n_features)
    log_joint = safe_log_weights(mixture.weights)[:, None] + log_gaussians(
        samples.T, mixture.means, mixture.precision_cholesky, mixture.log_determinants)
    return logsumexp0(log_joint)


def responsibilities(X: FloatArray, mixture: GaussianMixture) -> FloatArray:
    """p_{k,j} of eq. 7, shape (n_samples, n_components), rows sum to 1; normalised in log space."""
    return posterior(check_samples(X, mixture.n_features), mixture)[0]


def posterior(samples: FloatArray, mixture: GaussianMixture) -> tuple[FloatArray, FloatArray]:
    """:func:`responsibilities` (S, K) and :func:`log_density` (S,) from one pass over checked samples,
    both bit for bit (the same log-sum-exp: normalised_log_joint's is logsumexp0's)."""
    log_joint = safe_log_weights(mixture.weights)[:, None] + log_gaussians(
        samples.T, mixture.means, mixture.precision_cholesky, mixture.log_determinants)
    resp, log_norm = normalised_log_joint(log_joint)
    return np.ascontiguousarray(resp.T), log_norm


# --------------------------------------------------------------------------------------------------
# Coordinates
# --------------------------------------------------------------------------------------------------


def column_scaling(X: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per-column mean and standard deviation of X, shape (D,) each; a constant column gets scale 1."""
    samples = check_samples(X)
    offset = samples.mean(axis=0)
    scale = samples.std(axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    return offset, scale


def affine_mixture(mixture: GaussianMixture, scale: FloatArray, offset: FloatArray) -> GaussianMixture:
    """The mixture of x' = scale * x + offset (per column): mu' = s mu + o, Sigma' = diag(s) Sigma diag(s)."""
    s = np.asarray(scale, dtype=np.float64)
    o = np.asarray(offset, dtype=np.float64)
    if s.shape != (mixture.n_features,) or o.shape != (mixture.n_features,) or np.any(s == 0):
        raise ValueError(f"`scale` and `offset` must have shape ({mixture.n_features},) with scale != 0, "
                         f"got {s.shape} and {o.shape}.")
    return GaussianMixture(mixture.weights, mixture.means * s + o,
                           mixture.covariances * s[None, :, None] * s[None, None, :])
