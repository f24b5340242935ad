"""Benchmark: ripcli's split/merge EM (section 2.1.4) against scikit-learn with a BIC sweep.

For each synthetic trajectory-like data set (normalised subtrajectories: column 0 time in s, then 2 or 3
normalised coordinates) and seed, both methods fit the training demonstrations and are scored on
held-out demonstrations drawn from the same generator:

* ``held_out``: mean log-likelihood per held-out sample (nats, higher is better);
* ``K``: the number of components chosen;
* ``seconds``: wall-clock fit time;
* ``gmr_rmse``: RMS distance between the GMR mean (ripcli.gmm.regress given time) and the held-out
  demonstrations' mean path, over the times every held-out demonstration covers.

Methods: ``ripcli`` (fit_mixture defaults), ``ripcli-paper`` (the paper's literal loop: 45 outer
iterations, no revert, no early stop), ``ripcli-floor3e-2`` (defaults with a 3x larger eigenvalue
floor, to show how much held-out likelihood depends on it), ``sklearn-bic``
(sklearn.mixture.GaussianMixture, full covariances, K = 1..8, lowest BIC; its defaults, raw columns)
and ``sklearn-bic-std`` (the same on standardised columns with reg_covar = 1e-2, i.e. ripcli's
eigenvalue floor as a ridge). scikit-learn is a bench-only dependency; without it those rows are
skipped.

Run ``python bench/bench_gmm.py [--quick] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections.abc import Callable

import numpy as np

from ripcli import gmm
from ripcli.errors import ConvergenceWarning

Generator = Callable[[np.random.Generator, int], list[np.ndarray]]


# ----------------------------------------------------------------------------------------------
# data: lists of demonstrations, each (n_i, 1 + d) with time first
# ----------------------------------------------------------------------------------------------


def arc_3d(rng: np.random.Generator, n_demos: int) -> list[np.ndarray]:
    """An arc from (0,0,0) to (1,0,0) with a vertical S; durations, timing and amplitude vary."""
    demos = []
    for _ in range(n_demos):
        duration = 3.0 * rng.uniform(0.8, 1.2)
        t = np.arange(0.0, duration, 0.03)
        s = t / duration
        s = s + 0.05 * np.sin(np.pi * s) * rng.normal()
        amplitude = rng.uniform(0.8, 1.2)
        y = 0.3 * amplitude * np.sin(np.pi * s) + 0.01 * rng.normal(size=s.size)
        z = 0.2 * amplitude * np.sin(2 * np.pi * s) + 0.01 * rng.normal(size=s.size)
        demos.append(np.column_stack([t, s, y, z]))
    return demos


def two_routes_2d(rng: np.random.Generator, n_demos: int) -> list[np.ndarray]:
    """Two ways round an obstacle: alternate demonstrations bulge to y = +0.4 and y = -0.4."""
    demos = []
    for i in range(n_demos):
        duration = 3.0 * rng.uniform(0.9, 1.1)
        t = np.arange(0.0, duration, 0.03)
        s = t / duration
        sign = 1.0 if i % 2 == 0 else -1.0
        y = sign * 0.4 * np.sin(np.pi * s) * rng.uniform(0.9, 1.1) + 0.01 * rng.normal(size=s.size)
        demos.append(np.column_stack([t, s, y]))
    return demos


def dip_2d(rng: np.random.Generator, n_demos: int) -> list[np.ndarray]:
    """A 'dipping' motion sampled at 100 Hz (S ~ 1500 for 5 demonstrations): out, down into a cup, up."""
    demos = []
    for _ in range(n_demos):
        duration = 3.0 * rng.uniform(0.85, 1.15)
        t = np.arange(0.0, duration, 0.01)
        s = t / duration
        depth = rng.uniform(0.25, 0.35)
        y = (-depth * np.exp(-((s - 0.5) / 0.12) ** 2) + 0.05 * np.sin(np.pi * s)
             + 0.005 * rng.normal(size=s.size))
        demos.append(np.column_stack([t, s + 0.01 * rng.normal(size=s.size), y]))
    return demos


DATASETS: dict[str, tuple[Generator, int]] = {  # generator, training demonstrations
    "arc3d-3demos": (arc_3d, 3),
    "routes2d-6demos": (two_routes_2d, 6),
    "dip2d-5demos": (dip_2d, 5),
}


def mean_path(demos: list[np.ndarray], n_times: int = 50) -> tuple[np.ndarray, np.ndarray]:
    """Times covered by every demonstration and the demonstrations' mean position at each."""
    end = min(d[-1, 0] for d in demos)
    times = np.linspace(0.0, end, n_times)
    coords = [np.column_stack([np.interp(times, d[:, 0], d[:, c]) for c in range(1, d.shape[1])])
              for d in demos]
    return times, np.mean(coords, axis=0)


# ----------------------------------------------------------------------------------------------
# methods: each returns a ripcli GaussianMixture in data units
# ----------------------------------------------------------------------------------------------


def fit_ripcli(X: np.ndarray, seed: int) -> tuple[gmm.GaussianMixture, dict]:
    fit = gmm.fit_mixture(X, rng=np.random.default_rng(seed))
    return fit.mixture, {"outer": len(fit.history), "em_steps": sum(p.em_iterations for p in fit.history),
                         "stop": fit.stop_reason}


def fit_ripcli_paper(X: np.ndarray, seed: int) -> tuple[gmm.GaussianMixture, dict]:
    fit = gmm.fit_mixture(X, rng=np.random.default_rng(seed), max_outer=45, patience=None, revert_worse=False)
    return fit.mixture, {"outer": len(fit.history), "em_steps": sum(p.em_iterations for p in fit.history),
                         "stop": fit.stop_reason}


def fit_ripcli_floor_3e2(X: np.ndarray, seed: int) -> tuple[gmm.GaussianMixture, dict]:
    fit = gmm.fit_mixture(X, rng=np.random.default_rng(seed), min_eigenvalue=3e-2)
    return fit.mixture, {"outer": len(fit.history), "stop": fit.stop_reason}


def _sklearn_sweep(X: np.ndarray, seed: int, **options: float) -> tuple[gmm.GaussianMixture, dict]:
    from sklearn.mixture import GaussianMixture as SkMixture

    models = [SkMixture(k, covariance_type="full", random_state=seed, **options).fit(X) for k in range(1, 9)]
    scores = [m.bic(X) for m in models]
    best = models[int(np.argmin(scores))]
    weights = best.weights_ / best.weights_.sum()
    mixture = gmm.GaussianMixture(weights, best.means_, best.covariances_)
    return mixture, {"bic": [round(s, 1) for s in scores]}


def fit_sklearn(X: np.ndarray, seed: int) -> tuple[gmm.GaussianMixture, dict]:
    return _sklearn_sweep(X, seed)


def fit_sklearn_standardised(X: np.ndarray, seed: int) -> tuple[gmm.GaussianMixture, dict]:
    offset, scale = gmm.column_scaling(X)
    mixture, info = _sklearn_sweep((X - offset) / scale, seed, reg_covar=1e-2)
    return gmm.affine_mixture(mixture, scale, offset), info


def sklearn_available() -> bool:
    try:
        import sklearn  # noqa: F401
    except ImportError:
        return False
    return True


# ----------------------------------------------------------------------------------------------
# the run
# ----------------------------------------------------------------------------------------------


def evaluate(method: Callable[[np.ndarray, int], tuple[gmm.GaussianMixture, dict]], train: list[np.ndarray],
             test: list[np.ndarray], seed: int) -> dict:
    X = np.vstack(train)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        mixture, info = method(X, seed)
    seconds = time.perf_counter() - start
    times, path = mean_path(test)
    gmr_mean, _ = gmm.regress(mixture, times)
    return {"held_out": float(gmm.log_density(np.vstack(test), mixture).mean()),
            "train": float(gmm.log_density(X, mixture).mean()), "K": mixture.n_components,
            "seconds": seconds, "gmr_rmse": float(np.sqrt(np.mean(np.sum((gmr_mean - path) ** 2, axis=1)))),
            **info}


def speed(quick: bool) -> dict:
    """Fit time on the 300 x 4 arc data set (3 demonstrations) for the main configurations."""
    X = np.vstack(arc_3d(np.random.default_rng(0), 3))
    configs = {
        "default": {},
        "default, no SQUAREM": {"accelerate": False},
        "paper loop, 45 outer": {"max_outer": 45, "patience": None, "revert_worse": False},
        "paper loop, 45 outer, no SQUAREM": {"max_outer": 45, "patience": None, "revert_worse": False,
                                             "accelerate": False},
    }
    repeats = 1 if quick else 3
    out = {"shape": list(X.shape)}
    for name, options in configs.items():
        best = np.inf
        for _ in range(repeats):
            start = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                fit = gmm.fit_mixture(X, rng=np.random.default_rng(1), **options)
            best = min(best, time.perf_counter() - start)
        out[name] = {"seconds": best, "outer": len(fit.history), "K": fit.n_components,
                     "em_steps": sum(p.em_iterations for p in fit.history)}
    return out


def run(quick: bool) -> dict:
    """Every data set x method x seed; quick: 2 seeds and no paper-loop rows."""
    seeds = range(2) if quick else range(8)
    methods: dict[str, Callable] = {"ripcli": fit_ripcli}
    if not quick:
        methods["ripcli-paper"] = fit_ripcli_paper
        methods["ripcli-floor3e-2"] = fit_ripcli_floor_3e2
    if sklearn_available():
        methods["sklearn-bic"] = fit_sklearn
        methods["sklearn-bic-std"] = fit_sklearn_standardised
    results: dict = {"datasets": {}, "speed": speed(quick), "sklearn": sklearn_available()}
    for name, (generator, n_train) in DATASETS.items():
        rows: dict[str, list[dict]] = {m: [] for m in methods}
        for seed in seeds:
            rng = np.random.default_rng(1000 + seed)
            train = generator(rng, n_train)
            test = generator(rng, 10)
            for method_name, method in methods.items():
                rows[method_name].append(evaluate(method, train, test, seed))
        results["datasets"][name] = {
            "S": int(sum(len(d) for d in generator(np.random.default_rng(1000), n_train))),
            "D": int(generator(np.random.default_rng(0), 1)[0].shape[1]),
            "methods": {m: summarise(r) for m, r in rows.items()}, "runs": rows}
    return results


def summarise(rows: list[dict]) -> dict:
    return {"held_out": float(np.mean([r["held_out"] for r in rows])),
            "held_out_median": float(np.median([r["held_out"] for r in rows])),
            "train": float(np.mean([r["train"] for r in rows])),
            "K": [r["K"] for r in rows], "seconds": float(np.mean([r["seconds"] for r in rows])),
            "gmr_rmse": float(np.mean([r["gmr_rmse"] for r in rows]))}


def print_report(results: dict) -> None:
    for name, data in results["datasets"].items():
        print(f"\n{name}  (S ~ {data['S']}, D = {data['D']})")
        print(f"  {'method':18s} {'held-out':>9s} {'median':>8s} {'train':>7s} {'GMR rmse':>9s} "
              f"{'time s':>7s}  K")
        for method, s in data["methods"].items():
            print(f"  {method:18s} {s['held_out']:9.3f} {s['held_out_median']:8.3f} {s['train']:7.3f} "
                  f"{s['gmr_rmse']:9.4f} {s['seconds']:7.3f}  {s['K']}")
    sp = results["speed"]
    print(f"\nfit time on {sp['shape'][0]} x {sp['shape'][1]} (arc3d, 3 demonstrations), best of runs:")
    for name, row in sp.items():
        if name != "shape":
            print(f"  {name:34s} {row['seconds']:6.3f} s  outer {row['outer']:2d}  "
                  f"EM steps {row['em_steps']:5d}  K {row['K']}")
    if not results["sklearn"]:
        print("\n(scikit-learn not installed: sklearn rows skipped)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="2 seeds, no paper-loop rows")
    parser.add_argument("--json", action="store_true", help="print the result dict as JSON")
    args = parser.parse_args()
    out = run(args.quick)
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print_report(out)
