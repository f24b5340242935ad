"""A log's piece registered in time to its segment's model before it is scored (models characterised
with ``--align dtw``; docs/design.md "Time alignment").

Core module (numpy). The model's mixture is over (aligned time, normalised space), so a log's sample
must be scored at the aligned time of its phase, not at its real time since the piece began: a slow
but correct demonstration is at every real time behind the model. :func:`aligned_times` finds the
phase by exact DTW (ripcli.core.alignment) of the piece against the mixture's conditional mean path
(GMR, eq. 6 conditioned on aligned time) in metres; a sample's aligned time is the mean of the grid
times DTW pairs it with. Timing is then not scored (the diagnosis still reports a piece's duration);
shape is: a shrunk or different shape stays off the model at every phase.
"""

from __future__ import annotations

import numpy as np

from ripcli.core.alignment import dtw_paths, sequence_warp
from ripcli.core.arrays import FloatArray
from ripcli.gmm import regress
from ripcli.model import SegmentModel

ALIGN_GRID = 100  # aligned times the conditional mean path is taken at (the pieces' resampling, 100)


def aligned_times(segment: SegmentModel, normalised: FloatArray, length: float | None) -> FloatArray:
    """s: the aligned time of each sample (m,) of a log's piece at ``normalised`` positions (m, d) under an
    aligned segment; ``length`` (m) the piece's chord when x is in its units (FULL), else None."""
    normalised = np.asarray(normalised, dtype=np.float64)
    if len(normalised) < 2:
        return np.zeros(len(normalised))
    duration = float(segment.duration_mean)
    grid = np.linspace(0.0, duration, ALIGN_GRID)
    reference, _ = regress(segment.mixture, grid)
    scale = np.ones(normalised.shape[1])
    if length is not None:
        scale[0] = length
    paths, _ = dtw_paths((normalised * scale)[None], reference * scale)
    return sequence_warp(paths[0], len(normalised)) / (ALIGN_GRID - 1) * duration
