"""Benchmark: reproduction (section 2.2) of the line-drawing behaviour -- time, cost and outcome.

The model is characterised once from four synthesised line-drawing demonstrations (seeds 100-103,
ripcli.simulate.scenarios + ripcli.characterise.characterise). For new scenes (seeds none of the demonstrations
used) it reports, per method:

* CPU time of one reproduction (median, min, max over scenes x repeats: 12 scenes x 7
  repeats, the slow ``literal`` and ``robust+wall`` 12 x 3; quick: 4 x 3, the slow ones 2 x 1; the
  goals: a median of at most 30 ms for the robust default, at most 3x the GMR mean path's), its
  ratio to robust's median, and the Nelder-Mead evaluations it spent;
* the outcome of executing the path on the simulated stylus, judged by
  ripcli.simulate.scenarios.line_drawing_checks: dipped, wall crossings, line start / end errors;
* skipped points (section 2.2.2 step 3) and the least log-density along the path.

Methods: ``robust`` (the default), ``literal`` (the paper as written), ``gmr`` (the GMR mean,
the approach the paper argues against) and ``robust+wall`` (robust, with the cup's wall below the
rim given as 444 ball obstacles: the extra cost term of section 1). A second table puts the first
three on a two-route model (half the demonstrations pass left of the line, half right), where the
mean path runs through the empty middle.

The outcome specification is judged on a held-out part (bench/splits.py): a model characterised from
new demonstrations (1000-1003) reproduced once in 12 new scenes (1000-1011; quick: 2, robust+wall 1),
by robust and robust+wall; the development part above (the model and scenes that chose the join
low-pass) is beside it. The timing goals tune nothing and stay on the development part.

Run ``python -m bench.bench_reproduce [--quick] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from bench import noise, splits
from ripcli import characterise as pipeline
from ripcli import reproduce as R
from ripcli.core.normalisation import FULL
from ripcli.core.obstacles import Sphere
from ripcli.gmm import GaussianMixture, log_density
from ripcli.model import DISPLACEMENT, BehaviourModel, ModelRip, SegmentModel
from ripcli.simulate import scenarios
from ripcli.simulate.stylus import tracking_error

GOAL_S = 0.030           # robust line-drawing reproduction, median (issue 11: replanning rate)
GOAL_GMR_RATIO = 3.0     # ... and at most this many times the GMR mean path's time in the same run
# Specification (issues 11 and 15), per scene set: every dip, no wall crossing, no skipped point, line
# ends within 0.5 mm. Compared on the real values (no rounding: 0.749 mm does not pass 0.7).
SPECIFICATION = {"robust": {"dipped": 12, "wall_crossings": 0, "skipped": 0, "max_line_error_mm": 0.5},
                 "robust+wall": {"dipped": 12, "wall_crossings": 0, "skipped": 0, "max_line_error_mm": 0.5}}
# RATCHET, not a specification: max tracking error no worse than measured before the compact mixtures
# (0.7 mm, the implementation's own figure then); a regression guard that may be lowered, never raised.
RATCHET = {"robust": {"max_tracking_mm": 0.7}, "robust+wall": {"max_tracking_mm": 0.7}}
DEMO_SEEDS = splits.REPRODUCE_SEEDS[splits.DEVELOPMENT]
SCENE_SEEDS = splits.REPRODUCE_SCENES[splits.DEVELOPMENT]
METHODS = ("robust", "literal", "gmr", "robust+wall")
SLOW = ("literal", "robust+wall")  # about 1-2 s each: fewer scenes and repeats


def line_drawing_demos(part: str = splits.DEVELOPMENT) -> list:
    """The line-drawing model's 4 demonstrations of a part (bench/splits.py): development seeds 100-103
    (``default_rng(seed)``), held-out 1000-1003 (keyed streams)."""
    return [scenarios.synthesise(rng=line_drawing_rng(part, seed, 0), rate=100.0)
            for seed in splits.REPRODUCE_SEEDS[part]]


def line_drawing_rng(part: str, seed: int, stream: int) -> np.random.Generator:
    """Stream 0: a demonstration, 1: a scene."""
    if part == splits.DEVELOPMENT:
        return np.random.default_rng(seed)
    return splits.held_out_rng(splits.REPRODUCE_KEY, seed, stream)


def line_drawing_scenes(part: str, count: int | None = None) -> list[dict]:
    return [scenarios.random_scene(line_drawing_rng(part, seed, 1)) for seed in splits.REPRODUCE_SCENES[part][:count]]


def line_drawing_model(part: str = splits.DEVELOPMENT) -> BehaviourModel:
    demos = line_drawing_demos(part)
    config = pipeline.CharacteriseConfig(calibrate=False)  # calibration serves recognition only
    return pipeline.characterise(demos, config, rng=np.random.default_rng(1), name="line-drawing").model


def timed(fn: Callable[[], Any], repeats: int) -> tuple[list[float], Any]:
    """CPU seconds of each call (time.process_time: the machine is shared, wall-clock is noise there)."""
    times, value = [], None
    for _ in range(repeats):
        started = time.process_time()
        value = fn()
        times.append(time.process_time() - started)
    return times, value


def cup_wall(cup: np.ndarray, radius: float = 0.004) -> list[Sphere]:
    """The cup's wall below the rim as overlapping balls (1.5 radii apart)."""
    g = scenarios.LineDrawingGeometry()
    count = int(np.ceil(2 * np.pi * g.cup_radius / (1.5 * radius)))
    around = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return [Sphere(cup + [g.cup_radius * np.cos(a), g.cup_radius * np.sin(a), h], radius, name="cup wall")
            for h in np.arange(radius, g.rim + 1e-9, 1.5 * radius) for a in around]


def reproducer(method: str) -> Callable[[BehaviourModel, dict], R.Reproduction]:
    if method == "gmr":
        return lambda model, scene: R.gmr_path(model, scene)
    if method == "robust+wall":
        return lambda model, scene: R.reproduce(model, scene, obstacles=cup_wall(scene["ink_cup"]))
    config = R.ReproductionConfig(variant=method)
    return lambda model, scene: R.reproduce(model, scene, config=config)


def min_log_density(model: BehaviourModel, result: R.Reproduction) -> float:
    """The least log p(x, T) along the spline (100 Hz), over every segment, in the model's units."""
    times, samples = result.sample(100.0)
    values = []
    for path, segment in zip(result.segments, model.segments, strict=True):
        inside = (times >= path.start_time) & (times <= path.start_time + path.duration)
        rows = np.column_stack([times[inside] - path.start_time, path.normalisation.apply(samples[inside])])
        values.append(float(log_density(rows, segment.mixture).min()))
    return min(values)


def interleaved_timings(model: BehaviourModel, scenes: list[dict], repeats: dict[str, int], n_scenes: dict[str, int],
                        methods: tuple[str, ...] = METHODS) -> tuple[dict[str, list[list[float]]],
                                                                   dict[tuple[str, int], Any]]:
    """CPU seconds of every method's reproductions, per repeat and scene, and the last result per
    (method, scene): repeat by repeat, each repeat running every scene and every method in turn, so a
    shared machine's drifting load hits the methods alike and a ratio can be taken repeat by repeat
    (timed one method after another, the robust / GMR ratio ranged 2.6-4.7 over runs of the same code)."""
    makers = {method: reproducer(method) for method in methods}
    seconds: dict[str, list[list[float]]] = {method: [[] for _ in range(repeats[method])] for method in methods}
    results: dict[tuple[str, int], Any] = {}
    for r in range(max(repeats.values())):
        for k, scene in enumerate(scenes):
            for method in methods:
                if k < n_scenes[method] and r < repeats[method]:
                    times, results[method, k] = timed(lambda s=scene, f=makers[method]: f(model, s), 1)
                    seconds[method][r] += times
    return seconds, results


def line_drawing_rows(model: BehaviourModel, scenes: list[dict], repeats: dict[str, int],
                      n_scenes: dict[str, int], methods: tuple[str, ...] = METHODS) -> list[dict]:
    """Every method on its first ``n_scenes[method]`` scenes, each reproduction timed ``repeats[method]`` times
    (:func:`interleaved_timings`), and the outcomes of executing each scene's path on the stylus."""
    rows = []
    timings, results = interleaved_timings(model, scenes, repeats, n_scenes, methods)
    for method in methods:
        seconds, outcomes = [t for repeat in timings[method] for t in repeat], []
        for k, scene in enumerate(scenes[:n_scenes[method]]):
            result = results[method, k]
            run = R.execute(result, rng=np.random.default_rng(k))
            check = scenarios.line_drawing_checks(run.positions, scene)
            outcomes.append({
                "dipped": check.dipped, "wall": check.passes_through_wall,
                "line_error": max(check.line_start_error, check.line_end_error),
                "skipped": sum(path.n_skipped for path in result.segments),
                "evaluations": result.total_evaluations, "tracking_max": tracking_error(run).max,
                "min_log_density": min_log_density(model, result)})
        rows.append({
            "method": method, "median_ms": 1e3 * statistics.median(seconds),
            "per_repeat_s": timings[method], "min_ms": 1e3 * min(seconds),
            "max_ms": 1e3 * max(seconds), "scenes": len(outcomes), "timings": len(seconds),
            "evaluations": statistics.median(o["evaluations"] for o in outcomes),
            "dipped": sum(o["dipped"] for o in outcomes), "wall_crossings": sum(o["wall"] for o in outcomes),
            "max_line_error_mm": 1e3 * max(o["line_error"] for o in outcomes),
            "skipped": sum(o["skipped"] for o in outcomes),
            "max_tracking_mm": 1e3 * max(o["tracking_max"] for o in outcomes),
            "worst_min_log_density": min(o["min_log_density"] for o in outcomes)})
    return rows


# --------------------------------------------------------------------------------------------------
# The two-route model: GMR's mean runs through the empty middle
# --------------------------------------------------------------------------------------------------


def route_mixture(sign: float, n_components: int = 8, duration: float = 2.0,
                  noise: float = 0.002) -> GaussianMixture:
    s = np.linspace(0.0, 1.0, 400)
    samples = np.column_stack([s * duration, s, sign * 0.05 * np.sin(np.pi * s), np.zeros_like(s)])
    means, covariances = [], []
    for chunk in np.array_split(np.arange(len(s)), n_components):
        block = samples[chunk]
        means.append(block.mean(axis=0))
        covariances.append(np.cov(block.T, bias=True) + np.diag([1e-6, noise**2, noise**2, noise**2]))
    return GaussianMixture(np.full(n_components, 1.0 / n_components), np.array(means), np.array(covariances))


def two_route_model() -> BehaviourModel:
    left, right = route_mixture(+1.0), route_mixture(-1.0)
    mixture = GaussianMixture(np.concatenate([left.weights, right.weights]) / 2,
                              np.vstack([left.means, right.means]),
                              np.vstack([left.covariances, right.covariances]))
    rips = (ModelRip(DISPLACEMENT, ("a",), np.zeros(3), None, 0.001, 0.0),
            ModelRip(DISPLACEMENT, ("b",), np.zeros(3), None, 0.001, 1.0))
    return BehaviourModel("two-routes", 3, ("a", "b"), rips, (SegmentModel(0, 1, FULL, 2.0, 0.1, mixture),))


def two_route_rows(repeats: int) -> list[dict]:
    model = two_route_model()
    scene = {"a": np.array([0.0, 0.0, 0.1]), "b": np.array([0.3, 0.1, 0.1])}
    rows = []
    for method in ("robust", "literal", "gmr"):
        seconds, result = timed(lambda m=method: reproducer(m)(model, scene), repeats)
        lateral = result.segments[0].normalised[1:-1, 1]
        rows.append({"method": method, "median_ms": 1e3 * statistics.median(seconds),
                     "min_log_density": min_log_density(model, result),
                     "least_lateral_mm": 1e3 * float(np.abs(lateral[20:-20]).min()),
                     "one_route": bool(np.all(np.sign(lateral[20:-20]) == np.sign(lateral[20])))})
    return rows


# --------------------------------------------------------------------------------------------------


def markdown(line_rows: list[dict], route_rows: list[dict], n_segments: int, n_components: list[int],
             held_rows: list[dict]) -> str:
    robust = line_rows[0]["median_ms"]
    out = [f"Line-drawing model: {n_segments} segments, components per segment {n_components}, "
           "100 points per segment; new scenes (timings: CPU time of reproductions, over scenes x repeats). "
           "Outcomes from executing each path on the simulated stylus.", "",
           "| method | scenes | timings | median ms | min ms | max ms | time / robust | NM evaluations | dipped | "
           "wall crossings | max line error mm | skipped points | max tracking mm | worst min log p |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in line_rows:
        out.append(f"| {r['method']} | {r['scenes']} | {r['timings']} | {r['median_ms']:.1f} | {r['min_ms']:.1f} | "
                   f"{r['max_ms']:.1f} | {r['median_ms'] / robust:.2f} | "
                   f"{r['evaluations']:.0f} | {r['dipped']}/{r['scenes']} | {r['wall_crossings']} | "
                   f"{r['max_line_error_mm']:.2f} | {r['skipped']} | {r['max_tracking_mm']:.1f} | "
                   f"{r['worst_min_log_density']:.1f} |")
    out += ["", "Held-out part (bench/splits.py: a model from demonstrations 1000-1003, new scenes 1000-; the "
            "specification's verdict), one reproduction per scene:", "",
            "| method | scenes | dipped | wall crossings | max line error mm | skipped points | max tracking mm | "
            "worst min log p |", "|---|---|---|---|---|---|---|---|"]
    out += [f"| {r['method']} | {r['scenes']} | {r['dipped']}/{r['scenes']} | {r['wall_crossings']} | "
            f"{r['max_line_error_mm']:.2f} | {r['skipped']} | {r['max_tracking_mm']:.1f} | "
            f"{r['worst_min_log_density']:.1f} |" for r in held_rows]
    out += ["", "Two-route model (half the demonstrations bow 5 cm left, half right):", "",
            "| method | median ms | min log p along path | least lateral offset mm | one route |",
            "|---|---|---|---|---|"]
    for r in route_rows:
        out.append(f"| {r['method']} | {r['median_ms']:.1f} | {r['min_log_density']:.1f} | "
                   f"{r['least_lateral_mm']:.1f} | {r['one_route']} |")
    return "\n".join(out) + "\n"


def specified(rows: dict[str, dict]) -> bool:
    """Every robust and robust+wall outcome meets SPECIFICATION (dips counted per 12 scenes)."""
    return all(rows[m]["dipped"] == ref["dipped"] * rows[m]["scenes"] // 12 and
               rows[m]["wall_crossings"] == ref["wall_crossings"] and rows[m]["skipped"] == ref["skipped"] and
               rows[m]["max_line_error_mm"] <= ref["max_line_error_mm"] for m, ref in SPECIFICATION.items())


def held_out_rows(quick: bool) -> list[dict]:
    """The specification's methods on the held-out part (bench/splits.py): a model from new demonstrations
    (1000-1003) reproduced in new scenes (1000-1011; quick: robust 2, robust+wall 1), once each."""
    model = line_drawing_model(splits.HELD_OUT)
    scenes = line_drawing_scenes(splits.HELD_OUT, 2 if quick else None)
    methods = tuple(SPECIFICATION)
    n_scenes = {m: (1 if m in SLOW else 2) if quick else len(scenes) for m in methods}
    return line_drawing_rows(model, scenes, dict.fromkeys(methods, 1), n_scenes, methods)


def outcome_text(rows: dict[str, dict]) -> str:
    return "; ".join(f"{m} {rows[m]['dipped']}/{rows[m]['scenes']} dipped, {rows[m]['wall_crossings']} wall, "
                     f"{rows[m]['skipped']} skipped, line ends <= {rows[m]['max_line_error_mm']:.2f} mm"
                     for m in SPECIFICATION)


def run(quick: bool = False) -> dict[str, Any]:
    model = line_drawing_model()
    scenes = line_drawing_scenes(splits.DEVELOPMENT, 4 if quick else None)
    repeats = {m: (1 if quick else 3) if m in SLOW else (3 if quick else 7) for m in METHODS}
    n_scenes = {m: 2 if quick and m in SLOW else len(scenes) for m in METHODS}
    line_rows = line_drawing_rows(model, scenes, repeats, n_scenes)
    route_rows = two_route_rows(3 if quick else 7)
    robust = line_rows[0]
    rows = {row["method"]: row for row in line_rows}
    # the timing goals repeat by repeat (bench.noise): each repeat's median robust reproduction, and its
    # total robust time over its total GMR time on the same scenes
    robust_ms = noise.Spread.of(1e3 * statistics.median(repeat) for repeat in rows["robust"]["per_repeat_s"])
    over_gmr = noise.paired_ratio([sum(repeat) for repeat in rows["robust"]["per_repeat_s"]],
                                  [sum(repeat) for repeat in rows["gmr"]["per_repeat_s"]])
    ratio = over_gmr.median
    held = {row["method"]: row for row in held_out_rows(quick)}
    verdict = specified(held) if not quick else None  # the held-out part decides; development beside it
    development = "holds" if specified(rows) else "fails"
    ratchet = all(rows[m]["max_tracking_mm"] <= ref["max_tracking_mm"]
                  for m, ref in RATCHET.items()) if not quick else None
    return {
        "title": "Reproduction (section 2.2)",
        "goal": f"robust reproduction of the line-drawing behaviour <= {GOAL_S * 1e3:.0f} ms CPU (each repeat's "
                f"median over the scenes: {noise.claim(robust_ms, GOAL_S * 1e3, spec='.1f', unit=' ms')})",
        "met": noise.at_most(robust_ms, GOAL_S * 1e3),
        "goals": [(f"robust line-drawing reproduction <= {GOAL_GMR_RATIO:g}x the GMR mean path's time on the "
                   f"same scenes, repeat by repeat ({noise.claim(over_gmr, GOAL_GMR_RATIO)})",
                   noise.at_most(over_gmr, GOAL_GMR_RATIO)),
                  ("every robust and robust+wall outcome on the held-out part (a model from demonstrations "
                   "1000-1003, 12 new scenes; bench/splits.py): 12/12 dipped, 0 wall crossings, 0 skipped points, "
                   f"line ends <= 0.5 mm (held out: {outcome_text(held)}; on the development part, demonstrations "
                   f"100-103 and scenes 2024-2035, it {development}: {outcome_text(rows)})", verdict),
                  ("ratchet (a regression guard, not a specification): robust and robust+wall max tracking <= "
                   "0.7 mm, the figure before the compact mixtures", ratchet)],
        "markdown": markdown(line_rows, route_rows, len(model.segments),
                             [s.mixture.n_components for s in model.segments], list(held.values())),
        "held_out": list(held.values()),
        "robust_median_ms": robust["median_ms"],
        "gmr_median_ms": line_rows[2]["median_ms"],
        "robust_over_gmr_time": ratio,
        "robust_over_gmr_spread": over_gmr.as_dict(),
        "line_drawing": line_rows,
        "two_routes": route_rows,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer scenes and repeats")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2))
        return
    print(result["markdown"])
    print(f"goal: {result['goal']} -> {'met' if result['met'] else 'not met'} "
          f"(robust median {result['robust_median_ms']:.1f} ms; GMR mean {result['gmr_median_ms']:.1f} ms)")


if __name__ == "__main__":
    main()
