r"""The tool's orientation in a model updated without the old logs (``characterise --update`` on an oriented
model; issues 30 and 32). Not in the paper; the orientation's counterpart of ``ripcli.characterise.update``.

Per RIP (:class:`ripcli.model.RipOrientationStatistics`): the mean rotation is the eigenvector method
(Markley et al. 2007, ``ripcli.core.rotations.mean_rotation``): the leading eigenvector of
M = sum_i q_i q_i^T. M is a sum, so M_old + sum_new q q^T gives the mean over old and new points
exactly. The RMS spread is not a function of finitely many sums (a geodesic angle is not polynomial in
q), so the old points' squared angles to the new mean m' are taken in the tangent space at the old mean
m: with r_i = log(m^-1 q_i) and d = log(m^-1 m'), sum_i |r_i - d|^2 = S - 2 d . T + n |d|^2 (the stored
S = sum |r_i|^2 and T = sum r_i): the parallel-axis rule, exact in that tangent space and off from the
geodesic angles by O(|d| |r|^2) (a 0.5 degree shift of a 5 degree spread: under 0.01 degree). New points
enter with their exact angles. The frame stays the one characterise chose (the stored ``frame``, kept for a
loose RIP too); the RIP carries a mean when the updated spread is within LOOSE_DEGREES.

A new log's point at a RIP: among the samples of the rest around the ordered match (contiguous, within the
RIP's position tolerance, as recognition's ``rip_orientation_errors`` takes them), the one nearest the
RIP's mean orientation -- characterise puts a RIP at the turn's extreme of a rest -- or the match itself
for a RIP without a mean.

Per segment (:class:`ripcli.model.OrientationStatistics`): the mixture over (t, r) in the tangent space at
the segment's base rotation (kept: moving it would move every stored row) is updated by incremental EM
(``ripcli.gmm.incremental_em``) in the coordinates the fit used (each column scaled by its floor's root,
step 3's floor 1 there: ``characterise.orientation.time_ordered_fit``), from the new pieces' rows (t, r)
resampled at the positions' times. No split or merge: the orientation fit sizes its mixture by BIC over
components laid out in time, not by the split/merge moves.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ripcli.characterise.orientation import LOOSE_DEGREES, ORIENTATION_FLOOR, relative_orientations
from ripcli.core import rotations
from ripcli.core.demonstration import Demonstration
from ripcli.core.normalisation import Segment
from ripcli.gmm import GaussianMixture, MixtureStatistics, affine_mixture, incremental_em, mixture_statistics
from ripcli.model import (
    BehaviourModel,
    ModelRip,
    OrientationStatistics,
    RipOrientationStatistics,
    SegmentOrientation,
)
from ripcli.recognise import rip_tolerances
from ripcli.recognise.scoring import segment_orientation_rows

__all__ = ["combine_rip_orientation", "mean_from_outer", "orientation_rows", "rip_orientation_statistics",
           "segment_orientation_statistics", "updated_rip_orientation", "updated_segment_orientation"]


def mean_from_outer(outer: np.ndarray) -> np.ndarray:
    """The eigenvector mean of rotations from their summed outer products M (4, 4): the unit leading
    eigenvector, w >= 0 (``rotations.mean_rotation``'s sign rule)."""
    _, vectors = np.linalg.eigh(0.5 * (outer + outer.T))
    mean = vectors[:, -1]
    if mean[3] < 0 or (mean[3] == 0 and mean[np.flatnonzero(mean)[0]] < 0):
        mean = -mean
    return mean / np.linalg.norm(mean)


def _sums(q: np.ndarray, mean: np.ndarray) -> tuple[np.ndarray, float]:
    tangents = rotations.log_map(mean, q)
    return tangents.sum(axis=0), float(np.sum(tangents ** 2))


def rip_orientation_statistics(q: np.ndarray, frame: str | None) -> RipOrientationStatistics:
    """The statistics of a RIP's relative orientations q (n, 4) in ``frame``'s axes."""
    q = rotations.unit(np.atleast_2d(q))
    outer = q.T @ q
    tangent, squares = _sums(q, mean_from_outer(outer))
    return RipOrientationStatistics(frame=frame, outer=outer, tangent_sum=tangent, squares=squares)


def _rest_sample(model: BehaviourModel, r: int, demo: Demonstration, at: int, frame: str | None,
                 mean: np.ndarray | None) -> int:
    """The sample of the rest around ``at`` whose orientation is nearest ``mean`` (module docstring)."""
    if mean is None:
        return at
    tolerance = rip_tolerances(model)[r]
    near = np.linalg.norm(demo.positions - demo.positions[at], axis=1) <= tolerance
    apart = np.flatnonzero(~near)
    first = int(apart[apart < at].max(initial=-1)) + 1
    last = int(apart[apart > at].min(initial=demo.n_samples)) - 1
    samples = np.arange(first, last + 1)
    angles = rotations.angles(mean, relative_orientations(demo, samples, frame))
    return int(samples[int(np.argmin(angles))])


def updated_rip_orientation(model: BehaviourModel, r: int, stats: RipOrientationStatistics,
                            demos: Sequence[Demonstration], matched: Sequence[int]
                            ) -> tuple[ModelRip, RipOrientationStatistics]:
    """RIP r with its orientation updated by the new logs' points (module docstring). Logs without the
    orientation (of the tool, or of the frame's fiducial) add none."""
    rip = model.rips[r]
    frame = stats.frame
    q = np.array([relative_orientations(demo, [_rest_sample(model, r, demo, int(at), frame, rip.orientation)],
                                        frame)[0]
                  for demo, at in zip(demos, matched, strict=True)
                  if demo.oriented and (frame is None or demo.fiducials[frame].oriented)]).reshape(-1, 4)
    mean, spread, combined = combine_rip_orientation(stats, q)
    agrees = spread <= LOOSE_DEGREES
    updated = replace(rip, orientation_spread=spread, orientation=mean if agrees else None,
                      orientation_frame=frame if agrees else None)
    return updated, combined


def combine_rip_orientation(stats: RipOrientationStatistics, q: np.ndarray
                            ) -> tuple[np.ndarray, float, RipOrientationStatistics]:
    """The mean (4,) and RMS spread (degrees) over the old points (``stats``; their count is the trace of
    the outer-product sum, each unit q adding 1, so logs without an orientation that updated the
    positions do not skew it) and new ones ``q`` (m, 4), and the statistics of all of them (module
    docstring: the mean exact, the old points' squared angles by the parallel-axis rule in the old
    mean's tangent space)."""
    n = float(np.trace(stats.outer))
    q = rotations.unit(np.asarray(q, dtype=np.float64).reshape(-1, 4)) if len(q) else np.zeros((0, 4))
    old_mean = mean_from_outer(stats.outer)
    outer = stats.outer + q.T @ q
    mean = mean_from_outer(outer)
    d = rotations.log_map(old_mean, mean[None, :])[0]
    old_squares = max(stats.squares - 2.0 * float(d @ stats.tangent_sum) + n * float(d @ d), 0.0)
    new_tangent, new_squares = _sums(q, mean) if len(q) else (np.zeros(3), 0.0)
    total = n + len(q)
    spread = min(float(np.degrees(np.sqrt((old_squares + new_squares) / total))), 180.0)
    return mean, spread, RipOrientationStatistics(frame=stats.frame, outer=outer,
                                                  tangent_sum=stats.tangent_sum - n * d + new_tangent,
                                                  squares=old_squares + new_squares)


def _resampled(rows: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Rows (t, r1, r2, r3) at the times ``grid`` (linear in each r column)."""
    if len(rows) < 2 or rows[-1, 0] <= rows[0, 0]:
        return np.column_stack([grid, np.repeat(rows[:1, 1:], len(grid), axis=0)])
    return np.column_stack([grid, *(np.interp(grid, rows[:, 0], rows[:, k]) for k in range(1, 4))])


def orientation_rows(model: BehaviourModel, demo: Demonstration, anchors: np.ndarray,
                     grids: Sequence[np.ndarray]) -> list[np.ndarray | None]:
    """Per segment, the log's (t, r) rows at the times ``grids[s]`` (the positions' resampled times; None
    where the segment or the log has no orientation): recognition's ``segment_orientation_rows`` (the
    tool's orientation in the segment's orientation axes at its base's tangent space) resampled."""
    found = segment_orientation_rows(model, demo, np.asarray(anchors, dtype=np.float64))
    return [None if item is None else _resampled(item[0], grid) for item, grid in zip(found, grids, strict=True)]


def _floor(config_time_floor: float) -> np.ndarray:
    return np.concatenate([[config_time_floor ** 2], np.full(3, ORIENTATION_FLOOR ** 2)])


def segment_orientation_statistics(model: BehaviourModel, demos: Sequence[Demonstration], rip_indices: np.ndarray,
                                   segments: Sequence[Segment], n_rows: int, time_floor: float
                                   ) -> list[OrientationStatistics | None]:
    """Per segment, the statistics of the training pieces' (t, r) rows under its orientation mixture
    (None for a position-only segment): the rows at the positions' resampled times (``resample_piece``)."""
    rows_per_demo = []
    for k, demo in enumerate(demos):
        grids = [np.linspace(0.0, segment.pieces[k].duration, n_rows) for segment in segments]
        rows_per_demo.append(orientation_rows(model, demo, rip_indices[:, k], grids))
    out: list[OrientationStatistics | None] = []
    for s, segment in enumerate(model.segments):
        rows = [found[s] for found in rows_per_demo]
        if segment.orientation is None or any(r is None for r in rows):
            out.append(None)
            continue
        out.append(OrientationStatistics(floor=_floor(time_floor),
                                         mixture=mixture_statistics(np.vstack(rows), segment.orientation.mixture)))
    return out


def _scaled(stats: MixtureStatistics, scale: np.ndarray) -> MixtureStatistics:
    return MixtureStatistics(stats.counts, stats.sums * scale, stats.scatters * np.outer(scale, scale))


def updated_segment_orientation(orientation: SegmentOrientation, stats: OrientationStatistics,
                                pieces: Sequence[np.ndarray]) -> tuple[SegmentOrientation, OrientationStatistics]:
    """The segment's orientation mixture updated by incremental EM over the new pieces' (t, r) rows with the
    stored statistics fixed, in the fit's scaled coordinates (floor 1 there); base, frame, routes kept."""
    if not pieces:
        return orientation, stats
    scale = 1.0 / np.sqrt(stats.floor)
    start = affine_mixture(orientation.mixture, scale, np.zeros(4))
    fitted, total = incremental_em(start, _scaled(stats.mixture, scale), np.vstack(pieces) * scale,
                                   min_eigenvalue=1.0)
    back = affine_mixture(fitted, 1.0 / scale, np.zeros(4))
    covariances = 0.5 * (back.covariances + np.transpose(back.covariances, (0, 2, 1)))
    mixture = GaussianMixture(weights=back.weights, means=back.means, covariances=covariances)
    return (replace(orientation, mixture=mixture),
            OrientationStatistics(floor=stats.floor, mixture=_scaled(total, 1.0 / scale)))
