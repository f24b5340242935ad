"""The detour scenarios: routes by index, the post only in the metadata, determinism, bad names."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli.api.record import synthesise_set
from ripcli.errors import InputError
from ripcli.simulate import detour, scenarios


@pytest.mark.parametrize("scenario", list(detour.DETOUR_SCENARIOS))
def test_routes_follow_the_variant_and_the_post_is_no_fiducial(scenario: str) -> None:
    demos = list(synthesise_set(scenario, n=6, seed=4, variant="unbalanced", rate=100.0))
    names = [name for name, _ in detour.ROUTES[scenario]]
    taken = [d.metadata["ground_truth"]["route"] for d in demos]
    assert [names.index(t) for t in taken] == [detour.route_index("unbalanced", i, len(names)) for i in range(6)]
    assert taken.count(names[0]) > max(taken.count(n) for n in names[1:])
    for demo in demos:
        assert "post" not in demo.fiducials and demo.n_dims == (2 if scenario.startswith("reach") else 3)
        truth = demo.metadata["ground_truth"]
        clearance = detour.post_distances(demo.positions, truth["post"], truth.get("post_height")).min()
        assert 0.045 < clearance < 0.11  # round the post (radius 25 mm), never through it


def test_through_passes_the_post_and_counts_add_up() -> None:
    demo = next(synthesise_set("detour-2", n=1, seed=0, variant="through", rate=100.0))
    truth = demo.metadata["ground_truth"]
    assert truth["route"] == "through"
    assert detour.post_distances(demo.positions, truth["post"], truth["post_height"]).min() < truth["post_radius"]
    assert detour.route_counts("detour-4", "unbalanced-last", 10) == [2, 2, 2, 4]
    assert detour.route_counts("reach-3", "balanced", 9) == [3, 3, 3]


def test_same_seed_same_demonstrations() -> None:
    a = list(synthesise_set("reach-3", n=3, seed=11, variant="balanced", rate=100.0))
    b = list(synthesise_set("reach-3", n=3, seed=11, variant="balanced", rate=100.0))
    assert all(np.array_equal(x.positions, y.positions) for x, y in zip(a, b, strict=True))


def test_unknown_variant_is_named() -> None:
    with pytest.raises(InputError, match="variant 'skip-press' is unknown for reach-2"):
        scenarios.synthesise("reach-2", rng=np.random.default_rng(0), variant="skip-press")
    assert "detour-3" in scenarios.SCENARIOS


def test_dominant_gives_one_route_just_over_half() -> None:
    assert detour.route_counts("reach-3", "dominant", 9) == [2, 2, 5]
    assert detour.route_counts("detour-4", "dominant", 7) == [1, 1, 1, 4]
    assert detour.route_counts("reach-2", "dominant", 3) == [1, 2]
    demos = list(synthesise_set("turned-3", n=9, seed=2, variant="dominant", rate=100.0))
    assert [d.metadata["ground_truth"]["route"] for d in demos].count("over") == 5


def test_turned_scenes_are_detour_3_scenes_turned_about_the_vertical() -> None:
    """Same draws, then one turn: every distance between fiducials and the post is detour-3's, heights kept,
    and the turn covers the full circle over scenes."""
    angles = []
    for seed in range(24):
        plain, post = detour.random_detour_scene(np.random.default_rng(seed), "detour-3")
        turned, turned_post = detour.random_detour_scene(np.random.default_rng(seed), "turned-3")
        points = [*plain.values(), post]
        moved = [*turned.values(), turned_post]
        for i in range(len(points)):
            assert moved[i][2] == pytest.approx(points[i][2], abs=1e-12)
            for j in range(len(points)):
                assert np.linalg.norm(moved[i] - moved[j]) == pytest.approx(np.linalg.norm(points[i] - points[j]),
                                                                            abs=1e-12)
        line = turned["bin"][:2] - turned["button"][:2]
        angles.append(np.arctan2(line[1], line[0]))
    assert np.ptp(angles) > 0.8 * 2 * np.pi
