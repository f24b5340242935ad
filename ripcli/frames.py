"""Rotations that carry a direction onto the x-axis, with a roll referred to a stated world direction.

Core module. Used by segment normalisation (section 2.1.3) and by the two-fiducial RIP frame
(eq. 1). In 3-D the roll about x is free; it is fixed by a *reference* direction r: the new z-axis
is r's component perpendicular to the direction (so r lies in the new x-z plane with a non-negative
z component). The frame is then continuous in the direction wherever the direction stays away from
+-r, and rotates by about angle / sin(angle to r) when the direction turns by a small angle.

The reference of a segment is chosen once per segment, from all its demonstrations' chords, by
:func:`roll_reference` (world up, or a world horizontal for segments within 15 degrees of vertical),
and stored in the model so that reproduction and recognition build the same frame. In 2-D the
rotation is unique and no reference is used.
"""

from __future__ import annotations

import math

import numpy as np

from ripcli.demonstration import FloatArray

_VERTICAL_TOLERANCE = 1e-6  # |sin| of the angle to the reference below which the fallback applies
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
        if np.linalg.norm(z_axis) >= _VERTICAL_TOLERANCE * np.linalg.norm(candidate):
            break
    z_axis = z_axis / np.linalg.norm(z_axis)
    y_axis = _cross(z_axis, x_axis)
    y_axis /= np.linalg.norm(y_axis)
    z_axis = _cross(x_axis, y_axis)  # exactly orthonormal even when z_axis came from a small difference
    return np.vstack([x_axis, y_axis, z_axis])


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """np.cross of two 3-vectors, the same products and differences, without its 10 us of set-up
    (recognition builds one rotation per piece and model)."""
    a0, a1, a2 = float(a[0]), float(a[1]), float(a[2])
    b0, b1, b2 = float(b[0]), float(b[1]), float(b[2])
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])
