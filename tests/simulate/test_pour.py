"""The pour scenario: the jug tilts about the cup's own axis whatever the cup's yaw; the wrong variants
reach the same positions with the wrong orientation; the demonstrator's noise and timing vary."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ripcli.api.record import synthesise_set
from ripcli.core.demonstration import Demonstration
from ripcli.errors import InputError
from ripcli.simulate import pour, scenarios

SEEDS = (0, 7, 23)


def matrices(q: np.ndarray) -> np.ndarray:
    """R (n, 3, 3) from unit quaternions (x, y, z, w) by the textbook formula (not scipy's Rotation)."""
    x, y, z, w = np.asarray(q, dtype=np.float64).reshape(-1, 4).T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def in_cup_frame(demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
    """The jug's rotation relative to the cup, R_cup^T R_jug (n, 3, 3), and its grasp point in the cup's frame."""
    cup = demo.fiducials["cup"]
    r_cup = matrices(cup.orientations[0])[0]
    return r_cup.T @ matrices(demo.orientations), (demo.positions - cup.positions[0]) @ r_cup


def tilt_about_cup_y(relative: np.ndarray) -> np.ndarray:
    """deg, the signed angle of R_y(theta) read from a relative rotation's third column."""
    return np.degrees(np.arctan2(relative[:, 0, 2], relative[:, 2, 2]))


@pytest.fixture(scope="module")
def demos() -> dict[str, list[Demonstration]]:
    return {variant: [d for seed in SEEDS for d in synthesise_set("pour", n=2, seed=seed, variant=variant,
                                                                  rate=200.0)]
            for variant in pour.POUR_SCENARIOS["pour"]}


def test_the_correct_pour_tilts_100_degrees_about_the_cups_axis_in_every_scene(demos: dict) -> None:
    yaws = []
    for demo in demos["correct"]:
        assert demo.oriented and demo.fiducials["cup"].oriented
        relative, local = in_cup_frame(demo)
        tilt = tilt_about_cup_y(relative)
        hold = np.flatnonzero(tilt > 95.0)
        assert demo.times[hold[-1]] - demo.times[hold[0]] > 0.5  # held tilted while pouring
        assert abs(np.median(tilt[hold]) - 100.0) < 4.0
        # held at the pour point (in the cup's frame, whatever the cup's yaw) while tilted
        assert np.abs(np.median(local[hold], axis=0) - pour.PourGeometry().pour_offset).max() < 0.003
        # the jug's top goes over the cup: its up axis leans towards the cup's +x
        up = relative[hold][:, :, 2]
        assert np.all(up[:, 0] > 0.9)
        m = matrices(demo.fiducials["cup"].orientations[0])[0]
        yaws.append(math.degrees(math.atan2(m[1, 0], m[0, 0])))
        check = pour.pour_checks(demo.positions, demo.orientations, {k: t.initial for k, t in demo.fiducials.items()},
                                 {"cup": demo.fiducials["cup"].orientations[0]})
        assert check.poured and check.orientation_error < 5.0 and check.position_error < 0.003
    assert np.ptp(yaws) > 90.0  # the cup turns from scene to scene


def test_the_wrong_variants_reach_the_pour_point_with_the_wrong_orientation(demos: dict) -> None:
    offset = np.array(pour.PourGeometry().pour_offset)
    for variant in ("no-tilt", "wrong-way"):
        for demo in demos[variant]:
            relative, local = in_cup_frame(demo)
            assert np.linalg.norm(local - offset, axis=1).min() < 0.002  # the same position milestone
            tilt = tilt_about_cup_y(relative)
            check = pour.pour_checks(demo.positions, demo.orientations,
                                     {k: t.initial for k, t in demo.fiducials.items()},
                                     {"cup": demo.fiducials["cup"].orientations[0]})
            assert not check.poured
            if variant == "no-tilt":
                assert np.abs(tilt).max() < 15.0
            else:
                assert tilt.min() < -95.0 and tilt.max() < 15.0 and check.orientation_error > 150.0


def test_noise_and_timing_vary_like_a_person(demos: dict) -> None:
    durations = [d.duration for d in demos["correct"]]
    assert np.std(durations) > 0.1
    start_yaws = []
    for demo in demos["correct"]:
        q = demo.orientations
        assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
        assert np.all(np.einsum("ij,ij->i", q[1:], q[:-1]) > 0)  # one hemisphere along the trace
        step = 2 * np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", q[1:], q[:-1])), 0, 1)))
        assert 0.02 < np.median(step) < 1.0  # tremor and sensor noise: small, never zero
        m = matrices(q[0])[0]
        start_yaws.append(math.degrees(math.atan2(m[1, 0], m[0, 0])))
    assert np.ptp(start_yaws) > 60.0  # the start's orientation is loose


def test_same_seed_same_demonstrations_and_a_given_scene_is_kept() -> None:
    a = next(synthesise_set("pour", n=1, seed=5, rate=100.0))
    b = next(synthesise_set("pour", n=1, seed=5, rate=100.0))
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.orientations, b.orientations)
    scene = {"start": np.array([0.1, 0.05, 0.15]), "cup": np.array([-0.05, 0.0, 0.0])}
    turned = {"cup": np.array([0.0, 0.0, math.sin(math.radians(60)), math.cos(math.radians(60))])}
    demo = scenarios.synthesise("pour", rng=np.random.default_rng(1), rate=100.0, scene=scene,
                                orientations=turned)
    assert np.array_equal(demo.fiducials["cup"].orientations[0], turned["cup"])
    target, _ = pour.pour_target(scene, turned)
    assert np.linalg.norm(demo.positions - target, axis=1).min() < 0.002


def test_unknown_variant_and_missing_cup_are_named() -> None:
    with pytest.raises(InputError, match="variant 'skip-dip' is unknown for pour"):
        scenarios.synthesise("pour", rng=np.random.default_rng(0), variant="skip-dip")
    with pytest.raises(InputError, match="scene has no fiducial 'cup'"):
        scenarios.synthesise("pour", rng=np.random.default_rng(0), scene={"start": np.zeros(3)})
