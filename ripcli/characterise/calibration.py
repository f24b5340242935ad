"""Recognition's calibration at characterise time: every demonstration scored by a model refitted
without it (leave-one-demonstration-out), so that recognise has a default threshold.

Core module (no files, no printing). The RIPs of 2.1.1-2.1.2 stay fixed; each segment's mixture
(2.1.4) is refitted on the other demonstrations' pieces in one of three ways (``loo_refit``): the
whole split/merge search (``fit_segment``), EM from the full fit (``warm_refit``), or one M-step
downdated from the full fit's per-piece statistics (``downdated_refit``, the default). The scoring
itself is ripcli.recognise's.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from ripcli import gmm
from ripcli import recognise as recognition
from ripcli.characterise.budget import capped
from ripcli.characterise.config import CharacteriseConfig, Progress
from ripcli.characterise.rip_search import RelationalInterestPoint
from ripcli.characterise.segment_fit import MIN_SEGMENT_SAMPLES, fit_segment, physical_floor, segment_label
from ripcli.characterise.segmentation import resample_piece, segment_samples
from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.core.normalisation import Segment
from ripcli.errors import ConvergenceWarning, DataError, RipcliWarning
from ripcli.gmm import GaussianMixture, affine_mixture, annihilate, column_scaling, em, mixture_blocks
from ripcli.model import BehaviourModel, Calibration


def calibrate(demos: Sequence[Demonstration], model: BehaviourModel, segments: Sequence[Segment],
              config: CharacteriseConfig, rng: np.random.Generator,
              kept: Sequence[RelationalInterestPoint], notify: Callable[[Progress], None],
              caps: Sequence[int | None] | None = None) -> Calibration:
    """Recognition's calibration: training and leave-one-out scores (RIPs fixed, mixtures refitted).

    The leave-one-out seeds are drawn after the model's own fits, so calibrating leaves the model's
    mixtures bit-identical to an uncalibrated run. ``caps``: the most components each refit may keep
    (a --max-doubles budget's allocation), so the threshold is calibrated on models of the same size.
    ``config.loo_refit`` "full" refits each segment without the held-out demonstration by the whole
    split/merge EM (N refits of N - 1 demonstrations: quadratic in N); "warm" runs EM from the full
    model's mixture instead (:func:`warm_refit`); "downdate" (default) takes one M-step from the full
    fit's per-piece statistics (:func:`downdated_refit`: one pass over the data per segment for all N
    refits; docs/design.md, "Speed"). Both cheap refits keep the full model's (capped) size.
    """
    caps = [None] * len(segments) if caps is None else list(caps)
    if len(demos) == 2:  # the bound of the next score from two: t_{0.99, 1} = 31.8 spreads wide
        spreads = recognition.student_t_quantile(recognition.THRESHOLD_CONFIDENCE, 1) * math.sqrt(1 + 1 / 2)
        warnings.warn(f"calibration: 2 demonstrations give 2 leave-one-out scores, too few to bound the next "
                      f"one's: the default recognition threshold lies {spreads:.0f} of their spreads below "
                      f"their mean and accepts almost any log that reaches the RIPs; record at least 3, or "
                      f"give recognise a --threshold.", RipcliWarning, stacklevel=2)
    loo_seeds = rng.integers(0, 2**63 - 1, size=len(segments))
    statistics: dict[int, PieceStatistics] = {}  # per segment, computed once for its N refits

    def refit(segment: Segment, index: int) -> GaussianMixture:
        try:
            if config.loo_refit == "downdate":
                full = segments[index]
                if index not in statistics:
                    statistics[index] = piece_statistics(full, model.segments[index].mixture, config)
                return downdated_refit(full, held_out_piece(full, segment), statistics[index], config, index,
                                       kept)
            if config.loo_refit == "warm":
                return warm_refit(segment, model.segments[index].mixture, config, index, kept)
            fit = fit_segment(segment, config, np.random.default_rng(loo_seeds[index]), index, kept)
            return capped(fit, caps[index]).mixture
        except DataError as exc:
            # without one demonstration a short segment may have too few samples to refit: score the
            # held-out one under the full model's mixture there -- optimistic, so say so
            warnings.warn(f"calibration: {exc} Without one demonstration it cannot be refitted; its "
                          f"leave-one-out score uses the full model's mixture there (an optimistic "
                          f"threshold).", RipcliWarning, stacklevel=2)
            return model.segments[index].mixture

    def progress(done: int, total: int) -> None:
        notify(Progress("calibrate", done, total))

    return recognition.calibration_from_held_out(demos, model, segments, refit, callback=progress)


def warm_refit(segment: Segment, mixture: GaussianMixture, config: CharacteriseConfig, index: int = 0,
               kept: Sequence[RelationalInterestPoint] = ()) -> GaussianMixture:
    """A leave-one-out refit for calibration: EM (with step 3's floor and step 4's elimination) on the
    remaining pieces, started from the full fit's ``mixture``, at most ``config.loo_em_iterations`` steps.

    The split/merge search is not repeated: the held-out demonstration still took part in choosing the
    number of components, but every weight, mean and covariance is refitted without it, which is
    what the held-out score measures (bench_characterise compares it with ``loo_refit="full"``).
    The data is standardised per column as ``fit_mixture`` does, so the floor means the same.
    """
    samples = segment_samples(segment, config.samples_per_segment)
    if len(samples) < MIN_SEGMENT_SAMPLES or np.ptp(samples[:, 0]) <= 0:
        raise DataError(f"segment {index} ({segment_label(segment, kept)}) is too short to refit: "
                        f"{len(samples)} samples spanning {np.ptp(samples[:, 0]):.3g} s.")
    offset, scale = column_scaling(samples)
    standardised = (samples - offset) / scale
    # step 3's floor in standardised units, exactly as fit_segment hands it to fit_mixture
    floor = config.covariance_floor if config.covariance_floor is not None else \
        physical_floor(segment, config) / scale**2
    current = affine_mixture(mixture, 1.0 / scale, -offset / scale)
    with warnings.catch_warnings():  # a capped warm start is expected to stop before tol
        warnings.simplefilter("ignore", ConvergenceWarning)
        for _ in range(current.n_components):  # re-run EM after each elimination, as fit_mixture does
            current = em(standardised, current, max_iter=config.loo_em_iterations, min_eigenvalue=floor,
                         accelerate=True, blocks=mixture_blocks(current)).mixture  # the model's structure
            current, removed = annihilate(current, len(standardised))
            if not removed:
                break
    return affine_mixture(current, scale, offset)


@dataclass(frozen=True, eq=False)
class PieceStatistics:
    """A segment's resampled rows, which piece each row comes from, and the full fit's per-piece
    sufficient statistics (gmm.group_statistics): what every leave-one-out downdate starts from."""

    samples: FloatArray
    pieces: np.ndarray   # (S,) piece index per row
    statistics: gmm.GroupStatistics


def piece_statistics(segment: Segment, mixture: GaussianMixture, config: CharacteriseConfig) -> PieceStatistics:
    """The full fit's responsibilities on the segment's rows (as fit_segment resamples them), summed
    per piece: one pass over the data for all N leave-one-out refits."""
    blocks = [resample_piece(piece, config.samples_per_segment) for piece in segment.pieces]
    samples = np.vstack(blocks)
    labels = np.repeat(np.arange(len(blocks)), [len(block) for block in blocks])
    return PieceStatistics(samples, labels, gmm.group_statistics(samples, mixture, labels))


def held_out_piece(segment: Segment, remaining: Segment) -> int:
    """Which piece of ``segment`` ``remaining`` lacks (the pieces keep their order and identity)."""
    if len(remaining.pieces) != len(segment.pieces) - 1:
        raise ValueError(f"expected {len(segment.pieces) - 1} remaining pieces, got {len(remaining.pieces)}.")
    for i, piece in enumerate(remaining.pieces):
        if piece is not segment.pieces[i]:
            return i
    return len(remaining.pieces)


def downdated_refit(segment: Segment, held_out: int, statistics: PieceStatistics, config: CharacteriseConfig,
                    index: int = 0, kept: Sequence[RelationalInterestPoint] = ()) -> GaussianMixture:
    """A leave-one-out refit for calibration at O(K D^2) per demonstration: one M-step (eq. 8-11 with
    step 3's floor, then step 4's elimination) on the pieces other than ``held_out``, weighted by
    the full fit's responsibilities, obtained by subtracting the held-out piece's sufficient
    statistics from the totals (gmm.downdated_m_step) instead of running EM over N - 1 pieces.

    Floor and elimination as :func:`warm_refit` applies them to the same rows, so this is its first
    EM step; the number of components is the full fit's (minus any eliminated).
    """
    rows = statistics.samples[statistics.pieces != held_out]
    if len(rows) < MIN_SEGMENT_SAMPLES or np.ptp(rows[:, 0]) <= 0:
        raise DataError(f"segment {index} ({segment_label(segment, kept)}) is too short to refit: "
                        f"{len(rows)} samples spanning {np.ptp(rows[:, 0]):.3g} s.")
    if config.covariance_floor is not None:  # the relative floor, in units of the remaining rows' spread
        floor = config.covariance_floor * column_scaling(rows)[1] ** 2
    else:
        floor = physical_floor(replace(segment, pieces=segment.pieces[:held_out] + segment.pieces[held_out + 1:]),
                               config)
    mixture = gmm.downdated_m_step(statistics.statistics, held_out, min_eigenvalue=floor)
    return annihilate(mixture, len(rows))[0]
