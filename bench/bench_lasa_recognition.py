"""Benchmark: recognising the LASA handwriting shapes, ripcli's models against DTW 1-nearest-neighbour.

Protocol (leave-one-out folds k = 0..6; quick: fold 0 of every third shape, 10 models and 10
queries, a smoke test whose accuracies are not comparable with the 30-class run):

* for every fold k, 30 ripcli models, one per shape, each characterised (defaults, with the
  calibration that sets recognition's threshold) from that shape's 6 demonstrations other than k,
  fiducials ``start`` and ``goal`` (each demonstration's first and last point);
* each shape's held-out demonstration k is scored under all 30 models
  (``recognition.score_demonstration`` + ``evaluate`` + ``decide``, i.e. ``recognise_log`` with
  every model's default threshold) and classified three ways: by ripcli's decision (the largest
  margin over its own threshold, "unknown" when none clears it: counted wrong), by the largest
  margin whatever the thresholds (closed set), and by the largest raw log-likelihood;
* DTW 1-NN: the held-out demonstration and the 180 training demonstrations of the fold (30 shapes
  x 6), each resampled to 200 points by arc length (bench.lasa), in mm; the label of the training
  demonstration with the least total DTW cost.

Open set: the AUC (Mann-Whitney, bench.lasa.auc) of the margin of a held-out demonstration under
its own shape's model (positives) against its margins under the other 29 models (negatives),
pooled over all queries; likewise for the raw log-likelihood. The rates at the default threshold
are the share of positives recognised and of negatives accepted.

Run ``python -m bench.bench_lasa_recognition [--quick]``.
"""

from __future__ import annotations

import statistics
import time
import warnings
from collections import Counter
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench import lasa, splits
from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli.model import BehaviourModel

N_POINTS = 200
QUICK_FOLDS = (0,)
QUICK_SHAPE_STEP = 3


@dataclass
class Query:
    """One held-out demonstration scored under every model of its fold."""

    shape: int                 # index into the shape list
    fold: int
    margins: np.ndarray        # (n_shapes,) margin over each model's threshold; -inf: no model / error
    log_likelihoods: np.ndarray  # (n_shapes,) raw score; -inf likewise
    recognised: np.ndarray     # (n_shapes,) bool, score >= the model's default threshold
    decision: int | None       # ripcli's winner (None: unknown)
    nearest: int = -1          # DTW 1-NN label


def one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def fold_models(data: dict[str, list[lasa.LasaDemo]], shapes: list[str], fold: int,
                errors: list[str]) -> tuple[list[BehaviourModel | None], list[float]]:
    """One calibrated model per shape from its demonstrations other than ``fold`` (None on failure)."""
    models, seconds = [], []
    for s, shape in enumerate(shapes):
        train = [lasa.to_demonstration(d) for d in data[shape] if d.index != fold]
        started = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                models.append(pipeline.characterise(train, rng=np.random.default_rng([s, fold]),
                                                    name=shape).model)
        except Exception as exc:  # noqa: BLE001 - a characterise failure is a result to report
            models.append(None)
            errors.append(f"{shape}/fold {fold}: characterise: {one_line(exc)}")
        seconds.append(time.perf_counter() - started)
    return models, seconds


def score_query(demo: lasa.LasaDemo, s: int, fold: int, models: list[BehaviourModel | None],
                errors: list[str]) -> Query:
    """recognise_log's steps, one model at a time so that one failing model is reported, not fatal."""
    log = lasa.to_demonstration(demo)
    results = []
    n = len(models)
    margins, scores, recognised = np.full(n, -np.inf), np.full(n, -np.inf), np.zeros(n, dtype=bool)
    for m, model in enumerate(models):
        if model is None:
            continue
        try:
            result = recognition.evaluate(model, recognition.score_demonstration(model, log), None, m)
        except Exception as exc:  # noqa: BLE001
            errors.append(f"{demo.shape}/{fold} under model {model.name}: score: {one_line(exc)}")
            continue
        results.append(result)
        margins[m], scores[m], recognised[m] = result.margin, result.score.log_likelihood, result.recognised
    decision = recognition.decide(results).winner
    return Query(shape=s, fold=fold, margins=margins, log_likelihoods=scores, recognised=recognised,
                 decision=decision)


def dtw_nearest(queries: list[Query], resampled: np.ndarray) -> float:
    """Set each query's DTW 1-NN label; resampled (n_shapes, 7, N_POINTS, 2) mm. Returns seconds."""
    started = time.perf_counter()
    n_shapes, n_demos = resampled.shape[:2]
    for q in queries:
        keep = np.arange(n_demos) != q.fold
        candidates = resampled[:, keep].reshape(-1, N_POINTS, 2)
        labels = np.repeat(np.arange(n_shapes), keep.sum())
        costs = lasa.dtw_total(resampled[q.shape, q.fold], candidates)
        q.nearest = int(labels[int(np.argmin(costs))])
    return time.perf_counter() - started


def accuracy_table(queries: list[Query]) -> tuple[list[str], dict[str, float]]:
    truth = np.array([q.shape for q in queries])
    predictions = {
        "ripcli decision (recognise_log, default thresholds)":
            np.array([-1 if q.decision is None else q.decision for q in queries]),
        "ripcli largest margin (closed set)": np.array([int(np.argmax(q.margins)) for q in queries]),
        "ripcli largest log-likelihood": np.array([int(np.argmax(q.log_likelihoods)) for q in queries]),
        "DTW 1-NN (arc length, 200 points)": np.array([q.nearest for q in queries]),
    }
    accuracy = {name: float(np.mean(p == truth)) for name, p in predictions.items()}
    unknown = int(np.sum(predictions["ripcli decision (recognise_log, default thresholds)"] == -1))
    out = ["| classifier | accuracy | correct |", "|---|---|---|"]
    for name, p in predictions.items():
        out.append(f"| {name} | {accuracy[name]:.3f} | {int(np.sum(p == truth))}/{len(truth)} |")
    out += ["", f"ripcli's decision said \"unknown\" (no model cleared its threshold) for {unknown} "
                f"of {len(truth)} queries."]
    return out, accuracy


def open_set(queries: list[Query]) -> dict[str, float]:
    own = np.array([q.margins[q.shape] for q in queries])
    others = np.concatenate([np.delete(q.margins, q.shape) for q in queries])
    own_ll = np.array([q.log_likelihoods[q.shape] for q in queries])
    others_ll = np.concatenate([np.delete(q.log_likelihoods, q.shape) for q in queries])
    return {
        "auc_margin": lasa.auc(own, others),
        "auc_log_likelihood": lasa.auc(own_ll, others_ll),
        "own_recognised_rate": float(np.mean([q.recognised[q.shape] for q in queries])),
        "false_accept_rate": float(np.mean(np.concatenate([np.delete(q.recognised, q.shape)
                                                           for q in queries]))),
    }


def shape_table(queries: list[Query], shapes: list[str]) -> list[str]:
    out = ["| shape | ripcli margin correct | ripcli most common wrong label | DTW 1-NN correct | "
           "own recognised | other models accepting (mean) |", "|---|---|---|---|---|---|"]
    for s, shape in enumerate(shapes):
        mine = [q for q in queries if q.shape == s]
        best = [int(np.argmax(q.margins)) for q in mine]
        wrong = Counter(b for b in best if b != s).most_common(1)
        accepted = statistics.fmean(float(np.delete(q.recognised, s).sum()) for q in mine)
        confusion = shapes[wrong[0][0]] if wrong else "-"
        out.append(f"| {shape} | {sum(b == s for b in best)}/{len(mine)} | {confusion} | "
                   f"{sum(q.nearest == s for q in mine)}/{len(mine)} | "
                   f"{sum(bool(q.recognised[s]) for q in mine)}/{len(mine)} | {accepted:.1f} |")
    return out


def run(quick: bool = False) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # as in bench_lasa: no BLAS threads fighting over 2 shared cores
        return _run(quick)


def _run(quick: bool) -> dict[str, Any]:
    started = time.perf_counter()
    folder = lasa.data_folder()
    shapes = lasa.shape_names(folder)
    if quick:
        shapes = shapes[::QUICK_SHAPE_STEP]
    data = {shape: lasa.load_shape(shape, folder) for shape in shapes}
    folds = QUICK_FOLDS if quick else tuple(range(7))
    errors: list[str] = []
    queries: list[Query] = []
    characterise_seconds: list[float] = []
    score_seconds = 0.0
    failed_models = 0
    for fold in folds:
        models, seconds = fold_models(data, shapes, fold, errors)
        failed_models += sum(model is None for model in models)
        characterise_seconds += seconds
        begun = time.perf_counter()
        queries += [score_query(data[shape][fold], s, fold, models, errors) for s, shape in enumerate(shapes)]
        score_seconds += time.perf_counter() - begun
    resampled = np.array([[lasa.resample_arclength(d.positions, N_POINTS) for d in data[shape]]
                          for shape in shapes])
    dtw_seconds = dtw_nearest(queries, resampled)
    table, accuracy = accuracy_table(queries)
    rates = open_set(queries)
    # the split (bench/splits.py): every model is in every fold's 30-way decision; a query's part is its shape's
    by_part = {part: [q for q in queries if splits.lasa_part(shapes[q.shape]) == part]
               for part in (splits.HELD_OUT, splits.DEVELOPMENT)}
    part_accuracy = {part: accuracy_table(found)[1] for part, found in by_part.items() if found}
    part_auc = {part: open_set(found)["auc_margin"] for part, found in by_part.items() if found}
    ripcli_accuracy = next(value for key, value in accuracy.items() if key.startswith("ripcli decision"))
    dtw_accuracy = accuracy["DTW 1-NN (arc length, 200 points)"]
    ratio = ripcli_accuracy / dtw_accuracy if dtw_accuracy > 0 else float("nan")
    n_queries = len(queries)
    md = [f"{len(shapes)} models per fold x {len(folds)} fold(s); {n_queries} held-out demonstrations, each "
          f"scored under all {len(shapes)} models. ripcli accuracy (its decision) / DTW 1-NN accuracy = "
          f"**{ratio:.2f}**.", "", *table, "",
          "By part (bench/splits.py; the query's shape; every model of the fold stays in the decision). "
          "The ranking rule and the chance-alignment default were chosen on all 30 shapes before the split "
          "(docs/design.md, \"Development and held-out data\"):", "",
          "| part | queries | ripcli decision | ripcli largest margin | DTW 1-NN | AUC of the margin |",
          "|---|---|---|---|---|---|",
          *[f"| {part} | {len(by_part[part])} | {acc['ripcli decision (recognise_log, default thresholds)']:.3f} | "
            f"{acc['ripcli largest margin (closed set)']:.3f} | {acc['DTW 1-NN (arc length, 200 points)']:.3f} | "
            f"{part_auc[part]:.3f} |" for part, acc in part_accuracy.items()], "",
          "Open set, pooled over the queries: own-shape margin (positives) against the other models' "
          "margins (negatives).", "",
          "| quantity | value |", "|---|---|",
          f"| AUC of the margin | {rates['auc_margin']:.3f} |",
          f"| AUC of the raw log-likelihood | {rates['auc_log_likelihood']:.3f} |",
          f"| own shape recognised at the default threshold | {rates['own_recognised_rate']:.3f} |",
          f"| other shapes accepted at the default threshold | {rates['false_accept_rate']:.3f} |", "",
          "Per shape (over the folds run):", "", *shape_table(queries, shapes), "",
          "Time: characterise with calibration, median "
          f"{statistics.median(characterise_seconds):.2f} s per model ({sum(characterise_seconds):.0f} s for "
          f"{len(characterise_seconds)}); scoring "
          f"{1e3 * score_seconds / (n_queries * len(shapes)):.1f} ms per (log, model); "
          f"DTW 1-NN {1e3 * dtw_seconds / n_queries:.0f} ms per query "
          f"({(len(data[shapes[0]]) - 1) * len(shapes)} candidates).", ""]
    if errors:
        md += [f"Errors ({failed_models} model(s) failed to characterise; their shape's held-out "
               "demonstrations count as misclassified by ripcli):", "", *[f"- {e}" for e in errors[:40]],
               *([f"- ... and {len(errors) - 40} more"] if len(errors) > 40 else []), ""]
    return {
        "title": "LASA handwriting: recognition (30 shapes)",
        "goal": "report ripcli's accuracy against DTW 1-nearest-neighbour (ratio) and the open-set AUC",
        "met": None,
        "markdown": "\n".join(md),
        "queries": n_queries,
        "ripcli_accuracy_margin": ripcli_accuracy,
        "ripcli_accuracy_decision": accuracy["ripcli decision (recognise_log, default thresholds)"],
        "dtw_1nn_accuracy": dtw_accuracy,
        "accuracy_ratio_ripcli_to_dtw": ratio,
        "auc_margin": rates["auc_margin"],
        **{f"ripcli_accuracy_decision_{part}": acc["ripcli decision (recognise_log, default thresholds)"]
           for part, acc in part_accuracy.items()},
        **{f"dtw_1nn_accuracy_{part}": acc["DTW 1-NN (arc length, 200 points)"] for part, acc in part_accuracy.items()},
        "characterise_errors": failed_models,
        "errors": len(errors),
        "seconds": time.perf_counter() - started,
    }


def main() -> None:
    lasa.bench_main(run, __doc__.splitlines()[0], "fold 0 of every third shape")


if __name__ == "__main__":
    main()
