"""Recognition scores the segments' orientation mixtures too (issue 30, goal 5): a correct pour that
wobbles wildly on the way is not recognised, held-out pours still are; fast and batch scoring agree;
a position-only model or log adds exactly nothing."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from ripcli.characterise import CharacteriseConfig, characterise
from ripcli.core.demonstration import Demonstration
from ripcli.gmm import GaussianMixture
from ripcli.io.results import result_json, result_text
from ripcli.recognise import evaluate, recognise_log
from ripcli.recognise.batch import score_demonstrations
from ripcli.recognise.fast import score_demonstration
from ripcli.recognise.scoring import LOOSE_STD, tight_log_density, worst_window_mean
from ripcli.simulate.pour import synthesise_pour
from tests.support.seed import SEED

SEEDS = (SEED, SEED + 1, SEED + 2)


def position_only(demo: Demonstration) -> Demonstration:
    return Demonstration(times=demo.times, positions=demo.positions, fiducials=demo.fiducials)


def auc(positives: list[float], negatives: list[float]) -> float:
    return sum((p > n) + 0.5 * (p == n) for p in positives for n in negatives) / (len(positives) * len(negatives))


@pytest.fixture(scope="module")
def sets():
    out = {}
    for seed in SEEDS:
        rng = np.random.default_rng([seed, 30])
        demos = [synthesise_pour(rng=rng, rate=100.0) for _ in range(8)]
        model = characterise(demos, CharacteriseConfig(), rng=np.random.default_rng(seed)).model
        plain = characterise([position_only(d) for d in demos], CharacteriseConfig(),
                             rng=np.random.default_rng(seed)).model
        logs = np.random.default_rng([seed, 31])
        out[seed] = (model, plain, {variant: [synthesise_pour(rng=logs, rate=100.0, variant=variant) for _ in range(5)]
                                    for variant in ("correct", "wobble")})
    return out


@pytest.mark.slow
def test_a_wobbling_pour_is_told_from_held_out_pours_on_every_seed(sets):
    for seed, (model, _, logs) in sets.items():
        results = {variant: [recognise_log(log, [model]).results[0] for log in group]
                   for variant, group in logs.items()}
        margins = {variant: [r.margin for r in group] for variant, group in results.items()}
        assert auc(margins["correct"], margins["wobble"]) >= 0.95, (seed, margins)
        assert sum(r.recognised for r in results["correct"]) >= 3, (seed, margins)  # measured 3-5 of 5
        assert sum(r.recognised for r in results["wobble"]) <= 1, (seed, margins)
        # the wobble's cost is the segments' orientation term: its RIPs are the correct pour's
        assert max(r.score.orientation_log_likelihood for r in results["wobble"]) < \
            min(r.score.orientation_log_likelihood for r in results["correct"]), seed


def test_fast_and_batch_scoring_agree_with_orientation(sets):
    model, plain, logs = sets[SEEDS[0]]
    for log in (logs["correct"][0], logs["wobble"][0], position_only(logs["correct"][1])):
        batch = score_demonstrations([model, plain], log)
        for one, many in zip((score_demonstration(model, log), score_demonstration(plain, log)), batch, strict=True):
            assert one.log_likelihood == many.log_likelihood
            assert one.orientation_log_likelihood == many.orientation_log_likelihood
            assert one.rip_orientation_errors == many.rip_orientation_errors


def test_position_only_models_and_logs_add_exactly_nothing(sets):
    model, plain, logs = sets[SEEDS[0]]
    log = logs["wobble"][0]
    for m, demo in ((plain, log), (model, position_only(log)), (plain, position_only(log))):
        score = score_demonstration(m, demo)
        assert score.orientation_log_likelihood == 0.0 and score.rip_orientation_errors == ()
        assert score.log_likelihood == score.sample_log_likelihood + score.rip_log_likelihood
    oriented = score_demonstration(model, log)
    assert oriented.orientation_log_likelihood < -3.0
    assert oriented.log_likelihood == pytest.approx(oriented.sample_log_likelihood + oriented.rip_log_likelihood
                                                    + oriented.orientation_log_likelihood, abs=1e-9)


def test_the_json_names_the_orientation_error_in_degrees_only_when_oriented(sets):
    model, plain, logs = sets[SEEDS[0]]
    log = logs["correct"][0]
    for m, expect in ((model, True), (plain, False)):
        result = evaluate(m, score_demonstration(m, log), 0.0, 0)
        document = result_json("log.mcap", "m.json", m, result)
        assert json.loads(result_text("log.mcap", "m.json", m, result, level=0)) == json.loads(json.dumps(document))
        keyed = ["orientation_error_degrees" in rip for rip in document["rips"]]
        if not expect:
            assert not any(keyed)
            continue
        assert keyed == [rip.oriented for rip in m.rips] and any(keyed)
        for rip in document["rips"]:
            if "orientation_error_degrees" in rip:
                assert 0.0 <= rip["orientation_error_degrees"] < 10.0  # a correct pour: within a few degrees
    wrong = synthesise_pour(rng=np.random.default_rng(SEED), rate=100.0, variant="no-tilt")
    result = evaluate(model, score_demonstration(model, wrong), 0.0, 0)
    degrees = [rip.get("orientation_error_degrees") for rip in result_json("l", "m", model, result)["rips"]]
    assert max(d for d in degrees if d is not None) == pytest.approx(100.0, abs=12.0)  # the untilted jug


def test_worst_window_mean_is_the_brute_force_minimum():
    rng = np.random.default_rng(SEED)
    times = np.cumsum(rng.uniform(0.005, 0.02, size=200))
    values = rng.normal(size=200)
    values[rng.choice(200, 10)] = np.nan  # rows held to nothing
    best = np.inf
    for i in range(len(times)):
        if times[i] + 0.5 > times[-1]:
            break
        inside = (times >= times[i]) & (times <= times[i] + 0.5)
        w = np.zeros(len(times))
        t = times[inside]
        w_in = np.zeros(len(t))
        w_in[:-1] += np.diff(t) / 2
        w_in[1:] += np.diff(t) / 2
        # the window's weights are the whole trace's trapezoid weights of the samples inside it
        full = np.zeros(len(times))
        full[:-1] += np.diff(times) / 2
        full[1:] += np.diff(times) / 2
        w[inside] = full[inside]
        w[np.isnan(values)] = 0.0
        if w.sum() > 0:
            best = min(best, float(np.nansum(w * np.nan_to_num(values)) / w.sum()))
    assert worst_window_mean(times, values, 0.5) == pytest.approx(best, rel=1e-12)


def test_tight_log_density_is_scipys_normal_on_the_tight_directions():
    rng = np.random.default_rng(SEED)
    tight = np.radians([2.0, 3.0])
    covariance = np.diag([0.04, *(tight**2), np.radians(40.0) ** 2])  # (t, r1, r2, r3): r3 loose
    mixture = GaussianMixture(weights=np.array([1.0]), means=np.array([[1.0, 0.1, -0.2, 0.3]]),
                              covariances=covariance[None])
    rows = np.column_stack([rng.uniform(0, 2, 50), 0.1 + rng.normal(0, 0.03, 50), -0.2 + rng.normal(0, 0.03, 50),
                            0.3 + rng.normal(0, 0.5, 50)])
    expected = multivariate_normal(mean=[0.1, -0.2], cov=np.diag(tight**2)).logpdf(rows[:, 1:3])
    np.testing.assert_allclose(tight_log_density(rows, mixture), np.maximum(expected, np.log(1e-16)), rtol=1e-9)
    loose = GaussianMixture(weights=np.array([1.0]), means=mixture.means,
                            covariances=np.diag([0.04, *([2 * LOOSE_STD] * 3)])[None] ** 2)
    assert np.isnan(tight_log_density(rows, loose)).all()
