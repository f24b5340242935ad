"""Benchmark: reproducing the LASA handwriting shapes, ripcli against DMP and GMR in the same run.

Protocol (per shape, leave-one-out over its 7 demonstrations: 30 x 7 = 210 folds):

* ripcli: ``characterise`` on the 6 training demonstrations with fiducials ``start`` and ``goal``
  (each demonstration's first and last point), defaults throughout (``calibrate=False``: the
  calibration only serves recognition and leaves the model's mixtures bit-identical), then
  ``reproduce`` from the held-out start to the held-out goal with the ``robust`` default and the
  paper's ``literal`` Nelder-Mead; also the GMR mean path of ripcli's own model (``gmr_path``);
* DMP (movement_primitives): ``imitate`` the time-normalised mean of the 6 demonstrations (each
  resampled to the same phase grid, duration the mean duration), then ``configure`` the held-out
  start and goal and run ``open_loop``; the package's defaults otherwise (10 weights per
  dimension, alpha_y = 25, beta_y = 6.25);
* GMR (gmr): a K = 8 Gaussian mixture over the (t, x, y) samples of the 6 demonstrations in mm,
  fitted by scikit-learn's ``GaussianMixture`` (full covariances, k-means init; gmr's own
  ``from_samples`` EM takes 13-16 s per fold on these 6000 samples), handed to ``gmr.GMM`` for the
  regression: the conditional mean path E[x, y | t] for t in [0, mean duration], shifted
  to the held-out start and goal by adding (1 - s) (start' - p(0)) + s (goal' - p(T)), s = t / T --
  the linear blend of the two end offsets a user would apply.

Every path and the held-out demonstration are resampled to 200 points equally spaced in arc length
(bench.lasa) and compared by discrete Frechet distance, mean DTW distance per aligned pair, and
end-point error (last point to the held-out goal), all in mm. A failure is no path (an exception)
or a non-finite one. A path is off-shape when its Frechet distance to the held-out demonstration
exceeds the shape's own spread: the largest Frechet distance between two of its 7 demonstrations
(so an off-shape path is further from the held-out demonstration than any demonstration is from
any other). A shape counts against a method when any of its folds failed or went off-shape.
Time per fold is the wall-clock time of fitting plus producing one path (for ripcli: characterise
+ reproduce), with BLAS and OpenMP limited to one thread for every method.

Split (bench/splits.py): 15 development and 15 held-out shapes. The peers are also tuned on the
development shapes by the rule ripcli's defaults are held to (least median Frechet over the
development folds): DMP's weights per dimension from DMP_WEIGHTS, GMR's components from GMR_SIZES,
giving the rows "DMP tuned" and "GMR tuned" beside the defaults. The best peer is the peer row with
the smallest median Frechet distance on the development shapes (ripcli's ``gmr_path`` is a row for
the paper's GMR-versus-optimisation question, not a peer); the verdict is taken on the held-out
shapes, the development and all-data tables beside it. ``quick``: the first 3 shapes of each part,
folds 0 and 3.

Run ``python -m bench.bench_lasa [--quick]``; the grid plot goes to docs/img/lasa-grid.png
(quick: bench/out/img/lasa-grid-quick.png, never docs/).
"""

from __future__ import annotations

import statistics
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bench import lasa, splits
from ripcli import characterise as pipeline
from ripcli import reproduce as R

N_POINTS = 200            # arc-length resampling of every compared path
GMR_COMPONENTS = 8
PHASE_SAMPLES = 1000      # DMP / GMR time grid (the LASA demonstrations have 1000 samples)
SAMPLE_RATE = 200.0       # Hz, ripcli's spline sampled for comparison
QUICK_SHAPES = 6
QUICK_FOLDS = (0, 3)
RIPCLI = ("ripcli robust", "ripcli literal", "ripcli gmr_path")
PEERS = ("DMP", "GMR", "DMP tuned", "GMR tuned")
METHODS = RIPCLI + PEERS
# the peers' own parameter, tuned by the rule ripcli's defaults are held to: the least median Frechet
# over the development folds (bench/splits.py); the held-out folds judge the choice
DMP_WEIGHTS = (5, 10, 20, 50, 100)   # movement_primitives' n_weights_per_dim (its default 10)
GMR_SIZES = (4, 8, 12, 16)           # components (this bench's default 8)
QUICK_PER_PART = 3
IMG = Path(__file__).resolve().parents[1] / "docs" / "img"


@dataclass
class Outcome:
    """One method on one fold (metrics in mm, NaN when it failed)."""

    shape: str
    fold: int
    method: str
    frechet: float = float("nan")
    dtw: float = float("nan")
    endpoint: float = float("nan")
    seconds: float = float("nan")
    error: str = ""
    warnings: list[str] = field(default_factory=list)
    path: np.ndarray | None = None  # mm, the compared path before resampling
    off_shape: bool = False         # Frechet above the shape's demonstration spread

    @property
    def failed(self) -> bool:
        return bool(self.error)

    @property
    def bad(self) -> bool:
        return self.failed or self.off_shape


# ------------------------------------------------------------------------------------------- peers

def phase_mean(demos: list[lasa.LasaDemo]) -> tuple[np.ndarray, np.ndarray]:
    """The time-normalised mean of the demonstrations: times (PHASE_SAMPLES,) s and positions mm."""
    phase = np.linspace(0.0, 1.0, PHASE_SAMPLES)
    stack = [np.column_stack([np.interp(phase * d.times[-1], d.times, d.positions[:, j]) for j in range(2)])
             for d in demos]
    duration = float(np.mean([d.times[-1] for d in demos]))
    return phase * duration, np.mean(stack, axis=0)


def dmp_path(train: list[lasa.LasaDemo], start: np.ndarray, goal: np.ndarray, seed: int,
             n_weights: int = 10) -> np.ndarray:
    from movement_primitives.dmp import DMP

    times, mean = phase_mean(train)
    dmp = DMP(n_dims=2, execution_time=float(times[-1]), dt=float(times[1] - times[0]),
              n_weights_per_dim=n_weights)
    dmp.imitate(times, mean)
    dmp.configure(start_y=start, goal_y=goal)
    return dmp.open_loop()[1]


def gmr_peer_path(train: list[lasa.LasaDemo], start: np.ndarray, goal: np.ndarray, seed: int,
                  components: int = GMR_COMPONENTS) -> np.ndarray:
    from gmr import GMM
    from sklearn.mixture import GaussianMixture

    samples = np.vstack([np.column_stack([d.times, d.positions]) for d in train])
    fit = GaussianMixture(n_components=components, covariance_type="full",
                          random_state=seed).fit(samples)
    gmm = GMM(n_components=components, priors=fit.weights_, means=fit.means_,
              covariances=fit.covariances_)
    duration = float(np.mean([d.times[-1] for d in train]))
    times = np.linspace(0.0, duration, PHASE_SAMPLES)
    mean = gmm.predict(np.array([0]), times[:, None])
    s = (times / duration)[:, None]
    return mean + (1.0 - s) * (start - mean[0]) + s * (goal - mean[-1])


PEER_PATHS: dict[str, Callable[..., np.ndarray]] = {"DMP": dmp_path, "GMR": gmr_peer_path}


def candidates() -> dict[str, Callable[..., np.ndarray]]:
    """Every configuration of the peers tried on the development folds, by name ("DMP n=20", "GMR K=12")."""
    out: dict[str, Callable[..., np.ndarray]] = {}
    for n in DMP_WEIGHTS:
        out[f"DMP n={n}"] = lambda *a, n=n: dmp_path(*a, n_weights=n)
    for k in GMR_SIZES:
        out[f"GMR K={k}"] = lambda *a, k=k: gmr_peer_path(*a, components=k)
    return out


DEFAULT_CANDIDATE = {"DMP": "DMP n=10", "GMR": f"GMR K={GMR_COMPONENTS}"}


# ----------------------------------------------------------------------------------------- a fold

def shape_spread(demos: list[lasa.LasaDemo]) -> float:
    """mm, the largest discrete Frechet distance between two of a shape's demonstrations."""
    paths = [lasa.resample_arclength(d.positions, N_POINTS) for d in demos]
    return max(float(lasa.discrete_frechet(paths[i], paths[j]))
               for i in range(len(paths)) for j in range(i + 1, len(paths)))


def measure(outcome: Outcome, path: np.ndarray, held: lasa.LasaDemo) -> Outcome:
    """Fill in the metrics of a path (mm) against the held-out demonstration, or mark it failed."""
    path = np.asarray(path, dtype=np.float64)
    if path.ndim != 2 or len(path) < 2 or not np.all(np.isfinite(path)):
        outcome.error = f"non-finite or empty path (shape {path.shape})"
        return outcome
    ours = lasa.resample_arclength(path, N_POINTS)
    theirs = lasa.resample_arclength(held.positions, N_POINTS)
    outcome.frechet = float(lasa.discrete_frechet(ours, theirs))
    outcome.dtw = float(lasa.dtw_mean(ours, theirs))
    outcome.endpoint = float(np.linalg.norm(path[-1] - held.positions[-1]))
    outcome.path = path
    return outcome


def one_line(exc: BaseException) -> str:
    return f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"


def run_fold(demos: list[lasa.LasaDemo], fold: int, seed: int,
             peers: dict[str, Callable[..., np.ndarray]]) -> tuple[list[Outcome], dict[str, Any]]:
    """ripcli's methods and the named peer configurations on one leave-one-out fold; also what
    characterise found (RIPs, segments)."""
    held = demos[fold]
    train = [d for k, d in enumerate(demos) if k != fold]
    shape = held.shape
    outcomes = []
    scene = {"start": held.positions[0] * lasa.MM, "goal": held.positions[-1] * lasa.MM}
    info: dict[str, Any] = {"rips": None, "segments": None, "error": ""}
    started = time.perf_counter()
    model = None
    try:
        config = pipeline.CharacteriseConfig(calibrate=False)
        model = pipeline.characterise([lasa.to_demonstration(d) for d in train], config,
                                      rng=np.random.default_rng(seed), name=shape).model
        info["rips"] = [rip.label for rip in model.rips]
        info["segments"] = len(model.segments)
    except Exception as exc:  # noqa: BLE001 - a characterise failure is a result to report
        info["error"] = one_line(exc)
    characterise_seconds = time.perf_counter() - started
    for method in RIPCLI:
        outcome = Outcome(shape, fold, method)
        if model is None:
            outcome.error = f"characterise: {info['error']}"
            outcomes.append(outcome)
            continue
        started = time.perf_counter()
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                if method == "ripcli gmr_path":
                    result = R.gmr_path(model, scene)
                else:
                    variant = method.split()[1]
                    result = R.reproduce(model, scene, config=R.ReproductionConfig(variant=variant))
            _, path = result.sample(SAMPLE_RATE)
            outcome.seconds = characterise_seconds + time.perf_counter() - started
            outcome.warnings = sorted({one_line(w.message) for w in caught})
            measure(outcome, path / lasa.MM, held)
        except Exception as exc:  # noqa: BLE001 - a failed reproduction is a result to report
            outcome.error = one_line(exc)
        outcomes.append(outcome)
    for method, peer_path in peers.items():
        outcome = Outcome(shape, fold, method)
        started = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                path = peer_path(train, held.positions[0], held.positions[-1], seed)
            outcome.seconds = time.perf_counter() - started
            measure(outcome, path, held)
        except Exception as exc:  # noqa: BLE001
            outcome.error = one_line(exc)
        outcomes.append(outcome)
    return outcomes, info


# ------------------------------------------------------------------------------------------ tables

def _stats(values: list[float]) -> tuple[float, float, float]:
    values = [v for v in values if np.isfinite(v)]
    if not values:
        return float("nan"), float("nan"), float("nan")
    return statistics.median(values), statistics.fmean(values), max(values)


def summarise(outcomes: list[Outcome]) -> dict[str, dict[str, Any]]:
    summary = {}
    for method in METHODS:
        mine = [o for o in outcomes if o.method == method]
        summary[method] = {
            "folds": len(mine),
            "failed_folds": sum(o.failed for o in mine),
            "failed_shapes": sorted({o.shape for o in mine if o.failed}),
            "off_shape_folds": sum(o.off_shape for o in mine),
            "bad_shapes": sorted({o.shape for o in mine if o.bad}),
            "frechet": _stats([o.frechet for o in mine]),
            "dtw": _stats([o.dtw for o in mine]),
            "endpoint": _stats([o.endpoint for o in mine]),
            "seconds": statistics.median([o.seconds for o in mine if np.isfinite(o.seconds)]
                                         or [float("nan")]),
        }
    return summary


def method_table(summary: dict[str, dict[str, Any]], n_shapes: int) -> list[str]:
    out = ["| method | failed folds (no path) | off-shape folds | shapes failed or off-shape | "
           "Frechet mm median / mean / max | DTW mm median / mean / max | end-point mm median / mean / max | "
           "s per fold (median) |",
           "|---|---|---|---|---|---|---|---|"]
    for method, s in summary.items():
        cells = [" / ".join(f"{v:.2f}" for v in s[key]) for key in ("frechet", "dtw", "endpoint")]
        out.append(f"| {method} | {s['failed_folds']}/{s['folds']} | {s['off_shape_folds']}/{s['folds']} | "
                   f"{len(s['bad_shapes'])}/{n_shapes} | {' | '.join(cells)} | {s['seconds']:.3f} |")
    return out


def shape_table(outcomes: list[Outcome], shapes: list[str], infos: dict[str, list[dict]],
                spreads: dict[str, float], part_of: dict[str, str]) -> list[str]:
    out = ["| shape | part | spread mm | RIPs kept (fold 0) | " + " | ".join(METHODS) + " |",
           "|---|---|---|---|" + "---|" * len(METHODS)]
    for shape in shapes:
        cells = []
        for method in METHODS:
            mine = [o for o in outcomes if o.shape == shape and o.method == method]
            good = [o.frechet for o in mine if not o.failed]
            failed, off = sum(o.failed for o in mine), sum(o.off_shape for o in mine)
            cell = f"{statistics.median(good):.2f}" if good else "-"
            notes = [f"{failed} failed"] * bool(failed) + [f"{off} off"] * bool(off)
            cells.append(cell + (f" ({', '.join(notes)})" if notes else ""))
        first = infos[shape][0]
        rips = ", ".join(first["rips"]) if first["rips"] is not None else "characterise failed"
        out.append(f"| {shape} | {part_of[shape]} | {spreads[shape]:.1f} | {rips} | " + " | ".join(cells) + " |")
    return out


def failure_lines(outcomes: list[Outcome], infos: dict[str, list[dict]]) -> list[str]:
    """Distinct failure and warning messages per method, with the shapes and folds they hit."""
    seen: dict[tuple[str, str], list[str]] = {}
    for o in outcomes:
        for message in ([o.error] if o.failed else []) + [f"warning: {w}" for w in o.warnings]:
            seen.setdefault((o.method, message), []).append(f"{o.shape}/{o.fold}")
    if not seen:
        return ["No failures and no warnings."]
    out = ["| method | message | shape/fold |", "|---|---|---|"]
    for (method, message), where in sorted(seen.items()):
        listing = ", ".join(where[:8]) + (f" and {len(where) - 8} more" if len(where) > 8 else "")
        out.append(f"| {method} | {message.replace('|', '/')} | {listing} |")
    return out


def grid_plot(shapes: list[str], data: dict[str, list[lasa.LasaDemo]], outcomes: list[Outcome],
              path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = 6
    rows = int(np.ceil(len(shapes) / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(2.4 * cols, 2.4 * rows), squeeze=False)
    for ax in axes.ravel()[len(shapes):]:
        ax.axis("off")
    for ax, shape in zip(axes.ravel(), shapes, strict=False):
        for demo in data[shape]:
            ax.plot(demo.positions[:, 0], demo.positions[:, 1], color="0.7", lw=1.0)
        for method, style in (("DMP", dict(color="tab:green", lw=0.7, ls="--")),
                              ("GMR", dict(color="tab:blue", lw=0.7, ls=":")),
                              ("ripcli robust", dict(color="tab:red", lw=0.9))):
            for o in outcomes:
                if o.shape == shape and o.method == method and o.path is not None:
                    ax.plot(o.path[:, 0], o.path[:, 1], **style)
        ax.plot(0.0, 0.0, "k.", ms=4)
        ax.set_title(shape, fontsize=8)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle("LASA leave-one-out: demonstrations (grey), ripcli robust (red), DMP (green --), "
                 "GMR (blue :)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ----------------------------------------------------------------------------------------- the run

def run(quick: bool = False) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):  # BLAS/OpenMP threads oversubscribe 2 shared cores (sklearn EM: 7x)
        return _run(quick)


def _median_or_inf(values: list[float]) -> float:
    """The median with a failed fold (NaN) counted as infinitely far: a configuration that fails loses."""
    return statistics.median([v if np.isfinite(v) else np.inf for v in values]) if values else np.inf


def tune_peers(outcomes: list[Outcome]) -> tuple[dict[str, str], dict[str, float]]:
    """Per peer family, the candidate with the least median Frechet over these (development) outcomes."""
    medians = {name: _median_or_inf([o.frechet for o in outcomes if o.method == name]) for name in candidates()}
    chosen = {family: min((n for n in medians if n.startswith(family + " ")), key=medians.__getitem__)
              for family in ("DMP", "GMR")}
    return chosen, medians


def as_rows(outcomes: list[Outcome], rows: dict[str, str]) -> list[Outcome]:
    """ripcli's outcomes as they are; the peers' candidate outcomes renamed to their rows (a candidate
    may stand for two rows: the default and the tuned one)."""
    out = [o for o in outcomes if o.method in RIPCLI]
    for row, name in rows.items():
        out += [replace(o, method=row) for o in outcomes if o.method == name]
    return out


def _run(quick: bool) -> dict[str, Any]:
    started = time.perf_counter()
    folder = lasa.data_folder()
    names = lasa.shape_names(folder)
    shapes = splits.quick_lasa_shapes(QUICK_PER_PART) if quick else splits.lasa_shapes(splits.ALL, names)
    folds = QUICK_FOLDS if quick else tuple(range(7))
    data = {shape: lasa.load_shape(shape, folder) for shape in shapes}
    spreads = {shape: shape_spread(data[shape]) for shape in shapes}
    part_of = {shape: splits.lasa_part(shape) for shape in shapes}
    infos: dict[str, list[dict]] = {}

    def run_shapes(chosen: list[str], peers: dict[str, Callable[..., np.ndarray]]) -> list[Outcome]:
        found = []
        for shape in chosen:
            for fold in folds:
                fold_outcomes, info = run_fold(data[shape], fold, 1000 * names.index(shape) + fold, peers)
                for o in fold_outcomes:
                    o.off_shape = not o.failed and o.frechet > spreads[shape]
                found += fold_outcomes
                infos.setdefault(shape, []).append(info)
        return found

    # development first, every candidate; then the held-out shapes with the defaults and the tuned choice
    development = run_shapes([s for s in shapes if part_of[s] == splits.DEVELOPMENT], candidates())
    chosen, candidate_medians = tune_peers(development)
    rows = {"DMP": DEFAULT_CANDIDATE["DMP"], "GMR": DEFAULT_CANDIDATE["GMR"],
            "DMP tuned": chosen["DMP"], "GMR tuned": chosen["GMR"]}
    needed = {name: candidates()[name] for name in dict.fromkeys(rows.values())}
    held_out = run_shapes([s for s in shapes if part_of[s] == splits.HELD_OUT], needed)
    outcomes = as_rows(development, rows) + as_rows(held_out, rows)
    parts = (splits.HELD_OUT, splits.DEVELOPMENT, splits.ALL)
    in_part = {part: [o for o in outcomes if part == splits.ALL or part_of[o.shape] == part] for part in parts}
    summaries = {part: summarise(found) for part, found in in_part.items()}
    n_shapes = {part: len({o.shape for o in found}) for part, found in in_part.items()}
    best_peer = min(PEERS, key=lambda m: summaries[splits.DEVELOPMENT][m]["frechet"][0])
    held = summaries[splits.HELD_OUT]
    robust, literal = held["ripcli robust"], held["ripcli literal"]
    ratio = robust["frechet"][0] / held[best_peer]["frechet"][0]
    ratios = {part: summaries[part]["ripcli robust"]["frechet"][0] / summaries[part][best_peer]["frechet"][0]
              for part in parts}
    summary = summaries[splits.ALL]
    characterise_errors = sum(bool(i["error"]) for infos_ in infos.values() for i in infos_)
    image = Path(__file__).resolve().parent / "out" / "img" / "lasa-grid-quick.png" if quick else IMG / "lasa-grid.png"
    grid_plot(shapes, data, outcomes, image)
    n = len(shapes)
    fewer = len(robust["bad_shapes"]) < len(literal["bad_shapes"])
    md = [f"{n} shapes x {len(folds)} leave-one-out folds ({len(shapes) * len(folds)} folds), split into "
          f"{n_shapes[splits.DEVELOPMENT]} development and {n_shapes[splits.HELD_OUT]} held-out shapes "
          "(bench/splits.py); every path and the held-out demonstration resampled to "
          f"{N_POINTS} points by arc length; metrics in mm over the folds that gave a path. The peers are tuned "
          "on the development shapes (least median Frechet): DMP's weights per dimension from "
          f"{', '.join(map(str, DMP_WEIGHTS))} -> **{chosen['DMP']}**, GMR's components from "
          f"{', '.join(map(str, GMR_SIZES))} -> **{chosen['GMR']}**; the best peer row on the development shapes: "
          f"**{best_peer}**. The verdict is on the held-out shapes: ripcli robust / {best_peer} median Frechet = "
          f"**{ratio:.2f}** (development {ratios[splits.DEVELOPMENT]:.2f}, all {ratios[splits.ALL]:.2f}). Every "
          "ripcli default was chosen before the split on all 30 shapes (docs/design.md, \"Development and "
          "held-out data\"), so the held-out half is held out from the peers' tuning, not from ripcli's history. "
          f"ripcli's characterise failed on {characterise_errors} fold(s).", "",
          "Peer candidates, median Frechet mm over the development folds (a failed fold counts as infinite):", "",
          "| candidate | " + " | ".join(candidate_medians) + " |", "|---|" + "---|" * len(candidate_medians),
          "| median Frechet mm | " + " | ".join(f"{v:.2f}" for v in candidate_medians.values()) + " |", ""]
    for part in parts:
        md += [f"**{part} shapes** ({n_shapes[part]}):", "", *method_table(summaries[part], n_shapes[part]), ""]
    md += ["Per shape: its part, the demonstrations' spread (largest Frechet distance between two of them), "
           "the RIPs ripcli kept on fold 0, and each method's median Frechet distance (mm) over the folds "
           "(\"off\": folds above the spread):", "",
           *shape_table(outcomes, shapes, infos, spreads, part_of), "",
           "Failures and warnings:", "", *failure_lines(outcomes, infos), "",
           f"![LASA grid](img/{image.name})", ""]
    return {
        "title": "LASA handwriting: reproduction (leave-one-out)",
        "goal": ("on the held-out shapes, ripcli robust's median Frechet below the best peer's (DMP, GMR, each "
                 "also tuned on the development shapes; the best row chosen there), and the robust variant "
                 "failing on fewer held-out shapes than the literal one (failing: a fold with no path or an "
                 f"off-shape path; {len(robust['bad_shapes'])} against {len(literal['bad_shapes'])})"),
        "met": None if quick else bool(ratio < 1.0 and fewer),  # a 12-fold subset measures no goal
        "markdown": "\n".join(md),
        "folds": len(shapes) * len(folds),
        "frechet_ratio_robust_to_best_peer": ratio,
        "frechet_ratio_robust_to_best_peer_development": ratios[splits.DEVELOPMENT],
        "frechet_ratio_robust_to_best_peer_all": ratios[splits.ALL],
        "best_peer": best_peer,
        "dmp_tuned": chosen["DMP"],
        "gmr_tuned": chosen["GMR"],
        "robust_median_frechet_mm_held_out": robust["frechet"][0],
        "robust_median_frechet_mm": summary["ripcli robust"]["frechet"][0],
        "literal_median_frechet_mm": summary["ripcli literal"]["frechet"][0],
        "robust_failed_shapes": len(summary["ripcli robust"]["failed_shapes"]),
        "literal_failed_shapes": len(summary["ripcli literal"]["failed_shapes"]),
        "robust_failed_or_off_shapes_held_out": len(robust["bad_shapes"]),
        "literal_failed_or_off_shapes_held_out": len(literal["bad_shapes"]),
        "robust_failed_or_off_shapes": len(summary["ripcli robust"]["bad_shapes"]),
        "literal_failed_or_off_shapes": len(summary["ripcli literal"]["bad_shapes"]),
        "characterise_errors": characterise_errors,
        "seconds": time.perf_counter() - started,
    }


def main() -> None:
    lasa.bench_main(run, __doc__.splitlines()[0], "6 shapes x 2 folds")


if __name__ == "__main__":
    main()
