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
ridge), and ``sklearn BIC std n_eff`` (standardised, the same ridge, the BIC counting ripcli's
evidence -- ``independent_observations``, not every resampled row -- and the K boundary moved up
to 30 while it is hit). The verdict is against the strongest of the three scikit-learn rows, chosen
on the development folds (bench/splits.py) and judged on the held-out folds; the development and
all-data tables are beside it. Ratios are per fold (peer / ripcli for time; ripcli - peer for
held-out), then the median.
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

from bench import splits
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
LINE_DEMOS = {True: 4, False: 5}                  # demonstrations per characterisation
LASA_QUICK_PER_PART = 3                           # quick: 3 development and 3 held-out shapes
LASA_HELD_OUT = {True: (0,), False: tuple(range(7))}
K_CEILING = 30          # the n_eff sweep moves its boundary up in steps of 5 while it is hit, to here
STRONGEST = ("sklearn BIC", "sklearn BIC std", "sklearn BIC std n_eff")  # the peer's configurations


def line_seeds(quick: bool) -> list[tuple[str, int]]:
    """(part, seed) of the line-drawing characterisations (bench.splits): quick one of each part."""
    return [(part, seed) for part, seeds in splits.LINE_DRAWING_SEEDS.items()
            for seed in (seeds[:1] if quick else seeds)]


@dataclass(frozen=True)
class Fold:
    """One held-out piece of one segment."""

    dataset: str       # "line drawing" or "LASA"
    part: str          # bench.splits: "development" or "held-out"
    segment: str       # label of the segment (line drawing) or the shape (LASA)
    held_out: int      # index of the left-out piece
    train: Segment     # the other pieces
    test: np.ndarray   # (N_POINTS, 1 + d), the left-out piece resampled


# ----------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------


def leave_one_out(dataset: str, label: str, segment: Segment, held_out: tuple[int, ...] | None,
                  part: str) -> list[Fold]:
    indices = range(len(segment.pieces)) if held_out is None else held_out
    return [Fold(dataset, part, label, k, replace(segment, pieces=segment.pieces[:k] + segment.pieces[k + 1:]),
                 resample_piece(segment.pieces[k], N_POINTS)) for k in indices]


def line_drawing_folds(quick: bool) -> tuple[list[Fold], list[Segment]]:
    folds, segments = [], []
    for part, seed in line_seeds(quick):
        rng = np.random.default_rng([31, seed])
        demos = [scenarios.synthesise(rng=rng, rate=100.0) for _ in range(LINE_DEMOS[quick])]
        result = pipeline.characterise(demos, CONFIG, rng=np.random.default_rng(seed))
        for i, segment in enumerate(result.segments):
            label = f"set {seed} seg {i} ({segment.kind})"
            folds += leave_one_out("line drawing", label, segment, None, part)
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

    shapes = splits.quick_lasa_shapes(LASA_QUICK_PER_PART) if quick else splits.lasa_shapes(splits.ALL,
                                                                                          lasa.shape_names())
    folds = []
    for name in shapes:
        folds += leave_one_out("LASA", name, lasa_segment(name), LASA_HELD_OUT[quick], splits.lasa_part(name))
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


def _sklearn_sweep(X: np.ndarray, seed: int, n_effective: float | None = None,
                   ceiling: int = K_RANGE[-1], **options: float) -> gmm.GaussianMixture:
    """scikit-learn's full-covariance mixtures for K = 1..15, the lowest BIC. With ``n_effective`` the BIC
    counts that many observations (ripcli's evidence count: the log-likelihood scaled by n_eff / n, the
    penalty log n_eff), and while the chosen K is the sweep's largest the sweep goes on, 5 sizes at a
    time, up to ``ceiling``."""
    from sklearn.exceptions import ConvergenceWarning as SkConvergenceWarning
    from sklearn.mixture import GaussianMixture as SkMixture

    def bic(model: SkMixture) -> float:
        if n_effective is None:
            return model.bic(X)
        return -2.0 * model.score(X) * n_effective + model._n_parameters() * np.log(n_effective)

    sizes = list(K_RANGE)
    models: list[SkMixture] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SkConvergenceWarning)
        while True:
            models += [SkMixture(k, covariance_type="full", random_state=seed, **options).fit(X)
                       for k in sizes[len(models):] if k <= len(X)]
            best = int(np.argmin([bic(m) for m in models]))
            if n_effective is None or best < len(models) - 1 or sizes[-1] >= ceiling:
                break
            sizes += list(range(sizes[-1] + 1, min(sizes[-1] + 5, ceiling) + 1))
    chosen = models[best]
    return gmm.GaussianMixture(chosen.weights_ / chosen.weights_.sum(), chosen.means_, chosen.covariances_)


def fit_sklearn(segment: Segment, seed: int) -> gmm.GaussianMixture:
    return _sklearn_sweep(segment_samples(segment, N_POINTS), seed)


def fit_sklearn_standardised(segment: Segment, seed: int) -> gmm.GaussianMixture:
    X = segment_samples(segment, N_POINTS)
    offset, scale = gmm.column_scaling(X)
    return gmm.affine_mixture(_sklearn_sweep((X - offset) / scale, seed, reg_covar=1e-2), scale, offset)


def fit_sklearn_effective(segment: Segment, seed: int) -> gmm.GaussianMixture:
    """Standardised columns, ripcli's ridge, ripcli's evidence count in the BIC, the K boundary moved."""
    X = segment_samples(segment, N_POINTS)
    offset, scale = gmm.column_scaling(X)
    n_effective = pipeline.independent_observations(segment, CONFIG)
    return gmm.affine_mixture(_sklearn_sweep((X - offset) / scale, seed, n_effective=n_effective,
                                             ceiling=K_CEILING, reg_covar=1e-2), scale, offset)


METHODS: dict[str, Callable[[Segment, int], gmm.GaussianMixture]] = {
    "ripcli": fit_ripcli, "ripcli 0.5": fit_ripcli_old, "ripcli literal EM": fit_ripcli_literal,
    "sklearn BIC": fit_sklearn, "sklearn BIC std": fit_sklearn_standardised,
    "sklearn BIC std n_eff": fit_sklearn_effective}
PEERS = ("ripcli 0.5", "ripcli literal EM", *STRONGEST)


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


def strongest_peer(rows: list[dict]) -> str:
    """The peer configuration (STRONGEST) with the highest median held-out log-likelihood on these rows
    (the development folds: the peer is tuned on the same part ripcli's defaults may be)."""
    return max(STRONGEST, key=lambda m: statistics.median(r["scores"][m]["held_out"] for r in rows))


def goal_verdict(summary: dict[str, dict[str, Any]], peer: str, n_folds: int) -> bool:
    """Level or above the peer on >= 2/3 of the folds, and the median difference >= 0."""
    return summary[peer]["ripcli_better"] * 3 >= 2 * n_folds and summary[peer]["ripcli_minus"][0] >= 0


def _run(quick: bool) -> dict[str, Any]:
    line, segments = line_drawing_folds(quick)
    datasets = {"line drawing": line, "LASA": lasa_folds(quick)}
    results: dict[str, list[dict]] = {}
    for dataset, folds in datasets.items():
        results[dataset] = [{"segment": f.segment, "part": f.part, "held_out_piece": f.held_out,
                             "pieces": len(f.train.pieces) + 1, "scores": evaluate(f, seed)}
                            for seed, f in enumerate(folds)]
    parts = (splits.HELD_OUT, splits.DEVELOPMENT, splits.ALL)
    by_part = {d: {part: [r for r in rows if part == splits.ALL or r["part"] == part] for part in parts}
               for d, rows in results.items()}
    summaries = {d: {part: summarise(rows) for part, rows in p.items()} for d, p in by_part.items()}
    strongest = {d: strongest_peer(p[splits.DEVELOPMENT]) for d, p in by_part.items()}
    verdicts = {d: goal_verdict(summaries[d][splits.HELD_OUT], strongest[d], len(by_part[d][splits.HELD_OUT]))
                for d in results}
    md = ["Folds are split (bench/splits.py): LASA shapes into development and held-out halves, line-drawing "
          f"characterisation seeds {splits.LINE_DRAWING_SEEDS[splits.DEVELOPMENT]} (development) and "
          f"{splits.LINE_DRAWING_SEEDS[splits.HELD_OUT]} (held-out). The strongest scikit-learn configuration "
          "(of " + ", ".join(f"`{m}`" for m in STRONGEST) + ") is chosen per data set by its median held-out "
          "log-likelihood on the development folds; the verdict is ripcli against it on the held-out folds. "
          "Every LASA default was chosen before the split on all 30 shapes (docs/design.md, \"Development and "
          "held-out data\"): LASA's held-out half is held out from the peer's choice, not from ripcli's history.",
          "", "| data set | strongest peer (development) | held-out folds ripcli at least level | median ripcli - "
          "peer (held-out) | development | all |", "|---|---|---|---|---|---|"]
    for d in results:
        peer = strongest[d]
        cells = []
        for part in parts:
            s, n = summaries[d][part][peer], len(by_part[d][part])
            cells.append(f"{s['ripcli_better']}/{n}, {s['ripcli_minus'][0]:+.2f}")
        held = summaries[d][splits.HELD_OUT][peer]
        md.append(f"| {d} | {peer} | {held['ripcli_better']}/{len(by_part[d][splits.HELD_OUT])} | "
                  f"{held['ripcli_minus'][0]:+.2f} | {cells[1]} | {cells[2]} |")
    md.append("")
    for dataset, rows in results.items():
        n_sets = len(line_seeds(quick))
        where = (f"{len(set(r['segment'] for r in rows))} segments of {n_sets} characterisation(s) of "
                 f"{LINE_DEMOS[quick]} synthesised demonstrations at 100 Hz" if dataset == "line drawing" else
                 f"{len(set(r['segment'] for r in rows))} shapes, 7 demonstrations each as one (t, x, y) segment")
        for part in parts:
            n = len(by_part[dataset][part])
            md += [f"**{dataset}, {part} folds**" + (f": {where}" if part == splits.ALL else "")
                   + f"; {n} leave-one-piece-out folds, median [min, max] over folds.", "",
                   *method_table(summaries[dataset][part], n), ""]
    md += [f"scikit-learn's sweep stops at K = {K_RANGE[-1]} (the n_eff sweep moves on to {K_CEILING}): folds where "
           "it chose its ceiling: "
           + ", ".join(f"{d} {sum(r['scores']['sklearn BIC']['K'] == K_RANGE[-1] for r in rows)}/{len(rows)} (raw), "
                       f"{sum(r['scores']['sklearn BIC std']['K'] == K_RANGE[-1] for r in rows)}/{len(rows)} (std), "
                       f"{sum(r['scores']['sklearn BIC std n_eff']['K'] >= K_CEILING for r in rows)}/{len(rows)} "
                       "(std n_eff)"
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
        "goal": "held-out log-likelihood per sample at least the strongest scikit-learn BIC configuration's "
                "(chosen on the development folds) on >= 2/3 of the held-out line-drawing folds and of the "
                "held-out LASA folds, median difference >= 0 (issues 15, 28; "
                + "; ".join(f"{d}: {strongest[d]}, {summaries[d][splits.HELD_OUT][strongest[d]]['ripcli_better']}/"
                            f"{len(by_part[d][splits.HELD_OUT])}" for d in results)
                + "); ripcli 0.5's selection and the paper's literal EM (`--em literal`) side by side",
        "met": None if quick else all(verdicts.values()),
        "goals": [(f"{d} alone (held-out folds, against {strongest[d]})", None if quick else verdicts[d])
                  for d in results],
        "markdown": "\n".join(md),
    }
    for dataset in results:
        key = dataset.replace(" ", "_")
        out[f"{key}: strongest peer (development)"] = strongest[dataset]
        for part in parts:
            summary = summaries[dataset][part]
            tag = f"{key} {part}"
            for peer in PEERS:
                pk = peer.replace(" ", "_").replace("BIC", "bic")
                out[f"{tag}: ripcli - {pk} held-out (median)"] = summary[peer]["ripcli_minus"][0]
            out[f"{tag}: ripcli folds at least level with the strongest peer"] = (
                f"{summary[strongest[dataset]]['ripcli_better']}/{len(by_part[dataset][part])}")
        summary = summaries[dataset][splits.ALL]
        for peer in PEERS:
            pk = peer.replace(" ", "_").replace("BIC", "bic")
            out[f"{key} all: {pk} / ripcli time (median)"] = summary[peer]["time_ratio"][0]
        out[f"{key} all: ripcli K (median)"] = summary["ripcli"]["K"][0]
        out[f"{key} all: ripcli one-piece components"] = summary["ripcli"]["dominated"]
        out[f"{key} all: ripcli 0.5 one-piece components"] = summary["ripcli 0.5"]["dominated"]
        out[f"{key} all: sklearn_bic K (median)"] = summary["sklearn BIC"]["K"][0]
        out[f"{key} all: sklearn_bic_std_n_eff K (median)"] = summary["sklearn BIC std n_eff"]["K"][0]
        out[f"{key} all: ripcli literal EM K (median)"] = summary["ripcli literal EM"]["K"][0]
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
