"""Benchmark: the model's size and held-out likelihood against the number of demonstrations.

    python -m bench.bench_size [--quick]

One behaviour (ripcli.simulate.scenarios' line drawing, logged at 100 Hz), N = 3, 4, 6, 9, 12
demonstrations of it (quick: 3, 6, 12), several demonstration sets (seeds; quick: one): each model's
``n_doubles`` and its held-out likelihood, the mean over 8 further demonstrations of the same set
(never used to fit) of ``score_demonstration``'s segment term (nats per sample, time-weighted; the
same scoring for every setting). Settings: the default (``selection="loo"``), the one-standard-error
size rule (``selection="loo-1se"``), the priced rules (``"loo-lean"``, ``"loo-flat"``: every double
must buy 0.25 / 2 nats of held-out likelihood per demonstration, structures by majority vote), and
the default capped at 1.3 x the 3-demonstration model's doubles (``max_doubles``): what a size that
does not grow costs. A second behaviour, detour-2 (two routes), for the default and loo-lean; and
where the doubles go (components, full covariances, routed segments, RIPs). The goal (issue 27, 4): from 3 to 12
demonstrations the default grows by at most 1.3x with held-out likelihood no worse. Writes the plot to
docs/img/size.png (quick: bench/out/img/size-quick.png, never docs/).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from ripcli import gmm
from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.entry import characterise
from ripcli.recognise.fast import score_demonstration
from ripcli.simulate import scenarios

SEEDS = (4, 5, 6)  # demonstration sets; 1-3 were the development seeds of the size rules (docs/design.md)
HELD_OUT = 8
GROWTH_GOAL = 1.3
IMG = Path(__file__).resolve().parents[1] / "docs" / "img"
QUICK_IMG = Path(__file__).resolve().parents[1] / "bench" / "out" / "img"
SETTINGS = ("default", "loo-1se", "loo-lean", "loo-flat", "capped 1.3x")
SELECTION = {"default": "loo", "loo-1se": "loo-1se", "loo-lean": "loo-lean", "loo-flat": "loo-flat",
             "capped 1.3x": "loo"}
# a second behaviour, where the doubles also go into routes (issue 27 goal 1): the default and loo-lean only
DETOUR = ("detour-2", "balanced")
DETOUR_SETTINGS = ("default", "loo-lean")


def demonstrations(seed: int, n: int, scenario: str = "line-drawing") -> list:
    if scenario == "line-drawing":
        rng = np.random.default_rng(seed)
        return [scenarios.synthesise("line-drawing", rng=rng, rate=100.0) for _ in range(n)]
    from ripcli.api.record import synthesise_set

    return list(synthesise_set(DETOUR[0], n=n, seed=seed, variant=DETOUR[1], rate=100.0))


def fitted(train: list, setting: str, cap: int | None, seed: int):
    config = CharacteriseConfig(calibrate=False, selection=SELECTION[setting],
                                max_doubles=cap if setting == "capped 1.3x" else None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return characterise(train, config, rng=np.random.default_rng(1000 + seed)).model


def breakdown(model) -> dict[str, Any]:
    """Where a model's doubles are: RIPs, routed segments, components and how many covariances are full."""
    blocks = [b for segment in model.segments for b in gmm.mixture_blocks(segment.mixture)]
    routed = [d for segment, d in zip(model.segments, model.segment_doubles, strict=True) if segment.routes is not None]
    return {"rip_doubles": model.rip_doubles, "components": sum(s.mixture.n_components for s in model.segments),
            "full_share": float(np.mean([len(b) == 1 for b in blocks])), "routed_doubles": int(sum(routed))}


def rows_for(scenario: str, settings: tuple[str, ...], counts: tuple[int, ...], seeds: tuple[int, ...]) -> list[dict]:
    rows = []
    for seed in seeds:
        demos = demonstrations(seed, max(counts) + HELD_OUT, scenario)
        train, test = demos[:max(counts)], demos[max(counts):]
        cap = None
        for setting in settings:
            for n in counts:
                model = fitted(train[:n], setting, cap, seed)
                if setting == "default" and n == min(counts):
                    cap = int(GROWTH_GOAL * model.n_doubles)
                held_out = float(np.mean([score_demonstration(model, d).sample_log_likelihood for d in test]))
                rows.append({"scenario": scenario, "setting": setting, "seed": seed, "n": n,
                             "doubles": model.n_doubles,
                             "segment_components": [s.mixture.n_components for s in model.segments],
                             "held_out": held_out, **breakdown(model)})
    return rows


def table(rows: list[dict], settings: tuple[str, ...], counts: tuple[int, ...]) -> tuple[list[str], dict, dict, dict]:
    def mean(setting: str, n: int, key: str) -> float:
        return float(np.mean([r[key] for r in rows if r["setting"] == setting and r["n"] == n]))

    lo, hi = min(counts), max(counts)
    growth = {s: mean(s, hi, "doubles") / mean(s, lo, "doubles") for s in settings}
    loss = {s: min(mean(s, n, "held_out") - mean("default", n, "held_out") for n in counts) for s in settings}
    rise = {s: mean(s, hi, "held_out") - mean(s, lo, "held_out") for s in settings}
    lines = ["| setting | " + " | ".join(f"N={n}: doubles, held-out nats/sample" for n in counts)
             + f" | growth {lo} -> {hi} | worst held-out change vs default | held-out N={hi} - N={lo} |",
             "|---" * (len(counts) + 4) + "|"]
    for s in settings:
        cells = [f"{mean(s, n, 'doubles'):.0f}, {mean(s, n, 'held_out'):.2f}" for n in counts]
        lines.append(f"| {s} | " + " | ".join(cells) + f" | {growth[s]:.2f}x | {loss[s]:+.2f} | {rise[s]:+.2f} |")
    lines += ["", "Where the doubles go (means over the sets): components in all segments, share of full "
              "covariances, doubles in routed segments, in RIPs.", "",
              "| setting | " + " | ".join(f"N={n}" for n in counts) + " |", "|---" * (len(counts) + 1) + "|"]
    for s in settings:
        if s in ("default", "loo-lean"):
            lines.append(f"| {s} | " + " | ".join(
                f"K {mean(s, n, 'components'):.1f}, full {mean(s, n, 'full_share'):.2f}, "
                f"routed {mean(s, n, 'routed_doubles'):.0f}, RIPs {mean(s, n, 'rip_doubles'):.0f}"
                for n in counts) + " |")
    return lines, growth, loss, rise


def run(quick: bool = False) -> dict[str, Any]:
    counts = (3, 6, 12) if quick else (3, 4, 6, 9, 12)
    seeds = SEEDS[:1] if quick else SEEDS
    rows = rows_for("line-drawing", SETTINGS, counts, seeds)
    lines, growth, loss, rise = table(rows, SETTINGS, counts)
    lo, hi = min(counts), max(counts)
    meets = {s: growth[s] <= GROWTH_GOAL and loss[s] >= 0.0 for s in SETTINGS}
    lines += ["", f"Line drawing. Means over demonstration sets (seeds {', '.join(map(str, seeds))}), held-out: "
              f"{HELD_OUT} further demonstrations per set. Per seed: "
              + "; ".join(f"{r['setting']} s{r['seed']} N={r['n']}: {r['doubles']} ({r['held_out']:.2f})"
                          for r in rows if r["n"] in (lo, hi)),
              "", "Settings meeting both (growth <= 1.3x and held-out no worse than the default at every N): "
              + (", ".join(s for s in SETTINGS if meets[s]) or "none"),
              "", "Settings whose held-out likelihood is no worse than the default's at every N: "
              + ", ".join(s for s in SETTINGS if loss[s] >= 0.0)]
    detour_rows = rows_for(DETOUR[0], DETOUR_SETTINGS, counts, seeds)
    detour_lines, detour_growth, detour_loss, _ = table(detour_rows, DETOUR_SETTINGS, counts)
    lines += ["", f"**{DETOUR[0]} {DETOUR[1]}** (two routes round a post; a route needs two demonstrations, so "
              "at 3 the model has one): the same columns.", "", *detour_lines]
    image = QUICK_IMG / "size-quick.png" if quick else IMG / "size.png"  # quick never writes docs/
    plot(rows, counts, image)
    return {"title": "Model size against the number of demonstrations",
            "goal": f"the default model grows <= {GROWTH_GOAL}x from {lo} to {hi} line-drawing demonstrations "
                    "with held-out likelihood no worse",
            "met": bool(growth["default"] <= GROWTH_GOAL),
            "default_growth": round(growth["default"], 3), "one_se_growth": round(growth["loo-1se"], 3),
            "one_se_worst_held_out_change": round(loss["loo-1se"], 3),
            "lean_growth": round(growth["loo-lean"], 3), "lean_worst_held_out_change": round(loss["loo-lean"], 3),
            "flat_growth": round(growth["loo-flat"], 3), "flat_worst_held_out_change": round(loss["loo-flat"], 3),
            "capped_worst_held_out_change": round(loss["capped 1.3x"], 3),
            "detour_default_growth": round(detour_growth["default"], 3),
            "detour_lean_growth": round(detour_growth["loo-lean"], 3),
            "detour_lean_worst_held_out_change": round(detour_loss["loo-lean"], 3),
            "plot": str(image.relative_to(IMG.parents[1])),
            "markdown": "\n".join(lines), "rows": rows + detour_rows}


def plot(rows: list[dict], counts: tuple[int, ...], image: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(9, 3.6))
    for setting in SETTINGS:
        doubles = [np.mean([r["doubles"] for r in rows if r["setting"] == setting and r["n"] == n]) for n in counts]
        held = [np.mean([r["held_out"] for r in rows if r["setting"] == setting and r["n"] == n]) for n in counts]
        left.plot(counts, doubles, marker="o", label=setting)
        right.plot(counts, held, marker="o", label=setting)
    left.plot(counts, [GROWTH_GOAL * left.lines[0].get_ydata()[0]] * len(counts), "k:", label="1.3x at N=3")
    left.set(xlabel="demonstrations", ylabel="doubles", title="model size")
    right.set(xlabel="demonstrations", ylabel="nats per sample", title="held-out likelihood")
    left.legend(fontsize=8)
    fig.tight_layout()
    image.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(image, dpi=110)
    plt.close(fig)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    result = run(args.quick)
    print(result["markdown"])
    print(json.dumps({k: v for k, v in result.items() if k not in ("markdown", "rows")}, indent=2))


if __name__ == "__main__":
    main()
