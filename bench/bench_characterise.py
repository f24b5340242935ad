"""Benchmark: characterising three line-drawing demonstrations end to end (section 2.1).

``pipeline.characterise`` -- RIP search and culling (2.1.1-2.1.2), segmentation (2.1.3), one
split/merge EM fit per segment (2.1.4) and, by default, recognition's leave-one-out calibration --
on 3 demonstrations synthesised by ``ripcli.scenarios.synthesise`` at 100 Hz, with the default
``CharacteriseConfig``. Several demonstration sets (different seeds), each characterised a few
times; the time of each stage comes from the pipeline's progress callback (the bench reads the
clock, the core does not). The same runs with ``calibrate=False`` show the paper's steps alone
(the mixtures are bit-identical either way).

Run ``python -m bench.bench_characterise [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from typing import Any

import numpy as np

from ripcli import pipeline, scenarios

GOAL_S = 3.0
N_DEMOS = 3
RATE = 100.0  # Hz


def timed_characterise(demos: list, config: pipeline.CharacteriseConfig, seed: int) -> dict[str, Any]:
    """One characterise run: total seconds and the seconds of each stage, from the progress callback."""
    marks: dict[str, float] = {}

    def callback(progress: pipeline.Progress) -> None:
        now = time.perf_counter()
        if progress.stage == "rips" and progress.done == progress.total:
            marks["rips"] = now
        elif progress.stage == "segment" and progress.done == progress.total:
            marks["segments"] = now

    started = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(seed), callback=callback)
    ended = time.perf_counter()
    return {"total": ended - started, "rips": marks["rips"] - started,
            "mixtures": marks["segments"] - marks["rips"], "calibration": ended - marks["segments"],
            "segments": len(result.segments), "kept": len(result.kept),
            "components": sum(fit.n_components for fit in result.fits), "warnings": len(caught)}


def run(quick: bool = False) -> dict[str, Any]:
    sets = 1 if quick else 3
    repeats = 3 if quick else 5
    configs = {"default (calibrate=True)": pipeline.CharacteriseConfig(),
               "calibrate=False": pipeline.CharacteriseConfig(calibrate=False)}
    rows = {name: [] for name in configs}
    samples = []
    for s in range(sets):
        rng = np.random.default_rng([41, s])
        demos = [scenarios.synthesise(rng=rng, rate=RATE) for _ in range(N_DEMOS)]
        samples += [demo.n_samples for demo in demos]
        for _ in range(repeats):  # alternate so drifting machine load hits both alike
            for name, config in configs.items():
                rows[name].append(timed_characterise(demos, config, seed=s))
    stats = {name: {key: (statistics.median(r[key] for r in runs), min(r[key] for r in runs),
                          max(r[key] for r in runs))
                    for key in ("total", "rips", "mixtures", "calibration")}
             for name, runs in rows.items()}
    default = stats["default (calibrate=True)"]["total"][0]
    paper_only = stats["calibrate=False"]["total"][0]
    md = [f"{sets} set(s) of {N_DEMOS} synthesised line-drawing demonstrations at {RATE:g} Hz "
          f"({min(samples)}-{max(samples)} samples each), each characterised {repeats} times per configuration; "
          "seconds, median [min, max] over the runs.", "",
          "| configuration | total s | RIPs + culling s | mixtures s | calibration s |", "|---|---|---|---|---|"]
    for name, st in stats.items():
        md.append(f"| {name} | " + " | ".join(f"{st[k][0]:.2f} [{st[k][1]:.2f}, {st[k][2]:.2f}]"
                                               for k in ("total", "rips", "mixtures", "calibration")) + " |")
    runs = rows["default (calibrate=True)"]
    md += ["", f"Segments per set: {sorted({r['segments'] for r in runs})}; kept RIPs: "
           f"{sorted({r['kept'] for r in runs})}; mixture components in all: "
           f"{sorted({r['components'] for r in runs})}; warnings raised: {sum(r['warnings'] for r in runs)}."]
    return {
        "title": "Characterise: 3 line-drawing demonstrations end to end",
        "goal": f"pipeline.characterise of {N_DEMOS} line-drawing demonstrations (100 Hz) in < {GOAL_S:g} s, "
                "median, with the default configuration (calibration included)",
        "met": default < GOAL_S,
        "markdown": "\n".join(md),
        "default_median_s": default,
        "calibrate_false_median_s": paper_only,
        "calibration_share": stats["default (calibrate=True)"]["calibration"][0] / default,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one demonstration set, 3 repeats")
    result = run(quick=parser.parse_args().quick)
    print(result.pop("markdown"))
    for key, value in result.items():
        print(f"{key}: {value}")


if __name__ == "__main__":
    main()
