r"""Divergences between two Gaussian mixtures over the same features (``ripcli diff``, issue 32).

Neither is in the paper: they compare two models' densities of one segment. Hershey and Olsen (2007,
"Approximating the Kullback Leibler divergence between Gaussian mixture models") compare the
approximations; two are kept here.

:func:`cauchy_schwarz_divergence`  closed form, symmetric, >= 0, zero iff the mixtures are equal:
    D_CS(p, q) = -log( int p q / sqrt(int p^2 int q^2) ), each integral a double sum of Gaussian
    overlaps int N(x | a, A) N(x | b, B) dx = N(a | b, A + B).
:func:`kl_monte_carlo`  KL(p || q) = E_p[log p - log q] from n draws of p, with its standard error
    (the sample standard deviation of log p - log q over sqrt(n)).

Both are invariant under one invertible affine change of coordinates applied to both mixtures, so
the units of the features (s, normalised space) do not matter. numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ripcli.gmm._mixture import LOG_2PI, GaussianMixture, log_density, safe_log_weights
from ripcli.gmm._regression import sample

__all__ = ["KLEstimate", "cauchy_schwarz_divergence", "kl_monte_carlo", "log_overlap"]


def _check_pair(p: GaussianMixture, q: GaussianMixture) -> None:
    if p.n_features != q.n_features:
        raise ValueError(f"the mixtures have {p.n_features} and {q.n_features} features; a divergence needs "
                         f"the same features in both.")


def log_overlap(p: GaussianMixture, q: GaussianMixture) -> float:
    r"""log int p(x) q(x) dx = log sum_ij pi_i rho_j N(mu_i | nu_j, Sigma_i + S_j) (closed form).

    Each Gaussian product integrates to a Gaussian density at the difference of the means with the
    summed covariances; the double sum is taken in log space (logsumexp) with a Cholesky solve per pair.
    """
    _check_pair(p, q)
    d = p.n_features
    sums = p.covariances[:, None, :, :] + q.covariances[None, :, :, :]          # (K, L, D, D)
    diff = p.means[:, None, :] - q.means[None, :, :]                           # (K, L, D)
    chol = np.linalg.cholesky(sums)
    z = np.linalg.solve(chol, diff[..., None])[..., 0]
    log_det = 2.0 * np.log(np.diagonal(chol, axis1=-2, axis2=-1)).sum(axis=-1)
    log_gauss = -0.5 * (d * LOG_2PI + log_det + np.einsum("kld,kld->kl", z, z))
    log_w = safe_log_weights(p.weights)[:, None] + safe_log_weights(q.weights)[None, :]
    terms = (log_w + log_gauss).ravel()
    top = float(terms.max())  # logsumexp in numpy: the recognition commands load no scipy (tests/system)
    return top + float(np.log(np.exp(terms - top).sum()))


def cauchy_schwarz_divergence(p: GaussianMixture, q: GaussianMixture) -> float:
    r"""D_CS(p, q) = -log int pq + 1/2 log int p^2 + 1/2 log int q^2 (closed form for mixtures).

    Symmetric, >= 0 (Cauchy-Schwarz inequality), 0 iff p = q; nats. Clipped at 0 from below (rounding).
    """
    value = -log_overlap(p, q) + 0.5 * log_overlap(p, p) + 0.5 * log_overlap(q, q)
    return max(float(value), 0.0)


@dataclass(frozen=True)
class KLEstimate:
    """A Monte Carlo estimate of KL(p || q) in nats, its standard error and the number of draws."""

    value: float           # nats
    standard_error: float  # nats
    n_samples: int


def kl_monte_carlo(p: GaussianMixture, q: GaussianMixture, *, rng: np.random.Generator,
                   n_samples: int = 20_000) -> KLEstimate:
    r"""KL(p || q) ~ 1/n sum_s [log p(x_s) - log q(x_s)], x_s ~ p (Hershey and Olsen 2007, eq. 7).

    Unbiased; the standard error is std(log p - log q) / sqrt(n). Not symmetric: KL(q || p) differs.
    """
    _check_pair(p, q)
    if int(n_samples) != n_samples or n_samples < 2:
        raise ValueError(f"`n_samples` must be an integer >= 2, got {n_samples!r}.")
    draws = sample(p, int(n_samples), rng)
    ratio = log_density(draws, p) - log_density(draws, q)
    return KLEstimate(value=float(ratio.mean()), standard_error=float(ratio.std(ddof=1) / np.sqrt(n_samples)),
                      n_samples=int(n_samples))
