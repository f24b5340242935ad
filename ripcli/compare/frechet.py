r"""The discrete Frechet distance between two sampled paths (Eiter and Mannila 1994).

The "dog-leash" distance: the least, over monotone couplings of the two point sequences, of the
largest distance a coupled pair is apart. Unlike a pointwise distance at equal times it does not
count a path that is only slower as different; unlike the Hausdorff distance it respects the order.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist

from ripcli.core.arrays import FloatArray

__all__ = ["discrete_frechet", "resample_path"]


def discrete_frechet(P: FloatArray, Q: FloatArray) -> float:
    r"""Discrete Frechet distance between polylines P (n, d) and Q (m, d), in their units.

    The dynamic programme c[i, j] = max(|p_i - q_j|, min(c[i-1, j], c[i-1, j-1], c[i, j-1])), row by
    row: O(n m) time, O(m) memory beyond the (n, m) distance matrix.
    """
    P, Q = np.asarray(P, dtype=np.float64), np.asarray(Q, dtype=np.float64)
    if P.ndim != 2 or Q.ndim != 2 or P.shape[1] != Q.shape[1] or len(P) == 0 or len(Q) == 0:
        raise ValueError(f"discrete Frechet needs two non-empty (n, d) paths of one d, got {P.shape} and {Q.shape}.")
    d = cdist(P, Q)
    row = np.maximum.accumulate(d[0])  # c[0, j] = max(d[0, 0..j])
    for i in range(1, len(P)):
        # c[i, j] = max(d[i, j], min(row[j], row[j-1], c[i, j-1])): the left neighbour is this row's
        best = np.minimum(row, np.concatenate(([np.inf], row[:-1])))
        new = np.empty_like(row)
        left = np.inf
        di = d[i]
        for j in range(len(row)):
            left = max(di[j], min(best[j], left))
            new[j] = left
        row = new
    return float(row[-1])


def resample_path(positions: FloatArray, n: int) -> FloatArray:
    """``n`` points of a sampled path at equal arc-length steps (linear between samples), shape (n, d)."""
    positions = np.asarray(positions, dtype=np.float64)
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    arc = np.concatenate(([0.0], np.cumsum(steps)))
    if arc[-1] <= 0.0:
        return np.repeat(positions[:1], n, axis=0)
    targets = np.linspace(0.0, arc[-1], n)
    return np.stack([np.interp(targets, arc, positions[:, k]) for k in range(positions.shape[1])], axis=1)
