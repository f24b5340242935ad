"""The incremental scorer (ripcli.recognise.incremental) is the offline rule: its final verdict and score equal
``recognise`` on the completed log, whatever the blocks the samples arrive in; its live events are in order."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from ripcli import recognise as recognition
from ripcli.api.recognise import score_log
from ripcli.api.record import synthesise_set
from ripcli.core.demonstration import Demonstration
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model
from ripcli.recognise.incremental import LiveRecogniser
from tests.support.detours import characterised
from tests.support.line_drawing import calibrated_line_drawing

ROOT = Path(__file__).resolve().parents[2]
FIXTURE_MODELS = sorted((ROOT / "fixtures" / "models").glob("*.json"))
FIXTURE_LOGS = [p for p in sorted((ROOT / "fixtures").rglob("*.mcap"))  # recognise reads canonical logs;
                if p.name != "geomagic-bag.mcap"]                     # the ROS 2 bag is converted first


def one_demo(scenario: str, **options) -> Demonstration:
    return next(iter(synthesise_set(scenario, **options)))


def run_live(live: LiveRecogniser, demo: Demonstration, rng: np.random.Generator) -> list[dict]:
    """Feed the log in random blocks of 1..60 samples, then finish."""
    events, i = [], 0
    while i < demo.n_samples:
        k = int(rng.integers(1, 61))
        events += live.feed(demo.times[i:i + k], demo.positions[i:i + k])
        i += k
    return events + live.finish("end")


def assert_same_as_offline(models, demo: Demonstration, events: list[dict], live: LiveRecogniser) -> None:
    offline = {r.model_index: r for r in live.score(demo)[0]}
    expected = recognition.decide(list(offline.values())) if offline else None
    finals = [e for e in events if e["event"] == "verdict" and e["final"]]
    assert [e["model"] for e in finals] == [live.labels[i] for i in sorted(offline)]
    for event, index in zip(finals, sorted(offline), strict=True):
        assert event["log_likelihood"] == pytest.approx(offline[index].score.log_likelihood, abs=1e-9)
        assert event["recognised"] == offline[index].recognised
    outcome = live.finished
    assert outcome is not None
    if expected is None:
        assert outcome.decision is None
        return
    assert outcome.decision.label == expected.label
    assert [r.model_index for r in outcome.decision.results] == [r.model_index for r in expected.results]
    ranking = [e for e in events if e["event"] == "ranking" and e["final"]]
    assert ranking[-1]["label"] == expected.label


@pytest.mark.parametrize("log", FIXTURE_LOGS, ids=lambda p: p.name)
def test_final_verdict_equals_offline_recognise_on_every_fixture(log: Path, rng: np.random.Generator) -> None:
    """Against ``ripcli recognise``'s own function (api.recognise.score_log on the file), not the scorer's."""
    models = [load_model(p) for p in FIXTURE_MODELS]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demo = mcap_io.read_demonstration(log)
        offline = score_log(str(log), [str(p) for p in FIXTURE_MODELS], models, None)
    live = LiveRecogniser(models, n_dims=demo.n_dims, fiducials=demo.fiducials, labels=[str(p) for p in FIXTURE_MODELS],
                          interval=0.7,  # one model aligns by DTW (quadratic): a few evaluations
                          start_ns=demo.start_ns, metadata=demo.metadata)
    events = run_live(live, demo, rng)
    finals = {e["model"]: e for e in events if e["event"] == "verdict" and e["final"]}
    assert sorted(finals) == sorted(r["model"] for r in offline["results"])
    for result in offline["results"]:
        assert finals[result["model"]]["log_likelihood"] == pytest.approx(result["log_likelihood"], abs=1e-9)
        assert finals[result["model"]]["recognised"] == result["recognised"]
    errors = {e["model"] for e in events if e["event"] == "error" and e["final"]}
    assert errors == {e["model"] for e in offline["errors"] + offline.get("not_applicable", []) if e["model"]}
    if offline["decision"] is not None:
        assert events[-1] == {**events[-1], "event": "end", "label": offline["decision"]["label"]}
        ranking = [e for e in events if e["event"] == "ranking" and e["final"]][-1]["ranking"]
        assert ranking == offline["decision"]["ranking"]


@pytest.fixture(scope="module")
def line_model():
    return calibrated_line_drawing(np.random.default_rng(7))[1]


@pytest.mark.parametrize("variant", ["correct", "skip-dip", "line-elsewhere", "reversed"])
def test_line_drawing_and_its_wrong_variants_end_as_offline(line_model, variant: str) -> None:
    for seed in (3, 4):
        demo = one_demo("line-drawing", n=1, seed=seed, variant=variant, rate=100.0)
        live = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials, interval=0.05)
        events = run_live(live, demo, np.random.default_rng(seed))
        assert_same_as_offline([line_model], demo, events, live)
        final = [e for e in events if e["event"] == "verdict" and e["final"]][0]
        assert final["recognised"] == (variant == "correct")
        if variant == "correct":  # every RIP reached, reported once each, in the model's order
            for final_ones in (False, True):  # passed live, then the offline rule's matches at the end
                rips = [e for e in events if e["event"] == "rip" and e["final"] is final_ones]
                assert [e["rip"] for e in rips] == list(range(len(line_model.rips)))
                assert all(e["reached"] and e["spreads"] <= recognition.MISSED_SPREADS for e in rips)
                assert all(a["time"] < b["time"] for a, b in zip(rips, rips[1:], strict=False))
        else:
            assert final["reason"]  # a wrong variant says why: a missed RIP, the order, or the score


def test_final_events_do_not_depend_on_the_blocking(line_model) -> None:
    demo = one_demo("line-drawing", n=1, seed=5, rate=100.0)
    one = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials)
    by_sample = []
    for i in range(demo.n_samples):
        by_sample += one.feed(demo.times[i:i + 1], demo.positions[i:i + 1])
    by_sample += one.finish()
    other = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials)
    in_blocks = run_live(other, demo, np.random.default_rng(9))
    assert [e for e in in_blocks if e["final"] is True] == [e for e in by_sample if e["final"] is True]
    assert in_blocks[-1] == by_sample[-1]
    whole = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials)  # one block: one evaluation
    events = whole.feed(demo.times, demo.positions)
    assert len([e for e in events if e["event"] == "verdict"]) == 1


def test_progress_is_rate_limited_in_log_time(line_model) -> None:
    demo = one_demo("line-drawing", n=1, seed=6, rate=100.0)
    live = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials, interval=0.01, progress_rate=2.0)
    events = [e for i in range(0, demo.n_samples, 5) for e in live.feed(demo.times[i:i + 5], demo.positions[i:i + 5])]
    times = [e["time"] for e in events if e["event"] == "progress" and not e["final"]]
    assert len(times) >= 2 * demo.duration - 2
    assert np.all(np.diff(times) >= 0.5 - 1e-12)


def test_provisional_verdict_is_the_offline_rule_on_the_prefix(line_model) -> None:
    demo = one_demo("line-drawing", n=1, seed=8, rate=100.0)
    live = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials, interval=0.5)
    events = run_live(live, demo, np.random.default_rng(2))
    for event in (e for e in events if e["event"] == "verdict" and not e["final"]):
        n = int(np.searchsorted(demo.times, event["time"])) + 1
        prefix = Demonstration(times=demo.times[:n], positions=demo.positions[:n], fiducials=demo.fiducials)
        score = recognition.score_demonstration(line_model, prefix)
        assert event["log_likelihood"] == pytest.approx(score.log_likelihood, abs=1e-9)


def test_too_few_samples_and_a_missing_fiducial() -> None:
    model = load_model([p for p in FIXTURE_MODELS if p.name.startswith("line-drawing")][-1])
    demo = one_demo("line-drawing", n=1, seed=2, rate=100.0)
    live = LiveRecogniser([model], n_dims=3, fiducials={k: v for k, v in demo.fiducials.items() if k != "paper"})
    events = live.feed(demo.times[:50], demo.positions[:50]) + live.finish()
    errors = [e for e in events if e["event"] == "error"]
    assert errors and "lacks fiducial(s) paper" in errors[-1]["message"]
    assert live.finished is not None and live.finished.decision is None
    assert events[-1]["event"] == "end" and events[-1]["label"] == "unknown"
    with pytest.raises(ValueError, match="increase strictly"):
        LiveRecogniser([model], n_dims=3).feed(np.array([0.0, 0.0]), np.zeros((2, 3)))


@pytest.mark.parametrize("scenario, variants", [("loop-2d-15", ("correct", "square", "partial")),
                                                ("detour-2", ("balanced", "through"))])
def test_lasa_like_2d_and_a_routes_model_end_as_offline(scenario: str, variants: tuple[str, ...]) -> None:
    model = characterised(scenario, variants[0], 6, 11).model
    for variant in variants:
        for seed in (21, 22):
            demo = one_demo(scenario, n=1, seed=seed, variant=variant, rate=100.0)
            live = LiveRecogniser([model], n_dims=demo.n_dims, fiducials=demo.fiducials, interval=0.2,
                                  thresholds=[0.0])  # characterised without calibration
            events = run_live(live, demo, np.random.default_rng(seed))
            assert_same_as_offline([model], demo, events, live)
