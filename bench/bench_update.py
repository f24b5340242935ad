"""Benchmark: ``characterise --update`` against the full refit (issue 32).

For each task, a model is built from 3 demonstrations with ``--updatable`` and updated twice with
one more each (3 + 1 + 1, ripcli.characterise.update), and the full refit is characterised from
the same 5 at once (seed 0 both). Reported per task:

* held-out likelihood: the mean per-sample log-likelihood (recognition's score) of demonstrations
  neither model saw, under each; goal: the update within 0.2 nats/sample of the full refit;
  also for the update without the split/merge moves on the statistics (``restructure_moves=False``);
* reproduction: ``ripcli diff`` of the full refit against the update (8 generated scenes): the
  median Frechet distance of their reproductions (mm) and the verdict at the default tolerances;
* recognition: the share of held-out correct demonstrations each model accepts (its own calibrated
  threshold) and, for the line drawing, the share of skip-dip demonstrations it rejects.

Tasks: the line drawing (synthesised, 100 Hz; demonstration sets from seeds 21-24, 3 held out each,
3 skip-dip) and LASA handwriting shapes (every third shape by name; demonstrations 0-4 for the
models, 5-6 held out). Quick: 2 line-drawing sets, 4 LASA shapes.

Run ``python -m bench.bench_update [--quick] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import warnings
from dataclasses import replace
from typing import Any

import numpy as np

from bench import lasa
from ripcli import characterise as pipeline
from ripcli.characterise.update import update_model, with_statistics
from ripcli.compare import diff_models
from ripcli.recognise import evaluate, score_demonstration
from ripcli.simulate import scenarios

GOAL_NATS = 0.2
LINE_SEEDS = (21, 22, 23, 24)


def _quiet(fn, *args, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(*args, **kwargs)


def built(train: list, name: str, restructure_moves: bool = True) -> tuple[Any, Any]:
    """(full refit on all of ``train``, 3 + 1 + 1 by updates), both seed 0."""
    full, (updated,) = built_both(train, name, (restructure_moves,))
    return full, updated


def built_both(train: list, name: str, moves: tuple[bool, ...] = (True, False)) -> tuple[Any, tuple[Any, ...]]:
    """(full refit on all of ``train``, one 3 + 1 + 1 update per entry of ``moves``: with or without the
    split/merge moves on the statistics), all seed 0."""
    config = pipeline.CharacteriseConfig()
    full = _quiet(pipeline.characterise, train, config, rng=np.random.default_rng(0), name=name).model
    first = _quiet(pipeline.characterise, train[:3], config, rng=np.random.default_rng(0), name=name)
    out = []
    for flag in moves:
        model = with_statistics(first, config)
        for k in range(3, len(train)):
            model = _quiet(update_model, model, [train[k]], config, rng=np.random.default_rng(k),
                           restructure_moves=flag).model
        out.append(replace(model, name=name))
    return full, tuple(out)


def scores(model: Any, demos: list) -> list[float]:
    out = []
    for demo in demos:
        try:
            out.append(float(score_demonstration(model, demo).log_likelihood))
        except Exception:  # noqa: BLE001 - a log the model cannot score counts as -inf
            out.append(float("-inf"))
    return out


def accepted(model: Any, demos: list) -> float:
    if model.calibration is None:
        return float("nan")
    return float(np.mean([evaluate(model, score_demonstration(model, d)).recognised for d in demos]))


def row(task: str, full: Any, updated: Any, held: list, wrong: list, without: Any = None) -> dict[str, Any]:
    s_full, s_upd = scores(full, held), scores(updated, held)
    diff = diff_models(full, updated, rng=np.random.default_rng(0))
    out = {"task": task, "held_out_full": float(np.mean(s_full)), "held_out_update": float(np.mean(s_upd)),
           "gap_nats": float(np.mean(s_full) - np.mean(s_upd)),
           "frechet_mm": diff.frechet_median_mm, "diff_verdict": diff.verdict,
           "accepted_full": accepted(full, held), "accepted_update": accepted(updated, held),
           "components_full": sum(s.mixture.n_components for s in full.segments),
           "components_update": sum(s.mixture.n_components for s in updated.segments)}
    if without is not None:  # the update without the split/merge moves on the statistics
        out["held_out_update_no_moves"] = float(np.mean(scores(without, held)))
        out["gap_nats_no_moves"] = float(np.mean(s_full) - out["held_out_update_no_moves"])
        out["components_update_no_moves"] = sum(s.mixture.n_components for s in without.segments)
    if wrong:
        out["wrong_rejected_full"] = 1.0 - accepted(full, wrong)
        out["wrong_rejected_update"] = 1.0 - accepted(updated, wrong)
    return out


def line_rows(seeds: tuple[int, ...]) -> list[dict[str, Any]]:
    rows = []
    for seed in seeds:
        children = np.random.SeedSequence(seed).spawn(11)
        demos = [scenarios.synthesise(rng=np.random.default_rng(c), rate=100.0) for c in children[:8]]
        wrong = [scenarios.synthesise(rng=np.random.default_rng(c), rate=100.0, variant="skip-dip")
                 for c in children[8:]]
        try:
            full, (updated, without) = built_both(demos[:5], "line-drawing")
        except Exception as exc:  # noqa: BLE001 - a refused update is a result (the reason is shown)
            rows.append({"task": f"line-drawing {seed}", "error": str(exc).splitlines()[0][:160]})
            continue
        rows.append(row(f"line-drawing {seed}", full, updated, demos[5:], wrong, without))
    return rows


def lasa_rows(quick: bool) -> list[dict[str, Any]]:
    names = lasa.shape_names()[::3][: 4 if quick else None]
    rows = []
    for name in names:
        demos = [lasa.to_demonstration(d) for d in lasa.load_shape(name)]
        try:
            full, (updated, without) = built_both(demos[:5], name)
        except Exception as exc:  # noqa: BLE001
            rows.append({"task": f"LASA {name}", "error": str(exc).splitlines()[0][:160]})
            continue
        rows.append(row(f"LASA {name}", full, updated, demos[5:], [], without))
    return rows


def _fmt(value: Any) -> str:
    if value is None:
        return "-"
    return value if isinstance(value, str) else f"{value:.3g}"


def markdown(rows: list[dict[str, Any]]) -> str:
    head = ["task", "held-out full", "held-out update", "gap nats/sample", "gap without moves", "diff Frechet mm",
            "diff verdict",
            "accepted full", "accepted update", "skip-dip rejected full", "skip-dip rejected update",
            "components full", "components update", "components without moves", "error"]
    keys = ["task", "held_out_full", "held_out_update", "gap_nats", "gap_nats_no_moves", "frechet_mm",
            "diff_verdict", "accepted_full", "accepted_update", "wrong_rejected_full", "wrong_rejected_update",
            "components_full", "components_update", "components_update_no_moves", "error"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r.get(k)) for k in keys) + " |")
    return "\n".join(lines)


def run(quick: bool = False) -> dict[str, Any]:
    rows = line_rows(LINE_SEEDS[:2] if quick else LINE_SEEDS) + lasa_rows(quick)
    done = [r for r in rows if "error" not in r]
    within = [r for r in done if abs(r["gap_nats"]) <= GOAL_NATS]
    return {
        "title": "Model update: 3 + 1 + 1 by --update against the full refit on 5",
        "goal": f"held-out likelihood within {GOAL_NATS} nats/sample of the full refit on every task",
        "met": bool(done) and len(within) == len(rows),
        "tasks": len(rows), "updated": len(done), "within_goal": len(within),
        "within_goal_without_moves": sum(abs(r.get("gap_nats_no_moves", np.inf)) <= GOAL_NATS for r in done),
        "median_gap_nats_without_moves": (float(np.median([r["gap_nats_no_moves"] for r in done
                                                           if "gap_nats_no_moves" in r])) if done else None),
        "worst_gap_nats": max((abs(r["gap_nats"]) for r in done), default=None),
        "median_gap_nats": float(np.median([r["gap_nats"] for r in done])) if done else None,
        "same_by_diff": sum(r["diff_verdict"] == "same behaviour" for r in done),
        "rows": rows,
        "markdown": markdown(rows),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    result = run(quick=args.quick)
    if args.json:
        print(json.dumps({k: v for k, v in result.items() if k != "markdown"}, indent=2))
    else:
        print(result["markdown"])
        print({k: v for k, v in result.items() if k not in ("markdown", "rows")})


if __name__ == "__main__":
    main()
