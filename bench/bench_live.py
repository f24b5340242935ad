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
- a long stream (a second table): a line drawing then an hour of wandering at 1 kHz (3.6 M samples), 1 and
  30 models, each in a fresh process: peak RSS (VmHWM), RSS growth per sample, and the CPU of one
  provisional evaluation at the start and the end of the hour (the goal: memory bounded over a 1-hour
  stream, <= 400 MB as issue 29's, <= 100 B/sample, the evaluation cost not growing).
- following a growing canonical file (a third table): the same hour written by the canonical writer and read
  a chunk at a time by ``ripcli.io.mcap.growing.GrowingLog``: the CPU of one update at the start and the end
  (the goal: not growing), against a re-read of the whole prefix (what each update cost before).
Quick: 6 models, one log, a 5-minute stream.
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
from ripcli.recognise.incremental import EVALUATION_INTERVAL, VIEW_SAMPLES, LiveRecogniser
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
              "Each provisional evaluation is the offline rule on the log so far while it has at most "
              f"{VIEW_SAMPLES} samples (all of these logs), on every stride-th sample past that (below)."]
    with tempfile.TemporaryDirectory() as directory:  # the long stream (a second table), a child process a row
        paths = [str(path) for path in build_models(Path(directory), 3, n_models)]
        stream = stream_table(paths, (1, n_models), 300.0 if quick else HOUR)
    lines += ["", stream["markdown"]]
    follow = follow_table(300.0 if quick else HOUR)
    lines += ["", follow["markdown"]]
    memory_goal = (f"memory bounded over a {'5-minute' if quick else '1-hour'} stream: peak RSS <= "
                   f"{MEMORY_BOUND / 1e6:g} MB, growth <= {GROWTH_BOUND:g} B/sample, provisional evaluation cost "
                   "not growing")
    return {"title": "Live recognition (recognise --follow)",
            "goal": f"keeps up with a {RATE:g} Hz stream against {n_models} models; median verdict latency <= "
                    f"{GOAL_LATENCY * 1000:g} ms",
            "met": None if quick else bool(keeps_up and median <= GOAL_LATENCY),
            "goals": [(memory_goal, None if quick else stream["bounded"]),
                      (f"following a growing canonical file, an update's cost does not grow with the log "
                       f"(over the last 60 s of a {'5-minute' if quick else '1-hour'} log <= 1.5x its cost "
                       "at the start, +5 ms)", None if quick else follow["bounded"])],
            "median_latency": median, "keeps_up": keeps_up, "rows": rows, "stream": stream["rows"],
            "follow": follow["row"],
            "markdown": "\n".join(lines)}


HOUR = 3600.0
STREAM_BLOCK = 1000        # samples fed at a time in the long stream (1 s at 1 kHz; feeding cost is per sample)
MEMORY_BOUND = 400e6       # bytes of peak RSS (issue 29's bound for a bag)
GROWTH_BOUND = 100.0       # bytes of RSS growth per sample while streaming


def _rss() -> float:
    """This process's peak resident set (VmHWM), in bytes. Not ``ru_maxrss``: Linux carries that across fork and
    exec, so a child spawned by the report's grown parent would report the parent's peak (740 MB in the full run
    at 2945df6, against the 344 MB of a child of a small process); VmHWM belongs to the child's own memory map."""
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmHWM:"):
                return float(line.split()[1]) * 1024.0  # kB
    raise RuntimeError("/proc/self/status has no VmHWM (Linux only)")


def long_stream(model_paths: list[str], seconds: float, seed: int = 31) -> dict:
    """In a child process: a line drawing at 1 kHz followed by the stylus wandering (a slow random walk) until
    ``seconds`` of log time, fed to a LiveRecogniser in 1 s blocks. Provisional evaluations every 0.1 s over
    the first 20 s and the last 80 s (their CPU cost: start, and end over the last 20 s), every 60 s between
    (so the hour takes minutes, not an hour); then ``finish``, the offline rule on every sample. Peak RSS
    before and after."""
    models = [load_model(path) for path in model_paths]
    rng = np.random.default_rng(seed)
    demo = scenarios.synthesise(rng=rng, variant="correct", rate=RATE)
    live = LiveRecogniser(models, n_dims=demo.n_dims, fiducials=demo.fiducials, interval=EVALUATION_INTERVAL)
    live.score(demo)  # constants and batches made, the modules loaded: the baseline is the recogniser's own
    baseline = _rss()
    n_total = int(seconds * RATE)
    costs: list[tuple[float, int, float, int]] = []  # (log time, samples so far, CPU s, samples scored)
    position = demo.positions[-1]
    t0 = float(demo.times[-1])
    fed, quarter, rss_quarter = 0, n_total // 4, baseline
    while fed < n_total:
        if fed < demo.n_samples:
            times, positions = demo.times[fed:fed + STREAM_BLOCK], demo.positions[fed:fed + STREAM_BLOCK]
        else:
            k = min(STREAM_BLOCK, n_total - fed)
            times = t0 + (fed - demo.n_samples + 1 + np.arange(k)) / RATE
            positions = position + np.cumsum(rng.normal(0.0, 2e-5, (k, demo.n_dims)), axis=0)
            position = positions[-1]
        now = float(times[-1])
        live.interval = EVALUATION_INTERVAL if now < 20.0 or now >= seconds - 80.0 else 60.0
        before = live.evaluations
        live.feed(times, positions)
        fed += len(times)
        if fed - len(times) < quarter <= fed:
            rss_quarter, quarter = _rss(), fed
        if live.evaluations > before:
            costs.append((now, fed, live.evaluation_cpu, live.scored_samples))
    streaming = _rss()
    started = time.process_time()
    live.finish()
    final_cpu = time.process_time() - started
    start = [c for c in costs if 10.0 <= c[0] <= 20.0]  # the view is the log itself there, up to 16 384 samples
    end = [c for c in costs if c[0] > seconds - 20.0]
    return {"seconds": seconds, "samples": fed, "models": len(models), "baseline": baseline, "streaming": streaming,
            "peak": _rss(), "growth_per_sample": (streaming - rss_quarter) / (fed - quarter), "final_cpu": final_cpu,
            "start_cost": float(np.median([c[2] for c in start])), "end_cost": float(np.median([c[2] for c in end])),
            "start_scored": max(c[3] for c in start), "end_scored": max(c[3] for c in end), "stride": live.stride}


def wandering_log(seconds: float, seed: int = 31) -> Demonstration:
    """A line drawing at RATE then the stylus wandering (a slow random walk) until ``seconds`` of log time."""
    rng = np.random.default_rng(seed)
    demo = scenarios.synthesise(rng=rng, variant="correct", rate=RATE)
    k = int(seconds * RATE) - demo.n_samples
    times = np.concatenate([demo.times, demo.times[-1] + (1 + np.arange(k)) / RATE])
    walk = demo.positions[-1] + np.cumsum(rng.normal(0.0, 2e-5, (k, demo.n_dims)), axis=0)
    return Demonstration(times=times, positions=np.vstack([demo.positions, walk]), fiducials=demo.fiducials,
                         metadata=demo.metadata)


def follow_costs(seconds: float) -> dict:
    """In a child process: the canonical log of ``wandering_log(seconds)`` read as ``recognise --follow`` reads
    a growing file, a top-level record (a chunk, about 5 s at 1 kHz) at a time: the CPU of one update
    (GrowingLog.feed of the new records + take) at the start and over the last 60 s, against the re-read
    of the whole prefix (``read_snapshot``, what every update cost before, and what a foreign log's still
    costs) at 20 s and at the end."""
    from ripcli.api.live import LiveOptions, read_snapshot
    from ripcli.io.mcap.growing import GrowingLog
    from ripcli.io.mcap.writer import demonstration_bytes

    data = demonstration_bytes(wandering_log(seconds))
    starts, at = [], 8
    while at + 9 <= len(data):
        starts.append(at)
        at += 9 + int.from_bytes(data[at + 1:at + 9], "little")
    growing = GrowingLog(Path("hour.mcap"))
    costs: list[tuple[float, float, int]] = []  # (log time at the end of the update, CPU s, new samples)
    last, prefix_at = 0.0, {}
    bounds = [0, *starts[1:], len(data)]
    for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
        started = time.process_time()
        growing.feed(data[lo:hi])
        samples = growing.take()
        cost = time.process_time() - started
        if samples is not None and len(samples.times):
            last = float(samples.times[-1])
            costs.append((last, cost, len(samples.times)))
            if last >= 20.0 and "start" not in prefix_at:
                prefix_at["start"] = hi
    prefix_at["end"] = len(data)
    reread = {}
    with tempfile.TemporaryDirectory() as directory:
        for key, end in prefix_at.items():
            path = Path(directory) / f"{key}.mcap"
            path.write_bytes(data[:end] if key == "start" else data[:end - 1])  # no footer: a log being written
            started = time.process_time()
            read_snapshot(path, str(path), LiveOptions())
            reread[key] = time.process_time() - started
    start = [c for c in costs if c[0] <= 20.0]
    end = [c for c in costs if c[0] > last - 60.0]
    return {"seconds": seconds, "bytes": len(data), "samples": growing.n_samples, "fallback": growing.fallback,
            "start_cost": float(np.median([c[1] for c in start])), "end_cost": float(np.median([c[1] for c in end])),
            "start_samples": int(np.median([c[2] for c in start])), "end_samples": int(np.median([c[2] for c in end])),
            "reread_start": reread["start"], "reread_end": reread["end"]}


def follow_table(seconds: float) -> dict:
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:
        r = pool.apply(follow_costs, (seconds,))
    lines = ["| log, s | samples | file MB | one update at the start: CPU s (samples) | ... over the last 60 s | "
             "re-reading the prefix at 20 s, CPU s | ... at the end | fallback |", "|---" * 8 + "|",
             f"| {r['seconds']:g} | {r['samples']} | {r['bytes'] / 1e6:.0f} | {r['start_cost']:.4f} "
             f"({r['start_samples']}) | {r['end_cost']:.4f} ({r['end_samples']}) | {r['reread_start']:.3f} | "
             f"{r['reread_end']:.1f} | {r['fallback'] or 'none'} |", "",
             "Following a growing canonical file (`recognise --follow FILE`): the log above written by the canonical "
             "writer (zstd chunks of 256 KiB) and read a top-level record at a time, as the follower hands over "
             "complete records. An update is `GrowingLog`'s parse of the new records and decode of their samples "
             "(medians over updates); the re-read is the whole prefix through the offline reader "
             "(`read_snapshot`, a footer-less file): what every update cost before, and what a foreign log "
             "(ROS 2 bag, Foxglove) still costs, spaced by cost / budget."]
    bounded = r["fallback"] is None and r["end_cost"] <= 1.5 * r["start_cost"] + 0.005  # updates of one chunk each
    return {"row": r, "bounded": bounded, "markdown": "\n".join(lines)}


def stream_table(model_paths: list[str], counts: tuple[int, ...], seconds: float) -> dict:
    import multiprocessing

    context = multiprocessing.get_context("spawn")  # a fresh process each: its own peak RSS
    rows = []
    for count in counts:
        with context.Pool(1) as pool:
            rows.append(pool.apply(long_stream, (model_paths[:count], seconds)))
    lines = ["| models | stream, s | samples | stride at the end | CPU of one evaluation at 10-20 s, s | ... in the "
             "last 20 s, s | samples scored: start / end | latency bound at the end, s | final evaluation CPU, s | "
             "RSS growth while streaming, B/sample | peak RSS while streaming, MB | peak RSS with the final, MB |",
             "|---" * 12 + "|"]
    for r in rows:
        bound = max(EVALUATION_INTERVAL, r["end_cost"] / LIVE_BUDGET) + r["end_cost"]
        r["latency_bound"] = bound
        lines.append(f"| {r['models']} | {r['seconds']:g} | {r['samples']} | {r['stride']} | {r['start_cost']:.3f} | "
                     f"{r['end_cost']:.3f} | {r['start_scored']} / {r['end_scored']} | {bound:.2f} | "
                     f"{r['final_cpu']:.1f} | {r['growth_per_sample']:.1f} | {r['streaming'] / 1e6:.0f} | "
                     f"{r['peak'] / 1e6:.0f} |")
    bounded = all(r["peak"] <= MEMORY_BOUND and r["growth_per_sample"] <= GROWTH_BOUND
                  and r["end_cost"] <= 1.5 * r["start_cost"] + 0.005 for r in rows)
    lines += ["", f"A line drawing at {RATE:g} Hz, then the stylus wandering until {seconds:g} s, fed in "
              f"{STREAM_BLOCK}-sample blocks in a fresh process per row. Bounds: peak RSS <= {MEMORY_BOUND / 1e6:g} MB "
              f"(VmHWM of the child process, including the final evaluation), RSS growth while streaming <= "
              f"{GROWTH_BOUND:g} B/sample "
              "(from a quarter of the stream to its end), "
              "and the CPU of one provisional evaluation at the end <= 1.5x its cost at 10-20 s (+5 ms). Latency "
              f"bound: the spacing under the {LIVE_BUDGET:g} budget plus one evaluation, max({EVALUATION_INTERVAL:g}, "
              f"cost / {LIVE_BUDGET:g}) + cost. The final evaluation is the offline rule on every sample (what "
              "`recognise` costs on the whole log)."]
    return {"rows": rows, "bounded": bounded, "markdown": "\n".join(lines)}
