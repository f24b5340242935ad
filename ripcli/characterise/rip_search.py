r"""Relational interest points of demonstrations (section 2.1.1): the templates (eq. 1-3), the threshold,
and ``extract_rips``, every candidate RIP before culling.

Core module of ripcli.characterise (numpy and scipy only). Each template (a displacement from a
fiducial, eq. 2-3, in the world's axes or an oriented fiducial's own; a pair of fiducials, eq. 1) turns
every demonstration into a feature track; the exact tuple search of eq. 4-5
(ripcli.characterise._tuple_search, whose rule is documented there and whose public names this module
re-exports: ``search_rips``, ``search_brute_force``, ``RipTuple``) finds the representative tuples,
which become RelationalInterestPoint values. The threshold tau is a fraction of the workspace
diagonal, squared (``rip_threshold``).
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ripcli.characterise._tuple_search import (
    DEFAULT_WINDOW,
    MARGIN_FACTOR,
    MAX_BRUTE_FORCE_TUPLES,
    SADDLE_FLOOR,
    SADDLE_RATIO,
    SAME_PLACE_SPREADS,
    STAY_RADIUS_FACTOR,
    TIME_SCALE_FACTOR,
    RipTuple,
    frozen_ints,
    same_moment_windows,
    search_brute_force,
    search_rips,
    sq_dist,
    tuple_stats,
)
from ripcli.core.arrays import FloatArray, IntArray, frozen_array
from ripcli.core.demonstration import Demonstration, median_speed, speeds_at
from ripcli.core.frames import OBJECT, WORLD, rotation_onto_x, same_rotation, to_object_frame
from ripcli.core.rips import (
    DISPLACEMENT,
    KINDS,
    PAIR,
    check_pair_reference,
    check_rip_kind,
    locate_rip,
    pair_reference,
    rip_label,
)
from ripcli.errors import DataError

__all__ = [
    "DEFAULT_THRESHOLD_FRACTION", "DEFAULT_WINDOW", "MARGIN_FACTOR", "MAX_BRUTE_FORCE_TUPLES", "MAX_SEARCH_SAMPLES",
    "OBJECT_FRAME_TIE", "SADDLE_FLOOR", "SADDLE_RATIO", "SAME_PLACE_SPREADS", "STAY_RADIUS_FACTOR",
    "TIME_SCALE_FACTOR", "RelationalInterestPoint", "RipTuple", "extract_rips", "pair_length", "rip_threshold",
    "same_moment_windows", "search_brute_force", "search_rips", "template_features", "turning_fiducials",
    "workspace_size",
]

# Culling prefers the lower spread; an object-frame candidate must beat the world-frame one by more
# than rounding (a fiducial that turned identically in every demonstration ties exactly in exact
# arithmetic), so ties go to the world frame, the paper's eq. 2.
OBJECT_FRAME_TIE = 1e-9

# Spread tolerance sqrt(tau) as a fraction of the workspace diagonal. 0.6 % of a 0.4-0.5 m drawing
# workspace is 2.4-3 mm: above the ~1 mm repeatability of a precise milestone (a line's end, the bottom
# of a dip), below the several-mm disagreement of loosely repeated motion (the middle of a bowed line).
DEFAULT_THRESHOLD_FRACTION = 0.006
MAX_SEARCH_SAMPLES = 2000      # extract_rips searches a decimated copy of at most this many samples
FEATURE_BLOCK = 16_384         # samples per block of template_features (the working memory's bound)


# --- templates (eq. 1-3) and the RIP value ---------------------------------------------------------

@dataclass(frozen=True, eq=False)
class RelationalInterestPoint:
    """A RIP found in the demonstrations (section 2.1.1), before or after culling (2.1.2).

    kind : DISPLACEMENT (eq. 2) or PAIR (eq. 1)
    fiducials : (j,) or (ref1, ref2)
    sample_indices : ndarray of shape (N,)      int, T_k in each demonstration (original samples)
    times : ndarray of shape (N,)               s, the time of sample T_k
    normalised_times : ndarray of shape (N,)    times / duration_k (section 2.1.2)
    offset : ndarray of shape (d,)              m, mean position in the template's frame: x_a of eq. 2,
                                                or (Lbar (1 + K), lateral...) in the pair's frame
    K : float or None                           eq. 1's extrapolation factor (PAIR only)
    spread : float                              m, sqrt of eq. 5's variance
    normalised_spans : ndarray of shape (N, 2)  first and last normalised time, per demonstration, of
                                                the piece of tuples this RIP represents
    frame : WORLD or OBJECT                     the axes of ``offset``: the world's (eq. 2), or, for a
                                                displacement from an oriented fiducial, its own
    reference : ndarray of shape (3,) or None   a 3-D pair's roll reference (:func:`pair_reference`);
                                                None: world up (model formats <= 1.3)
    positions : ndarray of shape (N, d) or None  m, the manipulator at T_k in each demonstration (world
                                                axes); None: unknown (culling then compares times only)
    relative_speeds : ndarray (N,) or None      the manipulator's speed at T_k over the demonstration's
                                                median speed (:func:`speeds_at`, :func:`median_speed`);
                                                None: unknown
    orientation_spread : float or None          degrees: found by the tool's orientation relative to
                                                fiducial j (ripcli.characterise.orientation.
                                                extract_orientation_rips), the RMS angle of the tuple
                                                there; ``spread`` is then its (loose) position spread.
                                                None: found by position (eq. 1-3)
    """

    kind: str
    fiducials: tuple[str, ...]
    sample_indices: IntArray
    times: FloatArray
    normalised_times: FloatArray
    offset: FloatArray
    K: float | None
    spread: float
    normalised_spans: FloatArray | None = None
    frame: str = WORLD
    reference: FloatArray | None = None
    positions: FloatArray | None = None
    relative_speeds: FloatArray | None = None
    orientation_spread: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "fiducials", tuple(self.fiducials))
        check_rip_kind(self.kind, self.fiducials, self.K, self.frame)
        indices = frozen_ints(self.sample_indices, (-1,))
        normalised = frozen_array(self.normalised_times, ndim=1, name="normalised_times")
        spans = np.column_stack([normalised, normalised]) if self.normalised_spans is None \
            else self.normalised_spans
        object.__setattr__(self, "sample_indices", indices)
        object.__setattr__(self, "times", frozen_array(self.times, ndim=1, name="times"))
        object.__setattr__(self, "normalised_times", normalised)
        object.__setattr__(self, "offset", frozen_array(self.offset, ndim=1, name="offset"))
        object.__setattr__(self, "normalised_spans", frozen_array(spans, ndim=2, name="normalised_spans"))
        object.__setattr__(self, "K", None if self.K is None else float(self.K))
        object.__setattr__(self, "spread", float(self.spread))
        object.__setattr__(self, "reference", check_pair_reference(self.kind, self.offset, self.reference))
        if self.positions is not None:
            object.__setattr__(self, "positions", frozen_array(self.positions, ndim=2, name="positions"))
        if self.relative_speeds is not None:
            object.__setattr__(self, "relative_speeds", frozen_array(self.relative_speeds, ndim=1,
                                                                     name="relative_speeds"))
        n = len(indices)
        if len(self.times) != n or len(normalised) != n or self.normalised_spans.shape != (n, 2) or any(
                value is not None and len(value) != n for value in (self.positions, self.relative_speeds)):
            raise ValueError(f"a RIP needs one time, normalised time and span (and position and speed, if "
                             f"given) per demonstration ({n}).")

    @property
    def n_demos(self) -> int:
        return len(self.sample_indices)

    @property
    def mean_relative_speed(self) -> float | None:
        """How fast the RIP is passed: ``relative_speeds`` averaged over the demonstrations (None: unknown)."""
        return None if self.relative_speeds is None else float(np.mean(self.relative_speeds))

    @property
    def time_variance(self) -> float:
        """The culling metric of section 2.1.2: empirical variance of T_k / duration_k."""
        return float(np.var(self.normalised_times))

    @property
    def label(self) -> str:
        """``ink_cup``, ``paper [object frame]`` or ``paper<-start (K=0.25)``; an orientation-found RIP
        ``canvas [tool orientation]``."""
        if self.orientation_spread is not None:
            return f"{self.fiducials[0]} [tool orientation]"
        return rip_label(self.kind, self.fiducials, self.K, self.frame)

    def locate(self, fiducials: Mapping[str, FloatArray],
               orientations: Mapping[str, FloatArray] | None = None) -> FloatArray:
        """The most likely position of this RIP in a scene (section 2.2.1), shape (d,)."""
        return locate_rip(self.kind, self.fiducials, self.offset, self.K, fiducials, frame=self.frame,
                          orientations=orientations, reference=self.reference)



def workspace_size(demos: Sequence[Demonstration]) -> float:
    """m: the diagonal of the axis-aligned bounding box of every manipulator sample of every demo."""
    highest = np.max([demo.positions.max(axis=0) for demo in demos], axis=0)
    lowest = np.min([demo.positions.min(axis=0) for demo in demos], axis=0)
    return float(np.linalg.norm(highest - lowest))


def rip_threshold(demos: Sequence[Demonstration], fraction: float = DEFAULT_THRESHOLD_FRACTION) -> float:
    """tau of eq. 5, m^2: (fraction * workspace_size)^2, "scaled according to the workspace size"."""
    if not (np.isfinite(fraction) and fraction > 0):
        raise DataError(f"rip_threshold - must be a positive fraction of the workspace - got {fraction!r} "
                        "(try 0.006).")
    size = workspace_size(demos)
    if size <= 0:
        raise DataError("rip_threshold - the demonstrations must move - every sample is at one point.")
    return (fraction * size) ** 2


def pair_length(demos: Sequence[Demonstration], ref1: str, ref2: str) -> float:
    """m: Lbar, the mean over demonstrations of the mean over samples of |x_ref1(t) - x_ref2(t)|."""
    return float(np.mean([pair_distances(demo, ref1, ref2).mean() for demo in demos]))


def pair_distances(demo: Demonstration, ref1: str, ref2: str) -> FloatArray:
    """m: |x_ref1(t) - x_ref2(t)| at every sample, shape (n,), computed FEATURE_BLOCK samples at a time."""
    out = np.empty(demo.n_samples, dtype=np.float64)
    for start in range(0, demo.n_samples, FEATURE_BLOCK):
        times = demo.times[start:start + FEATURE_BLOCK]
        out[start:start + FEATURE_BLOCK] = np.linalg.norm(demo.fiducial_at(ref1, times) - demo.fiducial_at(ref2, times),
                                                          axis=1)
    return out


def template_features(demo: Demonstration, kind: str, fiducials: Sequence[str], *,
                      length: float | None = None, frame: str = WORLD,
                      reference: FloatArray | None = None, samples: slice | IntArray | None = None) -> FloatArray:
    """The demonstration's samples in a template's frame, shape (n, d), m.

    DISPLACEMENT (j,): x_rel,j(t) = x_m(t) - x_fid,j(t), eq. 3; with ``frame`` OBJECT, in fiducial
    j's own axes, R_j(t)^T x_rel,j(t).
    PAIR (ref1, ref2): origin x_ref2(t), x-axis along d(t) = x_ref1(t) - x_ref2(t) with
    ripcli.core.frames.rotation_onto_x's roll about ``reference`` (None: world up; see :func:`pair_reference`),
    x scaled by length / |d(t)| so ref1 sits at x = length (default: |d(t)| itself, no scaling). A
    point of eq. 1 then has x = length (1 + K), lateral 0.
    ``samples``: only these samples (a slice or indices; default every one), e.g. the decimated copy
    the search reads. Each row depends on its own sample alone, so the rows are computed
    FEATURE_BLOCK at a time: the working memory beyond the result is one block's, whatever the length.
    """
    if kind not in (DISPLACEMENT, PAIR):
        raise ValueError(f"template kind must be {DISPLACEMENT!r} or {PAIR!r}, got {kind!r}.")
    selected = slice(None) if samples is None else samples
    times, positions = demo.times[selected], demo.positions[selected]
    out = np.empty(positions.shape, dtype=np.float64)
    for start in range(0, len(times), FEATURE_BLOCK):
        block = slice(start, start + FEATURE_BLOCK)
        out[block] = _features_at(demo, kind, fiducials, times[block], positions[block], length, frame, reference)
    return out


def _features_at(demo: Demonstration, kind: str, fiducials: Sequence[str], times: FloatArray,
                 positions: FloatArray, length: float | None, frame: str,
                 reference: FloatArray | None) -> FloatArray:
    """:func:`template_features` of the manipulator at ``positions`` (m, d) at ``times`` (m,)."""
    if kind == DISPLACEMENT:
        (name,) = fiducials
        track = demo.fiducials[name]
        if frame == OBJECT:
            return to_object_frame(positions, track.at(times), track.rotation_at(times))
        return positions - track.at(times)
    ref1, ref2 = fiducials
    origin = demo.fiducial_at(ref2, times)
    direction = demo.fiducial_at(ref1, times) - origin
    # fiducial tracks are piecewise constant: one rotation per run of equal directions
    starts = np.flatnonzero(np.concatenate([[True], np.any(direction[1:] != direction[:-1], axis=1)]))
    runs = np.diff(np.append(starts, len(direction)))
    rotations = np.repeat(np.stack([rotation_onto_x(direction[i], reference) for i in starts]), runs, axis=0)
    out = np.einsum("nij,nj->ni", rotations, positions - origin)
    norms = np.linalg.norm(direction, axis=1)
    out[:, 0] *= (norms if length is None else length) / norms
    return out


def _templates(names: Sequence[str], kinds: Sequence[str],
               turning: Sequence[str] = ()) -> list[tuple[str, tuple[str, ...], str]]:
    """(kind, fiducials, frame): displacement per fiducial in the world frame, then in the object
    frame of each ``turning`` fiducial, then one pair per unordered pair of names (ref1 < ref2 by
    name): the reversed pair's frame is the same for every demonstration up to one fixed isometry,
    so it would give the same tuples."""
    out: list[tuple[str, tuple[str, ...], str]] = []
    if DISPLACEMENT in kinds:
        out += [(DISPLACEMENT, (name,), WORLD) for name in names]
        out += [(DISPLACEMENT, (name,), OBJECT) for name in names if name in turning]
    if PAIR in kinds:
        out += [(PAIR, pair, WORLD) for pair in itertools.combinations(names, 2)]
    return out


def turning_fiducials(demos: Sequence[Demonstration]) -> list[str]:
    """Fiducials oriented in every demonstration whose orientation is not one rotation throughout.

    Only these get an object-frame template: when every demonstration holds fiducial j at one
    rotation R, R^T x_rel,j is x_rel,j up to that fixed rotation -- the same tuples, the same spread
    -- so the world-frame template already says all the demonstrations can.
    """
    out = []
    for name in sorted(demos[0].fiducials):
        tracks = [demo.fiducials[name] for demo in demos]
        if all(track.oriented for track in tracks):
            stacked = np.vstack([track.orientations for track in tracks])
            if not same_rotation(stacked):
                out.append(name)
    return out


def _decimate(x: FloatArray, max_samples: int) -> int:
    """Stride that keeps at most max_samples samples of x."""
    return max(1, math.ceil(len(x) / max_samples))


def _refine_to_full_rate(features_at: Callable[[int, slice], FloatArray], lengths: Sequence[int],
                         strides: Sequence[int], rip: RipTuple) -> IntArray:
    """Original samples near a decimated tuple: within +-(stride - 1), the one nearest to its mean.

    ``features_at(k, samples)``: demonstration k's template features at those samples (only the
    window around each tuple member is computed, never a whole full-rate track)."""
    out = np.empty(len(lengths), dtype=np.int64)
    for k, (n, s) in enumerate(zip(lengths, strides, strict=True)):
        centre = int(rip.sample_indices[k]) * s
        lo, hi = max(0, centre - s + 1), min(n, centre + s)
        out[k] = lo + int(np.argmin(sq_dist(features_at(k, slice(lo, hi)), rip.mean)))
    return out


def extract_rips(demos: Sequence[Demonstration], *, threshold_fraction: float = DEFAULT_THRESHOLD_FRACTION,
                 kinds: Sequence[str] = KINDS, window: float = DEFAULT_WINDOW,
                 max_samples: int = MAX_SEARCH_SAMPLES) -> list[RelationalInterestPoint]:
    """Every candidate RIP of every template (section 2.1.1), before culling.

    Templates: a displacement (eq. 2-3) per fiducial (the start fiducial included) and a pair (eq. 1)
    per unordered pair of fiducials, skipped when the two come closer than sqrt(tau) (no direction at
    that tolerance). Each template is searched by ``search_rips`` on a copy decimated to at most
    ``max_samples`` samples per demonstration (every s-th sample); the tuple found is mapped back and
    refined on the original samples (``_refine_to_full_rate``), which only lowers its variance.
    Order: template by template, each template's RIPs in time order.
    """
    if len(demos) < 2:
        raise DataError(f"RIP extraction - needs >= 2 demonstrations - got {len(demos)} - record more.")
    unknown = sorted(set(kinds) - set(KINDS))
    if unknown:
        raise DataError(f"RIP templates - must be {' or '.join(KINDS)} - got {', '.join(unknown)}.")
    names = sorted(demos[0].fiducials)
    for i, demo in enumerate(demos):
        if sorted(demo.fiducials) != names:
            raise DataError(f"demonstration {i} - must have fiducials {', '.join(names)} - "
                            f"has {', '.join(sorted(demo.fiducials))}.")
    threshold = rip_threshold(demos, threshold_fraction)
    strides = [_decimate(demo.positions, max_samples) for demo in demos]
    typical_speeds = [median_speed(demo) for demo in demos]  # what stops are measured against (culling)
    rips: list[RelationalInterestPoint] = []
    for kind, fiducials, frame in _templates(names, kinds, turning_fiducials(demos)):
        length = reference = None
        if kind == PAIR:
            separation = min(pair_distances(d, *fiducials).min() for d in demos)
            if separation < math.sqrt(threshold):
                continue
            length = pair_length(demos, *fiducials)
            reference = pair_reference(demos, *fiducials)
        features_at = functools.partial(_demo_features, demos, kind, fiducials, length, frame, reference)
        decimated = [features_at(k, slice(None, None, s)) for k, s in enumerate(strides)]
        for found in search_rips(decimated, threshold, window=window):
            rips.append(_make_rip(demos, features_at, strides, found, kind, fiducials, length, frame, reference,
                                  typical_speeds))
    return rips


def _demo_features(demos: Sequence[Demonstration], kind: str, fiducials: tuple[str, ...], length: float | None,
                   frame: str, reference: FloatArray | None, k: int, samples: slice) -> FloatArray:
    """Demonstration k's :func:`template_features` at ``samples``."""
    return template_features(demos[k], kind, fiducials, length=length, frame=frame, reference=reference,
                             samples=samples)


def _make_rip(demos: Sequence[Demonstration], features_at: Callable[[int, slice], FloatArray],
              strides: Sequence[int], found: RipTuple, kind: str, fiducials: tuple[str, ...],
              length: float | None, frame: str, reference: FloatArray | None,
              typical_speeds: Sequence[float]) -> RelationalInterestPoint:
    indices = _refine_to_full_rate(features_at, [demo.n_samples for demo in demos], strides, found)
    points = [features_at(k, slice(int(i), int(i) + 1)) for k, i in enumerate(indices)]
    variance, mean = tuple_stats(points, np.zeros((1, len(demos)), dtype=np.int64))
    durations = np.array([demo.duration for demo in demos])
    times = np.array([demo.times[i] for demo, i in zip(demos, indices, strict=True)])
    span = np.minimum(found.span * np.asarray(strides)[:, None],
                      np.array([demo.n_samples - 1 for demo in demos])[:, None])
    span_times = np.array([demo.times[row] for demo, row in zip(demos, span, strict=True)])
    return RelationalInterestPoint(
        kind=kind, fiducials=fiducials, sample_indices=indices, times=times,
        normalised_times=times / durations, offset=mean[0],
        K=None if length is None else float(mean[0, 0] / length - 1.0),
        spread=float(np.sqrt(variance[0])), normalised_spans=span_times / durations[:, None], frame=frame,
        reference=reference, positions=np.array([demo.positions[i] for demo, i in zip(demos, indices, strict=True)]),
        relative_speeds=np.array([speeds_at(demo, [i])[0] / typical if typical > 0 else 0.0
                                  for demo, i, typical in zip(demos, indices, typical_speeds, strict=True)]))

