"""Section 2.2.2's last paragraph: "a low pass filter ... then a spline fit", and the bend onto the RIPs.

Core module. :func:`blend_to_pins` bends a segment's optimised points onto its pinned RIPs
(:func:`run_back_widths` widens the bend where the free path runs back past a RIP); :func:`low_pass`
is the filter (zero-phase local-linear Gaussian smoothing, pins kept); :func:`fit_spline` is the
cubic spline through every knot, at rest at both ends and at the RIPs the demonstrations paused at.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.interpolate import CubicSpline, PPoly

from ripcli.core.arrays import FloatArray
from ripcli.reproduce.density import SegmentDensity


def run_back_widths(density: SegmentDensity, grid: FloatArray, normalised: FloatArray, free: np.ndarray,
                    width: float, reach: float, log_l: float, longest: float) -> tuple[float, float]:
    """s: the bend's width at a FULL segment's start and end pins: ``width``, or ``reach`` times as long as
    the free path runs behind its start (x < 0 along the chord, from the segment's start) or past its
    end (x > 1, up to its end), if longer -- where the model finds resting at the pin's x just as
    acceptable (every such point with x moved onto the pin passes step 3's test, log p >= log L); at
    most ``longest`` (blend_max: a bend eases the path onto a RIP, it does not reshape a long
    segment) and half the segment. Where the model puts the demonstrations clearly behind the RIP (a
    shape that starts backwards), the fixed bend stays.

    Used for a segment of one component (generate_subtrajectory), whose conditional mean is linear in
    T: it cannot rest at a RIP and then move on, so it leaves a RIP the demonstrations rested at (a
    dwell, then the move) *backwards*: from the 3-demonstration line drawing's dip (one component: the
    evidence allows no more) its free path starts 20 mm below the dip and climbs. With more
    components, a path behind the pin is the model's own (LASA shapes that start backwards).
    :func:`blend_to_pins` adds the gap with a smoothstep weight over its width w; for a straight free
    path b (T - t0) that reaches the pin's x at t0, the bent path is b (w v - t0 (3 v^2 - 2 v^3)) at
    T = v w, never behind the pin once w >= 9/8 t0 (3 v - 2 v^2 is largest, 9/8, at v = 3/4); 1.5 t0
    keeps it ahead with a margin."""
    index = np.flatnonzero(free)
    span = float(grid[-1] - grid[0])
    widths = [width, width]
    if len(index) == 0:  # only the pins were accepted: nothing to bend
        return width, width
    for end, (order, pin_x) in enumerate(((index, 0.0), (index[::-1], 1.0))):
        x = normalised[order, 0]
        behind = (x < pin_x) if end == 0 else (x > pin_x)
        run = int(np.argmin(behind)) if not behind.all() else len(order)  # free points behind the pin
        if run == 0 or run == len(order):
            continue
        longer = min(reach * abs(float(grid[order[run]] - grid[-end])), 0.5 * span, longest)
        if longer <= width:  # nothing to extend: spare the density
            continue
        held = normalised[order[:run]].copy()
        held[:, 0] = pin_x
        if np.all(density.log_density(held, grid[order[:run]]) >= log_l):
            widths[end] = longer
    return widths[0], widths[1]


def blend_to_pins(grid: FloatArray, normalised: FloatArray, accepted: np.ndarray, pinned: np.ndarray,
                  width: float | tuple[float, float]) -> None:
    """Bend the optimised points smoothly onto the pinned RIPs (in place; robust variant only).

    The most likely points near a segment's end need not lead to its end RIP (the demonstrations
    arrive at different times), and a spline through both would jump. The free path is extrapolated
    linearly to the pin's T; the gap between that and the pin is added to the free points within
    ``width`` seconds of the pin (one width, or the start's and the end's) with a smoothstep weight (1
    at the pin, 0 at ``width``), so the path reaches the RIP with no jump in position or velocity and
    is unchanged where it already would.
    """
    free = np.flatnonzero(accepted & ~pinned)
    widths = width if isinstance(width, tuple) else (width, width)
    if len(free) == 0 or max(widths) <= 0.0:
        return
    for pin_index, nearest, reach_width in ((0, free[0], widths[0]), (len(grid) - 1, free[-1], widths[1])):
        if not pinned[pin_index] or reach_width <= 0.0:
            continue
        reach = normalised[nearest] + _free_velocity(grid, normalised, free, pin_index) * (
            grid[pin_index] - grid[nearest])
        gap = normalised[pin_index] - reach
        u = 1.0 - np.abs(grid[free] - grid[pin_index]) / reach_width
        weight = np.where(u > 0.0, u * u * (3.0 - 2.0 * u), 0.0)
        normalised[free] += weight[:, None] * gap


def _free_velocity(grid: FloatArray, normalised: FloatArray, free: np.ndarray, pin_index: int) -> FloatArray:
    """The free path's velocity next to a pin: per axis, the median of the velocities of its last
    BLEND_VELOCITY_STEPS steps before the pin (or first after it). Not the last step alone: where the
    mixture's components hand over in that step, its velocity, extrapolated, had the bend push the
    whole path away from the RIP (a 5 mm step in the last 11 ms)."""
    near = free[:BLEND_VELOCITY_STEPS + 1] if pin_index == 0 else free[-BLEND_VELOCITY_STEPS - 1:]
    times, points = grid[near], normalised[near]
    dt = times[1:] - times[:-1]
    if len(near) < 2 or dt.min() <= 0.0:
        return np.zeros(normalised.shape[1])
    steps = (points[1:] - points[:-1]) / dt[:, None]
    steps.sort(axis=0)
    return 0.5 * (steps[(len(steps) - 1) // 2] + steps[len(steps) // 2])  # the median (np.median: 5x the time)


BLEND_VELOCITY_STEPS = 5  # steps of T: a median over 5 ignores a hand-over of one or two


def low_pass(times: FloatArray, positions: FloatArray, fixed: np.ndarray, width: float) -> FloatArray:
    r"""The low-pass filter of section 2.2.2: zero-phase local-linear Gaussian smoothing, pins kept.

    Each knot becomes the value at its time of a straight line fitted by least squares with weights
    exp(-(t_j - t_i)^2 / (2 w_i^2)) -- a Gaussian low-pass filter that copes with skipped times
    (uneven spacing) and, unlike a moving average, does not pull free ends inwards. ``fixed`` knots
    (the RIPs) keep their positions, and near them the kernel narrows: w_i = min(width, |t_i - t_f|)
    for the nearest fixed knot t_f, so the filtered path runs continuously into a pin. With one width
    everywhere the knot next to a pin took the fit of a window up to a segment long and the pin did
    not: on a 0.2 s segment of a fast task that left a 51 mm step in 2 ms. width in s; 0 returns the
    knots unchanged. Knots further than LOW_PASS_REACH widths away are left out of a fit (weight
    < 1e-13), and rows are filtered in blocks: memory stays flat in the number of knots.
    """
    positions = np.asarray(positions, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    n = len(times)
    if width <= 0.0 or n < 3:
        return positions.copy()
    fixed = np.asarray(fixed, dtype=bool)
    widths = _narrowed_widths(times, times[fixed], float(width))
    if n <= _LOW_PASS_BLOCK:  # one block: every knot within reach of every other is as good
        smoothed = _local_linear(times, times, positions, widths, np.arange(n))
    else:
        smoothed = np.empty_like(positions)
        for first in range(0, n, _LOW_PASS_BLOCK):
            rows = np.arange(first, min(first + _LOW_PASS_BLOCK, n))
            low = int(np.searchsorted(times, times[rows[0]] - LOW_PASS_REACH * width, side="left"))
            high = int(np.searchsorted(times, times[rows[-1]] + LOW_PASS_REACH * width, side="right"))
            smoothed[rows] = _local_linear(times[rows], times[low:high], positions[low:high], widths[rows],
                                           rows - low)
    smoothed[fixed] = positions[fixed]
    return smoothed


def _narrowed_widths(times: FloatArray, fixed_times: FloatArray, width: float) -> FloatArray:
    """:func:`low_pass`'s kernel width per knot: min(width, distance to the nearest fixed knot)."""
    if len(fixed_times) == 0:
        return np.full(len(times), width)
    if len(fixed_times) <= 4:  # a segment's two pins, a window's two ends: one column each
        return np.minimum(np.abs(times[:, None] - fixed_times[None, :]).min(axis=1), width)
    after = np.clip(np.searchsorted(fixed_times, times), 1, len(fixed_times))  # ascending: one of two neighbours
    return np.minimum(np.minimum(np.abs(times - fixed_times[after - 1]),
                                 np.abs(times - fixed_times[np.minimum(after, len(fixed_times) - 1)])), width)


LOW_PASS_REACH = 8.0     # kernel widths: exp(-8^2 / 2) ~ 1e-14, below a double's resolution of the sum
_LOW_PASS_BLOCK = 512    # rows per block of low_pass


def _local_linear(at: FloatArray, times: FloatArray, values: FloatArray, widths: FloatArray,
                  own: np.ndarray) -> FloatArray:
    """:func:`low_pass`'s fit for the knots at ``at`` (column ``own`` of ``times`` each) from the knots
    (times, values), row i with kernel width widths[i]; a knot with no neighbour in reach keeps its own
    value (a fixed knot's row, width 0, is left to the caller)."""
    dt = times[None, :] - at[:, None]                          # (i, j): t_j - t_i
    scaled = dt * (1.0 / np.where(widths > 0.0, widths, 1.0))[:, None]  # a fixed knot's row (width 0): reset later
    w = np.exp(-0.5 * scaled * scaled)
    w_dt = w * dt
    s0, s1, s2 = w.sum(axis=1), w_dt.sum(axis=1), (w_dt * dt).sum(axis=1)
    # the fitted line at t_i is sum_j w_ij (s2 - s1 dt_ij) y_j / (s0 s2 - s1^2)
    kernel = w * s2[:, None] - w_dt * s1[:, None]
    determinant = s0 * s2 - s1**2  # = kernel row sum; ~0 when a knot has no neighbour within the width
    alone = ~(determinant > 1e-9 * s0 * s2)
    if np.any(alone):
        kernel[alone] = 0.0
        kernel[np.flatnonzero(alone), own[alone]] = 1.0
        determinant[alone] = 1.0
    return (kernel @ values) / determinant[:, None]


def fit_spline(times: FloatArray, positions: FloatArray, stops: Sequence[float] = ()) -> PPoly:
    """The cubic spline of section 2.2.2 / 3.2 through every knot, at rest at both ends.

    ``stops`` are knot times where the demonstrations paused (RIPs with ModelRip.pauses): there the
    path comes to rest too (zero velocity on both sides, so still C1), since a PD-driven tip
    overshoots a milestone the plan sweeps through at speed. Between stops the spline is C2.
    """
    cuts = sorted({float(t) for t in stops if times[0] < t < times[-1]})
    if not cuts:
        return CubicSpline(times, positions, axis=0, bc_type="clamped")
    edges = np.searchsorted(times, cuts)
    pieces = []
    for first, last in zip([0, *edges], [*edges, len(times) - 1], strict=True):
        pieces.append(CubicSpline(times[first:last + 1], positions[first:last + 1], axis=0, bc_type="clamped"))
    breakpoints = np.concatenate([pieces[0].x] + [piece.x[1:] for piece in pieces[1:]])
    coefficients = np.concatenate([piece.c for piece in pieces], axis=1)
    return PPoly(coefficients, breakpoints)
