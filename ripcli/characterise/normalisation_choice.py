"""FULL or TRANSLATE for a segment between two RIPs (a departure from section 2.1.3, docs/design.md):
the paper rotates and scales every such piece onto its chord; a shape that keeps its world orientation
when its ends move (handwriting) is predicted better shifted only. The choice is by held-out likelihood
in world units, with the mixtures of section 2.1.4.

Core module (no files, no printing).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ripcli import gmm
from ripcli.characterise.calibration import warm_refit
from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.rip_search import RelationalInterestPoint
from ripcli.characterise.segment_fit import MIN_LOO_PIECES, SIZE_RULE, fit_segment, physical_floor
from ripcli.characterise.segmentation import segment_samples
from ripcli.core.arrays import FloatArray
from ripcli.core.normalisation import FULL, TRANSLATE, Segment, Subtrajectory, piece_normalisation
from ripcli.gmm import GaussianMixture, MixtureFit

MIN_CHORD_TURN = 10.0  # degrees: chords closer than this in direction (one scene, endpoint noise) say nothing
#                        about whether a shape turns with its ends (choose_normalisation)


def translated(segment: Segment) -> Segment:
    """The segment's pieces from the same world samples, shifted to their start only (TRANSLATE): the
    alternative to section 2.1.3's rotation and scaling that :func:`choose_normalisation` weighs."""
    pieces = []
    for piece in segment.pieces:
        world = piece.normalisation.invert(piece.positions)
        norm = piece_normalisation(TRANSLATE, world[0], world[-1])
        pieces.append(Subtrajectory(piece.times, norm.apply(world), norm))
    return Segment(segment.start_rip, segment.end_rip, TRANSLATE, tuple(pieces))


def world_held_out(segment: Segment, mixture: GaussianMixture, config: CharacteriseConfig) -> FloatArray:
    """Each piece's leave-one-out mean log-likelihood per sample (:func:`gmm.held_out_by_group`) in world
    units: a FULL piece's x is divided by its length, so its densities are divided by that length."""
    samples = segment_samples(segment, config.samples_per_segment)
    groups = np.repeat(np.arange(len(segment.pieces)), config.samples_per_segment)
    values = gmm.held_out_by_group(samples, groups, mixture, min_eigenvalue=physical_floor(segment, config))
    if segment.kind == FULL:
        values = values - np.log([piece.normalisation.length for piece in segment.pieces])
    return values


def normalisation_choosable(segment: Segment, config: CharacteriseConfig, frame: str | None) -> bool:
    """Whether :func:`choose_normalisation` weighs this segment: ``--normalisation select``, a FULL segment
    in the world's frame (``frame`` None), and the leave-one-out selection with the physical floor on
    >= MIN_LOO_PIECES demonstrations (the held-out likelihoods it compares)."""
    return (config.normalisation == "select" and segment.kind == FULL and frame is None
            and config.selection in SIZE_RULE and config.covariance_floor is None
            and len(segment.pieces) >= MIN_LOO_PIECES)


def chord_turn(segment: Segment) -> float:
    """The largest angle (degrees) between two of a FULL segment's chords (start RIP -> end RIP)."""
    directions = np.array([piece.normalisation.rotation[0] for piece in segment.pieces])
    return float(np.degrees(np.arccos(np.clip((directions @ directions.T).min(), -1.0, 1.0))))


def carried_over(resp: FloatArray, alternative: Segment, config: CharacteriseConfig) -> GaussianMixture:
    """A mixture for ``alternative`` without a search: one M-step of its rows under responsibilities
    ``resp`` (S, K) that another normalisation's mixture gives the same samples
    (:func:`gmm.mixture_from_responsibilities`), then EM (:func:`warm_refit`)."""
    start = gmm.mixture_from_responsibilities(segment_samples(alternative, config.samples_per_segment), resp,
                                              min_eigenvalue=physical_floor(alternative, config))
    return warm_refit(alternative, start, config)


def _translate_wins(gain: FloatArray) -> bool:
    return bool(gain.mean() > gain.std(ddof=1) / np.sqrt(len(gain)))


def choose_normalisation(segment: Segment, fit: MixtureFit, config: CharacteriseConfig,
                         rng: np.random.Generator, index: int = 0,
                         kept: Sequence[RelationalInterestPoint] = ()) -> tuple[Segment, MixtureFit]:
    """FULL (the paper's rotation onto the chord and scaling) or TRANSLATE for a segment between two RIPs,
    by which predicts a left-out demonstration better in the world: TRANSLATE when its leave-one-out
    log-likelihood per sample (:func:`world_held_out`) is higher by more than one standard error of the
    per-demonstration differences, else FULL (a shape that keeps its world orientation when its ends move,
    e.g. handwriting, against one that turns and stretches with them; docs/design.md).

    Only when the chords turn by MIN_CHORD_TURN or more between demonstrations: demonstrations whose ends
    all lie alike cannot show whether the shape turns with them, so the paper's FULL stays. TRANSLATE is
    first scored with FULL's components carried over (:func:`carried_over`, no search); only if it wins
    so does it get its own split/merge search, and it must win again with that."""
    if chord_turn(segment) < MIN_CHORD_TURN:
        return segment, fit
    alternative = translated(segment)
    resp = gmm.responsibilities(segment_samples(segment, config.samples_per_segment), fit.mixture)
    screen = [world_held_out(s, carried_over(resp, s, config), config) for s in (alternative, segment)]
    if not _translate_wins(screen[0] - screen[1]):  # both ways alike: FULL's components, full covariances
        return segment, fit
    baseline = world_held_out(segment, fit.mixture, config)
    alternative_fit = fit_segment(alternative, config, rng, index, kept)
    if _translate_wins(world_held_out(alternative, alternative_fit.mixture, config) - baseline):
        return alternative, alternative_fit
    return segment, fit
