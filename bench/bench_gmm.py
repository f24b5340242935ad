"""Benchmark: ripcli's split/merge EM (section 2.1.4) against scikit-learn with a BIC sweep.

Data: the segments the pipeline actually fits.

* ``line drawing``: ``pipeline.characterise`` (defaults, ``calibrate=False``, which leaves the
  mixtures unchanged) on synthesised line-drawing demonstrations at 100 Hz; every segment of the
  result, its pieces resampled as the pipeline does (``segment_samples(segment, 100)``: rows of
  (t s, normalised position));
* ``LASA``: each handwriting shape's 7 demonstrations as one segment of time-indexed (t s, x m, y m)
  pieces, resampled the same way (100 points each).

Folds: leave one piece out -- fit on the other pieces' samples, score the left-out piece resampled
to 100 points. (The line-drawing cuts come from RIPs found with every demonstration, the held-out
one included; both methods see the same cuts.) Per fold and method:

* ``held-out``: mean log-likelihood per held-out sample (nats, in the segment's units; higher is
  better; a difference d means the better model gives exp(d) times the density per sample);
* ``K``: components chosen; ``time``: wall-clock fit time (s), BLAS limited to one thread for both;
* ``one-piece components``: the share of components that take >= 90 % of their responsibility on
  the training pieces from a single piece (a component that memorises one demonstration).

Methods: ``ripcli`` (``pipeline.fit_segment`` with the default ``CharacteriseConfig``: what
``ripcli characterise`` fits), ``ripcli 0.5`` (the same with ripcli 0.5's selection: floor relative
to each column's spread, every resampled row counted as an observation), ``ripcli literal EM`` (the
paper's baseline, ``characterise --em literal``: section 2.1.4 as written, 45 iterations, the last
mixture), ``sklearn BIC``
(``sklearn.mixture.GaussianMixture``, full covariances, K = 1..15, lowest BIC; its defaults on the
raw columns) and ``sklearn BIC std`` (the
same sweep on standardised columns with ``reg_covar`` = 1e-2 -- ripcli's eigenvalue floor as a
ridge). Ratios are per fold (peer / ripcli for time; ripcli - peer for held-out), then the median.
A full run also times ripcli's configurations on one segment (default, no SQUAREM, the paper's
literal loop).

Run ``python -m bench.bench_gmm [--quick] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ripcli import characterise as pipeline
from ripcli import gmm
from ripcli.characterise.segmentation import resample_piece, segment_samples
from ripcli.core.normalisation import TRANSLATE, Normalisation, Segment, Subtrajectory
from ripcli.errors import ConvergenceWarning
from ripcli.simulate import scenarios

N_POINTS = 100          # per piece, the pipeline's samples_per_segment
K_RANGE = range(1, 16)  # scikit-learn's BIC sweep
CONFIG = pipeline.CharacteriseConfig(calibrate=False)
# ripcli <= 0.5's selection, side by side: the floor relative to each column's spread, every row an observation
OLD_CONFIG = pipeline.CharacteriseConfig(calibrate=False, covariance_floor=0.01, observation_interval=None,
                                        covariance="full")
# the paper's baseline: section 2.1.4 as written (characterise --em literal)
LITERAL_CONFIG = pipeline.CharacteriseConfig(calibrate=False, em="literal")
DOMINATED = 0.9  # a component taking this share of its responsibility from one piece is that piece's
LINE_SEEDS = {True: (0,), False: (0, 1, 2)}       # characterisations (quick, full)
LINE_DEMOS = {True: 4, False: 5}                  # demonstrations per characterisation
LASA_SHAPES = {True: 6, False: 30}
LASA_HELD_OUT = {True: (0,), False: tuple(range(7))}


@dataclass(frozen=True)
class Fold:
    """One held-out piece of one segment."""

    dataset: str       # "line drawing" or "LASA"
    segment: str       # label of the segment (line drawing) or the shape (LASA)
    held_out: int      # index of the left-out piece
    train: Segment     # the other pieces
    test: np.ndarray   # (N_POINTS, 1 + d), the left-out piece resampled


# ----------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------


def leave_one_out(dataset: str, label: str, segment: Segment, held_out: tuple[int, ...] | None) -> list[Fold]:
    indices = range(len(segment.pieces)) if held_out is None else held_out
    return [Fold(dataset, label, k, replace(segment, pieces=segment.pieces[:k] + segment.pieces[k + 1:]),
                 resample_piece(segment.pieces[k], N_POINTS)) for k in indices]


def line_drawing_folds(quick: bool) -> tuple[list[Fold], list[Segment]]:
    folds, segments = [], []
    for seed in LINE_SEEDS[quick]:
        rng = np.random.default_rng([31, seed])
        demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(LINE_DEMOS[quick])]
        result = pipeline.characterise(demos, CONFIG, rng=np.random.default_rng(seed))
        for i, segment in enumerate(result.segments):
            label = f"set {seed} seg {i} ({segment.kind})"
            folds += leave_one_out("line drawing", label, segment, None)
            segments.append(segment)
    return folds, segments


def lasa_segment(name: str) -> Segment:
    """A shape's demonstrations as one segment: (t, x, y) pieces in s and m, not normalised."""
    from bench import lasa

    identity = Normalisation(np.zeros(2), np.eye(2), 1.0, TRANSLATE)
    pieces = tuple(Subtrajectory(demo.times, demo.positions * lasa.MM, identity) for demo in lasa.load_shape(name))
    return Segment(None, None, TRANSLATE, pieces)


def lasa_folds(quick: bool) -> list[Fold]:
    from bench import lasa

    names = lasa.shape_names()
    shapes = names[:: len(names) // LASA_SHAPES[quick]][:LASA_SHAPES[quick]]
    folds = []
    for name in shapes:
        folds += leave_one_out("LASA", name, lasa_segment(name), LASA_HELD_OUT[quick])
    return folds


# ----------------------------------------------------------------------------------------------
# methods: each fits a Segment and returns a ripcli GaussianMixture in the data's units
# ----------------------------------------------------------------------------------------------


def fit_ripcli(segment: Segment, seed: int) -> gmm.GaussianMixture:
    return pipeline.fit_segment(segment, CONFIG, np.random.default_rng(seed)).mixture


def fit_ripcli_old(segment: Segment, seed: int) -> gmm.GaussianMixture:
    return pipeline.fit_segment(segment, OLD_CONFIG, np.random.default_rng(seed)).mixture


def fit_ripcli_literal(segment: Segment, seed: int) -> gmm.GaussianMixture:
    return pipeline.fit_segment(segment, LITERAL_CONFIG, np.random.default_rng(seed)).mixture


def dominated_share(segment: Segment, mixture: gmm.GaussianMixture) -> tuple[int, int]:
    """Components taking >= DOMINATED of their responsibility from one piece, and all components."""
    resp = np.array([gmm.responsibilities(resample_piece(piece, N_POINTS), mixture).sum(axis=0)
                     for piece in segment.pieces])
    return int(np.sum(resp.max(axis=0) / np.maximum(resp.sum(axis=0), 1e-300) >= DOMINATED)), mixture.n_components


def _sklearn_sweep(X: np.ndarray, seed: int, **options: float) -> gmm.GaussianMixture:
    from sklearn.exceptions import ConvergenceWarning as SkConvergenceWarning
    from sklearn.mixture import GaussianMixture as SkMixture

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SkConvergenceWarning)
        models = [SkMixture(k, covariance_type="full", random_state=seed, **options).fit(X) for k in K_RANGE]
    best = models[int(np.argmin([m.bic(X) for m in models]))]
    return gmm.GaussianMixture(best.weights_ / best.weights_.sum(), best.means_, best.covariances_)


def fit_sklearn(segment: Segment, seed: int) -> gmm.GaussianMixture:
    return _sklearn_sweep(segment_samples(segment, N_POINTS), seed)


def fit_sklearn_standardised(segment: Segment, seed: int) -> gmm.GaussianMixture:
    X = segment_samples(segment, N_POINTS)
    offset, scale = gmm.column_scaling(X)
    return gmm.affine_mixture(_sklearn_sweep((X - offset) / scale, seed, reg_covar=1e-2), scale, offset)


METHODS: dict[str, Callable[[Segment, int], gmm.GaussianMixture]] = {
    "ripcli": fit_ripcli, "ripcli 0.5": fit_ripcli_old, "ripcli literal EM": fit_ripcli_literal,
    "sklearn BIC": fit_sklearn, "sklearn BIC std": fit_sklearn_standardised}
PEERS = ("ripcli 0.5", "ripcli literal EM", "sklearn BIC", "sklearn BIC std")


def evaluate(fold: Fold, seed: int) -> dict[str, dict[str, float]]:
    """Every method on one fold: held-out mean log-likelihood, K, fit time."""
    out = {}
    for name, method in METHODS.items():
        started = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            mixture = method(fold.train, seed)
        seconds = time.perf_counter() - started
        dominated, total = dominated_share(fold.train, mixture)
        out[name] = {"held_out": float(gmm.log_density(fold.test, mixture).mean()),
                     "K": mixture.n_components, "seconds": seconds, "dominated": dominated}
    return out


def speed(segment: Segment, repeats: int) -> list[dict[str, Any]]:
    """ripcli's fit time on one segment for the main configurations (median, min, max)."""
    X = segment_samples(segment, N_POINTS)
    # step 3's floor and the evidence count exactly as characterise hands them to fit_mixture
    floor_options = ({"min_eigenvalue": CONFIG.covariance_floor} if CONFIG.covariance_floor is not None else
                     {"floor": pipeline.physical_floor(segment, CONFIG),
                      "n_effective": pipeline.independent_observations(segment, CONFIG)})
    configs = {
        "default": {},
        "default, no SQUAREM": {"accelerate": False},
        "paper loop (45 outer, no revert, no early stop)": {"patience": None, "revert_worse": False},
        "paper loop, no SQUAREM": {"patience": None, "revert_worse": False, "accelerate": False},
    }
    rows = []
    for name, options in configs.items():
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                fit = gmm.fit_mixture(X, rng=np.random.default_rng(1), max_outer=CONFIG.iterations,
                                      max_em=CONFIG.em_iterations, **floor_options, **options)
            times.append(time.perf_counter() - started)
        rows.append({"config": name, "samples": len(X), "median_s": statistics.median(times),
                     "min_s": min(times), "max_s": max(times), "outer": len(fit.history), "K": fit.n_components,
                     "em_steps": sum(p.em_iterations for p in fit.history), "stop": fit.stop_reason})
    return rows


# ----------------------------------------------------------------------------------------------
# summary
# ----------------------------------------------------------------------------------------------


def spread(values: list[float]) -> tuple[float, float, float]:
    return statistics.median(values), min(values), max(values)


def summarise(rows: list[dict]) -> dict[str, dict[str, Any]]:
    """Per method: medians [min, max] over folds, and the per-fold ratios against ripcli."""
    out = {}
    for name in METHODS:
        held = [r["scores"][name]["held_out"] for r in rows]
        diff = [r["scores"]["ripcli"]["held_out"] - r["scores"][name]["held_out"] for r in rows]
        ratio = [r["scores"][name]["seconds"] / r["scores"]["ripcli"]["seconds"] for r in rows]
        out[name] = {"held_out": spread(held), "ripcli_minus": spread(diff),
                     "ripcli_better": sum(d >= 0 for d in diff), "K": spread([r["scores"][name]["K"] for r in rows]),
                     "dominated": (sum(r["scores"][name]["dominated"] for r in rows)
                                   / max(sum(r["scores"][name]["K"] for r in rows), 1)),
                     "seconds": spread([r["scores"][name]["seconds"] for r in rows]),
                     "total_s": sum(r["scores"][name]["seconds"] for r in rows), "time_ratio": spread(ratio)}
    return out


def _triple(values: tuple[float, float, float], fmt: str) -> str:
    return f"{values[0]:{fmt}} [{values[1]:{fmt}}, {values[2]:{fmt}}]"


def method_table(summary: dict[str, dict[str, Any]], n_folds: int) -> list[str]:
    lines = ["| method | held-out log-lik / sample | ripcli - method | folds ripcli at least level | K | "
             "one-piece components | fit time s | time / ripcli | total fit s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        own = name == "ripcli"
        better = "" if own else f"{s['ripcli_better']}/{n_folds}"
        lines.append(
            f"| {name} | {_triple(s['held_out'], '.2f')} | {'' if own else _triple(s['ripcli_minus'], '.2f')} | "
            f"{better} | {_triple(s['K'], '.0f')} | {s['dominated']:.0%} | "
            f"{_triple(s['seconds'], '.3f')} | {'1' if own else _triple(s['time_ratio'], '.2f')} | "
            f"{s['total_s']:.1f} |")
    return lines


def segment_table(rows: list[dict]) -> list[str]:
    """Line drawing per segment: median held-out and K of each method over its folds."""
    labels = list(dict.fromkeys(r["segment"] for r in rows))
    lines = ["| segment | pieces | " + " | ".join(f"{m} held-out (K)" for m in METHODS) + " |",
             "|---|---|" + "---|" * len(METHODS)]
    for label in labels:
        mine = [r for r in rows if r["segment"] == label]
        cells = []
        for m in METHODS:
            held = statistics.median(r["scores"][m]["held_out"] for r in mine)
            ks = sorted({r["scores"][m]["K"] for r in mine})
            cells.append(f"{held:.2f} ({', '.join(map(str, ks))})")
        lines.append(f"| {label} | {mine[0]['pieces']} | " + " | ".join(cells) + " |")
    return lines


def fold_table(rows: list[dict]) -> list[str]:
    """Held-out log-likelihood per fold (line drawing), every method side by side."""
    lines = ["| segment | held-out piece | " + " | ".join(f"{m} (K)" for m in METHODS) + " |",
             "|---|---|" + "---|" * len(METHODS)]
    for r in rows:
        cells = [f"{r['scores'][m]['held_out']:.2f} ({r['scores'][m]['K']})" for m in METHODS]
        lines.append(f"| {r['segment']} | {r['held_out_piece']} | " + " | ".join(cells) + " |")
    return lines


def speed_table(rows: list[dict]) -> list[str]:
    lines = [f"ripcli's fit on one line-drawing segment ({rows[0]['samples']} samples x 4), median [min, max]:", "",
             "| configuration | fit time s | outer iterations | EM steps | K | stop |", "|---|---|---|---|---|---|"]
    lines += [f"| {r['config']} | {r['median_s']:.3f} [{r['min_s']:.3f}, {r['max_s']:.3f}] | {r['outer']} | "
              f"{r['em_steps']} | {r['K']} | {r['stop']} |" for r in rows]
    return lines


# ----------------------------------------------------------------------------------------------
# the run
# ----------------------------------------------------------------------------------------------


def run(quick: bool = False) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # both sides single-threaded: 2 shared cores oversubscribe otherwise
        return _run(quick)


def _run(quick: bool) -> dict[str, Any]:
    line, segments = line_drawing_folds(quick)
    datasets = {"line drawing": line, "LASA": lasa_folds(quick)}
    results: dict[str, list[dict]] = {}
    for dataset, folds in datasets.items():
        results[dataset] = [{"segment": f.segment, "held_out_piece": f.held_out, "pieces": len(f.train.pieces) + 1,
                             "scores": evaluate(f, seed)} for seed, f in enumerate(folds)]
    summaries = {dataset: summarise(rows) for dataset, rows in results.items()}
    md = []
    for dataset, rows in results.items():
        n_sets = len(LINE_SEEDS[quick])
        where = (f"{len(set(r['segment'] for r in rows))} segments of {n_sets} characterisation(s) of "
                 f"{LINE_DEMOS[quick]} synthesised demonstrations at 100 Hz" if dataset == "line drawing" else
                 f"{len(set(r['segment'] for r in rows))} shapes, 7 demonstrations each as one (t, x, y) segment")
        md += [f"**{dataset}**: {where}; {len(rows)} leave-one-piece-out folds, median [min, max] over folds.", "",
               *method_table(summaries[dataset], len(rows)), ""]
    md += [f"scikit-learn's sweep stops at K = {K_RANGE[-1]}: folds where it chose the ceiling: "
           + ", ".join(f"{d} {sum(r['scores']['sklearn BIC']['K'] == K_RANGE[-1] for r in rows)}/{len(rows)} (raw), "
                       f"{sum(r['scores']['sklearn BIC std']['K'] == K_RANGE[-1] for r in rows)}/{len(rows)} (std)"
                       for d, rows in results.items()) + ".", ""]
    md += ["Line drawing, per segment (median held-out over its folds; the K chosen):", "",
           *segment_table(results["line drawing"]), "",
           "Line drawing, per fold (held-out log-likelihood per sample, K):", "",
           *fold_table(results["line drawing"]), ""]
    speed_rows = [] if quick else speed(max(segments, key=lambda s: len(s.pieces[0].times)), repeats=5)
    if speed_rows:
        md += speed_table(speed_rows) + [""]
    out: dict[str, Any] = {
        "title": "Gaussian mixtures (section 2.1.4): split/merge EM vs scikit-learn BIC sweep",
        "goal": "held-out log-likelihood per sample at least scikit-learn's BIC sweep (K = 1..15) on >= 2/3 of "
                "the line-drawing folds and on LASA, median difference >= 0 (issue 15); ripcli 0.5's selection "
                "and the paper's literal EM (`--em literal`) side by side",
        "met": all(summaries[d]["sklearn BIC"]["ripcli_better"] * 3 >= 2 * len(results[d])
                   and summaries[d]["sklearn BIC"]["ripcli_minus"][0] >= 0 for d in results),
        "markdown": "\n".join(md),
    }
    for dataset, summary in summaries.items():
        key = dataset.replace(" ", "_")
        for peer in PEERS:
            pk = peer.replace(" ", "_").replace("BIC", "bic")
            out[f"{key}: ripcli - {pk} held-out (median)"] = summary[peer]["ripcli_minus"][0]
            out[f"{key}: {pk} / ripcli time (median)"] = summary[peer]["time_ratio"][0]
        out[f"{key}: ripcli K (median)"] = summary["ripcli"]["K"][0]
        out[f"{key}: ripcli folds at least level with sklearn_bic"] = (
            f"{summary['sklearn BIC']['ripcli_better']}/{len(results[dataset])}")
        out[f"{key}: ripcli one-piece components"] = summary["ripcli"]["dominated"]
        out[f"{key}: ripcli 0.5 one-piece components"] = summary["ripcli 0.5"]["dominated"]
        out[f"{key}: sklearn_bic K (median)"] = summary["sklearn BIC"]["K"][0]
        out[f"{key}: ripcli literal EM K (median)"] = summary["ripcli literal EM"]["K"][0]
    out["folds"] = results
    out["speed"] = speed_rows
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer folds and shapes, no speed table")
    parser.add_argument("--json", action="store_true", help="print the result dict as JSON")
    args = parser.parse_args()
    out = run(args.quick)
    if args.json:
        print(json.dumps({k: v for k, v in out.items() if k != "markdown"}, indent=2))
    else:
        print(out["markdown"])


if __name__ == "__main__":
    main()
