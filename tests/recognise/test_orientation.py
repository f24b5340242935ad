"""Recognition uses the tool's orientation (issue 30, goal 5): a log that reaches every RIP's position
with the wrong orientation is not recognised, and the diagnosis names the RIP and the degrees."""

from __future__ import annotations

import re

import numpy as np
import pytest

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.core.demonstration import Demonstration
from ripcli.recognise import recognise_log
from ripcli.recognise.batch import score_demonstrations
from ripcli.recognise.fast import score_demonstration
from ripcli.recognise.scoring import rip_orientation_errors
from ripcli.simulate.pour import synthesise_pour
from tests.support.seed import SEED


def position_only(demo: Demonstration) -> Demonstration:
    return Demonstration(times=demo.times, positions=demo.positions, fiducials=demo.fiducials)


@pytest.fixture(scope="module")
def model():
    rng = np.random.default_rng(SEED)
    return characterise([synthesise_pour(rng=rng, rate=100.0) for _ in range(6)], CharacteriseConfig(),
                        rng=np.random.default_rng(SEED)).model


@pytest.fixture(scope="module")
def logs():
    rng = np.random.default_rng(SEED + 1)
    return {variant: [synthesise_pour(rng=rng, rate=100.0, variant=variant) for _ in range(4)]
            for variant in ("correct", "no-tilt", "wrong-way")}


def test_held_out_pours_are_recognised_and_the_wrong_ways_are_not(model, logs):
    for variant, group in logs.items():
        for log in group:
            result = recognise_log(log, [model]).results[0]
            assert result.recognised == (variant == "correct"), (variant, result.score.diagnosis)


@pytest.mark.parametrize(("variant", "low", "high"), [("no-tilt", 90, 110), ("wrong-way", 80, 110)])
def test_the_diagnosis_names_the_rip_and_the_degrees(model, logs, variant, low, high):
    pour = next(r for r, rip in enumerate(model.rips) if rip.orientation_frame == "cup")
    for log in logs[variant]:
        reasons = recognise_log(log, [model]).results[0].score.diagnosis
        (reason,) = [text for text in reasons if text.startswith("wrong orientation")]
        match = re.fullmatch(rf"wrong orientation at RIP {pour} \(cup \[object frame\]\) by (\d+) degrees = \d+ "
                             r"tolerances of [\d.]+ degrees \(spread [\d.]+ degrees over 6 demonstrations\)", reason)
        assert match is not None, reason
        # the closest the jug comes to the pour's tilt while it rests over the cup: upright for both
        assert low <= int(match[1]) <= high
        assert not any(text.startswith("missed") for text in reasons)  # every position was reached


def test_correct_pours_are_within_a_few_degrees_of_the_pour_rip(model, logs):
    pour = next(r for r, rip in enumerate(model.rips) if rip.orientation_frame == "cup")
    for log in logs["correct"]:
        matches = recognise_log(log, [model]).results[0].score.rip_matches
        errors = rip_orientation_errors(model, log, [m.sample for m in matches])
        assert np.degrees(errors[pour]) < 5.0


def test_the_batch_and_the_rule_agree_on_oriented_logs(model, logs):
    for log in logs["correct"][:2] + logs["no-tilt"][:2]:
        fast = score_demonstration(model, log)
        (batch,) = score_demonstrations([model], log)
        assert batch.log_likelihood == pytest.approx(fast.log_likelihood, rel=1e-12, abs=1e-9)
        assert batch.diagnosis == fast.diagnosis


def test_a_position_only_log_is_scored_on_positions_alone(model, logs):
    """Without an orientation the log cannot be held to the RIP's: the score is the position score."""
    log = logs["no-tilt"][0]
    plain = score_demonstration(model, position_only(log))
    oriented = score_demonstration(model, log)
    assert oriented.log_likelihood < plain.log_likelihood - 100
    assert not any(text.startswith("wrong orientation") for text in plain.diagnosis)
