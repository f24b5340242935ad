"""The normalisation map of section 2.1.3 and the degenerate-piece rule, shared by all three stages.

Core module: numpy only. Characterise normalises the demonstrations' pieces with it, reproduction maps
the mixtures' paths back into a scene, recognition normalises a log's pieces; all three call
:func:`piece_normalisation`, the one rule (docs/design.md):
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
``Segment.reference`` (:func:`ripcli.core.frames.roll_reference` of all its pieces' chords), so that the
demonstrations' lateral frames agree with each other and with reproduction's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.frames import in_object_frame, rotation_onto_x

FULL = "full"            # shift, rotate the end onto +x, scale x by 1/length
TRANSLATE = "translate"  # shift only

MIN_SEGMENT_LENGTH = 0.005  # m: below this the start->end direction is noise, so do not rotate/scale
# m: a FULL segment's RIPs in a new scene closer than this give no direction to map onto x at all
# (reproduction refuses the scene). Not MIN_SEGMENT_LENGTH: the model already chose FULL from its
# demonstrations, so RIPs 1 mm apart in a new scene still fix a direction and a length to scale by;
# only (numerically) coincident ones cannot.
MIN_FULL_LENGTH = 1e-9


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
    ``reference`` (ripcli.core.frames; None: world up). Otherwise TRANSLATE to the start (or, without a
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
    reference : (3,) world direction the FULL frames' roll refers to (ripcli.core.frames), None otherwise
    """

    start_rip: int | None
    end_rip: int | None
    kind: str
    pieces: tuple[Subtrajectory, ...]
    reference: FloatArray | None = None

    @property
    def durations(self) -> FloatArray:
        return np.array([piece.duration for piece in self.pieces])


def piece_in_object_frame(kind: str, start: FloatArray, end: FloatArray, rotation: FloatArray,
                          reference: FloatArray | None = None) -> Normalisation:
    """``piece_normalisation`` in an object's frame (rotation R: object -> world): the rule applied to
    R^T start and R^T end, composed with R^T (ripcli.core.frames.in_object_frame); ``reference`` is
    then in the object's axes. The lateral shape turns with the object."""
    return in_object_frame(lambda s, e: piece_normalisation(kind, s, e, reference), start, end, rotation)


