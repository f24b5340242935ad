"""Routes (issue 27, goal 1): the groups of a segment's pieces that went different ways, fitted apart.

Core module (no files, no printing). Where demonstrations pass an object the scene does not declare on
different sides, one mixture over all pieces may merge the routes into one wide component (the
leave-one-demonstration-out selection prefers it: a held-out demonstration of a route is better
predicted by a component that covers both), and then p(x | T) has one mode, on the object. This module
finds the routes (:func:`detect_routes`) and fits each route's pieces alone (:func:`fit_routes`), so no
selection can merge them; docs/design.md, "Routes", gives the rule and its measurements.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform

from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.segmentation import resample_piece
from ripcli.core.arrays import IntArray
from ripcli.core.normalisation import FULL, Segment
from ripcli.gmm import GaussianMixture, MixtureFit, log_density

ROUTE_GAP_RATIO = 2.0   # a route split needs its gap >= this many times the largest gap inside a route
#                        (docs/design.md, "Routes: the gap ratio 2.5 -> 2.0": on 270 development route
#                        sets the true cut's ratio is >= 2.01; one-route segments whose gap passes the
#                        floor reach 1.92, and 2.26 / 2.98 / 6.2 on line-drawing sets whose transfer arcs
#                        fall into two groups; a missed route sends the path through the object, a spurious
#                        split only fits each group alone)
ROUTE_GAP_FLOORS = 20.0  # ... and >= this many position floors (20 mm at the default 1 mm floor)
MIN_ROUTE_PIECES = 2     # a route is demonstrated at least twice: one demonstration apart is an outlier
ROUTE_POINTS = 50        # points per piece at which the pieces are compared (equal normalised times)


@dataclass(frozen=True, eq=False)
class RoutedFit(MixtureFit):
    """A :class:`MixtureFit` of a segment whose pieces took several routes: the routes' mixtures side by
    side, weighted by their pieces' counts.

    component_routes : tuple of int   per component, its route (0: the majority route, see :func:`detect_routes`)
    route_counts : tuple of int       pieces per route
    """

    component_routes: tuple[int, ...] = ()
    route_counts: tuple[int, ...] = ()


def piece_distances(segment: Segment, n_points: int = ROUTE_POINTS) -> np.ndarray:
    """(N, N) m: for two pieces, how far apart they run in space whatever their timing: the symmetric
    Hausdorff distance between them (the farthest any point of one lies from the nearest point of the
    other), each resampled at ``n_points`` uniform times (a FULL segment's along-chord column scaled back
    to metres by the pieces' mean length, so every column is in metres). Timing-free: at equal times two
    demonstrations of one route that differ in pace are far apart along it (measured: within-route gaps
    of 40-55 mm on ``detour-3``, as large as its routes' 70 mm), along the curve they are not."""
    paths = np.stack([resample_piece(piece, n_points)[:, 1:] for piece in segment.pieces])   # (N, n, d)
    if segment.kind == FULL:
        paths[:, :, 0] *= float(np.mean([piece.normalisation.length for piece in segment.pieces]))
    gaps = np.linalg.norm(paths[:, None, :, None] - paths[None, :, None, :], axis=4)         # (N, N, n, n)
    nearest = gaps.min(axis=3).max(axis=2)                                      # directed: i's farthest from j
    return np.maximum(nearest, nearest.T)


def detect_routes(segment: Segment, config: CharacteriseConfig) -> IntArray:
    """Per piece, its route: groups of pieces whose paths lie far apart somewhere.

    Single-linkage clustering of the pieces by :func:`piece_distances`: the merge heights h_1 <= ... <=
    h_(N-1) say how far each group is from its nearest neighbour. Cutting into c groups leaves gap
    h_(N-c+1) between them and at most h_(N-c) inside one; the cut is taken where the gap is at least
    ``ROUTE_GAP_RATIO`` times the inside and at least ``ROUTE_GAP_FLOORS`` position floors, the c of the
    largest ratio among those whose every group has ``MIN_ROUTE_PIECES`` pieces (no such c: one route).
    Routes are numbered by count, most first; equal counts by their earliest demonstration (so route 0,
    the one reproduction commits to, is the majority; a tie goes to the route of the lowest-numbered
    demonstration).
    """
    n = len(segment.pieces)
    labels = np.zeros(n, dtype=np.int64)
    if n < 2:
        return labels
    distances = piece_distances(segment)
    tree = linkage(squareform(distances, checks=False), method="single")
    heights = tree[:, 2]                                                                # ascending, N - 1
    best_ratio, groups = 0.0, None
    for c in range(2, n // MIN_ROUTE_PIECES + 1):
        gap, inside = heights[n - c], heights[n - c - 1]
        ratio = gap / inside if inside > 0 else np.inf
        if gap >= ROUTE_GAP_FLOORS * config.position_floor and ratio >= ROUTE_GAP_RATIO and ratio > best_ratio:
            cut = fcluster(tree, c, criterion="maxclust")
            if np.bincount(cut)[1:].min() >= MIN_ROUTE_PIECES:  # fcluster numbers groups from 1
                best_ratio, groups = ratio, cut
    if groups is None:
        return labels
    order = sorted(set(groups.tolist()), key=lambda g: (-int(np.sum(groups == g)), int(np.argmax(groups == g))))
    for route, group in enumerate(order):
        labels[groups == group] = route
    return labels


def fit_routes(segment: Segment, labels: IntArray, fit_one: Callable[[Segment, np.random.Generator], MixtureFit],
               rng: np.random.Generator, config: CharacteriseConfig) -> RoutedFit:
    """Each route's pieces fitted alone by ``fit_one`` (the segment's own rule: a route of fewer pieces
    than leave-one-out needs falls back as a small segment does), one seed per route drawn from ``rng``;
    the mixtures combined with weights n_r / N x their own."""
    n_routes = int(labels.max()) + 1
    seeds = rng.integers(0, 2**63 - 1, size=n_routes)
    fits, counts = [], []
    for route in range(n_routes):
        members = tuple(piece for piece, label in zip(segment.pieces, labels, strict=True) if label == route)
        fits.append(fit_one(replace(segment, pieces=members), np.random.default_rng(seeds[route])))
        counts.append(len(members))
    shares = np.array(counts, dtype=np.float64) / len(segment.pieces)
    mixture = GaussianMixture(
        weights=np.concatenate([share * fit.mixture.weights for share, fit in zip(shares, fits, strict=True)]),
        means=np.concatenate([fit.mixture.means for fit in fits]),
        covariances=np.concatenate([fit.mixture.covariances for fit in fits]))
    samples = np.vstack([resample_piece(piece, config.samples_per_segment) for piece in segment.pieces])
    routes = tuple(route for route, fit in enumerate(fits) for _ in range(fit.mixture.n_components))
    return RoutedFit(
        mixture=mixture, criterion=float(sum(fit.criterion for fit in fits)), criterion_name=fits[0].criterion_name,
        log_likelihood=float(np.mean(log_density(samples, mixture))), n_components=mixture.n_components,
        best_iteration=max(fit.best_iteration for fit in fits),
        history=tuple(step for fit in fits for step in fit.history), moves=tuple(m for fit in fits for m in fit.moves),
        converged=all(fit.converged for fit in fits), stop_reason="routes",
        component_routes=routes, route_counts=tuple(counts))
