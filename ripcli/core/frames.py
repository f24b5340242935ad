r"""Frames: rotations that carry a direction onto the x-axis, with a roll referred to a stated world direction.

Core module: numpy and scipy only. Used by segment normalisation (section 2.1.3) and by the two-fiducial RIP frame
(eq. 1). In 3-D the roll about x is free; it is fixed by a *reference* direction r: the new z-axis
is r's component perpendicular to the direction (so r lies in the new x-z plane with a non-negative
z component). The frame is then continuous in the direction wherever the direction stays away from
+-r, and rotates by about angle / sin(angle to r) when the direction turns by a small angle.

The reference of a segment is chosen once per segment, from all its demonstrations' chords, by
:func:`roll_reference` (world up, or a world horizontal for segments within 15 degrees of vertical),
and stored in the model so that reproduction and recognition build the same frame. In 2-D the
rotation is unique and no reference is used. :func:`rotation_onto_x` is the rule;
:func:`rotations_onto_x` builds many at once (recognition's pieces) with the same bits.


Object frames. The paper's fiducials are points (section 2.1); an oriented
fiducial also carries a rotation R_j (object -> world), a unit quaternion (qx, qy, qz, qw) in the
order ROS and Foxglove use. The displacement template (eq. 2-3) is then also evaluated in the
object's own frame, x_obj = R_j^T (x_m - x_fid,j), and a segment whose two ends are in that frame is
normalised there (section 2.1.3 applied to R_j^T (x - x_start)), so what the demonstrator did
relative to the sheet turns with the sheet.

In a 2-D task the rotation is the quaternion's yaw about z (the plane's normal): R = [[c, -s], [s, c]].
Quaternion arithmetic is scipy.spatial.transform.Rotation's (``scalar_first=False``, the ROS order).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray

WORLD = "world"    # a RIP's offset is in world axes (the paper's eq. 2)
OBJECT = "object"  # a RIP's offset is in its fiducial's own axes: x_rip = x_j + R_j x_a
FRAMES = (WORLD, OBJECT)
IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])  # qx, qy, qz, qw
UNIT_TOLERANCE = 1e-9  # |length - 1| a unit vector (a roll reference) may be off by


def is_unit_vector(vector: Any) -> bool:
    """True when ``vector`` has length 1 within UNIT_TOLERANCE (a NaN length is not)."""
    return abs(float(np.linalg.norm(vector)) - 1.0) <= UNIT_TOLERANCE


def unit_quaternions(values: Any) -> FloatArray:
    """Quaternions (m, 4) in x y z w order, normalised to unit length; ValueError if one is zero or
    non-finite (a direction cannot be read from it). A read-only copy."""
    q = np.array(values, dtype=np.float64, copy=True)
    if q.ndim != 2 or q.shape[1] != 4:
        raise ValueError(f"orientations must be quaternions of 4 numbers (x, y, z, w), got shape {q.shape}.")
    if not np.all(np.isfinite(q)):
        raise ValueError("orientation quaternion has non-finite components.")
    norms = np.linalg.norm(q, axis=1)
    if np.any(norms < 1e-12):
        raise ValueError("orientation quaternion is zero; it has no rotation (use [0, 0, 0, 1] for none).")
    q /= norms[:, None]
    q.setflags(write=False)
    return q


def rotation_matrices(quaternions: FloatArray, n_dims: int) -> FloatArray:
    """R_j (object -> world) for each quaternion, shape (m, d, d); in 2-D the yaw about z."""
    from scipy.spatial.transform import Rotation  # deferred: logs and models of points never need it

    q = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
    matrices = Rotation.from_quat(q).as_matrix()
    if n_dims == 3:
        return matrices
    if n_dims != 2:
        raise ValueError(f"object frames are 2-D or 3-D, got {n_dims}.")
    yaw = np.arctan2(matrices[:, 1, 0], matrices[:, 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.stack([np.stack([c, -s], axis=-1), np.stack([s, c], axis=-1)], axis=-2)


def rotation_matrix(quaternion: FloatArray, n_dims: int) -> FloatArray:
    """R_j of one quaternion (4,), shape (d, d)."""
    return rotation_matrices(np.asarray(quaternion, dtype=np.float64)[None, :], n_dims)[0]


def yaw_quaternion(yaw: float) -> FloatArray:
    """The unit quaternion (x, y, z, w) of a rotation by ``yaw`` rad about +z."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("z", float(yaw)).as_quat()


def to_object_frame(points: FloatArray, origins: FloatArray, rotations: FloatArray) -> FloatArray:
    """R_j(t)^T (x(t) - x_j(t)) row by row: points (n, d), origins (n, d), rotations (n, d, d)."""
    return np.einsum("nji,nj->ni", rotations, np.asarray(points) - np.asarray(origins))


def from_object_frame(offset: FloatArray, origin: FloatArray, rotation: FloatArray) -> FloatArray:
    """x_j + R_j offset: an object-frame offset (d,) placed in the world."""
    return np.asarray(origin, dtype=np.float64) + np.asarray(rotation) @ np.asarray(offset, dtype=np.float64)


def same_rotation(quaternions: FloatArray, tolerance: float = 1e-9) -> bool:
    """True when every quaternion (m, 4) is the same rotation (q and -q are one rotation)."""
    q = np.asarray(quaternions, dtype=np.float64).reshape(-1, 4)
    return bool(np.all(np.abs(np.abs(q @ q[0]) - 1.0) <= tolerance))


def in_object_frame(normalise: Callable[..., Any], start: FloatArray | None, end: FloatArray | None,
                    rotation: FloatArray, **options: Any) -> Any:
    """Section 2.1.3 in an object's frame: ``normalise`` (e.g. segmentation.normalisation_between) of
    the anchors seen from the object, R^T start and R^T end, composed with R^T.

    The result maps a world point p to D Q R^T (p - start) (Q, D the map ``normalise`` builds in the
    object's axes), so its ``apply`` takes world points and its rotation rows are the new axes in
    world coordinates: a Normalisation like any other. Whatever roll convention ``normalise`` keeps
    (the world's vertical, say) it now keeps for the object's axes, so the lateral shape of the
    segment turns with the object.
    """
    r = np.asarray(rotation, dtype=np.float64)
    local = normalise(None if start is None else r.T @ np.asarray(start, dtype=np.float64),
                      None if end is None else r.T @ np.asarray(end, dtype=np.float64), **options)
    return type(local)(origin=r @ local.origin, rotation=local.rotation @ r.T, length=local.length,
                       kind=local.kind)


def segment_object_frame(frames: Sequence[str | None], start_rip: int | None, end_rip: int | None) -> str | None:
    """The object whose frame a segment between two RIPs is normalised in: the fiducial both ends'
    offsets are in (frames[i]: RIP i's object frame or None), else None (section 2.1.3 in the world)."""
    if start_rip is None or end_rip is None:
        return None
    start, end = frames[start_rip], frames[end_rip]
    return start if start is not None and start == end else None


VERTICAL_TOLERANCE = 1e-6  # |sin| of the angle to the reference below which the fallback applies
UP = np.array([0.0, 0.0, 1.0])
HORIZONTAL = np.array([1.0, 0.0, 0.0])
VERTICAL_CONE = math.radians(15.0)  # a segment whose mean chord is this close to vertical refers to HORIZONTAL
#   (not wider: world up turns with the scene's azimuth and a world horizontal does not; at 45 degrees the
#   hover -> paper move of the line drawing took the +x reference and its arc over the cup's lip went
#   sideways in new scenes: 4-6 wall crossings in 12 instead of 0)


def roll_reference(chords: FloatArray) -> FloatArray:
    """The roll reference of one segment (section 2.1.3), from its demonstrations' chords (N, 3).

    World up (+z), unless the mean of the unit chords lies within 15 degrees of vertical, where
    up's perpendicular part is ill-conditioned (at 1 degree from vertical a 1 degree change of the
    chord turns it by up to ~60 degrees, and through vertical by 180): then world +x. Either way the
    reference is >= 15 degrees from the mean chord, so chords 1 degree apart get lateral frames at
    most ~4.5 degrees apart (1 / sin 15 degrees, plus the chord's own turn).
    """
    chords = np.asarray(chords, dtype=np.float64).reshape(-1, 3)
    norms = np.linalg.norm(chords, axis=1)
    units = chords[norms > 0] / norms[norms > 0, None]
    mean = units.sum(axis=0)
    length = float(np.linalg.norm(mean))
    if length == 0.0:
        return UP.copy()
    vertical = abs(float(mean @ UP)) / length
    return HORIZONTAL.copy() if vertical > math.cos(VERTICAL_CONE) else UP.copy()


def rotation_onto_x(direction: FloatArray, reference: FloatArray | None = None) -> FloatArray:
    """Orthonormal R (d x d, det +1) with R @ direction = (|direction|, 0[, 0]).

    Rows of R are the new axes expressed in world coordinates. In 3-D the new z-axis is the
    ``reference``'s part perpendicular to the direction (default world up, the rule of ripcli's model
    format 1.0); when the direction is within 1e-6 of the reference, world up and then world +y
    serve instead.
    """
    v = np.asarray(direction, dtype=np.float64)
    norm = float(np.linalg.norm(v))
    if not np.isfinite(norm) or norm == 0.0:
        raise ValueError("cannot rotate a zero-length direction onto the x-axis.")
    x_axis = v / norm
    if v.shape == (2,):
        return np.array([[x_axis[0], x_axis[1]], [-x_axis[1], x_axis[0]]])
    if v.shape != (3,):
        raise ValueError(f"direction must have 2 or 3 components, got shape {v.shape}.")
    candidates = [UP, np.array([0.0, 1.0, 0.0])]
    if reference is not None:
        candidates.insert(0, np.asarray(reference, dtype=np.float64))
    for candidate in candidates:
        z_axis = candidate - x_axis * (x_axis @ candidate)
        if np.linalg.norm(z_axis) >= VERTICAL_TOLERANCE * np.linalg.norm(candidate):
            break
    z_axis = z_axis / np.linalg.norm(z_axis)
    y_axis = _cross(z_axis, x_axis)
    y_axis /= np.linalg.norm(y_axis)
    z_axis = _cross(x_axis, y_axis)  # exactly orthonormal even when z_axis came from a small difference
    return np.vstack([x_axis, y_axis, z_axis])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """np.cross of two 3-vectors, the same products and differences, without its 10 us of set-up
    (characterise and reproduction build one rotation per piece; recognition builds many at once
    with :func:`rotations_onto_x`)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def rotations_onto_x(directions: FloatArray, references: FloatArray | None = None) -> FloatArray:
    """:func:`rotation_onto_x` of many directions at once, shape (n, d, d): row for row its result, bit
    for bit (the same float operations, axis by axis over the n directions, so one array operation
    does each step for all of them; tests/test_frames.py checks the bits).

    directions : (n, d), d = 2 or 3, none of zero length
    references : (n, 3) the roll reference of each (3-D only; None: world up for every direction)
    """
    v = np.asarray(directions, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] not in (2, 3):
        raise ValueError(f"directions must have shape (n, 2) or (n, 3), got {v.shape}.")
    n, d = v.shape
    c = [v[:, i] for i in range(d)]
    squares = c[0] * c[0]
    for i in range(1, d):
        squares = squares + c[i] * c[i]
    length = np.sqrt(squares)
    if not np.all(np.isfinite(length) & (length > 0.0)):
        raise ValueError("cannot rotate a zero-length direction onto the x-axis.")
    x = [ci / length for ci in c]
    if d == 2:
        rows = [x, [-x[1], x[0]]]
    else:
        fallbacks = [np.tile(UP, (n, 1)), np.tile([0.0, 1.0, 0.0], (n, 1))]
        candidates = fallbacks if references is None else [np.asarray(references, dtype=np.float64), *fallbacks]
        chosen = [np.zeros(n) for _ in range(4)]  # z and |z| of the first candidate far enough from x
        settled = np.zeros(n, dtype=bool)
        for number, candidate in enumerate(candidates):
            r = [candidate[:, i] for i in range(3)]
            along = x[0] * r[0] + x[1] * r[1] + x[2] * r[2]
            z = [r[i] - x[i] * along for i in range(3)]
            z_norm = np.sqrt(z[0] * z[0] + z[1] * z[1] + z[2] * z[2])
            good = z_norm >= VERTICAL_TOLERANCE * np.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
            take = ~settled & (good | (number == len(candidates) - 1))  # the last one if none is
            chosen = [np.where(take, new, old) for new, old in zip([*z, z_norm], chosen, strict=True)]
            settled |= take
        z = [ci / chosen[3] for ci in chosen[:3]]
        y = _cross_by_axis(z, x)
        y_norm = np.sqrt(y[0] * y[0] + y[1] * y[1] + y[2] * y[2])
        y = [ci / y_norm for ci in y]
        rows = [x, y, _cross_by_axis(x, y)]
    return np.stack([np.stack(row, axis=1) for row in rows], axis=1)


def _cross_by_axis(a: list[FloatArray], b: list[FloatArray]) -> list[FloatArray]:
    """a x b of many 3-vectors given axis by axis: ``_cross``'s products and differences."""
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
