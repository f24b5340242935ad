"""Recognition against a RIP precise in the tool's orientation and loose in position (issue 30, goal 2):
the brush leant 30 degrees too far is rejected, the diagnosis naming the RIP and the degrees; the angle
must be held there, not swept through."""

from __future__ import annotations

import re

import numpy as np
import pytest

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.recognise import recognise_log
from ripcli.recognise.scoring import HOLD_SECONDS, held_angles, rip_orientation_tolerances
from ripcli.simulate.brush import WRONG_DEGREES, synthesise_brush
from tests.support.seed import SEED

SEEDS = (SEED, SEED + 1)


@pytest.fixture(scope="module")
def cases():
    out = {}
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        model = characterise([synthesise_brush(rng=rng, rate=100.0) for _ in range(6)], CharacteriseConfig(),
                             rng=np.random.default_rng(seed)).model
        logs = np.random.default_rng(seed + 1)
        out[seed] = model, {variant: [synthesise_brush(rng=logs, rate=100.0, variant=variant) for _ in range(4)]
                            for variant in ("correct", "wrong-angle")}
    return out


@pytest.mark.parametrize("seed", SEEDS)
def test_the_wrong_angle_is_rejected_naming_the_rip_and_the_degrees(cases, seed):
    model, logs = cases[seed]
    (r,) = [r for r, rip in enumerate(model.rips) if rip.by_orientation]
    for log in logs["wrong-angle"]:
        result = recognise_log(log, [model]).results[0]
        assert not result.recognised
        reasons = [text for text in result.score.diagnosis if text.startswith("wrong orientation")]
        assert len(reasons) == 1, result.score.diagnosis
        match = re.fullmatch(rf"wrong orientation at RIP {r} \(canvas \[tool orientation\]\) by (\d+) degrees = "
                             r"\d+ tolerances of [\d.]+ degrees \(spread [\d.]+ degrees over 6 demonstrations\)",
                             reasons[0])
        assert match is not None, reasons[0]
        # the lean is 30 degrees off through the stroke; the hold's 0.2 s may reach into the lean's last
        # degrees on the way down (one log of eight: 20)
        assert WRONG_DEGREES / 2 <= int(match[1]) <= WRONG_DEGREES + 8


@pytest.mark.parametrize("seed", SEEDS)
def test_correct_brushes_hold_the_angle_within_its_tolerance(cases, seed):
    model, logs = cases[seed]
    (r,) = [r for r, rip in enumerate(model.rips) if rip.by_orientation]
    tolerance = rip_orientation_tolerances(model)[r]
    for log in logs["correct"]:
        errors = recognise_log(log, [model]).results[0].score.rip_orientation_errors
        assert errors[r] is not None and errors[r] < 2 * tolerance, (errors, tolerance)  # both rad


def test_held_angles_is_the_largest_angle_over_the_hold_by_brute_force():
    rng = np.random.default_rng(SEED)
    times = np.arange(60) * 0.01
    angles = rng.uniform(0, 1, size=60)
    width = int(round(HOLD_SECONDS / 0.01)) + 1
    expected = [angles[i:i + width].max() for i in range(60 - width + 1)]
    np.testing.assert_array_equal(held_angles(angles, times), expected)
    short = angles[:5]
    assert held_angles(short, times[:5]).tolist() == [short.max()]


def test_an_angle_swept_through_is_not_held():
    """A log that sweeps through the RIP's orientation at 180 deg/s without stopping is 9 degrees from it
    at best over any 0.2 s (the least angle alone would be 0)."""
    from pathlib import Path

    from scipy.spatial.transform import Rotation

    from ripcli.core.demonstration import Demonstration, FiducialTrack
    from ripcli.io.model_file import load_model
    from ripcli.recognise.scoring import rip_orientation_errors

    model = load_model(Path(__file__).resolve().parents[2] / "fixtures" / "models" / "brush-1.8.json")
    (r,) = [r for r, rip in enumerate(model.rips) if rip.by_orientation]
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    fiducials = {"canvas": FiducialTrack.fixed(np.zeros(3), identity),
                 "start": FiducialTrack.fixed(np.array([0.1, 0.1, 0.1]))}
    at = model.rips[r].locate({"canvas": np.zeros(3), "start": np.array([0.1, 0.1, 0.1])}, {"canvas": identity})
    times = np.arange(101) * 0.01
    sweep = Rotation.from_quat(model.rips[r].orientation) * Rotation.from_rotvec(
        np.column_stack([0 * times, np.radians(180.0 * (times - 0.5)), 0 * times]))
    demo = Demonstration(times=times, positions=np.tile(at, (101, 1)), fiducials=fiducials,
                         orientations=sweep.as_quat())
    error = rip_orientation_errors(model, demo, [50] * len(model.rips))[r]
    assert np.degrees(error) == pytest.approx(180.0 * HOLD_SECONDS / 2, abs=0.5)
