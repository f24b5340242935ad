"""Scoring one log under many models at once: ``score_demonstrations`` (paper sections 2.1.3, 2.1.4, 4).

score_demonstrations is ``ripcli.recognise.fast.score_demonstration`` for every model of a list on
one log, with the per-RIP and per-segment arrays of all the models stacked: one array operation
where the per-pair path makes one per model (the per-pair cost was numpy call overhead on a few
thousand numbers, and a recognise run scores every log under every model; the paper's "the model
can also be used in behaviour recognition" among many models). The arithmetic of each element is
the per-pair path's, in its order; tests/test_recognition.py checks the scores against
score_demonstration.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.model import BehaviourModel
from ripcli.recognise.diagnosis import diagnose
from ripcli.recognise.fast import (
    Pieces,
    full_piece_maps,
    interpolate_at,
    log_view,
    model_constants,
    piece_weights,
    refine_anchors,
    rip_positions,
    score_demonstration,
    whitening,
)
from ripcli.recognise.matching import MATCH_CAP_SPREADS, RipMatch, check_log, rip_log_density
from ripcli.recognise.scoring import LOG_DENSITY_FLOOR, Score


@dataclass(frozen=True, eq=False)
class _BatchConstants:
    """The ModelConstants of several models, stacked: RIPs (R), segments (S) and components (K)."""

    models: tuple[BehaviourModel, ...]
    n_rips: np.ndarray            # (B,) RIPs of each model
    rip_bounds: np.ndarray        # (B + 1,) each model's RIPs in the stacked arrays
    segment_bounds: np.ndarray    # (B + 1,) each model's segments
    rip_model: np.ndarray         # (R,) the model of each RIP
    rip_rank: np.ndarray          # (R,) its index in its model
    spreads: FloatArray           # (R,) m, matching.rip_tolerances
    time_spreads: FloatArray      # (R,)
    normalised_times: FloatArray  # (R,)
    starts: np.ndarray            # (S,) stacked RIP index of each segment's start; R: the trace's start
    ends: np.ndarray              # (S,) ... of its end; R + 1: the trace's end
    has_start: np.ndarray         # (S,) bool
    full_indices: np.ndarray      # FULL segments with both RIPs (world axes), stacked indices
    references: FloatArray        # (len(full_indices), 3) their roll references (world up if none)
    identity_maps: FloatArray     # (S, d, d)
    component_slices: tuple[slice, ...]  # the fields fast.whitening reads, stacked
    log_weights: FloatArray
    means: FloatArray
    covariances: FloatArray
    base_variances: FloatArray
    component_segments: np.ndarray
    required_fiducials: tuple[str, ...]
    displaced_rips: np.ndarray    # stacked indices of the RIPs of models whose RIPs are all world displacements
    displaced_from: np.ndarray    # the fiducial (in required_fiducials) each is displaced from
    displacements: FloatArray     # (len(displaced_rips), d) their offsets (eq. 2)
    placed_alone: tuple[int, ...]  # the other models: each places its RIPs itself (rip_positions)
    padding: tuple[np.ndarray, np.ndarray] = (np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
    #                             (model, rank) of the DP's rows past each model's last RIP
    workspace: threading.local = field(default_factory=threading.local)  # _workspace's arrays, per thread


def _batchable(model: BehaviourModel) -> bool:
    """Scored in a batch: models with RIPs, no segment normalised in an object's frame and none aligned in
    time (those take score_demonstration's general rule)."""
    return bool(model.rips) and not model_constants(model).object_frame_segments \
        and all(segment.timing is None for segment in model.segments)  # aligned: recognise.alignment


def _batch_constants(models: tuple[BehaviourModel, ...]) -> _BatchConstants:
    parts = [model_constants(model) for model in models]
    n_rips = np.array([len(model.rips) for model in models])
    n_segments = np.array([len(model.segments) for model in models])
    rip_bounds = np.concatenate([[0], np.cumsum(n_rips)])
    segment_bounds = np.concatenate([[0], np.cumsum(n_segments)])
    n_total = int(rip_bounds[-1])
    starts, ends, full = [], [], []
    for b, constants in enumerate(parts):
        offset = int(rip_bounds[b])
        starts += [n_total if s is None else offset + s for s in constants.starts]
        ends += [n_total + 1 if e is None else offset + e for e in constants.ends]
        full += [int(segment_bounds[b]) + s for s in constants.full_indices.tolist()]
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
        references=np.concatenate([c.full_references for c in parts]),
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
    if len(batch.displaced_rips):  # x_j + offset (eq. 2), as rip_positions, for every such model at once
        fiducials = np.array([demo.fiducials[name].positions[0] for name in batch.required_fiducials])
        located[batch.displaced_rips] = fiducials[batch.displaced_from] + batch.displacements
    for b in batch.placed_alone:
        located[batch.rip_bounds[b]:batch.rip_bounds[b + 1]] = rip_positions(batch.models[b], demo)[:, 0, :]
    distances, matched, anchors, anchor_distances = _match_batch(batch, demo, located)
    times, _ = interpolate_at(demo, anchors)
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
        weighted_sum, weight_total = 0.0, 0.0  # fast._sample_term's sum, in its order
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
    """fast._match for every RIP of every model: the costs stacked (R, n), the dynamic programme of
    ordered_assignment run for every model at once (padded to the most RIPs), then refine_anchors."""
    d, n = demo.n_dims, demo.n_samples
    n_rips, n_models, most = len(located), len(batch.models), int(batch.n_rips.max())
    columns, tau = log_view(demo)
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
    anchors, anchor_distances = refine_anchors(demo.positions, located, matched)
    return distances, matched, anchors, anchor_distances


def _piece_log_densities_batch(batch: _BatchConstants, pieces: Pieces) -> FloatArray:
    """fast._piece_log_densities of every model's pieces: its whitening product per component (into one
    array), then the squares, sums and weights of every (component, row) pair in one pass each;
    only the log-sum-exp of a segment of several components is left per segment."""
    rows, offsets, counts = pieces.rows, pieces.offsets, pieces.counts
    n_features = rows.shape[1] - 1
    whiten, norms = whitening(batch, pieces)  # type: ignore[arg-type]  # the fields it reads, stacked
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


def _pieces_batch(batch: _BatchConstants, demo: Demonstration, anchors: FloatArray) -> Pieces:
    """fast._pieces of every model: the rows of each piece gathered by index from the log's samples and
    its interpolated anchor points."""
    n = demo.n_samples
    ends_u = np.append(anchors, [0.0, float(n - 1)])
    u_start, u_end = ends_u[batch.starts], ends_u[batch.ends]
    n_segments = len(u_start)
    ends_t, ends_p = interpolate_at(demo, np.concatenate([u_start, u_end]))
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
    weights, durations = piece_weights(t_rel, offsets, counts)
    return Pieces(rows=rows, offsets=offsets, counts=counts, maps=maps, lengths=lengths, weights=weights,
                  durations=durations)


def _piece_frames_batch(batch: _BatchConstants, demo: Demonstration, p_start: FloatArray,
                        p_end: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """fast._piece_frames of every segment at once (no object frames): the same float operations."""
    origins = np.where(batch.has_start[:, None], p_start, p_end)
    maps = batch.identity_maps.copy()
    lengths = np.full(len(origins), np.nan)
    full = batch.full_indices
    if not len(full):
        return origins, maps, lengths
    kept, rotations, full_lengths = full_piece_maps(p_start[full], p_end[full], batch.references)
    maps[full[kept]] = rotations
    lengths[full[kept]] = full_lengths[kept]
    return origins, maps, lengths
