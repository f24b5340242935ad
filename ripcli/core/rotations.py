r"""Rotations as unit quaternions: products, the log and exp maps, the mean rotation and its spread.

Core module: numpy only (no scipy here, so the tests can hold it against scipy's ``Rotation`` as an
independent reference). Quaternions are (qx, qy, qz, qw), Hamilton products, q and -q one rotation
(the double cover): every function here gives the same answer for either sign. No Euler angles.

The tangent space at a base rotation b: a rotation q is the vector r = log(b^-1 q) (a rotation vector in
b's own axes, |r| <= pi, the relative quaternion taken with w >= 0), and exp_b(r) = b exp(r). A mixture
over orientation (ripcli.model.SegmentOrientation) lives in that space at its segment's mean rotation;
around it, rotations up to ~90 degrees away map with little distortion.

The mean rotation is the eigenvector method (Markley et al. 2007, "Averaging quaternions"): the unit
eigenvector of M = sum_i w_i q_i q_i^T with the largest eigenvalue, the rotation minimising the weighted
sum of squared chordal distances |R - R_i|_F^2. It needs no iteration and no starting point, is
sign-invariant by construction (q q^T = (-q)(-q)^T), and for rotations that agree to within tens of
degrees it is within a fraction of a degree of the Karcher (geodesic) mean; scipy's ``Rotation.mean``
uses the same definition.
"""

from __future__ import annotations

import numpy as np

from ripcli.core.arrays import FloatArray

SMALL_ANGLE = 1e-8  # rad: below this the series of sin(x)/x is exact to double precision


def unit(quaternions: FloatArray) -> FloatArray:
    """The quaternions (..., 4) scaled to unit norm; ValueError for a zero or non-finite one."""
    q = np.asarray(quaternions, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ValueError(f"quaternions must have 4 components (qx, qy, qz, qw), got shape {q.shape}.")
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(norms < 1e-12):
        raise ValueError("quaternions must be finite and non-zero.")
    return q / norms


def conjugate(q: FloatArray) -> FloatArray:
    """q^-1 of unit quaternions (..., 4): the vector part negated."""
    q = np.asarray(q, dtype=np.float64)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def multiply(a: FloatArray, b: FloatArray) -> FloatArray:
    """The Hamilton product a b (..., 4), broadcasting: the rotation b, then a (as matrices R_a R_b)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    av, aw = a[..., :3], a[..., 3:]
    bv, bw = b[..., :3], b[..., 3:]
    vector = aw * bv + bw * av + np.cross(av, bv)
    scalar = aw * bw - np.sum(av * bv, axis=-1, keepdims=True)
    return np.concatenate([vector, scalar], axis=-1)


def positive(q: FloatArray) -> FloatArray:
    """The same rotations with w >= 0 (the representative nearer the identity)."""
    q = np.asarray(q, dtype=np.float64)
    return np.where(q[..., 3:] < 0, -q, q)


def exp(vectors: FloatArray) -> FloatArray:
    """Rotation vectors (..., 3) (axis times angle, rad) -> unit quaternions (..., 4)."""
    r = np.asarray(vectors, dtype=np.float64)
    angle = np.linalg.norm(r, axis=-1, keepdims=True)
    half = 0.5 * angle
    small = angle < SMALL_ANGLE
    safe = np.where(small, 1.0, angle)
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / safe)  # sin(theta/2)/theta
    return np.concatenate([r * scale, np.cos(half)], axis=-1)


def log(quaternions: FloatArray) -> FloatArray:
    """Unit quaternions (..., 4) -> rotation vectors (..., 3) with |r| <= pi (q and -q give the same r,
    except at exactly pi, where r and -r are one rotation)."""
    q = positive(quaternions)
    v, w = q[..., :3], q[..., 3:]
    s = np.linalg.norm(v, axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(s, w)
    small = s < SMALL_ANGLE
    scale = np.where(small, 2.0 / np.where(w > 0, w, 1.0), angle / np.where(small, 1.0, s))
    return v * scale


def log_map(base: FloatArray, quaternions: FloatArray) -> FloatArray:
    """The tangent vectors at ``base`` (4,) of rotations (n, 4): log(base^-1 q), shape (n, 3), rad."""
    return log(multiply(conjugate(unit(base)), unit(quaternions)))


def exp_map(base: FloatArray, vectors: FloatArray) -> FloatArray:
    """The rotations (n, 4) at tangent vectors (n, 3) at ``base`` (4,): base exp(r) (w >= 0)."""
    return positive(multiply(unit(base), exp(vectors)))


def angles(a: FloatArray, b: FloatArray) -> FloatArray:
    """rad: the geodesic angle between rotations a and b (broadcast, (..., 4)), in [0, pi]."""
    return np.linalg.norm(log(multiply(conjugate(unit(a)), unit(b))), axis=-1)


def mean_rotation(quaternions: FloatArray, weights: FloatArray | None = None) -> FloatArray:
    """The eigenvector mean (module docstring) of rotations (n, 4), shape (4,), w >= 0."""
    q = unit(np.atleast_2d(quaternions))
    w = np.ones(len(q)) if weights is None else np.asarray(weights, dtype=np.float64)
    if len(q) == 0 or w.shape != (len(q),) or np.any(w < 0) or not w.sum() > 0:
        raise ValueError("a mean rotation needs >= 1 rotation and non-negative weights with a positive sum.")
    m = np.einsum("n,ni,nj->ij", w, q, q)
    _, vectors = np.linalg.eigh(m)
    mean = vectors[:, -1]
    # a deterministic sign (eigh's is arbitrary): w >= 0, and for w == 0 the first non-zero component > 0
    if mean[3] < 0 or (mean[3] == 0 and mean[np.flatnonzero(mean)[0]] < 0):
        mean = -mean
    return mean / np.linalg.norm(mean)


def spread_degrees(quaternions: FloatArray, mean: FloatArray | None = None) -> float:
    """Degrees: the root-mean-square geodesic angle of the rotations (n, 4) from ``mean`` (default their
    :func:`mean_rotation`) -- an orientation's counterpart of a RIP's spread in metres."""
    q = unit(np.atleast_2d(quaternions))
    centre = mean_rotation(q) if mean is None else mean
    return float(np.degrees(np.sqrt(np.mean(angles(centre, q) ** 2))))


def to_matrices(quaternions: FloatArray) -> FloatArray:
    """Rotation matrices (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(unit(quaternions), -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=-2)


def from_matrix(matrix: FloatArray) -> FloatArray:
    """The unit quaternion (4,) (w >= 0) of a 3x3 rotation matrix (Shepperd's method: the largest
    of the four squared components first, so no division by a small number)."""
    m = np.asarray(matrix, dtype=np.float64)
    trace = np.trace(m)
    squares = np.array([1 + 2 * m[0, 0] - trace, 1 + 2 * m[1, 1] - trace, 1 + 2 * m[2, 2] - trace, 1 + trace])
    i = int(np.argmax(squares))
    q = np.empty(4)
    q[i] = 0.5 * np.sqrt(max(squares[i], 0.0))
    f = 0.25 / q[i]
    if i == 3:
        q[:3] = f * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    else:
        j, k = (i + 1) % 3, (i + 2) % 3
        q[3] = f * (m[k, j] - m[j, k])
        q[j] = f * (m[j, i] + m[i, j])
        q[k] = f * (m[k, i] + m[i, k])
    return positive(q / np.linalg.norm(q))
