"""The tool's orientation at RIPs and along segments (issue 30, goals 2 and 3), on pours built directly."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.entry import characterise
from ripcli.characterise.orientation import LOOSE_DEGREES, rip_orientation
from ripcli.core import rotations
from ripcli.core.demonstration import Demonstration
from ripcli.io.model_file import model_to_dict
from tests.support.pouring import TILT_DEGREES, pour, pours
from tests.support.seed import SEED

TILT = Rotation.from_rotvec([np.radians(TILT_DEGREES), 0, 0]).as_quat()


def pour_rip(model):
    """The RIP at the cup in mid-behaviour (a cup that never turns also makes one at the start)."""
    index = min((r for r, rip in enumerate(model.rips) if rip.fiducials == ("cup",)),
                key=lambda r: abs(model.rips[r].normalised_time - 0.5))
    return index, model.rips[index]


def pour_kept(kept):
    return min((k for k in kept if k.fiducials == ("cup",)), key=lambda k: abs(np.mean(k.normalised_times) - 0.5))


@pytest.mark.parametrize("offset", range(3))
def test_the_pour_rip_holds_the_tilt_in_the_cups_frame(offset):
    demos = pours(SEED + offset, 6)
    result = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED))
    _, rip = pour_rip(result.model)
    assert rip.orientation_frame == "cup"
    assert rip.orientation_spread < 5.0
    assert np.degrees(rotations.angles(rip.orientation, TILT)) < 3.0
    # the reference: the mean of the demonstrations' own tilt relative to the cup, by scipy
    kept = pour_kept(result.kept)
    relative = [(Rotation.from_quat(d.fiducials["cup"].orientations[0]).inv()
                 * Rotation.from_quat(d.orientations[i])) for d, i in zip(demos, kept.sample_indices, strict=True)]
    expected = Rotation.concatenate(relative).mean().as_quat()
    assert np.degrees(rotations.angles(rip.orientation, expected)) < 1e-6
    assert rip.orientation_spread == pytest.approx(np.degrees(np.sqrt(np.mean(
        [(Rotation.from_quat(expected).inv() * r).magnitude() ** 2 for r in relative]))), rel=1e-6)


def test_a_rip_in_a_rest_moves_to_the_turns_extreme():
    demos = pours(SEED + 7, 5)
    result = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED))
    kept = pour_kept(result.kept)
    for demo, i in zip(demos, kept.sample_indices, strict=True):
        relative = Rotation.from_quat(demo.fiducials["cup"].orientations[0]).inv() * Rotation.from_quat(
            demo.orientations)
        tilts = np.degrees(np.abs(relative.as_rotvec()[:, 0]))
        assert tilts[i] >= tilts.max() - 2.0  # at the turn's extreme, not wherever the rest began


def test_precise_in_position_loose_in_orientation():
    """A jug whose tilt at the cup is anything (uniform about the cup's vertical) keeps its RIP, with a
    spread in degrees and no mean orientation."""
    rng = np.random.default_rng(SEED)
    demos = []
    for _ in range(6):
        demo = pour(rng)
        twist = Rotation.from_rotvec([0, 0, rng.uniform(-np.pi, np.pi)])
        demos.append(Demonstration(times=demo.times, positions=demo.positions, fiducials=demo.fiducials,
                                   orientations=(Rotation.from_quat(demo.orientations) * twist).as_quat()))
    result = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED))
    _, rip = pour_rip(result.model)
    assert rip.spread < 0.003
    assert rip.orientation_spread > LOOSE_DEGREES
    assert rip.orientation is None and rip.orientation_frame is None and not rip.oriented


def test_the_world_frame_is_kept_when_the_cup_never_turns():
    rng = np.random.default_rng(SEED)
    scene = (np.array([0.35, 0.05, 0.0]), Rotation.from_rotvec([0, 0, 0.4]).as_quat())
    demos = [pour(rng, scene=scene) for _ in range(5)]
    kept = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED)).kept
    at_cup = pour_kept(kept)
    found = rip_orientation(demos, at_cup.sample_indices, at_cup.fiducials)
    assert found.frame is None  # the same spread in both frames: the world's (the tie rule)
    expected = (Rotation.from_quat(scene[1]) * Rotation.from_quat(TILT)).as_quat()
    assert np.degrees(rotations.angles(found.mean, expected)) < 3.0


def test_segments_model_orientation_in_the_tangent_space():
    demos = pours(SEED + 3, 6)
    model = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED)).model
    assert model.oriented
    for segment in model.segments:
        assert segment.orientation.mixture.n_features == 1 + 3
        assert np.isclose(np.linalg.norm(segment.orientation.base), 1.0)
    assert model.segments[0].orientation.frame == "cup"  # carried to the cup: held relative to it
    # n_doubles counts the orientation numbers as the model file stores them: each RIP's spread and mean
    # rotation, each segment's base rotation and per component r's mean, cross covariance and covariance
    document = model_to_dict(model)
    stored = sum(count_numbers(rip.get(key)) for rip in document["rips"] for key in ("orientation_spread",
                                                                                    "orientation"))
    stored += sum(count_numbers(segment["orientation"]) - ("weights" in segment["orientation"]["mixture"])
                  - 1 for segment in document["segments"])  # K - 1 free weights; n_components is no double
    position_part = replace(model, rips=tuple(replace(rip, orientation=None, orientation_spread=None,
                                                      orientation_frame=None) for rip in model.rips),
                            segments=tuple(replace(segment, orientation=None) for segment in model.segments))
    assert model.n_doubles - position_part.n_doubles == stored


def count_numbers(value) -> int:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return 1
    if isinstance(value, dict):
        return sum(count_numbers(v) for v in value.values())
    if isinstance(value, list):
        return sum(count_numbers(v) for v in value)
    return 0


def test_position_only_demonstrations_make_a_position_only_model():
    demos = [Demonstration(times=d.times, positions=d.positions, fiducials=d.fiducials) for d in pours(SEED, 4)]
    result = characterise(demos, CharacteriseConfig(calibrate=False), rng=np.random.default_rng(SEED))
    assert result.orientations == ()
    assert not result.model.oriented
    assert all(rip.orientation_spread is None for rip in result.model.rips)
