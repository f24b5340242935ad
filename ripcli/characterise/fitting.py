"""The library's front door: the same steps the CLI runs, for Python users.

Core module (no files, no printing): ``characterise`` turns demonstrations into a BehaviourModel
(section 2.1); reproduction and recognition live in their own modules.
"""

from __future__ import annotations

import hashlib
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ripcli import __version__, gmm
from ripcli import recognise as recognition
from ripcli.characterise import culling, rip_search
from ripcli.characterise.segmentation import resample_piece, segment_demonstrations, segment_samples
from ripcli.core import rips
from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration, speeds_at
from ripcli.core.frames import OBJECT, segment_object_frame
from ripcli.core.normalisation import FULL, TRANSLATE, Segment, Subtrajectory, piece_normalisation
from ripcli.errors import ConvergenceWarning, DataError, RipcliWarning
from ripcli.gmm import (
    GaussianMixture,
    MixtureFit,
    affine_mixture,
    annihilate,
    column_scaling,
    em,
    fit_mixture,
    mixture_blocks,
)
from ripcli.model import BehaviourModel, Calibration, ModelRip, SegmentModel, segment_doubles

LOO_REFITS = ("warm", "full", "downdate")
NORMALISATIONS = ("select", "full")  # between two RIPs: FULL or TRANSLATE by held-out likelihood; always FULL
COVARIANCES = ("select", "full")
SELECTIONS = ("loo", "bic")
MIN_LOO_PIECES = 3  # leave-one-out selection needs >= 2 demonstrations left to fit
MIN_CHORD_TURN = 10.0  # degrees: chords closer than this in direction (one scene, endpoint noise) say nothing
#                        about whether a shape turns with its ends (choose_normalisation)
MIN_SEGMENT_SAMPLES = 8  # fewer resampled points than this cannot support a mixture over 3-4 features


@dataclass(frozen=True)
class CharacteriseConfig:
    """Parameters of section 2.1 (defaults: the paper's section 3 where it gives them)."""

    rip_threshold: float = rip_search.DEFAULT_THRESHOLD_FRACTION  # fraction of the workspace diagonal (spread)
    iterations: int = 45          # outer split/merge iterations (paper: 45)
    em_iterations: int = 500      # EM iterations per outer iteration (paper: 500)
    samples_per_segment: int = 100  # resampled points per demonstration and segment (see docs/design.md)
    covariance_floor: float | None = None  # None: the physical floor below; a number: the floor in units
    #                                        of each column's variance (ripcli <= 0.5's rule)
    position_floor: float = 1e-3    # m, least std of a component in space (>= the stylus's 20 um step)
    time_floor: float = 0.1         # s, least std of a component in time (how well a person repeats timing)
    observation_interval: float | None = 0.1  # s, samples closer than this are one observation for
    #                                            model selection (None: every resampled row counts)
    max_doubles: int | None = None  # a ceiling on the model's size (None: what the criterion chooses)
    covariance: str = "select"      # "select": each component full or block-diagonal; "full": the paper's
    normalisation: str = "select"  # "select": a segment between RIPs FULL or TRANSLATE by held-out likelihood
    #                                (choose_normalisation); "full": the paper's FULL wherever the ends allow
    selection: str = "loo"          # "loo": components and structures by leave-one-demonstration-out
    #                                 likelihood (>= 3 demonstrations; fewer: BIC); "bic": by BIC alone
    templates: tuple[str, ...] = ("displacement", "pair")
    transit_quorum: int = 0         # RIPs passed in transit need this many demonstrations (0: the paper's
    #                                 culling keeps them; culling.chance_alignment, docs/design.md)
    calibrate: bool = True          # leave-one-out scores for recognition's default threshold
    loo_refit: str = "downdate"     # calibration's refits: "warm" (EM from the full fit), "full" (fit_segment)
    #                                 or "downdate" (one M-step from the full fit's statistics)
    loo_em_iterations: int = 100    # "warm": EM steps per leave-one-out refit at most

    def as_dict(self) -> dict[str, Any]:
        return {"rip_threshold": self.rip_threshold, "iterations": self.iterations,
                "em_iterations": self.em_iterations, "samples_per_segment": self.samples_per_segment,
                "covariance_floor": self.covariance_floor, "position_floor": self.position_floor,
                "time_floor": self.time_floor, "observation_interval": self.observation_interval,
                "max_doubles": self.max_doubles, "covariance": self.covariance, "selection": self.selection,
                "normalisation": self.normalisation,
                "templates": list(self.templates), "transit_quorum": self.transit_quorum,
                "calibrate": self.calibrate, "loo_refit": self.loo_refit}

    def __post_init__(self) -> None:
        if int(self.transit_quorum) != self.transit_quorum or self.transit_quorum < 0:
            raise ValueError(f"transit_quorum must be an integer >= 0, got {self.transit_quorum!r}.")
        if self.loo_refit not in LOO_REFITS:
            raise ValueError(f"loo_refit must be one of {', '.join(LOO_REFITS)}, got {self.loo_refit!r}.")
        if self.covariance not in COVARIANCES:
            raise ValueError(f"covariance must be one of {', '.join(COVARIANCES)}, got {self.covariance!r}.")
        if self.selection not in SELECTIONS:
            raise ValueError(f"selection must be one of {', '.join(SELECTIONS)}, got {self.selection!r}.")
        if self.normalisation not in NORMALISATIONS:
            raise ValueError(f"normalisation must be one of {', '.join(NORMALISATIONS)}, "
                             f"got {self.normalisation!r}.")


@dataclass(frozen=True)
class Progress:
    """What a callback hears: the stage, and how far it is."""

    stage: str        # "rips", "segment"
    done: int
    total: int
    detail: str = ""


@dataclass(frozen=True, eq=False)
class Characterisation:
    """Everything characterise found: the model, and the audit trail behind it."""

    model: BehaviourModel
    candidates: tuple[rip_search.RelationalInterestPoint, ...]
    verdicts: tuple[culling.RipVerdict, ...]
    kept: tuple[rip_search.RelationalInterestPoint, ...]
    segments: tuple[Segment, ...]
    fits: tuple[MixtureFit, ...]
    threshold: float = 0.0  # m^2, the RIP variance threshold used
    provenance: Mapping[str, Any] = field(default_factory=dict)


def check_demonstrations(demos: Sequence[Demonstration], names: Sequence[str] | None = None) -> None:
    """Two or more distinct demonstrations of one kind: same dimensions, same fiducial names."""
    names = list(names) if names is not None else [f"demonstration {i}" for i in range(len(demos))]
    if len(demos) < 2:
        raise DataError(f"characterise needs at least 2 demonstrations, got {len(demos)}.")
    dims = {demo.n_dims for demo in demos}
    if len(dims) > 1:
        listing = ", ".join(f"{name}: {demo.n_dims}-D" for name, demo in zip(names, demos, strict=True))
        raise DataError(f"demonstrations differ in dimensions ({listing}).")
    reference = set(demos[0].fiducials)
    for name, demo in zip(names[1:], demos[1:], strict=True):
        theirs = set(demo.fiducials)
        if theirs != reference:
            missing = sorted(reference - theirs)
            extra = sorted(theirs - reference)
            parts = ([f"missing {', '.join(missing)}"] if missing else []) + (
                [f"has extra {', '.join(extra)}"] if extra else [])
            raise DataError(f"{name}: fiducials differ from {names[0]} ({'; '.join(parts)}).")
    # copies would pass for agreement: every RIP's spread over them is zero, and leave-one-out
    # calibration would score a demonstration the model has already seen
    seen: dict[bytes, str] = {}
    for name, demo in zip(names, demos, strict=True):
        key = hashlib.sha256(demo.times.tobytes() + demo.positions.tobytes()).digest()
        if key in seen:
            raise DataError(f"{seen[key]} and {name} hold the same demonstration (identical samples); "
                            "characterise needs distinct recordings of the behaviour.")
        seen[key] = name


def characterise(demos: Sequence[Demonstration], config: CharacteriseConfig = CharacteriseConfig(), *,
                 rng: np.random.Generator, name: str = "behaviour", names: Sequence[str] | None = None,
                 provenance: Mapping[str, Any] | None = None,
                 callback: Callable[[Progress], None] | None = None) -> Characterisation:
    """Section 2.1 end to end: RIPs (2.1.1), culling (2.1.2), segments (2.1.3), mixtures (2.1.4)."""
    check_demonstrations(demos, names)
    notify = callback or (lambda progress: None)
    notify(Progress("rips", 0, 1, "searching"))
    candidates = tuple(rip_search.extract_rips(demos, threshold_fraction=config.rip_threshold,
                                         kinds=config.templates))
    radius = culling.same_place_radius(rip_search.rip_threshold(demos, config.rip_threshold))  # one dwell, m
    culled = culling.cull_rips(candidates, radius=radius, transit_quorum=config.transit_quorum)
    notify(Progress("rips", 1, 1, f"{len(culled.kept)} kept of {len(candidates)}"))
    if not culled.kept:
        raise DataError(f"no relational interest point found at --rip-threshold {config.rip_threshold:g}; "
                        "the demonstrations share no precise moment at that tolerance (try a larger value).")
    warn_moved_fiducials(demos, culled.kept, radius)
    warn_transit_rips(culled.kept)
    rip_indices = np.array([rip.sample_indices for rip in culled.kept])
    segments = segment_demonstrations(demos, rip_indices, frames=object_frames(culled.kept))
    if not segments:
        raise DataError(f"the demonstrations have nothing between their {len(culled.kept)} RIP(s) to model: "
                        "every piece is under 3 samples (record at a higher --rate, or longer demonstrations).")
    seeds = rng.integers(0, 2**63 - 1, size=len(segments))
    fits = []
    frames = object_frames(culled.kept)
    chosen = []
    for i, segment in enumerate(segments):
        notify(Progress("segment", i, len(segments), _segment_label(segment, culled.kept)))
        fit = fit_segment(segment, config, np.random.default_rng(seeds[i]), i, culled.kept)
        if normalisation_choosable(segment, config, segment_object_frame(frames, segment.start_rip, segment.end_rip)):
            segment, fit = choose_normalisation(segment, fit, config, np.random.default_rng(seeds[i]), i,
                                                culled.kept)
        chosen.append(segment)
        fits.append(fit)
    segments = tuple(chosen)
    notify(Progress("segment", len(segments), len(segments)))
    caps: list[int | None] = [None] * len(segments)
    if config.max_doubles is not None:
        rip_doubles = sum(demos[0].n_dims + (rip.K is not None) for rip in culled.kept)
        caps = budget_components(fits, config.max_doubles, rip_doubles)
        fits = [capped(fit, cap) for fit, cap in zip(fits, caps, strict=True)]
    model = BehaviourModel(
        name=name, n_dims=demos[0].n_dims, fiducials=tuple(sorted(demos[0].fiducials)),
        rips=tuple(model_rip(rip, demos) for rip in culled.kept),
        segments=tuple(segment_model(segment, fit) for segment, fit in zip(segments, fits, strict=True)),
        provenance={**dict(provenance or {}), "parameters": config.as_dict(), "ripcli_version": __version__},
    )
    if config.calibrate:
        model = replace(model, calibration=calibrate(demos, model, segments, config, rng, culled.kept, notify,
                                                     caps))
    return Characterisation(model=model, candidates=candidates, verdicts=tuple(culled.verdicts),
                            kept=tuple(culled.kept), segments=segments, fits=tuple(fits),
                            threshold=rip_search.rip_threshold(demos, config.rip_threshold),
                            provenance=model.provenance)


def warn_moved_fiducials(demos: Sequence[Demonstration], kept: Sequence[rip_search.RelationalInterestPoint],
                         radius: float) -> None:
    """One warning per fiducial that had moved by the time of a RIP relative to it (culling.moved_fiducials)."""
    for name, (indices, shift) in culling.moved_fiducials(demos, kept, radius).items():
        listed = ", ".join(f"{r} ({kept[r].label})" for r in indices)
        warnings.warn(f"fiducial {name!r} had moved up to {shift * 1000:.0f} mm from where it started by the time "
                      f"of RIP(s) {listed}; a scene gives one position per fiducial, so reproduction places "
                      f"them relative to that (an object carried by the manipulator is not followed).",
                      RipcliWarning, stacklevel=3)


def warn_transit_rips(kept: Sequence[rip_search.RelationalInterestPoint]) -> None:
    """One warning naming the kept RIPs that may be chance alignments (culling.chance_alignment): passed in
    transit by fewer than rips.TRANSIT_QUORUM demonstrations. A real via point looks the same, so they
    stay; the warning says what a new demonstration that misses them will be told, and what to do."""
    doubtful = [(r, rip) for r, rip in enumerate(kept) if culling.chance_alignment(rip)]
    if not doubtful:
        return
    listed = ", ".join(f"{r} ({rip.label}, {rip.mean_relative_speed:.1f}x the median speed)"
                       for r, rip in doubtful)
    warnings.warn(f"RIP(s) {listed} are passed in transit by only {doubtful[0][1].n_demos} demonstrations, "
                  f"whose paths may meet there by chance; if new demonstrations are rejected for missing them, "
                  f"record a {rips.TRANSIT_QUORUM}th (or drop such RIPs: --transit-quorum {rips.TRANSIT_QUORUM}).",
                  RipcliWarning, stacklevel=3)


def calibrate(demos: Sequence[Demonstration], model: BehaviourModel, segments: Sequence[Segment],
              config: CharacteriseConfig, rng: np.random.Generator,
              kept: Sequence[rip_search.RelationalInterestPoint], notify: Callable[[Progress], None],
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

    return recognition.calibration_from_held_out(
        demos, model, segments, refit, callback=lambda done, total: notify(Progress("calibrate", done, total)))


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
            and config.selection == "loo" and config.covariance_floor is None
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
                         kept: Sequence[rip_search.RelationalInterestPoint] = ()) -> tuple[Segment, MixtureFit]:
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


def fit_segment(segment: Segment, config: CharacteriseConfig, rng: np.random.Generator, index: int = 0,
                kept: Sequence[rip_search.RelationalInterestPoint] = ()) -> MixtureFit:
    """The split/merge EM of section 2.1.4 on one segment's resampled pieces."""
    samples = segment_samples(segment, config.samples_per_segment)
    if len(samples) < MIN_SEGMENT_SAMPLES or np.ptp(samples[:, 0]) <= 0:
        raise DataError(f"segment {index} ({_segment_label(segment, kept)}) is too short to fit: "
                        f"{len(samples)} samples spanning {np.ptp(samples[:, 0]):.3g} s.")
    if config.covariance_floor is not None:  # the relative floor, every resampled row an observation
        return fit_mixture(samples, rng=rng, max_outer=config.iterations, max_em=config.em_iterations,
                           min_eigenvalue=config.covariance_floor, covariance=config.covariance)
    groups = None
    if config.selection == "loo" and len(segment.pieces) >= MIN_LOO_PIECES:
        groups = np.repeat(np.arange(len(segment.pieces)), config.samples_per_segment)
    return fit_mixture(samples, rng=rng, max_outer=config.iterations, max_em=config.em_iterations,
                       floor=physical_floor(segment, config), n_effective=independent_observations(segment, config),
                       covariance=config.covariance, groups=groups)


def budget_components(fits: Sequence[MixtureFit], budget: int, fixed: int = 0) -> list[int]:
    """How many components each segment keeps so that the model fits in ``budget`` doubles, ``fixed``
    of which the RIPs take.

    Every segment starts at its smallest candidate (one component); then, greedily, the move that buys
    the most criterion per double (BIC, counting independent observations: an estimate of how much
    held-out log-likelihood a component adds) is taken while it fits, never beyond the size the
    criterion chose unbudgeted. A candidate costs what the model file stores (``segment_doubles``:
    its covariance structure included). DataError when even one component per segment does not fit.
    """
    need = least_doubles(fits, fixed)
    if budget < need:
        raise DataError(f"--max-doubles {budget} is below the {need} doubles this model needs at least: "
                        f"{fixed} for its RIPs and {need - fixed} for one component in each of its "
                        f"{len(fits)} segments.")
    candidates = [[m for m in fit.by_size if m.n_components <= fit.n_components] or [fit.mixture] for fit in fits]
    values = [list(fit.by_size_criterion[:len(c)]) or [0.0] for fit, c in zip(fits, candidates, strict=True)]
    chosen = [0] * len(fits)
    spent = need
    while True:
        best, move = 0.0, None
        for s, (ms, vs) in enumerate(zip(candidates, values, strict=True)):
            for j in range(chosen[s] + 1, len(ms)):
                # > 0: a component more costs at least 2 D means and a weight, a structure saves less
                cost = segment_doubles(ms[j]) - segment_doubles(ms[chosen[s]])
                gain = vs[chosen[s]] - vs[j]  # lower criterion is better
                if spent + cost <= budget and gain / cost > best:
                    best, move = gain / cost, (s, j, cost)
        if move is None:
            return [ms[c].n_components for ms, c in zip(candidates, chosen, strict=True)]
        s, j, cost = move
        chosen[s], spent = j, spent + cost


def least_doubles(fits: Sequence[MixtureFit], fixed: int = 0) -> int:
    """Doubles of the least model: ``fixed`` (the RIPs) and each segment's smallest candidate."""
    return fixed + sum(segment_doubles((fit.by_size or (fit.mixture,))[0]) for fit in fits)


def capped(fit: MixtureFit, cap: int | None) -> MixtureFit:
    """The fit, or its best candidate of at most ``cap`` components (``MixtureFit.by_size``)."""
    if cap is None or fit.n_components <= cap:
        return fit
    index = max(i for i, m in enumerate(fit.by_size) if m.n_components <= cap)
    mixture = fit.by_size[index]
    return replace(fit, mixture=mixture, n_components=mixture.n_components,
                   criterion=fit.by_size_criterion[index])


def physical_floor(segment: Segment, config: CharacteriseConfig) -> FloatArray:
    """Step 3's floor per column of (t, normalised space), as variances: time_floor^2 (s^2), and
    position_floor^2 (m^2) mapped into the segment's frame (x of a FULL segment is divided by its length)."""
    d = segment.pieces[0].positions.shape[1]
    spatial = np.full(d, config.position_floor)
    if segment.kind == FULL:
        spatial[0] /= float(np.mean([piece.normalisation.length for piece in segment.pieces]))
    return np.concatenate([[config.time_floor], spatial]) ** 2


def independent_observations(segment: Segment, config: CharacteriseConfig) -> float:
    """The evidence a segment holds for model selection: per piece, its recorded samples, but at most one
    per ``observation_interval`` (a demonstrated movement is smooth: closer samples repeat each other)."""
    if config.observation_interval is None:
        return float(len(segment.pieces) * config.samples_per_segment)
    counts = [min(len(piece.times), 1.0 + piece.duration / config.observation_interval)
              for piece in segment.pieces]
    return max(float(sum(counts)), 1.0)


def warm_refit(segment: Segment, mixture: GaussianMixture, config: CharacteriseConfig, index: int = 0,
               kept: Sequence[rip_search.RelationalInterestPoint] = ()) -> GaussianMixture:
    """A leave-one-out refit for calibration: EM (with step 3's floor and step 4's elimination) on the
    remaining pieces, started from the full fit's ``mixture``, at most ``config.loo_em_iterations`` steps.

    The split/merge search is not repeated: the held-out demonstration still took part in choosing the
    number of components, but every weight, mean and covariance is refitted without it, which is
    what the held-out score measures (bench_characterise compares it with ``loo_refit="full"``).
    The data is standardised per column as ``fit_mixture`` does, so the floor means the same.
    """
    samples = segment_samples(segment, config.samples_per_segment)
    if len(samples) < MIN_SEGMENT_SAMPLES or np.ptp(samples[:, 0]) <= 0:
        raise DataError(f"segment {index} ({_segment_label(segment, kept)}) is too short to refit: "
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
                    index: int = 0, kept: Sequence[rip_search.RelationalInterestPoint] = ()) -> GaussianMixture:
    """A leave-one-out refit for calibration at O(K D^2) per demonstration: one M-step (eq. 8-11 with
    step 3's floor, then step 4's elimination) on the pieces other than ``held_out``, weighted by
    the full fit's responsibilities, obtained by subtracting the held-out piece's sufficient
    statistics from the totals (gmm.downdated_m_step) instead of running EM over N - 1 pieces.

    Floor and elimination as :func:`warm_refit` applies them to the same rows, so this is its first
    EM step; the number of components is the full fit's (minus any eliminated).
    """
    rows = statistics.samples[statistics.pieces != held_out]
    if len(rows) < MIN_SEGMENT_SAMPLES or np.ptp(rows[:, 0]) <= 0:
        raise DataError(f"segment {index} ({_segment_label(segment, kept)}) is too short to refit: "
                        f"{len(rows)} samples spanning {np.ptp(rows[:, 0]):.3g} s.")
    if config.covariance_floor is not None:  # the relative floor, in units of the remaining rows' spread
        floor = config.covariance_floor * column_scaling(rows)[1] ** 2
    else:
        floor = physical_floor(replace(segment, pieces=segment.pieces[:held_out] + segment.pieces[held_out + 1:]),
                               config)
    mixture = gmm.downdated_m_step(statistics.statistics, held_out, min_eigenvalue=floor)
    return annihilate(mixture, len(rows))[0]


def model_rip(rip: rip_search.RelationalInterestPoint, demos: Sequence[Demonstration]) -> ModelRip:
    """The model's copy of a kept RIP: no per-demonstration data, but how fast they passed it."""
    return ModelRip(kind=rip.kind, fiducials=tuple(rip.fiducials), offset=rip.offset, K=rip.K, frame=rip.frame,
                    reference=rip.reference,
                    spread=float(rip.spread), normalised_time=float(np.mean(rip.normalised_times)),
                    time_spread=float(np.std(rip.normalised_times)),
                    speed=float(np.mean([speeds_at(demo, [i])[0] for demo, i in
                                         zip(demos, rip.sample_indices, strict=True)])))


def object_frames(kept: Sequence[rip_search.RelationalInterestPoint]) -> list[str | None]:
    """Per kept RIP, the fiducial whose own frame its offset is in (None: the world's)."""
    return [rip.fiducials[0] if rip.frame == OBJECT else None for rip in kept]


def segment_model(segment: Segment, fit: MixtureFit) -> SegmentModel:
    durations = segment.durations
    return SegmentModel(start_rip=segment.start_rip, end_rip=segment.end_rip, kind=segment.kind,
                        duration_mean=float(durations.mean()), duration_std=float(durations.std()),
                        mixture=fit.mixture, reference=segment.reference)


def _segment_label(segment: Segment, kept: Sequence[rip_search.RelationalInterestPoint]) -> str:
    def anchor(index: int | None, default: str) -> str:
        if index is None:
            return default
        return f"RIP {index}" + (f" ({'/'.join(kept[index].fiducials)})" if index < len(kept) else "")
    return f"{anchor(segment.start_rip, 'trace start')} -> {anchor(segment.end_rip, 'trace end')}"
