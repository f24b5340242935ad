"""Loading a long canonical log: ripcli's reader against a raw mcap iteration of the same file.

A 10-minute demonstration at 1 kHz (600k samples; quick: 1 minute) is written once. Then, in
alternation, three times each (median, min and max reported): the raw rate -- ``make_reader(f)`` + ``iter_messages()``
(file order, no decoding, no CRC checks: the cheapest way the mcap library reads every message)
-- and ripcli's ``read_demonstration`` (all three CRCs checked, JSON decoded into float64 arrays,
a Demonstration built). Goal: ripcli loads at >= 0.5x the raw rate, judged on the median of the
per-pair ratios raw time / ripcli time. The raw reader with CRC checks and in log-time order run
once each, for scale.

Run as a script for one result line, or through ``bench.run`` (``run(quick) -> dict``).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

from bench import noise
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.io import mcap as mcap_io

GOAL = 0.5
RATE = 1000.0  # Hz


def long_demo(seconds: float, rng: np.random.Generator) -> Demonstration:
    """A random-walk stylus trace at 1 kHz with three fiducials, one of which moves twice."""
    n = int(seconds * RATE)
    positions = np.cumsum(rng.normal(scale=1e-4, size=(n, 3)), axis=0)
    fiducials = {"start": FiducialTrack.fixed(positions[0]), "cup": FiducialTrack.fixed([0.1, 0.05, 0.0]),
                 "paper": FiducialTrack(times=[0.0, seconds / 3, 2 * seconds / 3],
                                        positions=[[0.0, -0.1, 0.0], [0.01, -0.1, 0.0], [0.02, -0.1, 0.0]])}
    return Demonstration(times=np.arange(n) / RATE, positions=positions, fiducials=fiducials,
                         start_ns=1_700_000_000_000_000_000, metadata={"scenario": "bench", "seed": 0})


def raw_iteration(path: Path, log_time_order: bool = False, validate_crcs: bool = False) -> int:
    with path.open("rb") as handle:
        reader = make_reader(handle, validate_crcs=validate_crcs)
        return sum(1 for _ in reader.iter_messages(log_time_order=log_time_order))


def timed(fn, *args, **kwargs) -> tuple[float, object]:
    """CPU seconds (the machine is shared) of one call, and its value."""
    start = time.process_time()
    value = fn(*args, **kwargs)
    return time.process_time() - start, value


def run(quick: bool = False) -> dict:
    seconds = 60.0 if quick else 600.0
    repeats = noise.MIN_REPEATS
    demo = long_demo(seconds, np.random.default_rng(20261212))
    with tempfile.TemporaryDirectory(prefix="ripcli-bench-") as folder:
        path = Path(folder) / "long.mcap"
        write_s, _ = timed(mcap_io.write_demonstration, path, demo)
        size = path.stat().st_size
        raw, ours, raw_crc, raw_ordered = [], [], [], []
        for _ in range(repeats):  # alternate so machine load drifts hit both alike
            t, count = timed(raw_iteration, path)
            raw.append(t)
            t, loaded = timed(mcap_io.read_demonstration, path)
            ours.append(t)
        raw_crc.append(timed(raw_iteration, path, validate_crcs=True)[0])
        raw_ordered.append(timed(raw_iteration, path, log_time_order=True)[0])
    exact = loaded.positions.tobytes() == demo.positions.tobytes() and loaded.n_samples == demo.n_samples
    n = demo.n_samples
    ratios = [r / o for r, o in zip(raw, ours, strict=True)]
    ratio = float(np.median(ratios))
    raw_s, ours_s = float(np.median(raw)), float(np.median(ours))

    def spread(values: list[float]) -> str:
        return f"{np.median(values):.2f} [{min(values):.2f}, {max(values):.2f}]"

    table = "\n".join([
        f"{n:,} samples, {size / 1e6:.1f} MB ({size / n:.1f} bytes per sample), written in {write_s:.1f} s; "
        f"{count:,} messages. A rate / raw rate above 1 is faster than the raw iteration.",
        "",
        "| reader | time s, median [min, max] | runs | rate | rate / raw rate |",
        "|---|---:|---:|---:|---:|",
        f"| raw `iter_messages` (file order, no CRC) | {spread(raw)} | {len(raw)} | {count / raw_s:,.0f} msg/s "
        "| 1.00 |",
        f"| raw `iter_messages` (file order, CRC) | {raw_crc[0]:.2f} | 1 | {count / raw_crc[0]:,.0f} msg/s | "
        f"{raw_s / raw_crc[0]:.2f} |",
        f"| raw `iter_messages` (log-time order) | {raw_ordered[0]:.2f} | 1 | {count / raw_ordered[0]:,.0f} msg/s | "
        f"{raw_s / raw_ordered[0]:.2f} |",
        f"| ripcli `read_demonstration` | {spread(ours)} | {len(ours)} | {n / ours_s:,.0f} samples/s | "
        f"{spread(ratios)} |",
    ])
    return {
        "title": "Log loading (canonical MCAP)",
        "goal": f"read_demonstration at >= {GOAL}x the raw mcap iteration rate on a "
                f"{seconds / 60:g}-minute 1 kHz log, exact (rate ratio repeat by repeat, CPU time: "
                f"{noise.claim(noise.Spread.of(ratios), GOAL, at='>=')})",
        "met": noise.both(noise.at_least(noise.Spread.of(ratios), GOAL), exact),
        "markdown": table,
        "samples": n,
        "file_mb": round(size / 1e6, 2),
        "bytes_per_sample": round(size / n, 1),
        "write_s": round(write_s, 2),
        "raw_s": round(raw_s, 3),
        "ripcli_s": round(ours_s, 3),
        "ratio": round(ratio, 3),
        "exact_round_trip": exact,
    }


def main(argv: list[str]) -> int:
    result = run(quick="--quick" in argv)
    print(f"log_io: {result['samples']} samples, {result['file_mb']} MB; raw {result['raw_s']} s, "
          f"ripcli {result['ripcli_s']} s -> {result['ratio']:.2f}x the raw rate (goal >= {GOAL}); "
          f"exact={result['exact_round_trip']}")
    return 0 if result["met"] else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
