r"""Marginals, conditioning and Gaussian mixture regression (GMR) of a fitted mixture.

Reproduction (section 2.2) reads a segment's expected path and its spread off the mixture by GMR
(:func:`regress`): conditioned on time, each component is a Gaussian over the remaining features
(:func:`condition`), weighted by how well it explains the input. :func:`conditional_log_density`
and :func:`sample` serve the tests and benchmarks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray
from ripcli.gmm._mixture import GaussianMixture, log_density, log_gaussians, logsumexp0, safe_log_weights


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
    log_joint = safe_log_weights(mixture.weights)[:, None] + log_gaussians(
        inputs.T, input_mixture.means, input_mixture.precision_cholesky, input_mixture.log_determinants)
    h = np.exp(log_joint - logsumexp0(log_joint)).T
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
