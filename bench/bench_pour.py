"""Benchmark: the tool's orientation learnt, reproduced and recognised on the pour (issue 30, goals 3-5).

Per seed (0-4; quick: 0-1), 8 pours (``ripcli.simulate.pour``, 100 Hz) are characterised (seed = the
set's, calibrated) and

* reproduced in 12 new scenes (quick: 6; the cup's position and yaw new, ``random_pour_scene``) by both
  variants: at the pour RIP's passing time, the angle between the path's orientation and the intended
  pour (``pour_target``: R_cup R_y(100 deg)), and the distance from the intended pour point;
* held against 12 held-out pours (quick: 6) and as many ``no-tilt``, ``wrong-way`` and ``wobble`` ones
  (the same moves, the jug upright, tilted the other way, or a correct pour rocked 60 degrees mid-carry):
  the recognition AUC of the model's margin (correct
  against each wrong variant; the Mann-Whitney statistic, ties half), and how many of each are
  recognised. The same logs with the orientation dropped, under the model of the same pours with the
  orientation dropped, are the baseline: what ripcli could tell before it kept the orientation.

Goals: orientation error <= 5 degrees and position error <= 2 mm at the pour in every new scene, AUC
>= 0.99 against every wrong variant. Run ``python -m bench.bench_pour [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import warnings
from typing import Any

import numpy as np

from ripcli import characterise as pipeline
from ripcli import reproduce as R
from ripcli.core import rotations
from ripcli.core.demonstration import Demonstration
from ripcli.recognise import recognise_log
from ripcli.simulate.pour import pour_target, random_pour_scene, synthesise_pour

N_DEMOS = 8
RATE = 100.0
GOAL_DEGREES = 5.0
GOAL_MM = 2.0
GOAL_AUC = 0.99
VARIANTS = ("no-tilt", "wrong-way", "wobble")


def position_only(demo: Demonstration) -> Demonstration:
    return Demonstration(times=demo.times, positions=demo.positions, fiducials=demo.fiducials,
                         start_ns=demo.start_ns, metadata=demo.metadata)


def auc(positives: list[float], negatives: list[float]) -> float:
    """P(a positive scores above a negative), ties counting half (the Mann-Whitney U / (m n))."""
    wins = sum((p > n) + 0.5 * (p == n) for p in positives for n in negatives)
    return wins / (len(positives) * len(negatives))


def pour_rip(model: Any) -> int:
    """The RIP at the cup in mid-behaviour: where the jug pours."""
    return min((r for r, rip in enumerate(model.rips) if rip.fiducials == ("cup",)),
               key=lambda r: abs(model.rips[r].normalised_time - 0.5))


def seed_rows(seed: int, n_scenes: int, n_logs: int) -> dict[str, Any]:
    rng = np.random.default_rng([seed, 0])
    demos = [synthesise_pour(rng=rng, rate=RATE) for _ in range(N_DEMOS)]
    model = pipeline.characterise(demos, pipeline.CharacteriseConfig(), rng=np.random.default_rng(seed)).model
    baseline = pipeline.characterise([position_only(d) for d in demos], pipeline.CharacteriseConfig(),
                                     rng=np.random.default_rng(seed)).model
    r = pour_rip(model)
    errors: dict[str, list[tuple[float, float]]] = {"robust": [], "literal": []}
    scenes = np.random.default_rng([seed, 1])
    for _ in range(n_scenes):
        scene, orientations = random_pour_scene(scenes)
        position, wanted = pour_target(scene, orientations)
        for variant in errors:
            path = R.reproduce(model, scene, orientations=orientations, config=R.ReproductionConfig(variant=variant))
            t = float(path.rip_times[r])
            degrees = float(np.degrees(rotations.angles(path.orientation_at(np.array([t]))[0], wanted)))
            errors[variant].append((degrees, 1e3 * float(np.linalg.norm(path.spline(t) - position))))
    logs = np.random.default_rng([seed, 2])
    margins: dict[str, dict[str, list[float]]] = {"oriented": {}, "position only": {}}
    recognised: dict[str, int] = {}
    for variant in ("correct", *VARIANTS):
        held_out = [synthesise_pour(rng=logs, rate=RATE, variant=variant) for _ in range(n_logs)]
        results = [recognise_log(log, [model]).results[0] for log in held_out]
        margins["oriented"][variant] = [result.margin for result in results]
        recognised[variant] = sum(result.recognised for result in results)
        margins["position only"][variant] = [recognise_log(position_only(log), [baseline]).results[0].margin
                                             for log in held_out]
    return {"seed": seed, "errors": errors, "margins": margins, "recognised": recognised, "n_logs": n_logs,
            "pour_spread_degrees": model.rips[r].orientation_spread}


def markdown(rows: list[dict[str, Any]], summary: dict[str, Any]) -> str:
    lines = [f"{N_DEMOS} pours per seed ({len(rows)} seeds), characterised with the tool's orientation; "
             "reproduced in new scenes (the cup moved and turned), and held against held-out pours and the "
             "wrong variants. Errors at the pour RIP's passing time against the intended pour pose.", "",
             "| seed | pour RIP spread ° | variant | scenes | orientation error ° median / max | "
             "position error mm median / max |", "|---|---|---|---|---|---|"]
    for row in rows:
        for variant, values in row["errors"].items():
            degrees, mm = [v[0] for v in values], [v[1] for v in values]
            lines.append(f"| {row['seed']} | {row['pour_spread_degrees']:.2f} | {variant} | {len(values)} | "
                         f"{statistics.median(degrees):.2f} / {max(degrees):.2f} | "
                         f"{statistics.median(mm):.2f} / {max(mm):.2f} |")
    lines += ["", "| seed | model | " + " | ".join(f"AUC vs {v}" for v in VARIANTS) + " | recognised: "
              + " / ".join(("correct", *VARIANTS)) + " |", "|---|---|" + "---|" * len(VARIANTS) + "---|"]
    for row in rows:
        for kind, margins in row["margins"].items():
            aucs = [auc(margins["correct"], margins[v]) for v in VARIANTS]
            counts = (" / ".join(f"{row['recognised'][v]}/{row['n_logs']}" for v in ("correct", *VARIANTS))
                      if kind == "oriented" else "-")
            lines.append(f"| {row['seed']} | {kind} | " + " | ".join(f"{a:.3f}" for a in aucs) + f" | {counts} |")
    lines += ["", f"Worst over seeds: orientation error {summary['max_orientation_error_degrees']:.2f}°, position "
              f"error {summary['max_position_error_mm']:.2f} mm, AUC {summary['min_auc']:.3f} (position only: "
              f"{summary['baseline_min_auc']:.3f})."]
    return "\n".join(lines)


def run(quick: bool = False) -> dict[str, Any]:
    seeds = range(2) if quick else range(5)
    n = 6 if quick else 12
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sets' transit and calibration warnings are not the subject
        rows = [seed_rows(seed, n, n) for seed in seeds]
    every = [value for row in rows for values in row["errors"].values() for value in values]
    aucs = [auc(row["margins"]["oriented"]["correct"], row["margins"]["oriented"][v]) for row in rows for v in VARIANTS]
    baseline = [auc(row["margins"]["position only"]["correct"], row["margins"]["position only"][v])
                for row in rows for v in VARIANTS]
    summary = {"max_orientation_error_degrees": max(v[0] for v in every),
               "max_position_error_mm": max(v[1] for v in every), "min_auc": min(aucs),
               "baseline_min_auc": min(baseline)}
    reproduced = (summary["max_orientation_error_degrees"] <= GOAL_DEGREES
                  and summary["max_position_error_mm"] <= GOAL_MM)
    return {
        "title": "The pour: the tool's orientation learnt, reproduced and recognised (issue 30)",
        "goal": (f"in {n} new scenes per seed the pour is within {GOAL_DEGREES:g} degrees and {GOAL_MM:g} mm; "
                 f"held-out pours against {', '.join(VARIANTS)} AUC >= {GOAL_AUC}"),
        "met": reproduced and summary["min_auc"] >= GOAL_AUC,
        "goals": [[f"orientation <= {GOAL_DEGREES:g} deg and position <= {GOAL_MM:g} mm at the pour", reproduced],
                  [f"AUC >= {GOAL_AUC} against every wrong variant", summary["min_auc"] >= GOAL_AUC]],
        "markdown": markdown(rows, summary),
        **summary,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds, 6 scenes and logs each")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2))
    else:
        print(result["markdown"])


if __name__ == "__main__":
    main()
