"""Calibration's leave-one-out refits: the downdated M-step (default), warm-started EM, and the full
split/merge refits they replace."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.characterise.segmentation import segment_samples
from ripcli.errors import RipcliWarning
from ripcli.gmm import RIDGE_SHARE, GaussianMixture, downdated_m_step, floor_eigenvalues, group_statistics, log_density
from ripcli.simulate import scenarios
from tests.support.seed import SEED

CONFIG = pipeline.CharacteriseConfig(iterations=20)


@pytest.fixture(scope="module")
def characterised() -> tuple[list, pipeline.Characterisation]:
    rng = np.random.default_rng([SEED, 61])
    demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.characterise(demos, pipeline.CharacteriseConfig(iterations=20, calibrate=False),
                                       rng=np.random.default_rng(SEED))
    return demos, result


def test_warm_refit_improves_the_full_fit_on_the_remaining_pieces(characterised) -> None:
    _, result = characterised
    for index, (segment, model_segment) in enumerate(zip(result.segments, result.model.segments, strict=True)):
        held_out = replace(segment, pieces=segment.pieces[1:])
        samples = segment_samples(held_out, CONFIG.samples_per_segment)
        start = model_segment.mixture
        refit = pipeline.warm_refit(held_out, start, CONFIG, index)
        assert refit.n_components <= start.n_components and refit.n_features == start.n_features
        # EM from the full fit only climbs on the data it is given (up to the floor's projection)
        assert log_density(samples, refit).mean() >= log_density(samples, start).mean() - 1e-6


def test_full_refits_are_characterises_own_fits(characterised) -> None:
    """loo_refit="full" is the calibration as it was: each held-out model refitted by fit_segment."""
    demos, result = characterised
    config = pipeline.CharacteriseConfig(iterations=20, loo_refit="full")
    rng = np.random.default_rng(SEED)
    seeds = rng.integers(0, 2**63 - 1, size=len(result.segments))

    def refit(segment, index):
        return pipeline.fit_segment(segment, config, np.random.default_rng(seeds[index]), index).mixture

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        expected = recognition.calibration_from_held_out(demos, result.model, result.segments, refit)
        got = pipeline.calibrate(demos, result.model, result.segments, config, np.random.default_rng(SEED),
                                 result.kept, lambda progress: None)
    np.testing.assert_array_equal(got.loo_scores, expected.loo_scores)
    np.testing.assert_array_equal(got.training_scores, expected.training_scores)


def test_warm_and_full_leave_one_out_scores_are_close(characterised) -> None:
    # BIC and full covariances: otherwise a full refit also re-chooses each component's structure (by BIC
    # on the N - 1 = 2 demonstrations left), which the warm refit keeps from the model (4.7-8 nats/sample)
    demos, _ = characterised
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.characterise(demos, pipeline.CharacteriseConfig(iterations=20, calibrate=False,
                                                                          covariance="full", selection="bic"),
                                       rng=np.random.default_rng(SEED))
    scores = {}
    for mode in pipeline.LOO_REFITS:
        config = pipeline.CharacteriseConfig(iterations=20, loo_refit=mode, covariance="full", selection="bic")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scores[mode] = pipeline.calibrate(demos, result.model, result.segments, config,
                                              np.random.default_rng(SEED), result.kept, lambda p: None)
    # held-out line drawings spread by 2-5 nats/sample; the cheap refits agree far closer than that
    for cheap in ("warm", "downdate"):
        np.testing.assert_array_equal(scores[cheap].training_scores, scores["full"].training_scores)
        assert np.max(np.abs(scores[cheap].loo_scores - scores["full"].loo_scores)) < 1.5


def test_unknown_loo_refit_is_refused() -> None:
    with pytest.raises(ValueError, match="loo_refit must be one of warm, full, downdate"):
        pipeline.CharacteriseConfig(loo_refit="cheap")


def explicit_m_step(X, resp, floor):
    """Eq. 8-11, the ridge (RIDGE_SHARE of a vector floor's spatial columns) and the floor, written out
    component by component on the rows given."""
    weights, means, covariances = [], [], []
    for k in range(resp.shape[1]):
        r = resp[:, k]
        mean = (r[:, None] * X).sum(axis=0) / r.sum()
        centred = X - mean
        weights.append(r.sum() / len(X))
        means.append(mean)
        covariances.append(sum(r[j] * np.outer(centred[j], centred[j]) for j in range(len(X))) / r.sum())
    ridge = np.diag(np.r_[0.0, RIDGE_SHARE * np.asarray(floor)[1:]]) if np.ndim(floor) else 0.0
    return np.array(weights), np.array(means), floor_eigenvalues(np.array(covariances) + ridge, floor)


@given(seed=st.integers(0, 2**32 - 1), held_out=st.integers(0, 3))
def test_downdated_m_step_is_the_m_step_on_the_remaining_rows(seed, held_out) -> None:
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(4 * 30, 3)) * [1.0, 3.0, 0.2] + rng.normal(size=3) * 5
    groups = np.repeat(np.arange(4), 30)
    covs = np.array([np.diag(rng.uniform(0.5, 2.0, 3)) + 0.1 for _ in range(3)])  # full: no zero entry
    mixture = GaussianMixture(rng.dirichlet(np.ones(3)), X[rng.choice(len(X), 3, replace=False)], covs)
    floor = np.array([0.05, 0.3, 0.02])
    got = downdated_m_step(group_statistics(X, mixture, groups), held_out, min_eigenvalue=floor)
    keep = groups != held_out
    resp = np.exp(np.log(mixture.weights) - 0.5 * np.stack([  # eq. 7 by hand, normalised per row
        np.einsum("nd,de,ne->n", X - m, np.linalg.inv(c), X - m) + np.linalg.slogdet(c)[1]
        for m, c in zip(mixture.means, mixture.covariances, strict=True)], axis=1))
    resp /= resp.sum(axis=1, keepdims=True)
    weights, means, covariances = explicit_m_step(X[keep], resp[keep], floor)
    np.testing.assert_allclose(got.weights, weights, rtol=1e-10)
    np.testing.assert_allclose(got.means, means, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(got.covariances, covariances, rtol=1e-9, atol=1e-12)


def test_a_component_left_without_responsibility_keeps_its_shape_at_weight_zero() -> None:
    X = np.array([[0.0, 0.0], [0.1, 0.2], [-0.1, 0.1], [9.0, 9.0], [9.1, 8.9], [8.9, 9.2]])
    mixture = GaussianMixture(np.array([0.5, 0.5]), np.array([[0.0, 0.1], [9.0, 9.0]]),
                              np.array([np.eye(2) * 0.01, np.eye(2) * 0.02]))
    got = downdated_m_step(group_statistics(X, mixture, [0, 0, 0, 1, 1, 1]), 1, min_eigenvalue=1e-4)
    np.testing.assert_allclose(got.weights, [1.0, 0.0], atol=1e-12)
    np.testing.assert_array_equal(got.means[1], mixture.means[1])
    np.testing.assert_array_equal(got.covariances[1], mixture.covariances[1])
    with pytest.raises(ValueError, match="held_out` must be a group in \\[0, 2\\), got 2"):
        downdated_m_step(group_statistics(X, mixture, [0, 0, 0, 1, 1, 1]), 2, min_eigenvalue=1e-4)


def test_downdated_refit_is_the_first_step_of_the_warm_refit(characterised) -> None:
    """Same floor, same elimination, same rows: one EM step from the full fit, computed two ways."""
    _, result = characterised
    one_step = replace(CONFIG, loo_em_iterations=1)
    for index, (segment, model_segment) in enumerate(zip(result.segments, result.model.segments, strict=True)):
        statistics = pipeline.piece_statistics(segment, model_segment.mixture, CONFIG)
        for held_out in range(len(segment.pieces)):
            remaining = replace(segment, pieces=segment.pieces[:held_out] + segment.pieces[held_out + 1:])
            assert pipeline.held_out_piece(segment, remaining) == held_out
            got = pipeline.downdated_refit(segment, held_out, statistics, CONFIG, index)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                expected = pipeline.warm_refit(remaining, model_segment.mixture, one_step, index)
            assert got.n_components == expected.n_components
            np.testing.assert_allclose(got.weights, expected.weights, rtol=1e-8, atol=1e-12)
            np.testing.assert_allclose(got.means, expected.means, rtol=1e-8, atol=1e-10)
            np.testing.assert_allclose(got.covariances, expected.covariances, rtol=1e-6, atol=1e-14)


def test_downdated_m_step_keeps_a_block_diagonal_structure() -> None:
    """Entries exactly zero in the full fit (a block-diagonal component) stay zero in every refit."""
    rng = np.random.default_rng(SEED)
    X = rng.normal(size=(90, 3)) @ np.array([[1.0, 0.5, 0.2], [0.0, 1.0, 0.3], [0.0, 0.0, 1.0]])
    groups = np.repeat(np.arange(3), 30)
    block = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.4], [0.0, 0.4, 1.0]])  # time apart from space
    mixture = GaussianMixture(np.array([0.5, 0.5]), X[[0, 50]], np.array([block, np.eye(3) * 2.0 + 0.1]))
    got = downdated_m_step(group_statistics(X, mixture, groups), 0, min_eigenvalue=np.array([0.01, 0.02, 0.03]))
    mask = mixture.covariances != 0
    assert np.all(got.covariances[~mask] == 0.0) and np.all(got.covariances[1] != 0.0)
    resp = np.exp(np.log(mixture.weights) - 0.5 * np.stack([
        np.einsum("nd,de,ne->n", X - m, np.linalg.inv(c), X - m) + np.linalg.slogdet(c)[1]
        for m, c in zip(mixture.means, mixture.covariances, strict=True)], axis=1))
    resp /= resp.sum(axis=1, keepdims=True)
    _, _, full = explicit_m_step(X[30:], resp[30:], np.array([0.01, 0.02, 0.03]))
    # the time block is the scalar variance, the space block its own 2x2 maximum-likelihood estimate
    np.testing.assert_allclose(got.covariances[0][mask[0]], (full[0] * mask[0])[mask[0]], rtol=1e-9)


def test_scores_under_mixtures_are_score_demonstrations(characterised) -> None:
    """Training and leave-one-out scores share the matching; each is score_demonstration's, bit for bit."""
    demos, result = characterised
    model = result.model
    full = [segment.mixture for segment in model.segments]
    other = [pipeline.warm_refit(replace(segment, pieces=segment.pieces[1:]), mixture, CONFIG, index)
             for index, (segment, mixture) in enumerate(zip(result.segments, full, strict=True))]
    swapped = replace(model, segments=tuple(replace(s, mixture=m) for s, m in zip(model.segments, other,
                                                                                   strict=True)))
    for demo in demos + [scenarios.synthesise(rng=np.random.default_rng(SEED), variant="skip-dip", rate=100.0)]:
        got = recognition.scores_under_mixtures(model, demo, (full, other))
        assert got[0] == recognition.score_demonstration(model, demo).log_likelihood
        assert got[1] == recognition.score_demonstration(swapped, demo).log_likelihood
        assert got[0] != got[1]


def test_a_segment_too_short_to_refit_warns_and_keeps_the_full_mixture(characterised) -> None:
    demos, result = characterised
    config = pipeline.CharacteriseConfig(iterations=20, samples_per_segment=3)  # 2 x 3 rows remain: < 8
    with pytest.warns(RipcliWarning, match=r"segment 0 \(.*\) is too short to refit: 6 samples.*full model's"):
        calibration = pipeline.calibrate(demos[:3], result.model, result.segments, config,
                                         np.random.default_rng(SEED), result.kept, lambda p: None)
    # every segment scored under the full model's mixture: leave-one-out equals training
    np.testing.assert_array_equal(calibration.loo_scores, calibration.training_scores)
