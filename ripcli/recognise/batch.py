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
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.model import BehaviourModel
from ripcli.recognise import fast
from ripcli.recognise.diagnosis import diagnose
from ripcli.recognise.fast import (
    Pieces,
    cut_pieces,
    full_piece_maps,
    interpolate_at,
    match_blocks,
    model_constants,
    refine_anchors,
    rip_positions,
    score_demonstration,
    whitening,
)
from ripcli.recognise.matching import RipMatch, check_log, rip_log_density
from ripcli.recognise.scoring import (
    LOG_DENSITY_FLOOR,
    Score,
    headline,
    rip_orientation_parts,
    segment_orientation_term,
)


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
    approach, matched, anchors, anchor_distances = _match_batch(batch, demo, located)
    times, _ = interpolate_at(demo, anchors)
    rip_log_likelihoods = rip_log_density(anchor_distances, batch.spreads, demo.n_dims)
    pieces = _pieces_batch(batch, demo, anchors)
    raw = _piece_log_densities_batch(batch, pieces)
    off_model = np.add.reduceat((raw <= LOG_DENSITY_FLOOR).astype(np.float64), pieces.offsets) / pieces.counts
    values = np.maximum(raw, LOG_DENSITY_FLOOR, out=raw)
    weighted = np.add.reduceat(np.multiply(pieces.weights, values, out=values), pieces.offsets)
    totals = np.add.reduceat(pieces.weights, pieces.offsets)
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
        rip_orientation, orientation_errors = rip_orientation_parts(model, demo, columns[0][r0:r1])
        rip_term += rip_orientation  # 0.0 unless both carry orientation
        orientation_term = segment_orientation_term(model, demo, anchors[r0:r1])  # likewise
        durations = pieces.durations[s0:s1]
        scores.append(Score(
            log_likelihood=headline(sample_term, rip_term, orientation_term), sample_log_likelihood=sample_term,
            rip_log_likelihood=rip_term, orientation_log_likelihood=orientation_term,
            rip_orientation_errors=orientation_errors,
            segment_scores=segment_scores[s0:s1], segment_durations=durations, segment_off_model=off_model[s0:s1],
            rip_matches=rip_matches, n_samples=demo.n_samples,
            diagnosis=diagnose(model, demo, (approach[0][r0:r1], approach[1][r0:r1]), rip_matches,
                               off_model[s0:s1], durations)))
    return scores


def _match_batch(batch: _BatchConstants, demo: Demonstration,
                 located: FloatArray) -> tuple[tuple[np.ndarray, FloatArray], np.ndarray, FloatArray, FloatArray]:
    """fast._match for every RIP of every model: fast.match_blocks over the stacked RIPs (each
    model's chain its own), then refine_anchors."""
    previous = np.where(batch.rip_rank > 0, np.arange(len(located)) - 1, -1)
    lasts = batch.rip_bounds[1:] - 1
    placed = np.broadcast_to(located[:, None, :], (len(located), demo.n_samples, demo.n_dims))
    matched, approach = match_blocks(demo, placed, batch.spreads, batch.time_spreads, batch.normalised_times,
                                     previous, lasts.tolist())
    anchors, anchor_distances = refine_anchors(demo.positions, located, matched)
    return approach, matched, anchors, anchor_distances


def _piece_log_densities_batch(batch: _BatchConstants, pieces: Pieces) -> FloatArray:
    """fast._piece_log_densities of every model's pieces: its whitening product per component, the
    squares, sums and weights per (component, row) pair, and the log-sum-exp of a segment of several
    components, fast.SAMPLE_BLOCK rows of a piece at a time (each row's value is computed alone)."""
    offsets, counts = pieces.offsets, pieces.counts
    whiten, norms = whitening(batch, pieces)  # type: ignore[arg-type]  # the fields it reads, stacked
    raw = np.empty(int(counts.sum()))
    for s, components in enumerate(batch.component_slices):
        o, m = int(offsets[s]), int(counts[s])
        k = components.stop - components.start
        for lo, hi in fast.row_blocks(m):
            rows = pieces.rows_of(s, lo, hi).T
            terms = np.empty((k, hi - lo))
            for j, c in enumerate(range(components.start, components.stop)):
                white = np.matmul(whiten[c], rows)
                white *= white
                terms[j] = batch.log_weights[c] + -0.5 * (norms[c, 0] + white.sum(axis=0))
            if k == 1:  # logsumexp of one term is the term
                raw[o + lo:o + hi] = terms[0]
                continue
            peak = terms.max(axis=0)  # finite: the weights sum to 1, so some log weight is finite
            raw[o + lo:o + hi] = peak + np.log(np.exp(terms - peak).sum(axis=0))
    return raw


def _pieces_batch(batch: _BatchConstants, demo: Demonstration, anchors: FloatArray) -> Pieces:
    """fast._pieces of every model: each piece between its interpolated anchor points."""
    n = demo.n_samples
    ends_u = np.append(anchors, [0.0, float(n - 1)])
    u_start, u_end = ends_u[batch.starts], ends_u[batch.ends]
    n_segments = len(u_start)
    ends_t, ends_p = interpolate_at(demo, np.concatenate([u_start, u_end]))
    t_start, t_end, p_start, p_end = ends_t[:n_segments], ends_t[n_segments:], ends_p[:n_segments], ends_p[n_segments:]
    origins, maps, lengths = _piece_frames_batch(batch, demo, p_start, p_end)
    return cut_pieces(demo, u_start, u_end, origins, maps, lengths, t_start, t_end, p_start, p_end)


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
