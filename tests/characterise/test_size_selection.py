"""``selection="loo-1se"``: the one-standard-error size rule through characterise (issue 27, goal 4)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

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


def _models(demos: list, selections: tuple[str, ...]) -> dict:
    models = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for selection in selections:
            config = CharacteriseConfig(calibrate=False, selection=selection)
            models[selection] = characterise(demos, config, rng=np.random.default_rng(7)).model
    return models


def test_priced_selections_are_smaller_and_lean_keeps_the_held_out_likelihood() -> None:
    """``loo-lean`` / ``loo-flat`` (every double priced 0.25 / 2 held-out nats per demonstration, majority
    vote on structures): smaller models from 9 line drawings (development set 2), lean's held-out
    likelihood within 0.3 nats/sample of the default's on 4 further drawings, flat's lower (its price)."""
    from ripcli.recognise.fast import score_demonstration

    rng = np.random.default_rng(2)
    demos = [scenarios.synthesise("line-drawing", rng=rng, rate=100.0) for _ in range(13)]
    models = _models(demos[:9], ("loo", "loo-lean", "loo-flat"))
    held = {s: float(np.mean([score_demonstration(m, d).sample_log_likelihood for d in demos[9:]]))
            for s, m in models.items()}
    assert models["loo-flat"].n_doubles < models["loo-lean"].n_doubles < models["loo"].n_doubles
    assert held["loo-lean"] >= held["loo"] - 0.3
    assert held["loo-flat"] < held["loo"]
    for selection in ("loo-lean", "loo-flat"):
        assert models[selection].provenance["parameters"]["selection"] == selection
        assert selection in SELECTIONS


def test_selection_options_leave_the_default_rule_as_it_was() -> None:
    from ripcli.characterise.segment_fit import selection_options

    assert selection_options(CharacteriseConfig()) == {"size_rule": "best", "double_cost": 0.0,
                                                        "structure_vote": "all-but-one"}
    assert selection_options(CharacteriseConfig(selection="loo-1se"))["size_rule"] == "one-se"
    assert selection_options(CharacteriseConfig(selection="loo-lean")) == {
        "size_rule": "per-double", "double_cost": 0.25, "structure_vote": "majority"}
    assert selection_options(CharacteriseConfig(selection="loo-flat"))["double_cost"] == 2.0


@pytest.mark.slow
def test_lean_routes_keep_every_route_with_fewer_components() -> None:
    """detour-2 (8 demonstrations, two routes round a post): loo-lean's routed segment keeps both routes
    (a component of each, shares 4/8) and holds fewer components than the default's (a route's
    criterion counts at most three demonstrations' rows)."""
    from ripcli.api.record import synthesise_set

    demos = list(synthesise_set("detour-2", n=8, seed=3, variant="balanced", rate=100.0))
    models = _models(demos, ("loo", "loo-lean"))
    routed = {s: [seg for seg in m.segments if seg.routes is not None] for s, m in models.items()}
    assert len(routed["loo"]) == len(routed["loo-lean"]) == 1
    lean, default = routed["loo-lean"][0], routed["loo"][0]
    assert set(lean.routes) == {0, 1}
    shares = [float(lean.mixture.weights[np.array(lean.routes) == r].sum()) for r in (0, 1)]
    np.testing.assert_allclose(shares, [0.5, 0.5], atol=1e-9)
    assert lean.mixture.n_components < default.mixture.n_components
