"""Fleet throughput: ``ripcli recognise`` with --jobs 1, --jobs 2 and on a 2-worker Dask cluster on this machine.

The cluster is real: a ``dask scheduler`` and two single-threaded ``dask worker`` processes on
127.0.0.1, so scheduler, workers and client share this machine's two cores (as --jobs 2 does). Logs
are synthesised line drawings at 200 Hz (about the 1000 samples of a ten-second log at 100 Hz), the
models copies of one calibrated model under new names (the cost depends on a model's size). Each
command runs end to end in a fresh interpreter (connect, scatter, read, score, JSON out); runs
alternate so machine load hits all three alike. The per-task overhead is measured apart: trivial
tasks through ``ripcli.api.fleet`` (the same window, ordering and bookkeeping as a real run).
"""

from __future__ import annotations

import operator
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench import noise
from bench.bench_recognise import build_logs, build_models
from ripcli.api import fleet
from tests.support.dask_cluster import dask_cluster


def time_command(args: list[str], cwd: Path) -> tuple[float, bytes]:
    started = time.perf_counter()
    process = subprocess.run([sys.executable, "-m", "ripcli", "recognise", *args], cwd=cwd, capture_output=True,
                             check=False)
    seconds = time.perf_counter() - started
    if process.returncode not in (0, 3):
        raise RuntimeError(f"ripcli recognise failed ({process.returncode}): {process.stderr.decode().strip()}")
    return seconds, process.stdout


def overhead(pool: fleet.Pool, n: int) -> float:
    """Seconds per trivial task through ``pool.map`` (submit, run, return, put in order)."""
    started = time.perf_counter()
    assert len(list(pool.map(operator.add, ["x"] * n, ""))) == n
    return (time.perf_counter() - started) / n


def run(quick: bool) -> dict:
    n_logs, n_models, runs, n_trivial = (16, 2, 1, 300) if quick else (40, 4, noise.MIN_REPEATS, 2000)
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        root = Path(tmp)
        (root / "models").mkdir()
        build_models(root / "models", 1, n_models)
        logs = [path.name for path, _ in build_logs(root, n_logs)]
        (root / "logs.txt").write_text("\n".join(logs) + "\n")
        pairs = n_logs * n_models
        common = ["--logs-from", "logs.txt", "--model", "models", "--json"]
        with dask_cluster(root / "cluster") as cluster:
            variants = {"--jobs 1": ["--jobs", "1"], "--jobs 2": ["--jobs", "2"],
                        "2-worker Dask cluster": ["--scheduler", cluster.address]}
            seconds: dict[str, list[float]] = {name: [] for name in variants}
            outputs: dict[str, bytes] = {}
            for _ in range(runs):
                for name, extra in variants.items():
                    elapsed, outputs[name] = time_command([*common, *extra], root)
                    seconds[name].append(elapsed)
            with fleet.DaskPool(cluster.address) as pool:
                connect_started = time.perf_counter()
                overhead(pool, 1)  # scatter and the first round trip, apart from the steady state
                first_task = time.perf_counter() - connect_started
                dask_overhead = overhead(pool, n_trivial)
            with fleet.ProcessPool(2) as pool:
                overhead(pool, 10)
                process_overhead = overhead(pool, n_trivial)
    serial_overhead = overhead(fleet.SerialPool(), n_trivial)
    medians = {name: float(np.median(values)) for name, values in seconds.items()}
    identical = len(set(outputs.values())) == 1
    rows = [f"| `{name}` | {len(values)} | {medians[name]:.2f} [{min(values):.2f}, {max(values):.2f}] | "
            f"{pairs / medians[name]:.0f} |" for name, values in seconds.items()]
    per_pair = medians["--jobs 1"] / pairs
    markdown = "\n".join([
        f"{n_logs} logs x {n_models} models = {pairs} (log, model) pairs, end to end through `ripcli recognise "
        "--json`.",
        "",
        "| run | runs | seconds, median [min, max] | pairs/s |",
        "|---|---|---|---|",
        *rows,
        "",
        f"The three print identical JSON: {identical}.",
        "",
        "| per-task overhead (trivial task, in order, steady state) | ms |",
        "|---|---|",
        f"| in this process (`--jobs 1`) | {1000 * serial_overhead:.3f} |",
        f"| local process pool, 2 workers (`--jobs 2`) | {1000 * process_overhead:.3f} |",
        f"| Dask, 2 workers on this machine (`--scheduler`) | {1000 * dask_overhead:.3f} |",
        f"| Dask: scatter + first task after connecting | {1000 * first_task:.1f} |",
        "",
        f"One task is one log (all its models): at {n_models} models the scoring costs "
        f"{1000 * per_pair * n_models:.0f} ms a task end to end at --jobs 1, so the Dask overhead is "
        f"{100 * dask_overhead / (per_pair * n_models):.1f} % of a task here.",
    ])
    return {
        "title": "Fleet throughput (recognise on a Dask cluster)",
        "goal": "--scheduler output identical to local; 2-worker cluster pairs/s reported beside --jobs 1/2",
        "met": identical,
        "markdown": markdown,
        "pairs_per_s_jobs1": pairs / medians["--jobs 1"],
        "pairs_per_s_jobs2": pairs / medians["--jobs 2"],
        "pairs_per_s_dask2": pairs / medians["2-worker Dask cluster"],
        "ms_per_pair_jobs1": 1000 * per_pair,
        "ms_overhead_per_task_dask": 1000 * dask_overhead,
        "ms_overhead_per_task_process_pool": 1000 * process_overhead,
    }


if __name__ == "__main__":
    from bench.lasa import bench_main

    bench_main(run, __doc__.splitlines()[0], "the quick subset")
