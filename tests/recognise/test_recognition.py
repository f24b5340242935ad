"""Recognition: the RIP-matching DP against brute force, scores against closed forms, and the
line-drawing scenario: held-out demonstrations recognised, wrong behaviours rejected for the right reason."""

from __future__ import annotations

import itertools
import subprocess
import sys
import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import stats
from scipy.stats import multivariate_normal

from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.characterise.segmentation import segment_demonstrations
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.core.normalisation import FULL, TRANSLATE
from ripcli.errors import DataError
from ripcli.gmm import GaussianMixture, log_density
from ripcli.model import DISPLACEMENT, PAIR, BehaviourModel, Calibration, ModelRip, SegmentModel
from ripcli.recognise import batch
from ripcli.simulate import scenarios
from tests.support.seed import SEED

# ------------------------------------------------------------------------------------ the dynamic programme


def brute_force(costs: np.ndarray) -> float:
    n_rips, n = costs.shape
    return min(costs[np.arange(n_rips), list(combo)].sum()
               for combo in itertools.combinations(range(n), n_rips))


@given(st.integers(1, 4).flatmap(lambda r: st.integers(r, 8).flatmap(
    lambda n: arrays(np.float64, (r, n), elements=st.floats(-10, 10, allow_nan=False)))))
def test_ordered_assignment_matches_brute_force(costs: np.ndarray) -> None:
    indices, total = recognition.ordered_assignment(costs)
    assert np.all(np.diff(indices) > 0)
    assert indices[0] >= 0 and indices[-1] < costs.shape[1]
    assert total == pytest.approx(costs[np.arange(len(costs)), indices].sum())
    assert total == pytest.approx(brute_force(costs), abs=1e-9)


def test_ordered_assignment_is_not_greedy() -> None:
    # Greedy would take RIP 0 at its best sample (3) and leave RIP 1 nothing good after it.
    costs = np.array([[5.0, 4.0, 4.0, 0.0, 9.0],
                      [9.0, 9.0, 0.0, 9.0, 9.0 + 1e-3]])
    indices, total = recognition.ordered_assignment(costs)
    assert indices.tolist() == [1, 2] and total == 4.0


def test_ordered_assignment_needs_enough_samples() -> None:
    with pytest.raises(ValueError, match="3 RIPs at strictly increasing indices among 2 samples"):
        recognition.ordered_assignment(np.zeros((3, 2)))
    indices, total = recognition.ordered_assignment(np.zeros((0, 4)))
    assert indices.shape == (0,) and total == 0.0


# ---------------------------------------------------------------------------------------- hand-made models


def gaussian(mean: list[float], variances: list[float]) -> GaussianMixture:
    return GaussianMixture(weights=np.ones(1), means=np.array([mean]), covariances=np.diag(variances)[None])


def straight_demo(n: int = 41, fiducials: dict | None = None) -> Demonstration:
    """2-D: along x from (-0.1, 0) to (0.1, 0) in 2 s, uniformly sampled."""
    times = np.linspace(0.0, 2.0, n)
    positions = np.column_stack([np.linspace(-0.1, 0.1, n), np.zeros(n)])
    tracks = fiducials or {"a": FiducialTrack.fixed([0.0, 0.001])}
    return Demonstration(times=times, positions=positions, fiducials=tracks)


def one_rip_model(spread: float = 0.004) -> BehaviourModel:
    rip = ModelRip(kind=DISPLACEMENT, fiducials=("a",), offset=np.zeros(2), K=None, spread=spread,
                   normalised_time=0.5, time_spread=0.05)
    before = SegmentModel(start_rip=None, end_rip=0, kind=TRANSLATE, duration_mean=1.0, duration_std=0.1,
                          mixture=gaussian([0.5, -0.05, 0.0], [0.1, 0.002, 1e-4]))
    after = SegmentModel(start_rip=0, end_rip=None, kind=TRANSLATE, duration_mean=1.0, duration_std=0.1,
                         mixture=gaussian([0.5, 0.05, 0.0], [0.1, 0.002, 1e-4]))
    return BehaviourModel(name="one", n_dims=2, fiducials=("a",), rips=(rip,), segments=(before, after))


def test_score_matches_closed_form() -> None:
    model, demo = one_rip_model(), straight_demo()
    score = recognition.score_demonstration(model, demo)
    k = 20  # the sample at x = 0, nearest the RIP at (0, 0.001)
    assert [m.sample for m in score.rip_matches] == [k]
    match = score.rip_matches[0]
    assert match.distance == pytest.approx(0.001)
    # no calibration: the RIP's 4 mm spread counts as measured by 2 demonstrations, its tolerance the
    # 99 % chi-square bound sqrt(d (N + 1) / chi2_0.01(d (N - 1))) spreads (matching.rip_tolerance)
    tolerance = 0.004 * np.sqrt(2 * 3 / stats.chi2.ppf(0.01, 2))
    assert match.spreads == pytest.approx(0.001 / tolerance)
    assert match.log_likelihood == pytest.approx(
        multivariate_normal.logpdf(demo.positions[k], [0.0, 0.001], tolerance**2 / 2 * np.eye(2)))
    # TRANSLATE pieces: the first anchored at its end (no start RIP), the second at its start.
    anchor = demo.positions[k]
    pieces = [(slice(0, k + 1), model.segments[0]), (slice(k, None), model.segments[1])]
    sums, weights_total, means = 0.0, 0.0, []
    for span, segment in pieces:
        t = demo.times[span] - demo.times[span][0]
        rows = np.column_stack([t, demo.positions[span] - anchor])
        s, st = recognition.OBSERVATION_STD, recognition.OBSERVATION_TIME_STD
        observed = segment.mixture.covariances[0] + np.diag([st**2, s**2, s**2])
        values = np.maximum(multivariate_normal.logpdf(rows, segment.mixture.means[0], observed),
                            recognition.LOG_DENSITY_FLOOR)
        weights = np.full(len(t), t[1]); weights[[0, -1]] /= 2  # noqa: E702 - trapezoid rule
        means.append(weights @ values / weights.sum())
        sums, weights_total = sums + weights @ values, weights_total + weights.sum()
    np.testing.assert_allclose(score.segment_scores, means)
    assert score.sample_log_likelihood == pytest.approx(sums / weights_total)
    assert score.log_likelihood == pytest.approx(sums / weights_total + match.log_likelihood)
    np.testing.assert_allclose(score.segment_durations, [1.0, 1.0])
    assert score.n_samples == 41


def test_observed_mixture_adds_measurement_noise_in_normalised_units() -> None:
    mixture = gaussian([0.5, 0.5, 0.0, 0.0], [0.1, 0.01, 1e-10, 1e-6])
    full = recognition.observed_mixture(mixture, FULL, 0.05)
    s, st = recognition.OBSERVATION_STD, recognition.OBSERVATION_TIME_STD
    np.testing.assert_allclose(np.diag(full.covariances[0]),
                               [0.1 + st**2, 0.01 + (s / 0.05) ** 2, 1e-10 + s**2, 1e-6 + s**2])
    translate = recognition.observed_mixture(mixture, TRANSLATE, 1.0)
    np.testing.assert_allclose(np.diag(translate.covariances[0])[1:],
                               [0.01 + s**2, 1e-10 + s**2, 1e-6 + s**2])
    np.testing.assert_array_equal(full.means, mixture.means)


def test_anchors_are_refined_between_samples() -> None:
    # Samples every 2 cm along x; the RIP sits 1 mm off the line at x = 0.005, between samples 5 and 6.
    demo = Demonstration(times=np.arange(11) * 0.1, positions=np.column_stack([np.linspace(-0.1, 0.1, 11),
                                                                                 np.zeros(11)]),
                         fiducials={"a": FiducialTrack.fixed([0.005, 0.001])})
    model = one_rip_model()
    placed = recognition.place_rips(model, demo)
    u, distances = recognition.refine_matches(demo, placed, np.array([5]))
    assert u[0] == pytest.approx(5.25) and distances[0] == pytest.approx(0.001)
    score = recognition.score_demonstration(model, demo)
    assert score.rip_matches[0].sample == 5 and score.rip_matches[0].time == pytest.approx(0.525)
    rows = recognition.segment_rows(model, demo, u)
    np.testing.assert_allclose(rows[0][-1], [0.525, 0.0, 0.0], atol=1e-12)  # the piece ends at the anchor
    np.testing.assert_allclose(rows[1][:2, 0], [0.0, 0.075])


def test_rip_log_density_is_isotropic_gaussian_with_spread_as_rms_distance() -> None:
    x, centre = np.array([0.01, -0.02, 0.005]), np.array([0.0, 0.0, 0.01])
    expected = multivariate_normal.logpdf(x, centre, 0.003**2 / 3 * np.eye(3))
    assert recognition.rip_log_density(np.linalg.norm(x - centre), 0.003, 3) == pytest.approx(expected)


def test_pieces_are_normalised_exactly_as_characterise_does(rng: np.random.Generator) -> None:
    demos = [Demonstration(times=np.arange(60) * 0.05,
                           positions=np.cumsum(rng.normal(0.0, 0.004, size=(60, 3)), axis=0),
                           fiducials={"a": FiducialTrack.fixed(np.zeros(3))}) for _ in range(2)]
    rip_indices = np.array([[10, 12], [40, 35]])
    segments = segment_demonstrations(demos, rip_indices)
    assert [s.kind for s in segments] == [TRANSLATE, FULL, TRANSLATE]
    rips = tuple(ModelRip(kind=DISPLACEMENT, fiducials=("a",), offset=np.zeros(3), K=None, spread=0.01,
                          normalised_time=0.5) for _ in range(2))
    model = BehaviourModel(name="m", n_dims=3, fiducials=("a",), rips=rips, segments=tuple(
        SegmentModel(s.start_rip, s.end_rip, s.kind, 1.0, 0.1, gaussian([0, 0, 0, 0], [1, 1, 1, 1]))
        for s in segments))
    for k, demo in enumerate(demos):
        rows = recognition.segment_rows(model, demo, rip_indices[:, k])
        for segment, piece_rows in zip(segments, rows, strict=True):
            piece = segment.pieces[k]
            expected = np.column_stack([piece.times, piece.positions])
            np.testing.assert_allclose(piece_rows, expected, atol=1e-12)


def test_place_rips_follows_moving_fiducials() -> None:
    # Fiducial "b" jumps at t = 0.95 s; both RIP kinds must follow it from that sample on.
    tracks = {"a": FiducialTrack.fixed([0.0, 0.0]),
              "b": FiducialTrack(times=np.array([0.0, 0.95]), positions=np.array([[0.1, 0.0], [0.1, 0.05]]))}
    demo = straight_demo(fiducials=tracks)
    displacement = ModelRip(kind=DISPLACEMENT, fiducials=("b",), offset=np.array([0.0, 0.01]), K=None,
                            spread=0.002, normalised_time=0.3)
    pair = ModelRip(kind=PAIR, fiducials=("b", "a"), offset=np.array([0.0, 0.02]), K=-0.5, spread=0.002,
                    normalised_time=0.6)
    model = BehaviourModel(name="m", n_dims=2, fiducials=("a", "b"), rips=(displacement, pair), segments=(
        SegmentModel(0, 1, FULL, 1.0, 0.1, gaussian([0, 0, 0], [1, 1, 1])),))
    placed = recognition.place_rips(model, demo)
    assert placed.shape == (2, demo.n_samples, 2)
    for i, t in enumerate(demo.times):
        scene = {name: track.at(np.array([t]))[0] for name, track in tracks.items()}
        np.testing.assert_allclose(placed[0, i], displacement.locate(scene))
        np.testing.assert_allclose(placed[1, i], pair.locate(scene))
    assert not np.allclose(placed[:, 0], placed[:, -1])


def test_log_with_other_dimensions_or_missing_fiducial_is_refused() -> None:
    model = one_rip_model()
    three_d = Demonstration(times=np.arange(5.0), positions=np.zeros((5, 3)),
                            fiducials={"a": FiducialTrack.fixed(np.zeros(3))})
    with pytest.raises(DataError, match=r"log is 3-D but model 'one' is 2-D"):
        recognition.score_demonstration(model, three_d)
    lacking = straight_demo(fiducials={"paper": FiducialTrack.fixed([0.0, 0.0])})
    with pytest.raises(DataError, match=r"lacks fiducial\(s\) a that model 'one' needs; found paper"):
        recognition.score_demonstration(model, lacking)


# ---------------------------------------------------------------------------------- thresholds, decisions


def test_default_threshold_rule() -> None:
    # the one-sided 99 % lower prediction bound: mean - t_{N-1}(0.99) s sqrt(1 + 1/N), t from scipy
    narrow = Calibration(training_scores=np.array([9.0, 9.0, 9.0]), loo_scores=np.array([1.0, 2.0, 3.0]))
    assert recognition.threshold_scale(narrow) == recognition.SCALE_FLOOR  # std 1 is below the floor
    t2 = stats.t.ppf(0.99, 2)  # 6.9646
    assert recognition.default_threshold(narrow) == pytest.approx(2.0 - t2 * 2.0 * np.sqrt(4 / 3), rel=1e-10)
    wide = Calibration(training_scores=np.zeros(6), loo_scores=np.array([0.0, 10.0, 20.0, 5.0, 15.0, 10.0]))
    spread = np.std(wide.loo_scores, ddof=1)
    assert recognition.default_threshold(wide) == pytest.approx(10.0 - stats.t.ppf(0.99, 5) * spread * np.sqrt(7 / 6),
                                                                rel=1e-10)


def test_fewer_demonstrations_give_a_wider_threshold() -> None:
    # same mean and spread: 3 scores bound the next one far more loosely than 12
    alike = [Calibration(training_scores=np.zeros(n), loo_scores=np.full(n, 10.0)) for n in (2, 3, 4, 6, 12, 50)]
    margins = [10.0 - recognition.default_threshold(calibration) for calibration in alike]
    assert margins == sorted(margins, reverse=True)
    assert margins[1] > 2.5 * margins[4]
    assert 2.0 * 2.3263 < margins[-1] < 1.05 * 2.0 * 2.3263  # towards the normal's z_0.99 spreads


@pytest.mark.parametrize("n", [3, 6])
def test_default_threshold_misses_one_in_a_hundred_new_normal_scores(n: int) -> None:
    # coverage by simulation, independent of the formula: N LOO scores and one new score from the same
    # normal (spread far above the floor, which would only lower the threshold); the new one falls
    # below the threshold 1 % of the time
    rng = np.random.default_rng(n)
    draws = rng.normal(30.0, 1000.0, size=(20000, n + 1))
    below = [draws[i, n] < recognition.default_threshold(
        Calibration(training_scores=draws[i, :n], loo_scores=draws[i, :n])) for i in range(len(draws))]
    assert np.mean(below) == pytest.approx(0.01, abs=0.0035)


@pytest.mark.parametrize("dof", [1, 2, 3, 4, 5, 7, 10, 11, 30, 101])
def test_student_t_quantile_matches_scipy(dof: int) -> None:
    for probability in (0.5, 0.75, 0.9, 0.99, 0.995, 0.9999):
        assert recognition.student_t_quantile(probability, dof) == pytest.approx(stats.t.ppf(probability, dof),
                                                                                 rel=1e-9, abs=1e-12)
    with pytest.raises(ValueError, match="integer dof >= 1"):
        recognition.student_t_quantile(0.99, 0)
    with pytest.raises(ValueError, match="0.5 <= probability < 1"):
        recognition.student_t_quantile(1.0, dof)


def fake_score(log_likelihood: float) -> recognition.Score:
    return recognition.Score(log_likelihood=log_likelihood, sample_log_likelihood=log_likelihood,
                             rip_log_likelihood=0.0, segment_scores=np.zeros(1), segment_durations=np.ones(1),
                             segment_off_model=np.zeros(1), rip_matches=(), n_samples=10,
                             diagnosis=("missed RIP 1 (ink_cup) by 38 mm = 19 spreads",))


def calibrated(name: str, loo: list[float]) -> BehaviourModel:
    return replace(one_rip_model(), name=name,
                   calibration=Calibration(training_scores=np.array(loo) + 5, loo_scores=np.array(loo)))


def test_models_clearing_their_thresholds_are_ranked_by_log_likelihood() -> None:
    bound = stats.t.ppf(0.99, 2) * np.sqrt(4 / 3)            # 8.04 spreads below the mean
    high = calibrated("high", [100.0, 110.0, 120.0])      # threshold 110 - 80.4, scale 10
    low = calibrated("low", [0.0, 1.0, 2.0])              # threshold 1 - 16.1, scale 2
    strict = calibrated("strict", [300.0, 310.0, 320.0])  # threshold 229.6
    results = [recognition.evaluate(high, fake_score(75.0), index=0),
               recognition.evaluate(low, fake_score(1.0), index=1),
               recognition.evaluate(strict, fake_score(150.0), index=2)]
    assert [r.margin for r in results[:2]] == pytest.approx([bound - 3.5, bound])
    assert [r.recognised for r in results] == [True, True, False]
    decision = recognition.decide(results)
    # the larger margin (low) loses to the larger log-likelihood among the models the log clears;
    # a model it does not clear ranks after them whatever its log-likelihood
    assert decision.winner == 0 and decision.label == "high"
    assert [r.model_name for r in decision.results] == ["high", "low", "strict"]


def test_no_model_clearing_its_threshold_is_unknown_with_the_reason() -> None:
    results = [recognition.evaluate(calibrated("line", [0.0, 1.0, 2.0]), fake_score(-50.0), index=0)]
    decision = recognition.decide(results)
    assert decision.winner is None and decision.label == "unknown"
    assert "closest 'line': missed RIP 1 (ink_cup) by 38 mm" in decision.reason
    assert recognition.decide([]).label == "unknown"


def test_explicit_threshold_and_missing_calibration() -> None:
    result = recognition.evaluate(one_rip_model(), fake_score(3.0), threshold=2.0)
    assert result.recognised and result.threshold == 2.0 and result.scale == recognition.SCALE_FLOOR
    with pytest.raises(DataError, match="has no calibration to set a threshold from; pass --threshold"):
        recognition.evaluate(one_rip_model(), fake_score(3.0))


# ------------------------------------------------------------------------------ the line-drawing scenario


@pytest.fixture(scope="module")
def line_model() -> tuple[BehaviourModel, list[Demonstration], int]:
    """Characterised from 3 synthesised demonstrations (100 Hz) and calibrated; also the refit count."""
    rng = np.random.default_rng(SEED)
    demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
    config = pipeline.CharacteriseConfig(iterations=20, calibrate=False)
    calls, progress = [], []

    def refit(segment, index):
        calls.append(index)
        return pipeline.fit_segment(segment, config, np.random.default_rng([SEED, index]), index).mixture

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(SEED))
        calibration = recognition.calibration_from_held_out(demos, result.model, result.segments, refit,
                                                            callback=lambda done, total: progress.append((done, total)))
    assert progress == [(1, 3), (2, 3), (3, 3)]
    return replace(result.model, calibration=calibration), demos, len(calls)


def test_calibration_scores(line_model) -> None:
    model, demos, calls = line_model
    assert calls == len(demos) * len(model.segments)
    training = [recognition.score_demonstration(model, demo).log_likelihood for demo in demos]
    np.testing.assert_allclose(model.calibration.training_scores, training)
    # Held out of the mixtures, each demonstration scores lower than when it helped fit them.
    assert np.all(model.calibration.loo_scores < model.calibration.training_scores)


def test_characterise_finds_the_scenario_rips(line_model) -> None:
    model, _, _ = line_model
    names = {rip.fiducials for rip in model.rips}
    assert ("ink_cup",) in names and ("paper",) in names


def test_held_out_correct_demonstrations_are_recognised(line_model) -> None:
    model, _, _ = line_model
    rng = np.random.default_rng([SEED, 1])
    for _ in range(8):
        result = recognition.evaluate(model, recognition.score_demonstration(
            model, scenarios.synthesise(rng=rng, rate=100.0)))
        assert result.recognised, (result.score.log_likelihood, result.threshold, result.score.diagnosis)
        assert result.margin > 0


def wrong(model: BehaviourModel, variant: str, seed: int) -> recognition.ModelResult:
    demo = scenarios.synthesise(rng=np.random.default_rng([SEED, seed]), variant=variant, rate=100.0)
    result = recognition.evaluate(model, recognition.score_demonstration(model, demo))
    assert not result.recognised and result.margin < -5  # clearly below, not marginal
    return result


def test_skipping_the_dip_is_rejected_as_a_missed_ink_cup_rip(line_model) -> None:
    model, _, _ = line_model
    for seed in (2, 3):
        diagnosis = wrong(model, "skip-dip", seed).score.diagnosis
        assert diagnosis[0].startswith("missed RIP") and "ink_cup" in diagnosis[0]
        # a stop: no chance-alignment hint
        assert diagnosis[0].endswith("demonstrations), the trace's closest approach")
        assert not any(reason.startswith("missed") and "(paper)" in reason for reason in diagnosis)


def test_line_elsewhere_is_rejected_as_missed_paper_rips(line_model) -> None:
    model, _, _ = line_model
    for seed in (4, 5):
        diagnosis = wrong(model, "line-elsewhere", seed).score.diagnosis
        assert diagnosis[0].startswith("missed RIP") and "(paper)" in diagnosis[0]
        assert "mm = " in diagnosis[0] and "tolerances of" in diagnosis[0]
        assert not any("in transit" in reason for reason in diagnosis)  # the line's ends are stops


def test_reversed_steps_are_rejected_as_out_of_order(line_model) -> None:
    model, _, _ = line_model
    for seed in (6, 7):
        diagnosis = wrong(model, "reversed", seed).score.diagnosis
        assert diagnosis[0].startswith("steps out of order: passes RIP")
        assert any("(ink_cup)" in reason for reason in diagnosis if reason.startswith("steps out of order"))


def test_score_barely_changes_with_the_log_rate(line_model) -> None:
    model, _, _ = line_model
    for seed in (8, 9):
        # The same motion (same seed) logged at three rates: the per-sample mean stays put.
        logs = [scenarios.synthesise(rng=np.random.default_rng([SEED, seed]), rate=rate)
                for rate in (50.0, 100.0, 200.0)]
        scores = [recognition.score_demonstration(model, demo).log_likelihood for demo in logs]
        assert np.ptp(scores) < 0.75 * recognition.SCALE_FLOOR, scores


def test_recognise_log_picks_the_right_model(line_model) -> None:
    model, _, _ = line_model
    # A second behaviour: the same task with the line drawn elsewhere, modelled by shifting the paper RIPs.
    shift = np.array([*scenarios.LineDrawingGeometry().elsewhere_offset, 0.0])
    elsewhere = replace(model, name="elsewhere", rips=tuple(
        replace(rip, offset=rip.offset + shift) if rip.fiducials == ("paper",) else rip
        for rip in model.rips))
    demo = scenarios.synthesise(rng=np.random.default_rng([SEED, 10]), variant="line-elsewhere", rate=100.0)
    decision = recognition.recognise_log(demo, [model, elsewhere])
    assert decision.label == "elsewhere" and decision.winner == 1
    assert [r.model_name for r in decision.results] == ["elsewhere", model.name]
    skip = scenarios.synthesise(rng=np.random.default_rng([SEED, 11]), variant="skip-dip", rate=100.0)
    assert recognition.recognise_log(skip, [model, elsewhere]).label == "unknown"


def test_core_imports_no_click_or_rich() -> None:
    code = ("import sys, ripcli.recognise\n"
            "print(','.join(sorted(m for m in ('click', 'rich') if m in sys.modules)))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""


@pytest.mark.parametrize("kind, length", [(FULL, 0.05), (FULL, 0.3), (TRANSLATE, 1.0)])
def test_observed_log_density_is_log_density_under_the_observed_mixture(kind: str, length: float) -> None:
    rng = np.random.default_rng([SEED, 41])
    mixture = GaussianMixture(np.array([0.2, 0.5, 0.3, 0.0]), rng.normal(size=(4, 4)),
                              np.stack([np.diag(rng.uniform(1e-6, 1e-2, 4)) for _ in range(4)]))
    rows = np.vstack([rng.normal(size=(50, 4)), mixture.means + 40.0])  # near and very far (underflow)
    expected = log_density(rows, recognition.observed_mixture(mixture, kind, length))
    assert np.array_equal(recognition.observed_log_density(rows, mixture, kind, length), expected)


def stated_tolerance(model: BehaviourModel, rip: ModelRip, d: int) -> float:
    """A RIP's tolerance as matching states it, with scipy's chi-square (not matching's own quantile):
    the 99 % bound of a new point's RMS distance from N demonstrations, floored at 0.5 mm per axis."""
    n = 2 if model.calibration is None else max(len(model.calibration.training_scores), 2)
    return max(rip.spread * np.sqrt(d * (n + 1) / stats.chi2.ppf(0.01, d * (n - 1))), 0.0005 * np.sqrt(d))


def reference_score(model: BehaviourModel, demo: Demonstration) -> dict:
    """The score as the module docstring states it, written out without recognition's steps: each RIP
    placed by ``ModelRip.locate`` at the fiducials' positions at every sample time (a track holds its
    last reading), the match costs from matching's stated formula (as ``brute_force_matches``), the
    ordered assignment by dynamic programming over (RIP, sample), each anchor the closest point of the
    two half-steps beside its sample, the pieces cut there and normalised by section 2.1.3's rule
    (``ripcli.core.normalisation.piece_normalisation``, characterise's, tested on its own), and
    scipy's multivariate normal under Sigma_k + S, logsumexp over components, the floor and trapezoid
    weights. Fixed-frame, unaligned models only (the line drawing's)."""
    from scipy.special import logsumexp

    from ripcli.core.normalisation import piece_normalisation

    d, n = demo.n_dims, demo.n_samples
    assert all(model.segment_frame(segment) is None and segment.timing is None for segment in model.segments)

    def reading(track: FiducialTrack, t: float) -> np.ndarray:
        return track.positions[max(int(np.searchsorted(track.times, t, side="right")) - 1, 0)]

    placed = np.array([[rip.locate({name: reading(demo.fiducials[name], t) for name in rip.fiducials})
                        for t in demo.times] for rip in model.rips])
    spreads = [stated_tolerance(model, rip, d) for rip in model.rips]
    duration = demo.times[-1] - demo.times[0]
    cap = d / 2 * recognition.MATCH_CAP_SPREADS**2
    cost = np.empty((len(model.rips), n))
    for r, rip in enumerate(model.rips):
        spatial = d / 2 * (np.linalg.norm(demo.positions - placed[r], axis=1) / spreads[r]) ** 2
        time_spread = max(rip.time_spread, recognition.TIME_SPREAD_FLOOR)
        prior = 0.5 * (((demo.times - demo.times[0]) / duration - rip.normalised_time) / time_spread) ** 2
        cost[r] = -np.log(np.exp(-spatial) + np.exp(-cap)) + prior
    # least total over strictly increasing samples: best[r, i] = cost[r, i] + min over j < i of best[r - 1, j]
    best = np.full(cost.shape, np.inf)
    best[0] = cost[0]
    for r in range(1, len(cost)):
        for i in range(r, n):
            best[r, i] = cost[r, i] + best[r - 1, :i].min()
    matched = [int(np.argmin(best[-1]))]
    for r in range(len(cost) - 2, -1, -1):
        matched.insert(0, int(np.argmin(best[r, :matched[0]])))
    anchors, distances = [], []
    for r, i in enumerate(matched):
        target = placed[r, i]
        u, nearest = float(i), float(np.linalg.norm(demo.positions[i] - target))
        for j in (i - 1, i + 1):
            if 0 <= j < n and np.any(demo.positions[j] != demo.positions[i]):
                step = demo.positions[j] - demo.positions[i]
                f = float(np.clip((target - demo.positions[i]) @ step / (step @ step), 0.0, 0.5))
                distance = float(np.linalg.norm(demo.positions[i] + f * step - target))
                if distance < nearest:
                    u, nearest = i + f * (j - i), distance
        anchors.append(u)
        distances.append(nearest)
    rip_ll = [multivariate_normal.logpdf(np.zeros(d), np.eye(d)[0] * dist, s**2 / d * np.eye(d))
              for dist, s in zip(distances, spreads, strict=True)]

    def at(u: float) -> tuple[float, np.ndarray]:
        i = min(int(np.floor(u)), n - 2)
        return (demo.times[i] + (u - i) * (demo.times[i + 1] - demo.times[i]),
                demo.positions[i] + (u - i) * (demo.positions[i + 1] - demo.positions[i]))

    segment_scores, durations, off_model, sums, totals = [], [], [], 0.0, 0.0
    s_p, s_t = recognition.OBSERVATION_STD, recognition.OBSERVATION_TIME_STD
    for segment in model.segments:
        u0 = 0.0 if segment.start_rip is None else anchors[segment.start_rip]
        u1 = float(n - 1) if segment.end_rip is None else anchors[segment.end_rip]
        (t0, p0), (t1, p1) = at(u0), at(u1)
        inside = np.arange(int(np.floor(u0)) + 1, int(np.ceil(u1)))
        times = np.concatenate([[t0], demo.times[inside], [t1]]) if u1 > u0 else np.array([t0])
        points = np.vstack([p0, demo.positions[inside], p1]) if u1 > u0 else p0[None, :]
        norm = piece_normalisation(segment.kind, p0 if segment.start_rip is not None else None,
                                   p1 if segment.end_rip is not None else None, segment.reference)
        rows = np.column_stack([times - t0, norm.apply(points)])
        mixture = segment.mixture
        noise = [s_t**2] + [s_p**2] * d
        if norm.kind == FULL:
            noise[1] = (s_p / norm.length) ** 2
        with np.errstate(divide="ignore"):
            terms = [np.log(w) + multivariate_normal.logpdf(rows, mean, cov + np.diag(noise)).reshape(-1)
                     for w, mean, cov in zip(mixture.weights, mixture.means, mixture.covariances, strict=True)]
        raw = logsumexp(np.array(terms), axis=0)
        values = np.maximum(raw, recognition.LOG_DENSITY_FLOOR)
        t = rows[:, 0]
        weights = np.ones(1) if len(t) == 1 else np.concatenate([[0.0], np.diff(t) / 2]) + np.concatenate(
            [np.diff(t) / 2, [0.0]])
        segment_scores.append(np.sum(weights * values) / np.sum(weights))
        durations.append(t[-1])
        off_model.append(np.mean(raw <= recognition.LOG_DENSITY_FLOOR))
        sums, totals = sums + np.sum(weights * values), totals + np.sum(weights)
    return {"log_likelihood": sums / totals + np.mean(rip_ll), "rip_log_likelihood": np.mean(rip_ll),
            "segment_scores": segment_scores, "segment_durations": durations, "segment_off_model": off_model,
            "samples": matched, "distances": distances, "rip_lls": rip_ll}


def brute_force_matches(model: BehaviourModel, demo: Demonstration) -> tuple[list[int], float]:
    """The matching rule by exhaustion, independent of recognition's place_rips, match_costs and
    ordered_assignment: each RIP placed by ``ModelRip.locate`` at the log's fixed fiducials (section
    2.2.1), the cost of each (RIP, sample) written from matching's stated formula, and the least total
    over EVERY strictly increasing assignment of samples to the RIPs (all C(n, R) of them)."""
    fiducials = {name: track.positions[0] for name, track in demo.fiducials.items()}
    d, duration = demo.n_dims, demo.times[-1] - demo.times[0]
    cap = d / 2 * recognition.MATCH_CAP_SPREADS**2
    cost = np.empty((len(model.rips), demo.n_samples))
    for r, rip in enumerate(model.rips):
        spread = stated_tolerance(model, rip, d)
        time_spread = max(rip.time_spread, recognition.TIME_SPREAD_FLOOR)
        for i in range(demo.n_samples):
            spatial = d / 2 * (np.linalg.norm(demo.positions[i] - rip.locate(fiducials)) / spread) ** 2
            prior = 0.5 * (((demo.times[i] - demo.times[0]) / duration - rip.normalised_time) / time_spread) ** 2
            cost[r, i] = -np.log(np.exp(-spatial) + np.exp(-cap)) + prior
    every = np.array(list(itertools.combinations(range(demo.n_samples), len(model.rips))))
    totals = cost[np.arange(len(model.rips)), every].sum(axis=1)
    best = int(np.argmin(totals))
    return every[best].tolist(), float(totals[best])


def test_matching_equals_brute_force_over_every_ordered_assignment_on_short_logs(line_model) -> None:
    """Short logs (12-22 samples, so all C(n, 6) assignments can be tried), right and wrong drawings,
    several seeds: the fast scorer and match_rips find the assignment exhaustion finds."""
    model, _, _ = line_model
    assert all(all(len(track.times) == 1 for track in demo.fiducials.values()) for demo in line_model[1])
    checked = 0
    for seed, variant in itertools.product(range(3), ("correct", "skip-dip", "line-elsewhere", "reversed")):
        demo = scenarios.synthesise(rng=np.random.default_rng([SEED, 40, seed]), variant=variant, rate=100.0)
        step = max(1, demo.n_samples // (12 + 5 * seed))  # 12-22 samples
        short = replace(demo, times=demo.times[::step], positions=demo.positions[::step])
        expected, total = brute_force_matches(model, short)
        assert [m.sample for m in recognition.score_demonstration(model, short).rip_matches] == expected
        matched = recognition.match_rips(model, short)
        assert matched.tolist() == expected
        costs, _ = recognition.match_costs(model, short)
        assert costs[np.arange(len(expected)), expected].sum() == pytest.approx(total, rel=1e-12)
        checked += 1
    assert checked == 12


def moved_cup(demo: Demonstration) -> Demonstration:
    """The same log with the ink cup's track given twice (not fixed): RIPs placed at every sample."""
    cup = demo.fiducials["ink_cup"]
    track = FiducialTrack(times=np.array([0.0, demo.duration / 2]), positions=np.vstack([cup.positions] * 2))
    return replace(demo, fiducials={**demo.fiducials, "ink_cup": track})


def test_fast_scores_equal_the_step_by_step_reference_to_1e_12(line_model) -> None:
    # score_demonstration vectorises every step (docs/design.md, "Speed"); it must give the
    # stated formulas' numbers: same matched samples, scores within 1e-12 relative.
    model, _, _ = line_model
    rng = np.random.default_rng([SEED, 12])
    logs = [scenarios.synthesise(rng=rng, variant=variant, rate=rate)
            for variant in ("correct", "skip-dip", "line-elsewhere", "reversed") for rate in (100.0, 237.0)]
    for demo in [*logs, moved_cup(logs[0])]:
        score, expected = recognition.score_demonstration(model, demo), reference_score(model, demo)
        assert [m.sample for m in score.rip_matches] == expected["samples"]
        np.testing.assert_allclose([m.distance for m in score.rip_matches], expected["distances"], rtol=1e-12)
        np.testing.assert_allclose([m.log_likelihood for m in score.rip_matches], expected["rip_lls"], rtol=1e-12)
        for name in ("segment_scores", "segment_durations", "segment_off_model"):
            np.testing.assert_allclose(getattr(score, name), expected[name], rtol=1e-12, atol=1e-300)
        assert score.log_likelihood == pytest.approx(expected["log_likelihood"], rel=1e-12)
        assert score.rip_log_likelihood == pytest.approx(expected["rip_log_likelihood"], rel=1e-12)


# ------------------------------------------------------------------ one log under many models at once

def assert_same_score(got: recognition.Score, expected: recognition.Score) -> None:
    """score_demonstrations' score is score_demonstration's (the reference) to 1e-12."""
    assert got.log_likelihood == pytest.approx(expected.log_likelihood, rel=1e-12)
    assert got.sample_log_likelihood == pytest.approx(expected.sample_log_likelihood, rel=1e-12)
    assert got.rip_log_likelihood == pytest.approx(expected.rip_log_likelihood, rel=1e-12)
    for name in ("segment_scores", "segment_durations", "segment_off_model"):
        np.testing.assert_allclose(getattr(got, name), getattr(expected, name), rtol=1e-12, atol=1e-300)
    assert [(m.rip, m.sample) for m in got.rip_matches] == [(m.rip, m.sample) for m in expected.rip_matches]
    for name in ("time", "normalised_time", "distance", "spreads", "log_likelihood"):
        np.testing.assert_allclose([getattr(m, name) for m in got.rip_matches],
                                   [getattr(m, name) for m in expected.rip_matches], rtol=1e-12)
    assert got.n_samples == expected.n_samples and got.diagnosis == expected.diagnosis


def loosened(model: BehaviourModel, factor: float, shift: float) -> BehaviourModel:
    """Another model of the same task: RIPs looser and later, so each batch member differs."""
    rips = tuple(replace(rip, spread=rip.spread * factor, normalised_time=min(rip.normalised_time + shift, 1.0))
                 for rip in model.rips)
    return replace(model, name=f"{model.name}-{factor:g}", rips=rips)


@pytest.mark.parametrize("batch_elements", [1, 3000, batch.BATCH_ELEMENTS])
def test_many_models_at_once_score_as_each_alone(line_model, monkeypatch, batch_elements: int) -> None:
    # score_demonstrations stacks every model's RIPs, segments and components (batches of
    # BATCH_ELEMENTS RIP-samples, one model at least); each score must be score_demonstration's.
    monkeypatch.setattr(batch, "BATCH_ELEMENTS", batch_elements)
    model, _, _ = line_model
    last = model.segments[-1]  # from the last RIP to the trace's end: a model a RIP shorter ends there early
    fewer = replace(model, name="fewer", rips=model.rips[:-1],
                    segments=(*model.segments[:-2], replace(last, start_rip=last.start_rip - 1)))
    models = [model, loosened(model, 3.0, 0.1), fewer, loosened(model, 0.5, -0.2), model]
    rng = np.random.default_rng([SEED, 13])
    logs = [scenarios.synthesise(rng=rng, variant=variant, rate=rate)
            for variant in ("correct", "skip-dip", "line-elsewhere", "reversed") for rate in (100.0, 237.0)]
    for demo in [*logs, moved_cup(logs[0])]:  # a moving fiducial: every model on its own
        got = recognition.score_demonstrations(models, demo)
        assert len(got) == len(models)
        for one, score in zip(models, got, strict=True):
            assert_same_score(score, recognition.score_demonstration(one, demo))


def two_rip_model(gap: float = 0.1) -> BehaviourModel:
    """2-D: RIPs ``gap`` m apart along x around fiducial a, a FULL segment between them."""
    rips = tuple(ModelRip(kind=DISPLACEMENT, fiducials=("a",), offset=np.array([x, -0.001]), K=None, spread=0.004,
                          normalised_time=t, time_spread=0.05) for x, t in ((-gap / 2, 0.25), (gap / 2, 0.75)))
    segments = (SegmentModel(None, 0, TRANSLATE, 0.5, 0.1, gaussian([0.25, -0.05, 0.0], [0.05, 0.002, 1e-4])),
                SegmentModel(0, 1, FULL, 1.0, 0.1, gaussian([0.5, 0.5, 0.0], [0.1, 0.05, 1e-4])),
                SegmentModel(1, None, TRANSLATE, 0.5, 0.1, gaussian([0.25, 0.05, 0.0], [0.05, 0.002, 1e-4])))
    return BehaviourModel(name="two", n_dims=2, fiducials=("a",), rips=rips, segments=segments)


def test_many_2d_models_at_once_score_as_each_alone() -> None:
    # 2-D pieces (the other rotation rule) and a piece too short to rotate (shifted only)
    models = [one_rip_model(), two_rip_model(), one_rip_model(spread=0.02), two_rip_model(gap=0.003)]
    for demo in (straight_demo(), straight_demo(n=57)):
        for one, score in zip(models, recognition.score_demonstrations(models, demo), strict=True):
            assert_same_score(score, recognition.score_demonstration(one, demo))


def test_models_without_a_full_segment_score_at_once_as_each_alone() -> None:
    # no segment to rotate in the whole batch (its stacked references were an empty reshape that raised)
    for one, score in zip([one_rip_model()] * 2, recognition.score_demonstrations([one_rip_model()] * 2,
                                                                                 straight_demo()), strict=True):
        assert_same_score(score, recognition.score_demonstration(one, straight_demo()))


def test_many_models_at_once_refuse_a_log_as_the_first_failing_model() -> None:
    lacking = replace(one_rip_model(), rips=(replace(one_rip_model().rips[0], fiducials=("b",)),))
    with pytest.raises(DataError) as alone:
        recognition.score_demonstration(lacking, straight_demo())
    with pytest.raises(DataError) as batched:
        recognition.score_demonstrations([one_rip_model(), lacking], straight_demo())
    assert str(batched.value) == str(alone.value) and "lacks fiducial(s) b" in str(alone.value)
    assert recognition.score_demonstrations([], straight_demo()) == []


def test_threads_scoring_under_one_list_of_models_do_not_share_arrays(line_model) -> None:
    # a Dask worker runs several tasks at once on the same scattered models: each thread has its
    # own workspace, so the scores are each log's own
    from concurrent.futures import ThreadPoolExecutor

    model, _, _ = line_model
    models = [model, loosened(model, 3.0, 0.1), loosened(model, 0.5, -0.2)]
    rng = np.random.default_rng([SEED, 14])
    logs = [scenarios.synthesise(rng=rng, variant=variant, rate=rate)
            for variant in ("correct", "skip-dip", "reversed") for rate in (100.0, 173.0, 241.0)] * 3
    expected = [[recognition.score_demonstration(one, demo).log_likelihood for one in models] for demo in logs]
    with ThreadPoolExecutor(4) as pool:
        got = list(pool.map(lambda demo: [s.log_likelihood for s in recognition.score_demonstrations(models, demo)],
                            logs))
    assert got == expected
