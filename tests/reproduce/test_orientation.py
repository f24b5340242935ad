"""The tool's orientation along a reproduced path (issue 30, goal 3): at the pour RIP in new scenes, along
the carry, both variants; the regression against scipy / gmm.regress."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.entry import characterise
from ripcli.core import rotations
from ripcli.reproduce.behaviour import reproduce
from ripcli.reproduce.values import ReproductionConfig
from tests.support.pouring import START, TILT_DEGREES, cup_pose, pour_point, pours
from tests.support.seed import SEED


@pytest.fixture(scope="module")
def models():
    return [characterise(pours(SEED + s, 6), CharacteriseConfig(calibrate=False), rng=np.random.default_rng(s)).model
            for s in range(2)]


def pour_index(model):
    return min((r for r, rip in enumerate(model.rips) if rip.fiducials == ("cup",)),
               key=lambda r: abs(model.rips[r].normalised_time - 0.5))


@pytest.mark.parametrize("variant", ["robust", "literal"])
def test_the_pour_in_new_scenes_is_within_5_degrees_and_2_mm(models, variant):
    rng = np.random.default_rng(SEED + 100)
    for model in models:
        r = pour_index(model)
        for _ in range(6):
            cup, cup_q = cup_pose(rng)
            path = reproduce(model, {"start": START, "cup": cup}, orientations={"cup": cup_q},
                             config=ReproductionConfig(variant=variant))
            assert path.oriented and path.orientations.shape == (len(path.times), 4)
            t = path.rip_times[r]
            wanted = (Rotation.from_quat(cup_q) * Rotation.from_rotvec([np.radians(TILT_DEGREES), 0, 0])).as_quat()
            assert np.degrees(rotations.angles(path.orientation_at(np.array([t]))[0], wanted)) < 5.0
            assert np.linalg.norm(path.spline(t) - pour_point(cup, cup_q)) < 0.002
            # carried upright: half-way to the cup the jug is within 15 degrees of the cup-facing upright
            halfway = path.orientation_at(np.array([0.5 * t]))[0]
            assert np.degrees(rotations.angles(halfway, cup_q)) < 15.0
            # one hemisphere along the path, and unit quaternions
            assert np.all(np.einsum("ij,ij->i", path.orientations[1:], path.orientations[:-1]) > 0)
            np.testing.assert_allclose(np.linalg.norm(path.orientations, axis=1), 1.0, atol=1e-12)


def test_the_path_turns_with_the_cup(models):
    model = models[0]
    cup = np.array([0.35, 0.0, 0.0])
    turned = [reproduce(model, {"start": START, "cup": cup}, orientations={"cup": Rotation.from_rotvec(
        [0, 0, yaw]).as_quat()}) for yaw in (-0.5, 0.5)]
    t = [path.rip_times[pour_index(model)] for path in turned]
    a, b = (path.orientation_at(np.array([time]))[0] for path, time in zip(turned, t, strict=True))
    # the same tilt relative to each cup: a's relative to cup a equals b's relative to cup b
    relative_a = Rotation.from_rotvec([0, 0, -0.5]).inv() * Rotation.from_quat(a)
    relative_b = Rotation.from_rotvec([0, 0, 0.5]).inv() * Rotation.from_quat(b)
    assert (relative_a.inv() * relative_b).magnitude() < np.radians(1.0)
    assert np.degrees(rotations.angles(a, b)) > 45.0  # and not the same world orientation


def test_a_position_only_model_makes_a_position_only_path():
    from ripcli.core.demonstration import Demonstration

    demos = [Demonstration(times=d.times, positions=d.positions, fiducials=d.fiducials) for d in pours(SEED, 4)]
    model = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(0)).model
    cup, cup_q = cup_pose(np.random.default_rng(1))
    path = reproduce(model, {"start": START, "cup": cup}, orientations={"cup": cup_q})
    assert not path.oriented


def test_an_aligned_model_carries_the_orientation_too():
    """``--align dtw``: the (t, r) mixture is on the aligned clock, the knots map it to real time."""
    from ripcli.simulate.pour import pour_checks, random_pour_scene, synthesise_pour

    rng = np.random.default_rng(SEED + 5)
    demos = [synthesise_pour(rng=rng, rate=100.0) for _ in range(6)]
    model = characterise(demos, CharacteriseConfig(calibrate=False, align="dtw"), rng=np.random.default_rng(0)).model
    assert all(segment.timing is not None and segment.orientation is not None for segment in model.segments)
    for k in range(3):
        scene, orientations = random_pour_scene(np.random.default_rng([SEED, k]))
        path = reproduce(model, scene, orientations=orientations)
        check = pour_checks(path.spline(path.times), path.orientations, scene, orientations)
        assert check.poured and check.orientation_error < 5.0 and check.position_error < 0.002


def test_the_gmr_mean_path_carries_the_orientation_too(models):
    from ripcli.reproduce.gmr import gmr_path

    rng = np.random.default_rng(SEED + 200)
    for model in models:
        r = pour_index(model)
        for _ in range(3):
            cup, cup_q = cup_pose(rng)
            path = gmr_path(model, {"start": START, "cup": cup}, orientations={"cup": cup_q})
            assert path.oriented and path.orientations.shape == (len(path.times), 4)
            wanted = (Rotation.from_quat(cup_q) * Rotation.from_rotvec([np.radians(TILT_DEGREES), 0, 0])).as_quat()
            t = path.rip_times[r]
            assert np.degrees(rotations.angles(path.orientation_at(np.array([t]))[0], wanted)) < 5.0
            assert np.all(np.einsum("ij,ij->i", path.orientations[1:], path.orientations[:-1]) > 0)
