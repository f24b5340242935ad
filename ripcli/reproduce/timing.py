"""Timing of the joined path (paper section 2.2.2, robust variant): at rest at the pauses, no kink
at the RIPs passed in motion.

Core module. :func:`stop_times` are the RIPs the demonstrations paused at; :func:`ease_into_pauses`
re-times the segments that begin or end there along :func:`pause_time_warp`;
:func:`smooth_through_rips` low-passes the joined path across the RIPs passed without pausing.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.model import BehaviourModel
from ripcli.reproduce.smoothing import (
    low_pass,
)
from ripcli.reproduce.values import (
    SegmentPath,
)


def stop_times(model: BehaviourModel, rip_times: FloatArray) -> list[float]:
    return [float(t) for rip, t in zip(model.rips, rip_times, strict=True) if rip.pauses and np.isfinite(t)]


def _ramp_integral(u: FloatArray) -> FloatArray:
    """G(u) = integral_0^u (1 - h), h(u) = 3 u^2 - 2 u^3 the smoothstep: the distance covered while the
    speed falls from 1 to 0 along 1 - h over a unit window (G(1) = 1/2)."""
    return u - u**3 + 0.5 * u**4


def pause_time_warp(tau: FloatArray, duration: float, width: float, rest_start: bool,
                    rest_end: bool) -> FloatArray:
    r"""The segment-local time warp of :func:`ease_into_pauses`: tau in [0, D] -> phi(tau) in [0, D].

    The speed phi' is e_s at 0 and e_e at D (0 at an end that pauses, 1 at one passed in motion),
    moves to a constant c along a smoothstep over the ``width`` w at each end, and c is the speed
    that keeps phi(D) = D: c (D - w) = D - (e_s + e_e) w / 2. Both ends in motion: the identity.
    phi(tau) = c tau + (e_s - c) w G(tau / w) + (e_e - c) w (1/2 - G((D - tau) / w)), G clipped to
    [0, 1] (:func:`_ramp_integral`); phi is C2 and monotone, phi(0) = 0, phi(D) = D.
    """
    e_start, e_end = (0.0 if rest_start else 1.0), (0.0 if rest_end else 1.0)
    c = (duration - 0.5 * (e_start + e_end) * width) / (duration - width)
    head = _ramp_integral(np.clip(tau / width, 0.0, 1.0))
    tail = 0.5 - _ramp_integral(np.clip((duration - tau) / width, 0.0, 1.0))
    return c * tau + (e_start - c) * width * head + (e_end - c) * width * tail


def ease_into_pauses(times: FloatArray, positions: FloatArray, stops: Sequence[float],
                     paths: Sequence[SegmentPath], ease: float) -> FloatArray:
    """Re-time every segment that begins or ends at a RIP the demonstrations paused at, so the path
    arrives there (leaves there) at rest, on the same route and at the same time.

    The spline stops at such a RIP (``fit_spline``), but a path from a compact mixture runs into it at
    the speed of its component's conditional mean and would have to brake within one knot. Each such
    segment's knot at local time tau takes the path's position at local time phi(tau)
    (:func:`pause_time_warp`): the speed falls to rest over the last (first) ``ease`` of the segment
    along a smoothstep, and the whole segment runs a little faster (by c = 1 / (1 - ease) with both
    ends pausing, 1.18 at 0.15) to arrive on time. A warp of the pause window alone must speed up to
    1.5 times the arrival speed inside the window before braking (its mean speed is the arrival
    speed and it ends at rest): 140 -> 278 mm/s before RIP 4 of a bench_reproduce model with a
    one-component segment there, max tracking 0.86 mm against 0.65 with this warp (docs/design.md).
    The RIPs, the arrival times and the segments passed in motion are unchanged.
    Robust variant (with obstacles, :func:`keep_clearance` afterwards).
    """
    out = np.array(positions, dtype=np.float64, copy=True)
    for path in paths:
        start, end = path.start_time, path.start_time + path.duration
        rest_start = any(abs(start - stop) < 1e-9 for stop in stops)
        rest_end = any(abs(end - stop) < 1e-9 for stop in stops)
        if not (rest_start or rest_end) or ease * path.duration <= 0.0:
            continue
        inside = (times > start) & (times < end)
        warped = start + pause_time_warp(times[inside] - start, path.duration, ease * path.duration,
                                         rest_start, rest_end)
        for axis in range(out.shape[1]):
            out[inside, axis] = np.interp(warped, times, positions[:, axis])
    return out


def smooth_through_rips(times: FloatArray, positions: FloatArray, rip_times: Sequence[float],
                        width: float) -> FloatArray:
    """Smooth the joined path across every RIP passed without pausing, still through the RIP exactly
    (robust variant; with obstacles, :func:`keep_clearance` afterwards).

    Each segment's path is filtered with its RIPs held, so where two segments' paths meet at a RIP
    the demonstrations passed in motion, the velocity can jump: a path from a compact mixture leaves
    a RIP along its component's conditional mean, at a speed unrelated to its arrival (a 0.5 m/s
    kink gave 3 mm of tracking error on the simulated stylus). Around each such RIP (within 4 filter
    widths) the knots are low-passed (:func:`low_pass`, the window's ends held), and the offset this
    leaves at the RIP is added back with a smoothstep weight that is 1 at the RIP and 0 at the
    window's ends: the path still passes the RIP, with no kink, and is unchanged further away.
    Robust variant (with obstacles, :func:`keep_clearance` afterwards).
    """
    out = np.array(positions, dtype=np.float64, copy=True)
    reach = 4.0 * width
    for rip_time in rip_times:
        inside = np.flatnonzero(np.abs(times - rip_time) < reach)
        if len(inside) < 5 or inside[0] == 0 or inside[-1] == len(times) - 1:
            continue
        held = np.zeros(len(inside), dtype=bool)
        held[[0, -1]] = True
        smoothed = low_pass(times[inside], out[inside], held, width)
        at = int(np.argmin(np.abs(times[inside] - rip_time)))
        gap = out[inside[at]] - smoothed[at]
        u = np.clip(1.0 - np.abs(times[inside] - times[inside[at]]) / reach, 0.0, 1.0)
        out[inside] = smoothed + (u * u * (3.0 - 2.0 * u))[:, None] * gap
    return out
