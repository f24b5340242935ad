"""The tool's orientation in a model (issue 30; docs/design.md, "The tool's orientation"): at each RIP
(section 2.1.1 extended) and along each segment (2.1.4 extended).

Stage module: numpy only. RIP search and culling stay the paper's, over positions; a kept RIP then
carries the tool's orientation at its samples, relative to the frame the demonstrations agree on best
(:func:`rip_orientation`), and each segment a mixture over (t, normalised position, orientation in
the tangent space at the segment's mean rotation) (:func:`segment_orientation`).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ripcli.characterise.config import CharacteriseConfig
from ripcli.characterise.culling import CullResult
from ripcli.characterise.rip_search import (
    DEFAULT_WINDOW,
    MAX_SEARCH_SAMPLES,
    RelationalInterestPoint,
    search_rips,
    template_features,
    tuple_stats,
    turning_fiducials,
)
from ripcli.characterise.routes import detect_routes
from ripcli.characterise.segment_fit import independent_observations
from ripcli.characterise.segmentation import resample_piece
from ripcli.core import rotations
from ripcli.core.alignment import real_time
from ripcli.core.arrays import FloatArray, IntArray
from ripcli.core.demonstration import Demonstration, median_speed, speeds_at
from ripcli.core.frames import OBJECT
from ripcli.core.normalisation import Segment
from ripcli.core.rips import DISPLACEMENT
from ripcli.errors import ConvergenceWarning
from ripcli.gmm import GaussianMixture, affine_mixture, em, free_parameters, mixture_from_responsibilities
from ripcli.model import BehaviourModel, ModelRip, SegmentModel, SegmentOrientation
from ripcli.recognise.scoring import HOLD_SECONDS

LOOSE_DEGREES = 10.0      # a RIP whose orientations spread wider than this carries no mean orientation
FRAME_TIE = 0.1           # a fiducial's frame is chosen over the world's only when 10 % tighter
ORIENTATION_FLOOR = np.radians(1.0)  # rad: step 3's floor on each rotation-vector column (a hand's tremor)


@dataclass(frozen=True, eq=False)
class RipOrientation:
    """The tool's orientation at one RIP over the demonstrations.

    mean : (4,) unit quaternion, relative to ``frame``; spread : degrees (RMS angle from the mean);
    frame : the fiducial whose axes it is in, or None (the world's)
    """

    mean: FloatArray
    spread: float
    frame: str | None

    @property
    def agrees(self) -> bool:
        return self.spread <= LOOSE_DEGREES


def relative_orientations(demo: Demonstration, samples: Sequence[int] | np.ndarray, frame: str | None) -> FloatArray:
    """The tool's orientation at ``samples`` of ``demo`` in fiducial ``frame``'s axes (None: the world's):
    q_j^-1 q_tool, shape (n, 4)."""
    index = np.asarray(samples, dtype=np.int64)
    assert demo.orientations is not None
    tool = demo.orientations[index]
    if frame is None:
        return rotations.unit(tool)
    fiducial = demo.fiducials[frame].orientation_at(demo.times[index])
    return rotations.multiply(rotations.conjugate(rotations.unit(fiducial)), tool)


def rip_orientation(demos: Sequence[Demonstration], samples: Sequence[int] | np.ndarray,
                    fiducials: Sequence[str], *, fiducial_only: bool = False) -> RipOrientation | None:
    """The tool's orientation at one RIP (its sample in each demonstration), or None for position-only
    demonstrations. Relative to the world's axes, or to one of the RIP's fiducials (oriented in every
    demonstration) when the demonstrations agree on it FRAME_TIE better there: the tilt of a pour is the
    cup's, whichever way the cup faces. ``fiducial_only``: the fiducials' frames alone (an orientation-only
    RIP, found in its fiducial's frame)."""
    if not all(demo.oriented for demo in demos):
        return None
    oriented = [name for name in fiducials if all(demo.fiducials[name].oriented for demo in demos)]
    frames: list[str | None] = ([] if fiducial_only else [None]) + oriented
    best: RipOrientation | None = None
    for frame in frames:
        q = np.vstack([relative_orientations(demo, [i], frame) for demo, i in zip(demos, samples, strict=True)])
        mean = rotations.mean_rotation(q)
        spread = rotations.spread_degrees(q, mean)
        if best is None or spread < best.spread * (1.0 - FRAME_TIE):
            best = RipOrientation(mean=mean, spread=spread, frame=frame)
    return best


def oriented_rip(rip: ModelRip, found: RipOrientation | None) -> ModelRip:
    """The model's RIP with its orientation: the spread always, the mean where the demonstrations agree."""
    if found is None:
        return rip
    return replace(rip, orientation_spread=float(found.spread),
                   orientation=found.mean if found.agrees else None,
                   orientation_frame=found.frame if found.agrees else None)


def piece_orientations(demo: Demonstration, first: int, stop: int, rotation: FloatArray,
                       frame: str | None = None) -> FloatArray:
    """The tool's orientations over samples first..stop, shape (n, 4): in fiducial ``frame``'s axes at the
    piece's start (q_j^-1 q_tool), or (None) in a normalisation's (rows of ``rotation`` are the new
    axes in world coordinates: q_n = R q_tool)."""
    assert demo.orientations is not None
    if frame is not None:
        axes = rotations.conjugate(rotations.unit(demo.fiducials[frame].orientation_at(demo.times[[first]])[0]))
    else:
        axes = rotations.from_matrix(rotation)
    return rotations.multiply(axes, demo.orientations[first:stop + 1])


def segment_orientation_frame(model: BehaviourModel, segment: SegmentModel) -> str | None:
    """The fiducial whose axes a segment's orientation is modelled in: that of the RIP orientation at its
    end, else at its start; None (its normalised axes) when neither has one. The tool is held relative
    to what it acts on (a jug faces the cup it is carried to), which the chord frame of a FULL segment
    does not know: on pours to a cup turned -60..60 degrees the carry's orientation half-way was 15
    degrees off in the chord frame and under 3 in the cup's (docs/design.md)."""
    for index in (segment.end_rip, segment.start_rip):
        if index is not None and model.rips[index].oriented and model.rips[index].orientation_frame is not None:
            return model.rips[index].orientation_frame
    return None


MAX_ORIENTATION_COMPONENTS = 8


def time_ordered_fit(samples: FloatArray, floor: FloatArray, n_effective: float, max_em: int,
                     max_components: int = MAX_ORIENTATION_COMPONENTS) -> GaussianMixture:
    """A mixture over (t, r) sized by BIC (``n_effective`` independent observations): for K = 1 ..
    ``max_components``, EM (steps 2-3, ``floor`` per column as step 3's minimum eigenvalue, in units
    where it is 1) from K components that each take an equal share of the rows in time order; the K
    of the lowest BIC kept. Deterministic. The split/merge EM of section 2.1.4 stayed at one component
    (a linear ramp of the tilt over the whole carry, 41 degrees off half-way) on one of three pour sets:
    an orientation that holds still and then turns is an event in time, which components laid out along
    t find and a split along the principal axis does not (docs/design.md, "The tool's orientation")."""
    scale = 1.0 / np.sqrt(floor)
    scaled = samples * scale
    order = np.argsort(samples[:, 0], kind="stable")
    best, best_score = None, np.inf
    for k in range(1, min(max_components, len(samples) // 8) + 1):
        resp = np.zeros((len(samples), k))
        resp[order, np.minimum(np.arange(len(samples)) * k // len(samples), k - 1)] = 1.0
        initial = mixture_from_responsibilities(scaled, resp, min_eigenvalue=1.0)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            result = em(scaled, initial, max_iter=max_em, min_eigenvalue=1.0)
        score = -2.0 * result.log_likelihood * n_effective + free_parameters(result.mixture) * np.log(n_effective)
        if score < best_score - 1e-9:
            best, best_score = result.mixture, score
    assert best is not None
    back = affine_mixture(best, 1.0 / scale, np.zeros(len(scale)))
    covariances = 0.5 * (back.covariances + np.transpose(back.covariances, (0, 2, 1)))  # exactly symmetric
    return GaussianMixture(weights=back.weights, means=back.means, covariances=covariances)


def segment_orientation(segment: Segment, demos: Sequence[Demonstration], spans: Sequence[tuple[int, int]],
                        config: CharacteriseConfig, timing: FloatArray | None = None,
                        frame: str | None = None, labels: IntArray | None = None) -> SegmentOrientation:
    """Section 2.1.4 over (t, r): the tool's orientation in fiducial ``frame``'s axes (None: the segment's
    normalised axes; :func:`segment_orientation_frame`), r = log(base^-1 q) at the segment's mean
    rotation ``base``, resampled at the positions' times (``segment_samples``; an aligned segment's
    (``timing``) at the piece's typical real time for each aligned time), fitted by EM from components
    laid out in time and sized by BIC (:func:`time_ordered_fit`), step 3's floor time_floor^2 on t and
    ORIENTATION_FLOOR^2 on each r column. ``spans``: each demonstration's (first, last) sample;
    ``labels``: each piece's route (the position fit's), one mixture per route then, combined by the
    routes' shares of the pieces."""
    n = config.samples_per_segment
    pieces = [piece_orientations(demo, first, stop, piece.normalisation.rotation, frame)
              for demo, (first, stop), piece in zip(demos, spans, segment.pieces, strict=True)]
    base = rotations.mean_rotation(np.vstack(pieces))
    duration = float(np.mean([demo.times[stop] - demo.times[first]
                              for demo, (first, stop) in zip(demos, spans, strict=True)]))
    rows = []
    for demo, (first, stop), q, piece in zip(demos, spans, pieces, segment.pieces, strict=True):
        times = demo.times[first:stop + 1] - demo.times[first]
        clock = resample_piece(piece, n)[:, 0]  # the positions' time column (aligned time, if aligned)
        grid = clock if timing is None else real_time(timing, duration, clock) * (times[-1] / duration)
        tangents = rotations.log_map(base, q)
        rows.append(np.column_stack([clock, *(np.interp(grid, times, tangents[:, i]) for i in range(3))]))
    floor = np.concatenate([[config.time_floor**2], np.full(3, ORIENTATION_FLOOR**2)])
    groups = np.zeros(len(pieces), dtype=np.int64) if labels is None else np.asarray(labels)
    mixtures, routes = [], []
    for route in range(int(groups.max()) + 1):
        members = np.flatnonzero(groups == route)
        samples = np.vstack([rows[i] for i in members])
        fitted = time_ordered_fit(samples, floor, len(members) * independent_observations(segment, config)
                                  / len(pieces), config.em_iterations)
        mixtures.append((fitted, len(members) / len(pieces)))
        routes += [route] * fitted.n_components
    weights = np.concatenate([mixture.weights * share for mixture, share in mixtures])
    mixture = GaussianMixture(weights=weights / weights.sum(), means=np.vstack([m.means for m, _ in mixtures]),
                              covariances=np.concatenate([m.covariances for m, _ in mixtures]))
    return SegmentOrientation(base=base, mixture=mixture, frame=frame,
                              routes=None if labels is None else tuple(routes))


def segment_spans(demos: Sequence[Demonstration], rip_indices: FloatArray, start_rip: int | None,
                  end_rip: int | None) -> list[tuple[int, int]]:
    """Each demonstration's (first, last) sample of a segment, as segmentation cuts it."""
    return [(0 if start_rip is None else int(rip_indices[start_rip, k]),
             demo.n_samples - 1 if end_rip is None else int(rip_indices[end_rip, k]))
            for k, demo in enumerate(demos)]


def with_orientation(model: BehaviourModel, demos: Sequence[Demonstration], rip_indices: FloatArray,
                     segments: Sequence[Segment], config: CharacteriseConfig,
                     by_orientation: Sequence[bool] = ()) -> BehaviourModel:
    """The model with the tool's orientation at every RIP and along every segment (no random choice);
    the model unchanged when any demonstration is position only. ``by_orientation``: per RIP, found by
    :func:`extract_orientation_rips` (its orientation is then in its fiducial's frame, the one it was
    found in, and the model's RIP says so: ``ModelRip.by_orientation``)."""
    if not demos or not all(demo.oriented for demo in demos):
        return model
    rip_indices = np.asarray(rip_indices, dtype=np.int64).reshape(-1, len(demos))
    found = list(by_orientation) + [False] * (len(model.rips) - len(by_orientation))
    rips = tuple(replace(oriented_rip(rip, rip_orientation(demos, rip_indices[r], rip.fiducials,
                                                           fiducial_only=True)), by_orientation=True)
                 if found[r] else oriented_rip(rip, rip_orientation(demos, rip_indices[r], rip.fiducials))
                 for r, rip in enumerate(model.rips))
    model = replace(model, rips=rips)
    fitted: list[SegmentModel] = []
    for part, segment in zip(model.segments, segments, strict=True):
        spans = segment_spans(demos, rip_indices, part.start_rip, part.end_rip)
        labels = detect_routes(segment, config) if part.n_routes > 1 else None
        fitted.append(replace(part, orientation=segment_orientation(
            segment, demos, spans, config, part.timing,
            segment_orientation_frame(model, part), labels)))
    return replace(model, segments=tuple(fitted))


def candidate_orientations(demos: Sequence[Demonstration],
                           candidates: Sequence[RelationalInterestPoint]) -> tuple[RipOrientation | None, ...]:
    """:func:`rip_orientation` of every RIP candidate (for the report); () for position-only demonstrations."""
    if not all(demo.oriented for demo in demos):
        return ()
    return tuple(rip_orientation(demos, candidate.sample_indices, candidate.fiducials)
                 for candidate in candidates)


TURN_DEGREES = 5.0  # the tool must turn by more than this while resting at a RIP for the RIP to move to the turn


def at_turns(kept: Sequence[RelationalInterestPoint], demos: Sequence[Demonstration],
             radius: float) -> tuple[RelationalInterestPoint, ...]:
    """The kept RIPs, each moved, in each demonstration, to the extreme of the tool's turn while it rests
    there (docs/design.md, "The tool's orientation"): where the manipulator stays within ``radius`` (m,
    culling.same_place_radius) of the RIP's sample, the sample whose orientation is farthest from the
    orientation on arrival, if the tool turns there by more than TURN_DEGREES. The tuple search picks
    any sample of a rest (its positions agree all through it); the demonstrations agree on the pour,
    not on when within the rest they began it. A RIP keeps its place between its neighbours (the order
    culling accepted); one found by the tool's orientation (:func:`extract_orientation_rips`) stays where
    the demonstrations agree on it. Position-only demonstrations: ``kept`` unchanged."""
    if not kept or not all(demo.oriented for demo in demos):
        return tuple(kept)
    indices = np.array([rip.sample_indices for rip in kept])  # (n_rips, N)
    moved = indices.copy()
    for k, demo in enumerate(demos):
        assert demo.orientations is not None
        for r in range(len(kept)):
            low = 0 if r == 0 else int(moved[r - 1, k]) + 1
            high = demo.n_samples - 1 if r == len(kept) - 1 else int(indices[r + 1, k]) - 1
            at = int(indices[r, k])
            near = np.linalg.norm(demo.positions - demo.positions[at], axis=1) <= radius
            first, last = at, at
            while first > low and near[first - 1]:
                first -= 1
            while last < high and near[last + 1]:
                last += 1
            turn = np.degrees(rotations.angles(demo.orientations[first], demo.orientations[first:last + 1]))
            if turn.max() > TURN_DEGREES and kept[r].orientation_spread is None:  # found by orientation: stays
                moved[r, k] = first + int(np.argmax(turn))
    if np.array_equal(moved, indices):
        return tuple(kept)
    out = []
    for rip, samples in zip(kept, moved, strict=True):
        times = np.array([demo.times[i] for demo, i in zip(demos, samples, strict=True)])
        durations = np.array([demo.duration for demo in demos])
        positions = None if rip.positions is None else np.array([demo.positions[i] for demo, i
                                                                 in zip(demos, samples, strict=True)])
        out.append(replace(rip, sample_indices=samples, times=times, normalised_times=times / durations,
                           positions=positions))
    return tuple(out)


def culled_at_turns(culled: CullResult, demos: Sequence[Demonstration], radius: float) -> CullResult:
    """Culling's result with its kept RIPs moved by :func:`at_turns` (their verdicts name the moved RIPs)."""
    moved = at_turns(culled.kept, demos, radius)
    if all(a is b for a, b in zip(moved, culled.kept, strict=True)):
        return culled
    swap = {id(old): new for old, new in zip(culled.kept, moved, strict=True)}
    verdicts = tuple(replace(verdict, rip=swap.get(id(verdict.rip), verdict.rip)) for verdict in culled.verdicts)
    return CullResult(kept=moved, verdicts=verdicts)


# --- orientation-only RIPs (issue 30, goal 2: precise in orientation, loose in position) -----------

ORIENTATION_TOLERANCE = 5.0  # deg: the spread below which the demonstrations agree on the tool's orientation
#                              (the position threshold's ~3x a precise milestone's repeatability, here
#                              the pour's and the brush's 1.5-2 degrees; docs/design.md)
LOOSE_POSITION = 1.0  # x sqrt(tau): a position spread at or below the position templates' tolerance is theirs


def orientation_features(demo: Demonstration, frame: str, samples: slice | IntArray) -> FloatArray:
    """The tool's orientation relative to fiducial ``frame`` as the rotation matrix's 9 entries over
    sqrt(2), shape (n, 9): Euclidean distance between two rows is 2 sin(theta / 2) ~ theta (rad), the
    chordal metric on SO(3), with no double cover to resolve (q and -q give one matrix) and no base
    rotation to distort about, so eq. 4-5's variance over these rows is a mean squared angle."""
    index = np.arange(demo.n_samples)[samples]
    q = relative_orientations(demo, index, frame)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    matrix = np.column_stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                              2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                              2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)])
    return matrix / np.sqrt(2.0)


def extract_orientation_rips(demos: Sequence[Demonstration], threshold: float, *,
                             tolerance: float = ORIENTATION_TOLERANCE, window: float = DEFAULT_WINDOW,
                             max_samples: int = MAX_SEARCH_SAMPLES) -> list[RelationalInterestPoint]:
    """RIP candidates found by the tool's orientation (section 2.1.1's search on another template):
    for each turning oriented fiducial j (``turning_fiducials``: one whose frame a fixed world
    orientation does not already explain), the tuple search of eq. 4-5 (``search_rips``, the same
    runs and pieces) on :func:`orientation_features` relative to j with tau_o = ``tolerance``^2
    (deg -> rad), on a copy decimated to at most ``max_samples`` samples. A tuple found is kept only
    where its position spread in j's frame is above LOOSE_POSITION sqrt(``threshold``) (m^2, the
    position tau): where the positions agree too, the position templates find the moment, and
    culling would keep theirs. Each is a DISPLACEMENT RIP of j in j's frame (offset: the mean
    position there, spread: that loose spread) with ``orientation_spread`` (degrees) set; culling
    (2.1.2) then treats it as one more template. And only where every demonstration holds the tool's
    orientation there (:func:`holds`): a tuple in the middle of turns is a chance alignment (each
    demonstration sweeping through orientations has one free time to meet the others; the pour's
    jug turning to its loose end yaw gave one on one seed of 20). [] for position-only demonstrations."""
    if len(demos) < 2 or not all(demo.oriented for demo in demos):
        return []
    tau = np.radians(tolerance) ** 2
    loose = LOOSE_POSITION * np.sqrt(threshold)
    strides = [max(1, -(-demo.n_samples // max_samples)) for demo in demos]
    typical = [median_speed(demo) for demo in demos]
    durations = np.array([demo.duration for demo in demos])
    out: list[RelationalInterestPoint] = []
    for name in turning_fiducials(demos):
        features = [orientation_features(demo, name, slice(None, None, s))
                    for demo, s in zip(demos, strides, strict=True)]
        for found in search_rips(features, float(tau), window=window):
            indices = np.minimum(found.sample_indices * strides, [demo.n_samples - 1 for demo in demos])
            points = [template_features(demo, DISPLACEMENT, (name,), frame=OBJECT, samples=np.array([i]))
                      for demo, i in zip(demos, indices, strict=True)]
            variance, mean = tuple_stats(points, np.zeros((1, len(demos)), dtype=np.int64))
            spread = float(np.sqrt(variance[0]))
            held = all(holds(demo, int(i), tolerance) for demo, i in zip(demos, indices, strict=True))
            if spread <= loose or not held:
                continue
            times = np.array([demo.times[i] for demo, i in zip(demos, indices, strict=True)])
            span = np.minimum(found.span * np.asarray(strides)[:, None],
                              np.array([demo.n_samples - 1 for demo in demos])[:, None])
            span_times = np.array([demo.times[row] for demo, row in zip(demos, span, strict=True)])
            out.append(RelationalInterestPoint(
                kind=DISPLACEMENT, fiducials=(name,), sample_indices=indices, times=times,
                normalised_times=times / durations, offset=mean[0], K=None, spread=spread,
                normalised_spans=span_times / durations[:, None], frame=OBJECT,
                positions=np.array([demo.positions[i] for demo, i in zip(demos, indices, strict=True)]),
                relative_speeds=np.array([speeds_at(demo, [i])[0] / t if t > 0 else 0.0
                                          for demo, i, t in zip(demos, indices, typical, strict=True)]),
                orientation_spread=float(np.degrees(np.sqrt(found.variance)))))
    return out


def holds(demo: Demonstration, sample: int, tolerance: float = ORIENTATION_TOLERANCE) -> bool:
    """The tool's orientation at ``sample`` is held: within ``tolerance`` degrees of it for HOLD_SECONDS
    (recognition's hold, ripcli.recognise.scoring) over some stretch of samples that includes it."""
    assert demo.orientations is not None
    period = demo.duration / max(1, demo.n_samples - 1)
    width = max(1, int(round(HOLD_SECONDS / period)) if period > 0 else 1)
    first, last = max(0, sample - width), min(demo.n_samples - 1, sample + width)
    angles = np.degrees(rotations.angles(demo.orientations[sample], demo.orientations[first:last + 1]))
    if len(angles) <= width:
        return bool(angles.max() <= tolerance)
    worst = np.lib.stride_tricks.sliding_window_view(angles, width + 1).max(axis=1)  # stretches of HOLD_SECONDS
    return bool(worst.min() <= tolerance)
