"""Calibration's leave-one-out refits: warm-started EM (default) and the full split/merge refits it replaces."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from ripcli import pipeline, recognition, scenarios
from ripcli.gmm import log_density
from ripcli.segmentation import segment_samples
from tests.conftest import SEED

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
        expected = recognition.calibrate(demos, result.model, result.segments, refit)
        got = pipeline.calibrate(demos, result.model, result.segments, config, np.random.default_rng(SEED),
                                 result.kept, lambda progress: None)
    np.testing.assert_array_equal(got.loo_scores, expected.loo_scores)
    np.testing.assert_array_equal(got.training_scores, expected.training_scores)


def test_warm_and_full_leave_one_out_scores_are_close(characterised) -> None:
    demos, result = characterised
    scores = {}
    for mode in pipeline.LOO_REFITS:
        config = pipeline.CharacteriseConfig(iterations=20, loo_refit=mode)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scores[mode] = pipeline.calibrate(demos, result.model, result.segments, config,
                                              np.random.default_rng(SEED), result.kept, lambda p: None)
    np.testing.assert_array_equal(scores["warm"].training_scores, scores["full"].training_scores)
    # held-out line drawings spread by 2-5 nats/sample; the two refits agree far closer than that
    assert np.max(np.abs(scores["warm"].loo_scores - scores["full"].loo_scores)) < 1.5


def test_unknown_loo_refit_is_refused() -> None:
    with pytest.raises(ValueError, match="loo_refit must be one of warm, full"):
        pipeline.CharacteriseConfig(loo_refit="cheap")
