r"""Behaviour recognition: how well a behaviour model explains a new log (paper sections 1, 2 and 4).

Core subpackage (numpy only). The paper says the model "can also be used in behaviour recognition"
and stops there; this subpackage is our reading of it, in four steps, one module each:

1. ``matching``: put the model's RIPs in the log's scene at every sample time (section 2.2.1,
   ``place_rips``) and find where the trace passes them in the model's order (``match_rips``: a
   dynamic programme over sample indices, ``ordered_assignment``), each match refined to the closest
   point of the trace within half a sample (``refine_matches``).
2. ``scoring``: the rule. Cut the trace at the matches, normalise every piece exactly as
   characterise does (section 2.1.3, ``ripcli.core.normalisation.piece_normalisation``) and score
   every sample under its segment's mixture (eq. 6) widened by the log's measurement noise
   (``observed_mixture``), plus each RIP's own likelihood; the headline score is stated there.
   Its fast paths sit beside it: ``fast.score_demonstration`` (one model, the loops vectorised) and
   ``batch.score_demonstrations`` (many models stacked); tests check both against the rule.
3. ``diagnosis``: ``diagnose`` says in words where the log departs from the model.
4. ``calibration`` and ``decision``: a threshold per model from leave-one-out scores of its training
   demonstrations (``calibration_from_held_out``, ``default_threshold``), a score held against it
   (``evaluate``), and a decision among several models (``decide``, ``recognise_log``).
"""

from ripcli.recognise.batch import score_demonstrations
from ripcli.recognise.calibration import (
    SCALE_FLOOR,
    STRETCH_SCALE_FLOOR,
    THRESHOLD_CONFIDENCE,
    calibration_from_held_out,
    default_threshold,
    stretch_threshold,
    student_t_quantile,
    threshold_scale,
)
from ripcli.recognise.decision import (
    REJECT_TOLERANCES,
    Decision,
    ModelResult,
    decide,
    evaluate,
    missed_rips,
    recognise_log,
    stretch_fails,
)
from ripcli.recognise.diagnosis import MISSED_SPREADS, diagnose
from ripcli.recognise.fast import score_demonstration, scores_under_mixtures
from ripcli.recognise.matching import (
    MATCH_CAP_SPREADS,
    SENSOR_RESOLUTION,
    TIME_SPREAD_FLOOR,
    TOLERANCE_CONFIDENCE,
    RipMatch,
    check_log,
    chi_square_quantile,
    demonstration_count,
    match_costs,
    match_rips,
    ordered_assignment,
    place_rips,
    refine_matches,
    rip_log_density,
    rip_tolerance,
    rip_tolerances,
)
from ripcli.recognise.scoring import (
    LOG_DENSITY_FLOOR,
    OBSERVATION_STD,
    OBSERVATION_TIME_STD,
    Score,
    log_piece_normalisation,
    observed_log_density,
    observed_mixture,
    segment_pieces,
    segment_rows,
    segment_stretches,
    trapezoid_weights,
    worst_stretch,
)

__all__ = [
    "LOG_DENSITY_FLOOR", "MATCH_CAP_SPREADS", "MISSED_SPREADS", "OBSERVATION_STD",
    "OBSERVATION_TIME_STD", "REJECT_TOLERANCES", "SCALE_FLOOR", "SENSOR_RESOLUTION", "THRESHOLD_CONFIDENCE",
    "TIME_SPREAD_FLOOR",
    "TOLERANCE_CONFIDENCE",
    "Decision", "ModelResult", "RipMatch", "Score",
    "calibration_from_held_out", "check_log", "chi_square_quantile", "decide", "default_threshold",
    "demonstration_count", "diagnose",
    "evaluate", "log_piece_normalisation", "match_costs", "match_rips", "observed_log_density", "observed_mixture",
    "missed_rips", "ordered_assignment", "place_rips", "recognise_log", "refine_matches", "rip_log_density",
    "rip_tolerance",
    "rip_tolerances", "score_demonstration",
    "score_demonstrations", "scores_under_mixtures", "segment_pieces", "segment_rows", "student_t_quantile",
    "threshold_scale", "trapezoid_weights",
    # the worst-stretch rule (issue 27)
    "STRETCH_SCALE_FLOOR", "segment_stretches", "stretch_fails", "stretch_threshold", "worst_stretch",
]
