"""Scoring, the fast way: ``score_demonstration``, the rule of ``matching`` and ``scoring`` for one
(model, log) pair with its loops vectorised (paper sections 2.1.3, 2.1.4, 4).

score_demonstration does what the step functions describe (``matching.place_rips``,
``match_costs``, ``ordered_assignment``, ``refine_matches``, ``scoring.segment_pieces``,
``observed_log_density``) with the per-RIP and per-segment loops vectorised, and its per-model
constants kept with the model (``model_constants``): the per-pair cost was numpy call overhead on
arrays of a few elements (docs/design.md, "Speed"). The formulas and their order are the same;
tests/test_recognition.py checks its scores against the step functions and against scipy.
``scores_under_mixtures`` shares one matching among several sets of mixtures (calibration's
training and leave-one-out scores); ``ripcli.recognise.batch`` stacks many models.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.core.frames import UP, WORLD, rotations_onto_x
from ripcli.core.normalisation import MIN_SEGMENT_LENGTH, TRANSLATE
from ripcli.gmm import LOG_2PI, GaussianMixture
from ripcli.model import DISPLACEMENT, BehaviourModel
from ripcli.recognise.alignment import aligned_times
from ripcli.recognise.diagnosis import diagnose
from ripcli.recognise.matching import (
    MATCH_CAP_SPREADS,
    TIME_SPREAD_FLOOR,
    RipMatch,
    check_log,
    place_rips,
    rip_log_density,
    rip_tolerances,
)
from ripcli.recognise.scoring import (
    LOG_DENSITY_FLOOR,
    OBSERVATION_STD,
    Score,
    headline,
    log_piece_normalisation,
    observation_variances,
    rip_orientation_parts,
    rip_orientation_term,
    segment_orientation_term,
    segment_stretches,
)


@dataclass(frozen=True, eq=False)
class ModelConstants:
    """What scoring needs of a model, gathered once per model object (not per log)."""

    spreads: FloatArray           # (n_rips,) m, matching.rip_tolerances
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
    full_indices: np.ndarray      # FULL segments with both RIPs, in the world's axes
    full_references: FloatArray   # (len(full_indices), 3) their roll references (world up if none)
    identity_maps: FloatArray     # (S, d, d) identities
    displacements: tuple[tuple[str, ...], FloatArray] | None  # every RIP a world displacement: fiducials, offsets
    object_frame_segments: tuple[int, ...]  # segments normalised in an object's frame


_CONSTANTS: weakref.WeakKeyDictionary[BehaviourModel, ModelConstants] = weakref.WeakKeyDictionary()


def model_constants(model: BehaviourModel) -> ModelConstants:
    known = _CONSTANTS.get(model)
    if known is not None:
        return known
    mixtures = [segment.mixture for segment in model.segments]
    bounds = np.cumsum([0] + [mixture.n_components for mixture in mixtures])
    weights = np.concatenate([mixture.weights for mixture in mixtures])
    log_weights = np.full(len(weights), -np.inf)
    np.log(weights, out=log_weights, where=weights > 0)
    n_features = model.n_dims + 1
    base = np.vstack([np.tile(observation_variances(n_features, TRANSLATE, 1.0), (m.n_components, 1))
                      for m in mixtures])
    frames = tuple(model.segment_frame(segment) for segment in model.segments)
    full = np.flatnonzero([segment.kind != TRANSLATE and segment.start_rip is not None and segment.end_rip is not None
                           and frame is None for segment, frame in zip(model.segments, frames, strict=True)])
    constants = ModelConstants(
        spreads=np.array(rip_tolerances(model), dtype=np.float64).reshape(len(model.rips)),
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
        full_indices=full,
        full_references=np.array([(UP if model.segments[s].reference is None else model.segments[s].reference)
                                  for s in full.tolist()], dtype=np.float64).reshape(len(full), 3),
        displacements=((tuple(rip.fiducials[0] for rip in model.rips), np.array([rip.offset for rip in model.rips]))
                       if model.rips and all(rip.kind == DISPLACEMENT and rip.frame == WORLD for rip in model.rips)
                       else None),
        identity_maps=np.broadcast_to(np.eye(model.n_dims), (len(mixtures), model.n_dims, model.n_dims)).copy(),
        object_frame_segments=tuple(s for s, frame in enumerate(frames) if frame is not None))
    _CONSTANTS[model] = constants
    return constants


_LOG_VIEWS: weakref.WeakKeyDictionary[Demonstration, tuple[FloatArray, FloatArray]] = weakref.WeakKeyDictionary()


def log_view(demo: Demonstration) -> tuple[FloatArray, FloatArray]:
    """What every model's scoring of a log shares: its positions by axis (d, n), contiguous, and its
    normalised times t / T (n,); made once per log."""
    known = _LOG_VIEWS.get(demo)
    if known is None:
        known = (np.ascontiguousarray(demo.positions.T), demo.times / demo.duration)
        _LOG_VIEWS[demo] = known
    return known


def rip_positions(model: BehaviourModel, demo: Demonstration) -> FloatArray:
    """``place_rips``, as a broadcast view of one position per RIP when every fiducial is fixed."""
    tracks = demo.fiducials
    if not all(len(tracks[name].times) == 1 for name in model.required_fiducials):
        return place_rips(model, demo)
    constants = model_constants(model)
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


def refine_anchors(positions: FloatArray, targets: FloatArray, matched: np.ndarray) -> tuple[FloatArray, FloatArray]:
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


def interpolate_at(demo: Demonstration, u: FloatArray) -> tuple[FloatArray, FloatArray]:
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
    constants = model_constants(model)
    approach, matched, anchors, anchor_distances = _match(model, demo, constants)
    rip_matches, rip_log_likelihoods = _rip_matches(model, demo, constants, matched, anchors, anchor_distances)
    pieces = _pieces(model, demo, constants, anchors)
    raw = _piece_log_densities(constants, pieces)
    stretches, stretch_times = piece_stretches(model, raw, pieces)  # before _sample_term weighs raw in place
    sample_term, segment_scores, off_model = _sample_term(raw, pieces)
    rip_term = float(np.mean(rip_log_likelihoods)) if rip_matches else 0.0
    rip_orientation, orientation_errors = rip_orientation_parts(model, demo, matched.tolist())
    rip_term += rip_orientation  # 0.0 unless both carry orientation
    orientation_term = segment_orientation_term(model, demo, anchors)  # likewise
    durations = pieces.durations
    return Score(log_likelihood=headline(sample_term, rip_term, orientation_term), sample_log_likelihood=sample_term,
                 rip_log_likelihood=rip_term, segment_scores=segment_scores, segment_durations=durations,
                 segment_off_model=off_model, rip_matches=rip_matches, n_samples=demo.n_samples,
                 diagnosis=diagnose(model, demo, approach, rip_matches, off_model, durations),
                 orientation_log_likelihood=orientation_term, rip_orientation_errors=orientation_errors,
                 segment_stretches=stretches, segment_stretch_times=stretch_times)


def piece_times(pieces: Pieces) -> FloatArray:
    """s, the log time of every row of every piece (concatenated, (M,)): its interpolated start, the
    log's samples, its interpolated end -- the real clock, not an aligned segment's time column."""
    out = np.empty(int(pieces.counts.sum()))
    for s, (o, m) in enumerate(zip(pieces.offsets.tolist(), pieces.counts.tolist(), strict=True)):
        out[o] = pieces.ends_t[s, 0]
        if m > 1:
            first = int(pieces.first[s])
            out[o + 1:o + m - 1] = pieces.times[first:first + m - 2]
            out[o + m - 1] = pieces.ends_t[s, 1]
    return out


def piece_stretches(model: BehaviourModel, raw: FloatArray,
                    pieces: Pieces) -> tuple[FloatArray | None, FloatArray | None]:
    """``scoring.segment_stretches`` of the floored log-densities ``raw`` (not modified) of every aligned
    piece over the log's real time, with the pieces' trapezoid weights: (values (S,), start times (S,)),
    NaN for a segment without a timing map; (None, None) for a model with no aligned segment (the rule
    is for aligned pieces: docs/design.md, "Worst stretch")."""
    aligned = np.array([segment.timing is not None for segment in model.segments])
    if not aligned.any():
        return None, None
    values, times = segment_stretches(piece_times(pieces), np.maximum(raw, LOG_DENSITY_FLOOR), pieces.weights,
                                      pieces.offsets, pieces.counts)
    return np.where(aligned, values, np.nan), np.where(aligned, times, np.nan)


def _match(model: BehaviourModel, demo: Demonstration,
           constants: ModelConstants) -> tuple[tuple[np.ndarray, FloatArray], np.ndarray, FloatArray, FloatArray]:
    """match_costs, ordered_assignment and refine_matches for every RIP at once:
    ((nearest samples, closest distances) of each RIP, matched samples, refined anchors, their distances)."""
    check_log(model, demo)
    placed = rip_positions(model, demo)
    n_rips = len(model.rips)
    previous = np.arange(n_rips) - 1  # one model: RIP r follows r - 1
    matched, nearest = match_blocks(demo, placed, constants.spreads, constants.time_spreads,
                                    constants.normalised_times, previous, [n_rips - 1] if n_rips else [])
    anchors, anchor_distances = refine_anchors(demo.positions, placed[np.arange(len(matched)), matched], matched)
    return nearest, matched, anchors, anchor_distances


SAMPLE_BLOCK = 65_536  # samples scored at a time: the per-sample workspaces are (RIPs or features, SAMPLE_BLOCK)


def row_blocks(m: int) -> list[tuple[int, int]]:
    """[lo, hi) blocks of SAMPLE_BLOCK of m rows, the last one never a single row of several: a
    product with one column is a matrix-vector product, whose rounding differs from a matrix product's
    (measured), so a block of one would change a score's last bits."""
    bounds = list(range(0, m, SAMPLE_BLOCK)) + [m]
    if len(bounds) > 2 and bounds[-1] - bounds[-2] == 1:
        del bounds[-2]
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def match_blocks(demo: Demonstration, placed: FloatArray, spreads: FloatArray, time_spreads: FloatArray,
                 normalised_times: FloatArray, previous: np.ndarray,
                 lasts: Sequence[int]) -> tuple[np.ndarray, tuple[np.ndarray, FloatArray]]:
    """match_costs and ordered_assignment of RIPs (R,) of one or more models, SAMPLE_BLOCK samples at a time.

    placed (R, n, d): each RIP's position per sample (a broadcast view when its fiducials are fixed);
    previous (R,): the RIP before each in its model's order (-1: its model's first); lasts: each
    model's last RIP. The dynamic programme of ordered_assignment (F_r(i) = costs_r(i) + min_{j < i}
    F_{r-1}(j)) runs over the blocks with each row's running minimum carried across them, and keeps
    per sample only where each F_r was last least so far (4 bytes a RIP-sample, not the (R, n) F
    table and four (R, n) cost workspaces): the traceback's "latest least F_r before i_{r+1}" is
    that index at i_{r+1} - 1. Every cost and F value is computed as before, element by element, so
    the matches are the same. Returns (matched (R,), (nearest sample (R,), closest distance (R,)) of
    each RIP ignoring order, for ``diagnose``).
    """
    d, n = demo.n_dims, demo.n_samples
    n_rips = len(spreads)
    fixed = placed.strides[1] == 0
    located = placed[:, 0, :] if fixed else None
    scale = (0.5 * d / spreads**2)[:, None]
    cap = 0.5 * d * MATCH_CAP_SPREADS**2
    rank = np.zeros(n_rips, dtype=np.int64)
    for g in range(n_rips):
        rank[g] = 0 if previous[g] < 0 else rank[previous[g]] + 1
    by_rank = [np.flatnonzero(rank == r) for r in range(int(rank.max()) + 1 if n_rips else 0)]
    latest = np.empty((n_rips, n), dtype=np.int32 if n < 2**31 - 1 else np.int64)
    running = np.full(n_rips, np.inf)          # min F_r over the samples before the block
    where_least = np.full(n_rips, -1, dtype=np.int64)
    nearest = np.zeros(n_rips, dtype=np.int64)
    closest = np.full(n_rips, np.inf)
    positions, times, duration = demo.positions, demo.times, demo.duration
    for a in range(0, n, SAMPLE_BLOCK):
        b = min(a + SAMPLE_BLOCK, n)
        if fixed:  # one position each: the sum of squares per axis
            squared = (positions[a:b, 0] - located[:, 0, None]) ** 2
            for axis in range(1, d):
                squared += (positions[a:b, axis] - located[:, axis, None]) ** 2
        else:
            difference = positions[None, a:b, :] - placed[:, a:b, :]
            squared = (difference * difference).sum(axis=2)
        distances = np.sqrt(squared)
        if n_rips:
            here = np.argmin(distances, axis=1)
            values = distances[np.arange(n_rips), here]
            better = values < closest  # strictly: the first sample of the least distance, as argmin
            nearest[better], closest[better] = here[better] + a, values[better]
        # match_costs' cost; softmin(a, cap) is min(a, cap) within e^-40 where |a - cap| >= 40, so the
        # logarithms are only taken near the cap
        spatial = squared * scale
        costs = np.minimum(spatial, cap)
        near = np.abs(spatial - cap) < 40.0
        costs[near] = -np.logaddexp(-spatial[near], -cap)
        tau = times[a:b] / duration
        costs += 0.5 * ((tau - normalised_times[:, None]) / time_spreads[:, None]) ** 2
        samples = np.arange(a, b)
        least = np.empty_like(costs)  # min F_r over samples <= i
        for r, rows in enumerate(by_rank):
            if r:
                before = previous[rows]
                shifted = np.empty((len(rows), b - a))
                shifted[:, 0] = running[before]
                shifted[:, 1:] = least[before, :-1]
                costs[rows] += shifted  # F_r(i) = costs_r(i) + min_{j < i} F_{r-1}(j)
                if a == 0:
                    costs[rows, 0] = np.inf  # nothing strictly earlier
            least[rows] = np.minimum(np.minimum.accumulate(costs[rows], axis=1), running[rows, None])
        at = np.maximum(np.maximum.accumulate(np.where(costs == least, samples, -1), axis=1), where_least[:, None])
        latest[:, a:b] = at
        running, where_least = least[:, -1].copy(), at[:, -1].copy()
    matched = np.zeros(n_rips, dtype=np.int64)
    for last in lasts:  # the traceback: i_r is where F_r was last least before i_{r+1}
        g, end = int(last), n
        while g >= 0:
            end = matched[g] = int(latest[g, end - 1])
            g = int(previous[g])
    return matched, (nearest, closest)


def _sample_term(raw: FloatArray, pieces: Pieces) -> tuple[float, FloatArray, FloatArray]:
    """The time-weighted mean of the floored log-densities over every piece, each segment's mean,
    and each segment's share of samples at the floor."""
    off_model = np.add.reduceat((raw <= LOG_DENSITY_FLOOR).astype(np.float64), pieces.offsets) / pieces.counts
    values = np.maximum(raw, LOG_DENSITY_FLOOR, out=raw)  # in place: raw is the caller's to give
    weighted = np.add.reduceat(np.multiply(pieces.weights, values, out=values), pieces.offsets)
    totals = np.add.reduceat(pieces.weights, pieces.offsets)
    weighted_sum, weight_total = 0.0, 0.0
    for part, total in zip(weighted.tolist(), totals.tolist(), strict=True):
        weighted_sum += part
        weight_total += total
    sample_term = weighted_sum / weight_total if weight_total > 0 else LOG_DENSITY_FLOOR
    return sample_term, weighted / totals, off_model


def _rip_matches(model: BehaviourModel, demo: Demonstration, constants: ModelConstants, matched: np.ndarray,
                 anchors: FloatArray, distances: FloatArray) -> tuple[tuple[RipMatch, ...], FloatArray]:
    times, _ = interpolate_at(demo, anchors)
    spreads = constants.spreads
    log_likelihoods = rip_log_density(distances, spreads, demo.n_dims)
    return tuple(RipMatch(rip=r, sample=sample, time=time, normalised_time=time / demo.duration,
                          distance=distance, spreads=distance / spread, log_likelihood=log_likelihood)
                 for r, (sample, time, distance, spread, log_likelihood) in enumerate(zip(
                     matched.tolist(), times.tolist(), distances.tolist(), spreads.tolist(),
                     log_likelihoods.tolist(), strict=True))), log_likelihoods


def _piece_frames(model: BehaviourModel, demo: Demonstration, constants: ModelConstants, t_start: FloatArray,
                  p_start: FloatArray, p_end: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``log_piece_normalisation`` of every piece at once: origins (S, d), maps D R (S, d, d), and the
    length of each FULL piece (NaN for a piece shifted only)."""
    d = demo.n_dims
    origins = np.where(constants.has_start[:, None], p_start, p_end)
    maps = constants.identity_maps.copy()
    lengths = np.full(len(model.segments), np.nan)
    full = constants.full_indices
    if len(full):
        kept, rotations, full_lengths = full_piece_maps(p_start[full], p_end[full], constants.full_references)
        maps[full[kept]] = rotations
        lengths[full[kept]] = full_lengths[kept]
    for s in constants.object_frame_segments:  # both RIPs in one object's frame: the general rule
        segment = model.segments[s]
        rotation = demo.fiducials[constants.frames[s]].rotation_at(t_start[s:s + 1])[0]
        norm = log_piece_normalisation(segment, p_start[s] if segment.start_rip is not None else None,
                                       p_end[s] if segment.end_rip is not None else None, rotation)
        scale = np.ones(d)
        scale[0] = 1.0 / norm.length
        origins[s], maps[s] = norm.origin, norm.rotation * scale[:, None]
        lengths[s] = norm.length if norm.kind != TRANSLATE else np.nan
    return origins, maps, lengths


def full_piece_maps(p_start: FloatArray, p_end: FloatArray,
                    references: FloatArray) -> tuple[np.ndarray, FloatArray, FloatArray]:
    """The D R of FULL pieces between two anchors in the world's axes (``log_piece_normalisation``,
    section 2.1.3), F pieces at once: p_start, p_end (F, d), references (F, 3) their roll references.

    Returns (kept (F,) bool, maps D R (number kept, d, d), lengths (F,) m). A piece shorter than
    MIN_SEGMENT_LENGTH is not kept: it is shifted only (``ripcli.core.normalisation``'s rule).
    """
    direction = p_end - p_start
    c = [direction[:, i] for i in range(direction.shape[1])]
    squares = c[0] * c[0]
    for ci in c[1:]:
        squares = squares + ci * ci
    lengths = np.sqrt(squares)
    kept = lengths >= MIN_SEGMENT_LENGTH
    maps = rotations_onto_x(direction[kept], references[kept])
    maps[:, 0, :] /= lengths[kept, None]  # D R, D = diag(1 / length, 1[, 1])
    return kept, maps, lengths


@dataclass(frozen=True, eq=False)
class Pieces:
    """Every segment's piece of a log, concatenated in segment order (``segment_pieces`` at once).

    The rows (t from the piece's start, p - origin, 1) of M samples are not held (5 doubles a sample):
    ``rows_of`` makes a block of them from the log's own arrays, unless ``rows`` holds them (a
    segment aligned in time rewrites its t column).
    """

    offsets: np.ndarray     # (S,) each piece's first row
    counts: np.ndarray      # (S,) rows of each piece
    maps: FloatArray        # (S, d, d) D R of each piece
    lengths: FloatArray     # (S,) length of each FULL piece, NaN for a piece shifted only
    weights: FloatArray     # (M,) trapezoid_weights of each piece
    durations: FloatArray   # (S,) s
    times: FloatArray       # (n,) the log's
    points: FloatArray      # (n, d) the log's
    first: np.ndarray       # (S,) the log sample of each piece's second row
    ends_t: FloatArray      # (S, 2) each piece's interpolated start and end time
    ends_p: FloatArray      # (S, 2, d) ... and points
    origins: FloatArray     # (S, d)
    rows: FloatArray | None = None  # (M, d + 2), when held

    @property
    def n_features(self) -> int:
        return self.points.shape[1] + 1

    def rows_of(self, s: int, lo: int, hi: int) -> FloatArray:
        """Rows lo..hi - 1 of piece s (hi - lo, d + 2): its start point, the log's samples, its end point."""
        if self.rows is not None:
            o = int(self.offsets[s])
            return self.rows[o + lo:o + hi]
        m, first, d = int(self.counts[s]), int(self.first[s]), self.points.shape[1]
        t = np.empty(hi - lo)
        p = np.empty((hi - lo, d))
        inner_lo, inner_hi = max(lo, 1), min(hi, m - 1) if m > 1 else min(hi, 1)
        if inner_hi > inner_lo:
            t[inner_lo - lo:inner_hi - lo] = self.times[first + inner_lo - 1:first + inner_hi - 1]
            p[inner_lo - lo:inner_hi - lo] = self.points[first + inner_lo - 1:first + inner_hi - 1]
        if lo == 0:
            t[0], p[0] = self.ends_t[s, 0], self.ends_p[s, 0]
        if m > 1 and hi == m:
            t[-1], p[-1] = self.ends_t[s, 1], self.ends_p[s, 1]
        rows = np.empty((hi - lo, d + 2))
        rows[:, 0] = t - self.ends_t[s, 0]
        rows[:, 1:-1] = p - self.origins[s]
        rows[:, -1] = 1.0
        return rows


def cut_pieces(demo: Demonstration, u_start: FloatArray, u_end: FloatArray, origins: FloatArray, maps: FloatArray,
               lengths: FloatArray, t_start: FloatArray, t_end: FloatArray, p_start: FloatArray,
               p_end: FloatArray) -> Pieces:
    """The Pieces between anchors u_start and u_end (S,): a piece of no duration (a RIP on the first or
    last sample) is its start point alone; the times from each piece's start are made (for the
    weights) but not the rows."""
    first = np.floor(u_start).astype(np.int64) + 1
    stop = np.ceil(u_end).astype(np.int64)
    spanned = u_end > u_start
    counts = np.where(spanned, np.maximum(stop - first, 0) + 2, 1)
    offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
    t_rel = np.empty(int(counts.sum()))
    times = demo.times
    for s, (o, m) in enumerate(zip(offsets.tolist(), counts.tolist(), strict=True)):
        t_rel[o] = t_start[s]
        if m > 1:
            t_rel[o + 1:o + m - 1] = times[first[s]:first[s] + m - 2]
            t_rel[o + m - 1] = t_end[s]
        t_rel[o:o + m] -= t_start[s]
    weights, durations = piece_weights(t_rel, offsets, counts)
    return Pieces(offsets=offsets, counts=counts, maps=maps, lengths=lengths, weights=weights, durations=durations,
                  times=times, points=demo.positions, first=first, ends_t=np.column_stack([t_start, t_end]),
                  ends_p=np.stack([p_start, p_end], axis=1), origins=origins)


def _pieces(model: BehaviourModel, demo: Demonstration, constants: ModelConstants, anchors: FloatArray) -> Pieces:
    """Cut and normalise the log at the anchors: what every mixture of the model scores."""
    n = demo.n_samples
    ends_u = np.append(anchors, [0.0, float(n - 1)])  # index -2: the trace's start, -1: its end
    u_start = ends_u[[-2 if s is None else s for s in constants.starts]]
    u_end = ends_u[[-1 if e is None else e for e in constants.ends]]
    n_segments = len(u_start)
    ends_t, ends_p = interpolate_at(demo, np.concatenate([u_start, u_end]))
    t_start, t_end, p_start, p_end = ends_t[:n_segments], ends_t[n_segments:], ends_p[:n_segments], ends_p[n_segments:]
    origins, maps, lengths = _piece_frames(model, demo, constants, t_start, p_start, p_end)
    pieces = cut_pieces(demo, u_start, u_end, origins, maps, lengths, t_start, t_end, p_start, p_end)
    aligned = [s for s, segment in enumerate(model.segments) if segment.timing is not None]
    if not aligned:
        return pieces
    rows = np.concatenate([pieces.rows_of(s, 0, int(m)) for s, m in enumerate(pieces.counts.tolist())])
    for s in aligned:  # an aligned segment: each sample at its phase's time
        o, m = pieces.offsets[s], pieces.counts[s]
        length = None if np.isnan(lengths[s]) else float(lengths[s])
        rows[o:o + m, 0] = aligned_times(model.segments[s], np.ascontiguousarray(rows[o:o + m, 1:-1]) @ maps[s].T,
                                         length)
    return replace(pieces, rows=rows)


def piece_weights(t_rel: FloatArray, offsets: np.ndarray, counts: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """trapezoid_weights of every piece's concatenated times (no gap across pieces; a one-sample piece
    weighs 1) and each piece's duration."""
    gaps = np.diff(t_rel) / 2
    gaps[offsets[1:] - 1] = 0.0
    weights = np.zeros(len(t_rel))
    weights[:-1] += gaps
    weights[1:] += gaps
    weights[offsets[counts == 1]] = 1.0
    return weights, t_rel[offsets + counts - 1]


def _piece_log_densities(constants: ModelConstants, pieces: Pieces) -> FloatArray:
    """``observed_log_density`` of every piece's rows under its segment's mixture, concatenated (M,),
    SAMPLE_BLOCK rows at a time (each row's value is computed alone: the blocks change no sum)."""
    offsets, counts = pieces.offsets, pieces.counts
    n_features = pieces.n_features
    whiten, norms = whitening(constants, pieces)
    raw = np.empty(int(counts.sum()))
    for s, components in enumerate(constants.component_slices):
        k, o, m = components.stop - components.start, int(offsets[s]), int(counts[s])
        stacked = whiten[components].reshape(k * n_features, n_features + 1)
        for lo, hi in row_blocks(m):
            white = stacked @ pieces.rows_of(s, lo, hi).T
            white *= white
            values = constants.log_weights[components, None] + -0.5 * (
                norms[components] + white.reshape(k, n_features, -1).sum(axis=1))
            if k == 1:  # logsumexp of one term is the term
                raw[o + lo:o + hi] = values[0]
                continue
            peak = values.max(axis=0)  # finite: the weights sum to 1, so some log weight is finite
            raw[o + lo:o + hi] = peak + np.log(np.exp(values - peak).sum(axis=0))
    return raw


def whitening(constants: ModelConstants, pieces: Pieces) -> tuple[FloatArray, FloatArray]:
    """Each component's [L_k^-1 diag(1, D R) | -L_k^-1 mu_k] (K, d + 1, d + 2), which whitens a row
    (t, p - origin, 1) of its segment's piece, and its (d + 1) log 2 pi + log|Sigma_k + S| (K, 1)."""
    offsets, lengths, maps = pieces.offsets, pieces.lengths, pieces.maps
    n_segments, n_features = len(offsets), pieces.n_features
    variances = constants.base_variances.copy()
    full = ~np.isnan(lengths)  # a FULL piece: x in units of its length (observation_variances)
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


def scores_under_mixtures(model: BehaviourModel, demo: Demonstration,
                          mixture_sets: Sequence[Sequence[GaussianMixture]]) -> FloatArray:
    """:func:`scores_and_stretches_under_mixtures`' scores alone."""
    return scores_and_stretches_under_mixtures(model, demo, mixture_sets)[0]


def scores_and_stretches_under_mixtures(model: BehaviourModel, demo: Demonstration,
                                        mixture_sets: Sequence[Sequence[GaussianMixture]]
                                        ) -> tuple[FloatArray, FloatArray]:
    """``score_demonstration(model', demo).log_likelihood`` for each model' that is ``model`` with its
    segment mixtures replaced by one of ``mixture_sets`` (one mixture per segment each), shape (M,).

    The RIPs are the model's in every model', so matching them and cutting the log happen once:
    what calibration's training and leave-one-out scores of a demonstration share. Bit-identical
    to score_demonstration (the same functions). The segments' orientation term is the model's own in
    every model' (not refitted: docs/design.md, "The tool's orientation in recognition"). Also each
    model's worst stretch (``Score.worst_stretch``: the least of ``piece_stretches``), shape (M,).
    """
    constants = model_constants(model)
    _, matched, anchors, anchor_distances = _match(model, demo, constants)
    rip_matches, rip_log_likelihoods = _rip_matches(model, demo, constants, matched, anchors, anchor_distances)
    rip_term = float(np.mean(rip_log_likelihoods)) if rip_matches else 0.0
    rip_term += rip_orientation_term(model, demo, matched.tolist())  # 0.0 unless both carry orientation
    orientation_term = segment_orientation_term(model, demo, anchors)  # the model's: mixtures replace positions'
    pieces = _pieces(model, demo, constants, anchors)
    scores = np.empty(len(mixture_sets))
    worst = np.empty(len(mixture_sets))
    for m, mixtures in enumerate(mixture_sets):
        # a refit's components are not the model's: its routes (reproduction's, not scoring's) do not carry over
        variant = replace(model, segments=tuple(replace(segment, mixture=mixture, routes=None) for segment, mixture
                                                in zip(model.segments, mixtures, strict=True)), calibration=None)
        raw = _piece_log_densities(model_constants(variant), pieces)
        stretches = piece_stretches(model, raw, pieces)[0]
        worst[m] = float(np.nanmin(stretches)) if stretches is not None else float("nan")
        scores[m] = headline(_sample_term(raw, pieces)[0], rip_term, orientation_term)
    return scores, worst
