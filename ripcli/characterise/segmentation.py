"""Segmentation of demonstrations at the RIPs (section 2.1.3): cut every demonstration at the kept RIPs
and normalise each piece with ripcli.core.normalisation's rule.

Stage module: numpy only.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.core.frames import roll_reference, segment_object_frame
from ripcli.core.normalisation import (
    FULL,
    MIN_SEGMENT_LENGTH,
    TRANSLATE,
    Segment,
    Subtrajectory,
    piece_in_object_frame,
    piece_normalisation,
)

MIN_PIECE_STEPS = 2         # a boundary piece of this many sample steps or fewer is no movement



def segment_bounds(demos: Sequence[Demonstration], rip_indices: FloatArray) -> list[tuple[int | None, int | None]]:
    """The (start RIP, end RIP) of every segment worth modelling, in order.

    rip_indices : (n_rips, N) sample index of each kept RIP in each demonstration, increasing down
    the columns. Every segment between two RIPs is kept. A boundary segment (trace start -> first
    RIP, last RIP -> trace end) is kept only when every demonstration moves in it: more than
    MIN_PIECE_STEPS sample steps and at least MIN_SEGMENT_LENGTH away from the RIP at some sample.
    Otherwise the behaviour starts (ends) at the RIP (module docstring).
    """
    rip_indices = np.asarray(rip_indices, dtype=np.int64).reshape(-1, len(demos))
    n_rips = len(rip_indices)
    kept: list[tuple[int | None, int | None]] = []
    if n_rips and all(_moves(demo, 0, int(rip_indices[0, k]), int(rip_indices[0, k]))
                      for k, demo in enumerate(demos)):
        kept.append((None, 0))
    kept += [(r, r + 1) for r in range(n_rips - 1)]
    if n_rips and all(_moves(demo, int(rip_indices[-1, k]), demo.n_samples - 1, int(rip_indices[-1, k]))
                      for k, demo in enumerate(demos)):
        kept.append((n_rips - 1, None))
    if not n_rips:
        kept.append((None, None))
    return kept


def _moves(demo: Demonstration, first: int, last: int, anchor: int) -> bool:
    """The piece [first, last] has more than MIN_PIECE_STEPS steps and leaves the anchor sample."""
    if last - first <= MIN_PIECE_STEPS:
        return False
    reach = np.linalg.norm(demo.positions[first:last + 1] - demo.positions[anchor], axis=1).max()
    return bool(reach >= MIN_SEGMENT_LENGTH)


def segment_demonstrations(demos: Sequence[Demonstration], rip_indices: FloatArray, *,
                           frames: Sequence[str | None] | None = None) -> tuple[Segment, ...]:
    """Cut every demonstration at the RIPs and normalise each piece (section 2.1.3).

    rip_indices : (n_rips, N) sample index of each kept RIP in each demonstration.
    frames : per kept RIP, the fiducial whose own frame its offset is in, or None (world). A segment
             whose two ends are in one object's frame is normalised in that frame, at the object's
             orientation at the piece's start (``piece_in_object_frame``).
    """
    rip_indices = np.asarray(rip_indices, dtype=np.int64).reshape(-1, len(demos))
    segments = []
    for start_rip, end_rip in segment_bounds(demos, rip_indices):
        spans = []
        for k, demo in enumerate(demos):
            first = 0 if start_rip is None else int(rip_indices[start_rip, k])
            stop = demo.n_samples - 1 if end_rip is None else int(rip_indices[end_rip, k])
            spans.append((first, stop))
        kind = segment_kind(demos, spans, start_rip, end_rip)
        frame = segment_object_frame(frames, start_rip, end_rip) if frames is not None else None
        rotations = [None if frame is None else demo.fiducials[frame].rotation_at(demo.times[first:first + 1])[0]
                     for demo, (first, _) in zip(demos, spans, strict=True)]
        reference = None
        if kind == FULL and demos[0].n_dims == 3:  # in an object's frame, the chords as the object sees them
            chords = [demo.positions[stop] - demo.positions[first]
                      for demo, (first, stop) in zip(demos, spans, strict=True)]
            reference = roll_reference([c if r is None else r.T @ c for c, r in zip(chords, rotations, strict=True)])
        pieces = []
        for demo, (first, stop), rotation in zip(demos, spans, rotations, strict=True):
            start = demo.positions[first] if start_rip is not None else None
            end = demo.positions[stop] if end_rip is not None else None
            if rotation is not None:
                norm = piece_in_object_frame(kind, start, end, rotation, reference)
            else:
                norm = piece_normalisation(kind, start, end, reference)
            pieces.append(Subtrajectory(
                times=demo.times[first:stop + 1] - demo.times[first],
                positions=norm.apply(demo.positions[first:stop + 1]),
                normalisation=norm,
            ))
        segments.append(Segment(start_rip, end_rip, kind, tuple(pieces), reference))
    return tuple(segments)


def segment_kind(demos: Sequence[Demonstration], spans: list[tuple[int, int]], start_rip: int | None,
                 end_rip: int | None) -> str:
    """FULL when the segment has both RIPs and every piece's anchors are MIN_SEGMENT_LENGTH apart."""
    if start_rip is None or end_rip is None:
        return TRANSLATE
    lengths = [np.linalg.norm(demo.positions[stop] - demo.positions[first])
               for demo, (first, stop) in zip(demos, spans, strict=True)]
    return FULL if min(lengths) >= MIN_SEGMENT_LENGTH else TRANSLATE


def resample_piece(piece: Subtrajectory, n_points: int) -> FloatArray:
    """The piece as (n_points, 1 + d) rows of (t, normalised position), uniform in time.

    Every demonstration then weighs the same in the segment's mixture whatever its sample rate.
    """
    if len(piece.times) < 2:
        return np.hstack([piece.times[:, None], piece.positions])
    grid = np.linspace(0.0, piece.duration, n_points)
    columns = [np.interp(grid, piece.times, piece.positions[:, i]) for i in range(piece.positions.shape[1])]
    return np.column_stack([grid, *columns])


def segment_samples(segment: Segment, n_points: int) -> FloatArray:
    """The data a segment's mixture is fitted to: every piece resampled, stacked, shape (S, 1 + d)."""
    return np.vstack([resample_piece(piece, n_points) for piece in segment.pieces])
