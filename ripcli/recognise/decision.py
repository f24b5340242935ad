"""The decision: which model, if any, explains a log (paper sections 1, 4).

The paper says the model "can also be used in behaviour recognition"; here a score is held against
its model's threshold (``evaluate``: ripcli.recognise.calibration's default, or one given), and the
models are ranked (``decide``). ``recognise_log`` is the whole of recognition for one log: every
model's score (``ripcli.recognise.batch.score_demonstrations``), evaluated, decided.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass

from ripcli.core.demonstration import Demonstration
from ripcli.errors import DataError
from ripcli.model import BehaviourModel, Calibration
from ripcli.recognise.batch import score_demonstrations
from ripcli.recognise.calibration import SCALE_FLOOR, default_threshold, stretch_threshold, threshold_scale
from ripcli.recognise.diagnosis import stretch_reason
from ripcli.recognise.scoring import Score

REJECT_TOLERANCES = 3.0  # a log that passes a RIP this many of its tolerances away (or further) is not
#                          recognised, whatever its score: RIPs "must be reproduced faithfully" (section
#                          2.1.1), and a new demonstration lies so far off with probability ~1e-4 in 2-D
#                          (the tolerance an upper bound of its RMS distance; docs/design.md "RIP tolerance")


CHANCE_MARK = "passed it in transit"  # the diagnosis's words for a RIP that may be a chance alignment


def missed_rips(score: Score, tolerances: float = REJECT_TOLERANCES) -> tuple[int, ...]:
    """The RIPs the log passes (in the model's order) ``tolerances`` or more of their tolerances away (at
    the bound itself too: a trace put exactly 3 tolerances off measures 3 less 1e-15), except a RIP the
    diagnosis calls a likely chance alignment (fewer than TRANSIT_QUORUM demonstrations passed it in
    transit, diagnosis._chance_hint): there the model, not the log, is in doubt, and the score decides
    (a 3-demonstration line drawing whose three paths met in transit: 12 of 15 correct logs rejected
    without this exception, 0 with it)."""
    doubtful = {m.rip for m in score.rip_matches
                if any(reason.startswith(f"missed RIP {m.rip} (") and CHANCE_MARK in reason
                       for reason in score.diagnosis)}
    return tuple(m.rip for m in score.rip_matches
                 if m.spreads >= tolerances * (1.0 - 1e-9) and m.rip not in doubtful)


@dataclass(frozen=True, eq=False)
class ModelResult:
    """One model's verdict on one log.

    model_index : int      position of the model in the list given to ``recognise_log``
    model_name : str
    score : Score
    threshold : float      nats/sample: recognised when score.log_likelihood >= threshold
    scale : float          nats/sample: the model's LOO spread (floored), the unit of ``margin``
    margin : float         (log_likelihood - threshold) / scale; comparable between models
    recognised : bool      the score clears the threshold, no RIP is missed (``missed``) and the worst
                           stretch clears its threshold (:func:`stretch_fails`)
    missed : tuple of int  RIPs passed REJECT_TOLERANCES or more tolerances away (:func:`missed_rips`)
    stretch_threshold : float or None  nats/sample, the worst stretch's threshold
                           (``calibration.stretch_threshold``); None: the rule is off (the paper's score)
    stretch_reason : str or None  where and how far the worst stretch falls below it (``diagnosis.stretch_reason``)
    """

    model_index: int
    model_name: str
    score: Score
    threshold: float
    scale: float
    margin: float
    recognised: bool
    missed: tuple[int, ...] = ()
    stretch_threshold: float | None = None
    stretch_reason: str | None = None


@dataclass(frozen=True, eq=False)
class Decision:
    """Which model, if any, explains a log.

    results : tuple of ModelResult, best first (largest margin)
    winner : the winning model's position in the list given to ``recognise_log`` (its
             ModelResult.model_index), or None when no model clears its threshold
    label : the winning model's name, or "unknown"
    reason : one line saying why
    """

    results: tuple[ModelResult, ...]
    winner: int | None
    label: str
    reason: str


_THRESHOLDS: weakref.WeakKeyDictionary[Calibration, tuple[float, float, float | None]] = weakref.WeakKeyDictionary()


def _calibrated(calibration: Calibration) -> tuple[float, float, float | None]:
    """(default_threshold, threshold_scale, stretch_threshold) of a calibration, worked out once per model."""
    known = _THRESHOLDS.get(calibration)
    if known is None:
        known = _THRESHOLDS[calibration] = (default_threshold(calibration), threshold_scale(calibration),
                                            stretch_threshold(calibration))
    return known


def stretch_fails(score: Score, threshold: float | None) -> bool:
    """The worst-stretch rule: a log whose worst STRETCH_WINDOW s stretch of any segment
    (``Score.worst_stretch``) scores below ``threshold`` is not recognised, whatever its mean: a shape
    wrong over part of a segment (a loop shrunk or squared, cut short) is not averaged away by the rest
    (docs/design.md, "Worst stretch"). Off (False) when ``threshold`` is None or the score has no
    stretches."""
    if threshold is None:
        return False
    worst = score.worst_stretch
    return bool(worst == worst and worst < threshold)  # NaN (not computed): the rule does not apply


def evaluate(model: BehaviourModel, score: Score, threshold: float | None = None,
             index: int = 0, *, stretch: bool = True) -> ModelResult:
    """A score against a model's threshold (its default from calibration unless ``threshold`` is given);
    recognised only if it clears it, misses no RIP by REJECT_TOLERANCES (:func:`missed_rips`) and, with
    ``stretch`` and a calibration that has the LOO worst stretches (format 1.8), its worst stretch clears
    ``calibration.stretch_threshold`` (:func:`stretch_fails`; ``stretch=False``: the paper's score alone).
    A ``threshold`` given bounds the mean score only, as it bounds it alone of the RIP rule."""
    if threshold is None:
        if model.calibration is None:
            raise DataError(f"model {model.name!r} has no calibration to set a threshold from; "
                            "pass --threshold or re-run characterise.")
        threshold = _calibrated(model.calibration)[0]
    scale = _calibrated(model.calibration)[1] if model.calibration is not None else SCALE_FLOOR
    bound = _calibrated(model.calibration)[2] if stretch and model.calibration is not None else None
    margin = (score.log_likelihood - threshold) / scale
    missed = missed_rips(score)
    fails = stretch_fails(score, bound)
    return ModelResult(model_index=index, model_name=model.name, score=score, threshold=float(threshold),
                       scale=scale, margin=float(margin),
                       recognised=bool(score.log_likelihood >= threshold) and not missed and not fails,
                       missed=missed, stretch_threshold=bound,
                       stretch_reason=stretch_reason(model, score, bound) if fails and bound is not None else None)


def decide(results: Sequence[ModelResult]) -> Decision:
    """Rank the models; the best that clears its own threshold wins.

    Models whose threshold the log clears come first, ranked by per-sample log-likelihood: on the
    LASA set (30 shapes, 210 held-out demonstrations) that picks the right shape for 0.986 of them,
    against 0.895 when ranking by the margin over the threshold, which favours broad models whose
    leave-one-out spread is large. The models the log does not clear follow, ranked by margin (in
    units of each model's own LOO spread), so the closest one explains a rejection.
    """
    ranked = tuple(sorted(results, key=lambda result: (
        not result.recognised, -(result.score.log_likelihood if result.recognised else result.margin),
        result.model_index)))
    if not ranked:
        return Decision(results=(), winner=None, label="unknown", reason="no model could score this log")
    best = ranked[0]
    if best.recognised:
        runner = (f"; next {ranked[1].model_name!r} at {ranked[1].margin:+.1f}" if len(ranked) > 1 else "")
        return Decision(results=ranked, winner=best.model_index, label=best.model_name,
                        reason=f"{best.model_name!r} clears its threshold by {best.margin:.1f} LOO "
                               f"spreads{runner}")
    missed = [reason for reason in best.score.diagnosis if reason.startswith("missed RIP")]
    below = best.score.log_likelihood < best.threshold
    why = (missed[0] if best.missed and missed else
           best.stretch_reason if best.stretch_reason is not None and not below else
           best.score.diagnosis[0] if best.score.diagnosis else
           f"log-likelihood {best.score.log_likelihood:.2f} below threshold {best.threshold:.2f}")
    return Decision(results=ranked, winner=None, label="unknown",
                    reason=f"no model clears its threshold; closest {best.model_name!r}: {why}")


def recognise_log(demo: Demonstration, models: Sequence[BehaviourModel],
                  thresholds: Sequence[float | None] | None = None, *, stretch: bool = True) -> Decision:
    """Score one log under every model and decide which (if any) it is an instance of (``stretch``:
    :func:`evaluate`'s)."""
    thresholds = [None] * len(models) if thresholds is None else list(thresholds)
    if len(thresholds) != len(models):
        raise ValueError(f"{len(thresholds)} thresholds for {len(models)} models.")
    results = [evaluate(model, score, threshold, index, stretch=stretch) for index, (model, score, threshold)
               in enumerate(zip(models, score_demonstrations(models, demo), thresholds, strict=True))]
    return decide(results)
