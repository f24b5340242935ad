r"""Standard EM with the eigenvalue floor: steps 2-3 of section 2.1.4 (eq. 7-11).

E-step: the responsibilities of eq. 7 in log space; M-step: E_k (eq. 8), pi_k (eq. 9), means
(eq. 10), covariances (eq. 11), then step 3's floor (:mod:`._floor`), optionally block by block.
:func:`em` is the public entry; ``em_arrays`` is the loop the fit, the leave-one-out EM refits and
the grown sizes call directly, with SQUAREM acceleration (Varadhan and Roland 2008).
:func:`mixture_from_responsibilities` is one M-step from given responsibilities.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.errors import ConvergenceWarning
from ripcli.gmm._floor import check_floor, floor_structured, ridge_floor
from ripcli.gmm._mixture import (
    Blocks,
    GaussianMixture,
    block_masks,
    check_samples,
    inverse_lower,
    log_gaussians,
    normalised_log_joint,
    safe_log_weights,
)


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


def e_step(XT: FloatArray, weights: FloatArray, means: FloatArray,
            covariances: FloatArray) -> tuple[FloatArray, float]:
    """Responsibilities (K, n) of eq. 7 and the mean log-likelihood of the current parameters."""
    chol = np.linalg.cholesky(covariances)
    log_dets = 2.0 * np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    log_joint = log_gaussians(XT, means, inverse_lower(chol), log_dets)
    log_joint += safe_log_weights(weights)[:, None]
    resp, log_norm = normalised_log_joint(log_joint)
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
    scatter = 0.5 * (scatter + scatter.transpose(0, 2, 1)) + ridge_floor(min_eigenvalue, X.shape[1])  # eq. 11
    if empty.any():
        new_means[empty] = means[empty]
        scatter[empty] = covariances[empty]
    return totals / totals.sum(), new_means, floor_structured(scatter, masks, min_eigenvalue)  # eq. 9: E_k / S


def mixture_from_responsibilities(X: FloatArray, resp: FloatArray, *,
                                  min_eigenvalue: float | FloatArray) -> GaussianMixture:
    """One M-step (eq. 8-11, then step 3's floor) from given responsibilities ``resp`` (n_samples, K),
    e.g. another mixture's on the same samples in other coordinates; every component needs some weight."""
    samples = check_samples(X)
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


def em_arrays(X: FloatArray, mixture: GaussianMixture, max_iter: int, tol: float,
               min_eigenvalue: float | FloatArray, accelerate: bool = False,
               masks: FloatArray | None = None) -> EMResult:
    """EM on plain arrays. ``accelerate``: after every two EM steps try a SQUAREM extrapolation,
    followed by one EM step, and keep it only if it beats the second step (so the likelihood still
    never falls and the fixed points are EM's). ``masks``: fixed block-diagonal structures (_m_step);
    an extrapolation of block-diagonal steps stays block-diagonal."""
    XT = np.ascontiguousarray(X.T)
    theta: Parameters = (mixture.weights, mixture.means, mixture.covariances)
    resp, log_lik = e_step(XT, *theta)
    history = [log_lik]
    converged = False

    def em_step(params: Parameters, params_resp: FloatArray) -> tuple[Parameters, FloatArray, float]:
        new = _m_step(X, XT, params_resp, params[1], params[2], min_eigenvalue, masks)
        return (new, *e_step(XT, *new))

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
            jumped, jumped_resp, jumped_log_lik = em_step(jump, e_step(XT, *jump)[0])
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
    samples = check_samples(X, initial.n_features)
    check_iteration_options(max_iter=max_iter, tol=tol, min_eigenvalue=min_eigenvalue)
    masks = None
    if blocks is not None:
        if len(blocks) != initial.n_components:
            raise ValueError(f"`blocks` gives {len(blocks)} structures for {initial.n_components} components.")
        for structure in blocks:
            if sorted(f for block in structure for f in block) != list(range(initial.n_features)):
                raise ValueError(f"`blocks` {structure!r} is not a partition of the {initial.n_features} features.")
        masks = block_masks(blocks, initial.n_features)  # the blocks of a PD matrix are PD: no floor needed
        initial = GaussianMixture(initial.weights, initial.means, initial.covariances * masks)
    result = em_arrays(samples, initial, max_iter, tol, min_eigenvalue, accelerate, masks)
    if not result.converged:
        warnings.warn(
            f"em: stopped at max_iter={max_iter} before the mean log-likelihood gain fell to tol={tol:g} "
            f"(last gain {result.history[-1] - result.history[-2]:.3g}); raise max_iter or tol.",
            ConvergenceWarning, stacklevel=2)
    return result


def check_iteration_options(*, max_iter: int, tol: float, min_eigenvalue: float | FloatArray) -> None:
    if int(max_iter) != max_iter or max_iter < 1:
        raise ValueError(f"`max_iter` must be an integer >= 1, got {max_iter!r}.")
    if not (math.isfinite(tol) and tol >= 0):
        raise ValueError(f"`tol` must be a finite number >= 0, got {tol!r}.")
    check_floor(min_eigenvalue)
