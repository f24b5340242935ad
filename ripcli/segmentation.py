"""Segmentation and normalisation of demonstrations at the RIPs (section 2.1.3).

Core module. Each demonstration is cut at the kept RIPs' sample indices; every piece
("subtrajectory") is shifted so that its start is the origin, rotated so that its end lies on the
x-axis, and its x-coordinate scaled so that the end sits at 1. Only x is scaled, as in the paper:
lateral coordinates stay in metres, so an arc over a cup's lip keeps its height in a new scene.

Degenerate pieces follow one rule (:func:`piece_normalisation`, stated in docs/design.md), used by
characterise here and by recognition on a log's pieces:
- a piece whose start and end are closer than MIN_SEGMENT_LENGTH -- a dwell, a dip and back -- has no
  direction to rotate onto and no length to scale by; it is shifted only ("translate"). A segment is
  FULL only when every demonstration's piece is long enough (:func:`segment_kind`);
- the last segment (no end RIP) and a first segment that does not start at a RIP have one anchor; they
  are shifted to that anchor only, in the world's orientation ("translate");
- such a boundary segment is modelled only when every demonstration moves in it (:func:`segment_bounds`):
  more than MIN_PIECE_STEPS sample steps and away from its anchor by at least MIN_SEGMENT_LENGTH.
  Otherwise the behaviour starts (ends) at its RIP: a dwell before the first RIP is no movement to
  reproduce.

The roll of a FULL segment's frame (3-D) is referred to one world direction per segment,
``Segment.reference`` (:func:`ripcli.frames.roll_reference` of all its pieces' chords), so that the
demonstrations' lateral frames agree with each other and with reproduction's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ripcli.demonstration import Demonstration, FloatArray, frozen_array
from ripcli.frames import roll_reference, rotation_onto_x
from ripcli.object_frames import in_object_frame, segment_object_frame

FULL = "full"            # shift, rotate the end onto +x, scale x by 1/length
TRANSLATE = "translate"  # shift only

MIN_SEGMENT_LENGTH = 0.005  # m: below this the start->end direction is noise, so do not rotate/scale
MIN_PIECE_STEPS = 2         # a boundary piece of this many sample steps or fewer is no movement


@dataclass(frozen=True, eq=False)
class Normalisation:
    r"""The map of section 2.1.3: p_n = D R (p - origin), D = diag(1/length, 1[, 1]).

    origin : ndarray of shape (d,)     m, the anchor that becomes the origin
    rotation : ndarray of shape (d, d) rows are the new axes in world coordinates (identity for translate)
    length : float                     m, start-to-end distance (1.0 for translate)
    kind : str                         FULL or TRANSLATE
    """

    origin: FloatArray
    rotation: FloatArray
    length: float
    kind: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", frozen_array(self.origin, ndim=1, name="origin"))
        object.__setattr__(self, "rotation", frozen_array(self.rotation, ndim=2, name="rotation"))
        if self.kind not in (FULL, TRANSLATE):
            raise ValueError(f"normalisation kind must be {FULL!r} or {TRANSLATE!r}, got {self.kind!r}.")
        if not self.length > 0:
            raise ValueError(f"normalisation length must be positive, got {self.length}.")

    @property
    def _scale(self) -> FloatArray:
        scale = np.ones(len(self.origin))
        scale[0] = 1.0 / self.length
        return scale

    def apply(self, points: FloatArray) -> FloatArray:
        """World points (n, d) -> normalised points (n, d)."""
        return ((np.asarray(points, dtype=np.float64) - self.origin) @ self.rotation.T) * self._scale

    def invert(self, points: FloatArray) -> FloatArray:
        """Normalised points (n, d) -> world points (n, d); the inverse of ``apply``."""
        return (np.asarray(points, dtype=np.float64) / self._scale) @ self.rotation + self.origin


def normalisation_between(start: FloatArray | None, end: FloatArray | None,
                          *, min_length: float = MIN_SEGMENT_LENGTH,
                          reference: FloatArray | None = None) -> Normalisation:
    """The normalisation of a piece from ``start`` to ``end`` (either may be None: one anchor only).

    Both anchors and |end - start| >= min_length: FULL (the paper's scheme), its roll referred to
    ``reference`` (ripcli.frames; None: world up). Otherwise TRANSLATE to the start (or, without a
    start, to the end).
    """
    if start is None and end is None:
        raise ValueError("a segment needs at least one anchor (a RIP at its start or end).")
    anchor = np.asarray(start if start is not None else end, dtype=np.float64)
    identity = np.eye(len(anchor))
    if start is None or end is None:
        return Normalisation(anchor, identity, 1.0, TRANSLATE)
    direction = np.asarray(end, dtype=np.float64) - anchor
    length = float(np.linalg.norm(direction))
    if length < min_length:
        return Normalisation(anchor, identity, 1.0, TRANSLATE)
    return Normalisation(anchor, rotation_onto_x(direction, reference), length, FULL)


def piece_normalisation(kind: str, start: FloatArray | None, end: FloatArray | None,
                        reference: FloatArray | None = None) -> Normalisation:
    """The one rule for a piece of a segment of ``kind`` (characterise's pieces and recognition's alike).

    TRANSLATE: shifted to its start, or to its end when it has no start. FULL: shifted, rotated and
    scaled (section 2.1.3) -- unless its anchors are closer than MIN_SEGMENT_LENGTH, where the
    direction is noise and it is shifted to its start instead (a log's piece can be that short even
    though every training piece was longer; it then scores off the segment's mixture).
    """
    if kind == TRANSLATE or start is None or end is None:
        return normalisation_between(start if start is not None else end, None)
    return normalisation_between(start, end, min_length=MIN_SEGMENT_LENGTH, reference=reference)


@dataclass(frozen=True, eq=False)
class Subtrajectory:
    """One demonstration's piece of one segment, normalised.

    times : ndarray of shape (n,)        s from the piece's first sample
    positions : ndarray of shape (n, d)  normalised coordinates (x dimensionless for FULL, else m)
    normalisation : the map that produced ``positions`` from the world samples
    """

    times: FloatArray
    positions: FloatArray
    normalisation: Normalisation

    @property
    def duration(self) -> float:
        return float(self.times[-1])


@dataclass(frozen=True, eq=False)
class Segment:
    """The corresponding pieces of every demonstration between two consecutive anchors.

    start_rip, end_rip : index into the kept RIPs, or None for the trace's start / end
    kind : FULL or TRANSLATE, the same for every piece (TRANSLATE if any piece is degenerate)
    pieces : one Subtrajectory per demonstration
    reference : (3,) world direction the FULL frames' roll refers to (ripcli.frames), None otherwise
    """

    start_rip: int | None
    end_rip: int | None
    kind: str
    pieces: tuple[Subtrajectory, ...]
    reference: FloatArray | None = None

    @property
    def durations(self) -> FloatArray:
        return np.array([piece.duration for piece in self.pieces])


def segment_bounds(demos: Sequence[Demonstration], rip_indices: FloatArray) -> list[tuple[int | None, int | None]]:
    """The (start RIP, end RIP) of every segment worth modelling, in order.

    rip_indices : (n_rips, N) sample index of each kept RIP in each demonstration, increasing down
    the columns. Every segment between two RIPs is kept. A boundary segment (trace start -> first
    RIP, last RIP -> trace end) is kept only when every demonstration moves in it: more than
    MIN_PIECE_STEPS sample steps and at least MIN_SEGMENT_LENGTH away from the RIP at some sample.
    Otherwise the behaviour starts (ends) at the RIP (module docstring).
    """
    rip_indices = np.asarray(rip_indices, dtype=np.int64).reshape(-1, len(demos))
    n_rips = len(rip_indices)
    kept: list[tuple[int | None, int | None]] = []
    if n_rips and all(_moves(demo, 0, int(rip_indices[0, k]), int(rip_indices[0, k]))
                      for k, demo in enumerate(demos)):
        kept.append((None, 0))
    kept += [(r, r + 1) for r in range(n_rips - 1)]
    if n_rips and all(_moves(demo, int(rip_indices[-1, k]), demo.n_samples - 1, int(rip_indices[-1, k]))
                      for k, demo in enumerate(demos)):
        kept.append((n_rips - 1, None))
    if not n_rips:
        kept.append((None, None))
    return kept


def _moves(demo: Demonstration, first: int, last: int, anchor: int) -> bool:
    """The piece [first, last] has more than MIN_PIECE_STEPS steps and leaves the anchor sample."""
    if last - first <= MIN_PIECE_STEPS:
        return False
    reach = np.linalg.norm(demo.positions[first:last + 1] - demo.positions[anchor], axis=1).max()
    return bool(reach >= MIN_SEGMENT_LENGTH)


def segment_demonstrations(demos: Sequence[Demonstration], rip_indices: FloatArray, *,
                           frames: Sequence[str | None] | None = None) -> tuple[Segment, ...]:
    """Cut every demonstration at the RIPs and normalise each piece (section 2.1.3).

    rip_indices : (n_rips, N) sample index of each kept RIP in each demonstration.
    frames : per kept RIP, the fiducial whose own frame its offset is in, or None (world). A segment
             whose two ends are in one object's frame is normalised in that frame, at the object's
             orientation at the piece's start (``piece_in_object_frame``).
    """
    rip_indices = np.asarray(rip_indices, dtype=np.int64).reshape(-1, len(demos))
    segments = []
    for start_rip, end_rip in segment_bounds(demos, rip_indices):
        spans = []
        for k, demo in enumerate(demos):
            first = 0 if start_rip is None else int(rip_indices[start_rip, k])
            stop = demo.n_samples - 1 if end_rip is None else int(rip_indices[end_rip, k])
            spans.append((first, stop))
        kind = segment_kind(demos, spans, start_rip, end_rip)
        frame = segment_object_frame(frames, start_rip, end_rip) if frames is not None else None
        rotations = [None if frame is None else demo.fiducials[frame].rotation_at(demo.times[first:first + 1])[0]
                     for demo, (first, _) in zip(demos, spans, strict=True)]
        reference = None
        if kind == FULL and demos[0].n_dims == 3:  # in an object's frame, the chords as the object sees them
            chords = [demo.positions[stop] - demo.positions[first]
                      for demo, (first, stop) in zip(demos, spans, strict=True)]
            reference = roll_reference([c if r is None else r.T @ c for c, r in zip(chords, rotations, strict=True)])
        pieces = []
        for demo, (first, stop), rotation in zip(demos, spans, rotations, strict=True):
            start = demo.positions[first] if start_rip is not None else None
            end = demo.positions[stop] if end_rip is not None else None
            if rotation is not None:
                norm = piece_in_object_frame(kind, start, end, rotation, reference)
            else:
                norm = piece_normalisation(kind, start, end, reference)
            pieces.append(Subtrajectory(
                times=demo.times[first:stop + 1] - demo.times[first],
                positions=norm.apply(demo.positions[first:stop + 1]),
                normalisation=norm,
            ))
        segments.append(Segment(start_rip, end_rip, kind, tuple(pieces), reference))
    return tuple(segments)


def piece_in_object_frame(kind: str, start: FloatArray, end: FloatArray, rotation: FloatArray,
                          reference: FloatArray | None = None) -> Normalisation:
    """``piece_normalisation`` in an object's frame (rotation R: object -> world): the rule applied to
    R^T start and R^T end, composed with R^T (ripcli.object_frames.in_object_frame); ``reference`` is
    then in the object's axes. The lateral shape turns with the object."""
    return in_object_frame(lambda s, e: piece_normalisation(kind, s, e, reference), start, end, rotation)


def segment_kind(demos: Sequence[Demonstration], spans: list[tuple[int, int]], start_rip: int | None,
                 end_rip: int | None) -> str:
    """FULL when the segment has both RIPs and every piece's anchors are MIN_SEGMENT_LENGTH apart."""
    if start_rip is None or end_rip is None:
        return TRANSLATE
    lengths = [np.linalg.norm(demo.positions[stop] - demo.positions[first])
               for demo, (first, stop) in zip(demos, spans, strict=True)]
    return FULL if min(lengths) >= MIN_SEGMENT_LENGTH else TRANSLATE


def resample_piece(piece: Subtrajectory, n_points: int) -> FloatArray:
    """The piece as (n_points, 1 + d) rows of (t, normalised position), uniform in time.

    Every demonstration then weighs the same in the segment's mixture whatever its sample rate.
    """
    if len(piece.times) < 2:
        return np.hstack([piece.times[:, None], piece.positions])
    grid = np.linspace(0.0, piece.duration, n_points)
    columns = [np.interp(grid, piece.times, piece.positions[:, i]) for i in range(piece.positions.shape[1])]
    return np.column_stack([grid, *columns])


def segment_samples(segment: Segment, n_points: int) -> FloatArray:
    """The data a segment's mixture is fitted to: every piece resampled, stacked, shape (S, 1 + d)."""
    return np.vstack([resample_piece(piece, n_points) for piece in segment.pieces])
