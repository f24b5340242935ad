r"""The exact search for RIP tuples of section 2.1.1 (eq. 4-5) on template features, and its brute-force reference.

Private module of ripcli.characterise (numpy and scipy only): ripcli.characterise.rip_search runs it on each
template's features (eq. 1-3) and re-exports its public names.

The paper keeps every tuple T = (T_1..T_N), one sample per demonstration, whose N positions in a
template's frame have empirical variance sigma^2 (eq. 4-5) below a threshold tau. Around a milestone
that set is a blob of near-identical tuples (a dwell of 50 samples gives 50^N), so the search returns
one representative per milestone, by a rule that a fast search computes exactly:

1. Anchored candidates. For every sample t of the anchor demonstration a (default 0), A(t) has
   A_a = t and, for every other k, A_k = the sample i of demonstration k nearest to the anchor sample
   in space-time: minimising ||x_k(i) - x_a(t)||^2 + s^2 (i/(I_k-1) - t/(I_a-1))^2, ties to the lowest
   index. s (``time_scale``, default 10 sqrt(tau)) separates equally near passes over one place (down
   and up a dip); along a path it moves the choice negligibly. With s = 0, A(t) is the tuple containing
   x_a(t) that minimises sum_k ||x_k(T_k) - x_a(t)||^2. The candidates are the A(t) with
   sigma^2(A(t)) < tau (eq. 5, positions only).
2. Runs. Candidates are single-linked when they are one moment: their anchor samples, and their
   samples in every demonstration k, are within ``windows[k]`` samples (2 % of its length) of each
   other; consecutive candidates (anchor order) are also linked when every demonstration is within its
   window, or stays inside a box of diagonal ``stay_radius`` (2 sqrt(tau)) between their samples (a
   dwell longer than the window), or -- any but the anchor -- has the two samples within
   ``stay_radius`` of each other (it switched between two passes over one place, as nearest
   neighbours do inside a cup entered and left along one path). A run is one continuous visit of the
   anchor to a place where all demonstrations agree.
3. Pieces. Each run, in anchor order, is split at the saddles between its significant minima of
   variance (1-D persistence: a minimum counts when, before a lower one, the variance rises to a
   saddle at least 4 times its value and at least tau/4 -- the spread doubles, to at least half the
   tolerance; the run's lowest always counts), so the two precise ends of one line stay two RIPs.
   A piece is represented by the candidate, among those within tau/10 of its lowest variance, where
   the demonstrations move least (sum over k of the sample step at T_k; a milestone is where
   motion pauses), ties to lower variance then the lexicographically smallest tuple; ``span`` holds
   the first and last sample of the piece in every demonstration.

Why not "all local minima of the spread" (fixed points of nearest-sample reassignment): descent seeded
from the samples can miss a fixed point (two demonstrations of two samples suffice, docs/design.md), so
that rule has no exact search that scales, and descent mixes two passes over one path. Step 1 is a
per-tuple property that brute force checks on all I^N tuples; it costs at most N - 1 nearest-neighbour
queries per anchor sample, O(N I log I), fewer because an anchor sample with no sample of some
demonstration within sqrt(2 N tau) cannot give a candidate. With s = 0, every tuple T of the paper's
set shares its anchor sample with a candidate of variance <= sigma^2(T) + ||x_a(T_a) - mu(T)||^2.

Distances and variances are evaluated by one sequential formula (``sq_dist``, ``tuple_stats``) in
both searches, so the fast search and brute force agree bitwise, ties included.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray, IntArray, frozen_array
from ripcli.errors import DataError

DEFAULT_WINDOW = 0.02          # same-moment window, fraction of each demonstration's length
SAME_PLACE_SPREADS = 3.0       # a dwell's samples lie within this many sqrt(tau) of each other (same_moment)
STAY_RADIUS_FACTOR = 2.0       # a demonstration "stays" while its samples fit a box of 2 sqrt(tau)
SADDLE_RATIO = 4.0             # step 3: a second minimum in a run needs the variance to rise 4-fold
SADDLE_FLOOR = 0.25            #   (spread doubles) to at least tau/4 (spread sqrt(tau)/2) around it
MARGIN_FACTOR = 0.1            # step 3: of the tuples within tau/10 of a piece's best, the slowest
TIME_SCALE_FACTOR = 10.0       # step 1: a whole demonstration's time counts as 10 sqrt(tau) of distance
MAX_BRUTE_FORCE_TUPLES = 2_000_000
_NN_CANDIDATES = 2             # tree neighbours re-ranked exactly per query (ties to lowest index)
_TIE_TOLERANCE = 1e-9          # relative: a k-th neighbour this close to the best may hide a tie


@dataclass(frozen=True, eq=False)
class RipTuple:
    """One representative tuple of the search (eq. 4-5).

    sample_indices : ndarray of shape (N,)  int, T_k: the sample of demonstration k
    variance : float                        m^2, sigma^2 of eq. 5
    mean : ndarray of shape (D,)            m, mu of eq. 4 in the template's frame
    span : ndarray of shape (N, 2)          int, first and last sample of demonstration k among the
                                            candidates of the piece this tuple represents (step 3)
    """

    sample_indices: IntArray
    variance: float
    mean: FloatArray
    span: IntArray

    def __post_init__(self) -> None:
        object.__setattr__(self, "sample_indices", frozen_ints(self.sample_indices, (-1,)))
        object.__setattr__(self, "variance", float(self.variance))
        object.__setattr__(self, "mean", frozen_array(self.mean, ndim=1, name="mean"))
        object.__setattr__(self, "span", frozen_ints(self.span, (-1, 2)))
        if len(self.span) != len(self.sample_indices):
            raise ValueError(f"span has {len(self.span)} rows for {len(self.sample_indices)} samples.")


def frozen_ints(values: object, shape: tuple[int, ...]) -> IntArray:
    array = np.array(values, dtype=np.int64, copy=True).reshape(shape)
    array.setflags(write=False)
    return array


# --- the search engine (eq. 4-5) ------------------------------------------------------------------

def sq_dist(points: FloatArray, centre: FloatArray) -> FloatArray:
    """||points - centre||^2 over the last axis, summed in a fixed order so every caller agrees bitwise."""
    diff = points - centre
    out = diff[..., 0] * diff[..., 0]
    for i in range(1, diff.shape[-1]):
        out = out + diff[..., i] * diff[..., i]
    return out


def tuple_stats(features: Sequence[FloatArray], tuples: IntArray) -> tuple[FloatArray, FloatArray]:
    """sigma^2 (M,) and mu (M, D) of eq. 4-5 for tuples (M, N), summed over k in order."""
    points = [x[tuples[:, k]] for k, x in enumerate(features)]
    total = points[0].copy()
    for p in points[1:]:
        total += p
    mean = total / len(points)
    variance = sq_dist(points[0], mean)
    for p in points[1:]:
        variance += sq_dist(p, mean)
    return variance / len(points), mean


def _nearest_exact(points: FloatArray, queries: FloatArray) -> IntArray:
    """Index of the nearest point to each query by ``sq_dist``, ties to the lowest index (np.argmin)."""
    out = np.empty(len(queries), dtype=np.int64)
    step = max(1, 4_000_000 // max(1, len(points)))
    for start in range(0, len(queries), step):
        block = queries[start:start + step]
        out[start:start + step] = np.argmin(sq_dist(points[None, :, :], block[:, None, :]), axis=1)
    return out


def _nearest_tree(tree: Any, points: FloatArray, queries: FloatArray, bound: float = np.inf) -> IntArray:
    """``_nearest_exact`` from a k-d tree, or -1 where nothing lies within ``bound`` (m, search radius).

    The tree's few best candidates are re-ranked by ``sq_dist``; rows where a point beyond them
    could tie (the k-th candidate is as near as the best) go exhaustive.
    """
    if len(queries) == 0:
        return np.empty(0, dtype=np.int64)
    k = min(_NN_CANDIDATES, len(points))
    _, index = tree.query(queries, k=k, distance_upper_bound=bound)
    index = np.asarray(index, dtype=np.int64).reshape(len(queries), k)
    found = index < len(points)  # the tree marks "none within bound" with len(points)
    dist = np.where(found, sq_dist(points[np.minimum(index, len(points) - 1)], queries[:, None, :]), np.inf)
    best = dist.min(axis=1)
    choice = np.where(dist == best[:, None], index, len(points)).min(axis=1)
    choice[~found[:, 0]] = -1
    if k < len(points):
        risky = np.flatnonzero(found[:, -1] & (dist.max(axis=1) <= best * (1.0 + _TIE_TOLERANCE)))
        if risky.size:
            choice[risky] = _nearest_exact(points, queries[risky])
    return choice


class _RangeBox:
    """Bounding-box diagonal of samples i..j of one demonstration in O(1) (sparse tables of min/max)."""

    def __init__(self, points: FloatArray) -> None:
        self.lows, self.highs = [points], [points]
        width = 1
        while 2 * width <= len(points):
            lo, hi = self.lows[-1], self.highs[-1]
            self.lows.append(np.minimum(lo[:-width], lo[width:]))
            self.highs.append(np.maximum(hi[:-width], hi[width:]))
            width *= 2

    def diagonal(self, first: IntArray, last: IntArray) -> FloatArray:
        """sqrt of ``sq_dist`` between the corners of the box of samples first..last (inclusive)."""
        a, b = np.minimum(first, last), np.maximum(first, last)
        level = np.frexp((b - a + 1).astype(np.float64))[1].astype(np.int64) - 1  # floor(log2), exact
        low = np.empty((len(a), self.lows[0].shape[1]))
        high = np.empty_like(low)
        for p in np.unique(level):
            rows = level == p
            tail = b[rows] - (1 << int(p)) + 1
            low[rows] = np.minimum(self.lows[p][a[rows]], self.lows[p][tail])
            high[rows] = np.maximum(self.highs[p][a[rows]], self.highs[p][tail])
        return np.sqrt(sq_dist(high, low))


def same_moment_windows(sizes: Sequence[int], window: float = DEFAULT_WINDOW) -> IntArray:
    """Samples per demonstration within which two samples are one moment: window * (I_k - 1), >= 1."""
    return np.array([max(1, math.floor(window * (size - 1))) for size in sizes], dtype=np.int64)


def _runs(features: Sequence[FloatArray], candidates: IntArray, anchor: int, windows: IntArray,
          stay_radius: float) -> IntArray:
    """Step 2: run label of each candidate (rows sorted by the anchor sample), numbered in that order.

    Single linkage of candidates whose anchor samples are within the anchor's window and whose samples
    are within the window in every demonstration; consecutive candidates are also linked when each
    demonstration is within the window, or stays within a box of diagonal ``stay_radius`` between
    their samples, or (not the anchor) has them within ``stay_radius`` of each other.
    """
    m = len(candidates)
    pairs = []
    for d in range(1, m):
        first, second = candidates[:-d], candidates[d:]
        close = second[:, anchor] - first[:, anchor] <= windows[anchor]
        if not close.any():
            break
        near = np.abs(second - first) <= windows
        linked = close & near.all(axis=1)
        if d == 1:
            for k, x in enumerate(features):
                far = np.flatnonzero(close & ~linked & ~near[:, k])
                if far.size == 0:
                    continue
                # a dwell longer than the window: the demonstration stays inside a small box
                stays = _RangeBox(x).diagonal(first[far, k], second[far, k]) <= stay_radius
                if k != anchor:  # or it is at the same place on another pass (into a cup and out)
                    stays |= np.sqrt(sq_dist(x[first[far, k]], x[second[far, k]])) <= stay_radius
                near[far, k] = stays
            linked = close & near.all(axis=1)
        rows = np.flatnonzero(linked)
        pairs.append(np.column_stack([rows, rows + d]))
    edges = np.concatenate(pairs) if pairs else np.empty((0, 2), dtype=np.int64)
    from scipy.sparse import coo_matrix  # here, not at import: recognition never searches for RIPs
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(m, m))
    _, labels = connected_components(graph, directed=False)
    _, first_seen, inverse = np.unique(labels, return_index=True, return_inverse=True)
    order = np.empty(len(first_seen), dtype=np.int64)
    order[np.argsort(first_seen)] = np.arange(len(first_seen))
    return order[inverse.reshape(-1)]


def _saddle_pieces(rank: IntArray, variance: FloatArray, floor: float) -> list[tuple[int, int]]:
    """Step 3 within one run: split at the saddles between significant minima of the variance profile.

    rank : (m,) total order of the run's candidates (variance, then tuple); variance : (m,) in chain
    order. 1-D persistence: a local minimum is significant when, before reaching a better minimum, the
    profile rises to a saddle >= SADDLE_RATIO times its value and >= ``floor``; the run's best always
    is. Returns [start, stop) pieces, each holding one significant minimum, cut at the highest
    candidate between neighbouring minima.
    """
    m = len(rank)
    owner = np.full(m, -1, dtype=np.int64)  # component id = chain index of its minimum
    parent: dict[int, int] = {}

    def root(c: int) -> int:
        while parent[c] != c:
            parent[c] = parent[parent[c]]
            c = parent[c]
        return c

    significant = []
    for i in np.argsort(rank):
        near = {root(int(owner[j])) for j in (i - 1, i + 1) if 0 <= j < m and owner[j] >= 0}
        if not near:
            parent[int(i)] = int(i)
            owner[i] = i
            continue
        elder = min(near, key=lambda c: rank[c])
        for c in near - {elder}:  # the younger minimum dies here
            if variance[i] >= max(SADDLE_RATIO * variance[c], floor):
                significant.append(c)
            parent[c] = elder
        owner[i] = elder
    significant.append(root(int(owner[0])))
    minima = sorted(significant)
    cuts = [a + int(np.argmax(variance[a:b + 1])) for a, b in zip(minima[:-1], minima[1:], strict=True)]
    bounds = [0, *cuts, m]
    return list(zip(bounds[:-1], bounds[1:], strict=True))


def _representatives(features: Sequence[FloatArray], candidates: IntArray, anchor: int, threshold: float,
                     window: float, stay_radius: float) -> list[RipTuple]:
    """Steps 2-3 from the candidates of step 1 (one per anchor sample), shared by both searches."""
    if len(candidates) == 0:
        return []
    candidates = candidates[np.argsort(candidates[:, anchor], kind="stable")]
    labels = _runs(features, candidates, anchor, same_moment_windows([len(x) for x in features], window),
                   stay_radius)
    variance, mean = tuple_stats(features, candidates)
    rank = np.empty(len(candidates), dtype=np.int64)
    rank[np.lexsort((*_lex_keys(candidates), variance))] = np.arange(len(candidates))
    steps = [_steps(x) for x in features]
    speed = steps[0][candidates[:, 0]].copy()
    for k in range(1, len(features)):
        speed += steps[k][candidates[:, k]]
    out = []
    for label in range(labels.max() + 1):
        run = np.flatnonzero(labels == label)  # in anchor order: the chain of step 3
        for lo, hi in _saddle_pieces(rank[run], variance[run], SADDLE_FLOOR * threshold):
            piece = run[lo:hi]
            best = piece[np.argmin(rank[piece])]
            near_best = piece[variance[piece] <= variance[best] + MARGIN_FACTOR * threshold]
            i = near_best[np.lexsort((rank[near_best], speed[near_best]))[0]]
            members = candidates[piece]
            span = np.column_stack([members.min(axis=0), members.max(axis=0)])
            out.append(RipTuple(candidates[i], variance[i], mean[i], span))
    return out


def _steps(x: FloatArray) -> FloatArray:
    """m per sample at each sample: half the distance between its neighbours (one-sided at the ends)."""
    if len(x) < 2:
        return np.zeros(len(x))
    index = np.arange(len(x))
    before, after = np.maximum(index - 1, 0), np.minimum(index + 1, len(x) - 1)
    return np.sqrt(sq_dist(x[after], x[before])) / (after - before)


def _lex_keys(tuples: IntArray) -> list[IntArray]:
    """np.lexsort keys (the last is primary) that order rows lexicographically."""
    return [tuples[:, k] for k in reversed(range(tuples.shape[1]))]


def _check_features(features: Sequence[object], threshold: float, anchor: int) -> list[FloatArray]:
    arrays = [np.asarray(x, dtype=np.float64) for x in features]
    if len(arrays) < 2:
        raise DataError(f"RIP search - needs >= 2 demonstrations - got {len(arrays)} - add demonstrations.")
    if any(x.ndim != 2 or len(x) == 0 for x in arrays) or len({x.shape[1] for x in arrays}) != 1:
        shapes = ", ".join(str(x.shape) for x in arrays)
        raise DataError(f"RIP search - features must be non-empty (I_k, D) arrays of one D - got {shapes}.")
    if not all(np.all(np.isfinite(x)) for x in arrays):
        raise DataError("RIP search - features must be finite - got NaN or inf - drop the bad samples.")
    if not (np.isfinite(threshold) and threshold > 0):
        raise DataError(f"RIP search - threshold must be a positive variance (m^2) - got {threshold!r}.")
    if not 0 <= anchor < len(arrays):
        raise DataError(f"RIP search - anchor must index a demonstration - got {anchor} of {len(arrays)}.")
    return arrays


def _check_options(window: float, stay_radius: float | None, time_scale: float | None) -> None:
    for name, value in (("window", window), ("stay_radius", stay_radius), ("time_scale", time_scale)):
        if value is not None and not (np.isfinite(value) and value >= 0):
            raise DataError(f"RIP search - {name} must be finite and >= 0 - got {value!r}.")


def search_rips(features: Sequence[FloatArray], threshold: float, *, anchor: int = 0,
                window: float = DEFAULT_WINDOW, stay_radius: float | None = None,
                time_scale: float | None = None) -> list[RipTuple]:
    """The RIPs of one template (section 2.1.1, eq. 4-5) by the module's rule, fast and exact.

    features : N arrays of shape (I_k, D), m, demonstration k's samples in the template's frame
               (e.g. x_rel,j(t) of eq. 3), sampled at a fixed rate
    threshold : tau, m^2, the variance below which a tuple is a RIP (eq. 5)
    anchor : the demonstration whose samples seed the candidates (step 1)
    window : same-moment window, fraction of each demonstration's samples (step 2)
    stay_radius : m, box diagonal within which a demonstration stays at one moment (default 2 sqrt(tau))
    time_scale : m per unit of normalised time in step 1's distance (default 10 sqrt(tau))

    One k-d tree per non-anchor demonstration, queried with all anchor samples at once. Returns the
    representatives in the anchor's sample order.
    """
    features = _check_features(features, threshold, anchor)
    _check_options(window, stay_radius, time_scale)
    space_time, scale = _space_time(features, threshold, time_scale)
    # Any tuple of S has ||x_k - x_a||^2 <= 2 (|x_k - mu|^2 + |x_a - mu|^2) < 2 N tau, so an anchor
    # sample whose nearest sample in some demonstration is farther cannot give a candidate: drop it
    # before querying the next demonstration. The margin keeps the filter conservative.
    limit = 2.0 * len(features) * threshold * (1.0 + 1e-9)
    bound = math.sqrt((limit + scale**2) * (1.0 + 1e-9))  # space-time cost <= spatial + scale^2
    live = np.arange(len(features[anchor]))
    anchored = np.empty((len(live), len(features)), dtype=np.int64)
    anchored[:, anchor] = live
    for k, x in enumerate(space_time):
        if k == anchor or live.size == 0:
            continue
        from scipy.spatial import cKDTree  # here, not at import (see _runs)

        chosen = _nearest_tree(cKDTree(x), x, space_time[anchor][live], bound)
        near = chosen >= 0
        near[near] = sq_dist(features[k][chosen[near]], features[anchor][live[near]]) < limit
        anchored[live[near], k] = chosen[near]
        live = live[near]
    anchored = anchored[live]
    variance, _ = tuple_stats(features, anchored)
    return _representatives(features, anchored[variance < threshold], anchor, threshold, window,
                            _stay(threshold, stay_radius))


def search_brute_force(features: Sequence[FloatArray], threshold: float, *, anchor: int = 0,
                       window: float = DEFAULT_WINDOW, stay_radius: float | None = None,
                       time_scale: float | None = None,
                       max_tuples: int = MAX_BRUTE_FORCE_TUPLES) -> list[RipTuple]:
    """Reference for ``search_rips``: step 1 decided on every one of the I^N tuples (eq. 4-5).

    Each tuple with sigma^2 < tau is kept when every T_k (k != anchor) is demonstration k's sample
    nearest to the anchor's sample T_anchor in space-time, found by exhaustive search. Refuses more
    than ``max_tuples`` tuples.
    """
    features = _check_features(features, threshold, anchor)
    _check_options(window, stay_radius, time_scale)
    sizes = [len(x) for x in features]
    total = math.prod(sizes)
    if total > max_tuples:
        raise DataError(f"brute-force RIP search - at most {max_tuples} tuples - got {total:.3g} "
                        f"({' x '.join(map(str, sizes))}) - use search_rips or fewer samples.")
    space_time, _ = _space_time(features, threshold, time_scale)
    nearest = [_nearest_exact(x, space_time[anchor]) for x in space_time]
    found = [np.empty((0, len(features)), dtype=np.int64)]
    for block in _all_tuples(sizes, max(1, 200_000 // (total // sizes[0]))):
        variance, _ = tuple_stats(features, block)
        block = block[variance < threshold]
        anchored = np.ones(len(block), dtype=bool)
        for k in range(len(features)):
            if k != anchor:
                anchored &= block[:, k] == nearest[k][block[:, anchor]]
        found.append(block[anchored])
    return _representatives(features, np.concatenate(found), anchor, threshold, window,
                            _stay(threshold, stay_radius))


def _space_time(features: Sequence[FloatArray], threshold: float,
                time_scale: float | None) -> tuple[list[FloatArray], float]:
    """Step 1's coordinates and s: the samples with a last column s * i / (I_k - 1), the normalised
    time at a fixed sample rate, so that of two equally near passes over one place the one at a
    similar point of the demonstration wins (down and up a dip are different moments)."""
    scale = TIME_SCALE_FACTOR * math.sqrt(threshold) if time_scale is None else float(time_scale)
    return [np.column_stack([x, scale * np.linspace(0.0, 1.0, len(x))]) for x in features], scale


def _all_tuples(sizes: Sequence[int], heads_per_block: int) -> Iterator[IntArray]:
    """Every tuple of range(sizes[0]) x range(sizes[1]) x ..., in blocks of first indices."""
    rest = np.array(list(itertools.product(*[range(s) for s in sizes[1:]])), dtype=np.int64)
    rest = rest.reshape(-1, len(sizes) - 1)
    for start in range(0, sizes[0], heads_per_block):
        heads = np.arange(start, min(sizes[0], start + heads_per_block), dtype=np.int64)
        yield np.column_stack([np.repeat(heads, len(rest)), np.tile(rest, (len(heads), 1))])


def _stay(threshold: float, stay_radius: float | None) -> float:
    return STAY_RADIUS_FACTOR * math.sqrt(threshold) if stay_radius is None else float(stay_radius)
