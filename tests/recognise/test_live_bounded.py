"""Live recognition over a long stream: the samples are kept in chunks, a provisional evaluation scores a bounded
view of the log (the log itself up to VIEW_SAMPLES samples, every stride-th sample and the last one past it), so
its cost stops growing with the log; the final verdict is still the offline rule on every sample."""

from __future__ import annotations

import time

import numpy as np
import pytest

from ripcli import recognise as recognition
from ripcli.api.record import synthesise_set
from ripcli.core.demonstration import Demonstration
from ripcli.recognise.incremental import VIEW_SAMPLES, LiveRecogniser
from tests.support.line_drawing import calibrated_line_drawing


@pytest.fixture(scope="module")
def line_model():
    return calibrated_line_drawing(np.random.default_rng(7))[1]


def long_log(seed: int, seconds: float, rate: float = 1000.0) -> Demonstration:
    """A line drawing at ``rate`` Hz followed by the stylus wandering slowly (a random walk) until ``seconds``."""
    rng = np.random.default_rng(seed)
    demo = next(iter(synthesise_set("line-drawing", n=1, seed=seed, rate=rate)))
    k = int(seconds * rate) - demo.n_samples
    times = demo.times[-1] + np.arange(1, k + 1) / rate
    positions = demo.positions[-1] + np.cumsum(rng.normal(0.0, 2e-5, (k, demo.n_dims)), axis=0)
    return Demonstration(times=np.concatenate([demo.times, times]),
                         positions=np.concatenate([demo.positions, positions]), fiducials=demo.fiducials)


def expected_view(demo: Demonstration, n: int, stride: int) -> Demonstration:
    """The view by its definition, from the whole arrays: samples 0, stride, 2 stride, ... below n, and n - 1."""
    index = np.arange(0, n, stride)
    if index[-1] != n - 1:
        index = np.append(index, n - 1)
    return Demonstration(times=demo.times[index], positions=demo.positions[index], fiducials=demo.fiducials)


def test_the_view_is_the_log_then_a_power_of_two_stride_and_the_samples_are_kept_exactly(line_model) -> None:
    demo = long_log(1, 80.0)
    rng = np.random.default_rng(3)
    live = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials, interval=1e9)  # one evaluation only
    i = 0
    while i < demo.n_samples:
        k = int(rng.choice([1, 7, 500, 40_000]))
        live.feed(demo.times[i:i + k], demo.positions[i:i + k])
        i += k
        n = min(i, demo.n_samples)
        view = live.view()
        stride = live.stride
        if n <= VIEW_SAMPLES:
            assert stride == 1
        assert stride & (stride - 1) == 0
        assert VIEW_SAMPLES // 2 <= view.n_samples <= VIEW_SAMPLES + 1 or n <= VIEW_SAMPLES
        reference = expected_view(demo, n, stride)
        np.testing.assert_array_equal(view.times, reference.times)
        np.testing.assert_array_equal(view.positions, reference.positions)
    assert live.stride == 8  # 80 000 samples: 16 384 * 4 < 80 000 <= 16 384 * 8
    whole = live.demonstration()
    np.testing.assert_array_equal(whole.times, demo.times)
    np.testing.assert_array_equal(whole.positions, demo.positions)
    assert live.agrees(demo.times, demo.positions)
    moved = demo.positions.copy()
    moved[-1, 0] += 1e-6
    assert not live.agrees(demo.times, moved)


def test_provisional_cost_stays_bounded_as_the_log_grows_and_the_final_is_offline(line_model) -> None:
    demo = long_log(2, 200.0)  # 200 000 samples: on the rule on the whole prefix the last evaluations cost ~12x
    live = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials, interval=0.0)
    scored, costs, events = [], [], []
    for lo in range(0, demo.n_samples, 2000):
        events += live.feed(demo.times[lo:lo + 2000], demo.positions[lo:lo + 2000])
        scored.append(live.scored_samples)
        costs.append(live.evaluation_cpu)
    assert max(scored) <= VIEW_SAMPLES + 1
    assert scored[-1] >= VIEW_SAMPLES // 2
    early = min(costs[7:12])   # about 16 000 - 24 000 samples: the view is about the log
    late = min(costs[-5:])     # about 190 000 samples
    assert late < 3.0 * early + 0.005, (early, late)
    events += live.finish()
    final = [e for e in events if e["event"] == "verdict" and e["final"]][0]
    offline = recognition.score_demonstration(line_model, demo)
    assert final["log_likelihood"] == pytest.approx(offline.log_likelihood, abs=1e-9)
    assert "stride" not in final
    for event in (e for e in events if e["event"] == "verdict" and not e["final"]):  # the rule on the view
        n = int(np.searchsorted(demo.times, event["time"])) + 1
        if n <= VIEW_SAMPLES:
            assert event["stride"] == 1  # the contract so far: the rule on the prefix itself
        score = recognition.score_demonstration(line_model, expected_view(demo, n, event["stride"]))
        assert event["log_likelihood"] == pytest.approx(score.log_likelihood, abs=1e-9)


def test_live_milestones_do_not_depend_on_the_blocking_or_the_view(line_model) -> None:
    demo = long_log(4, 30.0)
    runs = []
    for blocks in ((1,), (3, 250, 17), (40_000,)):
        live = LiveRecogniser([line_model], n_dims=3, fiducials=demo.fiducials, interval=0.5)
        events, i, j = [], 0, 0
        while i < demo.n_samples:
            k = blocks[j % len(blocks)]
            events += live.feed(demo.times[i:i + k], demo.positions[i:i + k])
            i, j = i + k, j + 1
        runs.append([e for e in events if e["event"] == "rip"])
    assert [e["rip"] for e in runs[0]] == list(range(len(line_model.rips)))
    assert runs[0] == runs[1] == runs[2]


def test_a_second_of_samples_costs_microseconds_to_store() -> None:
    """Storing is O(1) a sample (chunks, not re-growing one array), with evaluations spaced out."""
    rng = np.random.default_rng(5)
    live = LiveRecogniser([], n_dims=3, interval=1e9)
    block = rng.normal(size=(1000, 3))
    started = time.process_time()
    for second in range(300):
        live.feed(second + np.arange(1000) / 1000.0, block)
    assert live.n_samples == 300_000 and live.stride == 32
    assert time.process_time() - started < 3.0
