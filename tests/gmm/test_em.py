"""EM (section 2.1.4, steps 2-3, eq. 7-11) against a reference written here from the equations with
scipy's normal density and plain loops, and SQUAREM's extrapolation against its closed form on a
geometric (linearly converging) sequence."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from ripcli.errors import ConvergenceWarning
from ripcli.gmm import GaussianMixture, _em, em, mixture_from_responsibilities


def reference_densities(X: np.ndarray, weights, means, covariances) -> np.ndarray:
    """(K, n) log pi_k N(x_j | mu_k, Sigma_k) by scipy; -inf for a weight of 0."""
    return np.array([(math.log(w) if w > 0 else -np.inf) + stats.multivariate_normal(m, c).logpdf(X)
                     for w, m, c in zip(weights, means, covariances, strict=True)]).reshape(len(weights), -1)


def reference_floor(covariance: np.ndarray, floor) -> np.ndarray:
    """Step 3: eigenvalues below a scalar floor raised to it; a vector floor f: the same in coordinates
    scaled by 1/sqrt(f)."""
    root = np.sqrt(np.broadcast_to(np.asarray(floor, dtype=float), covariance.shape[:1]))
    white = covariance / np.outer(root, root)
    values, vectors = np.linalg.eigh(white)
    if values.min() >= 1.0:
        return covariance
    return (vectors * np.maximum(values, 1.0)) @ vectors.T * np.outer(root, root)


def reference_step(X: np.ndarray, weights, means, covariances, floor) -> tuple:
    """One EM iteration from the equations: eq. 7 responsibilities, eq. 8-11 and the floor (with the
    ridge of half a vector floor's spatial columns added to eq. 11's scatter)."""
    log_joint = reference_densities(X, weights, means, covariances)
    resp = np.exp(log_joint - logsumexp(log_joint, axis=0))
    totals = resp.sum(axis=1)
    new_weights = totals / len(X)
    new_means, new_covariances = [], []
    ridge = np.zeros((X.shape[1], X.shape[1]))
    if np.ndim(floor) == 1:
        ridge = np.diag([0.0, *(0.5 * np.asarray(floor)[1:])])
    for k in range(len(weights)):
        if totals[k] <= 0:
            new_means.append(means[k])
            new_covariances.append(covariances[k])
            continue
        mean = sum(resp[k, j] * X[j] for j in range(len(X))) / totals[k]
        scatter = sum(resp[k, j] * np.outer(X[j] - mean, X[j] - mean) for j in range(len(X))) / totals[k]
        new_means.append(mean)
        new_covariances.append(reference_floor(scatter + ridge, floor))
    return new_weights, np.array(new_means), np.array(new_covariances)


def reference_log_likelihood(X, weights, means, covariances) -> float:
    return float(logsumexp(reference_densities(X, weights, means, covariances), axis=0).mean())


def two_clusters(seed: int, n: int = 60) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.vstack([rng.normal([0.0, 0.0], [0.5, 0.2], size=(n // 2, 2)),
                      rng.normal([2.0, 1.0], [0.3, 0.6], size=(n - n // 2, 2))])


def start(X: np.ndarray) -> GaussianMixture:
    return GaussianMixture(np.array([0.3, 0.7]), np.array([X[0], X[-1]]), np.array([np.eye(2)] * 2))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_e_step_is_eq_7_with_scipys_densities(seed: int) -> None:
    X = two_clusters(seed)
    weights = np.array([0.2, 0.8, 0.0])
    means = np.array([[0.0, 0.0], [2.0, 1.0], [5.0, 5.0]])
    covariances = np.array([[[0.3, 0.1], [0.1, 0.2]], np.eye(2) * 0.5, np.eye(2)])
    resp, log_lik = _em.e_step(np.ascontiguousarray(X.T), weights, means, covariances)
    log_joint = reference_densities(X, weights, means, covariances)
    np.testing.assert_allclose(resp, np.exp(log_joint - logsumexp(log_joint, axis=0)), atol=1e-12)
    assert log_lik == pytest.approx(reference_log_likelihood(X, weights, means, covariances), rel=1e-12)
    np.testing.assert_array_equal(resp[2], 0.0)


@pytest.mark.parametrize("floor", [1e-2, 0.3, [1e-2, 0.5]])
def test_one_em_iteration_is_eq_8_to_11_then_the_floor(floor) -> None:
    X = two_clusters(3)
    initial = start(X)
    with pytest.warns(ConvergenceWarning, match=r"^em: stopped at max_iter=1 before the mean log-likelihood "
                                                 r"gain fell to tol=1e-06 \(last gain "):
        result = em(X, initial, max_iter=1, min_eigenvalue=floor)
    weights, means, covariances = reference_step(X, initial.weights, initial.means, initial.covariances, floor)
    np.testing.assert_allclose(result.mixture.weights, weights, atol=1e-12)
    np.testing.assert_allclose(result.mixture.means, means, atol=1e-12)
    np.testing.assert_allclose(result.mixture.covariances, covariances, atol=1e-12)
    assert result.n_iter == 1 and not result.converged and len(result.history) == 2
    assert result.history[0] == pytest.approx(reference_log_likelihood(X, initial.weights, initial.means,
                                                                       initial.covariances), rel=1e-12)
    assert result.log_likelihood == result.history[-1] == pytest.approx(
        reference_log_likelihood(X, weights, means, covariances), rel=1e-12)
    assert not result.history.flags.writeable


def test_the_floor_binds_on_a_flat_cluster() -> None:
    rng = np.random.default_rng(4)
    X = np.column_stack([rng.normal(size=40), np.zeros(40)])        # no spread in y
    initial = GaussianMixture(np.array([1.0]), np.array([[0.0, 0.0]]), np.eye(2)[None])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = em(X, initial, max_iter=1, min_eigenvalue=0.04)
    assert result.mixture.covariances[0, 1, 1] == pytest.approx(0.04)
    assert result.mixture.covariances[0, 0, 0] == pytest.approx(X[:, 0].var())


def reference_em(X, initial: GaussianMixture, floor: float, tol: float, max_iter: int):
    theta = (initial.weights, initial.means, initial.covariances)
    history = [reference_log_likelihood(X, *theta)]
    while len(history) <= max_iter:
        theta = reference_step(X, *theta, floor)
        history.append(reference_log_likelihood(X, *theta))
        if history[-1] - history[-2] <= tol:
            return theta, history, True
    return theta, history, False


def test_em_runs_until_the_gain_is_at_most_tol() -> None:
    X = two_clusters(5, n=40)
    initial = start(X)
    result = em(X, initial, max_iter=200, tol=1e-5, min_eigenvalue=1e-2)
    theta, history, converged = reference_em(X, initial, 1e-2, 1e-5, 200)
    assert result.converged and converged
    assert result.n_iter == len(history) - 1 == len(result.history) - 1
    np.testing.assert_allclose(result.history, history, rtol=1e-10)
    np.testing.assert_allclose(result.mixture.means, theta[1], atol=1e-8)
    np.testing.assert_allclose(result.mixture.covariances, theta[2], atol=1e-8)
    assert result.history[-1] - result.history[-2] <= 1e-5 < result.history[-2] - result.history[-3]
    # tol 0: runs until no gain at all, or max_iter
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        capped = em(X, initial, max_iter=3, tol=0.0, min_eigenvalue=1e-2)
    assert capped.n_iter == 3 and not capped.converged
    np.testing.assert_allclose(capped.history, history[:4], rtol=1e-10)


def test_a_fixed_point_stops_after_one_iteration() -> None:
    X = two_clusters(6, n=40)
    first = em(X, start(X), max_iter=500, tol=1e-12, min_eigenvalue=1e-2)
    again = em(X, first.mixture, max_iter=500, tol=1e-9, min_eigenvalue=1e-2)
    assert again.n_iter == 1 and again.converged


@pytest.mark.parametrize("seed", [0, 1])
def test_squarem_reaches_ems_fixed_point_in_fewer_steps_and_never_falls(seed: int) -> None:
    rng = np.random.default_rng(seed)
    X = np.vstack([rng.normal(0.0, 1.0, size=(80, 2)), rng.normal([1.2, 0.0], 1.0, size=(80, 2))])  # overlapping
    initial = GaussianMixture(np.array([0.5, 0.5]), np.array([[-1.0, 0.5], [2.0, -0.5]]), np.array([np.eye(2)] * 2))
    plain = em(X, initial, max_iter=5000, tol=1e-11, min_eigenvalue=1e-3)
    fast = em(X, initial, max_iter=5000, tol=1e-11, min_eigenvalue=1e-3, accelerate=True)
    assert plain.converged and fast.converged
    assert fast.n_iter < plain.n_iter
    assert np.all(np.diff(fast.history) >= -1e-12)
    assert fast.log_likelihood == pytest.approx(plain.log_likelihood, abs=5e-3)   # a flat ridge: near, not equal
    assert fast.n_iter == len(fast.history) - 1
    # a cap counts every kept step
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        for cap in (1, 2, 3, 4, 7):
            capped = em(X, initial, max_iter=cap, tol=0.0, min_eigenvalue=1e-3, accelerate=True)
            assert capped.n_iter <= cap and len(capped.history) == capped.n_iter + 1
            if cap <= 2:  # the first two steps are plain EM's
                np.testing.assert_allclose(capped.history, em(X, initial, max_iter=cap, tol=0.0,
                                                              min_eigenvalue=1e-3).history)


def parameters(w, m, c) -> tuple:
    return np.array(w, dtype=float), np.array(m, dtype=float), np.array(c, dtype=float)


def geometric(d_w, d_m, d_c, ratio: float) -> tuple:
    """theta0, theta1 = theta0 + d, theta2 = theta1 + ratio d (a linearly converging sequence)."""
    theta0 = parameters([0.5, 0.5], [[0.0], [1.0]], [[[1.0]], [[1.0]]])
    d = parameters(d_w, d_m, d_c)
    theta1 = tuple(a + b for a, b in zip(theta0, d, strict=True))
    theta2 = tuple(a + ratio * b for a, b in zip(theta1, d, strict=True))
    return theta0, theta1, theta2, d


def test_squarem_extrapolates_a_geometric_sequence_to_its_limit() -> None:
    theta0, theta1, theta2, d = geometric([0.1, -0.1], [[0.2], [-0.3]], [[[0.1]], [[0.05]]], 0.5)
    jump = _em._extrapolate(theta0, theta1, theta2)
    assert jump is not None
    for got, a, b in zip(jump, theta0, d, strict=True):            # theta0 + d / (1 - 0.5)
        np.testing.assert_allclose(got, a + 2.0 * b, atol=1e-12)


def test_squarem_halves_towards_the_second_step_until_the_weights_are_valid() -> None:
    # the limit theta0 + 2 d has a weight of -0.1; a = -2 -> -1.5 -> -1.25 -> -1.125 gives theta0 + 1.6171875 d
    theta0, theta1, theta2, d = geometric([0.3, -0.3], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.5)
    jump = _em._extrapolate(theta0, theta1, theta2)
    assert jump is not None
    np.testing.assert_allclose(jump[0], theta0[0] + 1.6171875 * d[0], atol=1e-12)
    # ... and until every covariance is positive definite (limit 1 - 1.2 < 0)
    theta0, theta1, theta2, d = geometric([0.0, 0.0], [[0.0], [0.0]], [[[-0.6]], [[0.0]]], 0.5)
    jump = _em._extrapolate(theta0, theta1, theta2)
    assert jump is not None
    np.testing.assert_allclose(jump[2], theta0[2] + 1.6171875 * d[2], atol=1e-12)


def test_squarem_gives_up_where_no_step_beyond_the_second_is_valid() -> None:
    assert _em._extrapolate(*geometric([0.1, -0.1], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 1.0)[:3]) is None  # v = 0
    assert _em._extrapolate(*geometric([0.1, -0.1], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.0)[:3]) is None  # a = -1
    assert _em._extrapolate(*geometric([0.1, -0.1], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.0009)[:3]) is None
    assert _em._extrapolate(*geometric([0.1, -0.1], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.0011)[:3]) is not None
    # a weight that goes negative for every a below -1.001: no valid step in 8 halvings
    hopeless = geometric([5.0, -5.0], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.5)[:3]
    assert _em._extrapolate(*hopeless) is None


@pytest.mark.parametrize("floor", [0.05, [0.01, 0.2]])
def test_mixture_from_responsibilities_is_one_m_step(floor) -> None:
    X = two_clusters(7, n=30)
    rng = np.random.default_rng(7)
    resp = rng.dirichlet([1.0, 1.0, 1.0], size=len(X))
    mixture = mixture_from_responsibilities(X, resp, min_eigenvalue=floor)
    totals = resp.sum(axis=0)
    np.testing.assert_allclose(mixture.weights, totals / len(X), atol=1e-12)
    ridge = np.zeros((2, 2)) if np.ndim(floor) == 0 else np.diag([0.0, 0.5 * floor[1]])
    for k in range(3):
        mean = (resp[:, k] @ X) / totals[k]
        scatter = ((X - mean).T * resp[:, k]) @ (X - mean) / totals[k]
        np.testing.assert_allclose(mixture.means[k], mean, atol=1e-12)
        np.testing.assert_allclose(mixture.covariances[k], reference_floor(scatter + ridge, floor), atol=1e-12)


def test_mixture_from_responsibilities_refuses_bad_weights() -> None:
    X = two_clusters(8, n=10)
    message = r"^`resp` must be \(n_samples, K\) with weight on every component, got \(10, 2\)\.$"
    with pytest.raises(ValueError, match=message):
        mixture_from_responsibilities(X, np.column_stack([np.ones(10), np.zeros(10)]), min_eigenvalue=0.1)
    with pytest.raises(ValueError, match=r"got \(9, 2\)\.$"):
        mixture_from_responsibilities(X, np.ones((9, 2)), min_eigenvalue=0.1)
    with pytest.raises(ValueError, match=r"got \(10,\)\.$"):
        mixture_from_responsibilities(X, np.ones(10), min_eigenvalue=0.1)


def test_an_empty_component_keeps_its_mean_and_covariance_and_gets_weight_zero() -> None:
    X = two_clusters(9, n=20)
    far = np.array([1e3, 1e3])
    initial = GaussianMixture(np.array([0.5, 0.5]), np.array([X.mean(axis=0), far]),
                              np.array([np.eye(2), np.eye(2) * 1e-2]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = em(X, initial, max_iter=1, min_eigenvalue=1e-3)
    assert result.mixture.weights[1] == 0.0 and result.mixture.weights[0] == 1.0
    np.testing.assert_array_equal(result.mixture.means[1], far)
    np.testing.assert_array_equal(result.mixture.covariances[1], np.eye(2) * 1e-2)


def test_blocks_keep_the_covariances_block_diagonal() -> None:
    rng = np.random.default_rng(10)
    t = rng.uniform(0, 1, size=50)
    X = np.column_stack([t, t + rng.normal(0, 0.05, 50), rng.normal(0, 0.1, 50)])   # x1 follows t
    initial = GaussianMixture(np.array([1.0]), X.mean(axis=0, keepdims=True), np.cov(X.T)[None])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = em(X, initial, max_iter=1, min_eigenvalue=1e-4, blocks=[[[0, 1], [2]]])
    covariance = result.mixture.covariances[0]
    scatter = np.cov(X.T, bias=True)
    np.testing.assert_allclose(covariance[:2, :2], scatter[:2, :2], atol=1e-12)
    assert covariance[2, 2] == pytest.approx(scatter[2, 2])
    assert covariance[0, 2] == covariance[1, 2] == covariance[2, 0] == covariance[2, 1] == 0.0
    with pytest.raises(ValueError, match=r"^`blocks` gives 2 structures for 1 components\.$"):
        em(X, initial, blocks=[[[0, 1], [2]], [[0, 1, 2]]])
    with pytest.raises(ValueError, match=r"^`blocks` \[\[0, 1\]\] is not a partition of the 3 features\.$"):
        em(X, initial, blocks=[[[0, 1]]])
    with pytest.raises(ValueError, match=r"is not a partition of the 3 features"):
        em(X, initial, blocks=[[[0, 1], [1, 2]]])


@pytest.mark.parametrize(("options", "message"), [
    ({"max_iter": 0}, r"^`max_iter` must be an integer >= 1, got 0\.$"),
    ({"max_iter": 2.5}, r"^`max_iter` must be an integer >= 1, got 2\.5\.$"),
    ({"tol": -1e-9}, r"^`tol` must be a finite number >= 0, got -1e-09\.$"),
    ({"tol": math.inf}, r"^`tol` must be a finite number >= 0, got inf\.$"),
    ({"min_eigenvalue": 0.0}, r"^`min_eigenvalue` must be a finite number > 0"),
])
def test_bad_iteration_options_are_refused(options: dict, message: str) -> None:
    X = two_clusters(11, n=10)
    with pytest.raises(ValueError, match=message):
        em(X, start(X), **options)
    assert em(X, start(X), max_iter=1000, tol=0.5).converged            # the edges are allowed
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        assert em(X, start(X), max_iter=1, tol=0.0).n_iter == 1


def test_squarem_tries_exactly_eight_steps_halving_towards_minus_one() -> None:
    # a = -1 - 2^-k after k halvings; with weights 0.5 -/+ x f(a), f(a) = -2a - a^2 / 2 (ratio 0.5), the step
    # is valid from f(a) <= 0.5 / x: x = 0.3305 first at k = 7 (the eighth try), x = 0.332 only at k = 8
    def f(k: int) -> float:
        a = -1.0 - 2.0**-k
        return -2.0 * a - 0.5 * a * a

    assert 0.5 / f(6) < 0.3305 <= 0.5 / f(7) < 0.332 <= 0.5 / f(8)
    eighth = geometric([-0.3305, 0.3305], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.5)
    jump = _em._extrapolate(*eighth[:3])
    assert jump is not None
    np.testing.assert_allclose(jump[0], eighth[0][0] + f(7) * eighth[3][0], atol=1e-12)
    assert _em._extrapolate(*geometric([-0.332, 0.332], [[0.0], [0.0]], [[[0.0]], [[0.0]]], 0.5)[:3]) is None


def test_squarem_steps_exactly_at_the_bar_and_keeps_a_zero_weight() -> None:
    # a = -|r| / |v| = -(1 + 1e-3), the bar itself: still a step, theta0 - 2 a r + a^2 v = 3 x^2
    x = 1.0 + 1e-3
    theta0 = parameters([0.5, 0.5], [[0.0], [0.0]], [[[1.0]], [[1.0]]])
    theta1 = parameters([0.5, 0.5], [[x], [0.0]], [[[1.0]], [[1.0]]])
    theta2 = parameters([0.5, 0.5], [[1.0 + 2.0 * x], [0.0]], [[[1.0]], [[1.0]]])
    jump = _em._extrapolate(theta0, theta1, theta2)
    assert jump is not None
    assert jump[1][0, 0] == pytest.approx(-2.0 * -x * x + x * x * 1.0)   # theta0 - 2 a r + a^2 v
    # a component at weight 0 stays at 0: a valid step (weights >= 0)
    theta0 = parameters([0.5, 0.5, 0.0], [[0.0], [1.0], [2.0]], [[[1.0]], [[1.0]], [[1.0]]])
    d = parameters([0.1, -0.1, 0.0], [[0.0], [0.0], [0.0]], [[[0.0]], [[0.0]], [[0.0]]])
    theta1 = tuple(a + b for a, b in zip(theta0, d, strict=True))
    theta2 = tuple(a + 0.5 * b for a, b in zip(theta1, d, strict=True))
    jump = _em._extrapolate(theta0, theta1, theta2)
    assert jump is not None
    np.testing.assert_allclose(jump[0], [0.7, 0.3, 0.0], atol=1e-12)


def test_em_arrays_is_plain_em_by_default_and_unconverged_before_any_step() -> None:
    X = two_clusters(12, n=40)
    initial = start(X)
    plain = em(X, initial, max_iter=50, tol=1e-9, min_eigenvalue=1e-2)
    direct = _em.em_arrays(X, initial, 50, 1e-9, 1e-2)
    np.testing.assert_array_equal(direct.history, plain.history)
    nothing = _em.em_arrays(X, initial, 0, 1e-9, 1e-2)
    assert nothing.converged is False and nothing.n_iter == 0 and len(nothing.history) == 1


def test_mixture_from_responsibilities_takes_any_positive_total() -> None:
    X = two_clusters(13, n=10)
    resp = np.column_stack([np.ones(10), np.zeros(10)])
    resp[3] = [0.5, 0.5]                                  # the second component's total: 0.5
    mixture = mixture_from_responsibilities(X, resp, min_eigenvalue=1e-2)
    np.testing.assert_allclose(mixture.weights, [9.5 / 10, 0.5 / 10])
    np.testing.assert_allclose(mixture.means[1], X[3])


def test_the_samples_must_have_the_mixtures_features() -> None:
    X = two_clusters(14, n=10)
    with pytest.raises(ValueError, match=r"^`X` has 3 features but the mixture has 2\.$"):
        em(np.column_stack([X, X[:, 0]]), start(X))


def test_the_defaults_are_500_steps_tol_1e_6_floor_1e_6_plain_em() -> None:
    X = two_clusters(15, n=40)
    default = em(X, start(X))
    explicit = em(X, start(X), max_iter=500, tol=1e-6, min_eigenvalue=1e-6, accelerate=False)
    np.testing.assert_array_equal(default.history, explicit.history)
    np.testing.assert_array_equal(default.mixture.covariances, explicit.mixture.covariances)


def test_the_warning_reports_the_last_gain() -> None:
    X = two_clusters(16, n=40)
    with pytest.warns(ConvergenceWarning) as caught:
        result = em(X, start(X), max_iter=3, tol=0.0)
    gain = float(str(caught[0].message).split("last gain ")[1].split(")")[0])
    assert gain == pytest.approx(result.history[-1] - result.history[-2], rel=1e-2) and gain > 0


@pytest.mark.parametrize("accelerate", [False, True])
def test_a_gain_of_exactly_tol_has_converged(accelerate: bool) -> None:
    # one component: the first M-step is the maximum-likelihood Gaussian, the second gives it back bit for
    # bit, a gain of exactly 0.0 = tol
    X = two_clusters(17, n=30)
    initial = GaussianMixture(np.array([1.0]), np.array([[0.3, 0.1]]), np.eye(2)[None])
    result = em(X, initial, max_iter=10, tol=0.0, min_eigenvalue=1e-6, accelerate=accelerate)
    assert result.converged and result.n_iter == 2
    assert result.history[2] == result.history[1]
    assert result.log_likelihood == result.history[-1]


def test_a_cap_reached_after_two_steps_still_takes_the_extrapolated_step() -> None:
    rng = np.random.default_rng(0)
    X = np.vstack([rng.normal(0.0, 1.0, size=(80, 2)), rng.normal([1.2, 0.0], 1.0, size=(80, 2))])
    initial = GaussianMixture(np.array([0.5, 0.5]), np.array([[-1.0, 0.5], [2.0, -0.5]]), np.array([np.eye(2)] * 2))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        fast = em(X, initial, max_iter=3, tol=0.0, min_eigenvalue=1e-3, accelerate=True)
        plain = em(X, initial, max_iter=3, tol=0.0, min_eigenvalue=1e-3)
    np.testing.assert_array_equal(fast.history[:3], plain.history[:3])
    assert fast.n_iter == 3 and fast.history[3] > plain.history[3]          # the jump, better than a step
    assert fast.log_likelihood == fast.history[-1] != fast.history[1]


def test_an_empty_component_is_kept_without_dividing_by_zero() -> None:
    X = two_clusters(18, n=20)
    initial = GaussianMixture(np.array([0.5, 0.5]), np.array([X.mean(axis=0), [1e3, 1e3]]),
                              np.array([np.eye(2), np.eye(2) * 1e-2]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        warnings.simplefilter("error", RuntimeWarning)
        result = em(X, initial, max_iter=1, min_eigenvalue=1e-3)
    assert result.mixture.weights[1] == 0.0
