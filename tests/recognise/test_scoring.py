"""Recognition's scoring rule (ripcli.recognise.scoring), step by step against values computed here
independently: scipy's normal densities and chi-square quantile, brute-force window means, linear
interpolation and rotations about one axis worked by hand."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import stats
from scipy.special import logsumexp

from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.normalisation import FULL, TRANSLATE
from ripcli.gmm import GaussianMixture
from ripcli.model import DISPLACEMENT, BehaviourModel, ModelRip, SegmentModel, SegmentOrientation
from ripcli.recognise import scoring
from ripcli.recognise.matching import OBSERVATION_STD

FLOOR = math.log(1e-16)


def z_turn(degrees: float) -> np.ndarray:
    """The unit quaternion (x, y, z, w) of a turn about z."""
    half = math.radians(degrees) / 2
    return np.array([0.0, 0.0, math.sin(half), math.cos(half)])


def test_the_constants() -> None:
    assert scoring.LOG_DENSITY_FLOOR == pytest.approx(FLOOR)
    assert scoring.OBSERVATION_TIME_STD == 0.01
    assert scoring.ORIENTATION_STD == pytest.approx(math.radians(1.5))
    assert scoring.FLAT_ANGLE == pytest.approx(math.radians(120)) and scoring.LOOSE_STD == pytest.approx(
        math.radians(10))
    assert scoring.TIME_BAND_STDS == 2.0 and scoring.TIME_SHIFTS == 9 and scoring.ORIENTATION_WINDOW == 0.5


def test_headline_adds_the_orientation_term_only_when_there_is_one() -> None:
    assert scoring.headline(-1.5, -2.25, 0.0) == -3.75
    assert scoring.headline(-1.5, -2.25, -0.5) == -4.25
    assert scoring.headline(1.0, 2.0, 4.0) == 7.0


def test_trapezoid_weights_are_half_the_gaps_either_side() -> None:
    np.testing.assert_array_equal(scoring.trapezoid_weights(np.array([0.0, 1.0, 3.0, 3.5])), [0.5, 1.5, 1.25, 0.25])
    np.testing.assert_array_equal(scoring.trapezoid_weights(np.array([2.0])), [1.0])
    assert scoring.trapezoid_weights(np.array([])).shape == (0,)


def line_demo(times: list[float], positions: list[list[float]], **kwargs) -> Demonstration:
    return Demonstration(np.array(times, dtype=float), np.array(positions, dtype=float),
                         kwargs.pop("fiducials", {"a": FiducialTrack.fixed([0.0, 0.0, 0.0])}), **kwargs)


def test_interpolate_is_linear_between_samples_and_clamped_at_the_last() -> None:
    demo = line_demo([0.0, 1.0, 3.0], [[0, 0, 0], [1, 2, 0], [3, 2, 4]])
    t, p = scoring.interpolate(demo, 1.25)
    assert t == 1.5
    np.testing.assert_allclose(p, [1.5, 2.0, 1.0])
    t, p = scoring.interpolate(demo, 2.0)                      # the last sample: from the last gap
    assert t == 3.0
    np.testing.assert_allclose(p, [3, 2, 4])
    t, p = scoring.interpolate(demo, 0.0)
    assert t == 0.0
    np.testing.assert_allclose(p, [0, 0, 0])


def test_observation_variances_and_the_observed_mixture() -> None:
    s2 = OBSERVATION_STD**2
    np.testing.assert_allclose(scoring.observation_variances(4, FULL, 0.25), [1e-4, s2 / 0.0625, s2, s2])
    np.testing.assert_allclose(scoring.observation_variances(3, TRANSLATE, 0.25), [1e-4, s2, s2])
    mixture = GaussianMixture(np.array([1.0]), np.zeros((1, 3)), np.eye(3)[None] * 0.01)
    widened = scoring.observed_mixture(mixture, FULL, 2.0)
    np.testing.assert_allclose(widened.covariances[0], np.diag([0.01 + 1e-4, 0.01 + s2 / 4, 0.01 + s2]))
    np.testing.assert_array_equal(widened.means, mixture.means)
    np.testing.assert_array_equal(widened.weights, mixture.weights)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("kind", [FULL, TRANSLATE])
def test_observed_log_density_is_scipys_mixture_of_widened_normals(seed: int, kind: str) -> None:
    rng = np.random.default_rng(seed)
    d, k = 4, 3
    factors = rng.normal(size=(k, d, d)) * 0.1
    covariances = factors @ factors.transpose(0, 2, 1) + 1e-3 * np.eye(d)
    means = rng.normal(size=(k, d))
    weights = np.array([0.5, 0.3, 0.2]) if seed else np.array([0.6, 0.4, 0.0])  # a dead component too
    mixture = GaussianMixture(weights, means, covariances)
    rows = means[rng.integers(0, k, size=7)] + rng.normal(size=(7, d)) * 0.2
    length = 0.3
    noise = np.full(d, OBSERVATION_STD**2)
    noise[0] = 0.01**2
    if kind == FULL:
        noise[1] = (OBSERVATION_STD / length) ** 2
    parts = [np.log(w) + stats.multivariate_normal(means[j], covariances[j] + np.diag(noise)).logpdf(rows)
             for j, w in enumerate(weights) if w > 0]
    expected = logsumexp(np.array(parts), axis=0)
    np.testing.assert_allclose(scoring.observed_log_density(rows, mixture, kind, length), expected, rtol=1e-10)
    np.testing.assert_array_equal(mixture.covariances, covariances)     # the model's mixture is not touched


def test_observed_log_density_far_from_every_component_stays_finite() -> None:
    mixture = GaussianMixture(np.array([1.0]), np.zeros((1, 2)), np.eye(2)[None] * 1e-4)
    value = scoring.observed_log_density(np.array([[0.0, 3.0]]), mixture, TRANSLATE, 1.0)
    variance = 1e-4 + OBSERVATION_STD**2
    expected = stats.norm(0, math.sqrt(1e-4 + 1e-4)).logpdf(0.0) + stats.norm(0, math.sqrt(variance)).logpdf(3.0)
    np.testing.assert_allclose(value, [expected], rtol=1e-10)


# --- orientation: the tight directions, the time band, the window ------------------------------------------


def orientation_mixture(variances: list[float], mean: list[float] | None = None,
                        slope: float = 0.0) -> GaussianMixture:
    """One component over (t, r1, r2, r3): t ~ N(1, 0.25), r independent of t with the given
    variances, except r1 = slope * (t - 1) + noise (a conditional mean that moves with t)."""
    covariance = np.diag([0.25, *variances])
    covariance[0, 1] = covariance[1, 0] = slope * 0.25
    covariance[1, 1] += slope**2 * 0.25
    return GaussianMixture(np.array([1.0]), np.array([[1.0, *(mean or [0.0, 0.0, 0.0])]]), covariance[None])


def tight_reference(rows: np.ndarray, variances: list[float], mean: list[float], slope: float,
                    inflation: float) -> np.ndarray:
    """Per row: the conditional of r given t is N(mean + (slope (t - 1), 0, 0), diag(variances)); the
    tight axes (variance <= (10 deg)^2) scored with variance x inflation, floored; NaN with none tight
    or |r| or |mean| beyond 120 degrees."""
    out = []
    for t, *r in rows:
        centre = np.array(mean) + [slope * (t - 1.0), 0.0, 0.0]
        tight = [j for j in range(3) if variances[j] <= math.radians(10) ** 2]
        if not tight or np.linalg.norm(r) > math.radians(120) or np.linalg.norm(centre) > math.radians(120):
            out.append(np.nan)
            continue
        value = sum(stats.norm(centre[j], math.sqrt(variances[j] * inflation)).logpdf(r[j]) for j in tight)
        out.append(max(value, FLOOR))
    return np.array(out)


@pytest.mark.parametrize("inflation", [1.0, 2.5])
def test_tight_log_density_holds_only_the_tight_directions(inflation: float) -> None:
    variances = [math.radians(2) ** 2, math.radians(30) ** 2, math.radians(5) ** 2]
    mean = [0.1, -0.2, 0.05]
    mixture = orientation_mixture(variances, mean, slope=0.3)
    rows = np.array([[1.0, 0.1, 0.0, 0.05], [1.5, 0.2, 1.0, 0.0], [0.2, -0.1, 0.3, 0.2],
                     [1.0, 2.5, 0.0, 0.0],                      # beyond 120 degrees: held to nothing
                     [1.0, 0.1, -0.2, 0.05 + math.radians(60)]])   # far off: the floor
    got = scoring.tight_log_density(rows, mixture, inflation)
    np.testing.assert_allclose(got, tight_reference(rows, variances, mean, 0.3, inflation), rtol=1e-6)
    assert np.isnan(got[3]) and (inflation != 1.0 or got[4] == pytest.approx(FLOOR))
    loose = orientation_mixture([math.radians(11) ** 2] * 3)
    assert np.all(np.isnan(scoring.tight_log_density(rows[:2], loose)))
    edge = orientation_mixture([math.radians(10) ** 2 * (1 - 1e-9), math.radians(10.01) ** 2, 1.0])
    assert np.isfinite(scoring.tight_log_density(rows[:1], edge)).all()
    far_mean = orientation_mixture(variances, [0.0, 0.0, math.radians(121)])
    assert np.isnan(scoring.tight_log_density(rows[:1], far_mean)).all()


def test_time_tolerant_density_is_the_best_over_nine_shifts_of_the_band() -> None:
    variances = [math.radians(3) ** 2, math.radians(3) ** 2, math.radians(40) ** 2]
    mixture = orientation_mixture(variances, slope=0.5)
    rows = np.array([[1.0, 0.2, 0.0, 0.0], [1.0, -0.05, 0.01, 0.0], [0.5, 0.0, 0.0, 0.0]])
    band = 0.3
    shifted = [tight_reference(rows + [shift, 0, 0, 0], variances, [0, 0, 0], 0.5, 1.7)
               for shift in np.linspace(-band, band, 9)]
    expected = np.nanmax(np.array(shifted), axis=0)
    np.testing.assert_allclose(scoring.time_tolerant_log_density(rows, mixture, 1.7, band), expected, rtol=1e-6)
    assert not np.allclose(expected, tight_reference(rows, variances, [0, 0, 0], 0.5, 1.7))  # the band matters
    nothing = orientation_mixture([1.0, 1.0, 1.0])
    assert np.all(np.isnan(scoring.time_tolerant_log_density(rows, nothing, 1.0, band)))


def brute_worst_window(times: np.ndarray, values: np.ndarray, window: float) -> float:
    keep = ~np.isnan(values)
    weights = np.zeros(len(times))
    if len(times) > 1:
        gaps = np.diff(times)
        weights[:-1] += gaps / 2
        weights[1:] += gaps / 2
    else:
        weights[:] = 1.0
    weights = np.where(keep, weights, 0.0)
    values = np.where(keep, values, 0.0)
    if weights.sum() <= 0:
        return 0.0
    if times[-1] - times[0] < window:
        return float((weights * values).sum() / weights.sum())
    means = []
    for i in range(len(times)):
        if times[i] + window > times[-1]:
            continue
        inside = (times >= times[i]) & (times <= times[i] + window)
        if weights[inside].sum() > 0:
            means.append((weights[inside] * values[inside]).sum() / weights[inside].sum())
    return min(means)


@pytest.mark.parametrize("seed", range(5))
def test_worst_window_mean_is_the_brute_force_minimum(seed: int) -> None:
    rng = np.random.default_rng(seed)
    times = np.cumsum(rng.uniform(0.05, 0.2, size=30))
    values = rng.normal(size=30)
    values[rng.integers(0, 30, size=4)] = np.nan
    for window in (0.3, 0.5, 1.0, 100.0):
        assert scoring.worst_window_mean(times, values, window) == pytest.approx(
            brute_worst_window(times, values, window), rel=1e-12)


def test_worst_window_mean_edges() -> None:
    times = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    values = np.array([0.0, 0.0, -4.0, 0.0, 0.0])
    # weights .125, .25, .25, .25, .125; windows of exactly 0.5 s: [0, .5] -> -4 x .25 / .625 = -1.6,
    # [.25, .75] -> -1 / .75, [.5, 1] -> -1.6 again
    assert scoring.worst_window_mean(times, values, 0.5) == pytest.approx(-1.6)
    assert scoring.worst_window_mean(times, values, 1.0) == pytest.approx(-1.0)       # one window: the whole
    assert scoring.worst_window_mean(times, values, 1.01) == pytest.approx(-1.0)      # shorter than the window
    assert scoring.worst_window_mean(times, np.full(5, np.nan), 0.5) == 0.0
    assert scoring.worst_window_mean(np.array([0.0]), np.array([-3.0]), 0.5) == -3.0


# --- a hand-made oriented model ------------------------------------------------------------------------------


def oriented_model(*, n_demonstrations: int | None = None, frame: str | None = None,
                   segment_frame: str | None = None) -> BehaviourModel:
    from ripcli.model import Calibration

    s = np.linspace(0, 1, 40)
    samples = np.column_stack([s * 2.0, s, np.zeros_like(s), np.zeros_like(s)])
    mixture = GaussianMixture(np.array([1.0]), samples.mean(axis=0, keepdims=True),
                              (np.cov(samples.T, bias=True) + np.diag([1e-6, 1e-4, 1e-4, 1e-4]))[None])
    orientation = SegmentOrientation(base=z_turn(0.0), mixture=orientation_mixture(
        [math.radians(2) ** 2] * 3, [0.0, 0.0, math.radians(33.0)]), frame=segment_frame)
    rips = (ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, 0.0, orientation_spread=4.0,
                     orientation=z_turn(30.0), orientation_frame=frame),
            ModelRip(DISPLACEMENT, ("b",), np.zeros(3), None, 0.001, 1.0))
    segment = SegmentModel(0, 1, FULL, 2.0, 0.1, mixture, orientation=orientation)
    calibration = None
    if n_demonstrations is not None:
        calibration = Calibration(training_scores=np.zeros(n_demonstrations), loo_scores=np.zeros(n_demonstrations))
    return BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=rips, segments=(segment,),
                          calibration=calibration)


def rest_demo(turns: list[float], fiducials: dict | None = None) -> Demonstration:
    """11 samples 0.1 s apart: at rest (within 0.1 mm) on samples 0-4, then moving 1 cm a sample;
    the tool turned about z by ``turns`` degrees at each sample."""
    x = np.array([0.0, 1e-5, 2e-5, 1e-5, 0.0] + [0.01 * i for i in range(1, 7)])
    positions = np.column_stack([x, np.zeros(11), np.zeros(11)])
    return Demonstration(np.arange(11) * 0.1, positions,
                         fiducials or {"a": FiducialTrack.fixed([0.0, 0.0, 0.0]),
                                       "b": FiducialTrack.fixed([0.06, 0.0, 0.0])},
                         orientations=np.array([z_turn(t) for t in turns]))


TURNS = [50.0, 42.0, 36.0, 45.0, 38.0, 31.0, 30.0, 30.0, 30.0, 30.0, 30.0]


def test_rip_orientation_errors_take_the_least_angle_over_the_rest_around_the_match() -> None:
    model = oriented_model()
    errors = scoring.rip_orientation_errors(model, rest_demo(TURNS), [2, 10])
    assert errors[1] is None                                   # RIP 1 has no orientation
    assert errors[0] == pytest.approx(math.radians(6.0))       # 36 degrees (sample 2) within the rest 0-4
    errors = scoring.rip_orientation_errors(model, rest_demo(TURNS), [0, 10])
    assert errors[0] == pytest.approx(math.radians(6.0))       # the same rest from its first sample
    errors = scoring.rip_orientation_errors(model, rest_demo(TURNS), [7, 10])
    assert errors[0] == pytest.approx(0.0, abs=1e-7)           # moving: that sample alone
    errors = scoring.rip_orientation_errors(model, rest_demo(TURNS[::-1][:6] + [36.0] * 5), [8, 10])
    assert errors[0] == pytest.approx(math.radians(6.0))
    plain = Demonstration(rest_demo(TURNS).times, rest_demo(TURNS).positions, rest_demo(TURNS).fiducials)
    assert scoring.rip_orientation_errors(model, plain, [2, 10]) == [None, None]
    assert scoring.rip_orientation_parts(model, plain, [2, 10]) == (0.0, ())
    assert scoring.rip_orientation_term(model, plain, [2, 10]) == 0.0


def test_rip_orientation_errors_in_a_fiducials_frame() -> None:
    turned = {"a": FiducialTrack(np.array([0.0]), np.zeros((1, 3)), z_turn(10.0)[None]),
              "b": FiducialTrack.fixed([0.06, 0.0, 0.0])}
    model = oriented_model(frame="a")
    # in a's frame the rest's turns are 40, 32, 26, 35, 28 degrees: 2 from the RIP's 30 at the least
    assert scoring.rip_orientation_errors(model, rest_demo(TURNS, turned), [2, 10])[0] == pytest.approx(
        math.radians(2.0))
    unoriented = {"a": FiducialTrack.fixed([0.0, 0.0, 0.0]), "b": FiducialTrack.fixed([0.06, 0.0, 0.0])}
    assert scoring.rip_orientation_errors(model, rest_demo(TURNS, unoriented), [2, 10]) == [None, None]


def reference_tolerance(spread_degrees: float, n: int) -> float:
    tolerance = math.radians(spread_degrees) * math.sqrt(3 * (n + 1) / stats.chi2.ppf(0.01, 3 * (n - 1)))
    return max(tolerance, math.radians(1.5) * math.sqrt(3))


@pytest.mark.parametrize("n", [None, 6])
def test_rip_orientation_tolerances_and_term(n: int | None) -> None:
    model = oriented_model(n_demonstrations=n)
    count = 2 if n is None else n
    tolerance = reference_tolerance(4.0, count)
    assert scoring.rip_orientation_tolerances(model) == [pytest.approx(tolerance), None]
    error = math.radians(6.0)
    variance = tolerance**2 / 3
    expected = (-1.5 * math.log(2 * math.pi * variance) - 0.5 * error**2 / variance) / 2   # mean over 2 RIPs
    assert scoring.rip_orientation_term(model, rest_demo(TURNS), [2, 10]) == pytest.approx(expected, rel=1e-9)
    term, errors = scoring.rip_orientation_parts(model, rest_demo(TURNS), [2, 10])
    assert term == pytest.approx(expected, rel=1e-9)
    assert errors[0] == pytest.approx(error) and errors[1] is None


def test_a_tight_spread_is_floored_at_the_orientation_std() -> None:
    model = oriented_model(n_demonstrations=20)
    tight = ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, 0.0, orientation_spread=0.1,
                     orientation=z_turn(30.0))
    model = BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=(tight, model.rips[1]),
                           segments=model.segments, calibration=model.calibration)
    assert scoring.rip_orientation_tolerances(model)[0] == pytest.approx(math.radians(1.5) * math.sqrt(3))


def inflation_reference(n: int) -> float:
    """rip_tolerance's bound on a new demonstration's squared distance (tolerance^2 for a spread of 1:
    d (N + 1) / chi2_{0.01}(d (N - 1)), d = 3), per axis (/ 3)."""
    return (n + 1) / stats.chi2.ppf(0.01, 3 * (n - 1))


@pytest.mark.parametrize("n", [None, 6, 9, 10, 20, 39])
def test_orientation_inflation_is_the_new_demonstrations_bound_per_axis_never_narrowing(n: int | None) -> None:
    count = 2 if n is None else n
    assert scoring.orientation_inflation(oriented_model(n_demonstrations=n)) == pytest.approx(
        max(1.0, inflation_reference(count)), rel=1e-9)
    assert scoring.orientation_inflation(oriented_model(n_demonstrations=n)) >= 1.0  # never narrows the fit's


def test_orientation_inflation_widens_few_demonstrations_and_is_one_from_ten_on() -> None:
    assert scoring.orientation_inflation(oriented_model(n_demonstrations=6)) == pytest.approx(1.34, abs=0.01)
    assert inflation_reference(10) < 1.0  # the bound alone would narrow from 10 on
    assert all(scoring.orientation_inflation(oriented_model(n_demonstrations=n)) == 1.0 for n in range(10, 40))


def test_segment_orientation_rows_are_the_tools_turn_in_the_segments_axes() -> None:
    model = oriented_model()
    demo = rest_demo(TURNS)
    (found,) = scoring.segment_orientation_rows(model, demo, np.array([2.0, 10.0]))
    rows, times = found
    # the piece: samples 2..10 (anchors on samples); times from the piece's start; the FULL piece's axes
    # are the world's here (its chord is +x), so r = (0, 0, turn) in rad about z
    np.testing.assert_allclose(times, demo.times[2:11])
    np.testing.assert_allclose(rows[:, 0], demo.times[2:11] - demo.times[2], atol=1e-12)
    np.testing.assert_allclose(rows[:, 1:3], 0.0, atol=1e-12)
    np.testing.assert_allclose(rows[:, 3], np.radians(TURNS[2:11]), atol=1e-9)
    # fractional anchors: the end rows take the nearest sample's orientation, the times interpolate
    (found,) = scoring.segment_orientation_rows(model, demo, np.array([2.4, 9.6]))
    rows, times = found
    np.testing.assert_allclose(times, [0.24, *demo.times[3:10], 0.96], atol=1e-12)
    np.testing.assert_allclose(rows[:, 3], np.radians([TURNS[2], *TURNS[3:10], TURNS[10]]), atol=1e-9)
    (found,) = scoring.segment_orientation_rows(model, demo, np.array([2.6, 9.4]))
    np.testing.assert_allclose(found[0][:, 3], np.radians([TURNS[3], *TURNS[3:10], TURNS[9]]), atol=1e-9)
    plain = Demonstration(demo.times, demo.positions, demo.fiducials)
    assert scoring.segment_orientation_rows(model, plain, np.array([2.0, 10.0])) == [None]
    assert scoring.segment_orientation_term(model, plain, np.array([2.0, 10.0])) == 0.0


def test_segment_orientation_rows_in_a_fiducials_frame() -> None:
    turned = {"a": FiducialTrack(np.array([0.0]), np.zeros((1, 3)), z_turn(20.0)[None]),
              "b": FiducialTrack.fixed([0.06, 0.0, 0.0])}
    model = oriented_model(segment_frame="a")
    (found,) = scoring.segment_orientation_rows(model, rest_demo(TURNS, turned), np.array([2.0, 10.0]))
    np.testing.assert_allclose(found[0][:, 3], np.radians(np.array(TURNS[2:11]) - 20.0), atol=1e-9)
    plain = {"a": FiducialTrack.fixed([0.0, 0.0, 0.0]), "b": FiducialTrack.fixed([0.06, 0.0, 0.0])}
    assert scoring.segment_orientation_rows(model, rest_demo(TURNS, plain), np.array([2.0, 10.0])) == [None]


def test_segment_orientation_term_is_the_worst_window_of_the_widened_tight_density() -> None:
    model = oriented_model(n_demonstrations=6)
    demo = rest_demo(TURNS)
    anchors = np.array([2.0, 10.0])
    (found,) = scoring.segment_orientation_rows(model, demo, anchors)
    rows, times = found
    variance = math.radians(2) ** 2 + math.radians(1.5) ** 2          # the model's plus the log's
    inflation = inflation_reference(6)
    band = max(2.0 * 0.1, 0.01)
    best = np.full(len(rows), -np.inf)
    for shift in np.linspace(-band, band, 9):                          # r independent of t: shifts equal
        del shift
        value = sum(stats.norm(centre, math.sqrt(variance * inflation)).logpdf(rows[:, j])
                    for j, centre in ((1, 0.0), (2, 0.0), (3, math.radians(33.0))))
        best = np.maximum(best, np.maximum(value, FLOOR))
    assert np.ptp(best) > 5 and best.max() > FLOOR + 10        # not all on the floor
    for window in (0.5, 0.3, 5.0):
        expected = brute_worst_window(times, best, window)
        assert scoring.segment_orientation_term(model, demo, anchors, window) == pytest.approx(expected, rel=1e-6)


# --- kill tests from the mutation run (bench/mutation.py) ----------------------------------------------------


def test_headline_adds_an_orientation_term_of_one_too() -> None:
    assert scoring.headline(1.0, 2.0, 1.0) == 4.0


def test_the_observed_mixture_of_a_translate_piece_widens_x_in_metres() -> None:
    mixture = GaussianMixture(np.array([1.0]), np.zeros((1, 3)), np.eye(3)[None] * 0.01)
    widened = scoring.observed_mixture(mixture, TRANSLATE, 0.01)
    np.testing.assert_allclose(np.diag(widened.covariances[0]), [0.01 + 1e-4, *([0.01 + OBSERVATION_STD**2] * 2)])


def model_with(rips: tuple[ModelRip, ...], n_demonstrations: int | None = None) -> BehaviourModel:
    from ripcli.model import Calibration

    base = oriented_model()
    calibration = None if n_demonstrations is None else Calibration(np.zeros(n_demonstrations),
                                                                    np.zeros(n_demonstrations))
    return BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=rips, segments=base.segments,
                          calibration=calibration)


def oriented_rip(fiducial: str, degrees: float, spread: float | None = 4.0, frame: str | None = None,
                 time: float = 0.0) -> ModelRip:
    return ModelRip(DISPLACEMENT, (fiducial,), np.zeros(3), None, 0.001, time, orientation_spread=spread,
                    orientation=None if degrees is None else z_turn(degrees), orientation_frame=frame)


def test_rip_orientation_errors_need_one_sample_per_rip_and_read_every_rip() -> None:
    plain = ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, 0.0)
    model = model_with((plain, oriented_rip("b", 30.0, time=1.0)))
    errors = scoring.rip_orientation_errors(model, rest_demo(TURNS), [10, 2])
    assert errors[0] is None and errors[1] == pytest.approx(math.radians(6.0))   # after a RIP without one
    with pytest.raises(ValueError, match="zip"):
        scoring.rip_orientation_errors(model, rest_demo(TURNS), [2])


def test_the_rest_is_found_around_the_match_wherever_the_trace_is() -> None:
    far = rest_demo([34.0, 42.0, 50.0, 45.0, 38.0, 31.0, 30.0, 30.0, 30.0, 30.0, 30.0])
    far = Demonstration(far.times, far.positions + [1.0, 2.0, 0.5], far.fiducials, orientations=far.orientations)
    model = oriented_model()
    assert scoring.rip_orientation_errors(model, far, [2, 10])[0] == pytest.approx(math.radians(4.0))
    # the rest's least angle at its first sample (34 degrees at sample 0), and a rest running to the end
    turns = [34.0, 42.0, 50.0, 45.0, 38.0, 31.0, 30.0, 30.0, 30.0, 30.0, 30.0]
    assert scoring.rip_orientation_errors(model, rest_demo(turns), [2, 10])[0] == pytest.approx(math.radians(4.0))
    still = Demonstration(np.arange(6) * 0.1, np.zeros((6, 3)), rest_demo(TURNS).fiducials,
                          orientations=np.array([z_turn(t) for t in [50.0, 50.0, 45.0, 40.0, 37.0, 33.0]]))
    assert scoring.rip_orientation_errors(model, still, [1, 5])[0] == pytest.approx(math.radians(3.0))


def test_a_sample_exactly_at_the_position_tolerance_is_part_of_the_rest() -> None:
    model = oriented_model()
    tolerance = scoring.rip_tolerances(model)[0]
    positions = np.zeros((5, 3))
    positions[3] = [tolerance, 0.0, 0.0]
    positions[4] = [1.0, 0.0, 0.0]
    demo = Demonstration(np.arange(5) * 0.1, positions, rest_demo(TURNS).fiducials,
                         orientations=np.array([z_turn(t) for t in [50.0, 50.0, 50.0, 31.0, 30.0]]))
    assert np.linalg.norm(positions[3] - positions[1]) == tolerance
    assert scoring.rip_orientation_errors(model, demo, [1, 4])[0] == pytest.approx(math.radians(1.0))


def test_a_turning_frame_fiducial_is_read_at_each_sample_of_the_rest() -> None:
    # a turns from 0 to 20 degrees at t = 0.25: the rest's samples 0-2 see 0, samples 3-4 see 20
    turning = {"a": FiducialTrack(np.array([0.0, 0.25]), np.zeros((2, 3)), np.array([z_turn(0.0), z_turn(20.0)])),
               "b": FiducialTrack.fixed([0.06, 0.0, 0.0])}
    turns = [31.0, 60.0, 60.0, 55.0, 60.0, 31.0, 30.0, 30.0, 30.0, 30.0, 30.0]
    model = oriented_model(frame="a")
    # in a's frame: 31, 60, 60, 35, 40 -> 1 degree from the RIP's 30 at sample 0 (5 at sample 3)
    assert scoring.rip_orientation_errors(model, rest_demo(turns, turning), [1, 10])[0] == pytest.approx(
        math.radians(1.0))


def test_the_rip_orientation_term_with_every_rip_oriented_or_none_scored() -> None:
    both = model_with((oriented_rip("a", 30.0), oriented_rip("b", 30.0, time=1.0)), n_demonstrations=6)
    tolerance = reference_tolerance(4.0, 6)
    variance = tolerance**2 / 3

    def density(error: float) -> float:
        return -1.5 * math.log(2 * math.pi * variance) - 0.5 * error**2 / variance

    expected = (density(math.radians(6.0)) + density(0.0)) / 2
    assert scoring.rip_orientation_term(both, rest_demo(TURNS), [2, 10]) == pytest.approx(expected, rel=1e-9)
    # an orientation in a frame the log gives no orientation for (no error) scores nothing
    framed = model_with((oriented_rip("a", 30.0), oriented_rip("b", 30.0, frame="b", time=1.0)), n_demonstrations=6)
    assert scoring.rip_orientation_errors(framed, rest_demo(TURNS), [2, 10])[1] is None
    assert scoring.rip_orientation_term(framed, rest_demo(TURNS), [2, 10]) == pytest.approx(
        density(math.radians(6.0)) / 2, rel=1e-9)
    spread_only = model_with((oriented_rip("a", None), oriented_rip("b", 30.0, time=1.0)))
    assert scoring.rip_orientation_tolerances(spread_only)[0] is None


def test_a_model_without_rips_has_no_rip_orientation_term() -> None:
    base = oriented_model()
    segment = SegmentModel(None, None, TRANSLATE, 2.0, 0.1, base.segments[0].mixture)
    model = BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=(), segments=(segment,))
    assert scoring.rip_orientation_term(model, rest_demo(TURNS), []) == 0.0


def test_a_score_freezes_its_arrays_and_tuples() -> None:
    score = scoring.Score(-1.0, -0.5, -0.5, [1.0, 2.0], [0.5, 0.5], [0.0, 0.1], [], 10, ["a"])
    assert isinstance(score.segment_scores, np.ndarray) and not score.segment_scores.flags.writeable
    assert not score.segment_durations.flags.writeable and not score.segment_off_model.flags.writeable
    assert score.rip_matches == () and score.diagnosis == ("a",)
    for field in ("segment_scores", "segment_durations", "segment_off_model"):
        arrays = {"segment_scores": [1.0], "segment_durations": [1.0], "segment_off_model": [0.0], field: [[1.0]]}
        with pytest.raises(ValueError, match=rf"^`{field}` must have 1 dimension\(s\), got shape \(1, 1\)\.$"):
            scoring.Score(-1.0, -0.5, -0.5, arrays["segment_scores"], arrays["segment_durations"],
                          arrays["segment_off_model"], (), 1, ())


def conditional_tight_reference(rows: np.ndarray, mean: np.ndarray, covariance: np.ndarray,
                                inflation: float) -> np.ndarray:
    """One Gaussian over (t, r): r | t by the Gaussian conditioning formulas, its eigen-directions of
    variance <= (10 deg)^2 scored (variance x inflation) by scipy, floored; NaN where none (no 120-degree
    rows here)."""
    out = []
    for t, *r in rows:
        centre = mean[1:] + covariance[1:, 0] / covariance[0, 0] * (t - mean[0])
        spread = covariance[1:, 1:] - np.outer(covariance[1:, 0], covariance[0, 1:]) / covariance[0, 0]
        values, vectors = np.linalg.eigh(spread)
        error = vectors.T @ (np.array(r) - centre)
        tight = values <= math.radians(10) ** 2
        if not tight.any():
            out.append(np.nan)
            continue
        out.append(max(sum(stats.norm(0.0, math.sqrt(v * inflation)).logpdf(e)
                           for v, e, keep in zip(values, error, tight, strict=True) if keep), FLOOR))
    return np.array(out)


def test_the_orientation_term_widens_time_and_shifts_within_two_duration_stds() -> None:
    # r3 follows t (2 rad/s): the log's time noise and the time band both matter
    covariance = np.diag([0.25, math.radians(2) ** 2, math.radians(2) ** 2, math.radians(2) ** 2])
    covariance[0, 3] = covariance[3, 0] = 0.5
    covariance[3, 3] += 4 * 0.25
    mean = np.array([1.0, 0.0, 0.0, math.radians(33.0)])
    base = oriented_model(n_demonstrations=6)
    orientation = SegmentOrientation(base=z_turn(0.0), mixture=GaussianMixture(np.array([1.0]), mean[None],
                                                                                 covariance[None]))
    segment = SegmentModel(0, 1, FULL, 2.0, 0.1, base.segments[0].mixture, orientation=orientation)
    model = BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=base.rips, segments=(segment,),
                           calibration=base.calibration)
    demo = rest_demo(TURNS)
    anchors = np.array([2.0, 10.0])
    (found,) = scoring.segment_orientation_rows(model, demo, anchors)
    rows, times = found
    widened = covariance + np.diag([0.01**2, *([math.radians(1.5) ** 2] * 3)])
    inflation = inflation_reference(6)
    band = 2.0 * 0.1
    best = np.nanmax([conditional_tight_reference(rows + [shift, 0, 0, 0], mean, widened, inflation)
                      for shift in np.linspace(-band, band, 9)], axis=0)
    assert np.ptp(best) > 1 and best.max() > FLOOR + 10
    for window in (0.3, 0.8, 5.0):                               # the worst stretch, and the whole log
        assert scoring.segment_orientation_term(model, demo, anchors, window) == pytest.approx(
            brute_worst_window(times, best, window), rel=1e-9)


def test_the_orientation_term_reads_every_oriented_segment() -> None:
    base = oriented_model(n_demonstrations=6)
    plain = SegmentModel(None, 0, TRANSLATE, 0.2, 0.05, base.segments[0].mixture)
    model = BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=base.rips,
                           segments=(plain, base.segments[0]), calibration=base.calibration)
    demo = rest_demo(TURNS)
    anchors = np.array([2.0, 10.0])
    alone = scoring.segment_orientation_term(base, demo, anchors, 0.3)
    assert scoring.segment_orientation_rows(model, demo, anchors)[0] is None
    assert scoring.segment_orientation_term(model, demo, anchors, 0.3) == alone != 0.0


def test_rip_orientation_parts_with_every_rip_oriented() -> None:
    both = model_with((oriented_rip("a", 30.0), oriented_rip("b", 30.0, time=1.0)), n_demonstrations=6)
    term, errors = scoring.rip_orientation_parts(both, rest_demo(TURNS), [2, 10])
    assert term == scoring.rip_orientation_term(both, rest_demo(TURNS), [2, 10]) != 0.0
    assert errors == (pytest.approx(math.radians(6.0)), pytest.approx(0.0, abs=1e-7))


def test_a_dead_component_costs_no_log_of_zero() -> None:
    mixture = GaussianMixture(np.array([1.0, 0.0]), np.zeros((2, 2)), np.array([np.eye(2)] * 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        value = scoring.observed_log_density(np.zeros((1, 2)), mixture, TRANSLATE, 1.0)
    assert np.isfinite(value).all()


def test_log_piece_normalisation_in_an_objects_frame() -> None:
    # R: 90 degrees about world x (object y = world z); a chord along world x, a point 1 cm above its middle
    half = math.sqrt(0.5)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    assert np.allclose(FiducialTrack(np.array([0.0]), np.zeros((1, 3)), np.array([[half, 0, 0, half]])).rotation_at(
        np.array([0.0]))[0], rotation)
    mixture = oriented_model().segments[0].mixture
    start, end, point = np.array([0.2, 0.0, 0.0]), np.array([0.3, 0.0, 0.0]), np.array([[0.25, 0.0, 0.01]])
    full = SegmentModel(0, 1, FULL, 2.0, 0.1, mixture)
    # in the object's axes the rise is along its y: lateral, not the third axis
    np.testing.assert_allclose(scoring.log_piece_normalisation(full, start, end, rotation).apply(point),
                               [[0.5, 0.01, 0.0]], atol=1e-12)
    np.testing.assert_allclose(scoring.log_piece_normalisation(full, start, end).apply(point),
                               [[0.5, 0.0, 0.01]], atol=1e-12)
    translate = SegmentModel(0, 1, TRANSLATE, 2.0, 0.1, mixture)
    np.testing.assert_allclose(scoring.log_piece_normalisation(translate, start, end, rotation).apply(point),
                               [[0.05, 0.01, 0.0]], atol=1e-12)
    # one anchor: the world's rule (shifted to it), whatever the rotation
    np.testing.assert_allclose(scoring.log_piece_normalisation(translate, None, end, rotation).apply(point),
                               [[-0.05, 0.0, 0.01]], atol=1e-12)


def test_orientation_rows_of_the_head_the_tail_and_a_piece_of_no_duration() -> None:
    base = oriented_model()
    orientation = base.segments[0].orientation
    mixture = base.segments[0].mixture
    segments = (SegmentModel(None, 0, TRANSLATE, 0.2, 0.05, mixture, orientation=orientation),
                base.segments[0],
                SegmentModel(1, None, TRANSLATE, 0.2, 0.05, mixture, orientation=orientation))
    model = BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=base.rips, segments=segments)
    demo = rest_demo(TURNS)
    head, middle, tail = scoring.segment_orientation_rows(model, demo, np.array([2.0, 8.0]))
    np.testing.assert_allclose(head[1], demo.times[:3])
    np.testing.assert_allclose(head[0][:, 3], np.radians(TURNS[:3]), atol=1e-9)
    np.testing.assert_allclose(tail[1], demo.times[8:])
    np.testing.assert_allclose(tail[0][:, 0], demo.times[8:] - demo.times[8], atol=1e-12)
    np.testing.assert_allclose(tail[0][:, 3], np.radians(TURNS[8:]), atol=1e-9)
    assert len(middle[1]) == 7
    # the last RIP on the last sample: a tail of one row, at that sample
    *_, tail = scoring.segment_orientation_rows(model, demo, np.array([2.0, 10.0]))
    assert tail[0].shape == (1, 4)
    np.testing.assert_allclose(tail[1], [demo.times[10]])
    np.testing.assert_allclose(tail[0][0], [0.0, 0.0, 0.0, math.radians(TURNS[10])], atol=1e-9)


def test_segment_pieces_in_a_turning_objects_frame_and_a_tail_of_no_duration() -> None:
    from ripcli.core.frames import OBJECT

    half = math.sqrt(0.5)
    # a is upright until t = 0.1, then turned 90 degrees about world x (its y = world z), upright again from 0.5
    a = FiducialTrack(np.array([0.0, 0.1, 0.5]), np.zeros((3, 3)), np.array([[0.0, 0.0, 0.0, 1.0], [half, 0, 0, half],
                                                                             [0.0, 0.0, 0.0, 1.0]]))
    s = np.linspace(0.0, 1.0, 9)[:, None]
    positions = np.vstack([np.zeros((2, 3)), s * [0.1, 0.0, 0.0] + s * (1 - s) * [0.0, 0.0, 0.04]])  # 11 samples
    demo = Demonstration(np.arange(11) * 0.1, positions, {"a": a})
    rips = tuple(ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, t, frame=OBJECT) for t in (0.2, 1.0))
    mixture = oriented_model().segments[0].mixture
    model = BehaviourModel(name="t", n_dims=3, fiducials=("a",), rips=rips, segments=(
        SegmentModel(0, 1, FULL, 0.8, 0.1, mixture), SegmentModel(1, None, TRANSLATE, 0.1, 0.05, mixture)))
    (rows, norm), (tail, _) = scoring.segment_pieces(model, demo, np.array([2.0, 10.0]))
    # in a's turned axes the bow (world z) is lateral: its y; the clock from the piece's start
    np.testing.assert_allclose(rows[:, 0], np.arange(9) * 0.1, atol=1e-12)
    np.testing.assert_allclose(rows[4, 1:], [0.5, 0.25 * 0.04, 0.0], atol=1e-12)
    np.testing.assert_allclose(tail, [[0.0, 0.0, 0.0, 0.0]], atol=1e-12)


def test_segment_pieces_under_a_timing_map_take_the_aligned_time() -> None:
    from ripcli.recognise.alignment import aligned_times

    base = arc_like_model()
    timing = np.linspace(0.0, 1.0, 9)[1:-1] ** 1.5
    segments = tuple(SegmentModel(s.start_rip, s.end_rip, s.kind, s.duration_mean, s.duration_std, s.mixture,
                                  timing=timing) for s in base.segments)
    model = BehaviourModel(name="t", n_dims=3, fiducials=base.fiducials, rips=base.rips, segments=segments)
    u = np.arange(11) / 10.0
    x = 0.04 * u**2                                           # slow, then fast along x
    y = 0.02 * np.sin(np.pi * np.clip((u - 0.2) / 0.4, 0.0, 1.0)) ** 4   # a bow early in the middle piece
    demo = Demonstration(u, np.column_stack([x, y, np.zeros(11)]), rest_demo(TURNS).fiducials)
    anchors = np.array([2.0, 6.0])
    pieces = scoring.segment_pieces(model, demo, anchors)
    chord = float(np.linalg.norm(demo.positions[6] - demo.positions[2]))
    for segment, (rows, _) in zip(segments, pieces, strict=True):
        length = chord if segment.kind == FULL else None
        np.testing.assert_allclose(rows[:, 0], aligned_times(segment, rows[:, 1:], length), atol=1e-12)
    plain = scoring.segment_pieces(base, demo, anchors)
    assert not np.allclose(plain[1][0][:, 0], pieces[1][0][:, 0])
    assert not np.allclose(aligned_times(segments[1], pieces[1][0][:, 1:], None), pieces[1][0][:, 0])


def arc_like_model() -> BehaviourModel:
    """RIPs at samples 2 and 6 of rest_demo; a FULL middle whose mixture runs along x in 0.4 s, bowing in y;
    TRANSLATE head and tail."""
    s = np.linspace(0, 1, 60)
    middle = np.column_stack([s * 0.4, s, 0.3 * np.sin(np.pi * s), np.zeros_like(s)])
    ends = np.column_stack([s * 0.4, s * 0.04, np.zeros_like(s), np.zeros_like(s)])

    def mixture(samples: np.ndarray) -> GaussianMixture:
        parts = np.array_split(samples, 4)
        return GaussianMixture(np.full(4, 0.25), np.array([p.mean(axis=0) for p in parts]),
                               np.array([np.cov(p.T, bias=True) + np.eye(4) * 1e-4 for p in parts]))

    rips = (ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, 0.2),
            ModelRip(DISPLACEMENT, ("b",), np.zeros(3), None, 0.001, 0.6))
    return BehaviourModel(name="t", n_dims=3, fiducials=("a", "b"), rips=rips, segments=(
        SegmentModel(None, 0, TRANSLATE, 0.2, 0.05, mixture(ends)),
        SegmentModel(0, 1, FULL, 0.4, 0.05, mixture(middle)),
        SegmentModel(1, None, TRANSLATE, 0.4, 0.05, mixture(ends))))


def test_worst_window_mean_of_a_log_that_starts_late() -> None:
    times = 10.0 + np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    values = np.array([0.0, 0.0, -4.0, 0.0, 0.0])
    assert scoring.worst_window_mean(times, values, 5.0) == pytest.approx(-1.0)     # shorter: the whole mean
    assert scoring.worst_window_mean(times, values, 0.5) == pytest.approx(-1.6)


def test_two_samples_share_their_one_gap() -> None:
    np.testing.assert_array_equal(scoring.trapezoid_weights(np.array([1.0, 1.5])), [0.25, 0.25])


def test_the_tight_and_flat_bars_are_inclusive() -> None:
    loose2 = scoring.LOOSE_STD**2
    at_bar = orientation_mixture([loose2, 1.0, 1.0])                       # exactly LOOSE_STD: still held
    assert np.isfinite(scoring.tight_log_density(np.array([[1.0, 0.0, 0.0, 0.0]]), at_bar)).all()
    mixture = orientation_mixture([math.radians(2) ** 2] * 3)
    edge = np.array([[1.0, scoring.FLAT_ANGLE, 0.0, 0.0]])               # |r| exactly 120 degrees: scored
    assert np.linalg.norm(edge[0, 1:]) == scoring.FLAT_ANGLE
    assert scoring.tight_log_density(edge, mixture)[0] == pytest.approx(FLOOR)
    far_mean = orientation_mixture([math.radians(2) ** 2] * 3, [scoring.FLAT_ANGLE, 0.0, 0.0])
    assert np.isfinite(scoring.tight_log_density(np.array([[1.0, 2.0, 0.0, 0.0]]), far_mean)).all()


def test_log_piece_normalisation_keeps_the_segments_roll_reference_and_kind() -> None:
    # a chord along world y; the segment's roll refers to world +x: a point off the chord in x is on the
    # third axis (with world up it would be lateral)
    mixture = oriented_model().segments[0].mixture
    start, end, point = np.array([0.0, 0.2, 0.0]), np.array([0.0, 0.3, 0.0]), np.array([[0.01, 0.25, 0.0]])
    full = SegmentModel(0, 1, FULL, 2.0, 0.1, mixture, reference=np.array([1.0, 0.0, 0.0]))
    got = scoring.log_piece_normalisation(full, start, end).apply(point)[0]
    assert got[0] == pytest.approx(0.5) and abs(got[2]) == pytest.approx(0.01) and got[1] == pytest.approx(0.0,
                                                                                                          abs=1e-12)
    upright = np.eye(3)
    got = scoring.log_piece_normalisation(full, start, end, upright).apply(point)[0]
    assert abs(got[2]) == pytest.approx(0.01) and got[1] == pytest.approx(0.0, abs=1e-12)
    translate = SegmentModel(0, 1, TRANSLATE, 2.0, 0.1, mixture)
    np.testing.assert_allclose(scoring.log_piece_normalisation(translate, start, end).apply(point),
                               [[0.01, 0.05, 0.0]], atol=1e-12)


def test_worst_window_mean_skips_stretches_with_nothing_scored() -> None:
    times = np.arange(20) * 0.1
    values = np.full(20, 2.0)
    values[5:15] = np.nan                                     # a second with nothing held
    values[16] = 1.0
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        got = scoring.worst_window_mean(times, values, 0.5)
    assert got == pytest.approx(brute_worst_window(times, values, 0.5)) and got > 1.0
