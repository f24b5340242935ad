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

Run ``python -m bench.bench_oriented [--quick] [--json]`` (quick: 4 scenes, 3 + 3 logs).
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import replace
from typing import Any

import numpy as np

from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli import reproduce as R
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.model import BehaviourModel
from ripcli.simulate import scenarios

DEMO_SEEDS = tuple(range(300, 306))
SCENE_SEEDS = tuple(range(4000, 4012))
HELD_OUT_SEEDS = tuple(range(500, 506))
ELSEWHERE_SEEDS = tuple(range(600, 606))
GOAL_M = 0.001
RATE = 100.0


def turned_demo(seed: int, variant: str = "correct") -> Demonstration:
    return scenarios.synthesise(rng=np.random.default_rng(seed), rate=RATE, variant=variant, turn_objects=True)


def without_orientations(demo: Demonstration) -> Demonstration:
    """The same log with every fiducial a point (orientation unknown): the paper's input."""
    tracks = {name: FiducialTrack(times=track.times, positions=track.positions)
              for name, track in demo.fiducials.items()}
    return replace(demo, fiducials=tracks)


def characterise(demos: list[Demonstration], name: str, calibrate: bool) -> BehaviourModel:
    config = pipeline.CharacteriseConfig(calibrate=calibrate)
    return pipeline.characterise(demos, config, rng=np.random.default_rng(1), name=name).model


def line_end_errors(model: BehaviourModel, scene_seed: int, oriented: bool) -> tuple[float, float]:
    """m: distance from the true line start and end to the nearest point of the reproduced path."""
    positions, yaw = scenarios.random_turned_scene(np.random.default_rng(scene_seed))
    orientations = {"paper": scenarios.yaw_quaternion(yaw)} if oriented else None
    result = R.reproduce(model, positions, orientations=orientations)
    _, path = result.sample(1000.0)
    start, end = scenarios.LineDrawingGeometry().line_ends(positions["paper"], yaw=yaw)
    return tuple(float(np.linalg.norm(path - point, axis=1).min()) for point in (start, end))  # type: ignore


def run(quick: bool = False) -> dict[str, Any]:
    scene_seeds = SCENE_SEEDS[:4] if quick else SCENE_SEEDS
    held_out = HELD_OUT_SEEDS[:3] if quick else HELD_OUT_SEEDS
    elsewhere = ELSEWHERE_SEEDS[:3] if quick else ELSEWHERE_SEEDS
    demos = [turned_demo(seed) for seed in DEMO_SEEDS]
    yaws = [float(np.degrees(scenarios.paper_yaw({"paper": d.fiducials["paper"].orientations[0]}))) for d in demos]
    started = time.perf_counter()
    oriented = characterise(demos, "turned-paper", calibrate=True)
    learn_s = time.perf_counter() - started
    points = characterise([without_orientations(d) for d in demos], "turned-paper-points", calibrate=False)
    rows, errors = [], {"oriented": [], "points": []}
    for seed in scene_seeds:
        _, yaw = scenarios.random_turned_scene(np.random.default_rng(seed))
        e_o = line_end_errors(oriented, seed, oriented=True)
        e_p = line_end_errors(points, seed, oriented=False)
        errors["oriented"] += list(e_o)
        errors["points"] += list(e_p)
        rows.append(f"| {seed} | {np.degrees(yaw):.0f} | {e_o[0] * 1000:.2f} / {e_o[1] * 1000:.2f} | "
                    f"{e_p[0] * 1000:.1f} / {e_p[1] * 1000:.1f} |")
    decisions = {"held-out": [], "line-elsewhere": []}
    for label, seeds, variant in (("held-out", held_out, "correct"), ("line-elsewhere", elsewhere, "line-elsewhere")):
        for seed in seeds:
            decision = recognition.recognise_log(turned_demo(seed, variant), [oriented])
            decisions[label].append((decision.winner == 0, decision.results[0].score.log_likelihood))
    worst_o, worst_p = max(errors["oriented"]), max(errors["points"])
    recognised = sum(ok for ok, _ in decisions["held-out"])
    rejected = sum(not ok for ok, _ in decisions["line-elsewhere"])
    frames = ", ".join(f"{r.label}" for r in oriented.rips)
    markdown = "\n".join([
        f"Demonstration yaws (deg): {', '.join(f'{y:.0f}' for y in yaws)}. Oriented model's RIPs: {frames}.",
        "",
        "| scene seed | yaw deg | oriented: start / end error mm | point-only: start / end error mm |",
        "|---|---|---|---|", *rows, "",
        "| logs | recognised by the oriented model | log-likelihoods |",
        "|---|---|---|",
        *(f"| {label} ({len(v)}) | {sum(ok for ok, _ in v)} | {', '.join(f'{s:.1f}' for _, s in v)} |"
          for label, v in decisions.items()),
    ])
    return {
        "title": "Oriented fiducials: the paper turned on the table",
        "goal": f"oriented model's line ends within {GOAL_M * 1000:.0f} mm in every new scene; held-out "
                f"recognised, line-elsewhere rejected",
        "met": worst_o <= GOAL_M and recognised == len(held_out) and rejected == len(elsewhere),
        "markdown": markdown,
        "oriented_worst_mm": round(worst_o * 1000, 3),
        "oriented_median_mm": round(float(np.median(errors["oriented"])) * 1000, 3),
        "point_only_worst_mm": round(worst_p * 1000, 1),
        "point_only_median_mm": round(float(np.median(errors["points"])) * 1000, 1),
        "held_out_recognised": f"{recognised}/{len(held_out)}",
        "line_elsewhere_rejected": f"{rejected}/{len(elsewhere)}",
        "characterise_s": round(learn_s, 1),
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
