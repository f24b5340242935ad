"""Rotations that carry a direction onto the x-axis, with a fixed roll convention.

Core module. Used by segment normalisation (section 2.1.3) and by the two-fiducial RIP frame
(eq. 1). In 3-D the roll about x is free; the convention keeps the world's vertical (+z) in the
x-z plane with a non-negative z component, falling back to the world's +y when the direction is
(nearly) vertical. In 2-D the rotation is unique.
"""

from __future__ import annotations

import numpy as np

from ripcli.demonstration import FloatArray

_VERTICAL_TOLERANCE = 1e-6  # |sin| of the angle to vertical below which the fallback applies


def rotation_onto_x(direction: FloatArray) -> FloatArray:
    """Orthonormal R (d x d, det +1) with R @ direction = (|direction|, 0[, 0]).

    Rows of R are the new axes expressed in world coordinates.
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
    up = np.array([0.0, 0.0, 1.0])
    z_axis = up - x_axis * (x_axis @ up)
    if np.linalg.norm(z_axis) < _VERTICAL_TOLERANCE:
        side = np.array([0.0, 1.0, 0.0])
        z_axis = side - x_axis * (x_axis @ side)
    z_axis /= np.linalg.norm(z_axis)
    y_axis = np.cross(z_axis, x_axis)
    y_axis /= np.linalg.norm(y_axis)
    z_axis = np.cross(x_axis, y_axis)  # exactly orthonormal even when z_axis came from a small difference
    return np.vstack([x_axis, y_axis, z_axis])
