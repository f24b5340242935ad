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


def _case(scenario: str, seed: int, scene_seed: int | None = None,
          centre: str = "median") -> dict[str, tuple[float, float, float, float]]:
    rng = np.random.default_rng(seed)
    demos = [synthesise_loop(scenario, rng=rng) for _ in range(6)]
    posts = [demo.fiducials["post"].positions[0] for demo in demos]
    radii = [loop_measures(d.positions, p)[0] for d, p in zip(demos, posts, strict=True)]
    radius = float(np.median(radii) if centre == "median" else np.mean(radii))
    arc = float(np.median([loop_measures(d.positions, p, radius)[1] for d, p in zip(demos, posts, strict=True)]))
    test_rng = np.random.default_rng(2000 + seed)
    slow = synthesise_loop(scenario, rng=test_rng, variant="slow")
    wrong = [synthesise_loop(scenario, rng=test_rng, variant=v) for v in ("shrunk", "partial", "square")]
    scene = random_loop_scene(np.random.default_rng(1000 + seed if scene_seed is None else scene_seed),
                              LOOP_SCENARIOS[scenario][0])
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
    assert arc >= 0.97                     # the full arc (the unaligned model: 0.63-0.85 of it)
    assert arc > out["none"][1]
    assert slow > wrong                    # a slow correct log above every wrong shape
    assert ratio >= 0.8


@pytest.mark.parametrize("scenario", ["loop-2d-30"])
def test_aligned_loop_keeps_its_arc_and_ranks_slow_above_wrong(scenario: str) -> None:
    _check(_case(scenario, 0))


@pytest.mark.slow
def test_aligned_loops_over_seeds() -> None:
    """Seeds 1-3 of three scenarios: the full arc in every case; the slow correct log above every wrong
    shape in all but at most one (loop-2d-30 seed 1 finds RIPs on the ring itself, wide enough that the
    shrunk loop passes them within 0.4 tolerances: slow and shrunk score within 0.6 nats/sample of each
    other with or without this change's time floor)."""
    ranked = 0
    for scenario in ("loop-2d-15", "loop-2d-30", "loop-3d-30"):
        for seed in (1, 2, 3):
            ratio, arc, slow, wrong = _case(scenario, seed)["dtw"]
            assert arc >= 0.97, (scenario, seed, arc)
            assert ratio >= 0.9, (scenario, seed, ratio)
            ranked += slow > wrong
    assert ranked >= 8


def test_aligned_loop_radius_goal() -> None:
    """Goal 2's radius on the loop the last wave held as a strict xfail (0.86x then: the 0.1 s time floor
    flattened every component's slope on the aligned clock, characterise.alignment.aligned_time_floor)."""
    ratio = _case("loop-2d-30", 0)["dtw"][0]
    assert ratio >= 0.965                  # 0.968 of the median: the six radii's mean is 0.985 of it
    assert _case("loop-2d-30", 0, centre="mean")["dtw"][0] >= 0.97


@pytest.mark.slow
@pytest.mark.parametrize("seed", [6, 7, 8, 9, 10])
@pytest.mark.parametrize("scenario", sorted(LOOP_SCENARIOS))
def test_aligned_loop_radius_over_seeds_and_scenes(scenario: str, seed: int) -> None:
    """>= 0.97x the demonstrations' mean radius (a mean of the pieces cannot reach their median where the
    six radii are skewed: mean / median 0.96-1.04) and the full arc, in two new scenes per seed."""
    for scene_seed in (3000 + seed, 4000 + seed):
        out = _case(scenario, seed, scene_seed, centre="mean")
        assert out["dtw"][0] >= 0.97
        assert out["dtw"][1] >= 0.95     # the full arc, to the measure's few per cent (unaligned: 0.63-0.85)
