"""Clearance from obstacles of the joined path and of the spline (section 1's obstacle term).

Core module. :func:`keep_clearance` keeps the smoothing of the joined path out of the clearance
margin; :func:`min_clearance` measures the spline's least distance to the obstacles and refuses a
path that enters one.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import PPoly

from ripcli.core.arrays import FloatArray
from ripcli.core.obstacles import ObstacleField
from ripcli.errors import DataError
from ripcli.reproduce.values import (
    SegmentPath,
    sample_spline,
)


def keep_clearance(field: ObstacleField, before: FloatArray, after: FloatArray, clearance: float) -> FloatArray:
    """``after`` (knots re-timed or smoothed), except that a knot closer to an obstacle than both the
    clearance margin and its ``before`` position is reset to ``before``: the smoothing of the joined
    path (:func:`ease_into_pauses`, :func:`smooth_through_rips`) never pulls a detour into the margin."""
    if not len(field):
        return after
    near = field.signed_distances(after).min(axis=1)
    was = field.signed_distances(before).min(axis=1)
    out = np.array(after, dtype=np.float64, copy=True)
    reset = near < np.minimum(was, clearance)
    out[reset] = before[reset]
    return out


def min_clearance(spline: PPoly, duration: float, field: ObstacleField | None,
                   paths: Sequence[SegmentPath] = ()) -> float | None:
    """m: the spline's least signed distance to the obstacles (sampled at 1 kHz), None without them.

    DataError when the path enters an obstacle: where the model gives no likely way around one, step 3
    skips the times beside it and the spline joins the points on either side straight through it (a
    30 mm ball on a pick-and-place route was entered 28.6 mm deep). A plan that collides is refused,
    not written with a number in its summary nobody reads."""
    if field is None:
        return None
    times, samples = sample_spline(spline, duration, 1000.0)
    distances = field.signed_distances(samples)
    deepest = np.unravel_index(int(np.argmin(distances)), distances.shape)
    least = float(distances[deepest])
    if least < 0.0:
        at = float(times[deepest[0]])
        skipped = [f"segment {p.index}: {p.n_skipped}" for p in paths
                   if p.start_time <= at <= p.start_time + p.duration and p.n_skipped]
        why = f" ({skipped[0]} times skipped: the model finds no likely way around it)" if skipped else ""
        raise DataError(f"the path enters {field.obstacles[deepest[1]].label} {-least * 1e3:.3g} mm deep at "
                        f"t = {at:.3f} s{why}; nothing written (move the obstacle or the fiducials, or "
                        "demonstrate a way around it).")
    return least
