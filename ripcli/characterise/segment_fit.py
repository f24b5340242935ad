"""One segment's mixture (section 2.1.4): the split/merge EM on its resampled pieces, with step 3's
physical floor and the evidence (independent observations) its model selection counts.

Core module (no files, no printing).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ripcli.characterise.alignment import aligned_time_floor
from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.rip_search import RelationalInterestPoint
from ripcli.characterise.routes import detect_routes, fit_routes
from ripcli.characterise.segmentation import segment_samples
from ripcli.core.arrays import FloatArray
from ripcli.core.normalisation import FULL, Segment
from ripcli.errors import DataError
from ripcli.gmm import MixtureFit, fit_mixture

MIN_LOO_PIECES = 3  # leave-one-out selection needs >= 2 demonstrations left to fit
MIN_SEGMENT_SAMPLES = 8  # fewer resampled points than this cannot support a mixture over 3-4 features
# the leave-one-out selections' size rules; "loo-lean" and "loo-flat" price every double in held-out nats
# per demonstration (gmm.held_out_size "per-double") and vote structures by majority (docs/design.md,
# "Size against the number of demonstrations: where the doubles go")
SIZE_RULE = {"loo": "best", "loo-1se": "one-se", "loo-lean": "per-double", "loo-flat": "per-double"}
DOUBLE_COST = {"loo-lean": 0.25, "loo-flat": 2.0}  # nats of held-out likelihood per demonstration a double
ROUTE_EVIDENCE_PIECES = 3  # loo-lean/flat: a route's criterion counts at most this many pieces' rows


def selection_options(config: CharacteriseConfig) -> dict:
    """``fit_mixture``'s size_rule, double_cost and structure_vote for ``config.selection`` (a loo one)."""
    cost = DOUBLE_COST.get(config.selection, 0.0)
    return {"size_rule": SIZE_RULE.get(config.selection, "best"), "double_cost": cost,
            "structure_vote": "majority" if cost else "all-but-one"}


def fit_segment(segment: Segment, config: CharacteriseConfig, rng: np.random.Generator, index: int = 0,
                kept: Sequence[RelationalInterestPoint] = ()) -> MixtureFit:
    """The split/merge EM of section 2.1.4 on one segment's resampled pieces; where the pieces took
    several routes (``ripcli.characterise.routes``, docs/design.md "Routes"), each route's pieces
    fitted alone and the routes' mixtures combined (a ``routes.RoutedFit``)."""
    samples = segment_samples(segment, config.samples_per_segment)
    if len(samples) < MIN_SEGMENT_SAMPLES or np.ptp(samples[:, 0]) <= 0:
        raise DataError(f"segment {index} ({segment_label(segment, kept)}) is too short to fit: "
                        f"{len(samples)} samples spanning {np.ptp(samples[:, 0]):.3g} s.")
    if config.em == "literal":  # the paper's baseline: one mixture over every piece
        return fit_literal(samples, config, rng)
    if config.routes:
        labels = detect_routes(segment, config)
        if labels.max() > 0:
            # a route is sized by the criterion over every resampled row, never by leave-one-out
            # (its few demonstrations differ in timing; docs/design.md, "Routes")
            within = replace(config, observation_interval=None)
            return fit_routes(segment, labels,
                              lambda part, part_rng: _fit_pieces(part, within, part_rng, loo=False, route=True),
                              rng, config)
    return _fit_pieces(segment, config, rng)


def _fit_pieces(segment: Segment, config: CharacteriseConfig, rng: np.random.Generator, *,
                loo: bool = True, route: bool = False) -> MixtureFit:
    """Section 2.1.4's fit of one group of pieces (a segment, or one of its routes): leave-one-out
    selection (``config.selection``, ``loo``, >= MIN_LOO_PIECES pieces), else the criterion. A route
    (``route``) under a priced selection ("loo-lean", "loo-flat") counts at most ROUTE_EVIDENCE_PIECES
    pieces' rows as its criterion's evidence: more demonstrations of one route are more rows of the
    same curve, not more of its shape."""
    samples = segment_samples(segment, config.samples_per_segment)
    if config.covariance_floor is not None:  # the relative floor, every resampled row an observation
        return fit_mixture(samples, rng=rng, max_outer=config.iterations, max_em=config.em_iterations,
                           min_eigenvalue=config.covariance_floor, covariance=config.covariance)
    groups = None
    if loo and config.selection in SIZE_RULE and len(segment.pieces) >= MIN_LOO_PIECES:
        groups = np.repeat(np.arange(len(segment.pieces)), config.samples_per_segment)
    evidence = independent_observations(segment, config)
    if route and config.selection in DOUBLE_COST:
        evidence = min(evidence, float(ROUTE_EVIDENCE_PIECES * config.samples_per_segment))
    return fit_mixture(samples, rng=rng, max_outer=config.iterations, max_em=config.em_iterations,
                       floor=physical_floor(segment, config), n_effective=evidence,
                       covariance=config.covariance, groups=groups,
                       **(selection_options(config) if groups is not None else {}))


LITERAL_EIGENVALUE_FLOOR = 1e-2  # step 3's "some minimum" on every eigenvalue, in standardised units


def fit_literal(samples: FloatArray, config: CharacteriseConfig, rng: np.random.Generator) -> MixtureFit:
    """Section 2.1.4 as written, the paper's baseline (``--em literal``): one random component (step 1),
    EM to convergence (2) with every covariance's eigenvalues kept above a minimum (3, the
    standardised floor LITERAL_EIGENVALUE_FLOOR), elimination of components with pi < K/S, S the
    resampled rows (4), merge (5) and split by eq. 12 (6) from the last mixture, for all
    ``config.iterations`` outer iterations (7-8: no patience, no reverting to a better one), and the
    last mixture kept. Full covariances; no criterion chooses anything."""
    return fit_mixture(samples, rng=rng, max_outer=config.iterations, max_em=config.em_iterations,
                       min_eigenvalue=LITERAL_EIGENVALUE_FLOOR, patience=None, revert_worse=False, keep="last",
                       covariance="full")


def physical_floor(segment: Segment, config: CharacteriseConfig) -> FloatArray:
    """Step 3's floor per column of (t, normalised space), as variances: time_floor^2 (s^2), and
    position_floor^2 (m^2) mapped into the segment's frame (x of a FULL segment is divided by its length).
    Pieces aligned in time (``--align dtw``) have no timing left to vary: their time floor is the aligned
    clock's own resolution (characterise.alignment.aligned_time_floor)."""
    d = segment.pieces[0].positions.shape[1]
    spatial = np.full(d, config.position_floor)
    if segment.kind == FULL:
        spatial[0] /= float(np.mean([piece.normalisation.length for piece in segment.pieces]))
    time_floor = aligned_time_floor(segment, config.samples_per_segment) if config.align == "dtw" else config.time_floor
    return np.concatenate([[time_floor], spatial]) ** 2


def independent_observations(segment: Segment, config: CharacteriseConfig) -> float:
    """The evidence a segment holds for model selection: per piece, its recorded samples, but at most one
    per ``observation_interval`` (a demonstrated movement is smooth: closer samples repeat each other)."""
    if config.observation_interval is None:
        return float(len(segment.pieces) * config.samples_per_segment)
    counts = [min(len(piece.times), 1.0 + piece.duration / config.observation_interval)
              for piece in segment.pieces]
    return max(float(sum(counts)), 1.0)


def segment_label(segment: Segment, kept: Sequence[RelationalInterestPoint]) -> str:
    """A segment as messages name it: ``RIP 0 (ink_cup) -> RIP 1 (paper)``, ``trace start -> RIP 0 (...)``."""
    def anchor(index: int | None, default: str) -> str:
        if index is None:
            return default
        return f"RIP {index}" + (f" ({'/'.join(kept[index].fiducials)})" if index < len(kept) else "")
    return f"{anchor(segment.start_rip, 'trace start')} -> {anchor(segment.end_rip, 'trace end')}"
