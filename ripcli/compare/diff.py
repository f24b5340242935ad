r"""What changed between two behaviour models A and B, at three levels, and a verdict (``ripcli diff``).

1. RIPs (``ripcli.compare.matching``): each pair's offset moved (mm), spread change (mm), time moved
   (normalised, and s at A's mean total duration); RIPs removed from A or added in B.
2. Segments whose anchors are paired: duration change (s), components and doubles of each, and two
   divergences between the two mixtures in the segment's normalised frame (``ripcli.gmm``): the
   closed-form Cauchy-Schwarz divergence (symmetric) and Monte Carlo KL both ways with standard
   errors. A segment normalised differently in the two models (full vs translate) has no common
   frame: it is a change, and no divergence is computed.
3. Behaviour: both models reproduced in the same seeded scenes (``ripcli.compare.scenes``,
   ``ripcli.reproduce``), their paths compared by the discrete Frechet distance (mm) and each path
   scored by the other model (``ripcli.recognise``): cross-recognition.

The verdict: "same behaviour" when no change exceeds its tolerance (:class:`Tolerances`), otherwise
"changed", with the changes in decreasing ratio of value to tolerance (a RIP added or removed is
infinite: always first). Models with no RIP in common are not two versions of one behaviour:
:func:`diff_models` refuses them (NotApplicableError).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ripcli.compare.frechet import discrete_frechet, resample_path
from ripcli.compare.matching import RipPairing, match_model_rips, match_segments, offset_distance
from ripcli.compare.orientation import OrientationSegmentChange, rip_orientation_change, segment_orientation_change
from ripcli.compare.scenes import shared_scenes
from ripcli.core import rotations
from ripcli.core.demonstration import Demonstration, FiducialTrack
from ripcli.errors import DataError, NotApplicableError, SceneError
from ripcli.gmm import cauchy_schwarz_divergence, kl_monte_carlo
from ripcli.model import BehaviourModel
from ripcli.recognise import evaluate, score_demonstration
from ripcli.reproduce import check_scene, reproduce_in_scene

__all__ = ["DEFAULT_TOLERANCE_DEGREES", "DEFAULT_TOLERANCE_DIVERGENCE", "DEFAULT_TOLERANCE_MM",
           "DEFAULT_TOLERANCE_SCORE", "Change", "ModelDiff", "RipChange", "SceneComparison", "SegmentChange",
           "Tolerances", "cross_recognition_loss", "diff_models"]

# Defaults from measurement (docs/design.md "Model diff"): refits of the same logs with other seeds stay
# well inside them; models of the line drawing's wrong variants exceed them.
DEFAULT_TOLERANCE_MM = 25.0         # mm: a RIP's offset moved, and the median Frechet distance of the paths
DEFAULT_TOLERANCE_DIVERGENCE = 4.0  # nats: a segment's Cauchy-Schwarz divergence
DEFAULT_TOLERANCE_SCORE = 0.5       # nats/sample: cross-recognition's loss (own path vs the other's, one model)
DEFAULT_TOLERANCE_DEGREES = 5.0     # degrees: a RIP's mean orientation, a segment's orientation path, the paths'
KL_SAMPLES = 20_000                 # Monte Carlo draws per KL direction
PATH_POINTS = 200                   # points per path for the discrete Frechet distance (equal arc length)
SCORE_RATE = 100.0                  # Hz: a reproduced path sampled as a log to be scored


@dataclass(frozen=True)
class Tolerances:
    """What "same behaviour" allows: mm (a RIP's offset, the median path distance), nats (CS divergence),
    nats/sample (cross-recognition: how much worse a model scores the other's path than its own), degrees
    (the tool's orientation: a RIP's mean, a segment's orientation path, the reproduced paths')."""

    mm: float = DEFAULT_TOLERANCE_MM
    divergence: float = DEFAULT_TOLERANCE_DIVERGENCE
    score: float = DEFAULT_TOLERANCE_SCORE
    degrees: float = DEFAULT_TOLERANCE_DEGREES

    def __post_init__(self) -> None:
        for name in ("mm", "divergence", "score", "degrees"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"the {name} tolerance must be a positive number, got {value!r}.")


@dataclass(frozen=True)
class RipChange:
    """One RIP of A paired with one of B: label, offset_moved_mm, spread_change_mm (B - A),
    time_moved (normalised, B - A), time_moved_s (at A's mean total duration), K_change (pairs); the tool's
    orientation (``compare.orientation.rip_orientation_change``): orientation (status, None: position only),
    orientation_degrees (the angle between the means), orientation_spread_change_degrees (B - A)."""

    a: int
    b: int
    label: str
    offset_moved_mm: float
    spread_change_mm: float
    time_moved: float
    time_moved_s: float
    K_change: float | None
    orientation: str | None = None
    orientation_degrees: float | None = None
    orientation_spread_change_degrees: float | None = None


@dataclass(frozen=True)
class SegmentChange:
    """One segment of A paired with one of B (by their anchors).

    duration_change_s : B - A of the mean durations
    components, doubles : (A's, B's)
    normalisation : (A's, B's) kinds; divergences only when they agree
    cauchy_schwarz : nats (None: no common frame)
    kl_ab, kl_ba : (value, standard error) nats of KL(A || B), KL(B || A) (None: no common frame)
    orientation : the orientation mixtures compared (None: neither has one); oriented : (A's, B's) have one
    """

    a: int
    b: int
    anchors: str
    duration_change_s: float
    components: tuple[int, int]
    doubles: tuple[int, int]
    normalisation: tuple[str, str]
    cauchy_schwarz: float | None
    kl_ab: tuple[float, float] | None
    kl_ba: tuple[float, float] | None
    orientation: OrientationSegmentChange | None = None
    oriented: tuple[bool, bool] = (False, False)


@dataclass(frozen=True)
class SceneComparison:
    """Both models in one generated scene.

    frechet_mm : discrete Frechet distance of the two paths (None: one could not be reproduced)
    scores : nats/sample, {"a_by_a", "b_by_a", "b_by_b", "a_by_b"}: each path scored by each model
    accepted : the same keys: the scoring model's threshold accepts the path (None: no calibration)
    error : why a model could not be reproduced here (None)
    """

    index: int
    frechet_mm: float | None
    scores: dict[str, float] = field(default_factory=dict)
    accepted: dict[str, bool | None] = field(default_factory=dict)
    error: str | None = None


@dataclass(frozen=True)
class Change:
    """One difference held against its tolerance: ``ratio`` = value / tolerance (inf: a structural change)."""

    what: str
    value: float
    tolerance: float
    message: str

    @property
    def ratio(self) -> float:
        return math.inf if math.isinf(self.value) else self.value / self.tolerance

    @property
    def exceeds(self) -> bool:
        return self.ratio > 1.0


@dataclass(frozen=True)
class ModelDiff:
    """Everything :func:`diff_models` found; ``changes`` sorted largest first, ``same`` the verdict."""

    a_name: str
    b_name: str
    pairing: RipPairing
    rips: tuple[RipChange, ...]
    a_labels: tuple[str, ...]
    b_labels: tuple[str, ...]
    segments: tuple[SegmentChange, ...]
    unmatched_segments: tuple[tuple[int, ...], tuple[int, ...]]
    scenes: tuple[SceneComparison, ...]
    tolerances: Tolerances
    changes: tuple[Change, ...]
    seed_scenes: int

    @property
    def same(self) -> bool:
        return not any(change.exceeds for change in self.changes)

    @property
    def verdict(self) -> str:
        return "same behaviour" if self.same else "changed"

    @property
    def frechet_median_mm(self) -> float | None:
        values = [s.frechet_mm for s in self.scenes if s.frechet_mm is not None]
        return float(np.median(values)) if values else None


def diff_models(a: BehaviourModel, b: BehaviourModel, *, rng: np.random.Generator, n_scenes: int = 8,
                tolerances: Tolerances = Tolerances(), kl_samples: int = KL_SAMPLES) -> ModelDiff:
    """Compare A with B at the RIP, segment and behaviour levels (module docstring); NotApplicableError
    when they share no RIP, DataError when their dimensions differ."""
    if a.n_dims != b.n_dims:
        raise DataError(f"the models are {a.n_dims}-D and {b.n_dims}-D; a diff needs one dimension.")
    pairing = match_model_rips(a, b)
    if not pairing.pairs and (a.rips or b.rips):
        raise NotApplicableError("the models have no RIP in common (no two with the same kind, fiducials and "
                                 "frame): they are not two versions of one behaviour.")
    total_a = sum(s.duration_mean for s in a.segments)
    rips = tuple(_rip_change(a, b, i, j, total_a) for i, j in pairing.pairs)
    segment_pairs = match_segments(a, b, pairing)
    segments = tuple(_segment_change(a, b, s, t, rng, kl_samples) for s, t in segment_pairs)
    unmatched = (tuple(s for s in range(len(a.segments)) if s not in {p for p, _ in segment_pairs}),
                 tuple(t for t in range(len(b.segments)) if t not in {q for _, q in segment_pairs}))
    scenes = tuple(_scene_comparison(a, b, k, fiducials, orientations)
                   for k, (fiducials, orientations) in enumerate(shared_scenes((a, b), n_scenes, rng)))
    changes = _changes(a, b, pairing, rips, segments, unmatched, scenes, tolerances)
    return ModelDiff(a_name=a.name, b_name=b.name, pairing=pairing, rips=rips,
                     a_labels=tuple(r.label for r in a.rips), b_labels=tuple(r.label for r in b.rips),
                     segments=segments, unmatched_segments=unmatched, scenes=scenes, tolerances=tolerances,
                     changes=changes, seed_scenes=n_scenes)


def _rip_change(a: BehaviourModel, b: BehaviourModel, i: int, j: int, total_a: float) -> RipChange:
    ra, rb = a.rips[i], b.rips[j]
    moved = rb.normalised_time - ra.normalised_time
    status, angle, spread = rip_orientation_change(ra, rb)
    return RipChange(a=i, b=j, label=ra.label, offset_moved_mm=1000.0 * offset_distance(ra, rb),
                     spread_change_mm=1000.0 * (rb.spread - ra.spread), time_moved=float(moved),
                     time_moved_s=float(moved * total_a),
                     K_change=None if ra.K is None else float((rb.K or 0.0) - ra.K),
                     orientation=status, orientation_degrees=angle, orientation_spread_change_degrees=spread)


def _anchors(start: int | None, end: int | None) -> str:
    return f"{'start' if start is None else f'RIP {start}'} -> {'end' if end is None else f'RIP {end}'}"


def _segment_change(a: BehaviourModel, b: BehaviourModel, s: int, t: int, rng: np.random.Generator,
                    kl_samples: int) -> SegmentChange:
    sa, sb = a.segments[s], b.segments[t]
    common = sa.kind == sb.kind
    cs = kl_ab = kl_ba = None
    if common:
        cs = cauchy_schwarz_divergence(sa.mixture, sb.mixture)
        ab = kl_monte_carlo(sa.mixture, sb.mixture, rng=rng, n_samples=kl_samples)
        ba = kl_monte_carlo(sb.mixture, sa.mixture, rng=rng, n_samples=kl_samples)
        kl_ab, kl_ba = (ab.value, ab.standard_error), (ba.value, ba.standard_error)
    return SegmentChange(a=s, b=t, anchors=_anchors(sa.start_rip, sa.end_rip),
                         duration_change_s=float(sb.duration_mean - sa.duration_mean),
                         components=(sa.mixture.n_components, sb.mixture.n_components),
                         doubles=(a.segment_doubles[s], b.segment_doubles[t]), normalisation=(sa.kind, sb.kind),
                         cauchy_schwarz=cs, kl_ab=kl_ab, kl_ba=kl_ba,
                         orientation=segment_orientation_change(sa.orientation, sb.orientation, rng=rng,
                                                                kl_samples=kl_samples),
                         oriented=(sa.orientation is not None, sb.orientation is not None))


def _path_as_log(times: np.ndarray, positions: np.ndarray, fiducials: dict, orientations: dict,
                 tool: np.ndarray | None = None) -> Demonstration:
    tracks = {name: FiducialTrack.fixed(position, orientations.get(name)) for name, position in fiducials.items()}
    return Demonstration(times=times - times[0], positions=positions, fiducials=tracks, orientations=tool)


def _tool(reproduction: object, times: np.ndarray) -> np.ndarray | None:
    """The path's tool orientation at ``times`` (one hemisphere along it), None for a position-only path."""
    if getattr(reproduction, "orientations", None) is None:
        return None
    q = rotations.unit(reproduction.orientation_at(times))  # type: ignore[attr-defined]
    flips = np.cumsum(np.r_[False, np.sum(q[1:] * q[:-1], axis=1) < 0]) % 2 == 1
    return np.where(flips[:, None], -q, q)


def _scene_comparison(a: BehaviourModel, b: BehaviourModel, index: int, fiducials: dict,
                      orientations: dict) -> SceneComparison:
    paths, tools = {}, {}
    for key, model in (("a", a), ("b", b)):
        try:
            checked = check_scene(model, fiducials, orientations, source=f"generated scene {index}", warn=False)
            reproduction = reproduce_in_scene(model, checked)
            paths[key] = reproduction.sample(SCORE_RATE)
            tools[key] = _tool(reproduction, paths[key][0])  # the tool's orientation scored too (issue 30)
        except (DataError, SceneError) as exc:
            return SceneComparison(index=index, frechet_mm=None, error=f"model {key.upper()}: {exc}")
    (_, pa), (_, pb) = paths["a"], paths["b"]
    frechet = 1000.0 * discrete_frechet(resample_path(pa, PATH_POINTS), resample_path(pb, PATH_POINTS))
    scores: dict[str, float] = {}
    accepted: dict[str, bool | None] = {}
    for path_key, (times, positions) in paths.items():
        log = _path_as_log(times, positions, fiducials, orientations, tools[path_key])
        for model_key, model in (("a", a), ("b", b)):
            key = f"{path_key}_by_{model_key}"
            try:
                score = score_demonstration(model, log)
            except DataError:
                scores[key], accepted[key] = -math.inf, False if model.calibration is not None else None
                continue
            scores[key] = float(score.log_likelihood)
            accepted[key] = evaluate(model, score).recognised if model.calibration is not None else None
    return SceneComparison(index=index, frechet_mm=float(frechet), scores=scores, accepted=accepted)


def _changes(a: BehaviourModel, b: BehaviourModel, pairing: RipPairing, rips: tuple[RipChange, ...],
             segments: tuple[SegmentChange, ...], unmatched: tuple[tuple[int, ...], tuple[int, ...]],
             scenes: tuple[SceneComparison, ...], tol: Tolerances) -> tuple[Change, ...]:
    found: list[Change] = []
    if pairing.removed:
        found.append(Change("rips removed", math.inf, 1.0, f"{_rip_list(a, pairing.removed)} of A not in B"))
    if pairing.added:
        found.append(Change("rips added", math.inf, 1.0, f"{_rip_list(b, pairing.added)} of B not in A"))
    if pairing.crossed:
        found.append(Change("rip order", math.inf, 1.0, "the paired RIPs come in another temporal order in B"))
    for rip in rips:
        found.append(Change("rip offset", rip.offset_moved_mm, tol.mm,
                            f"RIP {rip.a} ({rip.label}) moved {rip.offset_moved_mm:.3g} mm (B's RIP {rip.b})"))
        found.extend(_rip_orientation_changes(a, b, rip, tol))
    for side, (model, other) in enumerate(((a, "B"), (b, "A"))):
        if unmatched[side]:
            names = ", ".join(f"{k} ({_anchors(model.segments[k].start_rip, model.segments[k].end_rip)})"
                              for k in unmatched[side])
            found.append(Change("segments " + ("removed" if side == 0 else "added"), math.inf, 1.0,
                                f"segment{'s' * (len(unmatched[side]) > 1)} {names} of {'AB'[side]} without a "
                                f"counterpart in {other}"))
    for seg in segments:
        if seg.cauchy_schwarz is None:
            found.append(Change("segment normalisation", math.inf, 1.0,
                                f"segment {seg.a} ({seg.anchors}) is normalised {seg.normalisation[0]} in A, "
                                f"{seg.normalisation[1]} in B"))
        else:
            found.append(Change("segment divergence", seg.cauchy_schwarz, tol.divergence,
                                f"segment {seg.a} ({seg.anchors}): Cauchy-Schwarz divergence "
                                f"{seg.cauchy_schwarz:.3g} nats"))
        found.extend(_segment_orientation_changes(seg, tol))
    reproduced = [s for s in scenes if s.frechet_mm is not None]
    if scenes and len(reproduced) < len(scenes):
        failed = len(scenes) - len(reproduced)
        first = next(s.error for s in scenes if s.error is not None)
        found.append(Change("reproduction", math.inf, 1.0, f"{failed} of {len(scenes)} scenes reproduce with one "
                                                           f"model only ({first})"))
    if reproduced:
        median = float(np.median([s.frechet_mm for s in reproduced]))
        found.append(Change("behaviour paths", median, tol.mm,
                            f"the reproduced paths are {median:.3g} mm apart (median Frechet distance over "
                            f"{len(reproduced)} scenes)"))
        for judge, path, other in (("a", "b", "A"), ("b", "a", "B")):
            loss = cross_recognition_loss(reproduced, judge, path)
            found.append(Change("cross-recognition", loss, tol.score,
                                f"model {other} scores the other model's paths {loss:.3g} nats/sample below its own "
                                f"(median over {len(reproduced)} scenes)"))
    found.sort(key=lambda c: -c.ratio)  # stable: structural changes in the order above, RIPs before segments
    return tuple(found)


def _rip_orientation_changes(a: BehaviourModel, b: BehaviourModel, rip: RipChange, tol: Tolerances) -> list[Change]:
    """A paired RIP's orientation: its mean's angle against the degrees tolerance; a mean only one model
    has, or means in different axes, a structural change."""
    where = f"RIP {rip.a} ({rip.label})"
    if rip.orientation == "both":
        assert rip.orientation_degrees is not None
        spread = "" if rip.orientation_spread_change_degrees is None else \
            f", spread {rip.orientation_spread_change_degrees:+.3g} degrees"
        return [Change("rip orientation", rip.orientation_degrees, tol.degrees,
                       f"{where}: the tool's orientation turned {rip.orientation_degrees:.3g} degrees{spread}")]
    if rip.orientation == "frames":
        return [Change("rip orientation", math.inf, 1.0,
                       f"{where}: the tool's orientation is in {a.rips[rip.a].orientation_frame or 'the world'}'s "
                       f"axes in A, {b.rips[rip.b].orientation_frame or 'the world'}'s in B")]
    if rip.orientation in ("appeared", "disappeared"):
        spreads = (a.rips[rip.a].orientation_spread, b.rips[rip.b].orientation_spread)
        shown = "/".join("none" if x is None else f"{x:.3g}" for x in spreads)
        return [Change("rip orientation", math.inf, 1.0,
                       f"{where}: the demonstrations agree on the tool's orientation in "
                       f"{'B only' if rip.orientation == 'appeared' else 'A only'} (spread A/B {shown} degrees)")]
    return []


def _segment_orientation_changes(seg: SegmentChange, tol: Tolerances) -> list[Change]:
    """A paired segment's orientation mixtures: their Cauchy-Schwarz divergence against the divergence
    tolerance (the GMR paths' angle is reported, not judged: it does not separate refits of the same
    behaviour from wrong variants, docs/design.md "Model diff: the tool's orientation"); a mixture one model
    has, or mixtures in different axes, a structural change."""
    where = f"segment {seg.a} ({seg.anchors})"
    if seg.oriented[0] != seg.oriented[1]:
        return [Change("segment orientation", math.inf, 1.0,
                       f"{where} models the tool's orientation in {'A' if seg.oriented[0] else 'B'} only")]
    change = seg.orientation
    if change is None:
        return []
    if change.path_degrees is None:
        return [Change("segment orientation", math.inf, 1.0, f"{where}: the orientation mixtures are in other axes")]
    assert change.cauchy_schwarz is not None
    return [Change("segment orientation", change.cauchy_schwarz, tol.divergence,
                   f"{where}: the tool's orientation mixtures' Cauchy-Schwarz divergence {change.cauchy_schwarz:.3g} "
                   f"nats ({change.how}; GMR paths up to {change.path_degrees:.3g} degrees apart)")]


def cross_recognition_loss(scenes: Sequence[SceneComparison], judge: str, path: str) -> float:
    """nats/sample: the median over scenes of how much lower model ``judge`` ("a" or "b") scores the other
    model's path than its own (0 when it scores it as well or better)."""
    losses = [s.scores[f"{judge}_by_{judge}"] - s.scores[f"{path}_by_{judge}"] for s in scenes]
    value = float(np.median(losses))
    return max(value, 0.0) if math.isfinite(value) else math.inf


def _rip_list(model: BehaviourModel, indices: tuple[int, ...]) -> str:
    """'RIP 3 (ink_cup)' or 'RIPs 1, 2, 3 (ink_cup, ink_cup, ink_cup)'."""
    numbers = ", ".join(str(i) for i in indices)
    labels = ", ".join(model.rips[i].label for i in indices)
    return f"RIP{'s' * (len(indices) > 1)} {numbers} ({labels})"
