"""The reproduced path commits to one route round an undeclared post (issue 27, goal 1): it clears the
post as the demonstrations did (>= 0.75x their median clearance) in new scenes, takes the majority
route when the counts are unbalanced, and ``--variant literal`` and 1.4 models keep working."""

from __future__ import annotations

import numpy as np
import pytest

from ripcli import reproduce as R
from ripcli.simulate import detour
from tests.support.detours import characterised, demonstration_set, median_clearance

FRACTION = 0.75


def new_scenes(scenario: str, seed: int, n: int) -> list[tuple[dict, np.ndarray]]:
    return [detour.random_detour_scene(np.random.default_rng([seed, 5000 + k]), scenario) for k in range(n)]


def clearance(rep: R.Reproduction, post: np.ndarray) -> float:
    world = rep.spline(np.linspace(0.0, rep.times[-1], 4000))
    return float(detour.post_distances(world, post, detour.DetourGeometry().post_height if len(post) == 3
                                       else None).min())


def side(rep: R.Reproduction, fiducials: dict, post: np.ndarray) -> float:
    """The path's signed lateral offset (m, + left of the line's direction) where it passes the post."""
    return side_of(rep.spline(np.linspace(0.0, rep.times[-1], 4000)), fiducials, post)


def side_of(positions: np.ndarray, fiducials: dict, post: np.ndarray) -> float:
    """:func:`side` of any trace (a demonstration's positions)."""
    names = ("start", "target") if "target" in fiducials else ("button", "bin")
    a, b = (np.asarray(fiducials[name])[:2] for name in names)
    left = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    world = np.asarray(positions)[:, :2]
    along = (world - post[:2]) @ ((b - a) / np.linalg.norm(b - a))
    near = np.abs(along) < 0.01
    return float(np.median((world[near] - post[:2]) @ left))


def assert_clears(scenario: str, variant: str, n: int, seed: int, selection: str = "loo", scenes: int = 2,
                  method: str = "robust") -> None:
    model = characterised(scenario, variant, n, seed, selection).model
    need = FRACTION * median_clearance(demonstration_set(scenario, variant, n, seed))
    for k, (fiducials, post) in enumerate(new_scenes(scenario, seed, scenes)):
        rep = R.reproduce(model, fiducials, config=R.ReproductionConfig(variant=method))
        got = clearance(rep, post)
        assert got >= need, (f"{scenario} {variant} seed {seed} {selection} {method} scene {k}: the path passes "
                             f"{got * 1e3:.1f} mm from the post's axis, the demonstrations' 0.75x median is "
                             f"{need * 1e3:.1f} mm")


@pytest.mark.parametrize(("scenario", "variant", "n", "seed"), [  # each ran through the post before
    ("detour-3", "balanced", 9, 0), ("detour-2", "balanced", 8, 2), ("reach-3", "unbalanced", 8, 7),
])
def test_path_clears_the_undeclared_post(scenario: str, variant: str, n: int, seed: int) -> None:
    assert_clears(scenario, variant, n, seed)


@pytest.mark.slow
@pytest.mark.parametrize("selection", ["loo", "bic"])
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize(("scenario", "variant", "n"), [
    ("detour-2", "balanced", 8), ("detour-2", "unbalanced", 9), ("detour-3", "balanced", 9),
    ("detour-3", "unbalanced-last", 8), ("detour-4", "balanced", 12), ("reach-2", "unbalanced-last", 9),
    ("reach-3", "balanced", 9),
])
def test_path_clears_the_undeclared_post_over_seeds(scenario: str, variant: str, n: int, seed: int,
                                                   selection: str) -> None:
    assert_clears(scenario, variant, n, seed, selection, scenes=3)


@pytest.mark.parametrize(("scenario", "variant", "sign"), [("reach-2", "unbalanced-last", -1.0),
                                                          ("detour-2", "unbalanced", 1.0)])
def test_unbalanced_routes_take_the_majority(scenario: str, variant: str, sign: float) -> None:
    """unbalanced: twice as many demonstrations go left (+); unbalanced-last: right (-)."""
    model = characterised(scenario, variant, 9, 3).model
    for fiducials, post in new_scenes(scenario, 3, 2):
        offset = side(R.reproduce(model, fiducials), fiducials, post)
        assert sign * offset > 0.04, f"{scenario} {variant}: the path passes {offset * 1e3:.1f} mm to the side"


def test_literal_variant_commits_to_the_majority_route_too() -> None:
    """The paper's Nelder-Mead on the committed route's density (where its search leaves the straight line
    at all: on reach-3 it stays on it, a defect of the literal search, issue 27 goal 3)."""
    model = characterised("reach-2", "unbalanced-last", 9, 3).model
    need = FRACTION * median_clearance(demonstration_set("reach-2", "unbalanced-last", 9, 3))
    for fiducials, post in new_scenes("reach-2", 3, 1):
        rep = R.reproduce(model, fiducials, config=R.ReproductionConfig(variant="literal"))
        assert side(rep, fiducials, post) < -0.04 and clearance(rep, post) >= need


def test_kept_mean_never_lies_in_a_valley_between_modes() -> None:
    """in_valley: two modes above L and a mean 20x less likely than the second is in a valley; one mode,
    or a mean about as likely as the modes (a ridge), is not."""
    from ripcli.reproduce.robust import in_valley  # here: the other tests also run on ripcli before routes

    log_l = 0.0
    modes = np.array([[5.0, 4.0], [5.0, -np.inf], [5.0, 4.0], [5.0, -1.0]])
    means = np.array([0.5, 0.5, 3.5, 0.5])
    assert in_valley(modes, means, log_l).tolist() == [True, False, False, False]


def test_every_segment_says_why_its_points_are_what_they_are() -> None:
    """The reproduce summary's per-segment "choice" (issue 27 goal 3): every segment of the robust and the
    literal path counts its T by choice; a T the robust variant says is the GMR mean is the route
    mixture's regression mean there, and a T it says is the best mode is a maximum of p(x | T) (found
    again by scipy's Nelder-Mead, tests.support.detours.climb, independent of the fixed-point iteration)."""
    from ripcli.io.path_file import summary
    from ripcli.reproduce.gmr import regress
    from ripcli.reproduce.values import CHOICES
    from tests.support.detours import climb

    model = characterised("detour-2", "balanced", 8, 2).model
    fiducials, _ = new_scenes("detour-2", 2, 1)[0]
    for variant in ("robust", "literal"):
        rep = R.reproduce(model, fiducials, config=R.ReproductionConfig(variant=variant))
        entries = summary(rep, model)["segments"]
        assert len(entries) == len(model.segments) > 1
        for entry, path in zip(entries, rep.segments, strict=True):
            counts = entry["choice"]["counts"]
            assert sum(counts.values()) == len(path.grid) and set(counts) <= set(CHOICES)
            assert counts.get("pin", 0) == int(path.pinned.sum())
            assert counts.get("skipped", 0) == path.n_skipped
            assert all(name.split("-")[0] in entry["choice"]["why"] or name in ("pin", "skipped")
                       for name in counts if name != "nelder-mead")
            if variant == "literal":
                assert set(counts) <= {"pin", "nelder-mead", "rerouted", "skipped"}
    rep = R.reproduce(model, fiducials, config=R.ReproductionConfig(blend=0.0))  # no bend onto the RIPs
    checked = {"mean": 0, "mode": 0}
    for path, segment in zip(rep.segments, model.segments, strict=True):
        names = np.array(CHOICES)[path.choices]
        mixture = segment.route_mixture()
        means, _ = regress(mixture, path.grid)
        for i in np.flatnonzero(names == "mean"):
            assert np.allclose(path.normalised[i], means[i], atol=1e-9)
            checked["mean"] += 1
        for i in np.flatnonzero(np.char.startswith(names.astype(str), "mode")):
            again = climb(mixture, float(path.grid[i]), path.normalised[i])
            assert np.linalg.norm(again - path.normalised[i]) < 1e-3 * max(1.0, np.abs(path.normalised[i]).max())
            checked["mode"] += 1
    assert checked["mean"] > 0 and checked["mode"] > 0, checked


@pytest.mark.parametrize("seed", [0, 2])
def test_turned_scene_with_a_dominant_route_clears_the_post_over_it(seed: int) -> None:
    """turned-3 (detour-3 in scenes turned about the vertical), 2/2/5 demonstrations left/right/over: the
    path clears the post in new turned scenes and goes over it, the majority's route (its least
    clearance is from the post's top: it passes above it)."""
    assert_clears("turned-3", "dominant", 9, seed, scenes=2)
    model = characterised("turned-3", "dominant", 9, seed).model
    for fiducials, post in new_scenes("turned-3", seed, 2):
        rep = R.reproduce(model, fiducials)
        world = rep.spline(np.linspace(0.0, rep.times[-1], 4000))
        near = np.linalg.norm(world[:, :2] - post[:2], axis=1) < detour.DetourGeometry().post_radius
        assert near.any() and world[near, 2].min() > post[2] + detour.DetourGeometry().post_height


def test_a_dominant_route_of_five_is_taken() -> None:
    """reach-3 dominant (left / right / wide-left 2/2/5), set 1: the model keeps 3 routes and the path takes
    wide-left, the majority's (its lateral offset at the post beyond left's 70 mm). The routes' gap here is
    2.83x the largest link inside a route (55.1 vs 19.5 mm): a ratio rule of 3 found one route."""
    model = characterised("reach-3", "dominant", 9, 1).model
    assert max(segment.n_routes for segment in model.segments) == 3
    sides: dict[str, list[float]] = {}
    for demo in demonstration_set("reach-3", "dominant", 9, 1):
        truth = demo.metadata["ground_truth"]
        at = {name: track.positions[0] for name, track in demo.fiducials.items()}
        sides.setdefault(truth["route"], []).append(side_of(demo.positions, at, np.array(truth["post"])))
    wide, left = np.median(sides["wide-left"]), np.median(sides["left"])
    for fiducials, post in new_scenes("reach-3", 1, 2):
        got = side(R.reproduce(model, fiducials), fiducials, post)
        assert abs(got - wide) < abs(got - left), (got, wide, left)
