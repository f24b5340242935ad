"""Benchmark: routes round an object the scene does not declare (issue 27, goal 1).

Demonstrations from ``ripcli.simulate.detour`` pass a post that is not a fiducial on 2, 3 or 4 routes
(side or height), balanced or not, in scenes turned about the vertical (``turned-3``) and with one
route taking just over half (``dominant``: 2/2/5). Per scenario, 10 held-out demonstration sets (seeds
1000-1009: the verdict) and 10 development ones (0-9, beside it; bench/splits.py; quick: 4 scenarios x
2 + 1 seeds), each characterised (100 Hz logs, seed 1) and reproduced in 3 new scenes (quick: 2). Methods:
``robust`` (the default), ``literal`` (the paper's Nelder-Mead; one scene per set), ``gmr`` (the GMR mean
path), ``bic`` (robust on a model fitted with ``--selection bic``) and ``no-routes`` (robust on the
paper's one mixture per segment, ``--no-routes``: what ripcli did before routes). Per method:

* least clearance: the path's least distance from the post's axis (mm; the axis is the segment from
  the post's foot to its top), worst over sets and scenes, and as a fraction of the demonstrations' own
  median clearance (the goal: >= 0.75 for every path);
* one route: the fraction of paths that stay on a route some demonstration took -- the demonstrations
  of the detour segment are carried into the new scene (their normalised pieces through the path's own
  normalisation) and the path lies within 3 spreads of one route's demonstrations all along (the
  demonstrations' ground-truth routes, from their metadata, not the model's);
* majority: the fraction of paths of unbalanced sets on the majority route;
* stray: how far the path strays from the demonstrations' envelope: its largest distance from the
  nearest demonstration of its route, in units of their own spread (each demonstration's largest
  distance from the others of its route, median over them); median and max over paths.

Run ``python -m bench.bench_routes [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import warnings
from typing import Any

import numpy as np

from bench import splits
from ripcli import characterise as pipeline
from ripcli import reproduce as R
from ripcli.api.record import synthesise_set
from ripcli.simulate import detour

SCENARIOS = (("detour-2", "balanced", 8), ("detour-3", "balanced", 9), ("reach-2", "unbalanced-last", 9),
             ("detour-2", "unbalanced", 9), ("detour-4", "balanced", 12), ("reach-3", "balanced", 9),
             ("turned-3", "dominant", 9), ("reach-3", "dominant", 9), ("detour-4", "unbalanced", 10))
METHODS = ("robust", "literal", "gmr", "bic", "no-routes")
GOAL_FRACTION = 0.75
ON_ROUTE = 3.0  # spreads: a path within this of one route's demonstrations all along is on that route


def carried(pieces: list[np.ndarray], normalisation: Any) -> list[np.ndarray]:
    """The demonstrations' normalised pieces in the new scene (through the path's own normalisation)."""
    return [normalisation.invert(piece) for piece in pieces]


def directed(points: np.ndarray, curves: list[np.ndarray]) -> float:
    """m, the farthest any of ``points`` lies from the nearest point of ``curves``."""
    cloud = np.vstack(curves)
    return float(np.sqrt(((points[:, None, :] - cloud[None, :, :]) ** 2).sum(axis=2).min(axis=1)).max())


def route_spread(curves: list[np.ndarray], labels: list[int]) -> float:
    """m, per demonstration its largest distance from the others of its route, median over them (floor
    1 mm; a route of one demonstration has none)."""
    values = []
    for i, label in enumerate(labels):
        others = [c for j, c in enumerate(curves) if j != i and labels[j] == label]
        if others:
            values.append(directed(curves[i], others))
    return max(statistics.median(values) if values else 0.0, 1e-3)


def detour_segment(characterisation: Any, labels: list[int]) -> int:
    """The segment whose pieces of different routes lie farthest apart (where the detour is)."""
    best, index = -1.0, 0
    for s, segment in enumerate(characterisation.segments):
        curves = [piece.positions for piece in segment.pieces]
        gap = max((directed(curves[i], [curves[j]]) for i in range(len(curves)) for j in range(len(curves))
                   if labels[i] != labels[j]), default=0.0)
        if gap > best:
            best, index = gap, s
    return index


def path_rows(scenario: str, variant: str, n: int, seeds: range, n_scenes: int) -> list[dict[str, Any]]:
    rows = []
    routes = [name for name, _ in detour.ROUTES[scenario]]
    for seed in seeds:
        demos = list(synthesise_set(scenario, n=n, seed=seed, variant=variant, rate=100.0))
        truths = [demo.metadata["ground_truth"] for demo in demos]
        labels = [routes.index(t["route"]) for t in truths]
        counts = np.bincount(labels, minlength=len(routes))
        majority = int(np.argmax(counts)) if counts.max() > np.sort(counts)[-2] else None
        demo_clear = statistics.median(
            float(detour.post_distances(d.positions, t["post"], t.get("post_height")).min())
            for d, t in zip(demos, truths, strict=True))
        fits = {}
        for key, config in (("loo", pipeline.CharacteriseConfig(calibrate=False)),
                            ("bic", pipeline.CharacteriseConfig(calibrate=False, selection="bic")),
                            ("no-routes", pipeline.CharacteriseConfig(calibrate=False, routes=False))):
            fits[key] = pipeline.characterise(demos, config, rng=np.random.default_rng(1))
        index = detour_segment(fits["loo"], labels)
        pieces = [piece.positions for piece in fits["loo"].segments[index].pieces]
        for k in range(n_scenes):
            fiducials, post = detour.random_detour_scene(np.random.default_rng([seed, 1000 + k]), scenario)
            height = detour.DetourGeometry().post_height if len(post) == 3 else None
            for method in METHODS:
                if method == "literal" and k > 0:
                    continue
                model = fits[{"bic": "bic", "no-routes": "no-routes"}.get(method, "loo")].model
                if method == "gmr":
                    rep = R.gmr_path(model, fiducials)
                else:
                    config = R.ReproductionConfig(variant="literal" if method == "literal" else "robust")
                    rep = R.reproduce(model, fiducials, config=config)
                world = rep.spline(np.linspace(0.0, rep.times[-1], 4000))
                segment = rep.segments[index]
                path = np.asarray(segment.knots)
                curves = carried(pieces, segment.normalisation)
                spread = route_spread(curves, labels)
                distances = [directed(path, [c for c, label in zip(curves, labels, strict=True) if label == r])
                             for r in range(len(routes))]
                nearest = int(np.argmin(distances))
                rows.append({"scenario": f"{scenario} {variant} ({n})", "seed": seed, "scene": k, "method": method,
                             "clearance_mm": 1e3 * float(detour.post_distances(world, post, height).min()),
                             "demo_clearance_mm": 1e3 * demo_clear,
                             "stray": distances[nearest] / spread, "route": nearest, "majority": majority})
    return rows


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for scenario in dict.fromkeys(row["scenario"] for row in rows):
        for method in METHODS:
            mine = [row for row in rows if row["scenario"] == scenario and row["method"] == method]
            fractions = [row["clearance_mm"] / row["demo_clearance_mm"] for row in mine]
            unbalanced = [row for row in mine if row["majority"] is not None]
            out.append({
                "scenario": scenario, "method": method, "paths": len(mine),
                "least_clearance_mm": min(row["clearance_mm"] for row in mine),
                "median_clearance_mm": statistics.median(row["clearance_mm"] for row in mine),
                "demo_median_clearance_mm": statistics.median(row["demo_clearance_mm"] for row in mine),
                "least_fraction": min(fractions),
                "cleared": sum(f >= GOAL_FRACTION for f in fractions),
                "one_route": sum(row["stray"] <= ON_ROUTE for row in mine) / len(mine),
                "majority": (sum(row["route"] == row["majority"] for row in unbalanced) / len(unbalanced)
                             if unbalanced else None),
                "median_stray": statistics.median(row["stray"] for row in mine),
                "max_stray": max(row["stray"] for row in mine),
            })
    return out


def markdown(summary: list[dict[str, Any]], seeds: dict[str, str]) -> str:
    lines = [f"Demonstrations pass a post the scene does not declare; demonstration sets {seeds[splits.HELD_OUT]} "
             f"(held out: the verdict) and {seeds[splits.DEVELOPMENT]} (development, beside it; bench/splits.py) "
             "per scenario, "
             "each reproduced in new scenes (literal: one per set). Clearance from the post's axis; "
             f"'cleared': paths >= {GOAL_FRACTION}x the demonstrations' median clearance; 'one route': within "
             f"{ON_ROUTE:g} spreads of one route's demonstrations all along; stray: largest distance from the "
             "nearest demonstration of that route, in their spreads.", "",
             "| part | scenario | method | paths | least clearance mm | median mm | demos' median mm | "
             "least / demos' | cleared | one route | majority route | stray median | stray max |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in summary:
        majority = "-" if row["majority"] is None else f"{row['majority']:.0%}"
        lines.append(f"| {row['part']} | {row['scenario']} | {row['method']} | {row['paths']} | "
                     f"{row['least_clearance_mm']:.1f} | "
                     f"{row['median_clearance_mm']:.1f} | {row['demo_median_clearance_mm']:.1f} | "
                     f"{row['least_fraction']:.2f} | {row['cleared']}/{row['paths']} | {row['one_route']:.0%} | "
                     f"{majority} | {row['median_stray']:.1f} | {row['max_stray']:.1f} |")
    return "\n".join(lines)


def run(quick: bool = False) -> dict[str, Any]:
    scenarios = SCENARIOS[:3] + SCENARIOS[6:7] if quick else SCENARIOS  # quick: a turned scene too
    parts = {part: seeds[:(1 if part == splits.DEVELOPMENT else 2) if quick else None]
             for part, seeds in splits.ROUTES_SEEDS.items()}  # quick: 1 development set, 2 held out
    summary = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the synthetic sets' chance-alignment warnings are not the subject
        for part in (splits.HELD_OUT, splits.DEVELOPMENT):
            rows = []
            for scenario, variant, n in scenarios:
                rows += path_rows(scenario, variant, n, parts[part], 2 if quick else 3)
            summary += [{"part": part, **row} for row in summarise(rows)]

    def holds(part: str) -> bool:
        return all(row["cleared"] == row["paths"] and row["one_route"] == 1.0 and row["majority"] in (None, 1.0)
                   for row in summary if row["method"] == "robust" and row["part"] == part)

    robust = [row for row in summary if row["method"] == "robust" and row["part"] == splits.HELD_OUT]
    seeds = {part: f"{min(s)}-{max(s)}" if len(s) > 1 else str(s[0]) for part, s in parts.items()}
    return {
        "title": "Routes round an undeclared object (issue 27, goal 1)",
        "goal": (f"the default reproduction clears the object by >= {GOAL_FRACTION}x the demonstrations' median "
                 "clearance on every path, stays on one route, and takes the majority route when unbalanced "
                 f"(held-out sets {seeds[splits.HELD_OUT]}; on the development sets "
                 f"{seeds[splits.DEVELOPMENT]} it {'holds' if holds(splits.DEVELOPMENT) else 'fails'})"),
        "met": holds(splits.HELD_OUT),
        "development_met": holds(splits.DEVELOPMENT),
        "markdown": markdown(summary, seeds),
        "robust_least_fraction": min(row["least_fraction"] for row in robust),
        "rows": summary,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="4 scenarios x 3 seeds")
    parser.add_argument("--json", action="store_true", help="print the results as JSON")
    args = parser.parse_args()
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2))
    else:
        print(result["markdown"])


if __name__ == "__main__":
    main()
