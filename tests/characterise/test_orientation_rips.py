"""RIPs precise in the tool's orientation and loose in position (issue 30, goal 2): found on the brush
(the angle to the canvas agrees, the touch point varies by +-40 mm), not on the pour or position-only
demonstrations, where such a RIP would be spurious."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.characterise.orientation import (
    LOOSE_POSITION,
    ORIENTATION_TOLERANCE,
    extract_orientation_rips,
    orientation_features,
)
from ripcli.characterise.rip_search import rip_threshold
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.simulate.brush import BrushGeometry, contact_height, synthesise_brush
from ripcli.simulate.pour import synthesise_pour
from tests.support.seed import SEED

SEEDS = (SEED, SEED + 1, SEED + 2, SEED + 3)


@pytest.fixture(scope="module")
def brushes():
    out = {}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        demos = [synthesise_brush(rng=rng, rate=100.0) for _ in range(6)]
        out[seed] = (demos, characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(0)))
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_the_brush_gives_one_rip_precise_in_orientation_and_loose_in_position(brushes, seed):
    demos, found = brushes[seed]
    (r,) = [r for r, rip in enumerate(found.model.rips) if rip.by_orientation]
    rip, kept = found.model.rips[r], found.kept[r]
    assert rip.fiducials == ("canvas",) and rip.frame == "object" and rip.orientation_frame == "canvas"
    assert rip.label == "canvas [tool orientation]"
    # loose in position: the touch point's +-40 mm (uniform: 23 mm std along x), above the position tolerance
    assert rip.spread > LOOSE_POSITION * np.sqrt(rip_threshold(demos)) and rip.spread < 0.04
    # precise in orientation, and the orientation is the brush's 45 degrees about the canvas's y (scipy)
    assert rip.orientation_spread < ORIENTATION_TOLERANCE
    lean = (Rotation.from_rotvec([0.0, np.radians(BrushGeometry().angle), 0.0]).inv()
            * Rotation.from_quat(rip.orientation)).magnitude()
    assert np.degrees(lean) < 3.0
    # the moment is the touch: every demonstration is on the canvas at its sample
    heights = [contact_height(demo.positions[[i]], {"canvas": demo.fiducials["canvas"].initial})[0]
               for demo, i in zip(demos, kept.sample_indices, strict=True)]
    assert np.max(np.abs(heights)) < 0.003, heights
    # the spreads are the demonstrations' own, recomputed here with scipy: angle RMS and position RMS
    canvas = [Rotation.from_quat(demo.fiducials["canvas"].orientations[0]) for demo in demos]
    relative = Rotation.concatenate([c.inv() * Rotation.from_quat(demo.orientations[i])
                                     for c, demo, i in zip(canvas, demos, kept.sample_indices, strict=True)])
    rms = np.degrees(np.sqrt(np.mean((relative.mean().inv() * relative).magnitude() ** 2)))
    assert rip.orientation_spread == pytest.approx(rms, rel=0.02)
    local = np.array([c.inv().apply(demo.positions[i] - demo.fiducials["canvas"].initial)
                      for c, demo, i in zip(canvas, demos, kept.sample_indices, strict=True)])
    assert rip.spread == pytest.approx(np.sqrt(np.mean(np.sum((local - local.mean(0)) ** 2, axis=1))), rel=1e-6)


def test_without_it_the_brush_model_has_the_start_only(brushes):
    demos, _ = brushes[SEEDS[0]]
    plain = characterise(demos, CharacteriseConfig(calibrate=False, orientation_rips=False),
                         rng=np.random.default_rng(0)).model
    assert [rip.label for rip in plain.rips] == ["start"]
    assert plain.provenance["parameters"]["orientation_rips"] is False


@pytest.mark.parametrize("seed", (SEED, SEED + 9, SEED + 11))  # +9: a hold overlapping the pour; +11: a turn, not held
def test_the_pour_gets_none(seed):
    """The pour's tool orientation agrees where its positions agree too (the hover and tilt over the cup:
    the position RIP's visit), so an orientation-only RIP would be spurious: any candidate is culled as
    that visit's duplicate, and the position RIPs are those of the position templates alone."""
    rng = np.random.default_rng(seed)
    demos = [synthesise_pour(rng=rng, rate=100.0) for _ in range(6)]
    found = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(0))
    assert not any(rip.by_orientation for rip in found.model.rips)
    for verdict in found.verdicts:
        if verdict.rip.orientation_spread is not None:
            assert verdict.reason.startswith("duplicate of candidate #"), verdict.reason
    plain = characterise(demos, CharacteriseConfig(calibrate=False, orientation_rips=False),
                         rng=np.random.default_rng(0))
    assert [rip.label for rip in plain.model.rips] == [rip.label for rip in found.model.rips]
    np.testing.assert_array_equal(np.array([r.sample_indices for r in plain.kept]),
                                  np.array([r.sample_indices for r in found.kept]))


def test_position_only_demonstrations_get_none(brushes):
    demos, _ = brushes[SEEDS[0]]
    plain = [Demonstration(times=d.times, positions=d.positions, fiducials=d.fiducials) for d in demos]
    assert extract_orientation_rips(plain, rip_threshold(plain)) == []


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-1, 1), min_size=8, max_size=8))
def test_the_features_distance_is_the_chordal_angle(values):
    """|f(a) - f(b)| = 2 sin(theta / 2) for the angle theta between two rotations (scipy), q and -q alike."""
    a = np.array(values[:4]) + [0, 0, 0, 1e-3]
    b = np.array(values[4:]) + [0, 0, 0, 1e-3]
    q = np.array([a / np.linalg.norm(a), -b / np.linalg.norm(b)])
    demo = Demonstration(times=np.array([0.0, 0.01]), positions=np.zeros((2, 3)),
                         fiducials={"f": FiducialTrack.fixed(np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]))},
                         orientations=q * np.sign(q[:, 3:4] + 1e-300))
    features = orientation_features(demo, "f", slice(None))
    theta = (Rotation.from_quat(q[0]).inv() * Rotation.from_quat(q[1])).magnitude()
    assert np.linalg.norm(features[0] - features[1]) == pytest.approx(2 * np.sin(theta / 2), abs=1e-9)
