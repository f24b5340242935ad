"""A RIP's tolerance follows its own spread (issue 27, goal 6): its chi-square bound, the sensor's floor,
and logs that pass a precise RIP 1-5 tolerances off, diagnosed in mm."""

from __future__ import annotations

import re

import numpy as np
import pytest
from scipy import stats

from ripcli import recognise as recognition
from ripcli.simulate import scenarios
from tests.support.grasps import grasp_off_rip
from tests.support.line_drawing import calibrated_line_drawing

MISSED = re.compile(r"^missed RIP (\d+) \(([^)]+)\) by (\d+(?:\.\d+)?) mm = (\d+(?:\.\d)?) tolerances of "
                    r"(\d+(?:\.\d+)?) mm \(spread (\d+(?:\.\d+)?) mm over (\d+) demonstrations\)")


@pytest.mark.parametrize(("probability", "dof"), [(0.01, 1), (0.01, 2), (0.01, 6), (0.01, 33), (0.5, 4), (0.99, 3)])
def test_chi_square_quantile_matches_scipy(probability: float, dof: int) -> None:
    assert recognition.chi_square_quantile(probability, dof) == pytest.approx(stats.chi2.ppf(probability, dof),
                                                                               rel=1e-10)


@pytest.mark.parametrize(("n", "d"), [(2, 2), (3, 3), (6, 2), (12, 3)])
def test_tolerance_is_the_99_percent_upper_bound_of_a_new_demonstrations_rms_distance(n: int, d: int) -> None:
    """Simulated: N demonstrations normal about a point, per-axis std 1 mm; the RIP is their mean and its
    spread eq. 5's (mean squared distance to it). The tolerance must exceed the true RMS distance of a
    new demonstration from that mean, sqrt(d (1 + 1/N)) mm, in 99 % of the trials."""
    rng = np.random.default_rng([27, n, d])
    trials = 20_000
    points = rng.normal(0.0, 1e-3, size=(trials, n, d))
    spreads = np.sqrt(((points - points.mean(axis=1, keepdims=True)) ** 2).sum(axis=2).mean(axis=1))
    tolerances = np.array([recognition.rip_tolerance(s, n, d) for s in spreads])
    covered = np.mean(tolerances >= 1e-3 * np.sqrt(d * (1 + 1 / n)))
    assert 0.985 <= covered <= 0.995


def test_tolerance_is_floored_at_the_observation_uncertainty_not_4_mm() -> None:
    """The floor: a perfect repetition observed with 0.5 mm per axis (scoring's OBSERVATION_STD), RMS
    0.5 sqrt(d) mm; or, asked for, the stylus's 0.021 mm (0.02 mm noise, 0.02 mm encoder steps)."""
    assert recognition.rip_tolerance(0.0, 3, 3) == pytest.approx(5e-4 * np.sqrt(3))
    assert recognition.rip_tolerance(0.0, 6, 2) == pytest.approx(5e-4 * np.sqrt(2))
    assert recognition.rip_tolerance(1e-6, 12, 3, floor=2.1e-5) == pytest.approx(2.1e-5 * np.sqrt(3))
    assert recognition.rip_tolerance(0.0, 6, 2, floor=0.0) == 0.0
    assert recognition.rip_tolerance(4e-4, 3, 3) == pytest.approx(4e-4 * np.sqrt(12 / stats.chi2.ppf(0.01, 6)))
    assert recognition.rip_tolerance(4e-4, 3, 3) < 2e-3  # a RIP drawn within 0.4 mm is held to 1.5 mm, not 4


@pytest.fixture(scope="module", params=[1, 2, 3, 4])
def precise_rip(request):
    """A calibrated 3-demonstration line-drawing model (seed = param) and its most precise RIP other
    than the trace's start, with three correct logs of other seeds."""
    _, model = calibrated_line_drawing(np.random.default_rng(request.param))
    r = min((r for r, rip in enumerate(model.rips) if rip.label != "start"), key=lambda r: model.rips[r].spread)
    logs = [scenarios.synthesise(rng=np.random.default_rng([request.param, 100 + k]), rate=100.0) for k in range(3)]
    return model, r, logs


def missed_reasons(score: recognition.Score, r: int) -> list[str]:
    return [reason for reason in score.diagnosis if reason.startswith(f"missed RIP {r} ")]


def test_a_grasp_3_tolerances_off_a_precise_rip_is_diagnosed_as_missed_in_mm(precise_rip) -> None:
    model, r, logs = precise_rip
    tolerance = recognition.rip_tolerances(model)[r]
    assert model.rips[r].spread < 0.5e-3 and tolerance < 2e-3  # precise: well inside the old 4 mm floor
    for log in logs:
        scores = {k: recognition.score_demonstration(model, grasp_off_rip(log, model, r, k * tolerance))
                  for k in (1, 2, 3, 5)}
        for k in (1, 2):
            assert not missed_reasons(scores[k], r), (k, scores[k].diagnosis)
            assert recognition.evaluate(model, scores[k]).recognised
        for k in (3, 5):
            result = recognition.evaluate(model, scores[k])
            assert not result.recognised and result.missed == (r,), (k, result.margin, result.missed)
            decision = recognition.decide([result])
            assert decision.label == "unknown" and MISSED.search(decision.reason.split(": ", 1)[1]), decision.reason
            reasons = missed_reasons(scores[k], r)
            assert len(reasons) == 1, (k, scores[k].diagnosis)
            found = MISSED.match(reasons[0])
            assert found, reasons[0]
            assert int(found[1]) == r and found[2] == model.rips[r].label
            assert float(found[3]) == pytest.approx(k * tolerance * 1e3, rel=0.06)      # mm first
            assert float(found[4]) == pytest.approx(k, abs=0.15)                      # then tolerances
            assert float(found[5]) == pytest.approx(tolerance * 1e3, rel=0.06)
            assert float(found[6]) == pytest.approx(model.rips[r].spread * 1e3, rel=0.06, abs=0.006)
            assert int(found[7]) == 3
        # further off scores lower: the RIP's Gaussian is the tolerance's, not 4 mm's
        totals = [scores[k].rip_log_likelihood for k in (1, 2, 3, 5)]
        assert totals == sorted(totals, reverse=True)
        assert totals[0] - totals[3] > 0.9 * 1.5 * (25 - 1) / len(model.rips)


def test_a_grasp_20_tolerances_off_a_precise_rip_is_rejected(precise_rip) -> None:
    """The defect: every RIP scored at 4 mm or wider, so a grasp 8-10 mm off a RIP drawn within 0.2 mm
    cost a few nats and was accepted. 20 tolerances (14-30 mm here) were 4-8 of those 4 mm spreads."""
    model, r, logs = precise_rip
    distance = 20 * recognition.rip_tolerances(model)[r]
    for log in logs:
        grasp = grasp_off_rip(log, model, r, distance)
        result = recognition.evaluate(model, recognition.score_demonstration(model, grasp))
        assert not result.recognised, (result.margin, result.score.diagnosis)
        found = MISSED.match(missed_reasons(result.score, r)[0])
        assert found and float(found[3]) == pytest.approx(distance * 1e3, rel=0.06)


def test_a_missed_rip_the_model_met_by_chance_in_transit_does_not_reject() -> None:
    """The model of seed 5 keeps a pair RIP that its three demonstrations met in transit (spread 1.5 mm,
    the diagnosis says so); new correct drawings miss it by 25-33 mm. The 3-tolerance rule must leave
    that case to the score (12 of 15 correct logs were rejected with the rule alone, 1 without it)."""
    _, model = calibrated_line_drawing(np.random.default_rng(5))
    results = [recognition.evaluate(model, recognition.score_demonstration(
        model, scenarios.synthesise(rng=np.random.default_rng([5, 200 + k]), rate=100.0))) for k in range(6)]
    doubtful = [r for r in results if any("passed it in transit" in reason for reason in r.score.diagnosis)]
    assert len(doubtful) >= 4                                  # the chance RIP is missed and named
    assert all(r.missed == () for r in results)
    assert sum(r.recognised for r in results) >= 5
