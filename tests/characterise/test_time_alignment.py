"""--align dtw on loops whose timing varies (ripcli.simulate.loops): the aligned model keeps the loop's arc
where the unaligned one cuts it, and ranks a slow correct log above every wrong shape."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.recognise import score_demonstration
from ripcli.reproduce import reproduce
from ripcli.simulate.loops import LOOP_SCENARIOS, loop_measures, random_loop_scene, synthesise_loop


def _case(scenario: str, seed: int) -> dict[str, tuple[float, float, float, float]]:
    rng = np.random.default_rng(seed)
    demos = [synthesise_loop(scenario, rng=rng) for _ in range(6)]
    posts = [demo.fiducials["post"].positions[0] for demo in demos]
    radius = float(np.median([loop_measures(d.positions, p)[0] for d, p in zip(demos, posts, strict=True)]))
    arc = float(np.median([loop_measures(d.positions, p, radius)[1] for d, p in zip(demos, posts, strict=True)]))
    test_rng = np.random.default_rng(2000 + seed)
    slow = synthesise_loop(scenario, rng=test_rng, variant="slow")
    wrong = [synthesise_loop(scenario, rng=test_rng, variant=v) for v in ("shrunk", "partial", "square")]
    scene = random_loop_scene(np.random.default_rng(1000 + seed), LOOP_SCENARIOS[scenario][0])
    out = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for align in ("none", "dtw"):
            model = characterise(demos, CharacteriseConfig(align=align, calibrate=False),
                                 rng=np.random.default_rng(seed)).model
            assert all((segment.timing is not None) == (align == "dtw") for segment in model.segments)
            rep = reproduce(model, scene)
            r, swept = loop_measures(rep.spline(np.linspace(0.0, rep.times[-1], 4000)), scene["post"], radius)
            best_wrong = max(score_demonstration(model, d).log_likelihood for d in wrong)
            out[align] = (r / radius, swept / arc, score_demonstration(model, slow).log_likelihood, best_wrong)
    return out


def _check(out: dict[str, tuple[float, float, float, float]]) -> None:
    ratio, arc, slow, wrong = out["dtw"]
    assert arc >= 0.93                     # the full arc (the unaligned model: 0.63-0.85 of it)
    assert arc > out["none"][1]
    assert slow > wrong                    # a slow correct log above every wrong shape
    assert ratio >= 0.8


@pytest.mark.parametrize("scenario", ["loop-2d-30"])
def test_aligned_loop_keeps_its_arc_and_ranks_slow_above_wrong(scenario: str) -> None:
    _check(_case(scenario, 0))


@pytest.mark.slow
@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("scenario", ["loop-2d-15", "loop-2d-30", "loop-3d-30"])
def test_aligned_loops_over_seeds(scenario: str, seed: int) -> None:
    _check(_case(scenario, seed))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="goal 2's radius >= 0.97x is not met: the mixture's components are "
                                       "linear in time, so a loop is reproduced as their chords (0.85-0.92x)")
def test_aligned_loop_radius_goal() -> None:
    assert _case("loop-2d-30", 0)["dtw"][0] >= 0.97
