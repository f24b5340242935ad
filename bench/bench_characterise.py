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
from dataclasses import replace
from typing import Any

import numpy as np

from bench import noise, splits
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


THRESHOLD_GAP_BAR = 1.0   # nats/sample: |cheap threshold - full threshold| (a factor e in density per sample)
NEAR_SHIFT = 0.03        # m: a correct drawing shifted along x by up to this scores down through every threshold
NEAR_DRAWINGS = 21        # near-threshold drawings per set, shifted evenly across the thresholds' crossings
NEAR_MARGIN = 0.001       # m beyond the outermost crossings


def crossing(score, threshold: float, low: float = 0.0, high: float = NEAR_SHIFT, steps: int = 14) -> float:
    """The shift (m) at which ``score(shift)`` falls to ``threshold`` (bisection; the ends if it never does)."""
    if score(low) < threshold:
        return low
    if score(high) >= threshold:
        return high
    for _ in range(steps):
        middle = 0.5 * (low + high)
        low, high = (middle, high) if score(middle) >= threshold else (low, middle)
    return 0.5 * (low + high)


def fidelity_sets(quick: bool) -> list[tuple[str, int, list[int]]]:
    """(part, demonstrations, seed) of the calibration sets (bench.splits: development and held-out seeds)."""
    dev, held = splits.CALIBRATION_SEEDS[splits.DEVELOPMENT], splits.CALIBRATION_SEEDS[splits.HELD_OUT]
    if quick:
        return [(splits.DEVELOPMENT, 3, [41, dev[0]]), (splits.HELD_OUT, 3, [41, held[0]])]
    return ([(splits.DEVELOPMENT, 3, [41, s]) for s in dev] + [(splits.DEVELOPMENT, 6, [41, 6]),
                                                               (splits.DEVELOPMENT, 12, [41, 12])]
            + [(splits.HELD_OUT, 3, [41, s]) for s in held] + [(splits.HELD_OUT, 6, [41, 1006])])


def shifted(demo, offset: float):
    """The drawing moved ``offset`` m along x, its fiducials where they were: a graded wrong drawing."""
    return replace(demo, positions=demo.positions + np.array([offset, 0.0, 0.0]))


def calibration_fidelity(quick: bool) -> tuple[list[str], dict[str, Any]]:
    """The cheap leave-one-out refits (CHEAP) against full split/merge refits, on the same models: LOO
    scores, the threshold gap, and the decisions on correct, wrong-variant and near-threshold drawings."""
    sets = fidelity_sets(quick)
    md = ["", "Calibration: leave-one-out scores from the cheap refits (the default downdated M-step, "
          "`loo_refit=\"downdate\"`, and warm-started EM, `\"warm\"`) against full split/merge refits "
          "(`\"full\"`), on the same models (100 Hz; CPU seconds). Decisions: held-out correct drawings "
          f"(5 per set), one drawing of each wrong variant, and {NEAR_DRAWINGS} near-threshold drawings -- a "
          "correct drawing shifted along x, the shifts spread evenly from 1 mm before the shift at which its "
          "score falls to the lowest of the three thresholds to 1 mm past the highest's (bisection) -- each "
          "against the model's threshold from either calibration. Sets are development or held-out seeds "
          "(bench/splits.py); the verdict is on the "
          "held-out sets.", "",
          "| set | part | demonstrations | max abs LOO difference downdate / warm (nats/sample) | threshold "
          "downdate / warm / full | threshold gap downdate / warm | calibration s downdate / warm / full | "
          "decisions that agree downdate / warm | near-threshold drawings that agree downdate / warm |",
          "|---|---|---|---|---|---|---|---|---|"]
    stats = {part: {"worst": dict.fromkeys(CHEAP, 0.0), "gap": dict.fromkeys(CHEAP, 0.0),
                    "agree": dict.fromkeys(CHEAP, 0), "near_agree": dict.fromkeys(CHEAP, 0),
                    "total": 0, "near": 0, "differences": {mode: [] for mode in CHEAP}}
             for part in (splits.DEVELOPMENT, splits.HELD_OUT)}
    speedups = []
    for index, (part, n, seed) in enumerate(sets):
        st = stats[part]
        rng = np.random.default_rng(seed)
        demos = [scenarios.synthesise(rng=rng, rate=RATE) for _ in range(n)]
        tests = [scenarios.synthesise(rng=rng, rate=RATE) for _ in range(5)] + \
                [scenarios.synthesise(rng=rng, variant=variant, rate=RATE) for variant in WRONG]
        results = {mode: timed_characterise(demos, pipeline.CharacteriseConfig(loo_refit=mode), seed=index)
                   for mode in (*CHEAP, "full")}
        full = results["full"]["model"]
        scores = [recognition.score_demonstration(full, demo).log_likelihood for demo in tests]
        thresholds = {mode: recognition.default_threshold(r["model"].calibration) for mode, r in results.items()}
        def score_at(shift: float, base=tests[0], model=full) -> float:
            return recognition.score_demonstration(model, shifted(base, shift)).log_likelihood

        crossings = [crossing(score_at, t) for t in thresholds.values()]
        shifts = np.linspace(max(min(crossings) - NEAR_MARGIN, 0.0), max(crossings) + NEAR_MARGIN, NEAR_DRAWINGS)
        near = [score_at(float(d)) for d in shifts]
        same, near_same, gaps, thr_gaps = {}, {}, {}, {}
        for mode in CHEAP:
            gap = np.abs(results[mode]["model"].calibration.loo_scores - full.calibration.loo_scores)
            st["differences"][mode] += gap.tolist()
            gaps[mode] = float(gap.max())
            st["worst"][mode] = max(st["worst"][mode], gaps[mode])
            thr_gaps[mode] = abs(thresholds[mode] - thresholds["full"])
            st["gap"][mode] = max(st["gap"][mode], thr_gaps[mode])
            same[mode] = sum((x >= thresholds[mode]) == (x >= thresholds["full"]) for x in scores)
            near_same[mode] = sum((x >= thresholds[mode]) == (x >= thresholds["full"]) for x in near)
            st["agree"][mode] += same[mode]
            st["near_agree"][mode] += near_same[mode]
        st["total"] += len(scores)
        st["near"] += len(near)
        speedups.append(results["full"]["calibration"] / results["downdate"]["calibration"])
        md.append(f"| {index} | {part} | {n} | " + " / ".join(f"{gaps[m]:.3f}" for m in CHEAP) + " | "
                  + " / ".join(f"{thresholds[m]:.2f}" for m in (*CHEAP, "full")) + " | "
                  + " / ".join(f"{thr_gaps[m]:.2f}" for m in CHEAP) + " | "
                  + " / ".join(f"{results[m]['calibration']:.2f}" for m in (*CHEAP, "full")) + " | "
                  + " / ".join(f"{same[m]}/{len(scores)}" for m in CHEAP) + " | "
                  + " / ".join(f"{near_same[m]}/{len(near)}" for m in CHEAP) + " |")
    for part, st in stats.items():
        md.append(f"\n{part} sets: LOO score differences from full refits, median / max over the held-out "
                  "demonstrations: " + "; ".join(f"{mode} {statistics.median(st['differences'][mode]):.2f} / "
                                                 f"{st['worst'][mode]:.2f}" for mode in CHEAP)
                  + f" nats/sample; largest threshold gap downdate {st['gap']['downdate']:.2f}, warm "
                  f"{st['gap']['warm']:.2f} (bar {THRESHOLD_GAP_BAR:g}); near-threshold drawings "
                  f"{st['near_agree']['downdate']}/{st['near']} agree (downdate).")
    held = stats[splits.HELD_OUT]
    return md, {"worst": held["worst"]["downdate"], "agree": held["agree"]["downdate"], "total": held["total"],
                "warm_worst": held["worst"]["warm"], "warm_agree": held["agree"]["warm"],
                "gap": held["gap"]["downdate"], "warm_gap": held["gap"]["warm"],
                "near": held["near"], "near_agree": held["near_agree"]["downdate"],
                "median_difference": statistics.median(held["differences"]["downdate"]),
                "development_gap": stats[splits.DEVELOPMENT]["gap"]["downdate"],
                "development_agree": f"{stats[splits.DEVELOPMENT]['agree']['downdate']}/"
                                     f"{stats[splits.DEVELOPMENT]['total']}",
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
            (f"cheap leave-one-out calibration keeps the decisions of full refits on the held-out sets: "
             f"correct and wrong drawings {fidelity['agree']}/{fidelity['total']}, near-threshold drawings "
             f"{fidelity['near_agree']}/{fidelity['near']} agree, and the threshold gap <= {THRESHOLD_GAP_BAR:g} "
             f"nats/sample (largest {fidelity['gap']:.2f}; development sets {fidelity['development_gap']:.2f}; "
             f"LOO scores within {fidelity['worst']:.2f}, median {fidelity['median_difference']:.2f}; warm EM "
             f"refits: {fidelity['warm_agree']}/{fidelity['total']}, gap {fidelity['warm_gap']:.2f})",
             None if quick else (fidelity["agree"] == fidelity["total"] and fidelity["near_agree"] == fidelity["near"]
                                 and fidelity["gap"] <= THRESHOLD_GAP_BAR)),
        ],
        "scaling_ratio": scale["ratio"],
        "scaling_ratio_spread": scale["ratio_spread"].as_dict(),
        "twelve_demos_1khz_s": scale["large_s"],
        "worst_calibration_share": scale["share"],
        "loo_max_abs_difference": fidelity["worst"],
        "threshold_gap_downdate_held_out": fidelity["gap"],
        "threshold_gap_downdate_development": fidelity["development_gap"],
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
