"""A segment's pieces registered in time before the fit (``--align dtw``; docs/design.md "Time alignment").

Core module (no files, no printing). :func:`align_segment` resamples every piece to ``n_points`` equal
steps (as section 2.1.4's data, ``resample_piece``), averages them by DTW barycentre averaging
(ripcli.core.alignment.barycentre) in metres (a FULL piece's x times the mean chord), and gives each
piece back on the template's clock: at aligned time u_j = j / (n - 1) * mean duration, the piece's
position at the sample DTW pairs with template sample j. The mixture is then fitted over (aligned
time, x): every piece at one u is at one phase of the movement. The demonstrations' typical timing --
the mean over pieces of real time / duration at each u -- is kept as the segment's timing map.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ripcli.characterise.segmentation import resample_piece
from ripcli.core.alignment import barycentre, reference_warp, timing_knots
from ripcli.core.arrays import FloatArray
from ripcli.core.normalisation import FULL, Segment, Subtrajectory


def metric_scale(segment: Segment) -> FloatArray:
    """Per normalised axis, metres per unit: a FULL segment's x is in units of its chord (the mean here)."""
    d = segment.pieces[0].positions.shape[1]
    scale = np.ones(d)
    if segment.kind == FULL:
        scale[0] = float(np.mean([piece.normalisation.length for piece in segment.pieces]))
    return scale


def align_segment(segment: Segment, n_points: int) -> tuple[Segment, FloatArray]:
    """The segment with every piece on the DBA template's clock (module docstring), and its timing map
    (ripcli.core.alignment.timing_knots). The aligned pieces keep their normalisations; each has
    ``n_points`` samples over [0, mean duration]."""
    duration = float(segment.durations.mean())
    rows = np.array([resample_piece(piece, n_points) for piece in segment.pieces])  # (N, n, 1 + d)
    scale = metric_scale(segment)
    _, paths = barycentre(rows[:, :, 1:] * scale)
    clock = np.linspace(0.0, duration, n_points)
    steps = np.arange(n_points, dtype=np.float64)
    pieces, fractions = [], []
    for piece, block, path in zip(segment.pieces, rows, paths, strict=True):
        at = reference_warp(path, n_points)  # the piece's fractional sample at each template sample
        positions = np.column_stack([np.interp(at, steps, block[:, 1 + i]) for i in range(block.shape[1] - 1)])
        pieces.append(Subtrajectory(times=clock, positions=positions, normalisation=piece.normalisation))
        fractions.append(at / (n_points - 1))
    return replace(segment, pieces=tuple(pieces)), timing_knots(np.array(fractions))


def aligned_time_floor(segment: Segment, n_points: int) -> float:
    r"""s: step 3's least time std of a component over an aligned segment (docs/design.md "Time alignment").

    ``time_floor`` (0.1 s) says how well a person repeats timing; on the template's clock every piece is
    at one phase at each aligned time, so that variation is gone and the floor only lowers each
    component's slope x / T (the floor raises Sigma_TT, not Sigma_xT): a loop reproduced 0.86-0.94x its
    radius (loop-2d-30 seeds 0, 2, 3). What is left is the clock's own resolution, one resampling step
    D / (n - 1) read as a uniform error: D / ((n - 1) sqrt 12)."""
    duration = float(np.mean(segment.durations))
    return duration / ((n_points - 1) * np.sqrt(12.0))

