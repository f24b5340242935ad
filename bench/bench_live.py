"""Live recognition: throughput and verdict latency of ``ripcli.recognise.incremental`` at 1 kHz against 30 models.

Models: bench_recognise's (three calibrated line-drawing characterisations copied under 30 names; the
cost depends on a model's size, not its data). Logs: synthesised line drawings at 1000 Hz (about 6500
samples), correct and wrong variants. Reported:

- the rule's throughput: samples x models scored per second by one offline evaluation of a whole log
  (``LiveRecogniser.score``, what every provisional evaluation runs on the log so far);
- a live run: the log fed in 10 ms blocks at its real rate, the evaluation budget of
  ``recognise --follow`` (LIVE_BUDGET of real time); the lag behind real time at the end, the
  evaluations made, and each verdict event's latency: from the arrival of the deciding sample (the
  first sample after which the offline rule on the log so far gives that verdict, found by
  bisection) to the event. The goal (issue 31): median latency <= 50 ms, keeping up (lag < 0.1 s).
Quick: 6 models, one log.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from bench.bench_recognise import build_models
from ripcli.api.live import LIVE_BUDGET
from ripcli.core.demonstration import Demonstration
from ripcli.io.model_file import load_model
from ripcli.recognise.incremental import LiveRecogniser
from ripcli.simulate import scenarios

RATE = 1000.0
BLOCK = 10  # samples a block: 10 ms at 1 kHz
GOAL_LATENCY = 0.050
VARIANTS = ("correct", "skip-dip", "reversed")


def prefix(demo: Demonstration, n: int) -> Demonstration:
    return Demonstration(times=demo.times[:n], positions=demo.positions[:n], fiducials=demo.fiducials)


def deciding_sample(live: LiveRecogniser, demo: Demonstration, index: int, recognised: bool, last: int) -> int:
    """The first n <= last (samples) after which the offline rule on the first n samples gives model
    ``index`` the verdict ``recognised`` and keeps it up to ``last`` (bisection, assuming one change)."""
    low, high = max(len(live.models[index].rips), 2), last
    def verdict(n: int) -> bool | None:
        results, _ = live.score(prefix(demo, n))
        return next((r.recognised for r in results if r.model_index == index), None)
    while low < high:
        middle = (low + high) // 2
        if verdict(middle) == recognised:
            high = middle
        else:
            low = middle + 1
    return low


def live_run(models: list, demo: Demonstration) -> dict:
    live = LiveRecogniser(models, n_dims=demo.n_dims, fiducials=demo.fiducials, budget=LIVE_BUDGET)
    start = time.perf_counter()
    emitted = []  # (event, wall time of emission, samples fed)
    for lo in range(0, demo.n_samples, BLOCK):
        hi = min(lo + BLOCK, demo.n_samples)
        due = start + demo.times[hi - 1]  # the block's last sample arrives at its log time
        delay = due - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        events = live.feed(demo.times[lo:hi], demo.positions[lo:hi])
        now = time.perf_counter()
        emitted += [(event, now, hi) for event in events]
    lag = time.perf_counter() - (start + demo.times[-1])
    latencies = []
    for event, wall, fed in emitted:
        if event["event"] != "verdict":
            continue
        index = live.labels.index(event["model"])
        k = deciding_sample(live, demo, index, event["recognised"], fed)
        latencies.append(wall - (start + demo.times[k - 1]))
    return {"lag": lag, "evaluations": live.evaluations, "latencies": latencies, "verdicts": len(latencies),
            "n": demo.n_samples, "seconds": float(demo.duration)}


def run(quick: bool = False) -> dict:
    n_models = 6 if quick else 30
    with tempfile.TemporaryDirectory() as directory:
        models = [load_model(path) for path in build_models(Path(directory), 3, n_models)]
    rng = np.random.default_rng(31)
    demos = [(variant, scenarios.synthesise(rng=rng, variant=variant, rate=RATE))
             for variant in (VARIANTS[:1] if quick else VARIANTS)]
    rows, latencies = [], []
    for variant, demo in demos:
        live = LiveRecogniser(models, n_dims=demo.n_dims, fiducials=demo.fiducials)
        live.score(demo)  # the per-model constants and batches, made once per list of models
        started = time.perf_counter()
        live.score(demo)
        rule = time.perf_counter() - started
        result = live_run(models, demo)
        latencies += result["latencies"]
        rows.append({"variant": variant, "samples": demo.n_samples, "rule_seconds": rule,
                     "pairs_per_second": demo.n_samples * n_models / rule, **{k: v for k, v in result.items()
                                                                              if k != "latencies"},
                     "median_latency": float(np.median(result["latencies"])) if result["latencies"] else None})
    median = float(np.median(latencies)) if latencies else float("nan")
    keeps_up = all(r["lag"] < 0.1 for r in rows)
    lines = ["| log | samples | one evaluation, s | samples x models / s | evaluations in the live run | "
             "lag at the end, s | verdict events | median verdict latency, s |", "|---" * 8 + "|"]
    for r in rows:
        shown = "-" if r["median_latency"] is None else f"{r['median_latency']:.3f}"
        lines.append(f"| {r['variant']} | {r['samples']} | {r['rule_seconds']:.3f} | {r['pairs_per_second']:.3g} | "
                     f"{r['evaluations']} | {r['lag']:.3f} | {r['verdicts']} | {shown} |")
    lines += ["", f"{n_models} models at {RATE:g} Hz in {BLOCK}-sample blocks at the log's real rate, evaluation "
              f"budget {LIVE_BUDGET:g} of real time. Latency: from the deciding sample's arrival to the verdict event "
              f"(median over every verdict event of the runs: {median:.3f} s; goal <= {GOAL_LATENCY:g} s). "
              "Each provisional evaluation is the offline rule on the whole log so far (O(n)), so the spacing "
              "between evaluations, and with it the latency, grows along the log."]
    return {"title": "Live recognition (recognise --follow)",
            "goal": f"keeps up with a {RATE:g} Hz stream against {n_models} models; median verdict latency <= "
                    f"{GOAL_LATENCY * 1000:g} ms",
            "met": None if quick else bool(keeps_up and median <= GOAL_LATENCY),
            "median_latency": median, "keeps_up": keeps_up, "rows": rows, "markdown": "\n".join(lines)}
