r"""Scoring, the rule: how well a model explains a log, step by step (paper sections 2.1.3, 2.1.4, 3, 4).

After the RIPs are matched (``ripcli.recognise.matching``), ``segment_pieces`` cuts the trace at the
matches and normalises every piece exactly as characterise does (section 2.1.3,
``ripcli.core.normalisation.piece_normalisation``: the same rule, kind and roll reference as the
model's segment); every sample is scored under its segment's mixture over (t, normalised space)
(eq. 6) widened by the log's measurement noise (``observed_mixture``), plus each RIP's own likelihood
(``ripcli.recognise.matching.rip_log_density``). The headline score (nats) is

    log_likelihood = <log (G_s * N(0, S))(t_i, p_n,i)>_samples + <log N(x_r | rip_r, s_r^2 / d I)>_RIPs

where <.>_samples is a time-weighted mean over the samples of every segment (``trapezoid_weights``,
so it is the plain per-sample mean for a uniformly sampled log and does not depend on the log's
length or rate), each sample's log-density floored at log(1e-16) (the paper's reproduction threshold
L, so one glitch cannot dominate), and <.>_RIPs is the plain mean over RIPs, s_r = the RIP's
tolerance (``ripcli.recognise.matching.rip_tolerance``). The RIP term weighs as much as the whole
trace because RIPs are what "must be reproduced faithfully" (section 2.1.1): a trace that misses
the ink cup must fail even if its shape between the RIPs looks right.

These functions are the rule; ``ripcli.recognise.fast.score_demonstration`` computes the same score
with the loops vectorised, and ``ripcli.recognise.batch`` for many models at once (tests check both
against this rule).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ripcli.core import normalisation, rotations
from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.demonstration import Demonstration
from ripcli.core.normalisation import TRANSLATE, Normalisation, piece_in_object_frame
from ripcli.gmm import LOG_2PI, GaussianMixture, regress
from ripcli.model import BehaviourModel, SegmentModel
from ripcli.recognise.alignment import aligned_times
from ripcli.recognise.matching import (
    OBSERVATION_STD,
    RipMatch,
    demonstration_count,
    rip_log_density,
    rip_tolerance,
    rip_tolerances,
)

LOG_DENSITY_FLOOR = float(np.log(1e-16))  # per-sample floor: the paper's likelihood threshold L (section 3)
OBSERVATION_TIME_STD = 0.01  # s: measurement uncertainty of a piece's times (an anchor placed to a sample)


@dataclass(frozen=True, eq=False)
class Score:
    """How well one model explains one log.

    log_likelihood : float           the headline (this module's docstring): per-sample segment mean + per-RIP mean
    sample_log_likelihood : float    the segment term alone, time-weighted mean over samples
    rip_log_likelihood : float       the RIP term alone, mean over RIPs (0.0 for a model without RIPs)
    segment_scores : ndarray (n_segments,)     time-weighted mean log-density of each segment's samples
    segment_stretches : ndarray (n_segments,) or None  each aligned segment's worst STRETCH_WINDOW s stretch
                                     of the same floored log-densities (:func:`worst_stretch`; NaN for a
                                     segment without a timing map); None for a model with no aligned
                                     segment. Not part of the headline: ``decision.stretch_fails`` holds it
    segment_stretch_times : ndarray (n_segments,) or None  s, log time at which each worst stretch begins
    segment_durations : ndarray (n_segments,)  s, duration of each matched piece
    segment_off_model : ndarray (n_segments,)  share of each piece's samples below the density floor
    rip_matches : tuple of RipMatch, one per RIP in model order
    n_samples : int                  samples in the log
    diagnosis : tuple of str         human reasons the log departs from the model, worst first
    orientation_log_likelihood : float  the segments' orientation term (``segment_orientation_term``),
                                     part of the headline; 0.0 for a position-only model or log
    rip_orientation_errors : tuple    rad per RIP (``rip_orientation_errors``; None where either has no
                                     orientation); () for a position-only model or log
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
    orientation_log_likelihood: float = 0.0
    rip_orientation_errors: tuple[float | None, ...] = ()
    segment_stretches: FloatArray | None = None
    segment_stretch_times: FloatArray | None = None

    @property
    def worst_stretch(self) -> float:
        """nats/sample: the least of ``segment_stretches`` (:func:`worst_stretch`), NaN when none was computed."""
        if self.segment_stretches is None or np.isnan(self.segment_stretches).all():
            return float("nan")
        return float(np.nanmin(self.segment_stretches))

    @property
    def worst_segment(self) -> int | None:
        """The segment whose worst stretch is the log's (the first of equals), None when none was computed."""
        if self.segment_stretches is None or np.isnan(self.segment_stretches).all():
            return None
        return int(np.nanargmin(self.segment_stretches))

    def __post_init__(self) -> None:
        object.__setattr__(self, "segment_scores", frozen_array(self.segment_scores, ndim=1,
                                                                 name="segment_scores"))
        for name in ("segment_durations", "segment_off_model"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), ndim=1, name=name))
        for name in ("segment_stretches", "segment_stretch_times"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, frozen_array(getattr(self, name), ndim=1, name=name))
        object.__setattr__(self, "rip_matches", tuple(self.rip_matches))
        object.__setattr__(self, "diagnosis", tuple(self.diagnosis))



def headline(sample_term: float, rip_term: float, orientation_term: float) -> float:
    """The headline score: segment term + RIP term (+ the segments' orientation term, added only when
    non-zero so a position-only score is bit-identical to what it was before orientation)."""
    total = sample_term + rip_term
    return total + orientation_term if orientation_term != 0.0 else total


def log_piece_normalisation(segment: SegmentModel, start: FloatArray | None,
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
    nominal positions. Under a segment with a timing map (``--align dtw``) the time column is the
    samples' aligned time (:func:`ripcli.recognise.alignment.aligned_times`).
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
        norm = log_piece_normalisation(segment, p_start if segment.start_rip is not None else None,
                                       p_end if segment.end_rip is not None else None, rotation)
        normalised = norm.apply(points)
        if segment.timing is None:
            clock = times - t_start
        else:  # an aligned model: each sample at the aligned time of its phase (recognise.alignment)
            clock = aligned_times(segment, normalised, None if norm.kind == TRANSLATE else norm.length)
        rows.append((np.column_stack([clock, normalised]), norm))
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
    noise = np.diag(observation_variances(mixture.n_features, kind, length))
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
    covariances[:, diagonal, diagonal] += observation_variances(d, kind, length)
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


def observation_variances(n_features: int, kind: str, length: float) -> FloatArray:
    """diag(S) of ``observed_mixture``: time, then space (x of a FULL piece in units of its length)."""
    variances = np.full(n_features, OBSERVATION_STD**2)
    variances[0] = OBSERVATION_TIME_STD**2
    if kind != TRANSLATE:
        variances[1] = (OBSERVATION_STD / length) ** 2
    return variances


ORIENTATION_STD = np.radians(1.5)  # rad per axis: a tool orientation's measurement and tremor (its tolerance floor)


def rip_orientation_tolerances(model: BehaviourModel) -> list[float | None]:
    """rad, each RIP's orientation tolerance: ``matching.rip_tolerance`` of its spread over the
    demonstrations (a rotation vector has 3 dimensions), floored at ORIENTATION_STD sqrt(3); None for a
    RIP without an orientation."""
    n = demonstration_count(model)
    return [None if rip.orientation is None or rip.orientation_spread is None
            else rip_tolerance(np.radians(rip.orientation_spread), n, 3, floor=ORIENTATION_STD) for rip in model.rips]


def rip_orientation_errors(model: BehaviourModel, demo: Demonstration, samples: Sequence[int]) -> list[float | None]:
    """rad, per RIP, how far the log's tool orientation is from the RIP's (None where either has none, or
    the log does not give the orientation of the RIP's frame fiducial): the least angle over the rest
    around the matched sample -- the samples, contiguous with it, within the RIP's position tolerance of
    it -- as characterise places a RIP at the turn's extreme of a rest (docs/design.md, "The tool's
    orientation"). A RIP found by the tool's orientation (``ModelRip.by_orientation``) is a hold, not a
    rest: its error is the least, over the window, of the largest angle over HOLD_SECONDS of samples
    (the orientation must be held there, not swept through on the way to another: a brush leant to
    75 degrees passes within a few degrees of 45 on the way; docs/design.md "Orientation-only RIPs")."""
    out: list[float | None] = [None] * len(model.rips)
    if demo.orientations is None:
        return out
    tolerances = rip_tolerances(model)
    for r, (rip, at) in enumerate(zip(model.rips, samples, strict=True)):
        frame = rip.orientation_frame
        if rip.orientation is None or (frame is not None and not demo.fiducials[frame].oriented):
            continue
        near = np.linalg.norm(demo.positions - demo.positions[at], axis=1) <= tolerances[r]
        apart = np.flatnonzero(~near)
        first = int(apart[apart < at].max(initial=-1)) + 1
        last = int(apart[apart > at].min(initial=demo.n_samples)) - 1
        tool = demo.orientations[first:last + 1]
        if frame is not None:
            fiducial = demo.fiducials[frame].orientation_at(demo.times[first:last + 1])
            tool = rotations.multiply(rotations.conjugate(fiducial), tool)
        angles = rotations.angles(rip.orientation, tool)
        if rip.by_orientation:
            angles = held_angles(angles, demo.times[first:last + 1])
        out[r] = float(angles.min())
    return out


HOLD_SECONDS = 0.2  # s: how long a log must hold an orientation-only RIP's orientation to meet it


def held_angles(angles: FloatArray, times: FloatArray) -> FloatArray:
    """rad: at each sample, the largest of ``angles`` over the HOLD_SECONDS from it (shorter at the end:
    the window's last sample's own angle when the window is shorter than the hold)."""
    if len(angles) < 2:
        return angles
    period = float(np.median(np.diff(times)))
    width = max(1, min(len(angles), int(round(HOLD_SECONDS / period)) + 1 if period > 0 else 1))
    return np.lib.stride_tricks.sliding_window_view(angles, width).max(axis=1)


def rip_orientation_parts(model: BehaviourModel, demo: Demonstration,
                          samples: Sequence[int]) -> tuple[float, tuple[float | None, ...]]:
    """:func:`rip_orientation_term` and the :func:`rip_orientation_errors` it is made of (() when the
    model or the log is position only)."""
    if demo.orientations is None or not any(rip.orientation is not None for rip in model.rips):
        return 0.0, ()
    return rip_orientation_term(model, demo, samples), tuple(rip_orientation_errors(model, demo, samples))


def rip_orientation_term(model: BehaviourModel, demo: Demonstration, samples: Sequence[int]) -> float:
    """nats: the orientation part of the headline's RIP term, sum_r log N(r_r | 0, (s_r^2 / 3) I) / n_rips
    over the RIPs with an orientation the log can be held against (``rip_log_density`` of the angle
    with the RIP's orientation tolerance), so the RIP term is the mean over RIPs of the joint
    log-density of position and orientation; 0.0 for a position-only model or log."""
    if demo.orientations is None or not any(rip.orientation is not None for rip in model.rips):
        return 0.0
    errors = rip_orientation_errors(model, demo, samples)
    tolerances = rip_orientation_tolerances(model)
    total = sum(float(rip_log_density(np.array(error), tolerance, 3)) for error, tolerance
                in zip(errors, tolerances, strict=True) if error is not None and tolerance is not None)
    return total / len(model.rips)


def segment_orientation_rows(model: BehaviourModel, demo: Demonstration,
                             anchors: FloatArray) -> list[tuple[FloatArray, FloatArray] | None]:
    """Per segment, the log's piece as the segment's orientation mixture sees it: rows (t, r1, r2, r3)
    -- t the piece's clock (``segment_pieces``' time column: aligned time under a timing map), r =
    log(base^-1 q) the tool's orientation in the segment's orientation axes (its frame fiducial's at the
    piece's start, else its normalised axes; ``characterise.orientation.piece_orientations``' rule) at
    the tangent space of its base -- and the samples' real times (s). An
    interpolated end row takes the orientation of the nearest sample. None for a segment without an
    orientation, or whose frame fiducial the log gives no orientation for; all None for a
    position-only log."""
    if demo.orientations is None or not any(segment.orientation is not None for segment in model.segments):
        return [None] * len(model.segments)
    anchors = np.asarray(anchors, dtype=np.float64)
    out: list[tuple[FloatArray, FloatArray] | None] = []
    for segment, (rows, norm) in zip(model.segments, segment_pieces(model, demo, anchors), strict=True):
        orientation = segment.orientation
        if orientation is None or (orientation.frame is not None and not demo.fiducials[orientation.frame].oriented):
            out.append(None)
            continue
        u_start = 0.0 if segment.start_rip is None else float(anchors[segment.start_rip])
        u_end = float(demo.n_samples - 1) if segment.end_rip is None else float(anchors[segment.end_rip])
        inside = np.arange(int(np.floor(u_start)) + 1, int(np.ceil(u_end)))
        ends = [int(np.rint(u_start)), int(np.rint(u_end))]
        index = np.concatenate([ends[:1], inside, ends[1:]]) if u_end > u_start else np.array(ends[:1])
        t_start, _ = interpolate(demo, u_start)
        t_end, _ = interpolate(demo, u_end)
        times = np.concatenate([[t_start], demo.times[inside], [t_end]]) if u_end > u_start else np.array([t_start])
        if orientation.frame is not None:
            axes = rotations.conjugate(rotations.unit(
                demo.fiducials[orientation.frame].orientation_at(np.array([t_start]))[0]))
        else:
            axes = rotations.from_matrix(norm.rotation)
        tangents = rotations.log_map(orientation.base, rotations.multiply(axes, demo.orientations[index]))
        out.append((np.column_stack([rows[:, 0], tangents]), times))
    return out


ORIENTATION_WINDOW = 0.5  # s: the orientation term is the log's worst stretch of this long (a wobble, a wrong turn)


def segment_orientation_term(model: BehaviourModel, demo: Demonstration, anchors: FloatArray,
                             window: float = ORIENTATION_WINDOW) -> float:
    """nats: the segments' orientation part of the headline: the least, over stretches of the log
    ``window`` s long, of the time-weighted mean of log p(r_i | t_i) -- each sample's tool orientation
    given its time under its segment's (t, r) mixture widened by the log's uncertainty
    (OBSERVATION_TIME_STD on t, ORIENTATION_STD per r axis), floored at LOG_DENSITY_FLOOR (so one glitch
    costs at most its share of a window). The position mixture already scores (t, x); log p(r | t) is
    what orientation adds to a sample's joint log-density when the two are independent given time. The
    worst stretch rather than the mean over the log: a correct pour that wobbles 60 degrees for half a
    second of a 6 s log loses 2 nats on the mean (within the spread of correct pours) and ~30 on its
    worst stretch (docs/design.md, "The tool's orientation in recognition"). The whole log's mean when
    it is shorter than ``window``. 0.0 for a position-only model or log."""
    values, times = [], []
    for segment, found in zip(model.segments, segment_orientation_rows(model, demo, anchors), strict=True):
        if found is None:
            continue
        rows, piece_times = found
        assert segment.orientation is not None
        mixture = segment.orientation.mixture
        noise = np.diag([OBSERVATION_TIME_STD**2, *([ORIENTATION_STD**2] * 3)])
        widened = GaussianMixture(weights=mixture.weights, means=mixture.means,
                                  covariances=mixture.covariances + noise[None, :, :])
        values.append(time_tolerant_log_density(rows, widened, orientation_inflation(model),
                                                max(TIME_BAND_STDS * segment.duration_std, OBSERVATION_TIME_STD)))
        times.append(piece_times)
    if not values:
        return 0.0
    return worst_window_mean(np.concatenate(times), np.concatenate(values), window)


FLAT_ANGLE = np.radians(120.0)  # rad: beyond this from the base (the row's or the mean's) r is not scored
LOOSE_STD = np.radians(10.0)  # rad: a direction of orientation the demonstrations spread wider than this is not held


def tight_log_density(rows: FloatArray, mixture: GaussianMixture, inflation: float = 1.0) -> FloatArray:
    """Per row (t, r1, r2, r3), log N of r's error from the GMR mean at t along the directions in which
    the conditional covariance at t (``gmm.regress``: the conditional mixture's moments) spreads at most
    LOOSE_STD, floored at LOG_DENSITY_FLOOR; NaN where no direction is that tight. The demonstrations
    agree on some axes of the tool's orientation and not others (a jug's yaw at rest is anyone's, its
    tilt is not): a held-out log is held only to what they agree on, as a RIP loose in orientation
    holds none (``characterise.orientation.LOOSE_DEGREES``). ``inflation`` multiplies the variances the
    density is taken with (not the tightness test): few demonstrations under-measure a spread
    (:func:`orientation_inflation`)."""
    mean, covariance = regress(mixture, rows[:, 0])
    eigenvalues, eigenvectors = np.linalg.eigh(covariance)                  # (m, 3), (m, 3, 3) columns
    error = np.einsum("mij,mi->mj", eigenvectors, rows[:, 1:] - mean)        # along each direction
    # far from the base the log map stretches and turns (a free yaw of 160 degrees reads as a 40-degree
    # tilt): such rows are held to nothing, as a loose direction is not
    flat = (np.linalg.norm(rows[:, 1:], axis=1) <= FLAT_ANGLE) & (np.linalg.norm(mean, axis=1) <= FLAT_ANGLE)
    tight = (eigenvalues <= LOOSE_STD**2) & flat[:, None]
    eigenvalues = eigenvalues * inflation
    terms = np.where(tight, -0.5 * (error**2 / np.where(tight, eigenvalues, 1.0)
                                    + np.log(2 * np.pi * np.where(tight, eigenvalues, 1.0))), 0.0)
    values = np.maximum(terms.sum(axis=1), LOG_DENSITY_FLOOR)
    return np.where(tight.any(axis=1), values, np.nan)


TIME_BAND_STDS = 2.0  # a log's orientation is held to the model's within this many of the pieces' duration stds
TIME_SHIFTS = 9       # shifts tried across that band


def time_tolerant_log_density(rows: FloatArray, mixture: GaussianMixture, inflation: float,
                              band: float) -> FloatArray:
    """Per row, the best :func:`tight_log_density` over the row's time shifted by up to +-``band`` s
    (TIME_SHIFTS evenly): the demonstrations do the same turn at times that vary by the pieces' own
    timing spread, so a log that tilts 0.3 s later than the mixture's components expect is not wrong
    (held to p(r | t) alone, a correct held-out pour whose carry ran slow lost 37 nats per sample through
    its tilt, bench_pour seed 1); an orientation the demonstrations never held near that time still is."""
    best = np.full(len(rows), np.nan)
    for shift in np.linspace(-band, band, TIME_SHIFTS):
        shifted = rows.copy()
        shifted[:, 0] += shift
        best = np.fmax(best, tight_log_density(shifted, mixture, inflation))
    return best


def orientation_inflation(model: BehaviourModel) -> float:
    """The factor on a segment orientation's variances for a new log: ``matching.rip_tolerance``'s bound
    on a new demonstration's squared distance from the spread of N demonstrations in 3 dimensions, taken
    per axis of that distance, (N + 1) / chi2_{1-c}(3 (N - 1)) (1.34 from 6 demonstrations), and never
    below 1 (the fit's own variances: from 10 demonstrations on the bound is under 1 and would narrow them).

    Not the full per-axis factor 3 (N + 1) / chi2 (4.0 from 6), which bounds a new point's variance
    against the per-axis estimate: measured on the pour bench (5 seeds x 12 held-out logs per variant),
    it accepts every correct pour but lets 60-degree wobbles through (AUC 0.944, 5/12 accepted at seed 1)
    where this factor keeps AUC >= 0.993 (docs/design.md, "The tool's orientation in recognition")."""
    n = demonstration_count(model)
    return max(1.0, rip_tolerance(1.0, n, 3, floor=0.0) ** 2 / 3.0)


def worst_window_mean(times: FloatArray, values: FloatArray, window: float) -> float:
    """The least trapezoid-weighted mean of ``values`` over the samples within [t_i, t_i + window] for
    every sample i that starts a full window (times non-decreasing); the whole mean when none does."""
    weights = np.where(np.isnan(values), 0.0, trapezoid_weights(times))
    values = np.where(np.isnan(values), 0.0, values)
    if weights.sum() <= 0:
        return 0.0
    if times[-1] - times[0] < window:
        return float(np.dot(weights, values) / weights.sum()) if weights.sum() > 0 else float(values.mean())
    sums = np.concatenate([[0.0], np.cumsum(weights * values)])
    totals = np.concatenate([[0.0], np.cumsum(weights)])
    starts = np.flatnonzero(times + window <= times[-1])
    stops = np.searchsorted(times, times[starts] + window, side="right")
    spans = totals[stops] - totals[starts]
    means = (sums[stops] - sums[starts]) / np.where(spans > 0, spans, 1.0)
    return float(means[spans > 0].min())


STRETCH_WINDOW = 0.25  # s: the worst-stretch rule's window (docs/design.md, "Worst stretch": 0.25-2 s measured)


def worst_stretch(times: FloatArray, values: FloatArray, weights: FloatArray,
                  window: float = STRETCH_WINDOW) -> tuple[float, float]:
    """(the least weighted mean of ``values`` over a stretch of ``window`` s, the time it begins).

    A stretch starts at a sample i and holds the samples with t_i <= t <= t_i + window, for every i that
    starts a full window (t_i + window <= t_last); each mean weighs samples by ``weights`` (the piece's
    trapezoid weights, as the segment's mean does). A piece shorter than ``window`` is one stretch: its
    whole mean, beginning at its first sample. The mean over a segment averages a shape that is wrong
    over a part of it (a loop shrunk over half its sweep) with the rest; its worst stretch does not
    (docs/design.md, "Worst stretch"). Times non-decreasing; an empty piece gives (NaN, NaN).
    """
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if len(times) == 0:
        return float("nan"), float("nan")
    total = float(weights.sum())
    if times[-1] - times[0] < window or total <= 0:
        mean = float(np.dot(weights, values) / total) if total > 0 else float(values.mean())
        return mean, float(times[0])
    sums = np.concatenate([[0.0], np.cumsum(weights * values)])
    totals = np.concatenate([[0.0], np.cumsum(weights)])
    starts = np.flatnonzero(times + window <= times[-1])
    stops = np.searchsorted(times, times[starts] + window, side="right")
    spans = totals[stops] - totals[starts]
    means = np.where(spans > 0, (sums[stops] - sums[starts]) / np.where(spans > 0, spans, 1.0), np.inf)
    at = int(np.argmin(means))
    return float(means[at]), float(times[starts[at]])


def segment_stretches(times: FloatArray, values: FloatArray, weights: FloatArray, offsets: np.ndarray,
                      counts: np.ndarray, window: float = STRETCH_WINDOW) -> tuple[FloatArray, FloatArray]:
    """:func:`worst_stretch` of each segment's piece (concatenated rows, ``offsets`` / ``counts`` per piece):
    (values (S,) nats/sample, start times (S,) s)."""
    out = np.empty(len(offsets))
    at = np.empty(len(offsets))
    for s, (o, m) in enumerate(zip(np.asarray(offsets).tolist(), np.asarray(counts).tolist(), strict=True)):
        out[s], at[s] = worst_stretch(times[o:o + m], values[o:o + m], weights[o:o + m], window)
    return out, at
