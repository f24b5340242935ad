r"""Time alignment of pieces (a departure from the paper, docs/design.md "Time alignment").

Core module: numpy and scipy only. Section 2.1.4 fits p(x, T) to pieces that are at the same T but, when
the demonstrations' timing varies, at different phases of the movement, so a loop's conditional mean
runs inside it (a 50 mm circle reproduced at 37 mm). Calinon, Guenter & Billard (2007) align the
demonstrations with dynamic time warping (DTW) before the mixture is fitted; this module does the same:

* :func:`dtw_paths` -- exact DTW (squared Euclidean cost, steps (1,0), (0,1), (1,1)) of a batch of
  sequences against one reference, the recurrence vectorised along anti-diagonals and across the batch;
* :func:`barycentre` -- DTW barycentre averaging (DBA, Petitjean et al. 2011) from the medoid;
* :func:`reference_warp` -- each sequence's fractional index at every reference index (monotone, from
  0 to n - 1), and :func:`sequence_warp` -- each sample's fractional reference index;
* :func:`timing_knots` / :func:`real_time` -- a segment's typical timing: the mean map from aligned time
  to real time, stored as TIMING_KNOTS values and re-applied by a monotone cubic (PCHIP).
"""

from __future__ import annotations

import numpy as np

from ripcli.core.arrays import FloatArray

ALIGNMENTS = ("none", "dtw")
TIMING_KNOTS = 9            # knots of the stored timing map on [0, 1] (the two ends, 0 and 1, are not stored)
DBA_ITERATIONS = 10         # DBA updates at most (it stops earlier when the summed DTW cost stops falling)
IDENTITY_SHARE = 0.01       # the stored map is 99 % the mean warp and 1 % the identity: strictly increasing


def accumulated_costs(costs: FloatArray) -> FloatArray:
    r"""DTW's accumulated cost D (B, m + 1, n + 1) of local costs C (B, m, n):
    D[i, j] = C[i-1, j-1] + min(D[i-1, j-1], D[i-1, j], D[i, j-1]), D[0, 0] = 0, inf elsewhere on the
    borders. Every cell of one anti-diagonal i + j = s depends on the two before only, so each is one
    vectorised update (m + n - 1 of them) for the whole batch."""
    costs = np.asarray(costs, dtype=np.float64)
    b, m, n = costs.shape
    total = np.full((b, m + 1, n + 1), np.inf)
    total[:, 0, 0] = 0.0
    for s in range(2, m + n + 1):
        i = np.arange(max(1, s - n), min(m, s - 1) + 1)
        j = s - i
        best = np.minimum(np.minimum(total[:, i - 1, j - 1], total[:, i - 1, j]), total[:, i, j - 1])
        total[:, i, j] = costs[:, i - 1, j - 1] + best
    return total


def backtrack(total: FloatArray) -> list[np.ndarray]:
    """The optimal warping path of each accumulated cost (B, m + 1, n + 1), as (L, 2) index pairs from
    (0, 0) to (m - 1, n - 1); ties prefer the diagonal step, then (1, 0), then (0, 1)."""
    paths = []
    _, m1, n1 = total.shape
    for d in total:
        i, j = m1 - 1, n1 - 1
        steps = [(i - 1, j - 1)]
        while (i, j) != (1, 1):
            options = (d[i - 1, j - 1], d[i - 1, j], d[i, j - 1])
            move = int(np.argmin(options))
            i, j = (i - 1, j - 1) if move == 0 else ((i - 1, j) if move == 1 else (i, j - 1))
            steps.append((i - 1, j - 1))
        paths.append(np.array(steps[::-1], dtype=np.int64))
    return paths


def pairwise_costs(sequences: FloatArray, reference: FloatArray) -> FloatArray:
    """Squared Euclidean distances (B, m, n) of every sample of each sequence (B, m, d) to every
    sample of the reference (n, d)."""
    sequences = np.asarray(sequences, dtype=np.float64)
    reference = np.asarray(reference, dtype=np.float64)
    return ((sequences[:, :, None, :] - reference[None, None, :, :]) ** 2).sum(axis=-1)


def dtw_paths(sequences: FloatArray, reference: FloatArray) -> tuple[list[np.ndarray], FloatArray]:
    """Exact DTW of each sequence (B, m, d) against ``reference`` (n, d): the warping paths ((L, 2) pairs
    of (sequence index, reference index)) and the total costs (B,)."""
    total = accumulated_costs(pairwise_costs(sequences, reference))
    return backtrack(total), total[:, -1, -1].copy()


def barycentre(sequences: FloatArray, iterations: int = DBA_ITERATIONS) -> tuple[FloatArray, list[np.ndarray]]:
    """DTW barycentre averaging of sequences (B, n, d) of one length: start from the medoid (least summed
    DTW cost to the others), then repeatedly align every sequence to the template and replace each
    template sample by the mean of the samples aligned to it, while the summed cost falls.
    Returns the template (n, d) and each sequence's path against it."""
    sequences = np.asarray(sequences, dtype=np.float64)
    b = len(sequences)
    summed = [float(accumulated_costs(pairwise_costs(sequences, sequences[k]))[:, -1, -1].sum()) for k in range(b)]
    template = sequences[int(np.argmin(summed))].copy()
    paths, costs = dtw_paths(sequences, template)
    best = float(costs.sum())
    for _ in range(iterations):
        sums = np.zeros_like(template)
        counts = np.zeros(len(template))
        for k, path in enumerate(paths):
            np.add.at(sums, path[:, 1], sequences[k, path[:, 0]])
            np.add.at(counts, path[:, 1], 1.0)
        candidate = sums / counts[:, None]
        new_paths, new_costs = dtw_paths(sequences, candidate)
        if float(new_costs.sum()) >= best:
            break
        template, paths, best = candidate, new_paths, float(new_costs.sum())
    return template, paths


def _mean_index(path: np.ndarray, key: int, value: int, n_keys: int) -> FloatArray:
    sums = np.bincount(path[:, key], weights=path[:, value].astype(np.float64), minlength=n_keys)
    counts = np.bincount(path[:, key], minlength=n_keys)
    warp = sums / counts
    warp[0], warp[-1] = 0.0, float(path[-1, value])  # the ends meet the ends
    return np.maximum.accumulate(warp)


def reference_warp(path: np.ndarray, n_reference: int) -> FloatArray:
    """The sequence's fractional index at each reference index (n_reference,): the mean of the sequence
    indices the path pairs with it; monotone non-decreasing, 0 at the first and m - 1 at the last."""
    return _mean_index(path, 1, 0, n_reference)


def sequence_warp(path: np.ndarray, n_sequence: int) -> FloatArray:
    """The reference's fractional index at each sequence index (n_sequence,): :func:`reference_warp` of
    the path read the other way round."""
    return _mean_index(path, 0, 1, n_sequence)


def timing_knots(fractions: FloatArray) -> FloatArray:
    """The stored timing map from the warps: ``fractions`` (N, n) is each piece's real time / its duration
    at n equal steps of aligned time; their mean, blended with IDENTITY_SHARE of the identity so it is
    strictly increasing, at TIMING_KNOTS equal steps, the ends (0 and 1) dropped: (TIMING_KNOTS - 2,)."""
    fractions = np.asarray(fractions, dtype=np.float64)
    grid = np.linspace(0.0, 1.0, fractions.shape[1])
    mean = (1.0 - IDENTITY_SHARE) * fractions.mean(axis=0) + IDENTITY_SHARE * grid
    return np.interp(np.linspace(0.0, 1.0, TIMING_KNOTS), grid, mean)[1:-1]


def check_timing_knots(knots: FloatArray) -> FloatArray:
    """The knots as a read-only array, or ValueError unless strictly increasing inside (0, 1)."""
    knots = np.array(knots, dtype=np.float64).reshape(-1)
    full = np.concatenate([[0.0], knots, [1.0]])
    if len(knots) < 1 or not np.all(np.isfinite(knots)) or not np.all(np.diff(full) > 0):
        raise ValueError(f"a timing map's knots must increase strictly inside (0, 1), got {knots.tolist()}.")
    knots.setflags(write=False)
    return knots


def real_time(knots: FloatArray, duration: float, aligned: FloatArray) -> FloatArray:
    """Real time (s) at aligned time(s) ``aligned`` in [0, duration] of a segment with this timing map:
    duration * g(aligned / duration), g the PCHIP (monotone, C1) through (0, 0), the knots at equal
    steps, and (1, 1)."""
    from scipy.interpolate import PchipInterpolator  # deferred: inspect and recognise --help load no scipy

    full = np.concatenate([[0.0], np.asarray(knots, dtype=np.float64), [1.0]])
    g = PchipInterpolator(np.linspace(0.0, 1.0, len(full)), full)
    u = np.clip(np.asarray(aligned, dtype=np.float64) / duration, 0.0, 1.0)
    # the ends exactly: the PCHIP's g(1) may round to 1 + 2e-16, and a segment's last knot past its end
    # RIP's time cut the joined spline there (a one-knot piece, a crash on loop-2d-30 seed 10)
    return np.where(u >= 1.0, duration, np.minimum(duration * g(u), duration))
