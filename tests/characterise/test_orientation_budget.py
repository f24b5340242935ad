"""--max-doubles budgets the tool's orientation too (issue 30): its doubles are set aside before the
position mixtures are sized, so an oriented model fits the budget."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.errors import DataError
from ripcli.simulate.pour import synthesise_pour
from tests.support.seed import SEED


@pytest.mark.parametrize("seed", [SEED, SEED + 1])
def test_an_oriented_model_fits_its_budget(seed):
    rng = np.random.default_rng([seed, 32])
    demos = [synthesise_pour(rng=rng, rate=100.0) for _ in range(8)]
    config = CharacteriseConfig(calibrate=False)
    free = characterise(demos, config, rng=np.random.default_rng(seed)).model
    orientation = sum(m - p for m, p in zip(free.segment_doubles, (
        dataclasses.replace(free, segments=tuple(dataclasses.replace(s, orientation=None) for s in free.segments))
        .segment_doubles), strict=True))
    assert free.oriented and orientation > 0
    for budget in (free.n_doubles - 20, free.n_doubles + 100):
        model = characterise(demos, dataclasses.replace(config, max_doubles=budget),
                             rng=np.random.default_rng(seed)).model
        assert model.oriented and model.n_doubles <= budget, (budget, model.n_doubles)
        sizes = [s.mixture.n_components for s in model.segments]
        if budget < free.n_doubles:  # the position mixtures gave way, the orientation's are the model's own
            assert sum(sizes) < sum(s.mixture.n_components for s in free.segments)
        else:
            assert model.n_doubles == free.n_doubles
    with pytest.raises(DataError, match="tool's orientation"):
        characterise(demos, dataclasses.replace(config, max_doubles=orientation), rng=np.random.default_rng(seed))
