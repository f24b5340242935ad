"""``characterise``, the library's entry point for section 2.1: demonstrations -> RIPs -> segments ->
mixtures -> BehaviourModel.

Core module (no files, no printing, no clock): it takes Demonstration values, not log files. It runs
RIP search (2.1.1, ripcli.characterise.rip_search), culling (2.1.2, .culling), segmentation
(2.1.3, .segmentation, with the FULL/TRANSLATE choice of .normalisation_choice), one mixture per
segment (2.1.4, .segment_fit), a --max-doubles budget (.budget) and calibration (.calibration), and
warns about moved fiducials and RIPs passed in transit.

``ripcli characterise`` calls it through ripcli.api.characterise, which also does what needs files:
reads and decodes the logs, warns about logs salvaged from a truncated recording, records each log's
name and SHA-256 with the seed in the model's provenance, and (with --manifest) fits many behaviours
in a pool; the command then writes the model file and prints the report, summary or JSON.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ripcli import __version__
from ripcli.characterise import culling, rip_search
from ripcli.characterise.alignment import align_segment
from ripcli.characterise.budget import budget_components, capped
from ripcli.characterise.calibration import calibrate
from ripcli.characterise.config import CharacteriseConfig, Progress
from ripcli.characterise.normalisation_choice import choose_normalisation, normalisation_choosable
from ripcli.characterise.orientation import (
    RipOrientation,
    candidate_orientations,
    culled_at_turns,
    extract_orientation_rips,
    with_orientation,
)
from ripcli.characterise.routes import RoutedFit
from ripcli.characterise.segment_fit import fit_segment, segment_label
from ripcli.characterise.segmentation import segment_demonstrations
from ripcli.core import rips
from ripcli.core.demonstration import Demonstration, speeds_at
from ripcli.core.frames import OBJECT, segment_object_frame
from ripcli.core.normalisation import Segment
from ripcli.errors import DataError, RipcliWarning
from ripcli.gmm import MixtureFit
from ripcli.model import BehaviourModel, ModelRip, SegmentModel, orientation_doubles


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
    orientations: tuple[RipOrientation | None, ...] = ()  # per candidate, the tool's (oriented demonstrations)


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


# B008: CharacteriseConfig is a frozen dataclass, so one shared default is safe
def characterise(demos: Sequence[Demonstration], config: CharacteriseConfig = CharacteriseConfig(), *,  # noqa: B008
                 rng: np.random.Generator, name: str = "behaviour", names: Sequence[str] | None = None,
                 provenance: Mapping[str, Any] | None = None,
                 callback: Callable[[Progress], None] | None = None) -> Characterisation:
    """Section 2.1 end to end: RIPs (2.1.1), culling (2.1.2), segments (2.1.3), mixtures (2.1.4).

    ``rng`` is the only source of randomness (one seed per segment is drawn from it, then calibration's);
    ``names`` label the demonstrations in messages; ``provenance`` is stored in the model with the
    parameters and ripcli's version; ``callback`` hears a Progress per stage ("rips", "segment",
    "calibrate"). Calibration (``config.calibrate``) runs last and leaves the mixtures as they are.
    DataError when the demonstrations do not fit together or share no RIP.
    """
    check_demonstrations(demos, names)
    notify = callback or (lambda progress: None)
    notify(Progress("rips", 0, 1, "searching"))
    candidates = tuple(rip_search.extract_rips(demos, threshold_fraction=config.rip_threshold,
                                               kinds=config.templates))
    if config.orientation_rips and "displacement" in config.templates:  # issue 30: oriented demonstrations only
        candidates += tuple(extract_orientation_rips(demos, rip_search.rip_threshold(demos, config.rip_threshold)))
    radius = culling.same_place_radius(rip_search.rip_threshold(demos, config.rip_threshold))  # one dwell, m
    culled = culling.cull_rips(candidates, radius=radius, transit_quorum=config.transit_quorum)
    notify(Progress("rips", 1, 1, f"{len(culled.kept)} kept of {len(candidates)}"))
    if not culled.kept:
        raise DataError(f"no relational interest point found at --rip-threshold {config.rip_threshold:g}; "
                        "the demonstrations share no precise moment at that tolerance (try a larger value).")
    culled = culled_at_turns(culled, demos, radius)  # oriented demonstrations only
    warn_moved_fiducials(demos, culled.kept, radius)
    warn_transit_rips(culled.kept)
    rip_indices = np.array([rip.sample_indices for rip in culled.kept])
    segments = segment_demonstrations(demos, rip_indices, frames=object_frames(culled.kept))
    if not segments:
        raise DataError(f"the demonstrations have nothing between their {len(culled.kept)} RIP(s) to model: "
                        "every piece is under 3 samples (record at a higher --rate, or longer demonstrations).")
    seeds = rng.integers(0, 2**63 - 1, size=len(segments))
    durations = [segment.durations for segment in segments]  # real: alignment puts pieces on one clock
    timings: list[np.ndarray | None] = [None] * len(segments)
    if config.align == "dtw":
        aligned = [align_segment(segment, config.samples_per_segment) for segment in segments]
        segments = tuple(segment for segment, _ in aligned)
        timings = [knots for _, knots in aligned]
    fits = []
    frames = object_frames(culled.kept)
    chosen = []
    for i, segment in enumerate(segments):
        notify(Progress("segment", i, len(segments), segment_label(segment, culled.kept)))
        fit = fit_segment(segment, config, np.random.default_rng(seeds[i]), i, culled.kept)
        if normalisation_choosable(segment, config, segment_object_frame(frames, segment.start_rip, segment.end_rip)):
            segment, fit = choose_normalisation(segment, fit, config, np.random.default_rng(seeds[i]), i,
                                                culled.kept)
        chosen.append(segment)
        fits.append(fit)
    segments = tuple(chosen)
    notify(Progress("segment", len(segments), len(segments)))
    caps: list[int | None] = [None] * len(segments)

    def assemble(fits: Sequence[MixtureFit]) -> BehaviourModel:
        model = BehaviourModel(
            name=name, n_dims=demos[0].n_dims, fiducials=tuple(sorted(demos[0].fiducials)),
            rips=tuple(model_rip(rip, demos) for rip in culled.kept),
            segments=tuple(segment_model(segment, fit, real, timing) for segment, fit, real, timing
                           in zip(segments, fits, durations, timings, strict=True)),
            provenance={**dict(provenance or {}), "parameters": config.as_dict(), "ripcli_version": __version__},
        )
        return with_orientation(model, demos, rip_indices, segments, config,  # issue 30: oriented demos only
                                [rip.orientation_spread is not None for rip in culled.kept])

    if config.max_doubles is not None:
        rip_doubles = sum(demos[0].n_dims + (rip.K is not None) for rip in culled.kept)
        # the tool's orientation (issue 30) is not sized by the budget: its doubles are set aside first
        rip_doubles += orientation_doubles_of(assemble(fits)) if all(demo.oriented for demo in demos) else 0
        caps = budget_components(fits, config.max_doubles, rip_doubles)
        fits = [capped(fit, cap) for fit, cap in zip(fits, caps, strict=True)]
    model = assemble(fits)
    if config.calibrate:
        model = replace(model, calibration=calibrate(demos, model, segments, config, rng, culled.kept, notify,
                                                     caps))
    return Characterisation(model=model, candidates=candidates, verdicts=tuple(culled.verdicts),
                            kept=tuple(culled.kept), segments=segments, fits=tuple(fits),
                            threshold=rip_search.rip_threshold(demos, config.rip_threshold),
                            provenance=model.provenance,
                            orientations=candidate_orientations(demos, [v.rip for v in culled.verdicts]))


def orientation_doubles_of(model: BehaviourModel) -> int:
    """Doubles of a model's tool orientation alone: each RIP's spread and mean, each segment's
    SegmentOrientation (``model.orientation_doubles``); 0 for a position-only model."""
    rips = sum((rip.orientation_spread is not None) + 4 * rip.oriented for rip in model.rips)
    return rips + sum(orientation_doubles(segment.orientation) for segment in model.segments
                      if segment.orientation is not None)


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


def segment_model(segment: Segment, fit: MixtureFit, durations: np.ndarray | None = None,
                  timing: np.ndarray | None = None) -> SegmentModel:
    """The model's segment; ``durations`` (s) the pieces' real ones when ``segment`` holds them aligned,
    ``timing`` its timing map (characterise.alignment)."""
    durations = segment.durations if durations is None else durations
    return SegmentModel(start_rip=segment.start_rip, end_rip=segment.end_rip, kind=segment.kind,
                        duration_mean=float(durations.mean()), duration_std=float(durations.std()),
                        mixture=fit.mixture, reference=segment.reference, timing=timing,
                        routes=fit.component_routes if isinstance(fit, RoutedFit) else None)
