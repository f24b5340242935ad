"""Divergences between Gaussian mixtures (ripcli.gmm._divergence): against closed forms for single
Gaussians and against numerical integration (scipy.integrate) on small 1-D and 2-D mixtures."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate
from scipy.stats import multivariate_normal, norm

from ripcli.gmm import GaussianMixture, cauchy_schwarz_divergence, kl_monte_carlo, log_overlap


def gaussian(mean, cov) -> GaussianMixture:
    mean = np.atleast_1d(np.asarray(mean, dtype=float))
    cov = np.atleast_2d(np.asarray(cov, dtype=float))
    return GaussianMixture(np.ones(1), mean[None, :], cov[None, :, :])


def random_spd(rng: np.random.Generator, d: int) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return a @ a.T + 0.2 * np.eye(d)


def kl_gaussians(a, A, b, B) -> float:
    """KL(N(a, A) || N(b, B)) in closed form (textbook)."""
    d = len(a)
    Binv = np.linalg.inv(B)
    m = b - a
    return 0.5 * (np.trace(Binv @ A) + m @ Binv @ m - d + np.log(np.linalg.det(B) / np.linalg.det(A)))


def cs_gaussians(a, A, b, B) -> float:
    """D_CS of two Gaussians written out with scipy's densities: int pq = N(a | b, A + B)."""
    cross = multivariate_normal(b, A + B).pdf(a)
    pp = multivariate_normal(a, 2 * A).pdf(a)
    qq = multivariate_normal(b, 2 * B).pdf(b)
    return float(-np.log(cross) + 0.5 * np.log(pp) + 0.5 * np.log(qq))


def mixture_1d(weights, means, sds) -> GaussianMixture:
    return GaussianMixture(np.asarray(weights, float), np.asarray(means, float)[:, None],
                           (np.asarray(sds, float) ** 2)[:, None, None])


def pdf_1d(m: GaussianMixture):
    parts = [(w, norm(mu[0], np.sqrt(c[0, 0]))) for w, mu, c in zip(m.weights, m.means, m.covariances, strict=True)]
    return lambda x: float(sum(w * g.pdf(x) for w, g in parts))


P1 = mixture_1d([0.3, 0.7], [-1.0, 1.5], [0.5, 0.8])
Q1 = mixture_1d([0.5, 0.2, 0.3], [-0.5, 0.5, 2.5], [0.7, 0.4, 1.0])


@pytest.mark.parametrize("d", [1, 2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_single_gaussians_match_closed_forms(d, seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=d), rng.normal(size=d)
    A, B = random_spd(rng, d), random_spd(rng, d)
    p, q = gaussian(a, A), gaussian(b, B)
    assert cauchy_schwarz_divergence(p, q) == pytest.approx(cs_gaussians(a, A, b, B), rel=1e-9, abs=1e-12)
    estimate = kl_monte_carlo(p, q, rng=np.random.default_rng(seed + 10), n_samples=40_000)
    exact = kl_gaussians(a, A, b, B)
    assert abs(estimate.value - exact) < 4.5 * estimate.standard_error + 1e-9
    assert 0 < estimate.standard_error < 0.1 * max(exact, 0.1)


def test_one_dimensional_mixtures_match_quadrature():
    p, q = pdf_1d(P1), pdf_1d(Q1)
    lo, hi = -12.0, 14.0
    pq = integrate.quad(lambda x: p(x) * q(x), lo, hi, limit=200)[0]
    pp = integrate.quad(lambda x: p(x) ** 2, lo, hi, limit=200)[0]
    qq = integrate.quad(lambda x: q(x) ** 2, lo, hi, limit=200)[0]
    assert log_overlap(P1, Q1) == pytest.approx(np.log(pq), rel=1e-8)
    assert cauchy_schwarz_divergence(P1, Q1) == pytest.approx(-np.log(pq / np.sqrt(pp * qq)), rel=1e-7)
    kl = integrate.quad(lambda x: p(x) * np.log(p(x) / q(x)), lo, hi, limit=200)[0]
    estimate = kl_monte_carlo(P1, Q1, rng=np.random.default_rng(3), n_samples=50_000)
    assert abs(estimate.value - kl) < 4.5 * estimate.standard_error
    reverse = integrate.quad(lambda x: q(x) * np.log(q(x) / p(x)), lo, hi, limit=200)[0]
    back = kl_monte_carlo(Q1, P1, rng=np.random.default_rng(4), n_samples=50_000)
    assert abs(back.value - reverse) < 4.5 * back.standard_error
    assert abs(kl - reverse) > 0.02  # the two directions differ on these mixtures: not symmetric


def test_two_dimensional_mixtures_match_numerical_integration():
    rng = np.random.default_rng(7)
    p = GaussianMixture(np.array([0.4, 0.6]), np.array([[0.0, 0.0], [1.5, 0.5]]),
                        np.stack([random_spd(rng, 2) * 0.3, random_spd(rng, 2) * 0.3]))
    q = GaussianMixture(np.array([0.5, 0.5]), np.array([[0.3, -0.2], [1.0, 1.2]]),
                        np.stack([random_spd(rng, 2) * 0.3, random_spd(rng, 2) * 0.3]))
    axis = np.linspace(-8.0, 9.0, 801)
    grid = np.stack(np.meshgrid(axis, axis, indexing="ij"), axis=-1)

    def pdf(m):
        return sum(w * multivariate_normal(mu, c).pdf(grid)
                   for w, mu, c in zip(m.weights, m.means, m.covariances, strict=True))

    def integral(values):  # Simpson's rule on the grid, axis by axis
        return integrate.simpson(integrate.simpson(values, x=axis, axis=1), x=axis)

    fp, fq = pdf(p), pdf(q)
    pq, pp, qq = integral(fp * fq), integral(fp**2), integral(fq**2)
    assert cauchy_schwarz_divergence(p, q) == pytest.approx(-np.log(pq / np.sqrt(pp * qq)), rel=1e-5)
    kl = integral(fp * (np.log(np.maximum(fp, 1e-300)) - np.log(np.maximum(fq, 1e-300))))
    estimate = kl_monte_carlo(p, q, rng=np.random.default_rng(8), n_samples=40_000)
    assert abs(estimate.value - kl) < 4.5 * estimate.standard_error


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), k=st.integers(1, 3), l=st.integers(1, 3), d=st.integers(1, 3))
def test_cauchy_schwarz_is_symmetric_non_negative_and_zero_on_itself(seed, k, l, d):
    rng = np.random.default_rng(seed)

    def mixture(n):
        w = rng.uniform(0.2, 1.0, size=n)
        return GaussianMixture(w / w.sum(), rng.normal(size=(n, d)), np.stack([random_spd(rng, d) for _ in range(n)]))

    p, q = mixture(k), mixture(l)
    assert cauchy_schwarz_divergence(p, q) == pytest.approx(cauchy_schwarz_divergence(q, p), rel=1e-9, abs=1e-12)
    assert cauchy_schwarz_divergence(p, q) >= 0.0
    assert cauchy_schwarz_divergence(p, p) == pytest.approx(0.0, abs=1e-9)
    # invariant under one affine change of coordinates applied to both
    scale, shift = rng.uniform(0.1, 10.0, size=d), rng.normal(size=d)

    def moved(m):
        return GaussianMixture(m.weights, m.means * scale + shift, m.covariances * np.outer(scale, scale))

    assert cauchy_schwarz_divergence(moved(p), moved(q)) == pytest.approx(cauchy_schwarz_divergence(p, q),
                                                                          rel=1e-6, abs=1e-9)


def test_kl_of_a_mixture_with_itself_is_zero_and_seeded():
    first = kl_monte_carlo(P1, P1, rng=np.random.default_rng(0), n_samples=100)
    assert first.value == 0.0 and first.standard_error == 0.0
    a = kl_monte_carlo(P1, Q1, rng=np.random.default_rng(5), n_samples=1000)
    b = kl_monte_carlo(P1, Q1, rng=np.random.default_rng(5), n_samples=1000)
    assert a == b


def test_features_must_agree():
    with pytest.raises(ValueError, match="1 and 2 features"):
        cauchy_schwarz_divergence(P1, gaussian([0.0, 0.0], np.eye(2)))
    with pytest.raises(ValueError, match="n_samples"):
        kl_monte_carlo(P1, Q1, rng=np.random.default_rng(0), n_samples=1)
