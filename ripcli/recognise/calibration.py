"""Calibration: a threshold per model from held-out scores of its own demonstrations (paper sections 2, 4).

The paper says the model "can also be used in behaviour recognition" but gives no threshold; ours
is a prediction bound: ``calibration_from_held_out`` scores each training demonstration under the
model and under the model refitted without it (leave-one-out), ``default_threshold`` turns the N
leave-one-out scores into the one-sided THRESHOLD_CONFIDENCE lower prediction bound of a new
demonstration's score (Student's t, ``student_t_quantile``), and ``threshold_scale`` is the unit
margins are measured in.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np

from ripcli.core.demonstration import Demonstration
from ripcli.core.normalisation import Segment
from ripcli.errors import DataError
from ripcli.gmm import GaussianMixture
from ripcli.model import BehaviourModel, Calibration
from ripcli.recognise.fast import scores_and_stretches_under_mixtures

THRESHOLD_CONFIDENCE = 0.99  # the default threshold: a one-sided 99 % lower prediction bound of a new score
SCALE_FLOOR = 2.0           # nats/sample: the smallest LOO spread trusted (2-5 demonstrations estimate it
#                             poorly; held-out line drawings spread by 2-5 nats/sample)


def calibration_from_held_out(demos: Sequence[Demonstration], model: BehaviourModel, segments: Sequence[Segment],
                              refit: Callable[[Segment, int], GaussianMixture], *,
                              callback: Callable[[int, int], None] | None = None,
                              stretch: bool = True) -> Calibration:
    """Training and leave-one-out scores of the demonstrations a model was characterised from.

    segments : the Segment of each model segment (ripcli.characterise.segmentation), pieces in ``demos`` order
    refit(segment, index) : fits segment ``index``'s mixture to the given pieces (characterise's fit)
    callback(done, total) : called after each held-out demonstration (total = len(demos))
    stretch : also keep each LOO score's worst stretch (``Calibration.loo_stretches``), the calibration of
              the worst-stretch rule (:func:`stretch_threshold`)
    Training score k = score_demonstration(model, demo_k). LOO score k = the same under the model whose
    segment mixtures were refitted without demo k's pieces; the RIPs are kept, so LOO measures how
    the mixtures generalise (a held-out demonstration that misses a RIP is a different behaviour).
    """
    if len(segments) != len(model.segments):
        raise ValueError(f"{len(segments)} segments given for a model with {len(model.segments)}.")
    if len(demos) < 2:
        raise DataError(f"calibration needs at least 2 demonstrations (leave-one-out), got {len(demos)}.")
    training, loo, stretches = [], [], []
    full = [segment_model.mixture for segment_model in model.segments]
    # Score with the RIP tolerances the calibrated model will have: they depend on how many
    # demonstrations measured the RIPs (matching.demonstration_count reads it from the calibration).
    n = len(demos)
    model = replace(model, calibration=Calibration(training_scores=np.zeros(n), loo_scores=np.zeros(n)))
    for k, demo in enumerate(demos):
        refitted = []
        for s, segment in enumerate(segments):
            if len(segment.pieces) != len(demos):
                raise ValueError(f"segment {s} has {len(segment.pieces)} pieces for "
                                 f"{len(demos)} demonstrations.")
            refitted.append(refit(replace(segment, pieces=segment.pieces[:k] + segment.pieces[k + 1:]), s))
        both, worst = scores_and_stretches_under_mixtures(model, demo, (full, refitted))  # one matching for both
        training.append(float(both[0]))
        loo.append(float(both[1]))
        stretches.append(float(worst[1]))
        if callback is not None:
            callback(k + 1, len(demos))
    kept = stretch and not np.isnan(stretches).any()  # NaN: no aligned segment, no rule to calibrate
    return Calibration(training_scores=np.array(training), loo_scores=np.array(loo),
                       loo_stretches=np.array(stretches) if kept else None)


def threshold_scale(calibration: Calibration) -> float:
    """nats/sample: the spread of the LOO scores (std, ddof=1), floored at SCALE_FLOOR."""
    loo = calibration.loo_scores
    spread = float(np.std(loo, ddof=1)) if len(loo) > 1 else 0.0
    return max(spread, SCALE_FLOOR)


def default_threshold(calibration: Calibration) -> float:
    """mean(LOO) - t_{N-1}(THRESHOLD_CONFIDENCE) s sqrt(1 + 1/N), s = max(std(LOO), SCALE_FLOOR), in nats/sample.

    The one-sided lower prediction bound of the next demonstration's score from the N leave-one-out
    scores (Student's t with N - 1 degrees of freedom): a new demonstration of the behaviour falls
    below it with probability 1 - THRESHOLD_CONFIDENCE if the scores are normal with spread s. The
    bound widens as the demonstrations get fewer, because 3 scores say little about the spread of the
    next one (docs/design.md); in units of the LOO spread because per-sample log-likelihoods have
    model-dependent offsets, floored because 2-5 demonstrations estimate a spread poorly.
    """
    loo = calibration.loo_scores
    n = len(loo)
    quantile = student_t_quantile(THRESHOLD_CONFIDENCE, max(n - 1, 1))
    return float(np.mean(loo)) - quantile * threshold_scale(calibration) * math.sqrt(1.0 + 1.0 / n)


STRETCH_SCALE_FLOOR = 1.0  # nats/sample: the smallest LOO spread of the worst stretch trusted (docs/design.md,
#                            "Worst stretch": aligned loop models' spreads 0.15-1.8; the least floor that kept
#                            every correct and slow development loop, 4 scenarios x 10 seeds)


def stretch_threshold(calibration: Calibration) -> float | None:
    """nats/sample: :func:`default_threshold`'s bound for the worst stretch (``Score.worst_stretch``), from the
    LOO worst stretches of the same calibration pieces (``Calibration.loo_stretches``): mean - t_{N-1}(c) s
    sqrt(1 + 1/N), s = max(std, STRETCH_SCALE_FLOOR); None for a calibration without them (a model written
    before format 1.8: the rule is off and the paper's score alone decides)."""
    stretches = calibration.loo_stretches
    if stretches is None:
        return None
    n = len(stretches)
    quantile = student_t_quantile(THRESHOLD_CONFIDENCE, max(n - 1, 1))
    spread = max(float(np.std(stretches, ddof=1)) if n > 1 else 0.0, STRETCH_SCALE_FLOOR)
    return float(np.mean(stretches)) - quantile * spread * math.sqrt(1.0 + 1.0 / n)


def _student_t_cdf(t: float, dof: int) -> float:
    """P(T <= t) for Student's t with an integer number of degrees of freedom, in closed form
    (the finite series in theta = atan(t / sqrt(dof)) of Abramowitz and Stegun 26.7.3-26.7.4)."""
    theta = math.atan(t / math.sqrt(dof))
    cos2, series, term = math.cos(theta) ** 2, 0.0, 1.0
    if dof % 2 == 1:  # 1/2 + (theta + sin cos (1 + 2/3 cos^2 + 2.4/3.5 cos^4 + ...)) / pi
        for k in range(1, (dof - 1) // 2 + 1):
            series += term
            term *= cos2 * (2 * k) / (2 * k + 1)
        return 0.5 + (theta + math.sin(theta) * math.cos(theta) * series) / math.pi
    for k in range(1, dof // 2 + 1):  # 1/2 + sin (1 + 1/2 cos^2 + 1.3/2.4 cos^4 + ...) / 2
        series += term
        term *= cos2 * (2 * k - 1) / (2 * k)
    return 0.5 + 0.5 * math.sin(theta) * series


@functools.cache
def student_t_quantile(probability: float, dof: int) -> float:
    """The ``probability`` quantile (0.5 <= probability < 1) of Student's t with ``dof`` >= 1 degrees of
    freedom, by bisection on the closed-form CDF. Our own rather than scipy.stats.t.ppf: importing
    scipy costs every ``ripcli recognise`` call 0.2 s, and recognition needs nothing else of it."""
    if not (0.5 <= probability < 1.0) or int(dof) != dof or dof < 1:
        raise ValueError(f"need 0.5 <= probability < 1 and an integer dof >= 1, got {probability!r}, {dof!r}.")
    low, high = 0.0, 1.0
    while _student_t_cdf(high, dof) < probability:
        low, high = high, 2.0 * high
    for _ in range(200):  # to the last bit of the bracket
        middle = 0.5 * (low + high)
        if middle in (low, high):
            break
        low, high = (middle, high) if _student_t_cdf(middle, dof) < probability else (low, middle)
    return high
