"""Recognition throughput: 100 logs x 30 models, end to end through ``ripcli recognise``.

Models are characterised (and calibrated) from a few distinct seeds of the synthesised line-drawing
task and copied under new names up to 30: the scoring cost depends on a model's size (RIPs,
segments, components), not on which demonstrations it came from. Logs are synthesised drawings of
every variant (70 % correct), logged at 200 Hz: 750-1450 samples each, about the 1000 of a
ten-second log at 100 Hz. Reported: the library's own scoring loop (one process) and the command
with --jobs 1 and --jobs 2 (a fresh interpreter each, MCAP reading and JSON output included;
three runs each, alternating, median [min, max]; quick: one), and whether the decisions were right.
The goal is judged on the full size only: a quick run (20 logs x 6 models) reports its numbers
without a verdict.
"""

from __future__ import annotations

import json
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench import noise
from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.io import mcap as mcap_io
from ripcli.io.model_file import load_model, save_model
from ripcli.simulate import scenarios

GOAL_SECONDS = 3.0  # issue 11 (was 10 s; 6.3-6.65 s measured before the speed work)
RATE = 200.0  # Hz: the drawings last 4-7 s, so this gives about the samples of a 10 s log at 100 Hz
WRONG = ("skip-dip", "line-elsewhere", "reversed")


def refit_with(config: pipeline.CharacteriseConfig, seed: int):
    """characterise's own fit, seeded per segment: what calibrate refits without each demonstration."""
    def refit(segment, index):
        return pipeline.fit_segment(segment, config, np.random.default_rng([seed, index]), index).mixture
    return refit


def build_models(directory: Path, n_distinct: int, n_models: int) -> list[Path]:
    """``n_models`` calibrated model files, cycling through ``n_distinct`` characterisations."""
    config = pipeline.CharacteriseConfig(iterations=20, calibrate=False)
    distinct = []
    for seed in range(n_distinct):
        rng = np.random.default_rng([7, seed])
        demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(3)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = pipeline.characterise(demos, config, rng=np.random.default_rng(seed))
            refit = refit_with(config, seed)
            calibration = recognition.calibration_from_held_out(demos, result.model, result.segments, refit)
        distinct.append(replace(result.model, calibration=calibration))
    paths = []
    for i in range(n_models):
        path = directory / f"model-{i:02d}.json"
        save_model(path, replace(distinct[i % n_distinct], name=f"line-drawing-{i:02d}"))
        paths.append(path)
    return paths


def build_logs(directory: Path, n_logs: int) -> list[tuple[Path, str]]:
    rng = np.random.default_rng(11)
    logs = []
    for i in range(n_logs):
        variant = WRONG[(i // 10) % 3] if i % 10 >= 7 else "correct"
        path = directory / f"log-{i:03d}-{variant}.mcap"
        mcap_io.write_demonstration(path, scenarios.synthesise(rng=rng, variant=variant, rate=RATE))
        logs.append((path, variant))
    return logs


def time_library(model_paths: list[Path], logs: list[tuple[Path, str]]) -> tuple[float, float, int]:
    """Wall and CPU seconds to score every pair in this process (files already read), and the pair count."""
    models = [load_model(path) for path in model_paths]
    demos = [mcap_io.read_demonstration(path) for path, _ in logs]
    started, cpu = time.perf_counter(), time.process_time()
    for demo in demos:
        recognition.recognise_log(demo, models)
    return time.perf_counter() - started, time.process_time() - cpu, len(models) * len(demos)


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def time_command(model_dir: Path, logs: list[tuple[Path, str]], jobs: int) -> tuple[float, float, str, int]:
    """Wall seconds, CPU seconds (the command and its workers), stdout and exit code of one run."""
    command = [sys.executable, "-m", "ripcli", "recognise", *(str(path) for path, _ in logs),
               "--model", str(model_dir), "--json", "--jobs", str(jobs)]
    started, cpu = time.perf_counter(), _children_cpu()
    process = subprocess.run(command, capture_output=True, text=True, check=False)
    seconds = time.perf_counter() - started
    if process.returncode not in (0, 3):
        raise RuntimeError(f"ripcli recognise failed ({process.returncode}): {process.stderr.strip()}")
    return seconds, _children_cpu() - cpu, process.stdout, process.returncode


def spread(values: list[float]) -> str:
    return f"{np.median(values):.2f} [{min(values):.2f}, {max(values):.2f}]"


def run(quick: bool) -> dict:
    n_logs, n_models, n_distinct = (20, 6, 2) if quick else (100, 30, 5)
    with tempfile.TemporaryDirectory(prefix="bench-recognise-") as tmp:
        root = Path(tmp)
        (root / "models").mkdir()
        model_paths = build_models(root / "models", n_distinct, n_models)
        logs = build_logs(root, n_logs)
        samples = [mcap_io.read_demonstration(path).n_samples for path, _ in logs]
        library_seconds, library_cpu, pairs = time_library(model_paths, logs)
        ones, twos, one_cpus, two_cpus = [], [], [], []
        for _ in range(1 if quick else noise.MIN_REPEATS):  # interleaved: drifting load hits both alike
            seconds, cpu, one_out, _ = time_command(root / "models", logs, 1)
            ones.append(seconds)
            one_cpus.append(cpu)
            seconds, cpu, two_out, code = time_command(root / "models", logs, 2)
            twos.append(seconds)
            two_cpus.append(cpu)
    one_seconds, two_seconds = float(np.median(ones)), float(np.median(twos))
    decisions = json.loads(two_out)["decisions"]
    verdicts = [(decision["recognised"], variant == "correct")
                for decision, (_, variant) in zip(decisions, logs, strict=True)]
    right = sum(got == expected for got, expected in verdicts)
    n_correct = sum(expected for _, expected in verdicts)
    recognised = sum(got and expected for got, expected in verdicts)
    markdown = "\n".join([
        f"{n_logs} logs ({min(samples)}-{max(samples)} samples each, mean {np.mean(samples):.0f}) x "
        f"{n_models} models = {pairs} pairs.",
        "",
        "| run | runs | seconds, median [min, max] | pairs/s | CPU seconds (median) | CPU ms per pair |",
        "|---|---|---|---|---|---|",
        f"| library loop, 1 process (scoring only) | 1 | {library_seconds:.2f} | {pairs / library_seconds:.0f} "
        f"| {library_cpu:.2f} | {1000 * library_cpu / pairs:.2f} |",
        f"| `ripcli recognise --jobs 1` (end to end) | {len(ones)} | {spread(ones)} | {pairs / one_seconds:.0f} "
        f"| {np.median(one_cpus):.2f} | {1000 * np.median(one_cpus) / pairs:.2f} |",
        f"| `ripcli recognise --jobs 2` (end to end) | {len(twos)} | {spread(twos)} | {pairs / two_seconds:.0f} "
        f"| {np.median(two_cpus):.2f} | {1000 * np.median(two_cpus) / pairs:.2f} |",
        "",
        "CPU seconds: this process's (library) or the command's and its workers' (getrusage), which a busy "
        "machine inflates far less than the wall time.",
        "",
        f"Decisions right: {right}/{n_logs} (held-out correct recognised {recognised}/{n_correct}; "
        f"wrong variants rejected {right - recognised}/{n_logs - n_correct}). "
        f"--jobs 1 and --jobs 2 print identical JSON: {one_out == two_out}. Exit code {code}.",
    ])
    return {
        "title": "Recognition throughput",
        "goal": f"100 logs x 30 models in <= {GOAL_SECONDS:g} s with `ripcli recognise --jobs 2` (wall: "
                f"{noise.claim(noise.Spread.of(twos), GOAL_SECONDS, unit=' s')}), identical output to --jobs 1"
                + (f" (quick: a {n_logs} x {n_models} subset, no verdict)" if quick else ""),
        "met": None if quick else noise.both(noise.at_most(noise.Spread.of(twos), GOAL_SECONDS), one_out == two_out),
        "markdown": markdown,
        "library_seconds": library_seconds,
        "jobs1_seconds": one_seconds,
        "jobs2_seconds": two_seconds,
        "speedup_jobs2": one_seconds / two_seconds,
        "ms_per_pair_library": 1000 * library_seconds / pairs,
        "cpu_ms_per_pair_library": 1000 * library_cpu / pairs,
        "jobs2_cpu_seconds": float(np.median(two_cpus)),
        "decisions_right": f"{right}/{n_logs}",
    }


if __name__ == "__main__":
    from bench.lasa import bench_main

    bench_main(run, __doc__.splitlines()[0], "the quick subset")
