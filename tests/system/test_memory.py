"""Peak memory grows with the data, not with Python objects per sample (a loose bound, child processes).

Each command runs in a small launcher process (on Linux a child's ``ru_maxrss`` counts the process
it was forked from until exec, so the launcher keeps the test process's own memory out of it). The
bound is loose on purpose: a sample is 32 bytes of data, a Python object per sample costs 100-700
bytes, so 150 B/sample tells the two apart on any machine. The full table is bench/bench_memory.py.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.io import mcap as mcap_io
from tests.support.processes import measured_run

ROOT = Path(__file__).resolve().parents[2]
BOUND = 150  # bytes of peak memory per extra input sample


def peak_bytes(*args: str, cwd: Path, codes: tuple[int, ...] = (0,)) -> int:
    """Peak resident bytes of ``python -m ripcli -q *args`` alone (tests.support.processes); exit in ``codes``."""
    run = measured_run([sys.executable, "-m", "ripcli", "-q", *args], cwd=cwd,
                       env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600.0)
    assert run.code in codes, (args, run.stderr[-500:])
    return run.peak_rss


def random_walk(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(times s at 1 kHz, positions (n, 3) m): a stylus wandering by 0.1 mm a step."""
    rng = np.random.default_rng(seed)
    return np.arange(n) / 1000.0, 0.1 + np.cumsum(rng.normal(scale=1e-4, size=(n, 3)), axis=0)


def write_csv(path: Path, n: int, seed: int) -> Path:
    times, positions = random_walk(n, seed)
    with path.open("w") as handle:
        handle.write("t,x,y,z\n")
        np.savetxt(handle, np.column_stack([1_700_000_000 + times, positions]),
                   fmt=["%.3f", "%.17g", "%.17g", "%.17g"], delimiter=",")
    path.with_name(f"{path.stem}.fiducials.json").write_text(json.dumps({"fiducials": {"cup": [0.1, 0.0, 0.0]}}))
    return path


def write_log(path: Path, n: int, seed: int) -> Path:
    times, positions = random_walk(n, seed)
    demo = Demonstration(times=times, positions=positions, fiducials={"cup": FiducialTrack.fixed([0.1, 0.0, 0.0])},
                         start_ns=1_700_000_000_000_000_000)
    mcap_io.write_demonstration(path, demo)
    return path


def growth(small: int, large: int, run) -> float:
    """Bytes of peak per extra sample between a log of ``small`` and one of ``large`` samples."""
    return (run(large) - run(small)) / (large - small)


def test_replaying_a_csv_trace_grows_by_less_than_150_bytes_a_sample(tmp_path: Path) -> None:
    def run(n: int) -> int:
        trace = write_csv(tmp_path / f"trace-{n}.csv", n, seed=n)
        return peak_bytes("record", "replay", str(trace), "-o", str(tmp_path / f"out-{n}.mcap"), cwd=tmp_path)

    per_sample = growth(20_000, 200_000, run)
    assert per_sample < BOUND, f"record replay of a CSV: {per_sample:.0f} B/sample"
    replayed = mcap_io.read_demonstration(tmp_path / "out-200000.mcap")
    assert replayed.n_samples == 200_000  # the long one was read whole, not cut


@pytest.mark.slow
def test_replaying_a_canonical_log_grows_by_less_than_150_bytes_a_sample(tmp_path: Path) -> None:
    def run(n: int) -> int:
        log = write_log(tmp_path / f"log-{n}.mcap", n, seed=n)
        return peak_bytes("record", "replay", str(log), "-o", str(tmp_path / f"out-{n}.mcap"), cwd=tmp_path)

    per_sample = growth(20_000, 200_000, run)
    assert per_sample < BOUND, f"record replay of an MCAP log: {per_sample:.0f} B/sample"
    assert mcap_io.read_demonstration(tmp_path / "out-200000.mcap").n_samples == 200_000


def stretched_line_drawing(path: Path, n: int, seed: int) -> Path:
    """A simulated line-drawing take (seed ``seed``) stretched in time to n samples at 1 kHz."""
    from ripcli.simulate import scenarios

    demo = scenarios.synthesise("line-drawing", rng=np.random.default_rng(seed))
    times = np.arange(n) / 1000.0
    source = times * (demo.times[-1] / times[-1])
    positions = np.column_stack([np.interp(source, demo.times, demo.positions[:, k]) for k in range(3)])
    mcap_io.write_demonstration(path, Demonstration(times=times, positions=positions, fiducials=demo.fiducials,
                                                    start_ns=1_700_000_000_000_000_000))
    return path


def test_recognising_a_long_log_grows_by_less_than_150_bytes_a_sample(tmp_path: Path) -> None:
    # the scorer held (RIPs, n) cost and DP tables and the pieces' (n, d + 2) rows: 472 B/sample
    takes = [str(stretched_line_drawing(tmp_path / f"take-{seed}.mcap", 3000, seed)) for seed in range(3)]
    model = tmp_path / "model.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-m", "ripcli", "-q", "characterise", *takes, "-o", str(model), "--seed", "0"],
                   cwd=tmp_path, env=env, check=True, capture_output=True, timeout=600)

    def run(n: int) -> int:
        log = stretched_line_drawing(tmp_path / f"log-{n}.mcap", n, seed=7)
        return peak_bytes("recognise", str(log), "-m", str(model), cwd=tmp_path, codes=(0, 3))  # 3: not recognised

    per_sample = growth(20_000, 200_000, run)
    assert per_sample < BOUND, f"recognise: {per_sample:.0f} B/sample"


def test_reading_a_long_canonical_log_holds_each_sample_about_once(tmp_path: Path) -> None:
    # the reader held the poses' identity orientations (32 B/sample) and the Demonstration copied the
    # reader's times and positions: 110 B/sample at the read's peak (RSS, 1e6 samples), now ~50
    import tracemalloc

    n = 200_000
    log = write_log(tmp_path / "long.mcap", n, seed=3)
    tracemalloc.start()
    try:
        demo = mcap_io.read_demonstration(log)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert demo.n_samples == n and demo.orientations is None
    assert peak / n < 75, f"read_demonstration: {peak / n:.0f} B/sample at its peak"  # data alone: 32


@pytest.mark.slow
def test_recognising_a_one_hour_trace_peaks_under_400_mb(tmp_path: Path) -> None:
    # issue 29: a 1-hour trace at 1 kHz (3.6 M samples) recognised in <= 400 MB (431 MB before the reader
    # stopped holding identity orientations and a second copy of the samples; 264 MB after)
    takes = [str(stretched_line_drawing(tmp_path / f"take-{seed}.mcap", 3000, seed)) for seed in range(3)]
    model = tmp_path / "model.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run([sys.executable, "-m", "ripcli", "-q", "characterise", *takes, "-o", str(model), "--seed", "0"],
                   cwd=tmp_path, env=env, check=True, capture_output=True, timeout=600)
    log = stretched_line_drawing(tmp_path / "hour.mcap", 3_600_000, seed=7)
    peak = peak_bytes("recognise", str(log), "-m", str(model), cwd=tmp_path, codes=(0, 3))
    assert peak <= 400 * 2**20, f"recognise of a 1-hour trace: {peak / 2**20:.0f} MB"
