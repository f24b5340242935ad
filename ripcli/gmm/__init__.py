r"""Gaussian mixture modelling of subtrajectories: the split/merge EM of section 2.1.4 (eq. 6-12).

Core module: numpy and scipy only; no files, no printing, no clock. Every random choice comes from
the ``numpy.random.Generator`` passed in.

The data X has shape (S, D): S samples, D features. For a segment of normalised subtrajectories
D = 1 + d: column 0 is time (s from the segment start), then d = 2 or 3 normalised spatial
coordinates. The kernels (``log_density``, ``em``, ...) work in whatever units X is in;
``fit_mixture`` standardises each column first (see there).

The paper's steps map onto named functions:

1. initialisation ............ :func:`initial_mixture`
2. standard EM (eq. 7-11) .... :func:`em`
3. eigenvalue floor .......... :func:`floor_eigenvalues` (inside every M-step of ``em``; a vector
                               floor after the ridge ``RIDGE_SHARE``, see :func:`_ridge`)
4. elimination ............... :func:`annihilate`
5. merge ..................... :func:`merge_candidates`, :func:`merge_components`
6. split (eq. 12) ............ :func:`split_divergence`, :func:`split_component`
7-8. iteration ............... :func:`fit_mixture` (keeps the best mixture by BIC or MML:
                               :func:`bic`, :func:`message_length`)

Gaussian mixture regression (:func:`regress`) and conditioning (:func:`condition`) serve
reproduction (section 2.2) and the benchmarks.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.errors import ConvergenceWarning

LOG_2PI = math.log(2.0 * math.pi)
WEIGHT_SUM_TOLERANCE = 1e-9  # |sum(weights) - 1| allowed by GaussianMixture
SYMMETRY_TOLERANCE = 1e-8  # max |C - C^T| relative to max |C| allowed per covariance
SPLIT_RADIUS = 2.0  # Mahalanobis radius of the points that enter eq. 12 ("within two standard deviations")
SPLIT_SCALE = (0.5, 0.8)  # children sit at mu +- u sqrt(lambda) v, u ~ U(SPLIT_SCALE)
# A vector (physical) floor f's spatial columns also enter every M-step as an additive ridge: Sigma =
# S + RIDGE_SHARE diag(0, f_x, ...) before the floor. 1/2 of (1 mm)^2 is 2 x (0.5 mm)^2, the variance of
# two independent measurement errors (a new log's and its anchor's; docs/design.md, "The ridge").
RIDGE_SHARE = 0.5

Criterion = Literal["mml", "bic"]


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
        inverse = _inverse_lower(self.cholesky)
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


def _block_masks(blocks: Sequence[Blocks], n_features: int) -> FloatArray:
    return np.array([block_mask(b, n_features) for b in blocks], dtype=np.float64)


@functools.cache
def _partition_masks(n_features: int) -> FloatArray:
    """The masks of every :func:`block_partitions` structure (P, D, D), built once per D (read-only)."""
    masks = _block_masks(block_partitions(n_features), n_features)
    masks.setflags(write=False)
    return masks


# --------------------------------------------------------------------------------------------------
# Densities (eq. 6-7)
# --------------------------------------------------------------------------------------------------


def _inverse_lower(lower: FloatArray) -> FloatArray:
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


def _log_gaussians(XT: FloatArray, means: FloatArray, precision_chol: FloatArray,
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


def _logsumexp0(values: FloatArray) -> FloatArray:
    """log sum_k exp(values[..., k, j]) over axis -2 (axis 0 of a (K, n) array), with the max shifted
    out so nothing overflows."""
    peak = values.max(axis=-2)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    return peak + np.log(np.exp(values - peak[..., None, :]).sum(axis=-2))


def _normalised(log_joint: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eq. 7 from log pi_k + log N (K, n), overwritten: the responsibilities (K, n) and log G(x_j) (n,).
    One exp serves both (numpy's exp is most of an E-step's time)."""
    peak = log_joint.max(axis=0)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    log_joint -= peak
    resp = np.exp(log_joint, out=log_joint)
    total = resp.sum(axis=0)
    resp /= total
    return resp, peak + np.log(total)


def _log_weights(weights: FloatArray) -> FloatArray:
    """log pi_k, with log 0 = -inf for a component that has lost all its weight (a valid value here)."""
    out = np.full(weights.shape, -np.inf)
    return np.log(weights, out=out, where=weights > 0)


def _check_samples(X: object, n_features: int | None = None, name: str = "X") -> FloatArray:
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
    samples = _check_samples(X, mixture.n_features)
    values = _log_gaussians(samples.T, mixture.means, mixture.precision_cholesky, mixture.log_determinants)
    return np.ascontiguousarray(values.T)


def log_density(X: FloatArray, mixture: GaussianMixture) -> FloatArray:
    """log G(x_j), eq. 6, shape (n_samples,): logsumexp over log pi_k + log N(x_j | mu_k, Sigma_k)."""
    samples = _check_samples(X, mixture.n_features)
    log_joint = _log_weights(mixture.weights)[:, None] + _log_gaussians(
        samples.T, mixture.means, mixture.precision_cholesky, mixture.log_determinants)
    return _logsumexp0(log_joint)


def responsibilities(X: FloatArray, mixture: GaussianMixture) -> FloatArray:
    """p_{k,j} of eq. 7, shape (n_samples, n_components), rows sum to 1; normalised in log space."""
    return _posterior(_check_samples(X, mixture.n_features), mixture)[0]


def _posterior(samples: FloatArray, mixture: GaussianMixture) -> tuple[FloatArray, FloatArray]:
    """:func:`responsibilities` (S, K) and :func:`log_density` (S,) from one pass over checked samples,
    both bit for bit (the same log-sum-exp: _normalised's is _logsumexp0's)."""
    log_joint = _log_weights(mixture.weights)[:, None] + _log_gaussians(
        samples.T, mixture.means, mixture.precision_cholesky, mixture.log_determinants)
    resp, log_norm = _normalised(log_joint)
    return np.ascontiguousarray(resp.T), log_norm


# --------------------------------------------------------------------------------------------------
# Standard EM with the eigenvalue floor (steps 2-3, eq. 7-11)
# --------------------------------------------------------------------------------------------------


def _floor(covariances: FloatArray, min_eigenvalue: float | FloatArray) -> FloatArray:
    """Raise each covariance to the floor: scalar f, Sigma >= f I; vector f (D,), Sigma >= diag(f) (Loewner)."""
    if np.ndim(min_eigenvalue) == 0:
        return _floor_scalar(covariances, float(min_eigenvalue))
    floor = np.asarray(min_eigenvalue, dtype=np.float64)
    if not _floor_binds(covariances, floor):  # fast path, as for a scalar floor
        return covariances
    # in coordinates scaled by sqrt(f) the floor is the identity: floor the eigenvalues there at 1
    root = np.sqrt(floor)
    outer = root[:, None] * root[None, :]
    white = covariances / outer
    eigenvalues, eigenvectors = np.linalg.eigh(white)
    low = eigenvalues[:, 0] < 1.0
    if not low.any():
        return covariances
    rebuilt = np.matmul(eigenvectors * np.maximum(eigenvalues, 1.0)[:, None, :], eigenvectors.transpose(0, 2, 1))
    rebuilt = 0.5 * (rebuilt + rebuilt.transpose(0, 2, 1)) * outer
    return np.where(low[:, None, None], rebuilt, covariances)


def _floor_scalar(covariances: FloatArray, min_eigenvalue: float) -> FloatArray:
    if not _floor_binds(covariances, min_eigenvalue):
        return covariances
    eigenvalues, eigenvectors = np.linalg.eigh(covariances)
    low = eigenvalues[:, 0] < min_eigenvalue  # eigh sorts ascending
    if not low.any():
        return covariances
    rebuilt = np.matmul(eigenvectors * np.maximum(eigenvalues, min_eigenvalue)[:, None, :],
                        eigenvectors.transpose(0, 2, 1))
    rebuilt = 0.5 * (rebuilt + rebuilt.transpose(0, 2, 1))
    return np.where(low[:, None, None], rebuilt, covariances)


def _floor_binds(covariances: FloatArray, floor: float | FloatArray) -> bool:
    """False when Sigma - f I (scalar f) or Sigma - diag(f) (vector f) has a Cholesky factor for every
    matrix of the stack (K, D, D): all its eigenvalues are above the floor, which leaves it unchanged.

    A diagonal entry Sigma_ii <= f_i answers True without the factorisation, which nearly every floor in
    EM fails (a component at the floor stays there) at about the cost of the eigendecomposition that
    follows. The answer is the factorisation's own: Sigma_ii - f_i rounds to <= 0 (a rounded difference
    has the sign of the exact one), and every Cholesky algorithm computes pivot i as that entry minus
    squares, each subtraction rounding to no more than it started from (fused multiply-add or not), so
    pivot i, if reached, is <= 0 and the factorisation fails.
    """
    if np.any(np.diagonal(covariances, axis1=1, axis2=2) <= floor):
        return True
    shift = np.diag(floor) if np.ndim(floor) else floor * np.eye(covariances.shape[-1])
    try:
        np.linalg.cholesky(covariances - shift)
        return False
    except np.linalg.LinAlgError:
        return True


def floor_eigenvalues(covariances: FloatArray, min_eigenvalue: float | FloatArray) -> FloatArray:
    r"""Step 3: raise every eigenvalue of each covariance below ``min_eigenvalue`` to it.

    Sigma = V diag(lambda) V^T becomes V diag(max(lambda, floor)) V^T; a covariance whose eigenvalues
    are all >= the floor is returned unchanged (bit for bit). This is also the exact maximiser of the
    M-step objective under the constraint lambda_min(Sigma) >= floor, so EM stays monotone with it.

    covariances : ndarray of shape (K, D, D), symmetric; min_eigenvalue > 0 in data units squared.
    A vector floor f of shape (D,) (one variance per column, e.g. s^2 and m^2) floors
    Sigma >= diag(f) instead: the same operation in coordinates scaled by sqrt(f), so still the exact
    constrained M-step.
    Returns a new (K, D, D) array.
    """
    covs = np.array(covariances, dtype=np.float64, copy=True)
    if covs.ndim != 3 or covs.shape[1] != covs.shape[2]:
        raise ValueError(f"`covariances` must have shape (K, D, D), got {covs.shape}.")
    _check_floor(min_eigenvalue, covs.shape[1])
    if not np.all(np.isfinite(covs)):
        raise ValueError("`covariances` has non-finite values.")
    return _floor(covs, min_eigenvalue if np.ndim(min_eigenvalue) else float(min_eigenvalue))


@dataclass(frozen=True, eq=False)
class EMResult:
    """What :func:`em` returns.

    mixture : GaussianMixture         after the last M-step
    log_likelihood : float            nats per sample, mean log G(x_j) of ``mixture`` on the data
    history : ndarray (n_iter + 1,)   mean log-likelihood of the initial mixture and after each M-step
    n_iter : int                      M-steps taken
    converged : bool                  the last change was <= tol before max_iter ran out
    """

    mixture: GaussianMixture
    log_likelihood: float
    history: FloatArray
    n_iter: int
    converged: bool


def _e_step(XT: FloatArray, weights: FloatArray, means: FloatArray,
            covariances: FloatArray) -> tuple[FloatArray, float]:
    """Responsibilities (K, n) of eq. 7 and the mean log-likelihood of the current parameters."""
    chol = np.linalg.cholesky(covariances)
    log_dets = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    log_joint = _log_gaussians(XT, means, _inverse_lower(chol), log_dets)
    log_joint += _log_weights(weights)[:, None]
    resp, log_norm = _normalised(log_joint)
    return resp, float(log_norm.mean())


def _m_step(X: FloatArray, XT: FloatArray, resp: FloatArray, means: FloatArray, covariances: FloatArray,
            min_eigenvalue: float | FloatArray,
            masks: FloatArray | None = None) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eq. 8-11 then the step-3 floor. A component with no responsibility keeps its mean and covariance
    and gets weight 0 (elimination, step 4, removes it). ``masks`` (K, D, D) of 0/1: block-diagonal
    components, whose maximum-likelihood covariance is the blocks of eq. 11's, floored block by block
    (the floor of a block-diagonal matrix is block-diagonal: a matrix function of it)."""
    totals = resp.sum(axis=1)  # E_k, eq. 8
    empty = totals <= 0.0
    safe = np.where(empty, 1.0, totals)
    new_means = (resp @ X) / safe[:, None]  # eq. 10
    centred = XT[None, :, :] - new_means[:, :, None]  # (K, D, n)
    scatter = np.matmul(centred * resp[:, None, :], centred.transpose(0, 2, 1))
    scatter /= safe[:, None, None]
    scatter = 0.5 * (scatter + scatter.transpose(0, 2, 1)) + _ridge(min_eigenvalue, X.shape[1])  # eq. 11
    if empty.any():
        new_means[empty] = means[empty]
        scatter[empty] = covariances[empty]
    return totals / totals.sum(), new_means, _floor_structured(scatter, masks, min_eigenvalue)  # eq. 9: E_k / S


def mixture_from_responsibilities(X: FloatArray, resp: FloatArray, *,
                                  min_eigenvalue: float | FloatArray) -> GaussianMixture:
    """One M-step (eq. 8-11, then step 3's floor) from given responsibilities ``resp`` (n_samples, K),
    e.g. another mixture's on the same samples in other coordinates; every component needs some weight."""
    samples = _check_samples(X)
    weights = np.asarray(resp, dtype=np.float64)
    if weights.shape[0] != len(samples) or weights.ndim != 2 or not np.all(weights.sum(axis=0) > 0):
        raise ValueError(f"`resp` must be (n_samples, K) with weight on every component, got {weights.shape}.")
    resp_t = np.ascontiguousarray(weights.T)
    k, d = resp_t.shape[0], samples.shape[1]
    return GaussianMixture(*_m_step(samples, np.ascontiguousarray(samples.T), resp_t, np.zeros((k, d)),
                                    np.zeros((k, d, d)), min_eigenvalue))


Parameters = tuple[FloatArray, FloatArray, FloatArray]  # weights, means, covariances


def _extrapolate(theta0: Parameters, theta1: Parameters, theta2: Parameters) -> Parameters | None:
    r"""SQUAREM's extrapolation (Varadhan and Roland 2008, scheme S3) from two EM steps.

    theta' = theta0 - 2 a r + a^2 v with r = theta1 - theta0, v = theta2 - 2 theta1 + theta0,
    a = -|r| / |v|; a is halved towards -1 (where theta' = theta2) until the weights are >= 0 and
    every covariance is positive definite. None when no step beyond theta2 is valid.
    """
    r = [b - a for a, b in zip(theta0, theta1, strict=True)]
    v = [c - 2.0 * b + a for a, b, c in zip(theta0, theta1, theta2, strict=True)]
    norm_r = math.sqrt(sum(float(np.vdot(x, x)) for x in r))
    norm_v = math.sqrt(sum(float(np.vdot(x, x)) for x in v))
    if norm_v == 0.0:
        return None
    alpha = -norm_r / norm_v
    for _ in range(8):
        if alpha > -1.0 - 1e-3:  # a = -1 is theta2 itself
            return None
        weights, means, covs = (a - 2.0 * alpha * b + alpha * alpha * c for a, b, c in zip(theta0, r, v,
                                                                                         strict=True))
        if np.all(weights >= 0):
            try:
                np.linalg.cholesky(covs)
                return weights, means, covs
            except np.linalg.LinAlgError:
                pass
        alpha = 0.5 * (alpha - 1.0)
    return None


def _em_arrays(X: FloatArray, mixture: GaussianMixture, max_iter: int, tol: float,
               min_eigenvalue: float | FloatArray, accelerate: bool = False,
               masks: FloatArray | None = None) -> EMResult:
    """EM on plain arrays. ``accelerate``: after every two EM steps try a SQUAREM extrapolation,
    followed by one EM step, and keep it only if it beats the second step (so the likelihood still
    never falls and the fixed points are EM's). ``masks``: fixed block-diagonal structures (_m_step);
    an extrapolation of block-diagonal steps stays block-diagonal."""
    XT = np.ascontiguousarray(X.T)
    theta: Parameters = (mixture.weights, mixture.means, mixture.covariances)
    resp, log_lik = _e_step(XT, *theta)
    history = [log_lik]
    converged = False

    def em_step(params: Parameters, params_resp: FloatArray) -> tuple[Parameters, FloatArray, float]:
        new = _m_step(X, XT, params_resp, params[1], params[2], min_eigenvalue, masks)
        return (new, *_e_step(XT, *new))

    while len(history) <= max_iter and not converged:
        previous = theta
        theta, resp, new_log_lik = em_step(theta, resp)
        history.append(new_log_lik)
        converged, log_lik = new_log_lik - log_lik <= tol, new_log_lik
        if converged or not accelerate or len(history) > max_iter:
            continue
        first = theta
        theta, resp, new_log_lik = em_step(theta, resp)
        history.append(new_log_lik)
        converged, log_lik = new_log_lik - log_lik <= tol, new_log_lik
        if converged or len(history) > max_iter:
            continue
        jump = _extrapolate(previous, first, theta)
        if jump is not None:
            jumped, jumped_resp, jumped_log_lik = em_step(jump, _e_step(XT, *jump)[0])
            if jumped_log_lik >= log_lik:
                history.append(jumped_log_lik)
                theta, resp, log_lik = jumped, jumped_resp, jumped_log_lik
    result = GaussianMixture(*theta)
    history_array = np.array(history)
    history_array.setflags(write=False)
    return EMResult(result, history[-1], history_array, len(history) - 1, converged)


def em(X: FloatArray, initial: GaussianMixture, *, max_iter: int = 500, tol: float = 1e-6,
       min_eigenvalue: float = 1e-6, accelerate: bool = False,
       blocks: Sequence[Blocks] | None = None) -> EMResult:
    r"""Standard EM (steps 2-3, eq. 7-11) from ``initial`` until the mean log-likelihood gains <= ``tol``.

    E-step: responsibilities p_{k,j} (eq. 7) in log space; M-step: E_k (eq. 8), pi_k = E_k / S (eq. 9),
    means (eq. 10), covariances (eq. 11), then the eigenvalue floor (step 3, :func:`floor_eigenvalues`)
    with ``min_eigenvalue`` in the units of X squared. Running out of ``max_iter`` warns
    (ConvergenceWarning) and returns ``converged=False``.

    ``accelerate`` adds SQUAREM (Varadhan and Roland 2008): after every two EM steps the parameters are
    extrapolated along the path and one EM step is taken from there; the result is kept only if its
    likelihood beats the second step's. The likelihood still never falls, the fixed points are EM's,
    and slowly converging fits (overlapping components along a trajectory) need 2-4x fewer steps.
    ``n_iter`` and ``history`` then count the M-steps kept.

    ``blocks`` (one :data:`Blocks` per component, e.g. :func:`mixture_blocks` of a fitted mixture) keeps
    each covariance block-diagonal: the M-step takes the blocks of eq. 11's covariance (their exact
    maximum-likelihood estimate) and floors each block; the initial covariances are cut to them.
    """
    samples = _check_samples(X, initial.n_features)
    _check_iteration_options(max_iter=max_iter, tol=tol, min_eigenvalue=min_eigenvalue)
    masks = None
    if blocks is not None:
        if len(blocks) != initial.n_components:
            raise ValueError(f"`blocks` gives {len(blocks)} structures for {initial.n_components} components.")
        for structure in blocks:
            if sorted(f for block in structure for f in block) != list(range(initial.n_features)):
                raise ValueError(f"`blocks` {structure!r} is not a partition of the {initial.n_features} features.")
        masks = _block_masks(blocks, initial.n_features)  # the blocks of a PD matrix are PD: no floor needed
        initial = GaussianMixture(initial.weights, initial.means, initial.covariances * masks)
    result = _em_arrays(samples, initial, max_iter, tol, min_eigenvalue, accelerate, masks)
    if not result.converged:
        warnings.warn(
            f"em: stopped at max_iter={max_iter} before the mean log-likelihood gain fell to tol={tol:g} "
            f"(last gain {result.history[-1] - result.history[-2]:.3g}); raise max_iter or tol.",
            ConvergenceWarning, stacklevel=2)
    return result


def _check_iteration_options(*, max_iter: int, tol: float, min_eigenvalue: float | FloatArray) -> None:
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"`max_iter` must be an integer >= 1, got {max_iter!r}.")
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"`tol` must be a finite number >= 0, got {tol!r}.")
    _check_floor(min_eigenvalue)


def _check_floor(min_eigenvalue: float | FloatArray, n_features: int | None = None) -> None:
    values = np.asarray(min_eigenvalue, dtype=np.float64)
    if values.ndim > 1 or (values.ndim == 1 and n_features is not None and values.shape != (n_features,)) \
            or not (np.all(np.isfinite(values)) and np.all(values > 0)) or values.size == 0:
        raise ValueError(f"`min_eigenvalue` must be a finite number > 0 (or one per feature), "
                         f"got {min_eigenvalue!r}.")


# --------------------------------------------------------------------------------------------------
# Leave-one-group-out M-steps by downdating sufficient statistics (calibration; docs/design.md, "Speed")
# --------------------------------------------------------------------------------------------------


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
    samples = _check_samples(X, mixture.n_features)
    labels = np.asarray(groups, dtype=np.int64)
    if labels.shape != (len(samples),) or labels.min() < 0:
        raise ValueError(f"`groups` must hold one label >= 0 per row ({len(samples)}), got shape {labels.shape}.")
    return _group_statistics(samples, mixture, labels, responsibilities(samples, mixture))


def _block_size(labels: NDArray[np.int64]) -> int | None:
    """m when the rows are G contiguous blocks of m rows in label order (labels 0, .., 0, 1, .., G-1;
    the pipeline stacks every piece's resampled rows so), else None."""
    n_groups = int(labels.max()) + 1
    size = len(labels) // n_groups
    return size if np.array_equal(labels, np.repeat(np.arange(n_groups), size)) else None


def _group_statistics(samples: FloatArray, mixture: GaussianMixture, labels: NDArray[np.int64],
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


def _group_rows(samples: FloatArray, labels: NDArray[np.int64]) -> tuple[FloatArray, int] | None:
    """Each group's rows transposed, (G, D, m), when the groups are equal contiguous blocks of m rows
    (:func:`_block_size`), with m; else None. Each group's (D, m) is C-contiguous, as its own copy."""
    size = _block_size(labels)
    if size is None:
        return None
    return np.ascontiguousarray(samples.reshape(-1, size, samples.shape[1]).transpose(0, 2, 1)), size


def _remaining_moments(statistics: GroupStatistics) -> tuple[FloatArray, FloatArray, FloatArray]:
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


def _floor_structured(scatter: FloatArray, structure: NDArray[np.bool_] | FloatArray | None,
                      min_eigenvalue: float | FloatArray) -> FloatArray:
    """Step 3's floor on a stack (..., K, D, D), keeping the zeros of ``structure`` (K, D, D; bool or
    0/1; None: every entry free) zero: the floor of a block-diagonal matrix, floored block by block."""
    shape = scatter.shape
    flat = scatter.reshape(-1, shape[-2], shape[-1])
    if structure is None or structure.all():
        return _floor(flat, min_eigenvalue).reshape(shape)
    mask = np.broadcast_to(structure, shape).reshape(flat.shape)
    return (_floor(flat * mask, min_eigenvalue) * mask).reshape(shape)


def _ridge(min_eigenvalue: float | FloatArray, n_features: int) -> FloatArray:
    """The M-step's additive ridge (D, D), read-only: RIDGE_SHARE of a vector floor's spatial columns
    (column 0 is time: none), zero for a scalar floor (the relative rule keeps the paper's pure floor)."""
    if np.ndim(min_eigenvalue) == 0:
        return _vector_ridge((0.0,) * n_features, 0.0)
    return _vector_ridge(tuple(np.asarray(min_eigenvalue, dtype=np.float64).tolist()), RIDGE_SHARE)


@functools.lru_cache(maxsize=256)
def _vector_ridge(floor: tuple[float, ...], share: float) -> FloatArray:
    """_ridge, built once per floor (every M-step of a fit adds the same one)."""
    shares = np.full(len(floor), share)
    shares[0] = 0.0
    ridge = np.diag(shares * np.array(floor))
    ridge.setflags(write=False)
    return ridge


def _regularised(scatter: FloatArray, structure: NDArray[np.bool_] | FloatArray | None,
                 min_eigenvalue: float | FloatArray) -> FloatArray:
    """An estimated covariance stack (..., D, D) made a component's: the ridge (:func:`_ridge`), then step
    3's floor, block by block (:func:`_floor_structured`). :func:`_m_step` adds the ridge itself, before a
    component with no responsibility takes back its old covariance."""
    return _floor_structured(scatter + _ridge(min_eigenvalue, scatter.shape[-1]), structure, min_eigenvalue)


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
    _check_floor(min_eigenvalue, statistics.mixture.n_features)
    n_groups = len(statistics.counts)
    if not 0 <= held_out < n_groups:
        raise ValueError(f"`held_out` must be a group in [0, {n_groups}), got {held_out}.")
    totals, means, scatter = _remaining_moments(statistics)
    if not totals[held_out].sum() > 0:
        raise ValueError("no rows remain without the held-out group.")
    covariances = _regularised(scatter[held_out], statistics.mixture.covariances != 0.0, min_eigenvalue)
    return GaussianMixture(totals[held_out] / totals[held_out].sum(), means[held_out], covariances)


# --------------------------------------------------------------------------------------------------
# Steps 1, 4, 5, 6
# --------------------------------------------------------------------------------------------------


def initial_mixture(X: FloatArray, rng: np.random.Generator, *,
                    min_eigenvalue: float | FloatArray) -> GaussianMixture:
    """Step 1: one component with its mean at a random sample and the data covariance (floored)."""
    samples = _check_samples(X)
    centred = samples - samples.mean(axis=0)
    covariance = _regularised((centred.T @ centred / len(samples))[None], None, min_eigenvalue)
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

    samples = _check_samples(X)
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
    return GaussianMixture(counts[kept] / counts[kept].sum(), means, _regularised(scatter, None, min_eigenvalue))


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
    white = np.matmul(_inverse_lower(chol.reshape(k * k, d, d)), diff.reshape(k * k, d, 1)).reshape(k, k, d)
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
    samples = _check_samples(X, mixture.n_features)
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


# --------------------------------------------------------------------------------------------------
# Model selection criteria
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
    samples = _check_samples(X, mixture.n_features)
    return _message_length(float(log_density(samples, mixture).sum()), mixture, len(samples))


def bic(X: FloatArray, mixture: GaussianMixture) -> float:
    """Bayesian information criterion, -2 log p(X | theta) + P log S with P = :func:`free_parameters`
    (K N + K - 1 for full covariances); lower is better (scikit-learn's convention)."""
    samples = _check_samples(X, mixture.n_features)
    return _bic(float(log_density(samples, mixture).sum()), mixture, len(samples))


_CRITERIA: dict[str, Callable[[float, GaussianMixture, int], float]] = {"mml": _message_length,
                                                                        "bic": _bic}


# --------------------------------------------------------------------------------------------------
# Covariance structure selection (BIC over block-diagonal structures)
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
    floored = _regularised(np.broadcast_to(scatter[:, None], (k, n_masks, d, d)), masks, min_eigenvalue)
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
    samples = _check_samples(X, mixture.n_features)
    _check_iteration_options(max_iter=max_iter, tol=tol, min_eigenvalue=min_eigenvalue)
    evidence = float(len(samples) if n_effective is None else n_effective)
    if not (math.isfinite(evidence) and evidence >= 1):
        raise ValueError(f"`n_effective` must be a number >= 1, got {n_effective!r}.")
    d = mixture.n_features
    partitions = block_partitions(d)
    masks = _partition_masks(d)
    log_n = math.log(evidence)
    penalties = np.array([covariance_parameters(p) for p in partitions], dtype=np.float64) * log_n
    XT = np.ascontiguousarray(samples.T)
    theta: Parameters = (mixture.weights, mixture.means, mixture.covariances)
    resp, log_lik = _e_step(XT, *theta)
    value = -2.0 * evidence * log_lik + free_parameters(mixture) * log_n
    fixed = (mixture.n_components * (d + 1) - 1) * log_n  # means and weights: the same in every structure
    for _ in range(max_iter):
        theta, chosen = _structure_m_step(samples, XT, resp, theta[1], theta[2], min_eigenvalue, masks,
                                          penalties, evidence / len(samples))
        resp, log_lik = _e_step(XT, *theta)
        new_value = -2.0 * evidence * log_lik + float(chosen.sum()) + fixed
        if value - new_value <= 2.0 * evidence * tol:
            break
        value = new_value
    return GaussianMixture(*theta)


def _check_groups(groups: object, n: int) -> NDArray[np.int64]:
    labels = np.asarray(groups)
    if labels.shape != (n,) or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"`groups` must be {n} integer labels (one per row), got shape {labels.shape}.")
    if len(np.unique(labels)) < 2:
        raise ValueError("`groups` must hold >= 2 groups to leave one out.")
    return labels.astype(np.int64)


def _group_labels(groups: object, n: int) -> NDArray[np.int64]:
    """The groups as labels 0..G-1 (in the order of their sorted values)."""
    return np.unique(_check_groups(groups, n), return_inverse=True)[1].astype(np.int64)


def cross_validated_structure(X: FloatArray, groups: object, mixture: GaussianMixture, *,
                              min_eigenvalue: float | FloatArray) -> tuple[Blocks, ...]:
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
    """
    samples = _check_samples(X, mixture.n_features)
    labels = _group_labels(groups, len(samples))
    d = mixture.n_features
    partitions = block_partitions(d)
    masks = _partition_masks(d)
    resp = responsibilities(samples, mixture)  # (n, K): the fixed weights and the statistics' own
    statistics = _group_statistics(samples, mixture, labels, resp)
    _, means, scatter = _remaining_moments(statistics)  # (G, K, D), (G, K, D, D)
    n_groups, k = means.shape[:2]
    trial = _regularised(np.broadcast_to(scatter[:, :, None], (n_groups, k, len(masks), d, d)), masks,
                         min_eigenvalue)  # every group, component and structure
    chol = np.linalg.cholesky(trial.reshape(-1, d, d))
    log_dets = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1).reshape(n_groups, k * len(masks))
    precision = _inverse_lower(chol).reshape(n_groups, k * len(masks), d, d)
    centres = np.repeat(means, len(masks), axis=1)  # (G, K P, D)
    per_group = np.zeros((n_groups, k, len(partitions)))
    blocks = _group_rows(samples, labels)
    if blocks is not None:  # equal contiguous groups: every group's log-densities in one batched call
        log_n = _log_gaussians(blocks[0], centres, precision, log_dets).reshape(n_groups, k, len(masks), -1)
    for g in range(n_groups):
        if blocks is None:
            test = labels == g
            scores = _log_gaussians(np.ascontiguousarray(samples[test].T), centres[g], precision[g],
                                    log_dets[g]).reshape(k, len(masks), -1)
            weights = resp[test]
        else:  # the same (K, P, m) and (m, K) layouts as the copies above
            scores, weights = log_n[g], resp[g * blocks[1]:(g + 1) * blocks[1]]
        per_group[g] = np.einsum("kpj,jk->kp", scores, weights)
    agreed = (per_group > per_group[..., :1]).sum(axis=0) >= n_groups - 1  # (K, P): beats full on G - 1 groups
    agreed[:, 0] = True  # the full covariance is always a candidate
    total = np.where(agreed, per_group.sum(axis=0), -np.inf)
    return tuple(partitions[int(b)] for b in np.argmax(total, axis=1))


def _downdated_held_out(samples: FloatArray, labels: NDArray[np.int64], statistics: GroupStatistics,
                        min_eigenvalue: float | FloatArray) -> FloatArray:
    """Every group's downdated M-step (:func:`downdated_m_step`) at once, each scoring its own rows:
    the mean log-likelihood per sample of each group, shape (G,). ``statistics``: group_statistics of
    the samples and labels."""
    mixture = statistics.mixture
    totals, means, scatter = _remaining_moments(statistics)
    n_groups, k, d = means.shape
    covariances = _regularised(scatter, mixture.covariances != 0.0, min_eigenvalue)
    chol = np.linalg.cholesky(covariances.reshape(n_groups * k, d, d))
    precision = _inverse_lower(chol).reshape(n_groups, k, d, d)
    log_dets = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1).reshape(n_groups, k)
    log_weights = _log_weights(totals / totals.sum(axis=1, keepdims=True))
    blocks = _group_rows(samples, labels)
    if blocks is not None:  # equal contiguous groups: all at once, each as in the loop below
        log_joint = _log_gaussians(blocks[0], means, precision, log_dets)
        return _logsumexp0(log_joint + log_weights[:, :, None]).mean(axis=1)
    values = []
    for g in range(n_groups):
        log_joint = _log_gaussians(np.ascontiguousarray(samples[labels == g].T), means[g], precision[g], log_dets[g])
        values.append(float(_logsumexp0(log_joint + log_weights[g][:, None]).mean()))
    return np.array(values)


def held_out_by_group(X: FloatArray, groups: object, mixture: GaussianMixture, *,
                      min_eigenvalue: float | FloatArray) -> FloatArray:
    """:func:`held_out_log_likelihood` (downdate) per group, shape (G,): group g's mean log G(x) under
    ``mixture`` refitted without it, in the order of the sorted group labels."""
    samples = _check_samples(X, mixture.n_features)
    labels = _group_labels(groups, len(samples))
    return _downdated_held_out(samples, labels, group_statistics(samples, mixture, labels), min_eigenvalue)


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
    samples = _check_samples(X, mixture.n_features)
    labels = _group_labels(groups, len(samples))
    if refit == "downdate":
        statistics = group_statistics(samples, mixture, labels)
        return float(np.mean(_downdated_held_out(samples, labels, statistics, min_eigenvalue)))
    if refit != "em":
        raise ValueError(f"`refit` must be 'downdate' or 'em', got {refit!r}.")
    masks = _block_masks(mixture_blocks(mixture), mixture.n_features)
    values = []
    for g in range(int(labels.max()) + 1):
        refitted = _em_arrays(samples[labels != g], mixture, max_iter, 1e-6, min_eigenvalue, True, masks).mixture
        values.append(float(log_density(samples[labels == g], refitted).mean()))
    return float(np.mean(values))


# --------------------------------------------------------------------------------------------------
# Coordinates
# --------------------------------------------------------------------------------------------------


def column_scaling(X: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per-column mean and standard deviation of X, shape (D,) each; a constant column gets scale 1."""
    samples = _check_samples(X)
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


# --------------------------------------------------------------------------------------------------
# The split/merge EM loop (steps 1-8)
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FitProgress:
    """One outer iteration of :func:`fit_mixture` (passed to ``callback`` and kept in the history).

    iteration : int          1-based outer iteration
    max_outer : int
    n_components : int       of the mixture evaluated this iteration (after EM and elimination)
    log_likelihood : float   nats per sample, mean log G(x) in the units of X
    criterion : float        its criterion value (lower is better)
    move : str               what was done after evaluation: "merge 0+2", "split 1 (axis 0)", ...
    em_iterations : int      EM steps this iteration (all EM runs)
    em_converged : bool      every EM run this iteration converged
    best_criterion : float   best so far, including this iteration
    best_iteration : int
    """

    iteration: int
    max_outer: int
    n_components: int
    log_likelihood: float
    criterion: float
    move: str
    em_iterations: int
    em_converged: bool
    best_criterion: float
    best_iteration: int


@dataclass(frozen=True, eq=False)
class MixtureFit:
    """What :func:`fit_mixture` returns.

    mixture : GaussianMixture           the best by ``criterion_name`` over all outer iterations, X's units
    criterion : float                   its value (nats for "mml"; -2 x nats + penalty for "bic")
    criterion_name : str                "mml" or "bic"
    log_likelihood : float              nats per sample, mean log G(x) of ``mixture`` on X
    n_components : int
    best_iteration : int                1-based outer iteration that produced ``mixture``
    history : tuple of FitProgress      one per outer iteration run
    moves : tuple of str                the ``move`` of each outer iteration
    converged : bool                    the EM runs behind ``mixture`` converged within max_em
    stop_reason : str                   "max_outer", "patience" or "no move"
    by_size : tuple of GaussianMixture  per number of components seen, the one of lowest criterion,
                                        ascending in size (what a budget may fall back to)
    by_size_criterion : tuple of float  their criterion values
    """

    mixture: GaussianMixture
    criterion: float
    criterion_name: str
    log_likelihood: float
    n_components: int
    best_iteration: int
    history: tuple[FitProgress, ...]
    moves: tuple[str, ...]
    converged: bool
    stop_reason: str
    by_size: tuple[GaussianMixture, ...] = ()
    by_size_criterion: tuple[float, ...] = ()


def _choose_split(Z: FloatArray, mixture: GaussianMixture, min_eigenvalue: float | FloatArray,
                  exclude: set[int], n_effective: float | None = None) -> int | None:
    """The component with the largest J(k) (eq. 12) among those not in ``exclude`` that can feed two
    children past elimination (pi_k S >= 2 K) and whose major axis can be split; None if there is none."""
    n = len(Z) if n_effective is None else n_effective
    eligible = mixture.weights * n >= 2 * parameters_per_component(mixture.n_features)
    eligible[[k for k in exclude if k >= 0]] = False
    if not eligible.any():
        return None
    per_axis = split_divergence_axes(Z, mixture)
    usable = splittable_axes(mixture, min_eigenvalue) & np.isfinite(per_axis) & eligible[:, None]
    if not usable[:, 0].any():  # axis 0 (the major axis) is the one split_component uses
        return None
    total = np.where(usable[:, 0], np.where(usable, per_axis, 0.0).sum(axis=1), -np.inf)
    k = int(np.argmax(total))
    return k


LOO_GROWTH_PATIENCE = 2  # sizes past the search's largest tried without a held-out gain before stopping
_MERGE_ONLY = -1  # marks "merge without a split" in the set of moves tried from the best mixture


@dataclass(frozen=True, eq=False)
class _Best:
    value: float
    standardised: GaussianMixture
    in_units: GaussianMixture
    iteration: int
    converged: bool
    log_likelihood: float


def _loo_candidate(Z: FloatArray, labels: NDArray[np.int64], mixture: GaussianMixture, candidate: _Best,
                   evidence: float, min_eigenvalue: float | FloatArray, scale: FloatArray,
                   offset: FloatArray) -> _Best:
    """A standardised mixture scored by -2 evidence x its held-out log-likelihood per sample in X's units."""
    log_scale = float(np.log(scale).sum())  # log-densities in X's units = standardised - this
    # held_out_log_likelihood (downdate) and log_density, sharing the one pass of responsibilities
    groups = _group_labels(labels, len(Z))
    resp, log_densities = _posterior(Z, mixture)
    statistics = _group_statistics(Z, mixture, groups, resp)
    held_out = float(np.mean(_downdated_held_out(Z, groups, statistics, min_eigenvalue))) - log_scale
    return _Best(-2.0 * evidence * held_out, mixture, affine_mixture(mixture, scale, offset), candidate.iteration,
                 candidate.converged, float(log_densities.mean()) - log_scale)


def fit_mixture(X: FloatArray, *, rng: np.random.Generator, max_outer: int = 45, max_em: int = 500,
                tol: float = 1e-6, criterion: Criterion = "bic", min_eigenvalue: float = 1e-2,
                merge_threshold: float = 0.1, patience: int | None = 10, revert_worse: bool = True,
                accelerate: bool = True, callback: Callable[[FitProgress], None] | None = None,
                floor: FloatArray | None = None, n_effective: float | None = None,
                covariance: Literal["full", "select"] = "full", groups: object | None = None) -> MixtureFit:
    r"""The split/merge EM of section 2.1.4: fit a Gaussian mixture of unknown size to X (S, D).

    Each column is standardised (mean 0, std 1; a constant column keeps std 1) and the result mapped
    back, so ``min_eigenvalue`` (step 3) is in standardised units, whatever each column's unit (s or
    normalised length), and rescaling a column does not change the fit. The default 1e-2 keeps every
    component's standard deviation >= 10 % of the data's in every direction: with a few demonstrations
    a thinner component hugs one demonstration and generalises badly to the next (see the design notes).

    Outer iteration t = 1..max_outer:

    1. (t = 1) one component, :func:`initial_mixture`;
    2-3. :func:`em` with the floor, at most ``max_em`` steps, until the mean gain is <= ``tol``;
    4. :func:`annihilate` components with pi < K/S, re-running EM after a removal;
    * score the result by ``criterion`` and keep the best mixture seen (the paper admits its stopping
      rule is imprecise). "bic" (default, :func:`bic`) charges every component (N + 1)/2 log S nats;
      "mml" (:func:`message_length`, Figueiredo and Jain 2002) charges a component only
      (N/2) log(S pi / 12) plus a constant, so small components are cheap: it kept a split child of
      one Gaussian blob in 5 of 8 seeded three-blob sets, and on synthetic trajectory sets it fits
      about 1.5-2x as many components for a held-out likelihood 0.18 nats/sample lower on one and
      0.09 higher on the other. Samples along a trajectory are strongly
      correlated (the effective sample size is far below S), so the heavier penalty is the safer one.
      With ``revert_worse`` (default) a result that does not lower the criterion is undone and the
      next move starts again from the best mixture, skipping the splits already tried from it (the
      acceptance test of SMEM, the paper's ref. [9]); ``revert_worse=False`` continues from the last
      mixture, as the paper does;
    5. :func:`merge_candidates` (Bhattacharyya distance < ``merge_threshold``) -> :func:`merge_components`;
    6. split (:func:`split_component`, along the major axis) the component of largest J(k) (eq. 12,
       :func:`split_divergence`) among those with pi S >= 2K; not on the last iteration;
    7-8. stop after ``max_outer`` iterations; or when the criterion has not improved for ``patience``
       iterations (``patience=None`` never stops on this ground); or when every move from the best
       mixture has been tried ("exhausted"), or no move is possible at all ("no move").

    ``floor`` (D,), in X's units squared, replaces ``min_eigenvalue`` by a per-column floor
    Sigma >= diag(floor) (e.g. s^2 for time, m^2 for space: a floor with a physical meaning rather than
    a fraction of each column's spread). ``n_effective`` is the number of independent observations
    the S rows stand for (rows interpolated densely along a few trajectories are not independent):
    the criterion then scores the log-likelihood scaled by n_effective / S and charges log n_effective
    per parameter, elimination (step 4) destroys components with pi < K / n_effective, and a split
    needs pi n_effective >= 2K. None: every row is an observation (the paper's S).

    ``covariance="select"`` (BIC only) then chooses each component's covariance structure, full or
    block-diagonal, by the same criterion: :func:`select_structure` from the best mixture of every
    size, and the best (size, structure) by BIC wins ("full": the paper's full covariances).

    ``groups`` (one integer label per row, e.g. the demonstration it comes from; >= 3 groups) selects
    by leave-one-group-out likelihood instead of BIC once the split/merge search is done: per size,
    the best mixture's structures by :func:`cross_validated_structure` (with ``covariance="select"``),
    and the size of highest :func:`held_out_log_likelihood` (one downdated M-step per group) wins.
    BIC's search stops where BIC does, so the sizes past its largest are tried too (EM from
    :func:`kmeans_mixture`, scored the same way) until ``LOO_GROWTH_PATIENCE`` sizes in a row gain no
    held-out likelihood, elimination strikes, or a component would hold fewer observations than it
    has parameters. The winner is then refined by EM with its structures on all rows (if that lowers
    its held-out likelihood below another size's, that size is refined in turn, until the best is
    refined). The
    criterion reported is then -2 n_effective x that held-out mean log-likelihood (``criterion_name``
    "loo"), so lower is still better.

    Every EM run uses SQUAREM acceleration unless ``accelerate=False`` (see :func:`em`); EM runs that
    exhaust ``max_em`` produce one ConvergenceWarning at the end. ``callback`` receives a
    :class:`FitProgress` after every outer iteration. Deterministic: the same X and the same seeded
    ``rng`` give a bit-identical mixture (the only draws are step 1's sample, each split's u and the
    k-means seeds of the grown sizes).
    """
    samples = _check_samples(X)
    if len(samples) < 2:
        raise ValueError(f"`X` needs >= 2 samples to fit a mixture, got {len(samples)}.")
    _check_iteration_options(max_iter=max_em, tol=tol, min_eigenvalue=min_eigenvalue)
    if floor is not None:
        _check_floor(floor, samples.shape[1])
    if n_effective is not None and not (math.isfinite(n_effective) and 1 <= n_effective):
        raise ValueError(f"`n_effective` must be a number >= 1, got {n_effective!r}.")
    if int(max_outer) != max_outer or max_outer < 1:
        raise ValueError(f"`max_outer` must be an integer >= 1, got {max_outer!r}.")
    if patience is not None and (int(patience) != patience or patience < 1):
        raise ValueError(f"`patience` must be an integer >= 1 or None, got {patience!r}.")
    if criterion not in _CRITERIA:
        raise ValueError(f"`criterion` must be one of {sorted(_CRITERIA)}, got {criterion!r}.")
    if covariance not in ("full", "select") or (covariance == "select" and criterion != "bic"):
        raise ValueError(f"`covariance` must be 'full' or (with criterion 'bic') 'select', got {covariance!r}.")
    score = _CRITERIA[criterion]
    n = len(samples)
    evidence = float(n if n_effective is None else n_effective)
    offset, scale = column_scaling(samples)
    Z = (samples - offset) / scale
    if floor is not None:  # the per-column floor in standardised units
        min_eigenvalue = np.asarray(floor, dtype=np.float64) / scale**2

    current = initial_mixture(Z, rng, min_eigenvalue=min_eigenvalue)
    history: list[FitProgress] = []
    best: _Best | None = None
    tried: set[int] = set()  # split candidates already tried from the best mixture (revert_worse)
    per_size: dict[int, _Best] = {}
    unconverged_runs = 0
    stop_reason = "max_outer"
    for iteration in range(1, max_outer + 1):
        result = _em_arrays(Z, current, max_em, tol, min_eigenvalue, accelerate)
        steps, converged, moves = result.n_iter, result.converged, []
        mixture, removed = annihilate(result.mixture, evidence)
        while removed:
            unconverged_runs += not result.converged
            moves.append("annihilate " + ",".join(map(str, removed)))
            result = _em_arrays(Z, mixture, max_em, tol, min_eigenvalue, accelerate)
            steps, converged = steps + result.n_iter, converged and result.converged
            mixture, removed = annihilate(result.mixture, evidence)
        unconverged_runs += not result.converged

        in_units = affine_mixture(mixture, scale, offset)
        total_log_lik = float(log_density(samples, in_units).sum())
        mean_log_lik = total_log_lik / n
        value = score(total_log_lik * evidence / n, in_units, evidence)
        candidate = _Best(value, mixture, in_units, iteration, converged, mean_log_lik)
        if in_units.n_components not in per_size or value < per_size[in_units.n_components].value:
            per_size[in_units.n_components] = candidate
        improved = best is None or value < best.value
        if improved:
            best = candidate
            tried = set()
        elif patience is not None and iteration - best.iteration >= patience:
            stop_reason = "patience"
        base = mixture
        if not improved and revert_worse:
            base = best.standardised
            moves.append(f"revert to {best.iteration}")

        if iteration < max_outer and stop_reason == "max_outer":
            pairs = merge_candidates(base, merge_threshold)
            merged = merge_components(base, pairs) if pairs else base
            choice = _choose_split(Z, merged, min_eigenvalue, tried if revert_worse else set(), evidence)
            if choice is not None:
                if revert_worse:
                    tried.add(choice)
                current = split_component(merged, choice, rng)
                moves.append(("merge " + ", ".join(f"{i}+{j}" for i, j in pairs) + "; " if pairs else "")
                             + f"split {choice}")
            elif pairs and not (revert_worse and _MERGE_ONLY in tried):
                tried.add(_MERGE_ONLY)
                current = merged
                moves.append("merge " + ", ".join(f"{i}+{j}" for i, j in pairs))
            else:
                stop_reason = "exhausted" if tried else "no move"

        progress = FitProgress(
            iteration=iteration, max_outer=max_outer, n_components=in_units.n_components,
            log_likelihood=mean_log_lik, criterion=value,
            move="; ".join(moves) if moves else "none", em_iterations=steps, em_converged=converged,
            best_criterion=best.value, best_iteration=best.iteration)
        history.append(progress)
        if callback is not None:
            callback(progress)
        if stop_reason != "max_outer":
            break

    if unconverged_runs:
        warnings.warn(
            f"fit_mixture: {unconverged_runs} EM run(s) stopped at max_em={max_em} before the mean "
            f"log-likelihood gain fell to tol={tol:g}; raise max_em or tol.", ConvergenceWarning,
            stacklevel=2)
    if groups is not None:
        labels = _check_groups(groups, n)
        structures: dict[int, FloatArray] = {}

        def held_out(size: int, candidate: _Best) -> _Best:
            chosen = candidate.standardised
            if covariance == "select":  # the blocks of the converged fit: the structured M-step, no EM yet
                structures[size] = _block_masks(
                    cross_validated_structure(Z, labels, chosen, min_eigenvalue=min_eigenvalue), samples.shape[1])
                chosen = GaussianMixture(chosen.weights, chosen.means,
                                         _floor_structured(chosen.covariances, structures[size], min_eigenvalue))
            return _loo_candidate(Z, labels, chosen, candidate, evidence, min_eigenvalue, scale, offset)

        for size, candidate in list(per_size.items()):
            per_size[size] = held_out(size, candidate)
        best = min(per_size.values(), key=lambda b: b.value)
        # BIC's search stops where BIC does; held out, larger mixtures may still gain: EM from k-means
        # starts at the next sizes while the held-out likelihood improves (LOO_GROWTH_PATIENCE misses)
        size, misses = max(per_size), 0
        per_component = parameters_per_component(samples.shape[1])
        while misses < LOO_GROWTH_PATIENCE and (size + 1) * per_component <= evidence:
            size += 1
            start = kmeans_mixture(Z, size, rng, min_eigenvalue=min_eigenvalue)
            result = _em_arrays(Z, start, max_em, tol, min_eigenvalue, accelerate)
            mixture, removed = annihilate(result.mixture, evidence)
            if removed or mixture.n_components != size:
                break
            in_units = affine_mixture(mixture, scale, offset)
            total_log_lik = float(log_density(samples, in_units).sum())
            grown = _Best(score(total_log_lik * evidence / n, in_units, evidence), mixture, in_units,
                          len(history), result.converged, total_log_lik / n)
            per_size[size] = held_out(size, grown)
            misses = 0 if per_size[size].value < best.value else misses + 1
            best = min(best, per_size[size], key=lambda b: b.value)
        while covariance == "select" and best.in_units.n_components in structures:
            # EM with its structure for the best candidate only (not one run a size), until the best is refined
            size = best.in_units.n_components
            refined = _em_arrays(Z, best.standardised, max_em, tol, min_eigenvalue, accelerate, structures.pop(size))
            per_size[size] = _loo_candidate(Z, labels, refined.mixture, best, evidence, min_eigenvalue, scale, offset)
            best = min(per_size.values(), key=lambda b: b.value)
    elif covariance == "select":
        for size, candidate in list(per_size.items()):
            structured = select_structure(Z, candidate.standardised, min_eigenvalue=min_eigenvalue,
                                          n_effective=evidence, max_iter=max_em, tol=tol)
            structured, removed = annihilate(structured, evidence)
            if removed:
                continue
            in_units = affine_mixture(structured, scale, offset)
            total_log_lik = float(log_density(samples, in_units).sum())
            value = score(total_log_lik * evidence / n, in_units, evidence)
            if value < candidate.value:
                per_size[size] = _Best(value, structured, in_units, candidate.iteration, candidate.converged,
                                       total_log_lik / n)
        best = min(per_size.values(), key=lambda b: b.value)
    return MixtureFit(
        mixture=best.in_units, criterion=best.value, criterion_name=criterion if groups is None else "loo",
        log_likelihood=best.log_likelihood,
        n_components=best.in_units.n_components, best_iteration=best.iteration, history=tuple(history),
        moves=tuple(p.move for p in history), converged=best.converged, stop_reason=stop_reason,
        by_size=tuple(per_size[k].in_units for k in sorted(per_size)),
        by_size_criterion=tuple(per_size[k].value for k in sorted(per_size)))


# --------------------------------------------------------------------------------------------------
# Marginals, conditioning and Gaussian mixture regression
# --------------------------------------------------------------------------------------------------


def _split_dims(mixture: GaussianMixture,
                input_dims: Sequence[int]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    dims = np.asarray(input_dims, dtype=np.int64).ravel()
    d = mixture.n_features
    if dims.size == 0 or dims.size >= d or len(set(dims.tolist())) != dims.size or np.any(dims < 0) \
            or np.any(dims >= d):
        raise ValueError(f"`input_dims` must be distinct indices in [0, {d}) leaving >= 1 output, "
                         f"got {list(input_dims)}.")
    return dims, np.setdiff1d(np.arange(d), dims)


def _check_inputs(inputs: object, n_inputs: int) -> FloatArray:
    values = np.asarray(inputs, dtype=np.float64)
    if values.ndim == 1 and n_inputs == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[1] != n_inputs or not np.all(np.isfinite(values)):
        raise ValueError(f"`inputs` must be finite with shape (m, {n_inputs}), got shape {values.shape}.")
    return values


def marginal(mixture: GaussianMixture, dims: Sequence[int]) -> GaussianMixture:
    """The mixture of the selected features (same weights, sub-means, sub-covariances)."""
    index = np.asarray(dims, dtype=np.int64).ravel()
    if index.size == 0 or np.any(index < 0) or np.any(index >= mixture.n_features):
        raise ValueError(f"`dims` must be indices in [0, {mixture.n_features}), got {list(dims)}.")
    return GaussianMixture(mixture.weights, mixture.means[:, index],
                           mixture.covariances[:, index[:, None], index[None, :]])


def _conditional_parts(mixture: GaussianMixture, inputs: FloatArray, dims_in: NDArray[np.int64],
                       dims_out: NDArray[np.int64]) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per input row and component: weights h (m, K), means (m, K, O); covariances (K, O, O)."""
    covs = mixture.covariances
    s_ii = covs[:, dims_in[:, None], dims_in[None, :]]
    s_oi = covs[:, dims_out[:, None], dims_in[None, :]]
    s_oo = covs[:, dims_out[:, None], dims_out[None, :]]
    gain = np.linalg.solve(s_ii, s_oi.transpose(0, 2, 1)).transpose(0, 2, 1)  # Sigma_oi Sigma_ii^{-1}
    shift = inputs[:, None, :] - mixture.means[None, :, dims_in]  # (m, K, I)
    means = mixture.means[None, :, dims_out] + np.einsum("koi,mki->mko", gain, shift)
    cond_covs = s_oo - np.matmul(gain, s_oi.transpose(0, 2, 1))
    cond_covs = 0.5 * (cond_covs + cond_covs.transpose(0, 2, 1))
    input_mixture = marginal(mixture, dims_in)
    log_joint = _log_weights(mixture.weights)[:, None] + _log_gaussians(
        inputs.T, input_mixture.means, input_mixture.precision_cholesky, input_mixture.log_determinants)
    h = np.exp(log_joint - _logsumexp0(log_joint)).T
    return h, means, cond_covs


def condition(mixture: GaussianMixture, value: FloatArray,
              input_dims: Sequence[int] = (0,)) -> GaussianMixture:
    r"""p(x_out | x_in = value) as a Gaussian mixture over the remaining dims (ascending order).

    Component k: weight h_k proportional to pi_k N(value | mu_k^in, Sigma_k^in,in), mean
    mu_k^out + Sigma_k^out,in (Sigma_k^in,in)^{-1} (value - mu_k^in), covariance
    Sigma_k^out,out - Sigma_k^out,in (Sigma_k^in,in)^{-1} Sigma_k^in,out.
    """
    dims_in, dims_out = _split_dims(mixture, input_dims)
    point = _check_inputs(np.atleast_1d(np.asarray(value, dtype=np.float64))[None, :], len(dims_in))
    h, means, covs = _conditional_parts(mixture, point, dims_in, dims_out)
    weights = h[0] / h[0].sum()
    return GaussianMixture(weights, means[0], covs)


def regress(mixture: GaussianMixture, inputs: FloatArray,
            input_dims: Sequence[int] = (0,)) -> tuple[FloatArray, FloatArray]:
    r"""Gaussian mixture regression (GMR) of the remaining dims given ``input_dims``.

    inputs : shape (m, len(input_dims)), or (m,) for one input dim (e.g. times in s).
    Returns the mean (m, O) and covariance (m, O, O) of p(x_out | x_in) for each row: the moments of
    the conditional mixture (:func:`condition`), mean = sum_k h_k mu_k|in and
    covariance = sum_k h_k (Sigma_k|in + (mu_k|in - mean)(mu_k|in - mean)^T).
    """
    dims_in, dims_out = _split_dims(mixture, input_dims)
    values = _check_inputs(inputs, len(dims_in))
    h, means, covs = _conditional_parts(mixture, values, dims_in, dims_out)
    mean = np.einsum("mk,mko->mo", h, means)
    spread = means - mean[:, None, :]
    covariance = (np.einsum("mk,kab->mab", h, covs) + np.einsum("mk,mka,mkb->mab", h, spread, spread))
    return mean, covariance


def conditional_log_density(outputs: FloatArray, mixture: GaussianMixture, inputs: FloatArray,
                            input_dims: Sequence[int] = (0,)) -> FloatArray:
    """log p(x_out | x_in) = log G(x) - log G_in(x_in) for paired rows, shape (m,).

    outputs : (m, O) in the remaining dims' ascending order; inputs : (m, len(input_dims)) or (m,).
    """
    dims_in, dims_out = _split_dims(mixture, input_dims)
    values = _check_inputs(inputs, len(dims_in))
    out = np.asarray(outputs, dtype=np.float64)
    if out.ndim == 1 and len(dims_out) == 1:
        out = out[:, None]
    if out.shape != (len(values), len(dims_out)):
        raise ValueError(f"`outputs` must have shape ({len(values)}, {len(dims_out)}), got {out.shape}.")
    joint = np.empty((len(values), mixture.n_features))
    joint[:, dims_in] = values
    joint[:, dims_out] = out
    return log_density(joint, mixture) - log_density(values, marginal(mixture, dims_in))


def sample(mixture: GaussianMixture, n: int, rng: np.random.Generator) -> FloatArray:
    """n draws from the mixture, shape (n, D): component labels then L_k z + mu_k."""
    if int(n) != n or n < 0:
        raise ValueError(f"`n` must be an integer >= 0, got {n!r}.")
    labels = rng.choice(mixture.n_components, size=int(n), p=mixture.weights)
    noise = rng.standard_normal((int(n), mixture.n_features))
    return mixture.means[labels] + np.einsum("nij,nj->ni", mixture.cholesky[labels], noise)
