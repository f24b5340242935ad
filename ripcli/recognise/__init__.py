r"""Behaviour recognition: how well a behaviour model explains a new log (paper sections 1, 2 and 4).

Core module (numpy only). The paper says the model "can also be used in behaviour recognition" and
stops there; this module is our reading of it, in four steps:

1. ``place_rips``: put the model's RIPs in the log's scene at every sample time (section 2.2.1,
   ``ModelRip.locate``), since fiducials may move during a log (eq. 3).
2. ``match_rips``: find where the trace passes the RIPs in the model's order -- a dynamic programme
   over sample indices (``ordered_assignment``, O(n_rips * n)) minimising the summed negative
   log-likelihood of the matches: an isotropic Gaussian of each RIP's spread mixed with a flat
   "missed" outcome, plus a weak prior on the RIP's normalised time (section 2.1.2). Each match is
   then refined to the closest point of the trace within half a sample (``refine_matches``).
3. ``score_demonstration``: cut the trace at the matches, normalise every piece exactly as
   characterise does (section 2.1.3, ``normalisation.piece_normalisation``: the same rule, kind and
   roll reference as the model's segment) and score every sample under its segment's mixture over (t, normalised space)
   (eq. 6) widened by the log's measurement noise (``observed_mixture``), plus each RIP's own
   likelihood; ``diagnose`` says in words where the log departs from the model.
4. ``calibrate`` / ``default_threshold`` / ``recognise_log``: a threshold per model from
   leave-one-out scores of its training demonstrations, and a decision among several models.

The headline score (nats) is

    log_likelihood = <log (G_s * N(0, S))(t_i, p_n,i)>_samples + <log N(x_r | rip_r, s_r^2 / d I)>_RIPs

where <.>_samples is a time-weighted mean over the samples of every segment (trapezoid weights, so it
is the plain per-sample mean for a uniformly sampled log and does not depend on the log's length or
rate), each sample's log-density floored at log(1e-16) (the paper's reproduction threshold L, so one
glitch cannot dominate), and <.>_RIPs is the plain mean over RIPs, s_r = max(spread, SPREAD_FLOOR).
The RIP term weighs as much as the whole trace because RIPs are what "must be reproduced
faithfully" (section 2.1.1): a trace that misses the ink cup must fail even if its shape between
the RIPs looks right.
"""

from __future__ import annotations

import functools
import math
import threading
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ripcli.core import normalisation
from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.demonstration import Demonstration, median_speed
from ripcli.core.frames import _VERTICAL_TOLERANCE as VERTICAL_TOLERANCE
from ripcli.core.frames import UP, WORLD
from ripcli.core.normalisation import TRANSLATE, Normalisation, Segment, piece_in_object_frame
from ripcli.core.rips import TRANSIT_QUORUM, TRANSIT_SHARE
from ripcli.errors import DataError, NotApplicableError
from ripcli.gmm import LOG_2PI, GaussianMixture
from ripcli.model import DISPLACEMENT, BehaviourModel, Calibration, ModelRip, SegmentModel

SPREAD_FLOOR = 0.004        # m: a RIP tighter than this is scored as this. The RIP search keeps the tuple
#                             of least variance, so a kept spread from 2-5 demonstrations is optimistic
#                             (0.1-0.5 mm for milestones drawn with 0.9 mm RMS), and chance alignments
#                             of loose via points pass as RIPs; held-out demonstrations miss those by
#                             up to ~15 mm, wrong behaviours miss real RIPs by 60-150 mm.
TIME_SPREAD_FLOOR = 0.03    # normalised time: the order prior never pins a RIP tighter than 3 % of the log
LOG_DENSITY_FLOOR = float(np.log(1e-16))  # per-sample floor: the paper's likelihood threshold L (section 3)
OBSERVATION_STD = 0.0005    # m: measurement uncertainty of a log's positions (anchor placement, encoder)
OBSERVATION_TIME_STD = 0.01  # s: measurement uncertainty of a piece's times (an anchor placed to a sample)

MISSED_SPREADS = 4.0        # a RIP matched further than this many spreads away is reported as missed
MATCH_CAP_SPREADS = 8.0     # beyond this the matcher treats a RIP as missed, wherever it is placed
ORDER_SLACK = 0.25          # normalised time a RIP may drift before "reached late/early" is reported
DURATION_RATIO = 2.0        # a piece this many times longer or shorter than trained is reported
OFF_MODEL_FRACTION = 0.9    # a segment with this share of samples at the density floor is reported
MAX_ORDER_REASONS = 3       # order inversions listed (a reversed log has one per pair of RIPs)

THRESHOLD_CONFIDENCE = 0.99  # the default threshold: a one-sided 99 % lower prediction bound of a new score
SCALE_FLOOR = 2.0           # nats/sample: the smallest LOO spread trusted (2-5 demonstrations estimate it
#                             poorly; held-out line drawings spread by 2-5 nats/sample)


# ------------------------------------------------------------------------------------------- values

@dataclass(frozen=True, eq=False)
class RipMatch:
    """Where the trace passes one RIP, in the model's order.

    rip : int                index into model.rips
    sample : int             index of the matched sample in the log
    time : float             s, where the trace passes closest to the RIP within half a sample of it
    normalised_time : float  time / log duration (section 2.1.2's measure)
    distance : float         m, from the trace at ``time`` to the RIP's position
    spreads : float          distance / max(spread, SPREAD_FLOOR)
    log_likelihood : float   log N(x | rip, s^2/d I), s = max(spread, SPREAD_FLOOR); x in m
    """

    rip: int
    sample: int
    time: float
    normalised_time: float
    distance: float
    spreads: float
    log_likelihood: float


@dataclass(frozen=True, eq=False)
class Score:
    """How well one model explains one log.

    log_likelihood : float           the headline (module docstring): per-sample segment mean + per-RIP mean
    sample_log_likelihood : float    the segment term alone, time-weighted mean over samples
    rip_log_likelihood : float       the RIP term alone, mean over RIPs (0.0 for a model without RIPs)
    segment_scores : ndarray (n_segments,)     time-weighted mean log-density of each segment's samples
    segment_durations : ndarray (n_segments,)  s, duration of each matched piece
    segment_off_model : ndarray (n_segments,)  share of each piece's samples below the density floor
    rip_matches : tuple of RipMatch, one per RIP in model order
    n_samples : int                  samples in the log
    diagnosis : tuple of str         human reasons the log departs from the model, worst first
    """

    log_likelihood: float
    sample_log_likelihood: float
    rip_log_likelihood: float
    segment_scores: FloatArray
    segment_durations: FloatArray
    segment_off_model: FloatArray
    rip_matches: tuple[RipMatch, ...]
    n_samples: int
    diagnosis: tuple[str, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "segment_scores", frozen_array(self.segment_scores, ndim=1,
                                                                 name="segment_scores"))
        for name in ("segment_durations", "segment_off_model"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), ndim=1, name=name))
        object.__setattr__(self, "rip_matches", tuple(self.rip_matches))
        object.__setattr__(self, "diagnosis", tuple(self.diagnosis))


@dataclass(frozen=True, eq=False)
class ModelResult:
    """One model's verdict on one log.

    model_index : int      position of the model in the list given to ``recognise_log``
    model_name : str
    score : Score
    threshold : float      nats/sample: recognised when score.log_likelihood >= threshold
    scale : float          nats/sample: the model's LOO spread (floored), the unit of ``margin``
    margin : float         (log_likelihood - threshold) / scale; comparable between models
    recognised : bool
    """

    model_index: int
    model_name: str
    score: Score
    threshold: float
    scale: float
    margin: float
    recognised: bool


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


# ------------------------------------------------------------------------------------- RIP matching

def check_log(model: BehaviourModel, demo: Demonstration) -> None:
    """DataError unless the log has the model's dimensions, every fiducial it needs, and enough samples;
    NotApplicableError (a DataError) when the log is of another kind: dimensions or fiducials."""
    if not model.rips:
        raise DataError(f"model {model.name!r} has no RIPs, so nothing anchors its segments in a log; "
                        "re-run characterise.")
    if demo.n_dims != model.n_dims:
        raise NotApplicableError(f"log is {demo.n_dims}-D but model {model.name!r} is {model.n_dims}-D; "
                        "use a model learnt from logs of the same kind.")
    missing = [name for name in model.required_fiducials if name not in demo.fiducials]
    if missing:
        found = ", ".join(sorted(demo.fiducials)) or "none"
        raise NotApplicableError(f"log lacks fiducial(s) {', '.join(missing)} that model {model.name!r} needs; "
                        f"found {found} (record the scene with every object the model names).")
    points = [name for name in model.oriented_fiducials if not demo.fiducials[name].oriented]
    if points:
        raise NotApplicableError(f"log gives fiducial(s) {', '.join(points)} as a point only, but model {model.name!r} "
                        f"places RIPs in their own frame (record their orientation on /tf).")
    if demo.n_samples < len(model.rips):
        raise DataError(f"log has {demo.n_samples} samples, fewer than model {model.name!r}'s "
                        f"{len(model.rips)} RIPs; it cannot pass them in order.")


def place_rips(model: BehaviourModel, demo: Demonstration) -> FloatArray:
    """Each RIP's position at each sample time, shape (n_rips, n_samples, d), in m (section 2.2.1).

    Fiducial tracks are piecewise constant, so each RIP is located once per change of its fiducials
    (an "epoch") and the samples index into those positions.
    """
    check_log(model, demo)
    placed = np.empty((len(model.rips), demo.n_samples, demo.n_dims))
    for r, rip in enumerate(model.rips):
        tracks = [demo.fiducials[name] for name in rip.fiducials]
        if all(len(track.times) == 1 for track in tracks):  # fixed fiducials (the usual case): one epoch
            epochs = tracks[0].times[:1]
        else:
            epochs = np.unique(np.concatenate([track.times for track in tracks]))
        located = np.array([rip.locate({name: track.at(np.array([t]))[0]
                                        for name, track in zip(rip.fiducials, tracks, strict=True)},
                                       {name: track.orientation_at(np.array([t]))[0]
                                        for name, track in zip(rip.fiducials, tracks, strict=True)
                                        if track.oriented})
                            for t in epochs])
        index = np.clip(np.searchsorted(epochs, demo.times, side="right") - 1, 0, len(epochs) - 1)
        placed[r] = located[index]
    return placed


def effective_spread(rip: ModelRip) -> float:
    """m, the spread a RIP is scored with: its own, or SPREAD_FLOOR if tighter."""
    return max(float(rip.spread), SPREAD_FLOOR)


def rip_log_density(distance: FloatArray, spread: float, n_dims: int) -> FloatArray:
    r"""log N(x | rip, (s^2 / d) I) from the distance |x - rip|, so that E|x - rip|^2 = s^2 (eq. 5)."""
    variance = spread**2 / n_dims
    return -0.5 * n_dims * np.log(2.0 * np.pi * variance) - 0.5 * np.asarray(distance) ** 2 / variance


def match_costs(model: BehaviourModel, demo: Demonstration,
                placed: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Cost of matching each RIP at each sample, and the distances, both shape (n_rips, n_samples).

    cost = softmin(d/2 (|x_i - rip_r(t_i)| / s_r)^2, d/2 MATCH_CAP_SPREADS^2)
           + 1/2 ((t_i / T - nt_r) / max(ts_r, TIME_SPREAD_FLOOR))^2

    The first term is -log N(x_i | rip_r, s_r^2/d I) up to a constant, mixed with a flat "missed" outcome
    (softmin(a, b) = -log(e^-a + e^-b)): a RIP the trace never comes near costs the same everywhere, so
    it cannot drag the RIPs after it out of place. The second is a prior from the RIP's normalised
    time (section 2.1.2) that breaks near-ties between passes of the same place and dwells, and places
    missed RIPs.
    """
    placed = place_rips(model, demo) if placed is None else placed
    distances = np.linalg.norm(demo.positions[None, :, :] - placed, axis=2)
    tau = demo.times / demo.duration
    cap = 0.5 * demo.n_dims * MATCH_CAP_SPREADS**2
    costs = np.empty_like(distances)
    for r, rip in enumerate(model.rips):
        spatial = 0.5 * demo.n_dims * (distances[r] / effective_spread(rip)) ** 2
        time_spread = max(float(rip.time_spread), TIME_SPREAD_FLOOR)
        costs[r] = -np.logaddexp(-spatial, -cap) + 0.5 * ((tau - rip.normalised_time) / time_spread) ** 2
    return costs, distances


def ordered_assignment(costs: FloatArray) -> tuple[np.ndarray, float]:
    """Strictly increasing indices i_0 < i_1 < ... minimising sum_r costs[r, i_r]; O(n_rips * n).

    F_0 = costs_0 and F_r(i) = costs_r(i) + min_{j < i} F_{r-1}(j) (a running minimum per row). The
    optimum is traced back from the last row's minimum: i_r is where F_r is least before i_{r+1}
    (the latest such index on a tie), so no argmin is kept for every sample.
    Returns (indices, total cost). costs : (n_rips, n) with n >= n_rips.
    """
    costs = np.asarray(costs, dtype=np.float64)
    n_rips, n = costs.shape
    if n_rips == 0:
        return np.zeros(0, dtype=np.int64), 0.0
    if n < n_rips:
        raise ValueError(f"cannot place {n_rips} RIPs at strictly increasing indices among {n} samples.")
    totals = np.empty((n_rips, n))
    totals[0] = costs[0]
    for r in range(1, n_rips):
        totals[r, 0] = np.inf  # nothing strictly earlier
        np.add(costs[r, 1:], np.minimum.accumulate(totals[r - 1])[:-1], out=totals[r, 1:])
    indices = np.empty(n_rips, dtype=np.int64)
    end = n
    for r in range(n_rips - 1, -1, -1):
        end = indices[r] = end - 1 - int(np.argmin(totals[r, end - 1::-1]))
    return indices, float(costs[np.arange(n_rips), indices].sum())

def match_rips(model: BehaviourModel, demo: Demonstration) -> np.ndarray:
    """Sample index where the trace passes each RIP, shape (n_rips,), strictly increasing (model order)."""
    costs, _ = match_costs(model, demo)
    return ordered_assignment(costs)[0]


# ------------------------------------------------------------------------------------------ scoring

def piece_normalisation(segment: SegmentModel, start: FloatArray | None,
                        end: FloatArray | None, rotation: FloatArray | None = None) -> Normalisation:
    """The section 2.1.3 map of one piece of a log: characterise's one rule
    (ripcli.core.normalisation.piece_normalisation) for the segment's kind and roll reference; with
    ``rotation`` (R_j of the object both its RIPs are in, at the piece's start) in that object's frame."""
    if rotation is not None and start is not None and end is not None:
        return piece_in_object_frame(segment.kind, start, end, rotation, segment.reference)
    return normalisation.piece_normalisation(segment.kind, start, end, segment.reference)


def trapezoid_weights(times: FloatArray) -> FloatArray:
    """s, each sample's share of the piece's duration; uniform if the piece is a single sample."""
    if len(times) < 2:
        return np.ones(len(times))
    gaps = np.diff(times)
    weights = np.zeros(len(times))
    weights[:-1] += gaps / 2
    weights[1:] += gaps / 2
    return weights


def refine_matches(demo: Demonstration, placed: FloatArray,
                   matched: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Sub-sample anchors: where the trace passes closest to each RIP near its matched sample.

    The closest point of the polyline within half a sample of the match, as a fractional sample index
    u (shape (n_rips,)), with its distance to the RIP in m. Anchoring the pieces there instead of at
    the sample makes the cut, and so the normalisation, independent of the log's rate: a one-sample
    shift of an anchor at 100 Hz moves it ~1 mm, enough to change a segment's score by tens of nats
    under a mixture whose components are a fraction of a millimetre wide.
    Half a sample each way keeps the anchors in model order (the matches are strictly increasing).
    """
    u = np.asarray(matched, dtype=np.float64).copy()
    distances = np.empty(len(u))
    last = demo.n_samples - 1
    for r, i in enumerate(np.asarray(matched, dtype=np.int64)):
        target = placed[r, i]
        best_u = float(i)
        best = float(np.linalg.norm(demo.positions[i] - target))
        for neighbour in (i - 1, i + 1):
            if not 0 <= neighbour <= last:
                continue
            step = demo.positions[neighbour] - demo.positions[i]
            length2 = float(step @ step)
            if length2 == 0.0:
                continue
            fraction = float(np.clip((target - demo.positions[i]) @ step / length2, 0.0, 0.5))
            distance = float(np.linalg.norm(demo.positions[i] + fraction * step - target))
            if distance < best:
                best, best_u = distance, i + fraction * (neighbour - i)
        u[r], distances[r] = best_u, best
    return u, distances


def interpolate(demo: Demonstration, u: float) -> tuple[float, FloatArray]:
    """Time (s) and position (d,) m at fractional sample index u, linear between samples."""
    i = min(int(np.floor(u)), demo.n_samples - 2)
    fraction = u - i
    time = demo.times[i] + fraction * (demo.times[i + 1] - demo.times[i])
    return float(time), demo.positions[i] + fraction * (demo.positions[i + 1] - demo.positions[i])


def segment_pieces(model: BehaviourModel, demo: Demonstration,
                   anchors: FloatArray) -> list[tuple[FloatArray, Normalisation]]:
    """Each segment's piece of the log as rows (t [s], normalised position), shape (n_piece, 1 + d),
    with the normalisation that produced them.

    anchors : (n_rips,) sample index of each RIP in the log, fractional allowed (``refine_matches``).
    A piece runs from its start anchor to its end anchor (the trace's first / last sample when the
    segment has no start / end RIP): the interpolated anchor points plus the samples strictly
    between them. With integer anchors these are exactly the pieces characterise cuts (section
    2.1.3), normalised by the same rule: the anchors are the trace's own points, not the RIPs'
    nominal positions.
    """
    anchors = np.asarray(anchors, dtype=np.float64)
    rows = []
    for segment in model.segments:
        u_start = 0.0 if segment.start_rip is None else float(anchors[segment.start_rip])
        u_end = float(demo.n_samples - 1) if segment.end_rip is None else float(anchors[segment.end_rip])
        t_start, p_start = interpolate(demo, u_start)
        t_end, p_end = interpolate(demo, u_end)
        inside = np.arange(int(np.floor(u_start)) + 1, int(np.ceil(u_end)))
        if u_end > u_start:
            times = np.concatenate([[t_start], demo.times[inside], [t_end]])
            points = np.vstack([p_start, demo.positions[inside], p_end])
        else:  # a piece of no duration (a RIP on the first or last sample)
            times, points = np.array([t_start]), p_start[None, :]
        frame = model.segment_frame(segment)
        rotation = None if frame is None else demo.fiducials[frame].rotation_at(np.array([t_start]))[0]
        norm = piece_normalisation(segment, p_start if segment.start_rip is not None else None,
                                   p_end if segment.end_rip is not None else None, rotation)
        rows.append((np.column_stack([times - t_start, norm.apply(points)]), norm))
    return rows


def segment_rows(model: BehaviourModel, demo: Demonstration, anchors: FloatArray) -> list[FloatArray]:
    """The rows of ``segment_pieces`` alone."""
    return [rows for rows, _ in segment_pieces(model, demo, anchors)]


def observed_mixture(mixture: GaussianMixture, kind: str, length: float) -> GaussianMixture:
    r"""The segment's mixture convolved with the log's measurement uncertainty: Sigma_k + diag(s_t^2, s_p^2).

    A log is observed through encoder steps, sensor noise and anchors placed to a sample, so it is
    scored under G * N(0, S), S = diag(OBSERVATION_TIME_STD^2, s_x^2, OBSERVATION_STD^2[, ...]), with
    s_x = OBSERVATION_STD / length on the x-axis of a FULL piece (normalised by its length, m) and
    OBSERVATION_STD on every axis of a TRANSLATE piece; the convolution of a Gaussian mixture with a
    Gaussian adds the covariances. Without it, components fitted 10 um thin (a line on the paper,
    where z never changes) turn one encoder step or a 1 mm shift of an anchor into tens of nats.
    """
    noise = np.diag(_observation_variances(mixture.n_features, kind, length))
    return GaussianMixture(weights=mixture.weights, means=mixture.means,
                           covariances=mixture.covariances + noise[None, :, :])


def observed_log_density(rows: FloatArray, mixture: GaussianMixture, kind: str, length: float) -> FloatArray:
    """``log_density(rows, observed_mixture(mixture, kind, length))`` without building the mixture.

    The model's mixture was validated when it was loaded, and Sigma_k + S stays positive definite, so
    scoring skips the GaussianMixture checks and caches: one batched Cholesky factor and inverse per
    (piece, segment), the per-pair cost that dominated recognition (docs/design.md, "Speed").
    """
    d = mixture.n_features
    covariances = mixture.covariances.copy()
    diagonal = np.arange(d)
    covariances[:, diagonal, diagonal] += _observation_variances(d, kind, length)
    cholesky = np.linalg.cholesky(covariances)
    precision = np.tril(np.linalg.inv(cholesky))                                    # L_k^{-1}
    log_dets = 2.0 * np.log(np.diagonal(cholesky, axis1=1, axis2=2)).sum(axis=1)
    k = mixture.n_components
    white = precision.reshape(k * d, d) @ np.asarray(rows, dtype=np.float64).T
    white -= np.matmul(precision, mixture.means[:, :, None]).reshape(k * d, 1)
    white *= white
    log_weights = np.full(k, -np.inf)
    np.log(mixture.weights, out=log_weights, where=mixture.weights > 0)
    # the operations of gmm.log_density in its order, so the scores are bit-identical to it
    values = log_weights[:, None] + -0.5 * ((d * LOG_2PI) + log_dets[:, None] + white.reshape(k, d, -1).sum(axis=1))
    peak = values.max(axis=0)
    peak = np.where(np.isfinite(peak), peak, 0.0)
    return peak + np.log(np.exp(values - peak).sum(axis=0))


def _observation_variances(n_features: int, kind: str, length: float) -> FloatArray:
    """diag(S) of ``observed_mixture``: time, then space (x of a FULL piece in units of its length)."""
    variances = np.full(n_features, OBSERVATION_STD**2)
    variances[0] = OBSERVATION_TIME_STD**2
    if kind != TRANSLATE:
        variances[1] = (OBSERVATION_STD / length) ** 2
    return variances


# ------------------------------------------------------------------------------- scoring, the fast way
#
# score_demonstration does what the functions above describe (place_rips, match_costs,
# ordered_assignment, refine_matches, segment_pieces, observed_log_density) with the per-RIP and
# per-segment loops vectorised, and its per-model constants kept with the model: the per-pair cost
# was numpy call overhead on arrays of a few elements (docs/design.md, "Speed"). The formulas and
# their order are the same; tests check its scores against the step functions and against scipy.


@dataclass(frozen=True, eq=False)
class _ModelConstants:
    """What scoring needs of a model, gathered once per model object (not per log)."""

    spreads: FloatArray           # (n_rips,) effective_spread
    time_spreads: FloatArray      # (n_rips,) max(time_spread, TIME_SPREAD_FLOOR)
    normalised_times: FloatArray  # (n_rips,)
    starts: tuple[int | None, ...]
    ends: tuple[int | None, ...]
    frames: tuple[str | None, ...]
    component_slices: tuple[slice, ...]   # each segment's components in the stacked arrays
    log_weights: FloatArray       # (K,) all segments' components stacked
    means: FloatArray             # (K, d + 1)
    covariances: FloatArray       # (K, d + 1, d + 1)
    base_variances: FloatArray    # (K, d + 1) diag(S) without a FULL piece's length
    component_segments: np.ndarray  # (K,) the segment of each component
    has_start: np.ndarray         # (S,) bool: the segment starts at a RIP
    reference_lists: tuple[list[float], ...]  # each segment's roll reference (world up if it has none)
    full_indices: tuple[int, ...]  # FULL segments with both RIPs, in the world's axes
    identity_maps: FloatArray     # (S, d, d) identities
    displacements: tuple[tuple[str, ...], FloatArray] | None  # every RIP a world displacement: fiducials, offsets
    object_frame_segments: tuple[int, ...]  # segments normalised in an object's frame


_CONSTANTS: weakref.WeakKeyDictionary[BehaviourModel, _ModelConstants] = weakref.WeakKeyDictionary()


def _constants(model: BehaviourModel) -> _ModelConstants:
    known = _CONSTANTS.get(model)
    if known is not None:
        return known
    mixtures = [segment.mixture for segment in model.segments]
    bounds = np.cumsum([0] + [mixture.n_components for mixture in mixtures])
    weights = np.concatenate([mixture.weights for mixture in mixtures])
    log_weights = np.full(len(weights), -np.inf)
    np.log(weights, out=log_weights, where=weights > 0)
    n_features = model.n_dims + 1
    base = np.vstack([np.tile(_observation_variances(n_features, TRANSLATE, 1.0), (m.n_components, 1))
                      for m in mixtures])
    frames = tuple(model.segment_frame(segment) for segment in model.segments)
    full_segments = [segment.kind != TRANSLATE and segment.start_rip is not None and segment.end_rip is not None
                     and frame is None for segment, frame in zip(model.segments, frames, strict=True)]
    constants = _ModelConstants(
        spreads=np.array([effective_spread(rip) for rip in model.rips]),
        time_spreads=np.array([max(float(rip.time_spread), TIME_SPREAD_FLOOR) for rip in model.rips]),
        normalised_times=np.array([float(rip.normalised_time) for rip in model.rips]),
        starts=tuple(segment.start_rip for segment in model.segments),
        ends=tuple(segment.end_rip for segment in model.segments),
        frames=frames,
        component_slices=tuple(slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)),
        log_weights=log_weights,
        means=np.concatenate([mixture.means for mixture in mixtures]),
        covariances=np.concatenate([mixture.covariances for mixture in mixtures]),
        base_variances=base,
        component_segments=np.repeat(np.arange(len(mixtures)), np.diff(bounds)),
        has_start=np.array([segment.start_rip is not None for segment in model.segments]),
        reference_lists=tuple((UP if segment.reference is None else segment.reference).tolist()
                              for segment in model.segments),
        full_indices=tuple(int(s) for s in np.flatnonzero(full_segments)),
        displacements=((tuple(rip.fiducials[0] for rip in model.rips), np.array([rip.offset for rip in model.rips]))
                       if model.rips and all(rip.kind == DISPLACEMENT and rip.frame == WORLD for rip in model.rips)
                       else None),
        identity_maps=np.broadcast_to(np.eye(model.n_dims), (len(mixtures), model.n_dims, model.n_dims)).copy(),
        object_frame_segments=tuple(s for s, frame in enumerate(frames) if frame is not None))
    _CONSTANTS[model] = constants
    return constants


_LOG_VIEWS: weakref.WeakKeyDictionary[Demonstration, tuple[FloatArray, FloatArray]] = weakref.WeakKeyDictionary()


def _log_view(demo: Demonstration) -> tuple[FloatArray, FloatArray]:
    """What every model's scoring of a log shares: its positions by axis (d, n), contiguous, and its
    normalised times t / T (n,); made once per log."""
    known = _LOG_VIEWS.get(demo)
    if known is None:
        known = (np.ascontiguousarray(demo.positions.T), demo.times / demo.duration)
        _LOG_VIEWS[demo] = known
    return known


_MEDIAN_SPEEDS: weakref.WeakKeyDictionary[Demonstration, float] = weakref.WeakKeyDictionary()


def _median_speed(demo: Demonstration) -> float:
    """rips.median_speed of a log, once per log (every model's diagnosis of it may ask)."""
    known = _MEDIAN_SPEEDS.get(demo)
    if known is None:
        known = _MEDIAN_SPEEDS[demo] = median_speed(demo)
    return known


def _rip_positions(model: BehaviourModel, demo: Demonstration) -> FloatArray:
    """``place_rips``, as a broadcast view of one position per RIP when every fiducial is fixed."""
    tracks = demo.fiducials
    if not all(len(tracks[name].times) == 1 for name in model.required_fiducials):
        return place_rips(model, demo)
    constants = _constants(model)
    if constants.displacements is not None:  # x_j + offset for every RIP (eq. 2): one sum
        names, offsets = constants.displacements
        located = np.array([tracks[name].positions[0] for name in names]) + offsets
        return np.broadcast_to(located[:, None, :], (len(model.rips), demo.n_samples, demo.n_dims))
    poses = {name: tracks[name].positions[0] for name in model.required_fiducials}
    turns = {name: tracks[name].orientations[0] for name in model.required_fiducials
             if tracks[name].orientations is not None}
    located = np.array([rip.locate({name: poses[name] for name in rip.fiducials},
                                   {name: turns[name] for name in rip.fiducials if name in turns})
                        for rip in model.rips])
    return np.broadcast_to(located[:, None, :], (len(model.rips), demo.n_samples, demo.n_dims))


def _refine(positions: FloatArray, targets: FloatArray, matched: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """``refine_matches`` for every RIP at once: targets (n_rips, d) are the RIPs at their matches."""
    last = len(positions) - 1
    here = positions[matched]
    offset = targets - here
    best = np.sqrt((offset * offset).sum(axis=1))
    best_u = matched.astype(np.float64)
    sides = np.array([[-1], [1]])  # the earlier neighbour first, as refine_matches
    neighbours = matched + sides                                   # (2, n_rips)
    steps = positions[np.minimum(np.maximum(neighbours, 0), last)] - here   # (2, n_rips, d)
    length2 = (steps * steps).sum(axis=2)
    valid = (neighbours >= 0) & (neighbours <= last) & (length2 != 0.0)
    fractions = np.minimum(np.maximum((offset * steps).sum(axis=2) / np.where(valid, length2, 1.0), 0.0), 0.5)
    gaps = here + fractions[:, :, None] * steps - targets
    distances = np.sqrt((gaps * gaps).sum(axis=2))
    for side in range(2):
        better = valid[side] & (distances[side] < best)
        best = np.where(better, distances[side], best)
        best_u = np.where(better, matched + fractions[side] * sides[side], best_u)
    return best_u, best

def _interpolate(demo: Demonstration, u: FloatArray) -> tuple[FloatArray, FloatArray]:
    """``interpolate`` at every u (k,): times (k,) and positions (k, d)."""
    i = np.minimum(np.floor(u).astype(np.int64), demo.n_samples - 2)
    fraction = u - i
    times, positions = demo.times, demo.positions
    return (times[i] + fraction * (times[i + 1] - times[i]),
            positions[i] + fraction[:, None] * (positions[i + 1] - positions[i]))


def score_demonstration(model: BehaviourModel, demo: Demonstration) -> Score:
    """Score a log under a model: match RIPs, cut, normalise (2.1.3), and evaluate eq. 6 per sample.

    The cost is O(n_samples * (n_rips + n_components)) per model, in a fixed number of array
    operations per RIP-free step and a few per segment.
    """
    constants = _constants(model)
    distances, matched, anchors, anchor_distances = _match(model, demo, constants)
    rip_matches, rip_log_likelihoods = _rip_matches(model, demo, constants, matched, anchors, anchor_distances)
    pieces = _pieces(model, demo, constants, anchors)
    raw = _piece_log_densities(constants, pieces)
    sample_term, segment_scores, off_model = _sample_term(raw, pieces)
    rip_term = float(np.mean(rip_log_likelihoods)) if rip_matches else 0.0
    durations = pieces.durations
    return Score(log_likelihood=sample_term + rip_term, sample_log_likelihood=sample_term,
                 rip_log_likelihood=rip_term, segment_scores=segment_scores, segment_durations=durations,
                 segment_off_model=off_model, rip_matches=rip_matches, n_samples=demo.n_samples,
                 diagnosis=diagnose(model, demo, distances, rip_matches, off_model, durations))


def _match(model: BehaviourModel, demo: Demonstration,
           constants: _ModelConstants) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray]:
    """match_costs, ordered_assignment and refine_matches for every RIP at once:
    (distances (n_rips, n), matched samples, refined anchors, their distances)."""
    check_log(model, demo)
    placed = _rip_positions(model, demo)
    d = demo.n_dims
    columns, tau = _log_view(demo)
    if placed.strides[1] == 0:  # fixed RIPs: one position each, the sum of squares per axis
        located = placed[:, 0, :]
        squared = (columns[0] - located[:, 0, None]) ** 2
        for axis in range(1, d):
            squared += (columns[axis] - located[:, axis, None]) ** 2
    else:
        difference = demo.positions[None, :, :] - placed
        squared = (difference * difference).sum(axis=2)
    distances = np.sqrt(squared)
    # match_costs' cost; softmin(a, cap) is min(a, cap) within e^-40 where |a - cap| >= 40, so the
    # logarithms are only taken near the cap
    spatial = squared * (0.5 * d / constants.spreads**2)[:, None]
    cap = 0.5 * d * MATCH_CAP_SPREADS**2
    costs = np.minimum(spatial, cap)
    near = np.abs(spatial - cap) < 40.0
    costs[near] = -np.logaddexp(-spatial[near], -cap)
    costs += 0.5 * ((tau - constants.normalised_times[:, None]) / constants.time_spreads[:, None]) ** 2
    matched, _ = ordered_assignment(costs)
    anchors, anchor_distances = _refine(demo.positions, placed[np.arange(len(matched)), matched], matched)
    return distances, matched, anchors, anchor_distances


def _sample_term(raw: FloatArray, pieces: _Pieces) -> tuple[float, FloatArray, FloatArray]:
    """The time-weighted mean of the floored log-densities over every piece, each segment's mean,
    and each segment's share of samples at the floor."""
    values = np.maximum(raw, LOG_DENSITY_FLOOR)
    weighted = np.add.reduceat(pieces.weights * values, pieces.offsets)
    totals = np.add.reduceat(pieces.weights, pieces.offsets)
    off_model = np.add.reduceat((raw <= LOG_DENSITY_FLOOR).astype(np.float64), pieces.offsets) / pieces.counts
    weighted_sum, weight_total = 0.0, 0.0
    for part, total in zip(weighted.tolist(), totals.tolist(), strict=True):
        weighted_sum += part
        weight_total += total
    sample_term = weighted_sum / weight_total if weight_total > 0 else LOG_DENSITY_FLOOR
    return sample_term, weighted / totals, off_model


def _rip_matches(model: BehaviourModel, demo: Demonstration, constants: _ModelConstants, matched: np.ndarray,
                 anchors: FloatArray, distances: FloatArray) -> tuple[tuple[RipMatch, ...], FloatArray]:
    times, _ = _interpolate(demo, anchors)
    spreads = constants.spreads
    log_likelihoods = rip_log_density(distances, spreads, demo.n_dims)
    return tuple(RipMatch(rip=r, sample=sample, time=time, normalised_time=time / demo.duration,
                          distance=distance, spreads=distance / spread, log_likelihood=log_likelihood)
                 for r, (sample, time, distance, spread, log_likelihood) in enumerate(zip(
                     matched.tolist(), times.tolist(), distances.tolist(), spreads.tolist(),
                     log_likelihoods.tolist(), strict=True))), log_likelihoods


def _piece_frames(model: BehaviourModel, demo: Demonstration, constants: _ModelConstants, t_start: FloatArray,
                  p_start: FloatArray, p_end: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``piece_normalisation`` of every piece at once: origins (S, d), maps D R (S, d, d), and the
    length of each FULL piece (NaN for a piece shifted only)."""
    n_segments, d = len(model.segments), demo.n_dims
    origins = np.where(constants.has_start[:, None], p_start, p_end)
    maps = constants.identity_maps.copy()
    lengths = np.full(n_segments, np.nan)
    full, rotations = [], []
    starts, ends = p_start.tolist(), p_end.tolist()  # a few 3-vectors: floats beat array calls
    for s in constants.full_indices:
        direction = [b - a for a, b in zip(starts[s], ends[s], strict=True)]
        length = math.sqrt(sum(c * c for c in direction))
        if length >= normalisation.MIN_SEGMENT_LENGTH:  # else shifted only, as piece_normalisation
            x_axis = [c / length for c in direction]
            rotation = ([x_axis, [-x_axis[1], x_axis[0]]] if d == 2
                        else _rotation_onto_x(x_axis, constants.reference_lists[s]))
            rotation[0] = [c / length for c in rotation[0]]  # D R, D = diag(1 / length, 1[, 1])
            full.append(s)
            rotations.append(rotation)
            lengths[s] = length
    if full:
        maps[full] = rotations
    for s in constants.object_frame_segments:  # both RIPs in one object's frame: the general rule
        segment = model.segments[s]
        rotation = demo.fiducials[constants.frames[s]].rotation_at(t_start[s:s + 1])[0]
        norm = piece_normalisation(segment, p_start[s] if segment.start_rip is not None else None,
                                   p_end[s] if segment.end_rip is not None else None, rotation)
        scale = np.ones(d)
        scale[0] = 1.0 / norm.length
        origins[s], maps[s] = norm.origin, norm.rotation * scale[:, None]
        lengths[s] = norm.length if norm.kind != TRANSLATE else np.nan
    return origins, maps, lengths


def _rotation_onto_x(x: list[float], reference: list[float]) -> list[list[float]]:
    """``frames.rotation_onto_x`` of a unit direction with its reference, in Python floats."""
    for candidate in (reference, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]):
        along = x[0] * candidate[0] + x[1] * candidate[1] + x[2] * candidate[2]
        z = [candidate[i] - x[i] * along for i in range(3)]
        z_norm = math.sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
        if z_norm >= VERTICAL_TOLERANCE * math.sqrt(sum(c * c for c in candidate)):
            break
    return _frame_rows(x, z, z_norm, math.sqrt)


def _frame_rows(x: list[Any], z: list[Any], z_norm: Any, sqrt: Callable[[Any], Any]) -> list[list[Any]]:
    """The rows x, y, z of ``frames.rotation_onto_x`` from the unit direction x and the reference's part
    perpendicular to it, z of length z_norm, by axis: Python floats (``math.sqrt``) or arrays of many
    directions (``np.sqrt``) alike."""
    z = [c / z_norm for c in z]
    y = _cross3(z, x)
    y_norm = sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
    y = [c / y_norm for c in y]
    return [x, y, _cross3(x, y)]


def _cross3(a: list[Any], b: list[Any]) -> list[Any]:
    """a x b by axis, for floats or arrays."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


@dataclass(frozen=True, eq=False)
class _Pieces:
    """Every segment's piece of a log, concatenated in segment order (``segment_pieces`` at once)."""

    rows: FloatArray        # (M, d + 2): t from the piece's start, p - origin, 1
    offsets: np.ndarray     # (S,) each piece's first row
    counts: np.ndarray      # (S,) rows of each piece
    maps: FloatArray        # (S, d, d) D R of each piece
    lengths: FloatArray     # (S,) length of each FULL piece, NaN for a piece shifted only
    weights: FloatArray     # (M,) trapezoid_weights of each piece
    durations: FloatArray   # (S,) s


def _pieces(model: BehaviourModel, demo: Demonstration, constants: _ModelConstants, anchors: FloatArray) -> _Pieces:
    """Cut and normalise the log at the anchors: what every mixture of the model scores."""
    n = demo.n_samples
    n_segments = len(model.segments)
    ends_u = np.append(anchors, [0.0, float(n - 1)])  # index -2: the trace's start, -1: its end
    u_start = ends_u[[-2 if s is None else s for s in constants.starts]]
    u_end = ends_u[[-1 if e is None else e for e in constants.ends]]
    n_segments = len(u_start)
    ends_t, ends_p = _interpolate(demo, np.concatenate([u_start, u_end]))
    t_start, t_end, p_start, p_end = ends_t[:n_segments], ends_t[n_segments:], ends_p[:n_segments], ends_p[n_segments:]
    times, points = demo.times, demo.positions
    time_parts, point_parts, counts = [], [], []
    spans = zip(u_start.tolist(), u_end.tolist(), (np.floor(u_start).astype(np.int64) + 1).tolist(),
                np.ceil(u_end).astype(np.int64).tolist(), strict=True)
    for s, (u_first, u_last, first, stop) in enumerate(spans):
        if u_last > u_first:
            time_parts += [t_start[s:s + 1], times[first:stop], t_end[s:s + 1]]
            point_parts += [p_start[s:s + 1], points[first:stop], p_end[s:s + 1]]
            counts.append(max(stop - first, 0) + 2)
        else:  # a piece of no duration (a RIP on the first or last sample)
            time_parts.append(t_start[s:s + 1])
            point_parts.append(p_start[s:s + 1])
            counts.append(1)
    origins, maps, lengths = _piece_frames(model, demo, constants, t_start, p_start, p_end)
    counts_array = np.array(counts)
    offsets = np.concatenate([[0], np.cumsum(counts_array)[:-1]])
    t_rel = np.concatenate(time_parts) - np.repeat(t_start, counts_array)
    relative = np.concatenate(point_parts) - np.repeat(origins, counts_array, axis=0)
    rows = np.column_stack([t_rel, relative, np.ones(len(t_rel))])  # (t from the piece's start, p - origin, 1)
    weights, durations = _piece_weights(t_rel, offsets, counts_array)
    return _Pieces(rows=rows, offsets=offsets, counts=counts_array, maps=maps, lengths=lengths, weights=weights,
                   durations=durations)


def _piece_weights(t_rel: FloatArray, offsets: np.ndarray, counts: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """trapezoid_weights of every piece's concatenated times (no gap across pieces; a one-sample piece
    weighs 1) and each piece's duration."""
    gaps = np.diff(t_rel) / 2
    gaps[offsets[1:] - 1] = 0.0
    weights = np.zeros(len(t_rel))
    weights[:-1] += gaps
    weights[1:] += gaps
    weights[offsets[counts == 1]] = 1.0
    return weights, t_rel[offsets + counts - 1]


def _piece_log_densities(constants: _ModelConstants, pieces: _Pieces) -> FloatArray:
    """``observed_log_density`` of every piece's rows under its segment's mixture, concatenated (M,)."""
    rows, offsets, counts = pieces.rows, pieces.offsets, pieces.counts
    n_features = rows.shape[1] - 1
    whiten, norms = _whitening(constants, pieces)
    raw = np.empty(len(rows))
    for s, components in enumerate(constants.component_slices):
        k, o, m = components.stop - components.start, offsets[s], counts[s]
        white = whiten[components].reshape(k * n_features, n_features + 1) @ rows[o:o + m].T
        white *= white
        values = constants.log_weights[components, None] + -0.5 * (
            norms[components] + white.reshape(k, n_features, -1).sum(axis=1))
        if k == 1:  # logsumexp of one term is the term
            raw[o:o + m] = values[0]
            continue
        peak = values.max(axis=0)  # finite: the weights sum to 1, so some log weight is finite
        raw[o:o + m] = peak + np.log(np.exp(values - peak).sum(axis=0))
    return raw


def _whitening(constants: _ModelConstants, pieces: _Pieces) -> tuple[FloatArray, FloatArray]:
    """Each component's [L_k^-1 diag(1, D R) | -L_k^-1 mu_k] (K, d + 1, d + 2), which whitens a row
    (t, p - origin, 1) of its segment's piece, and its (d + 1) log 2 pi + log|Sigma_k + S| (K, 1)."""
    rows, offsets, lengths, maps = pieces.rows, pieces.offsets, pieces.lengths, pieces.maps
    n_segments, n_features = len(offsets), rows.shape[1] - 1
    variances = constants.base_variances.copy()
    full = ~np.isnan(lengths)  # a FULL piece: x in units of its length (_observation_variances)
    variances[full[constants.component_segments], 1] = ((OBSERVATION_STD / lengths) ** 2)[
        constants.component_segments][full[constants.component_segments]]
    covariances = constants.covariances.copy()
    diagonal = np.arange(n_features)
    covariances[:, diagonal, diagonal] += variances
    cholesky = np.linalg.cholesky(covariances)  # observed_log_density's, every segment's in one call
    precision = np.tril(np.linalg.inv(cholesky))
    log_dets = 2.0 * np.log(np.diagonal(cholesky, axis1=1, axis2=2)).sum(axis=1)
    piece_maps = np.zeros((n_segments, n_features, n_features))
    piece_maps[:, 0, 0] = 1.0
    piece_maps[:, 1:, 1:] = maps
    # [L_k^-1 diag(1, D R) | -L_k^-1 mu_k] applied to (t, p - origin, 1): the whitened rows in one product
    whiten = np.concatenate([precision @ piece_maps[constants.component_segments],
                             -np.matmul(precision, constants.means[:, :, None])], axis=2)
    return whiten, ((n_features * LOG_2PI) + log_dets)[:, None]


# ---------------------------------------------------------------------------------------- diagnosis

def rip_name(model: BehaviourModel, r: int) -> str:
    """``RIP 1 (ink_cup)``: the index users see in ``ripcli inspect`` plus the fiducial(s)."""
    return f"RIP {r} ({model.rips[r].label})"


def segment_name(model: BehaviourModel, s: int) -> str:
    segment = model.segments[s]
    start = "trace start" if segment.start_rip is None else f"RIP {segment.start_rip}"
    end = "trace end" if segment.end_rip is None else f"RIP {segment.end_rip}"
    return f"segment {s} ({start} -> {end})"


def _chance_hint(model: BehaviourModel, r: int, demo: Demonstration) -> str:
    """For a missed RIP that few demonstrations found in transit (rips.chance_alignment, with the log's
    own median speed standing in for theirs): say it may be a coincidence of those demonstrations."""
    n_demos = None if model.calibration is None else len(model.calibration.training_scores)
    speed = model.rips[r].speed
    if n_demos is None or n_demos >= TRANSIT_QUORUM or speed is None:
        return ""
    typical = _median_speed(demo)
    if not (typical > 0 and speed >= TRANSIT_SHARE * typical):
        return ""
    return (f"; the model's {n_demos} demonstrations passed it in transit, where paths often meet by chance "
            f"(characterise --transit-quorum {TRANSIT_QUORUM} drops such RIPs)")


def diagnose(model: BehaviourModel, demo: Demonstration, distances: FloatArray, matches: Sequence[RipMatch],
             off_model: FloatArray, durations: FloatArray) -> tuple[str, ...]:
    """Human reasons a log departs from the model, worst first.

    Order of severity: steps out of order (the root cause of the misses that follow: a RIP missed in
    the model's order that the trace passes at another time); missed RIPs, most spreads first;
    segments mostly off their mixture; segments of a very different duration.
    """
    reasons: list[str] = []
    n_rips = len(model.rips)
    spreads = [effective_spread(rip) for rip in model.rips]  # Python floats: a few numbers, many uses
    # Where the trace comes closest to each RIP ignoring order. A RIP missed in the model's order but
    # passed closely out of order says "wrong order", not "never went there".
    nearest_samples = np.argmin(distances, axis=1) if n_rips else np.zeros(0, dtype=np.int64)
    closest = distances[np.arange(n_rips), nearest_samples].tolist()
    nearest = nearest_samples.tolist()
    off_model, durations = np.asarray(off_model).tolist(), np.asarray(durations).tolist()
    hit = [m.spreads <= MISSED_SPREADS for m in matches]
    # Out of order: the matcher gave up on the RIP in order (beyond its cap) though the trace does pass it.
    out_of_order = {r for r in range(n_rips)
                    if matches[r].spreads > MATCH_CAP_SPREADS and closest[r] / spreads[r] <= MISSED_SPREADS}
    visit = {r: (matches[r].sample if hit[r] else int(nearest[r])) for r in range(n_rips)
             if hit[r] or r in out_of_order}
    inversions = [(a, b) for a in visit for b in visit
                  if a < b and visit[a] > visit[b] and (a in out_of_order or b in out_of_order)]
    for a, b in inversions[:MAX_ORDER_REASONS]:
        reasons.append(f"steps out of order: passes {rip_name(model, b)} at {demo.times[visit[b]]:.2f} s "
                       f"before {rip_name(model, a)} at {demo.times[visit[a]]:.2f} s")
    for m in sorted((m for m in matches if not hit[m.rip]), key=lambda m: -m.spreads):
        near = f"{closest[m.rip] * 1000:.0f} mm at {demo.times[nearest[m.rip]]:.2f} s"
        if closest[m.rip] / spreads[m.rip] > MISSED_SPREADS:
            reasons.append(f"missed {rip_name(model, m.rip)} by {closest[m.rip] * 1000:.0f} mm = "
                           f"{closest[m.rip] / spreads[m.rip]:.0f} spreads (the trace's closest approach)"
                           + _chance_hint(model, m.rip, demo))
        else:
            in_order = (f"missed {rip_name(model, m.rip)} in the model's order by "
                        f"{m.distance * 1000:.0f} mm = {m.spreads:.0f} spreads")
            reasons.append(f"{in_order} (passes within {near}, out of order)" if m.rip in out_of_order
                           else f"{in_order} (closest approach {near})")
    for m in matches:
        expected = model.rips[m.rip].normalised_time
        if m.spreads <= MISSED_SPREADS and abs(m.normalised_time - expected) > ORDER_SLACK:
            reasons.append(f"reached {rip_name(model, m.rip)} at {m.normalised_time:.0%} of the log; "
                           f"the model expects {expected:.0%}")
    for fraction, s in sorted(zip(off_model, range(len(off_model)), strict=True), reverse=True):
        if fraction >= OFF_MODEL_FRACTION:
            reasons.append(f"{segment_name(model, s)}: {fraction:.0%} of its samples lie off the mixture "
                           f"(density below {np.exp(LOG_DENSITY_FLOOR):.0e})")
    for s, (segment, duration) in enumerate(zip(model.segments, durations, strict=True)):
        if not segment.duration_mean / DURATION_RATIO <= duration <= segment.duration_mean * DURATION_RATIO:
            reasons.append(f"{segment_name(model, s)} lasted {duration:.2f} s; trained "
                           f"{segment.duration_mean:.2f} ± {segment.duration_std:.2f} s")
    return tuple(reasons)


# -------------------------------------------------------------------------------------- calibration

def scores_under_mixtures(model: BehaviourModel, demo: Demonstration,
                          mixture_sets: Sequence[Sequence[GaussianMixture]]) -> FloatArray:
    """``score_demonstration(model', demo).log_likelihood`` for each model' that is ``model`` with its
    segment mixtures replaced by one of ``mixture_sets`` (one mixture per segment each), shape (M,).

    The RIPs are the model's in every model', so matching them and cutting the log happen once:
    what calibration's training and leave-one-out scores of a demonstration share. Bit-identical
    to score_demonstration (the same functions).
    """
    constants = _constants(model)
    _, matched, anchors, anchor_distances = _match(model, demo, constants)
    rip_matches, rip_log_likelihoods = _rip_matches(model, demo, constants, matched, anchors, anchor_distances)
    rip_term = float(np.mean(rip_log_likelihoods)) if rip_matches else 0.0
    pieces = _pieces(model, demo, constants, anchors)
    scores = np.empty(len(mixture_sets))
    for m, mixtures in enumerate(mixture_sets):
        variant = replace(model, segments=tuple(replace(segment, mixture=mixture) for segment, mixture
                                                in zip(model.segments, mixtures, strict=True)), calibration=None)
        scores[m] = _sample_term(_piece_log_densities(_constants(variant), pieces), pieces)[0] + rip_term
    return scores


def calibrate(demos: Sequence[Demonstration], model: BehaviourModel, segments: Sequence[Segment],
              refit: Callable[[Segment, int], GaussianMixture], *,
              callback: Callable[[int, int], None] | None = None) -> Calibration:
    """Training and leave-one-out scores of the demonstrations a model was characterised from.

    segments : the Segment of each model segment (ripcli.characterise.segmentation), pieces in ``demos`` order
    refit(segment, index) : fits segment ``index``'s mixture to the given pieces (characterise's fit)
    callback(done, total) : called after each held-out demonstration (total = len(demos))
    Training score k = score_demonstration(model, demo_k). LOO score k = the same under the model whose
    segment mixtures were refitted without demo k's pieces; the RIPs are kept, so LOO measures how
    the mixtures generalise (a held-out demonstration that misses a RIP is a different behaviour).
    """
    if len(segments) != len(model.segments):
        raise ValueError(f"{len(segments)} segments given for a model with {len(model.segments)}.")
    if len(demos) < 2:
        raise DataError(f"calibration needs at least 2 demonstrations (leave-one-out), got {len(demos)}.")
    training, loo = [], []
    full = [segment_model.mixture for segment_model in model.segments]
    for k, demo in enumerate(demos):
        refitted = []
        for s, segment in enumerate(segments):
            if len(segment.pieces) != len(demos):
                raise ValueError(f"segment {s} has {len(segment.pieces)} pieces for "
                                 f"{len(demos)} demonstrations.")
            refitted.append(refit(replace(segment, pieces=segment.pieces[:k] + segment.pieces[k + 1:]), s))
        both = scores_under_mixtures(model, demo, (full, refitted))  # one matching for both scores
        training.append(float(both[0]))
        loo.append(float(both[1]))
        if callback is not None:
            callback(k + 1, len(demos))
    return Calibration(training_scores=np.array(training), loo_scores=np.array(loo))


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


# ----------------------------------------------------------------------------------------- decision

_THRESHOLDS: weakref.WeakKeyDictionary[Calibration, tuple[float, float]] = weakref.WeakKeyDictionary()


def _calibrated(calibration: Calibration) -> tuple[float, float]:
    """(default_threshold, threshold_scale) of a calibration, worked out once per model, not per log."""
    known = _THRESHOLDS.get(calibration)
    if known is None:
        known = _THRESHOLDS[calibration] = (default_threshold(calibration), threshold_scale(calibration))
    return known


def evaluate(model: BehaviourModel, score: Score, threshold: float | None = None,
             index: int = 0) -> ModelResult:
    """A score against a model's threshold (its default from calibration unless ``threshold`` is given)."""
    if threshold is None:
        if model.calibration is None:
            raise DataError(f"model {model.name!r} has no calibration to set a threshold from; "
                            "pass --threshold or re-run characterise.")
        threshold = _calibrated(model.calibration)[0]
    scale = _calibrated(model.calibration)[1] if model.calibration is not None else SCALE_FLOOR
    margin = (score.log_likelihood - threshold) / scale
    return ModelResult(model_index=index, model_name=model.name, score=score, threshold=float(threshold),
                       scale=scale, margin=float(margin), recognised=bool(score.log_likelihood >= threshold))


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
    why = best.score.diagnosis[0] if best.score.diagnosis else (
        f"log-likelihood {best.score.log_likelihood:.2f} below threshold {best.threshold:.2f}")
    return Decision(results=ranked, winner=None, label="unknown",
                    reason=f"no model clears its threshold; closest {best.model_name!r}: {why}")


def recognise_log(demo: Demonstration, models: Sequence[BehaviourModel],
                  thresholds: Sequence[float | None] | None = None) -> Decision:
    """Score one log under every model and decide which (if any) it is an instance of."""
    thresholds = [None] * len(models) if thresholds is None else list(thresholds)
    if len(thresholds) != len(models):
        raise ValueError(f"{len(thresholds)} thresholds for {len(models)} models.")
    results = [evaluate(model, score, threshold, index) for index, (model, score, threshold)
               in enumerate(zip(models, score_demonstrations(models, demo), thresholds, strict=True))]
    return decide(results)


# ------------------------------------------------------------------ scoring one log under many models
#
# score_demonstrations is score_demonstration for every model of a list on one log, with the
# per-RIP and per-segment arrays of all the models stacked: one array operation where the per-pair
# path makes one per model (the per-pair cost was numpy call overhead on a few thousand numbers,
# and a recognise run scores every log under every model). The arithmetic of each element is the
# per-pair path's, in its order; tests check the scores against score_demonstration.


@dataclass(frozen=True, eq=False)
class _BatchConstants:
    """The _ModelConstants of several models, stacked: RIPs (R), segments (S) and components (K)."""

    models: tuple[BehaviourModel, ...]
    n_rips: np.ndarray            # (B,) RIPs of each model
    rip_bounds: np.ndarray        # (B + 1,) each model's RIPs in the stacked arrays
    segment_bounds: np.ndarray    # (B + 1,) each model's segments
    rip_model: np.ndarray         # (R,) the model of each RIP
    rip_rank: np.ndarray          # (R,) its index in its model
    spreads: FloatArray           # (R,) effective_spread
    time_spreads: FloatArray      # (R,)
    normalised_times: FloatArray  # (R,)
    starts: np.ndarray            # (S,) stacked RIP index of each segment's start; R: the trace's start
    ends: np.ndarray              # (S,) ... of its end; R + 1: the trace's end
    has_start: np.ndarray         # (S,) bool
    full_indices: np.ndarray      # FULL segments with both RIPs (world axes), stacked indices
    references: FloatArray        # (len(full_indices), 3) their roll references (world up if none)
    identity_maps: FloatArray     # (S, d, d)
    component_slices: tuple[slice, ...]  # the fields _piece_log_densities reads, stacked
    log_weights: FloatArray
    means: FloatArray
    covariances: FloatArray
    base_variances: FloatArray
    component_segments: np.ndarray
    required_fiducials: tuple[str, ...]
    displaced_rips: np.ndarray    # stacked indices of the RIPs of models whose RIPs are all world displacements
    displaced_from: np.ndarray    # the fiducial (in required_fiducials) each is displaced from
    displacements: FloatArray     # (len(displaced_rips), d) their offsets (eq. 2)
    placed_alone: tuple[int, ...]  # the other models: each places its RIPs itself (_rip_positions)
    padding: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    #                             (model, rank) of the DP's rows past each model's last RIP
    workspace: threading.local = field(default_factory=threading.local)  # _workspace's arrays, per thread


def _batchable(model: BehaviourModel) -> bool:
    """Scored in a batch: models with RIPs and no segment normalised in an object's frame (those
    take score_demonstration's general rule)."""
    return bool(model.rips) and not _constants(model).object_frame_segments


def _batch_constants(models: tuple[BehaviourModel, ...]) -> _BatchConstants:
    parts = [_constants(model) for model in models]
    n_rips = np.array([len(model.rips) for model in models])
    n_segments = np.array([len(model.segments) for model in models])
    rip_bounds = np.concatenate([[0], np.cumsum(n_rips)])
    segment_bounds = np.concatenate([[0], np.cumsum(n_segments)])
    n_total = int(rip_bounds[-1])
    starts, ends, full, references = [], [], [], []
    for b, constants in enumerate(parts):
        offset = int(rip_bounds[b])
        starts += [n_total if s is None else offset + s for s in constants.starts]
        ends += [n_total + 1 if e is None else offset + e for e in constants.ends]
        full += [int(segment_bounds[b]) + s for s in constants.full_indices]
        references += [constants.reference_lists[s] for s in constants.full_indices]
    required = tuple(sorted({name for model in models for name in model.required_fiducials}))
    displaced = [b for b, c in enumerate(parts) if c.displacements is not None]
    displaced_rips = [np.arange(rip_bounds[b], rip_bounds[b + 1]) for b in displaced]
    displaced_from = [required.index(name) for b in displaced for name in parts[b].displacements[0]]
    component_bounds = np.concatenate([[0], np.cumsum([len(c.log_weights) for c in parts])])
    segment_components = [c.component_slices for c in parts]
    return _BatchConstants(
        models=models, n_rips=n_rips, rip_bounds=rip_bounds, segment_bounds=segment_bounds,
        rip_model=np.repeat(np.arange(len(models)), n_rips),
        rip_rank=np.concatenate([np.arange(n) for n in n_rips]),
        spreads=np.concatenate([c.spreads for c in parts]),
        time_spreads=np.concatenate([c.time_spreads for c in parts]),
        normalised_times=np.concatenate([c.normalised_times for c in parts]),
        starts=np.array(starts, dtype=np.int64), ends=np.array(ends, dtype=np.int64),
        has_start=np.concatenate([c.has_start for c in parts]),
        full_indices=np.array(full, dtype=np.int64),
        references=np.array(references, dtype=np.float64).reshape(len(full), -1),
        identity_maps=np.concatenate([c.identity_maps for c in parts]),
        component_slices=tuple(slice(int(k0) + s.start, int(k0) + s.stop)
                               for k0, slices in zip(component_bounds[:-1], segment_components, strict=True)
                               for s in slices),
        log_weights=np.concatenate([c.log_weights for c in parts]),
        means=np.concatenate([c.means for c in parts]),
        covariances=np.concatenate([c.covariances for c in parts]),
        base_variances=np.concatenate([c.base_variances for c in parts]),
        component_segments=np.concatenate([c.component_segments + int(s0)
                                           for c, s0 in zip(parts, segment_bounds[:-1], strict=True)]),
        required_fiducials=required,
        displaced_rips=np.concatenate([np.zeros(0, dtype=np.int64), *displaced_rips]),
        displaced_from=np.array(displaced_from, dtype=np.int64),
        displacements=np.concatenate([np.zeros((0, models[0].n_dims)),
                                      *(parts[b].displacements[1] for b in displaced)]),
        placed_alone=tuple(b for b, c in enumerate(parts) if c.displacements is None),
        padding=tuple(np.nonzero(np.arange(n_rips.max()) >= n_rips[:, None])))


BATCH_ELEMENTS = 2_000_000  # RIPs x samples of one batch at most (its (R, n) arrays are 16 MB): memory
#                            stays bounded however long the log; 30 models of 6 RIPs over 10^4 samples fit
_RECENT: dict[tuple[int, ...], Any] = {}  # the batches of the last list of models (a run scores every log
#                                          under one list), kept until another list comes; () -> its ids


def _batches(models: tuple[BehaviourModel, ...], n_samples: int) -> list[tuple[_BatchConstants, list[int]]]:
    """The models in batches of at most BATCH_ELEMENTS RIP-samples (one model at least), each
    with its stacked constants (made once per group of model objects) and its members' positions."""
    rips = 2 ** max(0, int(math.log2(max(BATCH_ELEMENTS // max(n_samples, 1), 1))))  # few groupings, so
    #                                                                               few stacked constants
    groups, current, count = [], [], 0
    for m, model in enumerate(models):
        if current and count + len(model.rips) > rips:
            groups.append(current)
            current, count = [], 0
        current.append(m)
        count += len(model.rips)
    if current:
        groups.append(current)
    if _RECENT.get(()) != tuple(map(id, models)):  # another list of models: forget the last one's
        _RECENT.clear()
        _RECENT[()] = tuple(map(id, models))
    out = []
    for group in groups:
        key = tuple(id(models[m]) for m in group)
        batch = _RECENT.get(key)
        if batch is None or any(a is not models[m] for a, m in zip(batch.models, group, strict=True)):
            batch = _RECENT[key] = _batch_constants(tuple(models[m] for m in group))
        out.append((batch, group))
    return out


def score_demonstrations(models: Sequence[BehaviourModel], demo: Demonstration) -> list[Score]:
    """``[score_demonstration(model, demo) for model in models]``, every model's steps in one batch.

    Raises what score_demonstration raises for the first model that cannot score the log
    (``check_log``). A model normalising a segment in an object's frame, and every model when the
    log's fiducials move, is scored by score_demonstration itself.
    """
    models = tuple(models)
    for model in models:
        check_log(model, demo)
    batched = [m for m, model in enumerate(models) if _batchable(model)]
    scores: list[Score | None] = [None] * len(models)
    for batch, members in _batches(tuple(models[m] for m in batched), demo.n_samples):
        if all(len(demo.fiducials[name].times) == 1 for name in batch.required_fiducials):
            for m, score in zip(members, _score_batch(batch, demo), strict=True):
                scores[batched[m]] = score
    return [score_demonstration(model, demo) if score is None else score
            for model, score in zip(models, scores, strict=True)]


def _score_batch(batch: _BatchConstants, demo: Demonstration) -> list[Score]:
    """score_demonstration of every model of the batch (fixed fiducials, checked logs)."""
    located = np.empty((int(batch.rip_bounds[-1]), demo.n_dims))  # each RIP's one position (fixed fiducials)
    if len(batch.displaced_rips):  # x_j + offset (eq. 2), as _rip_positions, for every such model at once
        fiducials = np.array([demo.fiducials[name].positions[0] for name in batch.required_fiducials])
        located[batch.displaced_rips] = fiducials[batch.displaced_from] + batch.displacements
    for b in batch.placed_alone:
        located[batch.rip_bounds[b]:batch.rip_bounds[b + 1]] = _rip_positions(batch.models[b], demo)[:, 0, :]
    distances, matched, anchors, anchor_distances = _match_batch(batch, demo, located)
    times, _ = _interpolate(demo, anchors)
    rip_log_likelihoods = rip_log_density(anchor_distances, batch.spreads, demo.n_dims)
    pieces = _pieces_batch(batch, demo, anchors)
    raw = _piece_log_densities_batch(batch, pieces)
    values = np.maximum(raw, LOG_DENSITY_FLOOR)
    weighted = np.add.reduceat(pieces.weights * values, pieces.offsets)
    totals = np.add.reduceat(pieces.weights, pieces.offsets)
    off_model = np.add.reduceat((raw <= LOG_DENSITY_FLOOR).astype(np.float64), pieces.offsets) / pieces.counts
    segment_scores = weighted / totals
    weighted_list, totals_list = weighted.tolist(), totals.tolist()
    columns = (matched.tolist(), times.tolist(), anchor_distances.tolist(), batch.spreads.tolist(),
               rip_log_likelihoods.tolist())
    scores = []
    for b, model in enumerate(batch.models):
        r0, r1 = int(batch.rip_bounds[b]), int(batch.rip_bounds[b + 1])
        s0, s1 = int(batch.segment_bounds[b]), int(batch.segment_bounds[b + 1])
        rip_matches = tuple(RipMatch(rip=r - r0, sample=sample, time=time, normalised_time=time / demo.duration,
                                     distance=distance, spreads=distance / spread, log_likelihood=log_likelihood)
                            for r, sample, time, distance, spread, log_likelihood in zip(
                                range(r0, r1), *(column[r0:r1] for column in columns), strict=True))
        weighted_sum, weight_total = 0.0, 0.0  # _sample_term's sum, in its order
        for part, total in zip(weighted_list[s0:s1], totals_list[s0:s1], strict=True):
            weighted_sum += part
            weight_total += total
        sample_term = weighted_sum / weight_total if weight_total > 0 else LOG_DENSITY_FLOOR
        rip_term = float(np.mean(rip_log_likelihoods[r0:r1]))
        durations = pieces.durations[s0:s1]
        scores.append(Score(
            log_likelihood=sample_term + rip_term, sample_log_likelihood=sample_term, rip_log_likelihood=rip_term,
            segment_scores=segment_scores[s0:s1], segment_durations=durations, segment_off_model=off_model[s0:s1],
            rip_matches=rip_matches, n_samples=demo.n_samples,
            diagnosis=diagnose(model, demo, distances[r0:r1], rip_matches, off_model[s0:s1], durations)))
    return scores


def _match_batch(batch: _BatchConstants, demo: Demonstration,
                 located: FloatArray) -> tuple[FloatArray, np.ndarray, FloatArray, FloatArray]:
    """_match for every RIP of every model: the costs stacked (R, n), the dynamic programme of
    ordered_assignment run for every model at once (padded to the most RIPs), then _refine."""
    d, n = demo.n_dims, demo.n_samples
    n_rips, n_models, most = len(located), len(batch.models), int(batch.n_rips.max())
    columns, tau = _log_view(demo)
    squared, work, distances, costs = (_workspace(batch, name, (n_rips, n))
                                       for name in ("squared", "work", "distances", "costs"))
    np.square(np.subtract(columns[0], located[:, 0, None], out=squared), out=squared)
    for axis in range(1, d):
        np.square(np.subtract(columns[axis], located[:, axis, None], out=work), out=work)
        squared += work
    np.sqrt(squared, out=distances)
    spatial = np.multiply(squared, (0.5 * d / batch.spreads**2)[:, None], out=squared)
    cap = 0.5 * d * MATCH_CAP_SPREADS**2
    np.minimum(spatial, cap, out=costs)
    near = np.flatnonzero(np.abs(np.subtract(spatial, cap, out=work), out=work) < 40.0)  # a few %
    costs.reshape(-1)[near] = -np.logaddexp(-spatial.reshape(-1)[near], -cap)
    prior = np.subtract(tau, batch.normalised_times[:, None], out=work)
    prior /= batch.time_spreads[:, None]
    np.square(prior, out=prior)
    prior *= 0.5
    costs += prior
    totals = _workspace(batch, "totals", (n_models, most, n))  # F_r(i) of ordered_assignment, RIP r of every model
    totals[batch.rip_model, batch.rip_rank] = costs
    totals[batch.padding] = 0.0  # rows past a model's last RIP: never read, kept finite (no NaN warnings)
    for r in range(1, most):
        np.add(totals[:, r, 1:], np.minimum.accumulate(totals[:, r - 1], axis=1)[:, :-1], out=totals[:, r, 1:])
        totals[:, r, 0] = np.inf  # nothing strictly earlier
    indices = np.zeros((n_models, most), dtype=np.int64)
    end = np.full(n_models, n)
    every, samples = np.arange(n_models), np.arange(n)
    rows, row = totals.reshape(n_models * most, n), _workspace(batch, "row", (n_models, n))
    for k in range(most):  # the traceback: each model's k-th RIP from its last
        rank = batch.n_rips - 1 - k
        active = rank >= 0
        np.take(rows, every * most + np.maximum(rank, 0), axis=0, out=row)
        np.copyto(row, np.inf, where=samples >= end[:, None])
        found = n - 1 - np.argmin(row[:, ::-1], axis=1)  # the latest least F_r before end
        indices[every[active], rank[active]] = found[active]
        end = np.where(active, found, end)
    matched = indices[batch.rip_model, batch.rip_rank]
    anchors, anchor_distances = _refine(demo.positions, located, matched)
    return distances, matched, anchors, anchor_distances


def _piece_log_densities_batch(batch: _BatchConstants, pieces: _Pieces) -> FloatArray:
    """_piece_log_densities of every model's pieces: its whitening product per component (into one
    array), then the squares, sums and weights of every (component, row) pair in one pass each;
    only the log-sum-exp of a segment of several components is left per segment."""
    rows, offsets, counts = pieces.rows, pieces.offsets, pieces.counts
    n_features = rows.shape[1] - 1
    whiten, norms = _whitening(batch, pieces)  # type: ignore[arg-type]  # the fields it reads, stacked
    segments = batch.component_segments
    spans = counts[segments]                                   # rows each component scores
    starts = np.concatenate([[0], np.cumsum(spans)[:-1]])      # its first (component, row) pair
    white = _workspace(batch, "white", (n_features, int(spans.sum())))
    for c, (s, start, span) in enumerate(zip(segments.tolist(), starts.tolist(), spans.tolist(), strict=True)):
        np.matmul(whiten[c], rows[offsets[s]:offsets[s] + span].T, out=white[:, start:start + span])
    white *= white
    component = np.repeat(np.arange(len(segments)), spans)
    values = batch.log_weights[component] + -0.5 * (norms[component, 0] + white.sum(axis=0))
    raw = np.empty(len(rows))
    for components, o, m in zip(batch.component_slices, offsets.tolist(), counts.tolist(), strict=True):
        k, first = components.stop - components.start, int(starts[components.start])
        if k == 1:  # logsumexp of one term is the term
            raw[o:o + m] = values[first:first + m]
            continue
        terms = values[first:first + k * m].reshape(k, m)
        peak = terms.max(axis=0)  # finite: the weights sum to 1, so some log weight is finite
        raw[o:o + m] = peak + np.log(np.exp(terms - peak).sum(axis=0))
    return raw


def _workspace(batch: _BatchConstants, name: str, shape: tuple[int, ...]) -> FloatArray:
    """A contiguous float array of ``shape`` kept with the batch for the next log of this thread
    (threads scoring at once, as a Dask worker's, each have their own): the large per-log arrays
    are written in place, not allocated, which had the allocator return them to the system and
    fault them back in for every log (page faults were a third of the scoring time)."""
    size = math.prod(shape)
    buffers = batch.workspace.__dict__
    buffer = buffers.get(name)
    if buffer is None or len(buffer) < size:
        buffer = buffers[name] = np.empty(size)
    return buffer[:size].reshape(shape)


def _pieces_batch(batch: _BatchConstants, demo: Demonstration, anchors: FloatArray) -> _Pieces:
    """_pieces of every model: the rows of each piece gathered by index from the log's samples and
    its interpolated anchor points."""
    n = demo.n_samples
    ends_u = np.append(anchors, [0.0, float(n - 1)])
    u_start, u_end = ends_u[batch.starts], ends_u[batch.ends]
    n_segments = len(u_start)
    ends_t, ends_p = _interpolate(demo, np.concatenate([u_start, u_end]))
    t_start, t_end, p_start, p_end = ends_t[:n_segments], ends_t[n_segments:], ends_p[:n_segments], ends_p[n_segments:]
    first = np.floor(u_start).astype(np.int64) + 1
    stop = np.ceil(u_end).astype(np.int64)
    spanned = u_end > u_start
    counts = np.where(spanned, np.maximum(stop - first, 0) + 2, 1)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    # the log's samples, then each piece's start point, then its end point
    index = np.arange(int(counts.sum())) - np.repeat(offsets - first + 1, counts)
    segments = np.arange(n_segments)
    index[offsets] = n + segments
    index[(offsets + counts - 1)[spanned]] = n + n_segments + segments[spanned]
    times = np.concatenate([demo.times, t_start, t_end])
    points = np.concatenate([demo.positions, p_start, p_end])
    origins, maps, lengths = _piece_frames_batch(batch, demo, p_start, p_end)
    t_rel = times[index] - np.repeat(t_start, counts)
    rows = _workspace(batch, "rows", (len(t_rel), demo.n_dims + 2))  # (t, p - origin, 1), in place
    rows[:, 0] = t_rel
    np.subtract(points[index], np.repeat(origins, counts, axis=0), out=rows[:, 1:-1])
    rows[:, -1] = 1.0
    weights, durations = _piece_weights(t_rel, offsets, counts)
    return _Pieces(rows=rows, offsets=offsets, counts=counts, maps=maps, lengths=lengths, weights=weights,
                   durations=durations)


def _piece_frames_batch(batch: _BatchConstants, demo: Demonstration, p_start: FloatArray,
                        p_end: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """_piece_frames of every segment at once (no object frames): the same float operations, by axis."""
    d = demo.n_dims
    origins = np.where(batch.has_start[:, None], p_start, p_end)
    maps = batch.identity_maps.copy()
    lengths = np.full(len(origins), np.nan)
    full = batch.full_indices
    if not len(full):
        return origins, maps, lengths
    direction = p_end[full] - p_start[full]
    c = [direction[:, i] for i in range(d)]
    squares = c[0] * c[0]
    for i in range(1, d):
        squares = squares + c[i] * c[i]
    length = np.sqrt(squares)
    kept = length >= normalisation.MIN_SEGMENT_LENGTH  # else shifted only, as piece_normalisation
    with np.errstate(divide="ignore", invalid="ignore"):  # the pieces too short to rotate are dropped below
        x = [ci / length for ci in c]
        rows = [x, [-x[1], x[0]]] if d == 2 else _rotations_onto_x(x, batch.references)
        rows[0] = [xi / length for xi in rows[0]]  # D R, D = diag(1 / length, 1[, 1])
    rotation = np.stack([np.stack(row, axis=1) for row in rows], axis=1)  # (F, d, d)
    maps[full[kept]] = rotation[kept]
    lengths[full[kept]] = length[kept]
    return origins, maps, lengths


def _rotations_onto_x(x: list[FloatArray], references: FloatArray) -> list[list[FloatArray]]:
    """_rotation_onto_x of many unit directions (by axis), each with its reference."""
    n = len(x[0])
    candidates = (references, np.tile([0.0, 0.0, 1.0], (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1)))
    chosen = [np.zeros(n) for _ in range(4)]  # z and |z| of the first candidate far enough from x
    settled = np.zeros(n, dtype=bool)
    for number, candidate in enumerate(candidates):
        cand = [candidate[:, i] for i in range(3)]
        along = x[0] * cand[0] + x[1] * cand[1] + x[2] * cand[2]
        z = [cand[i] - x[i] * along for i in range(3)]
        z_norm = np.sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
        good = z_norm >= VERTICAL_TOLERANCE * np.sqrt(cand[0] * cand[0] + cand[1] * cand[1] + cand[2] * cand[2])
        take = ~settled & (good | (number == len(candidates) - 1))  # the last one if none is
        chosen = [np.where(take, new, old) for new, old in zip([*z, z_norm], chosen, strict=True)]
        settled |= take
    return _frame_rows(x, chosen[:3], chosen[3], np.sqrt)
