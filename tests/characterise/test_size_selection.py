"""``selection="loo-1se"``: the one-standard-error size rule through characterise (issue 27, goal 4)."""

from __future__ import annotations

import warnings

import numpy as np

from ripcli.characterise.config import SELECTIONS, CharacteriseConfig
from ripcli.characterise.entry import characterise
from ripcli.simulate import scenarios


def test_one_se_selection_is_no_larger_than_the_default_per_segment() -> None:
    rng = np.random.default_rng(4)
    demos = [scenarios.synthesise("line-drawing", rng=rng, rate=100.0) for _ in range(12)]
    models = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for selection in ("loo", "loo-1se"):
            config = CharacteriseConfig(calibrate=False, selection=selection)
            models[selection] = characterise(demos, config, rng=np.random.default_rng(7)).model
    sizes = {s: [segment.mixture.n_components for segment in m.segments] for s, m in models.items()}
    assert len(sizes["loo"]) == len(sizes["loo-1se"])
    assert all(a <= b for a, b in zip(sizes["loo-1se"], sizes["loo"], strict=True))
    assert models["loo-1se"].n_doubles < models["loo"].n_doubles
    assert models["loo-1se"].provenance["parameters"]["selection"] == "loo-1se"
    assert "loo-1se" in SELECTIONS
