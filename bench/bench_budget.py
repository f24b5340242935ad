"""Benchmark: the model's size budget (``characterise --max-doubles``, issue 15) against what it buys.

For budgets from the least a model can hold (its RIPs and one component per segment) upwards, and
unbudgeted (what the criterion chooses), it reports:

* ``line drawing``: four synthesised demonstrations (as bench_reproduce: development seeds 100-103 and
  held-out 1000-1003, bench/splits.py), the model's
  doubles and the held-out log-likelihood per sample: every piece of every segment left out in turn,
  the segment refitted on the others with the same component cap, the piece scored (nats; higher is
  better);
* ``LASA``: per shape of a subset (half of each part of the split), leave-one-demonstration-out: the
  discrete Frechet distance (mm) of the robust reproduction to the left-out demonstration, and the
  30-way (here: subset-way) recognition decision's accuracy over the left-out demonstrations, models
  calibrated at the same budget; reported per part of the query's shape.

A budget is "minimum + extra" doubles, so one row means the same slack for every model. The budgeted
models reuse one unbudgeted characterisation per training set (``pipeline.budget_components`` and
``pipeline.capped`` on its fits), which is what ``characterise --max-doubles`` computes.

Run ``python -m bench.bench_budget [--quick] [--json]``.
"""

from __future__ import annotations

import statistics
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from bench import lasa, splits
from bench.bench_reproduce import line_drawing_demos
from ripcli import characterise as pipeline
from ripcli import gmm
from ripcli import recognise as recognition
from ripcli import reproduce as R
from ripcli.characterise.segmentation import resample_piece
from ripcli.model import BehaviourModel

EXTRAS = (0, 15, 30, 60, 120, None)   # doubles above the minimum; None: unbudgeted
CONFIG = pipeline.CharacteriseConfig(calibrate=False)
LASA_SHAPES = {True: 6, False: 10}
LASA_FOLDS = {True: (0,), False: (0, 3)}


def minimum_doubles(result: pipeline.Characterisation) -> int:
    return pipeline.least_doubles(result.fits, result.model.rip_doubles)


def budgeted(result: pipeline.Characterisation, extra: int | None) -> tuple[BehaviourModel, list[int | None]]:
    """The model characterise --max-doubles (minimum + extra) writes, and its per-segment caps."""
    model = result.model
    if extra is None:
        return model, [None] * len(model.segments)
    caps = pipeline.budget_components(result.fits, minimum_doubles(result) + extra, model.rip_doubles)
    segments = tuple(replace(seg, mixture=pipeline.capped(fit, cap).mixture)
                     for seg, fit, cap in zip(model.segments, result.fits, caps, strict=True))
    return replace(model, segments=segments), list(caps)


def held_out(result: pipeline.Characterisation, caps: list[int | None]) -> float:
    values = []
    for i, segment in enumerate(result.segments):
        for k in range(len(segment.pieces)):
            train = replace(segment, pieces=segment.pieces[:k] + segment.pieces[k + 1:])
            fit = pipeline.capped(pipeline.fit_segment(train, CONFIG, np.random.default_rng([i, k]), i), caps[i])
            values.append(float(gmm.log_density(resample_piece(segment.pieces[k], 100), fit.mixture).mean()))
    return float(statistics.median(values))


def line_rows(part: str = splits.DEVELOPMENT) -> list[dict[str, Any]]:
    demos = line_drawing_demos(part)  # bench_reproduce's: development 100-103, held-out 1000-1003
    result = pipeline.characterise(demos, CONFIG, rng=np.random.default_rng(1))
    rows = []
    for extra in EXTRAS:
        model, caps = budgeted(result, extra)
        rows.append({"part": part, "extra": extra, "doubles": model.n_doubles, "held_out": held_out(result, caps)})
    return rows


def lasa_rows(quick: bool) -> list[dict[str, Any]]:
    shapes = splits.quick_lasa_shapes(LASA_SHAPES[quick] // 2)  # as many of each part (bench/splits.py)
    data = {shape: lasa.load_shape(shape) for shape in shapes}
    parts = (splits.HELD_OUT, splits.DEVELOPMENT)
    frechet: dict[Any, list[float]] = {(extra, part): [] for extra in EXTRAS for part in parts}
    right: dict[Any, int] = {(extra, part): 0 for extra in EXTRAS for part in parts}
    doubles: dict[Any, list[int]] = {extra: [] for extra in EXTRAS}
    queries = 0
    for fold in LASA_FOLDS[quick]:
        fits = []
        for s, shape in enumerate(shapes):
            train = [lasa.to_demonstration(d) for d in data[shape] if d.index != fold]
            fits.append((train, pipeline.characterise(train, CONFIG, rng=np.random.default_rng([s, fold]),
                                                      name=shape)))
        for extra in EXTRAS:
            models = []
            for s, (train, result) in enumerate(fits):
                model, caps = budgeted(result, extra)
                calibration = pipeline.calibrate(train, model, result.segments, CONFIG, np.random.default_rng(s),
                                                 result.kept, lambda progress: None, caps)
                models.append(replace(model, calibration=calibration))
                doubles[extra].append(model.n_doubles)
            for s, shape in enumerate(shapes):
                held = next(d for d in data[shape] if d.index == fold)
                scene = {"start": held.positions[0] * lasa.MM, "goal": held.positions[-1] * lasa.MM}
                _, path = R.reproduce(models[s], scene).sample(200.0)
                ours = lasa.resample_arclength(path / lasa.MM, 100)
                theirs = lasa.resample_arclength(held.positions, 100)
                part = splits.lasa_part(shape)
                frechet[extra, part].append(float(lasa.discrete_frechet(ours, theirs)))
                decision = recognition.recognise_log(lasa.to_demonstration(held), models)
                right[extra, part] += decision.winner == s
        queries += len(shapes) // 2  # per part
    return [{"part": part, "extra": extra, "doubles": statistics.median(doubles[extra]),
             "frechet_mm": statistics.median(frechet[extra, part]),
             "frechet_mean_mm": statistics.fmean(frechet[extra, part]),
             "accuracy": right[extra, part] / queries, "queries": queries} for part in parts for extra in EXTRAS]


def run(quick: bool = False) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        line = line_rows(splits.HELD_OUT) + line_rows(splits.DEVELOPMENT)
        shapes = lasa_rows(quick)

    def label(extra: int | None) -> str:
        return "unbudgeted" if extra is None else f"minimum + {extra}"

    md = ["Line drawing (4 demonstrations; bench/splits.py: held-out part 1000-1003 first, development part "
          "100-103 beside it): doubles and median left-out log-likelihood per sample (leave one piece out, "
          "same cap):", "",
          "| part | budget | doubles | left-out nats/sample |", "|---|---|---|---|"]
    md += [f"| {r['part']} | {label(r['extra'])} | {r['doubles']} | {r['held_out']:.2f} |"
           for r in line]
    md += ["", f"LASA ({LASA_SHAPES[quick]} shapes, half of each part of the split, folds "
               f"{', '.join(map(str, LASA_FOLDS[quick]))}; {shapes[0]['queries']} left-out demonstrations per "
               "part): median doubles (all shapes), robust reproduction's discrete Frechet distance to the "
               "left-out demonstration (mm), recognition decision among the subset, per part of the query's shape:",
           "", "| part | budget | doubles (median) | Frechet mm median | Frechet mm mean | recognition accuracy |",
           "|---|---|---|---|---|---|"]
    md += [f"| {r['part']} | {label(r['extra'])} | {r['doubles']:.0f} | {r['frechet_mm']:.2f} | "
           f"{r['frechet_mean_mm']:.2f} | {r['accuracy']:.3f} |" for r in shapes]
    return {"title": "Model size budget (characterise --max-doubles)",
            "goal": "left-out likelihood, LASA Frechet and recognition accuracy against the budget (issue 15; "
                    "a comparison, no pass mark; per part of the development / held-out split)",
            "met": None, "markdown": "\n".join(md), "line_drawing": line, "lasa": shapes}


def main() -> None:
    lasa.bench_main(run, __doc__.splitlines()[0], "fewer LASA shapes and folds")


if __name__ == "__main__":
    main()
