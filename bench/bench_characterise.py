"""Benchmark: characterising three line-drawing demonstrations end to end (section 2.1).

``pipeline.characterise`` -- RIP search and culling (2.1.1-2.1.2), segmentation (2.1.3), one
split/merge EM fit per segment (2.1.4) and, by default, recognition's leave-one-out calibration --
on 3 demonstrations synthesised by ``ripcli.simulate.scenarios.synthesise`` at 100 Hz, with the default
``CharacteriseConfig``. Several demonstration sets (different seeds), each characterised a few
times; the time of each stage comes from the pipeline's progress callback (the bench reads the
clock, the core does not), as CPU time of the process (``time.process_time``: a shared machine's
load does not count). The same runs with ``calibrate=False`` show the paper's steps alone (the
mixtures are bit-identical either way).

Then the scaling in the number of demonstrations (12 line drawings at 1 kHz against the mean of its
4 disjoint sets of 3, the default configuration; quick: 6 and 3) against linear, the calibration's
share of the time, and how close the cheap leave-one-out refits (the default downdated M-step,
``loo_refit="downdate"``, and warm-started EM, ``"warm"``) come to full split/merge refits
(``"full"``): LOO scores, thresholds, and the decisions on held-out correct and wrong-variant drawings.

Run ``python -m bench.bench_characterise [--quick]``.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from typing import Any

import numpy as np

from bench import noise
from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.simulate import scenarios

GOAL_S = 3.0
N_DEMOS = 3
RATE = 100.0  # Hz


def timed_characterise(demos: list, config: pipeline.CharacteriseConfig, seed: int) -> dict[str, Any]:
    """One characterise run: total CPU seconds and those of each stage, from the progress callback."""
    marks: dict[str, float] = {}

    def callback(progress: pipeline.Progress) -> None:
        now = time.process_time()
        if progress.stage == "rips" and progress.done == progress.total:
            marks["rips"] = now
        elif progress.stage == "segment" and progress.done == progress.total:
            marks["segments"] = now

    started = time.process_time()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        result = pipeline.characterise(demos, config, rng=np.random.default_rng(seed), callback=callback)
    ended = time.process_time()
    return {"model": result.model, "total": ended - started, "rips": marks["rips"] - started,
            "mixtures": marks["segments"] - marks["rips"], "calibration": ended - marks["segments"],
            "segments": len(result.segments), "kept": len(result.kept),
            "components": sum(fit.n_components for fit in result.fits), "warnings": len(caught)}


SCALING_GOAL_RATIO = 4.5     # time(12 demonstrations) / time(3), same scenario and rate
SCALING_GOAL_S = 10.0        # 12 demonstrations of the 1 kHz line drawing
CALIBRATION_GOAL_SHARE = 0.25
SCALING_RATE = 1000.0        # Hz, the default of `ripcli record synth`
WRONG = ("skip-dip", "line-elsewhere", "reversed")
SCALING_REPEATS = 5          # runs per count, alternated; the median counts (3 left the ratio +-0.2 between runs)
CHEAP = ("downdate", "warm")  # the cheap leave-one-out refits, each against "full"


def scaling_sets(counts: tuple[int, int]) -> tuple[list, list[list]]:
    """The larger count's demonstrations, and their split into disjoint sets of the smaller count: the
    issue's "at equal length" holds on average exactly (the small sets' mean length is the large set's),
    and the small sets' spread shows how much the figure depends on which demonstrations are drawn
    (independent draws differed by 9 % in mean length, and a 3-demonstration model by 6-9 components)."""
    small, large = counts
    rng = np.random.default_rng([43, large])
    pool = [scenarios.synthesise(rng=rng, rate=SCALING_RATE) for _ in range(large)]
    return pool, [pool[i:i + small] for i in range(0, large, small)]


def _median_run(trials: list[dict[str, Any]]) -> dict[str, Any]:
    return {key: statistics.median(t[key] for t in trials) for key in ("total", "rips", "mixtures", "calibration")}


def scaling(quick: bool) -> tuple[list[str], dict[str, Any]]:
    """characterise of 12 demonstrations (1 kHz) and of each of its 4 disjoint sets of 3, the default
    configuration; median CPU times of SCALING_REPEATS alternated runs; the ratio is time(12) over the
    mean time of the sets of 3."""
    counts = (3, 6) if quick else (3, 12)
    pool, parts = scaling_sets(counts)
    runs: list[tuple[str, list, list[dict[str, Any]]]] = \
        [(f"{counts[0]} (set {i + 1})", part, []) for i, part in enumerate(parts)] + [(str(counts[1]), pool, [])]
    for _ in range(SCALING_REPEATS):
        for _, demos, trials in runs:
            trials.append(timed_characterise(demos, pipeline.CharacteriseConfig(), seed=len(demos)))
    medians = [_median_run(trials) for _, _, trials in runs]
    small = {key: float(np.mean([m[key] for m in medians[:-1]])) for key in medians[0]}
    large = medians[-1]
    md = ["", f"Scaling in the number of demonstrations ({SCALING_RATE:g} Hz line drawings, default "
          f"configuration; CPU seconds, median of {SCALING_REPEATS} alternated runs): {counts[1]} "
          f"demonstrations, and the same demonstrations as {len(parts)} disjoint sets of {counts[0]}:", "",
          "| demonstrations | mean samples | total s | RIPs s | mixtures s | calibration s | calibration share | "
          "components |",
          "|---|---|---|---|---|---|---|---|"]
    rows = [(label, demos, trials[0]["components"], m) for (label, demos, trials), m in zip(runs, medians, strict=True)]
    rows.insert(len(parts), (f"{counts[0]} (mean of the {len(parts)} sets)", pool, None, small))
    for label, demos, components, r in rows:
        md.append(f"| {label} | {np.mean([d.n_samples for d in demos]):.0f} | {r['total']:.2f} | {r['rips']:.2f} | "
                  f"{r['mixtures']:.2f} | {r['calibration']:.2f} | {r['calibration'] / r['total']:.2f} | "
                  f"{'' if components is None else components} |")
    # repeat by repeat (bench.noise): the large set's time over the mean of the small sets' in that repeat
    per_repeat = [runs[-1][2][r]["total"] / float(np.mean([t[r]["total"] for _, _, t in runs[:-1]]))
                  for r in range(SCALING_REPEATS)]
    ratio_spread = noise.Spread.of(per_repeat)
    large_spread = noise.Spread.of(t["total"] for t in runs[-1][2])
    share_spread = noise.Spread.of(max(t[r]["calibration"] / t[r]["total"] for _, _, t in runs)
                                   for r in range(SCALING_REPEATS))
    ratio = ratio_spread.median
    md.append(f"\ntime({counts[1]}) / mean time({counts[0]}), repeat by repeat: **{ratio_spread.text()}** "
              f"(median [min, max] of {SCALING_REPEATS}; linear would be "
              f"{counts[1] / counts[0]:g}; medians against each set of {counts[0]}: "
              + ", ".join(f"{large['total'] / m['total']:.2f}" for m in medians[:-1]) + ").")
    shares = [m["calibration"] / m["total"] for m in medians]
    return md, {"ratio": ratio, "large_s": large["total"], "share": max(shares), "counts": counts,
                "ratio_spread": ratio_spread, "large_spread": large_spread, "share_spread": share_spread}


def calibration_fidelity(quick: bool) -> tuple[list[str], dict[str, Any]]:
    """The cheap leave-one-out refits (CHEAP) against full split/merge refits, on the same models."""
    sets = [(3, [41, 0])] if quick else [(3, [41, 0]), (3, [41, 1]), (3, [41, 2]), (6, [41, 6]), (12, [41, 12])]
    md = ["", "Calibration: leave-one-out scores from the cheap refits (the default downdated M-step, "
          "`loo_refit=\"downdate\"`, and warm-started EM, `\"warm\"`) against full split/merge refits "
          "(`\"full\"`), on the same models (100 Hz; CPU seconds); the decisions are held-out correct "
          "drawings (5 per set) and one drawing of each wrong variant per set, each against the model's "
          "threshold from either calibration.", "",
          "| set | demonstrations | max abs LOO difference downdate / warm (nats/sample) | threshold downdate / "
          "warm / full | calibration s downdate / warm / full | decisions that agree downdate / warm |",
          "|---|---|---|---|---|---|"]
    worst = dict.fromkeys(CHEAP, 0.0)
    agree = dict.fromkeys(CHEAP, 0)
    differences: dict[str, list[float]] = {mode: [] for mode in CHEAP}
    total, speedups = 0, []
    for index, (n, seed) in enumerate(sets):
        rng = np.random.default_rng(seed)
        demos = [scenarios.synthesise(rng=rng, rate=RATE) for _ in range(n)]
        tests = [scenarios.synthesise(rng=rng, rate=RATE) for _ in range(5)] + \
                [scenarios.synthesise(rng=rng, variant=variant, rate=RATE) for variant in WRONG]
        results = {mode: timed_characterise(demos, pipeline.CharacteriseConfig(loo_refit=mode), seed=index)
                   for mode in (*CHEAP, "full")}
        full = results["full"]["model"]
        scores = [recognition.score_demonstration(full, demo).log_likelihood for demo in tests]
        thresholds = {mode: recognition.default_threshold(r["model"].calibration) for mode, r in results.items()}
        same = {}
        for mode in CHEAP:
            gap = np.abs(results[mode]["model"].calibration.loo_scores - full.calibration.loo_scores)
            differences[mode] += gap.tolist()
            worst[mode] = max(worst[mode], float(gap.max()))
            same[mode] = sum((score >= thresholds[mode]) == (score >= thresholds["full"]) for score in scores)
            agree[mode] += same[mode]
        total += len(scores)
        speedups.append(results["full"]["calibration"] / results["downdate"]["calibration"])
        gaps = {mode: float(np.max(np.abs(results[mode]["model"].calibration.loo_scores
                                          - full.calibration.loo_scores))) for mode in CHEAP}
        md.append(f"| {index} | {n} | " + " / ".join(f"{gaps[m]:.3f}" for m in CHEAP) + " | "
                  + " / ".join(f"{thresholds[m]:.2f}" for m in (*CHEAP, "full")) + " | "
                  + " / ".join(f"{results[m]['calibration']:.2f}" for m in (*CHEAP, "full")) + " | "
                  + " / ".join(f"{same[m]}/{len(scores)}" for m in CHEAP) + " |")
    md.append("\nLOO score differences from full refits, median / max over all held-out demonstrations: "
              + "; ".join(f"{mode} {statistics.median(differences[mode]):.2f} / {worst[mode]:.2f}"
                          for mode in CHEAP) + " nats/sample.")
    return md, {"worst": worst["downdate"], "agree": agree["downdate"], "total": total,
                "warm_worst": worst["warm"], "warm_agree": agree["warm"],
                "median_difference": statistics.median(differences["downdate"]),
                "speedup": statistics.median(speedups)}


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
    # the goal repeat by repeat (bench.noise): each repeat's median over the sets
    default_spread = noise.Spread.of(
        statistics.median(rows["default (calibrate=True)"][s * repeats + r]["total"] for s in range(sets))
        for r in range(repeats))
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
    scaling_md, scale = scaling(quick)
    fidelity_md, fidelity = calibration_fidelity(quick)
    md += scaling_md + fidelity_md
    n_small, n_large = scale["counts"]
    return {
        "goals": [
            (f"time({n_large} demonstrations) / time({n_small}) <= {SCALING_GOAL_RATIO:g} at 1 kHz and equal "
             f"length ({n_large} against the mean of its disjoint sets of {n_small}, repeat by repeat; "
             f"{noise.claim(scale['ratio_spread'], SCALING_GOAL_RATIO)})",
             None if quick else noise.at_most(scale["ratio_spread"], SCALING_GOAL_RATIO)),
            (f"12 demonstrations of the 1 kHz line drawing in <= {SCALING_GOAL_S:g} s CPU "
             f"({noise.claim(scale['large_spread'], SCALING_GOAL_S, spec='.1f', unit=' s')})",
             None if quick else noise.at_most(scale["large_spread"], SCALING_GOAL_S)),
            (f"calibration <= {CALIBRATION_GOAL_SHARE:.0%} of characterise's time (each repeat's worst share "
             f"over the runs: {noise.claim(scale['share_spread'], CALIBRATION_GOAL_SHARE)})",
             noise.at_most(scale["share_spread"], CALIBRATION_GOAL_SHARE)),
            (f"cheap leave-one-out calibration keeps the held-out-vs-wrong decisions ({fidelity['agree']}/"
             f"{fidelity['total']} agree with full refits; LOO scores within {fidelity['worst']:.2f} nats/sample, "
             f"median {fidelity['median_difference']:.2f}; warm EM refits: {fidelity['warm_agree']}/"
             f"{fidelity['total']}, within {fidelity['warm_worst']:.2f})",
             fidelity["agree"] == fidelity["total"]),
        ],
        "scaling_ratio": scale["ratio"],
        "scaling_ratio_spread": scale["ratio_spread"].as_dict(),
        "twelve_demos_1khz_s": scale["large_s"],
        "worst_calibration_share": scale["share"],
        "loo_max_abs_difference": fidelity["worst"],
        "loo_median_abs_difference": fidelity["median_difference"],
        "calibration_speedup_downdate_over_full": fidelity["speedup"],
        "title": "Characterise: 3 line-drawing demonstrations end to end",
        "goal": f"pipeline.characterise of {N_DEMOS} line-drawing demonstrations (100 Hz) in <= {GOAL_S:g} s CPU, "
                "with the default configuration (calibration included; each repeat's median over the sets: "
                f"{noise.claim(default_spread, GOAL_S, unit=' s')})",
        "met": noise.at_most(default_spread, GOAL_S),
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
