"""The cost of section 2.2.2 step 2 and section 1's extra terms (obstacles, curvature).

Core module. :class:`StepCost` is minus the log-likelihood of a point x at T and of the mid-points
between the last accepted point and x, plus the penalties of :class:`Constraints`: an obstacle
potential with a clearance margin and a minimum radius of curvature; :func:`relax_curvature`
applies the curvature term once every point of a segment is placed (an elastic band, the paper's
ref. [8]).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ripcli.core.arrays import FloatArray
from ripcli.core.obstacles import ObstacleField
from ripcli.reproduce.density import SegmentDensity
from ripcli.reproduce.values import (
    ReproductionConfig,
)

_TINY = 1e-300  # a shifted density sum below this has underflowed: take the exact, slower path


_ONE = np.ones(1)


@dataclass(frozen=True, eq=False)
class Constraints:
    """The extra cost terms of section 1 in one segment's frame.

    field : ObstacleField or None            obstacles (signed distances in the world, m)
    to_world : (d, d), origin : (d,)         world = normalised @ to_world + origin
    clearance, obstacle_weight               m, nats
    min_radius, curvature_weight             m, nats (min_radius None: no curvature term)
    behind, ahead : (d,) world points        the path about min_radius / 2 before and after the point
                                             (None: no curvature term)
    """

    field: ObstacleField | None
    to_world: FloatArray
    origin: FloatArray
    clearance: float
    obstacle_weight: float
    min_radius: float | None = None
    curvature_weight: float = 0.0
    behind: FloatArray | None = None
    ahead: FloatArray | None = None

    @property
    def curving(self) -> bool:
        return self.min_radius is not None and self.behind is not None and self.ahead is not None

    @property
    def active(self) -> bool:
        return (self.field is not None and len(self.field) > 0) or self.curving


class StepCost:
    r"""The cost of section 2.2.2 step 2 for one time T: minus the log-likelihood of x and its mid-points.

    cost(x) = -[log p(x, T) + (w/m) sum_j log p(a + s_j (x - a), t_a + s_j (T - t_a))] + penalties,
    s_j = j / (m + 1), with a the last accepted point (fixed) at time t_a and w = ``midpoint_weight``
    (1; 0 when rerouting, where the mid-points still carry the obstacle penalty). Per component,
    log N of a point linear in x is a quadratic in x, so all (m + 1) x K terms are one matrix product
    with the features [vec(x x^T), x, 1]; a per-slice shift keeps exp() from overflowing, and an
    underflow (x far from everything) falls back to the exact log-sum-exp.

    Penalties (world frame): obstacle_weight * ((clearance - distance) / clearance)^2 for each point
    and mid-point inside an obstacle's margin; curvature_weight * (kappa min_radius - 1)^2 when the
    circle through the path behind x, x and the path ahead of x (``Constraints.behind``/``ahead``,
    set by :func:`relax_curvature`) has curvature kappa > 1 / min_radius.
    """

    def __init__(self, density: SegmentDensity, time: float, last: FloatArray | None, last_time: float,
                 midpoints: int, constraints: Constraints | None = None,
                 midpoint_weight: float = 1.0) -> None:
        d = density.n_dims
        if last is None:
            anchor, times = np.zeros(d), np.array([time])
            stencil = density.stencil(0)
        else:
            stencil = density.stencil(midpoints, midpoint_weight)
            anchor = np.asarray(last, dtype=np.float64)
            times = last_time + stencil.fractions * (time - last_time)
        fractions, weights = stencil.fractions, stencil.weights
        means, offsets = density.slices(times)                                  # (n, K, d), (n, K)
        # q_nk = P_k ((1 - s_n) a - mean_nk): the x-independent part of the whitened residual
        q = np.matmul(density.precision_cholesky, (stencil.complement * anchor - means)[..., None])
        linear = stencil.minus_fractions * np.matmul(density.precision_cholesky_t, q)[..., 0]  # (n, K, d)
        shift = offsets.max(axis=1)                                               # >= every log term
        n, k = offsets.shape
        matrix = stencil.quadratic.copy()                      # (n, K, d*d + d + 1), quadratic part set
        matrix[:, :, d * d:-1] = linear
        matrix[:, :, -1] = offsets - 0.5 * (q[..., 0] ** 2).sum(axis=2) - shift[:, None]
        self.matrix = matrix.reshape(n * k, -1)
        self.head = self.matrix[:k]  # the point itself (slice 0, fraction 1)
        self.n_slices, self.n_components = n, k
        # each component's own optimum of the weighted quadratic: C_k sum_n w_n linear_nk / sum_n w_n s_n^2
        pull = (weights @ linear.reshape(n, -1)).reshape(k, d) * stencil.inverse_curvature
        self.component_optima = np.matmul(density.conditional_covariances, pull[..., None])[..., 0]
        self.conditional_means = means[0]                      # (K, d) at T
        self.peak = float(offsets[0].max())                    # log of the best component's peak at T
        log_h = offsets[0] - density.log_space_norm            # log w_k N(T | m_k, s_k)
        h = np.exp(log_h - log_h.max())
        self.responsibilities = h / h.sum()                    # h_k(T), as SegmentDensity.responsibilities
        self.shift_head = float(shift[0])
        self.weights = weights
        self.shift_total = float(weights @ shift)
        self.fractions, self.anchor, self.times = fractions, anchor, times
        self.density = density
        self.one = _ONE
        self.constraints = constraints if constraints is not None and constraints.active else None
        if self.constraints is not None:
            c = self.constraints
            self.world_base = ((1.0 - fractions)[:, None] * anchor) @ c.to_world + c.origin
        self.n_calls = 0

    def log_likelihood(self, x: FloatArray) -> float:
        """The weighted log-likelihood of x and its mid-points (no penalties)."""
        z = np.concatenate(((x[:, None] * x).ravel(), x, self.one))
        terms = np.exp(self.matrix @ z)
        sums = terms.reshape(self.n_slices, self.n_components).sum(axis=1)
        if sums.min() > _TINY:
            return float(self.weights @ np.log(sums)) + self.shift_total
        points = self.anchor + self.fractions[:, None] * (x - self.anchor)
        return float(self.weights @ self.density.log_density(points, self.times))

    def point_log_density(self, x: FloatArray) -> float:
        """log p(x, T) of the point alone (section 2.2.2 step 3's test)."""
        z = np.concatenate(((x[:, None] * x).ravel(), x, self.one))
        total = float(np.exp(self.head @ z).sum())
        if total > _TINY:
            return math.log(total) + self.shift_head
        return float(self.density.log_density(x[None], self.times[:1])[0])

    def batch(self, X: FloatArray) -> FloatArray:
        """The cost at several points (m, d) at once, shape (m,) (seed scoring; not counted as calls)."""
        X = np.asarray(X, dtype=np.float64)
        z = np.hstack([(X[:, :, None] * X[:, None, :]).reshape(len(X), -1), X, np.ones((len(X), 1))])
        terms = np.exp(z @ self.matrix.T).reshape(len(X), self.n_slices, self.n_components).sum(axis=2)
        # a point far from everything underflows to log(0) = -inf, and a zero stencil weight times
        # -inf is NaN: those rows are recomputed exactly below, so neither is worth a warning
        with np.errstate(divide="ignore", invalid="ignore"):
            values = np.log(terms) @ self.weights + self.shift_total
        for i in np.flatnonzero(~(terms.min(axis=1) > _TINY)):
            points = self.anchor + self.fractions[:, None] * (X[i] - self.anchor)
            values[i] = float(self.weights @ self.density.log_density(points, self.times))
        costs = -values
        if self.constraints is not None:
            costs += np.array([self.penalty(x) for x in X])
        return costs

    def penalty(self, x: FloatArray) -> float:
        """The obstacle and curvature terms at x, nats (0 without constraints)."""
        c = self.constraints
        if c is None:
            return 0.0
        world = self.world_base + self.fractions[:, None] * (x @ c.to_world)
        total = 0.0
        if c.field is not None and len(c.field):
            distance = c.field.signed_distances(world)
            violation = np.maximum(c.clearance - distance, 0.0) / c.clearance
            total += c.obstacle_weight * float(np.sum(violation**2))
        if c.curving:
            excess = _curvature(c.behind, world[0], c.ahead) * c.min_radius - 1.0
            if excess > 0.0:
                total += c.curvature_weight * excess * excess  # float ** 2 raises OverflowError near 1e154
        return total

    def __call__(self, x: FloatArray) -> float:
        self.n_calls += 1
        value = -self.log_likelihood(x)
        if self.constraints is not None:
            value += self.penalty(x)
        return value


def _curvature(a: FloatArray, b: FloatArray, c: FloatArray) -> float:
    """1 / radius of the circle through three points (0 if collinear), 1/m."""
    ab, bc, ca = b - a, c - b, a - c
    if len(a) == 2:
        area2 = abs(ab[0] * bc[1] - ab[1] * bc[0])
    else:
        area2 = float(np.linalg.norm(np.cross(ab, bc)))
    lengths = float(np.linalg.norm(ab) * np.linalg.norm(bc) * np.linalg.norm(ca))
    return 2.0 * area2 / lengths if lengths > 0.0 else 0.0


RADIUS_SPEED = 0.1  # m/s: --min-radius is held (and measured) where the path moves faster than this; a
#                    path slowing to rest at a pause may turn on the spot, and its curvature there is
#                    the noise of a near-zero velocity, not a bend the stylus has to take at speed


def least_radius(spline, duration: float, *, speed: float = RADIUS_SPEED,
                 rate: float = 1000.0) -> tuple[float, float]:
    """The path's least radius of curvature where it moves faster than ``speed`` m/s, and when: (m, s).

    Radius = |v|^3 / |v x a| from the spline's first and second derivatives, sampled at ``rate`` Hz
    (the stylus's servo rate). (inf, nan) when the path never moves that fast or never bends.
    """
    times = np.append(np.arange(int(np.floor(duration * rate)) + 1) / rate, duration)
    velocity, acceleration = spline(times, 1), spline(times, 2)
    norm = np.linalg.norm(velocity, axis=1)
    if velocity.shape[1] == 2:
        cross = np.abs(velocity[:, 0] * acceleration[:, 1] - velocity[:, 1] * acceleration[:, 0])
    else:
        cross = np.linalg.norm(np.cross(velocity, acceleration), axis=1)
    moving = (norm > speed) & (cross > 0.0)
    if not moving.any():
        return math.inf, math.nan
    radius = norm[moving] ** 3 / cross[moving]
    k = int(np.argmin(radius))
    return float(radius[k]), float(times[moving][k])


def _chord_neighbours(world: FloatArray, m: int, chord: float) -> tuple[int, int]:
    """The latest knot before m and the first after it at least ``chord`` away (else the ends)."""
    distance = np.linalg.norm(world - world[m], axis=1)
    before = np.flatnonzero(distance[:m] >= chord)
    after = np.flatnonzero(distance[m + 1:] >= chord)
    return (int(before[-1]) if len(before) else 0), (m + 1 + int(after[0]) if len(after) else len(world) - 1)


def relax_curvature(density: SegmentDensity, grid: FloatArray, normalised: FloatArray, accepted: np.ndarray,
                    pinned: np.ndarray, to_world: FloatArray, origin: FloatArray, config: ReproductionConfig,
                    field: ObstacleField | None) -> np.ndarray:
    r"""Section 1's minimum radius of curvature as a cost term, by sweeps over the accepted points.

    A greedy forward pass cannot take a corner it does not see coming: it overshoots, leaves the
    model and has to jump back. Once every point is placed, both sides of each point are known, so
    each point whose circle through the path min_radius / 2 behind and ahead of it has a radius
    below min_radius is re-optimised (Nelder-Mead, as in :func:`optimise_point`) with the cost
    -log p(x, T) + curvature_weight (kappa min_radius - 1)^2 [+ obstacles], its neighbours fixed --
    an elastic band in the sense of the paper's ref. [8], at most ``curvature_sweeps`` sweeps.
    Updates ``normalised`` in place; returns the evaluations spent per point.
    """
    evaluations = np.zeros(len(grid), dtype=np.int64)
    index = np.flatnonzero(accepted)
    radius = float(config.min_radius)
    d = density.n_dims
    for _ in range(config.curvature_sweeps):
        world = normalised[index] @ to_world + origin
        moved = False
        for m in range(1, len(index) - 1):
            i = index[m]
            if pinned[i]:
                continue
            behind, ahead = _chord_neighbours(world, m, 0.5 * radius)
            if _curvature(world[behind], world[m], world[ahead]) * radius <= 1.0:
                continue
            constraints = Constraints(field=field, to_world=to_world, origin=origin,
                                      clearance=config.clearance, obstacle_weight=config.obstacle_weight,
                                      min_radius=radius,
                                      curvature_weight=config.curvature_weight, behind=world[behind],
                                      ahead=world[ahead])
            cost = StepCost(density, float(grid[i]), None, 0.0, 0, constraints)
            x0 = normalised[i].copy()
            factor = density.conditional_cholesky[int(np.argmax(density.responsibilities(float(grid[i]))))]
            options = {"xatol": config.xatol, "fatol": config.fatol, "maxiter": config.maxiter,
                       "maxfev": 2 * config.maxiter,
                       "initial_simplex": np.vstack([np.zeros(d), config.simplex_scale * np.eye(d)]),
                       "adaptive": False}
            result = minimize(lambda w, c=cost, x=x0, f=factor: c(x + f @ w), np.zeros(d),
                              method="Nelder-Mead", options=options)
            normalised[i] = x0 + factor @ result.x
            world[m] = normalised[i] @ to_world + origin
            evaluations[i] += cost.n_calls
            moved = True
        if not moved:
            break
    return evaluations
