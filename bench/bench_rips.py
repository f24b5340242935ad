"""Benchmark of the RIP search (section 2.1.1): brute force vs fast, and how the fast search scales.

    python -m bench.bench_rips [--quick] [--plot rips.png] [--json rips.json]

``run(quick)`` returns a dict: brute-force comparisons (equal results, both times), fast-search times
over N demonstrations and I samples, the ratio time(N=12) / time(N=3) at I = 2000, and the total time of
``extract_rips`` + ``cull_rips`` on 10 demonstrations x 3 fiducials (6 templates): a random scene of
2000 samples, and ripcli.simulate.scenarios' line drawing at ~2000 and ~6000 samples per demonstration.
Times are CPU seconds, the median of repeats (min and max kept; the machine is shared); brute
force runs once. The goals' figures follow bench.noise: the scaling ratio is taken repeat by repeat
over >= 5 interleaved repeats of N=3 and N=12, and a min-max range that straddles a bar is "within
noise". ``run`` also writes the log-log plot of time against N and I to
docs/img/rip-search.png (quick: bench/out/img/rip-search-quick.png, never docs/).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from bench import noise
from ripcli.characterise import culling, rip_search
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.simulate import scenarios

SEED = 20261212
IMG = Path(__file__).resolve().parents[1] / "docs" / "img"
QUICK_IMG = Path(__file__).resolve().parents[1] / "bench" / "out" / "img"
TAU = (2e-3) ** 2  # m^2: a 2 mm spread tolerance on ~0.1 m trajectories


def smooth_walk(rng: np.random.Generator, n: int, scale: float = 0.1) -> np.ndarray:
    walk = np.cumsum(rng.normal(size=(n + 8, 3)), axis=0)
    kernel = np.ones(9) / 9
    walk = np.column_stack([np.convolve(walk[:, i], kernel, mode="valid") for i in range(3)])[:n]
    return (walk - walk.mean(axis=0)) / np.ptp(walk) * scale


def planted(rng: np.random.Generator, n_demos: int, n_samples: int,
            n_milestones: int = 3) -> list[np.ndarray]:
    """Random smooth features with milestones dwelt at (2 % of the samples each) at similar phases."""
    points = rng.uniform(-0.05, 0.05, size=(n_milestones, 3))
    dwell = max(2, n_samples // 50)
    out = []
    for _ in range(n_demos):
        x = smooth_walk(rng, n_samples)
        phases = (np.arange(n_milestones) + 1) / (n_milestones + 1) + rng.uniform(-0.08, 0.08, n_milestones)
        for phase, point in zip(phases, points, strict=True):
            start = int(phase * (n_samples - dwell))
            x[start:start + dwell] = point + rng.normal(scale=2e-4, size=(dwell, 3))
        out.append(x)
    return out


def shared_path(rng: np.random.Generator, n_demos: int, n_samples: int) -> list[np.ndarray]:
    """The worst case for the search: one path followed by all demonstrations within ~1 mm, so every
    anchor sample is a candidate and every demonstration is queried for all of them."""
    path = smooth_walk(rng, n_samples)
    return [path + rng.normal(scale=5e-4, size=3) + rng.normal(scale=2e-4, size=path.shape)
            for _ in range(n_demos)]


def scene_demos(rng: np.random.Generator, n_demos: int, n_samples: int) -> list[Demonstration]:
    """Demonstrations at 1 kHz with 3 fiducials at random places; a dwell at an offset from each."""
    demos = []
    offsets = rng.uniform(-0.02, 0.02, size=(3, 3))
    for _ in range(n_demos):
        fiducials = rng.uniform(-0.15, 0.15, size=(3, 3))
        x = smooth_walk(rng, n_samples, scale=0.3)
        dwell = n_samples // 40
        for j, phase in enumerate([0.25, 0.5, 0.75]):
            start = int((phase + rng.uniform(-0.05, 0.05)) * (n_samples - dwell))
            x[start:start + dwell] = fiducials[j] + offsets[j] + rng.normal(scale=2e-4, size=(dwell, 3))
        names = ["cup", "paper", "start"]
        demos.append(Demonstration(times=np.arange(n_samples) / 1000.0, positions=x,
                                   fiducials={n: FiducialTrack.fixed(f) for n, f in zip(names, fiducials,
                                                                                        strict=True)}))
    return demos


def timed(function: Callable[[], Any], repeats: int) -> tuple[dict[str, float], Any]:
    """Median, min and max CPU seconds over ``repeats`` calls, and the last call's result."""
    spreads, last = noise.interleaved({"f": function}, repeats)
    return spreads["f"].as_dict(), last["f"]


def same(a: list[rip_search.RipTuple], b: list[rip_search.RipTuple]) -> bool:
    return len(a) == len(b) and all(
        np.array_equal(x.sample_indices, y.sample_indices) and x.variance == y.variance
        and np.array_equal(x.mean, y.mean) and np.array_equal(x.span, y.span)
        for x, y in zip(a, b, strict=True))


def run(quick: bool = False) -> dict[str, Any]:
    rng = np.random.default_rng(SEED)
    repeats = 3 if quick else 5
    ratio_repeats = 3 if quick else noise.MIN_REPEATS
    brute_cases = [(2, 100), (2, 400), (3, 30), (3, 60)] if quick else \
        [(2, 100), (2, 400), (2, 1000), (3, 30), (3, 60), (3, 100), (3, 125)]
    brute = []
    for n_demos, n_samples in brute_cases:
        features = planted(rng, n_demos, n_samples)
        t_brute, expected = timed(lambda f=features: rip_search.search_brute_force(f, TAU), 1)
        t_fast, found = timed(lambda f=features: rip_search.search_rips(f, TAU), repeats)
        brute.append({"n_demos": n_demos, "n_samples": n_samples, "tuples": n_samples ** n_demos,
                      "brute_s": t_brute["median"], "fast_s": t_fast["median"], "equal": same(found, expected),
                      "n_rips": len(found)})

    demo_counts = [2, 3, 6, 12] if quick else [2, 3, 4, 6, 8, 10, 12]
    sample_counts = [250, 2000] if quick else [250, 500, 1000, 2000]
    fast = []
    for data, make in (("planted", planted), ("shared path", shared_path)):
        for n_samples in sample_counts:
            for n_demos in demo_counts:
                features = make(rng, n_demos, n_samples)
                seconds, found = timed(lambda f=features: rip_search.search_rips(f, TAU), repeats)
                fast.append({"data": data, "n_demos": n_demos, "n_samples": n_samples, "fast_s": seconds["median"],
                             "fast_min_s": seconds["min"], "fast_max_s": seconds["max"], "n_rips": len(found)})
    ratios, ratio_spreads = {}, {}
    for data, make in (("planted", planted), ("shared path", shared_path)):
        three, twelve = make(rng, 3, 2000), make(rng, 12, 2000)
        spreads, _ = noise.interleaved({3: lambda f=three: rip_search.search_rips(f, TAU),
                                        12: lambda f=twelve: rip_search.search_rips(f, TAU)}, ratio_repeats)
        ratio_spreads[data] = noise.paired_ratio(spreads[12], spreads[3])
        ratios[data] = ratio_spreads[data].median

    extract, extract_spreads = {}, {}
    for name, demos in (("random scene, 2000 samples", scene_demos(rng, 10, 2000)),
                        ("line drawing, ~2000 samples (333 Hz)",
                         [scenarios.synthesise(rng=rng, rate=1000.0 / 3) for _ in range(10)]),
                        ("line drawing, ~6000 samples (1 kHz, decimated)",
                         [scenarios.synthesise(rng=rng) for _ in range(10)])):
        spreads, last = noise.interleaved({"f": lambda d=demos: culling.cull_rips(rip_search.extract_rips(d))},
                                          repeats)
        culled, seconds = last["f"], spreads["f"]
        extract_spreads[name] = seconds
        extract[name] = {"seconds": seconds.median, "min_s": seconds.min, "max_s": seconds.max,
                         "samples": int(np.mean([d.n_samples for d in demos])),
                         "candidates": len(culled.verdicts), "kept": [r.label for r in culled.kept]}
    slowest_extract = max(e["seconds"] for e in extract.values())
    met = noise.both(all(r["equal"] for r in brute),
                     *(noise.at_most(spread, 6.0) for spread in ratio_spreads.values()),
                     *(noise.at_most(spread, 2.0) for spread in extract_spreads.values()))
    ratio_text = "; ".join(f"{data} {spread.text()}" for data, spread in ratio_spreads.items())
    image = QUICK_IMG / "rip-search-quick.png" if quick else IMG / "rip-search.png"  # quick never writes docs/
    plot(fast, image)
    return {
        "title": "RIP search (section 2.1.1): brute force vs fast, scaling in N and I",
        "goal": "fast == brute force wherever brute force runs; time(N=12)/time(N=3) <= 6 at I = 2000 (CPU "
                f"time, repeat by repeat, median [min, max]: {ratio_text}); extract + cull of 10 demonstrations "
                f"x 3 fiducials (6 templates) under 2 s (slowest median {slowest_extract:.2f} s)",
        "met": met,
        "markdown": _markdown(brute, fast, extract) + f"\n\n![RIP search time against N and I](img/{image.name})",
        "ratio_12_over_3_planted": ratios["planted"],
        "ratio_12_over_3_shared_path": ratios["shared path"],
        "slowest_extract_s": slowest_extract,
        "brute_vs_fast": brute,
        "fast": fast,
        "ratio_12_over_3_at_2000": ratios,
        "ratio_12_over_3_spread": {data: spread.as_dict() for data, spread in ratio_spreads.items()},
        "extract_10_demos_3_fiducials": extract,  # 6 templates: 3 displacements, 3 pairs
    }


def _markdown(brute: list[dict], fast: list[dict], extract: dict[str, dict]) -> str:
    lines = ["| N | I | tuples | brute force (s) | fast (ms) | equal | RIPs |",
             "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['n_demos']} | {r['n_samples']} | {r['tuples']:.2e} | {r['brute_s']:.3f} | "
              f"{r['fast_s'] * 1000:.1f} | {r['equal']} | {r['n_rips']} |" for r in brute]
    sizes = sorted({r["n_samples"] for r in fast})
    lines += ["", "search_rips time (ms, median) by N (rows) and I (columns); `shared path`: every demonstration "
              "on one path (the worst case: every anchor sample is a candidate)", "",
              "| data | N | " + " | ".join(f"I={i}" for i in sizes) + " |",
              "|---|---|" + "---|" * len(sizes)]
    for data in ("planted", "shared path"):
        for n in sorted({r["n_demos"] for r in fast}):
            cells = {r["n_samples"]: r["fast_s"] for r in fast if r["data"] == data and r["n_demos"] == n}
            lines.append(f"| {data} | {n} | " + " | ".join(f"{cells[i] * 1000:.1f}" for i in sizes) + " |")
    lines += ["", "| extract_rips + cull_rips, 10 demonstrations | samples | s, median [min, max] | candidates | "
              "kept |", "|---|---|---|---|---|"]
    lines += [f"| {name} | {e['samples']} | {e['seconds']:.3f} [{e['min_s']:.3f}, {e['max_s']:.3f}] | "
              f"{e['candidates']} | {', '.join(e['kept'])} |" for name, e in extract.items()]
    return "\n".join(lines)


def plot(rows: list[dict[str, Any]], path: Path) -> None:
    """Log-log: search time against N (one line per I) and against I (one line per N).

    Colour: the size held fixed; solid circles: planted milestones; dashed squares: shared path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import FixedLocator, NullLocator, ScalarFormatter

    demo_counts = sorted({r["n_demos"] for r in rows})
    sample_counts = sorted({r["n_samples"] for r in rows})
    shown_n = [n for n in demo_counts if n in (2, 3, 6, 12)] or demo_counts
    colours = plt.get_cmap("viridis")
    fig, (by_n, by_i) = plt.subplots(1, 2, figsize=(11, 4.5), constrained_layout=True)
    for data, style in (("planted", "o-"), ("shared path", "s--")):
        for j, n_samples in enumerate(sample_counts):
            sel = [r for r in rows if r["n_samples"] == n_samples and r["data"] == data]
            by_n.loglog([r["n_demos"] for r in sel], [r["fast_s"] for r in sel], style,
                        color=colours(j / max(len(sample_counts) - 1, 1) * 0.9), label=f"{data}, I = {n_samples}")
        for j, n_demos in enumerate(shown_n):
            sel = [r for r in rows if r["n_demos"] == n_demos and r["data"] == data]
            by_i.loglog([r["n_samples"] for r in sel], [r["fast_s"] for r in sel], style,
                        color=colours(j / max(len(shown_n) - 1, 1) * 0.9), label=f"{data}, N = {n_demos}")
    first = min(r["fast_s"] for r in rows)
    for axis, xlabel, points in ((by_n, "demonstrations N", demo_counts),
                                 (by_i, "samples per demonstration I", sample_counts)):
        reference = np.array(points, dtype=float)
        axis.loglog(reference, first * reference / reference[0], "k:", label="slope 1 (linear)")
        axis.xaxis.set_major_locator(FixedLocator(points))
        axis.xaxis.set_minor_locator(NullLocator())
        axis.xaxis.set_major_formatter(ScalarFormatter())
        axis.set_xlabel(xlabel)
        axis.set_ylabel("search_rips time (s)")
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=7, ncol=2)
    fig.suptitle("Fast RIP search: median time against N and I (log-log)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer sizes and repeats")
    parser.add_argument("--plot", type=Path, help="write the log-log plot here (PNG)")
    parser.add_argument("--json", type=Path, help="write the results here (JSON)")
    args = parser.parse_args()
    result = run(quick=args.quick)
    print("brute force vs fast (equal results?)")
    for r in result["brute_vs_fast"]:
        print(f"  N={r['n_demos']:2d} I={r['n_samples']:5d} tuples={r['tuples']:.2e} "
              f"brute={r['brute_s']:.3f}s fast={r['fast_s'] * 1000:.1f}ms equal={r['equal']} "
              f"rips={r['n_rips']}")
    print("fast search")
    for r in result["fast"]:
        print(f"  {r['data']:11s} N={r['n_demos']:2d} I={r['n_samples']:5d} {r['fast_s'] * 1000:8.1f} ms"
              f"  rips={r['n_rips']}")
    for data, ratio in result["ratio_12_over_3_at_2000"].items():
        print(f"time(N=12) / time(N=3) at I=2000, {data}: {ratio:.2f}")
    for name, e in result["extract_10_demos_3_fiducials"].items():
        print(f"extract_rips + cull_rips, 10 demos x 3 fiducials, {name}: {e['seconds']:.3f} s "
              f"({e['candidates']} candidates, kept {', '.join(e['kept'])})")
    if args.plot:
        plot(result["fast"], args.plot)
        print(f"wrote {args.plot}")
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
