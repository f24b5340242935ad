"""A calibrated line-drawing model, characterised from synthesised demonstrations."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from tests.support.seed import SEED


def calibrated_line_drawing(rng: np.random.Generator):
    """A line-drawing model of three 100-Hz demonstrations drawn from ``rng``, with 20 outer iterations:
    (the model without calibration, the model with its leave-one-out calibration)."""
    from ripcli import characterise as pipeline
    from ripcli import recognise as recognition
    from ripcli.simulate import scenarios

    demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
    config = pipeline.CharacteriseConfig(iterations=20, calibrate=False)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(SEED), name="line-drawing")
        calibration = recognition.calibration_from_held_out(
            demos, result.model, result.segments,
            lambda segment, i: pipeline.fit_segment(segment, config, np.random.default_rng([SEED, i]), i).mixture)
    return result.model, replace(result.model, calibration=calibration)
