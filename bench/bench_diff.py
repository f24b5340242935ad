"""Benchmark: ``ripcli diff``'s tolerances from measurement (issue 32).

For each scenario and each of several demonstration sets (seeds), the same logs are fitted with
three characterise seeds (0, 1, 2) and every pair of fits is diffed: "same" pairs. Then the correct
task's fit (seed 0) is diffed against a model of each wrong variant of the same scenario fitted
from logs of the same seeds: "changed" pairs. Reported per group: the largest RIP offset moved (mm),
the largest segment Cauchy-Schwarz divergence (nats), the median Frechet distance of the reproduced
paths (mm), the cross-recognition loss (the larger over the two models of the median drop in score,
nats/sample, from its own reproduction to the other's), and the verdict at the default tolerances
(ripcli.compare's DEFAULT_TOLERANCE_*). Goal: every same pair "same", every wrong variant "changed".

the largest angle between paired RIPs' mean tool orientations (degrees; oriented models only).

Scenarios: line-drawing (correct; skip-dip, line-elsewhere, reversed), detour-2 (balanced; through,
skip-press), loop-2d-15 (correct; shrunk, square), pour (correct; no-tilt, wrong-way: the tool's
orientation, issue 30; one log set, two in the full run). 3 demonstrations at 100 Hz; quick: fewer sets.

Run ``python -m bench.bench_diff [--quick] [--json]``.
"""

from __future__ import annotations

import argparse
import itertools
import json
import warnings
from typing import Any

import numpy as np

from ripcli import characterise as pipeline
from ripcli.compare import (
    DEFAULT_TOLERANCE_DEGREES,
    DEFAULT_TOLERANCE_DIVERGENCE,
    DEFAULT_TOLERANCE_MM,
    DEFAULT_TOLERANCE_SCORE,
    ModelDiff,
    cross_recognition_loss,
    diff_models,
)
from ripcli.simulate import scenarios

CASES = {"line-drawing": ("correct", ("skip-dip", "line-elsewhere", "reversed")),
         "detour-2": ("balanced", ("through", "skip-press")),
         "loop-2d-15": ("correct", ("shrunk", "square")),
         "pour": ("correct", ("no-tilt", "wrong-way"))}
POUR_SETS = {True: 1, False: 2}  # log sets of the pour (its fits and diffs are the slowest: ~30 s a set)
FIT_SEEDS = (0, 1, 2)
N_DEMOS = 3


def demonstrations(scenario: str, variant: str, seed: int, n: int = N_DEMOS) -> list:
    children = np.random.SeedSequence(seed).spawn(n)
    return [scenarios.synthesise(scenario, rng=np.random.default_rng(c), variant=variant, rate=100.0, index=i)
            for i, c in enumerate(children)]


def fit(demos: list, seed: int, name: str):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return pipeline.characterise(demos, pipeline.CharacteriseConfig(), rng=np.random.default_rng(seed),
                                     name=name).model


def figures(diff: ModelDiff) -> dict[str, Any]:
    offsets = [r.offset_moved_mm for r in diff.rips]
    divergences = [s.cauchy_schwarz for s in diff.segments if s.cauchy_schwarz is not None]
    scenes = [s for s in diff.scenes if s.frechet_mm is not None]
    loss = max(cross_recognition_loss(scenes, "a", "b"), cross_recognition_loss(scenes, "b", "a")) if scenes else None
    turned = [r.orientation_degrees for r in diff.rips if r.orientation_degrees is not None]
    return {"orientation_deg": max(turned) if turned else None, "offset_mm": max(offsets, default=0.0),
            "cs_nats": max(divergences, default=0.0), "loss_nats": loss,
            "frechet_mm": diff.frechet_median_mm, "same": diff.same,
            "first": diff.changes[0].message if diff.changes and not diff.same else ""}


def measure(quick: bool) -> list[dict[str, Any]]:
    rows = []
    log_seeds = (11, 12) if quick else (11, 12, 13, 14)
    for scenario, (correct, wrong) in CASES.items():
        for log_seed in log_seeds[:POUR_SETS[quick]] if scenario == "pour" else log_seeds:
            demos = demonstrations(scenario, correct, log_seed)
            models = [fit(demos, s, scenario) for s in FIT_SEEDS]
            for (i, a), (j, b) in itertools.combinations(enumerate(models), 2):
                d = diff_models(a, b, rng=np.random.default_rng(0))
                rows.append({"scenario": scenario, "pair": f"seed {i} vs {j}", "logs": log_seed, "expect": "same",
                             **figures(d)})
            for variant in wrong:
                other = fit(demonstrations(scenario, variant, log_seed), 0, scenario)
                try:
                    d = diff_models(models[0], other, rng=np.random.default_rng(0))
                    rows.append({"scenario": scenario, "pair": variant, "logs": log_seed, "expect": "changed",
                                 **figures(d)})
                except pipeline_errors() as exc:  # no RIP in common: refused, which is "changed" too
                    rows.append({"scenario": scenario, "pair": variant, "logs": log_seed, "expect": "changed",
                                 "orientation_deg": None, "offset_mm": None, "cs_nats": None, "frechet_mm": None,
                                 "loss_nats": None,
                                 "same": False,
                                 "first": f"refused: {exc}"})
    return rows


def pipeline_errors() -> tuple[type[BaseException], ...]:
    from ripcli.errors import NotApplicableError

    return (NotApplicableError,)


def _fmt(value: Any) -> str:
    return "-" if value is None else f"{value:.3g}"


def markdown(rows: list[dict[str, Any]]) -> str:
    lines = ["| scenario | pair | logs | expected | max offset moved mm | max CS nats | median Frechet mm | "
             "cross-recognition loss nats/sample | max RIP orientation turned deg | verdict | first change |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scenario']} | {r['pair']} | {r['logs']} | {r['expect']} | {_fmt(r['offset_mm'])} | "
                     f"{_fmt(r['cs_nats'])} | {_fmt(r['frechet_mm'])} | {_fmt(r['loss_nats'])} | "
                     f"{_fmt(r.get('orientation_deg'))} | "
                     f"{'same' if r['same'] else 'changed'} | "
                     f"{r['first'][:90]} |")
    return "\n".join(lines)


def run(quick: bool = False) -> dict[str, Any]:
    rows = measure(quick)
    same = [r for r in rows if r["expect"] == "same"]
    changed = [r for r in rows if r["expect"] == "changed"]
    worst = {key: max((r[key] for r in same if r[key] is not None), default=0.0)
             for key in ("offset_mm", "cs_nats", "frechet_mm", "loss_nats", "orientation_deg")}
    least = {key: min((r[key] for r in changed if r[key] is not None), default=None)
             for key in ("offset_mm", "cs_nats", "frechet_mm", "loss_nats", "orientation_deg")}
    met = all(r["same"] for r in same) and not any(r["same"] for r in changed)
    return {
        "title": "Model diff: tolerances from measurement",
        "goal": "every refit of the same logs with another seed 'same', every wrong variant's model 'changed' "
                f"(defaults {DEFAULT_TOLERANCE_MM:g} mm, {DEFAULT_TOLERANCE_DIVERGENCE:g} nats, "
                f"{DEFAULT_TOLERANCE_SCORE:g} nats/sample, {DEFAULT_TOLERANCE_DEGREES:g} degrees)",
        "met": met,
        "same_pairs": len(same), "same_judged_same": sum(r["same"] for r in same),
        "wrong_pairs": len(changed), "wrong_judged_changed": sum(not r["same"] for r in changed),
        "same_worst_offset_mm": worst["offset_mm"], "same_worst_cs_nats": worst["cs_nats"],
        "same_worst_frechet_mm": worst["frechet_mm"], "same_worst_loss_nats": worst["loss_nats"],
        "same_worst_orientation_deg": worst["orientation_deg"],
        "rows": rows,
        "markdown": markdown(rows),
        **{f"wrong_least_{k}": v for k, v in least.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2))
    else:
        print(result["markdown"])


if __name__ == "__main__":
    main()
