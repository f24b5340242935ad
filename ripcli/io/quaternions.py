"""The tool's orientation as read from a source: unit quaternions checked where they enter.

Boundary module (numpy). Every reader (CSV, ROS 2 CDR, Foxglove JSON and protobuf, the canonical log)
hands its quaternions (n, 4) x, y, z, w to ``checked_orientations`` with a function naming sample i
("row 12", "message 3 on /pose"); a zero, non-finite or non-unit quaternion is refused there, one
line naming the file and the sample. ``UNIT_TOLERANCE``: a quaternion is unit when | |q| - 1 | <= 0.005
(RViz's check, |q|^2 within 0.01 of 1, is the same to first order): text with four decimals (an error
up to 1e-4 in |q|) and float32 publishers pass, a quaternion someone forgot to normalise does not. The
accepted ones are normalised; q and -q are one rotation, and ``core.demonstration`` makes the trace
hemisphere-continuous. ``stream_orientations`` is the rule for a pose stream that always has an
orientation field (ROS 2 poses, Foxglove PoseInFrame): every one the identity, or every one zero (an
unset field), means the source measured none -- the stream is position only.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import UNIT_ULPS
from ripcli.errors import InputError

UNIT_TOLERANCE = 0.005  # | |q| - 1 | a read quaternion may be off by (then normalised)


def checked_orientations(quaternions: FloatArray, where: Callable[[int], str],
                         error: type[InputError] = InputError) -> FloatArray:
    """``quaternions`` (n, 4) normalised; ``error`` naming ``where(i)`` for the first bad one."""
    q = np.asarray(quaternions, dtype=np.float64)
    norms = np.linalg.norm(q, axis=1)
    bad = ~(np.abs(norms - 1.0) <= UNIT_TOLERANCE)  # NaN fails too
    if np.any(bad):
        i = int(np.flatnonzero(bad)[0])
        shown = ", ".join(f"{v:.6g}" for v in q[i].tolist())
        if not np.all(np.isfinite(q[i])):
            why = "has a non-finite component"
        elif norms[i] < 1e-12:
            why = "is zero, no rotation (write 0, 0, 0, 1 for none)"
        else:
            why = f"has norm {norms[i]:.6g}, not 1 within {UNIT_TOLERANCE} (normalise it)"
        raise error(f"{where(i)}: orientation quaternion (x, y, z, w) = ({shown}) {why}")
    if np.all(np.abs(norms - 1.0) <= UNIT_ULPS * np.finfo(np.float64).eps):
        return q  # unit to rounding (a canonical log's): kept bit for bit, as the Demonstration keeps them
    return q / norms[:, None]


def stream_orientations(quaternions: FloatArray | None, where: Callable[[int], str],
                        error: type[InputError] = InputError) -> FloatArray | None:
    """A pose stream's orientations, or None when it carries none (absent, every one the identity, or
    every one zero); the others checked (``checked_orientations``)."""
    if quaternions is None:
        return None
    q = np.asarray(quaternions, dtype=np.float64)
    if not np.any(q[:, :3]) and np.all(q[:, 3] == 1.0):
        return None
    if not np.any(q):
        return None
    return checked_orientations(q, where, error)
