"""Benchmark: loops whose timing varies -- aligned (``--align dtw``) against the paper's p(x, T) (issue 27, goal 2).

Per scenario (``ripcli.simulate.loops``: a loop round a post, 2-D and 3-D, timing +-15 % and +-30 %,
phase warps as well as speed) and seed: 6 demonstrations (rng seed) are characterised with
``align="none"`` and ``align="dtw"`` (characterise seed = the seed); each model reproduces the loop in
a new scene (``random_loop_scene``, seed 1000 + seed), measured by ``loop_measures`` against the
demonstrations' median radius (goal >= 0.97) and their mean radius (what a mean of the pieces can reach:
with six radii drawn from 44-55 mm their mean is 0.96-1.04 of their median), and the arc swept within 20 % of that
radius (goal: the demonstrations' median arc). Recognition: per seed two held-out correct
demonstrations and one ``slow`` one (seed 2000 + seed) against one each of ``shrunk``, ``partial`` and
``square``; AUC of the log-likelihoods, and how many correct / slow logs pass the model's default
threshold and how many wrong ones do -- with the worst-stretch rule (``recognise.stretch_fails``, the
default for an aligned model; an unaligned model has no aligned piece to hold) and with the paper's score
alone (``stretch=False``, ``recognise --no-stretch``); and the AUC of the worst stretch.

Run ``python -m bench.run [--quick] --only loops`` (quick: 3 scenarios x 1 development + 2 held-out seeds;
full: 4 x (10 + 10); bench/splits.py: the verdict on the held-out seeds 1000-1009, development 0-9 beside it).
The worst-stretch rule's window and floor were chosen on the development seeds.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from bench import splits
from ripcli import characterise as pipeline
from ripcli import recognise as recognition
from ripcli import reproduce as R
from ripcli.simulate import loops

N_DEMOS = 6
ALIGNS = ("none", "dtw")
RADIUS_GOAL = 0.97


def _auc(positive: list[float], negative: list[float]) -> float:
    wins = [(p > n) + 0.5 * (p == n) for p in positive for n in negative]
    return float(np.mean(wins)) if wins else float("nan")


def _post(demo: Any) -> np.ndarray:
    return demo.fiducials["post"].positions[0]


def _rngs(seed: int) -> tuple[np.random.Generator, np.random.Generator, np.random.Generator]:
    """(demonstrations, test logs, scene): a development seed's older streams (seed, 2000 + seed,
    1000 + seed), a held-out seed's own keyed streams (bench/splits.py)."""
    if splits.seed_part(seed) == splits.DEVELOPMENT:
        return (np.random.default_rng(seed), np.random.default_rng(2000 + seed),
                np.random.default_rng(1000 + seed))
    return tuple(splits.held_out_rng(splits.LOOPS_KEY, seed, stream) for stream in range(3))


def one(scenario: str, seed: int) -> dict[str, dict[str, float]]:
    rng, test_rng, scene_rng = _rngs(seed)
    demos = [loops.synthesise_loop(scenario, rng=rng) for _ in range(N_DEMOS)]
    radii = [loops.loop_measures(d.positions, _post(d))[0] for d in demos]
    radius, mean_radius = float(np.median(radii)), float(np.mean(radii))
    arc = float(np.median([loops.loop_measures(d.positions, _post(d), radius)[1] for d in demos]))
    correct = [loops.synthesise_loop(scenario, rng=test_rng) for _ in range(2)]
    correct.append(loops.synthesise_loop(scenario, rng=test_rng, variant="slow"))
    wrong = [loops.synthesise_loop(scenario, rng=test_rng, variant=v) for v in ("shrunk", "partial", "square")]
    scene = loops.random_loop_scene(scene_rng, loops.LOOP_SCENARIOS[scenario][0])
    out = {}
    for align in ALIGNS:
        model = pipeline.characterise(demos, pipeline.CharacteriseConfig(align=align),
                                      rng=np.random.default_rng(seed)).model
        rep = R.reproduce(model, scene)
        path = rep.spline(np.linspace(0.0, rep.times[-1], 4000))
        r, swept = loops.loop_measures(path, scene["post"], radius)
        good_scores = [recognition.score_demonstration(model, d) for d in correct]
        bad_scores = [recognition.score_demonstration(model, d) for d in wrong]
        good = [recognition.evaluate(model, score) for score in good_scores]
        bad = [recognition.evaluate(model, score) for score in bad_scores]
        paper = [recognition.evaluate(model, score, stretch=False) for score in bad_scores]
        out[align] = {"ratio": r / radius, "mean_ratio": r / mean_radius, "arc": swept, "demo_arc": arc,
                      "doubles": model.n_doubles,
                      "good": [g.score.log_likelihood for g in good], "bad": [b.score.log_likelihood for b in bad],
                      "slow_ok": float(good[-1].recognised), "correct_ok": float(sum(g.recognised for g in good[:2])),
                      "wrong_ok": float(sum(b.recognised for b in bad)),
                      "wrong_paper_ok": float(sum(p.recognised for p in paper)),
                      "good_stretch": [g.score.worst_stretch for g in good],
                      "bad_stretch": [b.score.worst_stretch for b in bad]}
    return out


def run(quick: bool = False) -> dict[str, Any]:
    scenarios = ("loop-2d-15", "loop-2d-30", "loop-3d-30") if quick else tuple(loops.LOOP_SCENARIOS)
    parts = {part: seeds[:(1 if part == splits.DEVELOPMENT else 2) if quick else None]
             for part, seeds in splits.LOOPS_SEEDS.items()}  # quick: 1 development seed, 2 held out
    rows, met, development_met = [], True, True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for scenario, part in ((scenario, part) for part in (splits.HELD_OUT, splits.DEVELOPMENT)
                               for scenario in scenarios):
            results = [one(scenario, seed) for seed in parts[part]]
            for align in ALIGNS:
                ratios = np.array([res[align]["ratio"] for res in results])
                mean_ratios = np.array([res[align]["mean_ratio"] for res in results])
                arcs = np.array([res[align]["arc"] / res[align]["demo_arc"] for res in results])
                good = [s for res in results for s in res[align]["good"]]
                bad = [s for res in results for s in res[align]["bad"]]
                slow = sum(res[align]["slow_ok"] for res in results)
                correct = sum(res[align]["correct_ok"] for res in results)
                wrong = sum(res[align]["wrong_ok"] for res in results)
                wrong_paper = sum(res[align]["wrong_paper_ok"] for res in results)
                good_stretch = [s for res in results for s in res[align]["good_stretch"]]
                bad_stretch = [s for res in results for s in res[align]["bad_stretch"]]
                stretch_auc = (f"{_auc(good_stretch, bad_stretch):.3f}" if not np.isnan(good_stretch).any()
                               else "-")
                doubles = np.median([res[align]["doubles"] for res in results])
                rows.append(f"| {part} | {scenario} | {align} | {ratios.min():.3f} / {np.median(ratios):.3f} | "
                            f"{mean_ratios.min():.3f} / {np.median(mean_ratios):.3f} | "
                            f"{arcs.min():.2f} / {np.median(arcs):.2f} | {_auc(good, bad):.3f} | {stretch_auc} | "
                            f"{correct:.0f}/{2 * len(results)} | {slow:.0f}/{len(results)} | "
                            f"{wrong:.0f}/{3 * len(results)} | {wrong_paper:.0f}/{3 * len(results)} | {doubles:.0f} |")
                if align == "dtw":
                    ok = bool(ratios.min() >= RADIUS_GOAL and arcs.min() >= 0.97 and slow == len(results)
                              and wrong == 0)
                    if part == splits.HELD_OUT:
                        met &= ok
                    else:
                        development_met &= ok
    seeds = {part: f"{min(s)}-{max(s)}" if len(s) > 1 else str(s[0]) for part, s in parts.items()}
    markdown = "\n".join([
        f"Held-out seeds {seeds[splits.HELD_OUT]} (the verdict), development seeds {seeds[splits.DEVELOPMENT]} "
        f"(beside it; bench/splits.py), {N_DEMOS} demonstrations each; radius ratio = reproduced / "
        "demonstrations' median radius; arc = arc swept within 20 % of that radius / the demonstrations' median.",
        "",
        "| part | scenario | align | radius / median radius, min / median | radius / mean radius, min / median "
        "| arc ratio min / median | AUC vs wrong | AUC of the worst stretch | correct accepted "
        "| slow accepted | wrong accepted | wrong accepted, paper's score | doubles (median) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|", *rows])
    development = "holds" if development_met else "fails"
    return {"title": "Loops whose timing varies: aligned against unaligned",
            "goal": f"aligned: radius >= {RADIUS_GOAL}x the demonstrations' median and the full arc in every "
                    f"held-out seed ({seeds[splits.HELD_OUT]}; on the development seeds it {development}); the "
                    "slow correct log accepted, no wrong shape", "met": met, "markdown": markdown,
            "development_met": development_met}


if __name__ == "__main__":
    print(run(quick=True)["markdown"])
