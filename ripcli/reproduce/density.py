"""The density p(x, T) of one segment's mixture, fast, and the threshold L (paper section 2.2.2).

Core module. :class:`SegmentDensity` rearranges a segment's mixture over (t, x) for fixed times T
(the conditional of each component given T, factorised once per segment); :func:`log_threshold` is
step 3's log L: the paper's absolute 1e-16 (literal) or a level relative to the mixture's own mass
(robust).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy import special  # chi-square tails as scipy.stats.chi2 computes them, without loading scipy.stats
from scipy.optimize import brentq

from ripcli.core.arrays import FloatArray
from ripcli.gmm import GaussianMixture
from ripcli.reproduce.values import (
    LITERAL,
    ReproductionConfig,
)

LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True, eq=False)
class _Stencil:
    """Mid-point fractions s_n (the point itself first, s = 1), their weights and derived constants."""

    fractions: FloatArray        # (n,)
    weights: FloatArray          # (n,) 1 for the point, midpoint_weight / m for each mid-point
    complement: FloatArray       # (n, 1, 1) 1 - s_n
    minus_fractions: FloatArray  # (n, 1, 1) -s_n
    quadratic: FloatArray        # (n, K, d*d + d + 1), -s_n^2 / 2 vec(C_k^{-1}) then zeros
    inverse_curvature: float     # 1 / sum_n w_n s_n^2

    @classmethod
    def of(cls, density: SegmentDensity, midpoints: int, midpoint_weight: float = 1.0) -> _Stencil:
        fractions = np.concatenate([[1.0], np.arange(1, midpoints + 1) / (midpoints + 1)])
        weights = np.concatenate([[1.0], np.full(midpoints, midpoint_weight / max(midpoints, 1))])
        d, k = density.n_dims, density.n_components
        quadratic = np.zeros((len(fractions), k, d * d + d + 1))
        quadratic[:, :, : d * d] = (-0.5 * fractions**2)[:, None, None] * density.precisions_flat
        return cls(fractions, weights, (1.0 - fractions)[:, None, None], -fractions[:, None, None],
                   quadratic, 1.0 / float(weights @ fractions**2))


class SegmentDensity:
    r"""p(x, T) of a segment's mixture over (t, x), rearranged for fixed times.

    With the time block separated, component k factors as
    w_k N(T | m_k, s_k) N(x | mu_k + g_k (T - m_k), C_k), with gain g_k = Sigma_k^{xt} / s_k and the
    conditional covariance C_k = Sigma_k^{xx} - Sigma_k^{xt} Sigma_k^{tx} / s_k independent of T. Its
    Cholesky factor and inverse are computed once per segment, so a time slice costs a few
    multiply-adds and a point's log-density one triangular product per component.
    """

    def __init__(self, mixture: GaussianMixture) -> None:
        means, covs = mixture.means, mixture.covariances
        self.mixture = mixture
        self.n_components, self.n_dims = means.shape[0], means.shape[1] - 1
        with np.errstate(divide="ignore"):
            self.log_weights = np.log(mixture.weights)
        self.time_means = means[:, 0].copy()
        self.time_variances = covs[:, 0, 0].copy()
        self.gains = covs[:, 1:, 0] / self.time_variances[:, None]              # (K, d)
        self.space_means = means[:, 1:].copy()                                   # (K, d)
        conditional = covs[:, 1:, 1:] - self.gains[:, :, None] * covs[:, None, 0, 1:]
        conditional = 0.5 * (conditional + conditional.transpose(0, 2, 1))
        self.conditional_covariances = conditional                               # (K, d, d) C_k
        self.conditional_cholesky = np.linalg.cholesky(conditional)             # (K, d, d) lower
        eye = np.broadcast_to(np.eye(self.n_dims), conditional.shape)
        self.precision_cholesky = np.linalg.solve(self.conditional_cholesky, eye)  # L_k^{-1}
        self.precision_cholesky_t = np.ascontiguousarray(self.precision_cholesky.transpose(0, 2, 1))
        self.precisions = np.matmul(self.precision_cholesky_t, self.precision_cholesky)   # C_k^{-1}
        self.precisions_flat = self.precisions.reshape(self.n_components, -1)
        self.conditional_std_min = np.sqrt(np.linalg.eigvalsh(conditional)[:, 0])   # (K,)
        log_det = np.log(np.diagonal(self.conditional_cholesky, axis1=1, axis2=2)).sum(axis=1)
        self.log_space_norm = -0.5 * self.n_dims * LOG_2PI - log_det
        self.log_time_norm = -0.5 * (LOG_2PI + np.log(self.time_variances))
        self._stencils: dict[tuple[int, float], _Stencil] = {}

    def stencil(self, midpoints: int, midpoint_weight: float = 1.0) -> _Stencil:
        """The x-independent parts of a step cost with ``midpoints`` mid-points (cached)."""
        key = (midpoints, midpoint_weight)
        cached = self._stencils.get(key)
        if cached is None:
            cached = self._stencils[key] = _Stencil.of(self, midpoints, midpoint_weight)
        return cached

    def slices(self, times: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per time and component: conditional means (n, K, d) and log offsets (n, K).

        The offset is log w_k + log N(T | m_k, s_k) + log of C_k's normaliser, so that
        log p(x, T) = logsumexp_k (offset - 1/2 ||L_k^{-1}(x - mean)||^2).
        """
        dt = np.asarray(times, dtype=np.float64)[:, None] - self.time_means[None, :]
        means = self.space_means[None, :, :] + dt[:, :, None] * self.gains[None, :, :]
        offsets = (self.log_weights + self.log_time_norm + self.log_space_norm
                   - 0.5 * dt**2 / self.time_variances)
        return means, offsets

    def log_density(self, points: FloatArray, times: FloatArray) -> FloatArray:
        """log p(x_j, T_j) for paired rows, shape (n,): exact, any distance from the model."""
        means, offsets = self.slices(times)
        diff = np.asarray(points, dtype=np.float64)[:, None, :] - means
        white = np.einsum("kij,nkj->nki", self.precision_cholesky, diff)
        values = offsets - 0.5 * np.einsum("nki,nki->nk", white, white)
        peak = values.max(axis=1)
        peak = np.where(np.isfinite(peak), peak, 0.0)
        return peak + np.log(np.exp(values - peak[:, None]).sum(axis=1))

    def responsibilities(self, time: float) -> FloatArray:
        """How much each component owns time T, h_k(T) summing to 1, shape (K,)."""
        dt = time - self.time_means
        log_h = self.log_weights + self.log_time_norm - 0.5 * dt**2 / self.time_variances
        log_h -= log_h.max()
        h = np.exp(log_h)
        return h / h.sum()


@functools.lru_cache(maxsize=256)
def segment_density(mixture: GaussianMixture) -> SegmentDensity:
    """The SegmentDensity of a model's mixture, built once per mixture object (identity; the cache holds
    the last 256): replanning with one model in scene after scene repeats none of its factorisations."""
    return SegmentDensity(mixture)


@functools.lru_cache(maxsize=256)
def _robust_log_threshold(density: SegmentDensity, quantile: float) -> float:
    return _mass_level(density.mixture, quantile)


def log_threshold(density: SegmentDensity, config: ReproductionConfig) -> float:
    r"""log L of section 2.2.2 step 3 for one segment.

    literal: log of the paper's absolute 1e-16. robust: the level l at which the mixture itself puts
    ``threshold_quantile`` of its mass below density e^l, taking each component alone:
    a draw from component k has log w_k N(x | mu_k, Sigma_k) = a_k - chi^2_D / 2 with
    a_k = log w_k - (D log 2 pi + log det Sigma_k) / 2, so l solves
    sum_k w_k P(chi^2_D > 2 (a_k - l)) = threshold_quantile. Overlapping components only raise the
    density of their draws, so this l is at or below the mixture's exact quantile (slightly lenient).
    No random draws: the level is a property of the model, in its own units.
    """
    if config.variant == LITERAL and config.as_written:
        return math.log(config.literal_threshold)
    return _robust_log_threshold(density, config.threshold_quantile)


def _mass_level(mixture: GaussianMixture, q: float) -> float:
    """The robust log L of :func:`log_threshold` for ``mixture`` and quantile ``q``."""
    n_features = mixture.n_features
    with np.errstate(divide="ignore"):
        peaks = np.log(mixture.weights) - 0.5 * (n_features * LOG_2PI + mixture.log_determinants)
    keep = mixture.weights > 0
    weights, peaks = mixture.weights[keep], peaks[keep]

    def mass_below(level: float) -> float:
        return float(weights @ special.chdtrc(n_features, 2.0 * np.maximum(peaks - level, 0.0))) - q

    low = float(peaks.min() - 0.5 * special.chdtri(n_features, q * weights.min())) - 1.0
    high = float(peaks.max())
    return float(brentq(mass_below, low, high, xtol=1e-6))
