r"""A model updated with new demonstrations, without the old logs (``characterise --updatable`` / ``--update``).

Not a step of the paper, but its reading of RIPs as hypotheses "that can be rejected as newer
trajectories are added to the dataset" (section 1, 2.1.1). Two functions:

:func:`model_statistics`  what an update needs, taken off a characterisation (``--updatable``): per RIP
    the count of its points (and a pair's frame length), per segment the count of pieces, step 3's
    floor, the least-explained training piece's mean log-likelihood and, per component, N_k, the
    sums and the scatter of the resampled rows in the segment's normalised frame
    (``ripcli.gmm.mixture_statistics``); culling's variance threshold.
:func:`update_model`  each new demonstration is matched to the model's RIPs (recognition's ordered
    match, ``ripcli.recognise.matching``). A RIP whose eq. 5 variance over old and new points would
    exceed the threshold it was kept under (2.1.1, step 1.2.2) is contradicted -- too far, or out of
    temporal order when the logs' nearest passes anywhere would keep it (2.1.2) -- and the paper
    rejects it. Rejecting a RIP joins the segments on either side; their old pieces are gone, so the
    joined segment is refitted to pseudo-pieces drawn from their mixtures in the new logs' scenes
    (``_drop_rip``). Where that needs the old logs (an aligned segment, an object frame) the update
    refuses, naming each RIP, the demonstration and the reason (:class:`UpdateRefused`). New RIP
    candidates are never searched for: the old demonstrations, absent, could not confirm them.
    Then every RIP's mean, spread, time and speed are updated from its count (eq. 4-5), every
    segment's pieces are cut at the matches and normalised as recognition does (its kind, roll
    reference, object frame and, for an aligned segment, the aligned time). Its mixture's structure is
    revised first by split and merge moves on the stored statistics (``ripcli.gmm.restructure``: a
    component split along its scatter's principal axis, as 2.1.4 splits, or two pooled), each made
    only when it raises the new rows' likelihood by more than MOVE_MARGIN before they are fitted (a
    prediction, as leave-one-piece-out selection judges a size; not for a segment with routes); then
    it is updated by incremental EM over the new rows with the stored statistics fixed
    (``ripcli.gmm.incremental_em``).
    (With DRAWN_REFIT, off by default since the measurement in docs/design.md, a segment whose new piece
    is still explained more than POOR_MARGIN below the least-explained training piece is refitted by
    the split/merge EM of 2.1.4 on the new rows plus as many rows drawn from the old mixture.) Calibration
    gains each new demonstration's training score and its leave-one-out score (under the model
    updated without it); the old scores are kept as they were.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.entry import Characterisation
from ripcli.characterise.orientation import relative_orientations, rip_orientation
from ripcli.characterise.rip_search import template_features
from ripcli.characterise.segment_fit import SIZE_RULE, physical_floor, selection_options
from ripcli.characterise.segmentation import segment_samples
from ripcli.characterise.update_orientation import (
    orientation_rows,
    rip_orientation_statistics,
    segment_orientation_statistics,
    updated_rip_orientation,
    updated_segment_orientation,
)
from ripcli.core.demonstration import Demonstration, speeds_at
from ripcli.core.frames import roll_reference
from ripcli.core.normalisation import FULL, MIN_SEGMENT_LENGTH, TRANSLATE, piece_normalisation
from ripcli.core.rips import PAIR
from ripcli.errors import DataError
from ripcli.gmm import (
    GaussianMixture,
    MixtureStatistics,
    fit_mixture,
    incremental_em,
    log_density,
    log_overlap,
    mixture_statistics,
    restructure,
    sample,
)
from ripcli.model import (
    BehaviourModel,
    Calibration,
    ModelRip,
    RipStatistics,
    SegmentModel,
    SegmentStatistics,
    UpdateStatistics,
)
from ripcli.recognise import (
    check_log,
    match_costs,
    ordered_assignment,
    place_rips,
    score_demonstration,
    segment_rows,
)

__all__ = ["POOR_MARGIN", "RipRejection", "SegmentUpdate", "Update", "UpdateRefused", "model_statistics",
           "update_model", "with_statistics"]

DRAWN_REFIT = False  # the refit from rows drawn from the old mixture where a new piece is poor (docs/design.md)
MOVE_BIC = False  # each split/merge a BIC test (the new pieces' gain, old + new evidence): off, measured (design.md)
MOVE_MARGIN = 0.0  # nats/row: a split or merge on the statistics is made when it raises the new rows' likelihood more
POOR_MARGIN = 0.0  # nats/row: a new piece this far below the least-explained training piece is poorly explained
REMEDY = ("re-characterise with --updatable (from the old logs), or pass the old logs with the new ones "
          "to characterise")


class UpdateRefused(DataError):
    """The new demonstrations contradict the model's RIPs; the message names each, and why."""


@dataclass(frozen=True)
class RipRejection:
    """A RIP a new demonstration contradicts: its index, label, the demonstration and why."""

    rip: int
    label: str
    demonstration: str
    reason: str


@dataclass(frozen=True)
class SegmentUpdate:
    """How one segment was updated: "statistics" (incremental EM), "split-merge" (moves on the statistics,
    then incremental EM) or "refit" (split/merge on the new rows and rows drawn from the old mixture,
    only with DRAWN_REFIT); the worst new piece's mean log-likelihood (nats/row)
    against the least-explained training piece's."""

    index: int
    how: str
    new_log_likelihood: float
    training_least: float
    components: tuple[int, int]  # before, after


@dataclass(frozen=True, eq=False)
class Update:
    """The updated model and what the update did."""

    model: BehaviourModel
    segments: tuple[SegmentUpdate, ...]
    n_new: int
    notes: tuple[str, ...]
    rejected: tuple[RipRejection, ...] = ()  # RIPs of the old model dropped (their indices in the model as it was)


# ---------------------------------------------------------------------------------------- --updatable

def check_updatable_config(config: CharacteriseConfig) -> None:
    """--updatable keeps the statistics of the default EM with step 3's physical floor only."""
    if config.em != "default" or config.covariance_floor is not None:
        raise DataError("--updatable needs the default EM with the physical floor (not --em literal or a "
                        "relative covariance floor): an update refits with that floor.")


def model_statistics(result: Characterisation, config: CharacteriseConfig,
                     demos: Sequence[Demonstration] | None = None) -> UpdateStatistics:
    """The statistics ``update_model`` needs, from a characterisation (its normalised pieces and mixtures);
    an oriented model's orientation statistics too (``update_orientation``), which need the ``demos``."""
    check_updatable_config(config)
    model = result.model
    n = len(result.segments[0].pieces)
    oriented = demos is not None and model.oriented
    if model.oriented and demos is None:
        raise ValueError("an oriented model's update statistics need its demonstrations.")
    rips = []
    for rip, found in zip(result.kept, model.rips, strict=True):
        orientation = None
        if oriented and found.orientation_spread is not None:
            assert demos is not None
            frame = found.orientation_frame if found.oriented else rip_orientation(
                demos, rip.sample_indices, rip.fiducials).frame  # type: ignore[union-attr]
            q = np.vstack([relative_orientations(demo, [i], frame)
                           for demo, i in zip(demos, rip.sample_indices, strict=True)])
            orientation = rip_orientation_statistics(q, frame)
        rips.append(RipStatistics(n=len(rip.sample_indices),
                                  length=float(rip.offset[0] / (1.0 + rip.K)) if rip.kind == PAIR else None,
                                  orientation=orientation))
    rip_indices = np.array([rip.sample_indices for rip in result.kept], dtype=np.int64).reshape(-1, n)
    orientations = segment_orientation_statistics(model, demos, rip_indices, result.segments,
                                                  config.samples_per_segment, config.time_floor) \
        if demos is not None and model.oriented else [None] * len(model.segments)
    segments = []
    for segment, piece_model, turned in zip(result.segments, model.segments, orientations, strict=True):
        rows = segment_samples(segment, config.samples_per_segment)
        per_piece = log_density(rows, piece_model.mixture).reshape(len(segment.pieces), -1).mean(axis=1)
        segments.append(SegmentStatistics(n=len(segment.pieces), floor=physical_floor(segment, config),
                                          log_likelihood_min=float(per_piece.min()),
                                          mixture=mixture_statistics(rows, piece_model.mixture),
                                          orientation=turned))
    return UpdateStatistics(n_demonstrations=n, rip_variance_threshold=float(result.threshold),
                            samples_per_segment=config.samples_per_segment, rips=rips, segments=tuple(segments))


def with_statistics(result: Characterisation, config: CharacteriseConfig,
                    demos: Sequence[Demonstration] | None = None) -> BehaviourModel:
    """The characterised model carrying its update statistics (model format 1.7; an oriented model's need
    its ``demos``)."""
    return replace(result.model, statistics=model_statistics(result, config, demos))


# ------------------------------------------------------------------------------------------ --update

def _resample_rows(rows: np.ndarray, n: int) -> np.ndarray:
    """A piece's rows (t, x...) at n times uniform over its t (characterise's resampling, 2.1.3)."""
    t = rows[:, 0]
    if len(rows) < 2 or t[-1] <= t[0]:
        return np.repeat(rows[:1], n, axis=0)
    grid = np.linspace(t[0], t[-1], n)
    return np.column_stack([grid, *[np.interp(grid, t, rows[:, k]) for k in range(1, rows.shape[1])]])


def _rip_features(rip: ModelRip, stats: RipStatistics, demo: Demonstration, index: int) -> np.ndarray:
    """The demonstration's point at sample ``index`` in the RIP's template frame (eq. 3; a pair: eq. 1's frame
    with x scaled to the stored length), as characterise measured the RIP's points."""
    return template_features(demo, rip.kind, rip.fiducials, length=stats.length, frame=rip.frame,
                             reference=rip.reference)[index]


def _combined(mean: np.ndarray, variance: float, n: int, points: np.ndarray) -> tuple[np.ndarray, float]:
    """Eq. 4-5 over the n old points (their mean and mean squared distance) and the new ``points``."""
    m = len(points)
    total = (n * mean + points.sum(axis=0)) / (n + m)
    squares = n * (variance + float(np.sum((mean - total) ** 2))) + float(np.sum((points - total) ** 2))
    return total, squares / (n + m)


def _match(model: BehaviourModel, demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
    """Per RIP: the ordered match's sample (recognition's, in the model's order) and the nearest pass's
    sample anywhere in the log."""
    placed = place_rips(model, demo)
    costs, distances = match_costs(model, demo, placed)
    return ordered_assignment(costs)[0], distances.argmin(axis=1)


def _rejections(model: BehaviourModel, stats: UpdateStatistics, demos: Sequence[Demonstration],
                names: Sequence[str], matches: list[tuple[np.ndarray, np.ndarray]]) -> list[RipRejection]:
    """The paper's tests on each RIP with the new points added: its eq. 5 variance over old and new
    points must stay below the threshold it was kept under (2.1.1, step 1.2.2), the new points taken
    where the logs pass it in the model's order (2.1.2). Over the threshold there, but not at the
    logs' nearest passes anywhere: out of temporal order; over it at those too: too far."""
    found = []
    threshold = stats.rip_variance_threshold
    for r, rip in enumerate(model.rips):
        n = stats.rips[r].n
        ordered = np.array([_rip_features(rip, stats.rips[r], demo, int(m[0][r])) for demo, m in zip(demos, matches,
                                                                                                   strict=True)])
        _, variance = _combined(rip.offset, rip.spread ** 2, n, ordered)
        if variance <= threshold:
            continue
        nearest = np.array([_rip_features(rip, stats.rips[r], demo, int(m[1][r])) for demo, m in zip(demos, matches,
                                                                                                   strict=True)])
        _, anywhere = _combined(rip.offset, rip.spread ** 2, n, nearest)
        far = [name for name, point in zip(names, ordered, strict=True)
               if float(np.sum((point - rip.offset) ** 2)) > threshold]
        who = ", ".join(far) if far else ", ".join(names)
        limit = math.sqrt(threshold) * 1000
        if anywhere <= threshold:
            reason = (f"out of temporal order: passed in the model's order its spread over old and new "
                      f"demonstrations would be {math.sqrt(variance) * 1000:.3g} mm, over the {limit:.3g} mm it was "
                      f"kept under; only out of order ({math.sqrt(anywhere) * 1000:.3g} mm) would it hold")
        else:
            gap = max(float(np.linalg.norm(point - rip.offset)) for point in nearest) * 1000
            reason = (f"too far: the new demonstrations pass up to {gap:.3g} mm from it, and its spread over old and "
                      f"new would be {math.sqrt(anywhere) * 1000:.3g} mm, over the {limit:.3g} mm it was kept under")
        found.append(RipRejection(r, rip.label, who, reason))
    return found


def _updated_rip(rip: ModelRip, stats: RipStatistics, demos: Sequence[Demonstration],
                 matched: Sequence[np.ndarray], r: int) -> tuple[ModelRip, RipStatistics]:
    indices = [int(m[r]) for m in matched]
    points = np.array([_rip_features(rip, stats, demo, i) for demo, i in zip(demos, indices, strict=True)])
    mean, variance = _combined(rip.offset, rip.spread ** 2, stats.n, points)  # a pair's x is length (1 + K)
    times = np.array([demo.times[i] / demo.duration for demo, i in zip(demos, indices, strict=True)])
    t_mean, t_var = _combined(np.array([rip.normalised_time]), rip.time_spread ** 2, stats.n, times[:, None])
    n, m = stats.n, len(demos)
    speed = None if rip.speed is None else float(
        (n * rip.speed + sum(float(speeds_at(demo, [i])[0]) for demo, i in zip(demos, indices, strict=True))) / (n + m))
    K = float(mean[0] / float(stats.length) - 1.0) if rip.kind == PAIR else None
    return (replace(rip, offset=mean, K=K, spread=math.sqrt(variance), normalised_time=float(t_mean[0]),
                    time_spread=math.sqrt(t_var), speed=speed), replace(stats, n=n + m))


def _with_rip_orientation(model: BehaviourModel, r: int, rip: ModelRip, stats: RipStatistics,
                          demos: Sequence[Demonstration], matched: Sequence[np.ndarray]
                          ) -> tuple[ModelRip, RipStatistics]:
    """The updated RIP's tool orientation from its stored statistics and the new logs (``update_orientation``);
    unchanged for a position-only RIP."""
    if stats.orientation is None:
        return rip, stats
    turned, orientation = updated_rip_orientation(model, r, stats.orientation, demos, [int(m[r]) for m in matched])
    return replace(rip, orientation_spread=turned.orientation_spread, orientation=turned.orientation,
                   orientation_frame=turned.orientation_frame), replace(stats, orientation=orientation)


def _route_of(old: SegmentModel, mixture: GaussianMixture) -> tuple[int, ...] | None:
    """Routes for a refitted mixture's components: each the route of the old component it overlaps most."""
    if old.routes is None:
        return None
    routes = []
    for k in range(mixture.n_components):
        one = GaussianMixture(np.ones(1), mixture.means[k:k + 1], mixture.covariances[k:k + 1])
        overlaps = [log_overlap(one, GaussianMixture(np.ones(1), old.mixture.means[j:j + 1],
                                                     old.mixture.covariances[j:j + 1]))
                    for j in range(old.mixture.n_components)]
        routes.append(old.routes[int(np.argmax(overlaps))])
    present = sorted(set(routes))  # renumber without gaps, in the old numbering's order
    return tuple(present.index(r) for r in routes) if len(present) > 1 else None


def _drawn_pieces(mixture: GaussianMixture, n: int, n_rows: int, rng: np.random.Generator) -> np.ndarray:
    """n pseudo-pieces of n_rows rows each drawn from the old mixture, each sorted by time (a piece's rows
    run forward in time, as a resampled piece's do)."""
    rows = sample(mixture, n * n_rows, rng).reshape(n, n_rows, -1)
    order = np.argsort(rows[:, :, 0], axis=1)
    return np.take_along_axis(rows, order[:, :, None], axis=1).reshape(n * n_rows, -1)


def _updated_segment(index: int, segment: SegmentModel, stats: SegmentStatistics, pieces: list[np.ndarray],
                     durations: np.ndarray, config: CharacteriseConfig, rng: np.random.Generator,
                     n_rows: int, restructure_moves: bool = True
                     ) -> tuple[SegmentModel, SegmentStatistics, SegmentUpdate]:
    X_new = np.vstack(pieces)
    start, old = segment.mixture, stats.mixture
    how, moves = "statistics", 0
    if restructure_moves and segment.routes is None:  # split/merge on the statistics, judged by the new pieces
        start, old, moves = restructure(segment.mixture, stats.mixture, pieces, min_eigenvalue=stats.floor,
                                        margin=MOVE_MARGIN,
                                        n_effective=_new_observations(durations, n_rows, config)
                                        * (stats.n + len(pieces)) / len(pieces) if MOVE_BIC else None)
    mixture, total = incremental_em(start, old, X_new, min_eigenvalue=stats.floor)
    scores = [float(log_density(p, mixture).mean()) for p in pieces]
    how, routes = ("split-merge" if moves else how), segment.routes
    if DRAWN_REFIT and min(scores) < stats.log_likelihood_min - POOR_MARGIN:  # the new pieces poorly explained
        old_rows = _drawn_pieces(segment.mixture, stats.n, n_rows, rng)
        X = np.vstack([old_rows, X_new])
        groups = np.repeat(np.arange(stats.n + len(pieces)), n_rows)  # one group per (drawn or new) piece
        fit = fit_mixture(X, rng=rng, max_outer=config.iterations, max_em=config.em_iterations, floor=stats.floor,
                          covariance=config.covariance,
                          groups=groups if config.selection in SIZE_RULE else None,
                          **(selection_options(config) if config.selection in SIZE_RULE else {}))
        mixture, how = fit.mixture, "refit"
        total = mixture_statistics(X, mixture)
        routes = _route_of(segment, mixture)
        scores = [float(log_density(p, mixture).mean()) for p in pieces]
    n, m = stats.n, len(pieces)
    mean, variance = _combined(np.array([segment.duration_mean]), segment.duration_std ** 2, n, durations[:, None])
    updated = replace(segment, mixture=mixture, duration_mean=float(mean[0]), duration_std=math.sqrt(variance),
                      routes=routes)
    new_stats = SegmentStatistics(n=n + m, floor=stats.floor,
                                  log_likelihood_min=min(stats.log_likelihood_min, min(scores)),
                                  mixture=MixtureStatistics(total.counts, total.sums, total.scatters))
    return updated, new_stats, SegmentUpdate(index, how, min(scores), stats.log_likelihood_min,
                                             (segment.mixture.n_components, mixture.n_components))


def _new_observations(durations: np.ndarray, n_rows: int, config: CharacteriseConfig) -> float:
    """The new pieces' independent observations (with MOVE_BIC, scaled to the old and new pieces' count
    for the BIC's n), as model selection counts a segment's
    (``segment_fit.independent_observations``: at most one per observation_interval, at most n_rows a piece)."""
    if config.observation_interval is None:
        return float(len(durations) * n_rows)
    return max(float(np.minimum(n_rows, 1.0 + np.asarray(durations) / config.observation_interval).sum()), 1.0)


def _joinable(model: BehaviourModel, r: int) -> str | None:
    """Why RIP r cannot be dropped from the statistics alone (None: it can): its segments' old pieces are
    redrawn from their mixtures in the new logs' scenes, which needs real time and world axes."""
    beside = [s for s in model.segments if r in (s.start_rip, s.end_rip)]
    if not beside:
        return "no segment ends at it"
    if any(s.timing is not None for s in beside):
        return "a segment beside it is aligned in time (--align dtw)"
    if any(model.segment_frame(s) is not None for s in beside) or model.rips[r].object_frame is not None:
        return "it is in an object's frame"
    if model.oriented:
        return "the model carries the tool's orientation, whose pieces cannot be redrawn in a scene"
    if len(beside) == 1 and (beside[0].start_rip is None or beside[0].end_rip is None):
        return "it is the behaviour's only anchor on that side"
    return None


def _drop_rip(model: BehaviourModel, r: int, demos: Sequence[Demonstration], matched: Sequence[np.ndarray],
              config: CharacteriseConfig, rng: np.random.Generator) -> BehaviourModel:
    """The model without RIP r (rejected, 2.1.1): the segments on either side joined into one, fitted by the
    split/merge EM to pseudo-pieces. Each old piece of the two segments is redrawn from their mixtures
    (rows of (t, x_n) drawn per segment, the second's t after the first's mean duration), mapped back to
    the world with one new log's anchors and RIP r's place in that log's scene (the scene the old log
    had is not stored), then normalised as the joined segment; the new logs are added afterwards by the
    ordinary update. RIP indices after r move down by one."""
    stats = model.statistics
    assert stats is not None
    n_rows = stats.samples_per_segment
    before = next((k for k, s in enumerate(model.segments) if s.end_rip == r), None)
    after = next((k for k, s in enumerate(model.segments) if s.start_rip == r), None)
    parts = [k for k in (before, after) if k is not None]
    start_rip = model.segments[before].start_rip if before is not None else None
    end_rip = model.segments[after].end_rip if after is not None else None
    geometry = []  # per new log: (its start anchor or None, RIP r's place, its end anchor or None)
    for demo, match in zip(demos, matched, strict=True):
        placed = place_rips(model, demo)
        start = None if start_rip is None else demo.positions[int(match[start_rip])]
        end = None if end_rip is None else demo.positions[int(match[end_rip])]
        geometry.append((start, placed[r, int(match[r])], end))
    kind = FULL if start_rip is not None and end_rip is not None and all(
        np.linalg.norm(e - a) >= MIN_SEGMENT_LENGTH for a, _, e in geometry) else TRANSLATE
    reference = roll_reference(np.array([e - a for a, _, e in geometry])) \
        if kind == FULL and model.n_dims == 3 else None
    n = stats.segments[parts[0]].n
    pieces = []
    for i in range(n):
        start, via, end = geometry[i % len(geometry)]
        joined = piece_normalisation(kind, start, end, reference)
        rows, offset = [], 0.0
        for k in parts:
            segment = model.segments[k]
            ends = (start, via) if k == before else (via, end)
            own = piece_normalisation(segment.kind, ends[0] if segment.start_rip is not None else None,
                                      ends[1] if segment.end_rip is not None else None, segment.reference)
            drawn = sample(segment.mixture, n_rows, rng)
            drawn = drawn[np.argsort(drawn[:, 0])]
            rows.append(np.column_stack([drawn[:, 0] + offset, joined.apply(own.invert(drawn[:, 1:]))]))
            offset += segment.duration_mean
        piece = np.vstack(rows)
        pieces.append(piece[np.linspace(0, len(piece) - 1, n_rows).round().astype(int)])
    X = np.vstack(pieces)
    lengths = [np.linalg.norm(e - a) for a, _, e in geometry] if kind == FULL else [1.0]
    spatial = np.full(model.n_dims, config.position_floor)
    spatial[0] /= float(np.mean(lengths)) if kind == FULL else 1.0
    floor = np.concatenate([[config.time_floor], spatial]) ** 2
    fit = fit_mixture(X, rng=rng, max_outer=config.iterations, max_em=config.em_iterations, floor=floor,
                      covariance=config.covariance, groups=np.repeat(np.arange(n), n_rows))
    joined_segment = SegmentModel(
        start_rip=start_rip, end_rip=end_rip, kind=kind,
        duration_mean=float(sum(model.segments[k].duration_mean for k in parts)),
        duration_std=float(math.sqrt(sum(model.segments[k].duration_std ** 2 for k in parts))),
        mixture=fit.mixture, reference=reference)
    joined_stats = SegmentStatistics(
        n=n, floor=floor, mixture=mixture_statistics(X, fit.mixture),
        log_likelihood_min=float(min(log_density(p, fit.mixture).mean() for p in pieces)))

    def moved(index: int | None) -> int | None:
        return index if index is None or index < r else index - 1

    segments, segment_stats = [], []
    for k, segment in enumerate(model.segments):
        if k == parts[0]:
            segment, statistics = joined_segment, joined_stats
        elif k in parts:
            continue
        else:
            statistics = stats.segments[k]
        segments.append(replace(segment, start_rip=moved(segment.start_rip), end_rip=moved(segment.end_rip)))
        segment_stats.append(statistics)
    kept = [rip for k, rip in enumerate(model.rips) if k != r]
    statistics = replace(stats, rips=tuple(x for k, x in enumerate(stats.rips) if k != r),
                         segments=tuple(segment_stats))
    return replace(model, rips=tuple(kept), segments=tuple(segments), statistics=statistics)


def _apply(model: BehaviourModel, demos: Sequence[Demonstration], names: Sequence[str],
           config: CharacteriseConfig, rng: np.random.Generator,
           dropped: list[RipRejection] | None = None, restructure_moves: bool = True
           ) -> tuple[BehaviourModel, tuple[SegmentUpdate, ...]]:
    """The update of ``model`` with ``demos``; each rejected RIP dropped first (``_drop_rip``, one at a time,
    the first in temporal order), and recorded in ``dropped``."""
    while True:
        stats = model.statistics
        assert stats is not None
        matches = [_match(model, demo) for demo in demos]
        rejected = _rejections(model, stats, demos, names, matches)
        if not rejected:
            break
        blocked = [(r, _joinable(model, r.rip)) for r in rejected]
        refused = [(r, why) for r, why in blocked if why is not None]
        if refused or len(model.rips) - 1 < 1:
            listed = "; ".join(f"RIP {r.rip} ({r.label}) by {r.demonstration}: {r.reason}"
                               + (f" (cannot be dropped without the old logs: {why})" if why else "")
                               for r, why in (refused or blocked))
            raise UpdateRefused(f"the new demonstrations contradict the model's RIPs, which the paper then "
                                f"rejects (2.1.1): {listed}; {REMEDY}.")
        first = rejected[0]
        if dropped is not None:
            dropped.append(first)
        model = _drop_rip(model, first.rip, demos, [m[0] for m in matches], config,
                          np.random.default_rng(rng.integers(0, 2**63 - 1)))
    matched = [m[0] for m in matches]
    new_rips, rip_stats = [], []
    for r, rip in enumerate(model.rips):
        updated, updated_stats = _updated_rip(rip, stats.rips[r], demos, matched, r)
        updated, updated_stats = _with_rip_orientation(model, r, updated, updated_stats, demos, matched)
        new_rips.append(updated)
        rip_stats.append(updated_stats)
    times = [rip.normalised_time for rip in new_rips]
    if any(b < a for a, b in zip(times, times[1:], strict=False)):
        raise UpdateRefused(f"the updated RIPs would be out of temporal order (normalised times "
                            f"{', '.join(f'{t:.3g}' for t in times)}): the new demonstrations contradict the "
                            f"model's order (2.1.2); {REMEDY}.")
    n_rows = stats.samples_per_segment
    rows = [segment_rows(model, demo, match.astype(np.float64)) for demo, match in zip(demos, matched, strict=True)]
    new_segments, segment_stats, report = [], [], []
    resampled = [[_resample_rows(r[s], n_rows) for s in range(len(model.segments))] for r in rows]
    turned = [orientation_rows(model, demo, match, [p[:, 0] for p in pieces]) if model.oriented
              else [None] * len(model.segments) for demo, match, pieces in zip(demos, matched, resampled, strict=True)]
    for s, segment in enumerate(model.segments):
        pieces = [r[s] for r in resampled]
        durations = np.array([float(r[s][-1, 0] - r[s][0, 0]) if segment.timing is None else
                              _real_duration(demo, segment, match) for r, demo, match in
                              zip(rows, demos, matched, strict=True)])
        updated, updated_stats, done = _updated_segment(s, segment, stats.segments[s], pieces, durations, config,
                                                        np.random.default_rng(rng.integers(0, 2**63 - 1)), n_rows,
                                                        restructure_moves)
        if segment.orientation is not None and stats.segments[s].orientation is not None:
            oriented_pieces = [t[s] for t in turned if t[s] is not None]
            orientation, orientation_stats = updated_segment_orientation(
                segment.orientation, stats.segments[s].orientation, oriented_pieces)  # type: ignore[arg-type]
            updated = replace(updated, orientation=orientation)
            updated_stats = replace(updated_stats, orientation=orientation_stats)
        new_segments.append(updated)
        segment_stats.append(updated_stats)
        report.append(done)
    statistics = replace(stats, n_demonstrations=stats.n_demonstrations + len(demos), rips=tuple(rip_stats),
                         segments=tuple(segment_stats))
    return replace(model, rips=tuple(new_rips), segments=tuple(new_segments), statistics=statistics), tuple(report)


def _real_duration(demo: Demonstration, segment: SegmentModel, matched: np.ndarray) -> float:
    """s: an aligned segment's piece's real duration, from its anchors' sample times."""
    start = 0 if segment.start_rip is None else int(matched[segment.start_rip])
    end = demo.n_samples - 1 if segment.end_rip is None else int(matched[segment.end_rip])
    return float(demo.times[end] - demo.times[start])


def update_model(model: BehaviourModel, demos: Sequence[Demonstration], config: CharacteriseConfig, *,
                 rng: np.random.Generator, names: Sequence[str] | None = None,
                 provenance: Mapping[str, Any] | None = None, restructure_moves: bool = True) -> Update:
    """The model updated with ``demos`` (module docstring): UpdateRefused when they contradict a RIP,
    DataError when the model has no statistics or a demonstration does not fit it."""
    names = list(names) if names is not None else [f"demonstration {i}" for i in range(len(demos))]
    if model.statistics is None:
        raise DataError(f"the model has no update statistics; {REMEDY}.")
    if not demos:
        raise DataError("--update needs at least one new demonstration.")
    for name, demo in zip(names, demos, strict=True):
        try:
            check_log(model, demo)
        except DataError as exc:
            raise DataError(f"{name}: {exc}") from exc
    dropped: list[RipRejection] = []
    updated, report = _apply(model, demos, names, config, rng, dropped, restructure_moves)
    calibration = model.calibration
    if calibration is not None:
        training, held_out, stretches = [], [], []
        for i, demo in enumerate(demos):
            training.append(score_demonstration(updated, demo).log_likelihood)
            others = [d for j, d in enumerate(demos) if j != i]
            without = model if not others else _apply(model, others, [n for j, n in enumerate(names) if j != i],
                                                      config, np.random.default_rng([i, 1]),
                                                      restructure_moves=restructure_moves)[0]
            held_out_score = score_demonstration(without, demo)
            held_out.append(held_out_score.log_likelihood)
            stretches.append(held_out_score.worst_stretch)
        kept = calibration.loo_stretches is not None and not np.isnan(stretches).any()  # the worst-stretch rule's
        calibration = Calibration(training_scores=np.concatenate([calibration.training_scores, training]),
                                  loo_scores=np.concatenate([calibration.loo_scores, held_out]),
                                  loo_stretches=np.concatenate([calibration.loo_stretches, stretches]) if kept
                                  else None)
    notes = tuple(f"rejected RIP {r.rip} ({r.label}) of the model, {r.reason} ({r.demonstration}); the segments "
                  f"beside it were joined and refitted from draws of their mixtures" for r in dropped) + (
        "no new RIP candidates were searched for: the old demonstrations are not here to confirm them "
        "(re-characterise with every log to find new RIPs)",)
    stats = model.statistics
    if model.oriented and (any(r.orientation is None for r, rip in zip(stats.rips, model.rips, strict=True)
                               if rip.orientation_spread is not None)
                           or any(s.orientation is None for s in stats.segments)):
        notes += ("the tool's orientation was kept as it was where the model's statistics have none for it "
                  "(a model made --updatable before orientation statistics: re-characterise with --updatable)",)
    merged = {**dict(model.provenance), **dict(provenance or {})}
    return Update(model=replace(updated, calibration=calibration, provenance=merged), segments=report,
                  n_new=len(demos), notes=notes, rejected=tuple(dropped))
