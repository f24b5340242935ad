"""Benchmark: oriented fiducials -- the paper turned on the table (issue 12).

Six line-drawing demonstrations with the sheet turned (``scenarios.synthesise(turn_objects=True)``:
yaw uniform over +-180 deg, the line fixed on the sheet; seeds 300-305, 100 Hz) are characterised
twice: with the paper's orientation (object-frame RIPs, ripcli.core.frames) and with the
orientations dropped (the paper's point fiducials). Both models reproduce the behaviour in 12 new
scenes at yaws none of the demonstrations had (``random_turned_scene``, seeds 4000-4011); the
error is the distance from each true line end (``LineDrawingGeometry.line_ends``) to the nearest
point of the reproduced path (the spline at 1 kHz) -- generous to the point-only model, which has no
RIP at the line's ends. Recognition: 6 held-out turned demonstrations (seeds 500-505) and 6 with
the line drawn in the sheet's other corner (``line-elsewhere``, seeds 600-605), under the oriented
model's default threshold.

The verdict is taken on a held-out part (bench/splits.py: new demonstrations 1000-1005, scenes 1000-1011,
logs 1100-1105 and 1200-1205, each kind from its own keyed stream), the development part above (the
seeds the section was built on) beside it.

Run ``python -m bench.bench_oriented [--quick] [--json]`` (quick: held out 4 scenes, 3 + 3 logs;
development 2 scenes, 2 + 2 logs).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np

from bench import splits
from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli import reproduce as R
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.model import BehaviourModel
from ripcli.simulate import scenarios

GOAL_M = 0.001
RATE = 100.0


def turned_demo(rng: np.random.Generator, variant: str = "correct") -> Demonstration:
    return scenarios.synthesise(rng=rng, rate=RATE, variant=variant, turn_objects=True)


def without_orientations(demo: Demonstration) -> Demonstration:
    """The same log with every fiducial a point (orientation unknown): the paper's input."""
    tracks = {name: FiducialTrack(times=track.times, positions=track.positions)
              for name, track in demo.fiducials.items()}
    return replace(demo, fiducials=tracks)


def characterise(demos: list[Demonstration], name: str, calibrate: bool) -> BehaviourModel:
    config = pipeline.CharacteriseConfig(calibrate=calibrate)
    return pipeline.characterise(demos, config, rng=np.random.default_rng(1), name=name).model


def line_end_errors(model: BehaviourModel, scene_rng: np.random.Generator, oriented: bool) -> tuple[float, float]:
    """m: distance from the true line start and end to the nearest point of the reproduced path."""
    positions, yaw = scenarios.random_turned_scene(scene_rng)
    orientations = {"paper": scenarios.yaw_quaternion(yaw)} if oriented else None
    result = R.reproduce(model, positions, orientations=orientations)
    _, path = result.sample(1000.0)
    start, end = scenarios.LineDrawingGeometry().line_ends(positions["paper"], yaw=yaw)
    return tuple(float(np.linalg.norm(path - point, axis=1).min()) for point in (start, end))  # type: ignore


STREAMS = {"demos": 0, "scenes": 1, "correct": 2, "elsewhere": 3}


def draw(part: str, kind: str, seed: int) -> np.random.Generator:
    """A development seed's older ``default_rng(seed)``; a held-out seed's own keyed stream per kind
    (bench/splits.py: held-out demonstrations 1000-1005 and scenes 1000-1011 share numbers, not draws)."""
    if part == splits.DEVELOPMENT:
        return np.random.default_rng(seed)
    return splits.held_out_rng(splits.ORIENTED_KEY, seed, STREAMS[kind])


def measure(part: str, quick: bool) -> dict[str, Any]:
    """Both models from one part's demonstrations, reproduced in its scenes, recognising its logs."""
    seeds = splits.ORIENTED_SEEDS[part]
    n_scenes, n_logs = (4, 3) if part == splits.HELD_OUT else (2, 2)
    scene_seeds = seeds["scenes"][:n_scenes] if quick else seeds["scenes"]
    held_out = seeds["correct"][:n_logs] if quick else seeds["correct"]
    elsewhere = seeds["elsewhere"][:n_logs] if quick else seeds["elsewhere"]
    demos = [turned_demo(draw(part, "demos", seed)) for seed in seeds["demos"]]
    yaws = [float(np.degrees(scenarios.paper_yaw({"paper": d.fiducials["paper"].orientations[0]}))) for d in demos]
    started = time.perf_counter()
    oriented = characterise(demos, "turned-paper", calibrate=True)
    learn_s = time.perf_counter() - started
    points = characterise([without_orientations(d) for d in demos], "turned-paper-points", calibrate=False)
    rows, errors = [], {"oriented": [], "points": []}
    for seed in scene_seeds:
        _, yaw = scenarios.random_turned_scene(draw(part, "scenes", seed))
        e_o = line_end_errors(oriented, draw(part, "scenes", seed), oriented=True)
        e_p = line_end_errors(points, draw(part, "scenes", seed), oriented=False)
        errors["oriented"] += list(e_o)
        errors["points"] += list(e_p)
        rows.append(f"| {part} | {seed} | {np.degrees(yaw):.0f} | {e_o[0] * 1000:.2f} / {e_o[1] * 1000:.2f} | "
                    f"{e_p[0] * 1000:.1f} / {e_p[1] * 1000:.1f} |")
    decisions = {"held-out": [], "line-elsewhere": []}
    for label, kind, variant in (("held-out", "correct", "correct"), ("line-elsewhere", "elsewhere", "line-elsewhere")):
        for seed in {"correct": held_out, "elsewhere": elsewhere}[kind]:
            decision = recognition.recognise_log(turned_demo(draw(part, kind, seed), variant), [oriented])
            decisions[label].append((decision.winner == 0, decision.results[0].score.log_likelihood))
    worst_o = max(errors["oriented"])
    recognised = sum(ok for ok, _ in decisions["held-out"])
    rejected = sum(not ok for ok, _ in decisions["line-elsewhere"])
    return {"part": part, "yaws": yaws, "rips": ", ".join(f"{r.label}" for r in oriented.rips), "rows": rows,
            "decisions": decisions, "errors": errors, "learn_s": learn_s,
            "met": worst_o <= GOAL_M and recognised == len(held_out) and rejected == len(elsewhere),
            "recognised": f"{recognised}/{len(held_out)}", "rejected": f"{rejected}/{len(elsewhere)}",
            "worst_mm": worst_o * 1000}


def run(quick: bool = False) -> dict[str, Any]:
    parts = {part: measure(part, quick) for part in (splits.HELD_OUT, splits.DEVELOPMENT)}
    test, development = parts[splits.HELD_OUT], parts[splits.DEVELOPMENT]
    errors = test["errors"]
    worst_o, worst_p = max(errors["oriented"]), max(errors["points"])
    lines = ["The verdict on held-out demonstrations, scenes and logs (new seeds, bench/splits.py); the "
             "development part (demonstrations 300-305, scenes 4000-, logs 500-, 600-) beside it."]
    for part, m in parts.items():
        lines += ["", f"{part}: demonstration yaws (deg): {', '.join(f'{y:.0f}' for y in m['yaws'])}. Oriented "
                      f"model's RIPs: {m['rips']}."]
    lines += ["", "| part | scene seed | yaw deg | oriented: start / end error mm | point-only: start / end error mm |",
              "|---|---|---|---|---|", *test["rows"], *development["rows"], "",
              "| part | logs | recognised by the oriented model | log-likelihoods |", "|---|---|---|---|"]
    lines += [f"| {part} | {label} ({len(v)}) | {sum(ok for ok, _ in v)} | {', '.join(f'{s:.1f}' for _, s in v)} |"
              for part, m in parts.items() for label, v in m["decisions"].items()]
    return {
        "title": "Oriented fiducials: the paper turned on the table",
        "goal": f"oriented model's line ends within {GOAL_M * 1000:.0f} mm in every new scene; held-out "
                f"recognised, line-elsewhere rejected (held-out part: worst {test['worst_mm']:.2f} mm, "
                f"{test['recognised']} recognised, {test['rejected']} rejected; development part: worst "
                f"{development['worst_mm']:.2f} mm, {development['recognised']}, {development['rejected']})",
        "met": test["met"],
        "development_met": development["met"],
        "markdown": "\n".join(lines),
        "oriented_worst_mm": round(worst_o * 1000, 3),
        "oriented_median_mm": round(float(np.median(errors["oriented"])) * 1000, 3),
        "point_only_worst_mm": round(worst_p * 1000, 1),
        "point_only_median_mm": round(float(np.median(errors["points"])) * 1000, 1),
        "held_out_recognised": test["recognised"],
        "line_elsewhere_rejected": test["rejected"],
        "development_worst_mm": round(development["worst_mm"], 3),
        "characterise_s": round(test["learn_s"], 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(quick=args.quick)
    print(json.dumps(result, indent=2) if args.json else result["markdown"])


if __name__ == "__main__":
    main()
