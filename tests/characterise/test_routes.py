"""Routes (issue 27, goal 1): every route the demonstrations took round an undeclared post keeps a mode
of p(x | T), for every default selection setting; the route split never happens on one route."""

from __future__ import annotations

import numpy as np
import pytest

from tests.support.detours import characterised, climb, demonstration_set, route_labels, separated_time


def detour_segment(result, labels):
    """The segment where the routes' pieces lie farthest apart (found from the data, not the model)."""
    from ripcli.characterise import resample_piece

    def spread(segment):
        rows = np.stack([resample_piece(p, 50)[:, 2:] for p in segment.pieces])  # across the chord
        return max(np.abs(rows[i] - rows[k]).max() for i in range(len(rows)) for k in range(len(rows))
                   if labels[i] != labels[k])
    return max(range(len(result.segments)), key=lambda s: spread(result.segments[s]))


def assert_mode_per_route(scenario: str, variant: str, n: int, seed: int, selection: str) -> None:
    demos = demonstration_set(scenario, variant, n, seed)
    labels = route_labels(demos, scenario)
    result = characterised(scenario, variant, n, seed, selection)
    index = detour_segment(result, labels)
    t, positions = separated_time(result.segments[index], labels)
    mixture = result.model.segments[index].mixture  # recognition's full mixture: every route in it
    routes = sorted(set(labels))
    lateral = [pieces[:, 1:] for pieces in positions]  # across the chord: timing moves pieces along it
    for r, mine in zip(routes, lateral, strict=True):
        mode = climb(mixture, t, positions[r].mean(axis=0))[1:]
        near = [np.linalg.norm(pieces - mode, axis=1).min() for pieces in lateral]
        others = min(np.linalg.norm(mine[:, None] - pieces[None], axis=2).min()
                     for q, pieces in enumerate(lateral) if q != r)
        assert int(np.argmin(near)) == r, (f"{scenario} {variant} seed {seed} {selection}: the mode climbed "
                                           f"from route {r} lies nearer route {int(np.argmin(near))} ({near})")
        assert near[r] < others, (f"{scenario} {variant} seed {seed} {selection}: route {r}'s mode is "
                                  f"{near[r]:.3g} from its demonstrations, the routes {others:.3g} apart")


@pytest.mark.parametrize(("scenario", "variant", "n", "seed", "selection"), [  # each merged a route before
    ("detour-2", "balanced", 8, 2, "loo"),
    ("detour-3", "unbalanced-last", 8, 1, "loo"),
    ("detour-3", "unbalanced-last", 8, 2, "bic"),
    ("reach-3", "unbalanced", 8, 7, "loo"),
])
def test_every_route_keeps_a_mode(scenario: str, variant: str, n: int, seed: int, selection: str) -> None:
    assert_mode_per_route(scenario, variant, n, seed, selection)


# Known: with 3 demonstrations a route and +-25 % timing, a route's conditional density at one T mixes
# demonstrations at different phases and its mode at the time of widest separation moves towards the
# routes' middle (timing, issue 27 goal 2): here wide-left's, towards left (70 mm apart).
# Measured: the mode lies 0.4-3.7 mm from wide-left's own curves, at 0.33 of the chord where they are at
# 0.52 at this T (docs/design.md, "Routes: the gap ratio ...").
TIMING_SHRUNK = {("reach-3", 1): "wide-left's mode is on its route one phase behind (timing, goal 2)"}


@pytest.mark.slow
@pytest.mark.parametrize("selection", ["loo", "bic"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
@pytest.mark.parametrize(("scenario", "variant", "n"), [
    ("detour-2", "balanced", 8), ("detour-2", "unbalanced", 9), ("detour-3", "unbalanced-last", 8),
    ("detour-4", "balanced", 12), ("reach-2", "unbalanced-last", 9), ("reach-3", "balanced", 9),
])
def test_every_route_keeps_a_mode_over_seeds(scenario: str, variant: str, n: int, seed: int, selection: str,
                                             request: pytest.FixtureRequest) -> None:
    if (scenario, seed) in TIMING_SHRUNK:
        request.applymarker(pytest.mark.xfail(strict=True, reason=TIMING_SHRUNK[scenario, seed]))
    assert_mode_per_route(scenario, variant, n, seed, selection)


def test_routes_are_detected_by_their_gap_and_numbered_by_count() -> None:
    from ripcli.characterise import CharacteriseConfig
    from ripcli.characterise.routes import detect_routes

    demos = demonstration_set("reach-2", "unbalanced-last", 9, 3)
    labels = route_labels(demos, "reach-2")
    result = characterised("reach-2", "unbalanced-last", 9, 3)
    found = detect_routes(result.segments[0], CharacteriseConfig())
    majority = np.bincount(labels).argmax()
    # the same partition as the ground truth, the majority numbered 0
    assert [int(f == 0) for f in found] == [int(lab == majority) for lab in labels]
    assert result.model.segments[0].routes is not None and result.model.segments[0].majority_route == 0
    assert np.isclose(result.model.segments[0].route_weights[0], np.sum(np.array(labels) == majority) / 9)


@pytest.mark.parametrize("scenario, variant, n, seed", [
    ("detour-4", "unbalanced", 10, 2),     # true cut's gap ratio 2.43: one route under the 2.5 bar
    ("detour-4", "balanced", 12, 2016),    # 2.30
    ("reach-3", "dominant", 9, 2008),      # 2.50
])
def test_routes_whose_gap_is_2_to_2_5_times_the_inside_are_found(scenario: str, variant: str, n: int,
                                                                   seed: int) -> None:
    """Development sets whose routes the 2.5 bar merged (their paths then ran between routes): every route
    is found, the same partition as the ground truth."""
    from ripcli.characterise import CharacteriseConfig
    from ripcli.characterise.routes import detect_routes

    demos = demonstration_set(scenario, variant, n, seed)
    labels = np.array(route_labels(demos, scenario))
    result = characterised(scenario, variant, n, seed)
    routed = [i for i, segment in enumerate(result.model.segments) if segment.routes is not None]
    assert len(routed) == 1  # the detour's segment, and no other
    found = detect_routes(result.segments[routed[0]], CharacteriseConfig())
    pairs = {(int(a), int(b)) for a, b in zip(labels, found, strict=True)}
    assert len(pairs) == len(set(labels)) == len(set(found.tolist()))  # a bijection: the same partition


def test_one_route_is_never_split() -> None:
    """Wrong variant `through`: one route (no detour), the same scenes' looseness; no segment splits."""
    result = characterised("detour-2", "through", 8, 5)
    assert all(segment.routes is None for segment in result.model.segments)


def test_no_routes_is_the_papers_single_mixture() -> None:
    result = characterised("detour-3", "balanced", 9, 7, routes=False)
    assert all(segment.routes is None for segment in result.model.segments)
    assert result.model.provenance["parameters"]["routes"] is False
