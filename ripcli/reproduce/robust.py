"""Section 2.2.2 (1)-(4), robust variant: the modes of p(x, T) for every T of a segment at once.

Core module. :func:`conditional_modes` climbs to the local maxima of p(x, T) from every seed (a
fixed-point iteration), :func:`distinct_modes` merges the seeds that reached one mode,
:func:`midpoint_log_likelihoods` scores every step between candidates, and :func:`robust_points`
chooses the route point by point (the GMR mean where it is likely, else the best mode; Nelder-Mead,
ripcli.reproduce.literal, near obstacles). The package docstring gives the variant's reading of the paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.reproduce.cost import Constraints
from ripcli.reproduce.density import SegmentDensity
from ripcli.reproduce.literal import (
    accepts,
    nelder_mead_step,
)
from ripcli.reproduce.values import (
    ReproductionConfig,
    SegmentPoints,
    choice_code,
    empty_points,
)

VALLEY_DROP = 3.0  # nats: a mean 20x less likely than two modes of p(x | T) lies between them (docs/design.md)


def in_valley(mode_log_densities: FloatArray, mean_log_densities: FloatArray, log_l: float,
              drop: float = VALLEY_DROP) -> np.ndarray:
    """Per T, whether the GMR mean lies in a valley between modes: p(x | T) has two or more distinct modes
    that pass step 3's threshold L, and the mean is less likely than the second best of them by more than
    ``drop`` nats (a factor 20) -- the mean of two routes, which a path must never take (docs/design.md,
    "Routes"). A mean on the flank of one mode, or on the ridge of a hand-over between two components,
    is not in a valley. ``mode_log_densities`` (n, C): :func:`distinct_modes`'s (-inf: padding)."""
    passing = np.where(mode_log_densities >= log_l, mode_log_densities, -np.inf)
    if passing.shape[1] < 2:
        return np.zeros(len(passing), dtype=bool)
    second = np.sort(passing, axis=1)[:, -2]
    return np.isfinite(second) & (mean_log_densities < second - drop)


@dataclass(frozen=True, eq=False)
class ModeSearch:
    """What :func:`conditional_modes` reached per time and seed.

    points : (n, S, d)       the local maxima of p(x, T) over x
    log_densities : (n, S)   log p(x, T) there
    iterations : (n, S) int  fixed-point iterations spent
    converged : (n, S) bool  the last step moved less than the tolerance
    """

    points: FloatArray
    log_densities: FloatArray
    iterations: np.ndarray
    converged: np.ndarray


def conditional_modes(density: SegmentDensity, times: FloatArray, seeds: FloatArray, *, xtol: float = 1e-3,
                      maxiter: int = 300) -> ModeSearch:
    r"""Section 2.2.2 step 2 without the mid-point term, for every time T and seed at once: the local
    maximum of p(x, T) over x that each seed climbs to, by the fixed-point iteration for Gaussian
    mixtures (Carreira-Perpinan 2000, "Mode-finding for mixtures of Gaussian distributions").

    At fixed T the mixture is sum_k c_k(T) N(x | mu_k(T), C_k) (:class:`SegmentDensity`). With r_k(x)
    the posterior of component k at x the gradient vanishes where
    x = (sum_k r_k C_k^{-1})^{-1} sum_k r_k C_k^{-1} mu_k(T). Iterating this map is a
    minorise-maximise step (Jensen's bound on log sum_k is a concave quadratic in x, maximised
    exactly), so log p(x, T) never decreases; with one component it lands on mu_k(T), the
    conditional mean, in one step (so that is returned without iterating: the map does not depend on x). ``seeds``
    (n, S, d): S starts per time. A point stops when its step is below ``xtol`` times the smallest
    conditional standard deviation, or after ``maxiter`` steps.
    """
    times = np.asarray(times, dtype=np.float64)
    points = np.array(seeds, dtype=np.float64)
    n, s, d = points.shape
    means, offsets = density.slices(times)                                      # (n, K, d), (n, K)
    if density.n_components == 1:  # r = 1: the map's one value, from any seed, is the conditional mean
        points[:] = means[:, :1]
        return ModeSearch(points=points, log_densities=density.log_density(points.reshape(n * s, d),
                                                                            np.repeat(times, s)).reshape(n, s),
                          iterations=np.ones((n, s), dtype=np.int64), converged=np.ones((n, s), dtype=bool))
    weighted_means = np.einsum("kij,nkj->nki", density.precisions, means)       # C_k^{-1} mu_k(T)
    flat = points.reshape(n * s, d)
    owner = np.repeat(np.arange(n), s)
    iterations = np.zeros(n * s, dtype=np.int64)
    converged = np.zeros(n * s, dtype=bool)
    tolerance = xtol * float(density.conditional_std_min.min())
    active = np.arange(n * s)
    for _ in range(maxiter):
        x, rows = flat[active], owner[active]
        white = np.einsum("kij,akj->aki", density.precision_cholesky, x[:, None, :] - means[rows])
        log_r = offsets[rows] - 0.5 * np.einsum("aki,aki->ak", white, white)
        r = np.exp(log_r - log_r.max(axis=1, keepdims=True))
        r /= r.sum(axis=1, keepdims=True)
        matrix = np.einsum("ak,kij->aij", r, density.precisions)
        target = np.einsum("ak,aki->ai", r, weighted_means[rows])
        moved = np.linalg.solve(matrix, target[..., None])[..., 0]
        flat[active] = moved
        iterations[active] += 1
        done = np.abs(moved - x).max(axis=1) <= tolerance
        converged[active[done]] = True
        active = active[~done]
        if len(active) == 0:
            break
    log_densities = density.log_density(flat, times[owner]).reshape(n, s)
    return ModeSearch(points=flat.reshape(n, s, d), log_densities=log_densities,
                      iterations=iterations.reshape(n, s), converged=converged.reshape(n, s))


def distinct_modes(density: SegmentDensity, search: ModeSearch, tolerance: float = 0.01) -> ModeSearch:
    """The modes of ``search`` with the seeds that climbed to the same one merged: per T the distinct
    modes first (closer than ``tolerance`` of the smallest conditional standard deviation counts as
    the same), as many columns as the T with the most; a T with fewer repeats its first mode there
    with log-density -inf, so it is never chosen. Many seeds share a mode (16 components, 2 routes:
    2-3 modes), and the mid-point term is evaluated for every pair of candidates."""
    points = search.points
    scale = tolerance * float(density.conditional_std_min.min())
    close = np.abs(points[:, :, None, :] - points[:, None, :, :]).max(axis=3) <= scale      # (n, S, S)
    duplicate = np.tril(close, k=-1).any(axis=2)                  # an earlier seed reached the same mode
    order = np.argsort(duplicate, axis=1, kind="stable")
    width = int((~duplicate).sum(axis=1).max())
    order = order[:, :width]
    rows = np.arange(len(points))[:, None]
    padded = duplicate[rows, order]
    order = np.where(padded, order[:, :1], order)
    log_densities = np.where(padded, -np.inf, search.log_densities[rows, order])
    return ModeSearch(points=points[rows, order], log_densities=log_densities,
                      iterations=search.iterations[rows, order], converged=search.converged[rows, order])


def midpoint_log_likelihoods(density: SegmentDensity, anchors: FloatArray, anchor_times: FloatArray,
                             points: FloatArray, times: FloatArray, midpoints: int) -> tuple[FloatArray, FloatArray]:
    r"""The mid-point term of section 2.2.2 step 2 for many steps at once.

    For each row i, every anchor a (``anchors[i]``, (A, d), at ``anchor_times[i]``) and every point x
    (``points[i]``, (C, d), at ``times[i]``): the mean over j = 1..m of log p(a + s_j (x - a),
    t_a + s_j (T - t_a)), s_j = j / (m + 1) -- what :class:`StepCost` adds to log p(x, T) -- and the
    least of those m log-densities (a step that straddles a region of low likelihood has a low one).
    Shapes (n, A, C) each; zeros without mid-points.
    """
    anchors, points = np.asarray(anchors, dtype=np.float64), np.asarray(points, dtype=np.float64)
    n, a, _ = anchors.shape
    c = points.shape[1]
    if midpoints == 0:
        return np.zeros((n, a, c)), np.zeros((n, a, c))
    s = np.arange(1, midpoints + 1) / (midpoints + 1)                                # (m,)
    rows = anchors[:, :, None, None, :] + s[:, None] * (points[:, None, :, None, :] - anchors[:, :, None, None, :])
    row_times = np.asarray(anchor_times)[:, None] + s * (np.asarray(times) - np.asarray(anchor_times))[:, None]
    row_times = np.broadcast_to(row_times[:, None, None, :], rows.shape[:-1])
    values = density.log_density(rows.reshape(-1, rows.shape[-1]), row_times.reshape(-1)).reshape(n, a, c, midpoints)
    return values.mean(axis=3), values.min(axis=3)


def _near_obstacles(constraints: Constraints, last: FloatArray | None, x: FloatArray, midpoints: int) -> bool:
    """Whether x or a mid-point between ``last`` and x lies within the clearance margin of an obstacle."""
    if constraints.field is None or not len(constraints.field):
        return False
    fractions = np.concatenate([[1.0], np.arange(1, midpoints + 1) / (midpoints + 1)]) if last is not None \
        else np.ones(1)
    anchor = np.zeros_like(x) if last is None else last
    world = (anchor + fractions[:, None] * (x - anchor)) @ constraints.to_world + constraints.origin
    return bool(constraints.field.signed_distances(world).min() < constraints.clearance)


def robust_points(density: SegmentDensity, grid: FloatArray, start_pin: FloatArray | None,
                  end_pin: FloatArray | None, config: ReproductionConfig, log_l: float,
                  constraints: Constraints | None = None) -> SegmentPoints:
    r"""Section 2.2.2 (1)-(4), robust variant: every T's candidates at once, then the route, point by point.

    Candidates per T: the modes of p(x, T) that the fixed-point iteration (:func:`conditional_modes`)
    climbs to from every component's conditional mean and from the GMR mean, and the GMR mean itself.
    The point at T is (reading of 2.2.2 and 3.2, docs/design.md):

    * the GMR mean, when ``keep_mean``, it is not in a valley between modes (:func:`in_valley`) and it
      passes step 3's own test (log p(x, T) >= log L): where
      the mean is a likely point it follows the ridge through the components' hand-over instead of
      jumping from one wide component's axis to the next (section 3.2's 'squared' paths);
    * otherwise the mode with the best step cost (log p(x, T) plus the mid-point term from the last
      accepted point, :func:`midpoint_log_likelihoods`): the route the path is on (step 2's purpose);
    * step 3: accepted if log p(x, T) >= log L; if not, and the model supports T, the best mode by
      log p(x, T) alone (reroute).

    Nelder-Mead (:func:`nelder_mead_step`) decides instead where this cannot: a point or its
    mid-points inside an obstacle's clearance margin, and a step whose mid-points fall below L (it
    straddles a region of low likelihood). ``n_evaluations`` counts those searches' evaluations only.
    """
    n, d = len(grid), density.n_dims
    means, offsets = density.slices(grid)
    log_h = offsets - density.log_space_norm
    h = np.exp(log_h - log_h.max(axis=1, keepdims=True))
    h /= h.sum(axis=1, keepdims=True)
    gmr = np.einsum("nk,nki->ni", h, means)
    climbed = conditional_modes(density, grid, np.concatenate([means, gmr[:, None]], axis=1))
    search = distinct_modes(density, climbed)
    candidates = np.concatenate([search.points, gmr[:, None]], axis=1)             # (n, C, d), GMR mean last
    values = np.concatenate([search.log_densities, density.log_density(gmr, grid)[:, None]], axis=1)
    fixed_converged = np.concatenate([search.converged, np.ones((n, 1), dtype=bool)], axis=1)
    out = empty_points(n, d)
    at = [i for i, pin in ((0, start_pin), (n - 1, end_pin)) if pin is not None]
    if at:  # both pins' densities in one call
        pins = np.array([pin for pin in (start_pin, end_pin) if pin is not None])
        candidates[at], out.pinned[at] = pins[:, None, :], True
        values[at] = density.log_density(pins, grid[at])[:, None]
    mean_kept = np.zeros(n, dtype=bool)
    mode_why = np.full(n, choice_code("mode"), dtype=np.int8)  # why a mode, not the mean (the summary's)
    if config.keep_mean:
        valley = in_valley(search.log_densities, values[:, -1], log_l)
        mean_kept = (values[:, -1] >= log_l) & ~valley
        mode_why[:] = np.where(valley, choice_code("mode-valley"), choice_code("mode-unlikely"))
    supported = offsets.max(axis=1) >= log_l
    if constraints is not None and constraints.field is not None and len(constraints.field):
        world = candidates @ constraints.to_world + constraints.origin                     # (n, C, d)
        clear = constraints.field.signed_distances(world.reshape(-1, d)).min(axis=1).reshape(n, -1)
    else:
        constraints, clear = None, None
    # the mid-point term of every step from a candidate at T_i to one at T_i+1; between two kept means
    # (a pin's candidates are all the pin) only the step from mean to mean is needed
    mean_row = mean_kept | out.pinned
    full = ~(mean_row[:-1] & mean_row[1:])
    step_mean = np.full((n - 1,) + values.shape[1:] * 2, -np.inf)
    step_min = np.full_like(step_mean, -np.inf)
    for rows, slot in ((np.flatnonzero(full), slice(None)), (np.flatnonzero(~full), slice(-1, None))):
        step_mean[rows, slot, slot], step_min[rows, slot, slot] = midpoint_log_likelihoods(
            density, candidates[rows, slot], grid[rows], candidates[rows + 1, slot], grid[rows + 1], config.midpoints)
    mean = values.shape[1] - 1
    last: tuple[int, int] | None = None  # (index of T, candidate; -1: a Nelder-Mead point)
    for i in range(n):
        if out.pinned[i]:
            out.normalised[i], out.log_densities[i], out.accepted[i] = candidates[i, 0], values[i, 0], True
            out.choices[i] = choice_code("pin")
            last = (i, mean)
            continue
        if last is None:
            through, lowest = np.zeros(len(values[i])), np.full(len(values[i]), np.inf)
        elif last[0] == i - 1 and (last[1] == mean or (last[1] >= 0 and full[i - 1])):
            through, lowest = step_mean[i - 1, last[1]], step_min[i - 1, last[1]]
        else:
            through, lowest = (v[0, 0] for v in midpoint_log_likelihoods(
                density, out.normalised[last[0]][None, None], grid[last[0]:last[0] + 1], candidates[i][None],
                grid[i:i + 1], config.midpoints))
        c = mean if mean_kept[i] else int(np.argmax(values[i, :-1] + through[:-1]))
        ok = values[i, c] >= log_l
        if not ok and supported[i] and last is not None and config.reroute:
            best = int(np.argmax(values[i, :-1]))
            if values[i, best] >= log_l:
                c, ok, out.rerouted[i] = best, True, True
        anchor = None if last is None else out.normalised[last[0]]
        near = False
        if clear is not None:  # signed distance is 1-Lipschitz: only a candidate this close needs the exact test
            reach = 0.0 if anchor is None else float(np.linalg.norm((candidates[i, c] - anchor) @ constraints.to_world))
            near = clear[i, c] - reach < constraints.clearance and \
                _near_obstacles(constraints, anchor, candidates[i, c], config.midpoints)
        if near or (ok and not out.rerouted[i] and lowest[c] < log_l):
            point, evaluations, rerouted = nelder_mead_step(density, float(grid[i]), anchor,
                                                            float(grid[last[0]]) if last else 0.0, config, log_l,
                                                            constraints)
            out.normalised[i], out.log_densities[i], out.rerouted[i] = point.x, point.log_density, rerouted
            out.n_evaluations[i], out.converged[i], out.constrained[i] = evaluations, point.converged, point.constrained
            out.accepted[i] = accepts(point, log_l)
            out.choices[i] = choice_code("skipped" if not out.accepted[i] else "rerouted" if rerouted
                                         else "nelder-mead")
            if out.accepted[i]:
                last = (i, -1)
            continue
        out.normalised[i], out.log_densities[i], out.accepted[i] = candidates[i, c], values[i, c], ok
        out.converged[i] = fixed_converged[i, c]
        out.choices[i] = choice_code("skipped") if not ok else choice_code("rerouted") if out.rerouted[i] else \
            choice_code("mean") if c == mean else mode_why[i]
        if ok:
            last = (i, c)
    return out
