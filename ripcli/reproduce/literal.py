"""Section 2.2.2 steps 2-3 by Nelder-Mead: the paper's search as written, and the robust variant's
searches near obstacles.

Core module. :func:`optimise_point` maximises p(x, T) and the mid-points' likelihood for one T
(literal: from the previous accepted point with scipy's default simplex, through
``scipy.optimize.minimize``; robust: seeded from the component optima and the GMR mean, a simplex in
whitened coordinates, by :func:`nelder_mead`, scipy's algorithm without its per-call overhead);
:func:`nelder_mead_step` adds the robust variant's reroute; :func:`sequential_points` is 2.2.2
(1)-(4) as written, one search per T.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from ripcli.core.arrays import FloatArray
from ripcli.reproduce.cost import Constraints, StepCost
from ripcli.reproduce.density import SegmentDensity
from ripcli.reproduce.values import (
    LITERAL,
    ROBUST,
    ReproductionConfig,
    SegmentPoints,
    choice_code,
    empty_points,
)

_MIN_RESPONSIBILITY = 1e-6  # components less responsible for T than this are not tried as seeds


@dataclass(frozen=True, eq=False)
class PointResult:
    """Verdict of one Nelder-Mead step: the point, its log p(x, T), nfev, success, constraint state."""

    x: FloatArray
    log_density: float
    n_evaluations: int
    converged: bool
    constrained: bool
    supported: bool  # the model supports T: its best component's peak at T clears L
    message: str = ""
    cost: float = float("nan")  # the step cost at x (StepCost, penalties included)


def _default_simplex(x0: FloatArray) -> FloatArray:
    """scipy's own initial simplex, made explicit: x0 and x0 with one coordinate scaled by 1.05."""
    simplex = np.tile(x0, (len(x0) + 1, 1))
    for i in range(len(x0)):
        simplex[i + 1, i] = x0[i] * 1.05 if x0[i] != 0 else 0.00025
    return simplex


@dataclass(frozen=True, eq=False)
class SimplexResult:
    """What :func:`nelder_mead` found: the best vertex, its cost, evaluations, and whether it converged."""

    x: FloatArray
    fun: float
    nfev: int
    nit: int
    success: bool
    message: str


def nelder_mead(cost: Callable[[FloatArray], float], simplex: FloatArray, *, xatol: float, fatol: float,
                maxiter: int, maxfev: int, values: FloatArray | None = None) -> SimplexResult:
    """Nelder-Mead (non-adaptive: reflection 1, expansion 2, contraction 1/2, shrink 1/2), move for move
    and stopping rule for stopping rule the algorithm of ``scipy.optimize.minimize(method="Nelder-Mead")``.

    Why our own: reproduction runs one small search per time T, most of which stop on the initial
    simplex (the robust seed is already near the optimum), and scipy's per-call set-up, argument
    wrapping and per-evaluation copies cost more than the search itself. ``values`` (if given) are the
    costs of the initial simplex's d + 1 vertices, computed by the caller in one batch (counted as d + 1
    evaluations); every later evaluation is one ``cost`` call. tests/test_reproduction.py checks that
    it returns scipy's point and evaluation count.
    """
    sim = np.array(simplex, dtype=np.float64)
    n = sim.shape[1]
    if values is not None and maxfev >= n + 1:
        fsim = np.array(values, dtype=np.float64)
        nfev = n + 1
    else:
        fsim = np.full(n + 1, np.inf)
        nfev = 0
        for k in range(min(n + 1, maxfev)):
            fsim[k] = cost(sim[k])
            nfev += 1
    order = np.argsort(fsim)
    sim, fsim = sim[order], fsim[order]
    iterations = 1

    def call(x: FloatArray) -> float:
        nonlocal nfev
        if nfev >= maxfev:
            raise _OutOfEvaluations
        nfev += 1
        return cost(x)

    while nfev < maxfev and iterations < maxiter:
        try:
            if np.max(np.abs(sim[1:] - sim[0])) <= xatol and np.max(np.abs(fsim[0] - fsim[1:])) <= fatol:
                break
            xbar = np.add.reduce(sim[:-1], 0) / n
            xr = 2.0 * xbar - sim[-1]
            fxr = call(xr)
            if fxr < fsim[0]:
                xe = 3.0 * xbar - 2.0 * sim[-1]
                fxe = call(xe)
                sim[-1], fsim[-1] = (xe, fxe) if fxe < fxr else (xr, fxr)
            elif fxr < fsim[-2]:
                sim[-1], fsim[-1] = xr, fxr
            else:
                shrink = False
                if fxr < fsim[-1]:
                    xc = 1.5 * xbar - 0.5 * sim[-1]
                    fxc = call(xc)
                    if fxc <= fxr:
                        sim[-1], fsim[-1] = xc, fxc
                    else:
                        shrink = True
                else:
                    xcc = 0.5 * xbar + 0.5 * sim[-1]
                    fxcc = call(xcc)
                    if fxcc < fsim[-1]:
                        sim[-1], fsim[-1] = xcc, fxcc
                    else:
                        shrink = True
                if shrink:
                    for j in range(1, n + 1):
                        sim[j] = sim[0] + 0.5 * (sim[j] - sim[0])
                        fsim[j] = call(sim[j])
            iterations += 1
        except _OutOfEvaluations:
            pass
        order = np.argsort(fsim)
        sim, fsim = sim[order], fsim[order]
    if nfev >= maxfev:
        success, message = False, "Maximum number of function evaluations has been exceeded."
    elif iterations >= maxiter:
        success, message = False, "Maximum number of iterations has been exceeded."
    else:
        success, message = True, "Optimization terminated successfully."
    return SimplexResult(x=sim[0].copy(), fun=float(np.min(fsim)), nfev=nfev, nit=iterations, success=success,
                         message=message)


class _OutOfEvaluations(Exception):
    """nelder_mead's evaluation budget is spent (scipy's _MaxFuncCallError)."""


def optimise_point(density: SegmentDensity, time: float, last: FloatArray | None, last_time: float,
                   config: ReproductionConfig, log_l: float, constraints: Constraints | None = None,
                   midpoint_weight: float = 1.0, from_previous: bool | None = None) -> PointResult:
    """Section 2.2.2 step 2: Nelder-Mead maximises p(x, T) and the mid-points' likelihood; step 3's test.

    The last accepted point ``last`` (at ``last_time``) is not changed. Seeding, simplex and
    tolerances follow ``config.variant`` (module docstring). A point is accepted when
    log p(x, T) >= log L; a point that an obstacle or curvature term moved is accepted when the
    model supports T at all (the peak of its best component at T clears L), so the path keeps the
    detour instead of skipping it and cutting through.
    """
    cost = StepCost(density, time, last, last_time, config.midpoints, constraints, midpoint_weight)
    d = density.n_dims
    as_written = config.variant == LITERAL and config.as_written
    if from_previous is None:
        from_previous = config.variant == LITERAL
    if as_written:
        x0 = np.zeros(d) if last is None else np.asarray(last, dtype=np.float64)
        factor = np.eye(d)
        options = {"xatol": 1e-4, "fatol": 1e-4, "maxiter": 200 * d, "maxfev": 200 * d,
                   "initial_simplex": _default_simplex(x0) - x0, "adaptive": False}
    elif from_previous and last is not None:
        # the paper's start (the previous point), the simplex in the whitened coordinates of the
        # component most responsible for T: its edges are standard deviations of the model, not 5 % of
        # a coordinate that is 0 at a RIP (scipy's default: 0.25 mm there, whatever the model's scale)
        x0 = np.asarray(last, dtype=np.float64)
        factor = density.conditional_cholesky[int(np.argmax(cost.responsibilities))]
        simplex = np.vstack([np.zeros(d), config.simplex_scale * np.eye(d)])
        start = cost.batch(x0 + simplex @ factor.T)
        options = {"xatol": 1e-2 * config.xatol, "fatol": 1e-2 * config.fatol, "maxiter": 2 * config.maxiter,
                   "maxfev": 4 * config.maxiter, "initial_simplex": simplex, "adaptive": False}
    else:
        h = cost.responsibilities
        active = np.flatnonzero(h >= _MIN_RESPONSIBILITY)
        seeds = np.vstack([cost.component_optima[active], h @ cost.conditional_means])
        owners = np.append(active, int(np.argmax(h)))
        # search in the chosen component's whitened coordinates, x = x0 + L w: the simplex and xatol
        # are then in standard deviations along every axis, whatever the frame's units. Without
        # obstacles every seed's initial simplex is costed in one batch (its first vertex is the seed
        # itself), so choosing the seed and starting the search take one product; an obstacle penalty
        # costs a distance query per point, so then the seeds first and the chosen simplex after
        simplex = np.vstack([np.zeros(d), config.simplex_scale * np.eye(d)])
        factors = density.conditional_cholesky[owners]
        if cost.constraints is None:
            vertices = seeds[:, None, :] + np.matmul(simplex, factors.transpose(0, 2, 1))  # (seeds, d + 1, d)
            values = cost.batch(vertices.reshape(-1, d)).reshape(len(seeds), d + 1)
            best = int(np.argmin(values[:, 0]))
            start = values[best]
        else:
            best = int(np.argmin(cost.batch(seeds)))
            start = cost.batch(seeds[best] + simplex @ factors[best].T)
        x0, factor = seeds[best], factors[best]
        options = {"xatol": config.xatol, "fatol": config.fatol, "maxiter": config.maxiter,
                   "maxfev": 2 * config.maxiter, "initial_simplex": simplex, "adaptive": False}

    def objective(w: FloatArray) -> float:
        return cost(x0 + factor @ w)

    if as_written:  # the paper's search, through scipy as it always was
        result = minimize(objective, np.zeros(d), method="Nelder-Mead", options=options)
        w, success, message, n_evaluations = result.x, result.success, result.message, cost.n_calls
    else:  # the same search without scipy's per-call overhead (nelder_mead's docstring)
        found = nelder_mead(objective, options["initial_simplex"], xatol=options["xatol"],
                            fatol=options["fatol"], maxiter=options["maxiter"], maxfev=options["maxfev"],
                            values=start)
        w, success, message, n_evaluations = found.x, found.success, found.message, found.nfev
    x = x0 + factor @ np.asarray(w, dtype=np.float64)
    constrained = cost.constraints is not None and cost.penalty(x) > 0.0
    return PointResult(x=x, log_density=cost.point_log_density(x), n_evaluations=n_evaluations,
                       converged=bool(success), constrained=constrained,
                       supported=cost.peak >= log_l, message=str(message), cost=float(cost(x)))


def accepts(point: PointResult, log_l: float) -> bool:
    return point.log_density >= log_l or (point.constrained and point.supported)


def nelder_mead_step(density: SegmentDensity, time: float, last: FloatArray | None, last_time: float,
                     config: ReproductionConfig, log_l: float,
                     constraints: Constraints | None) -> tuple[PointResult, int, bool]:
    """Section 2.2.2 steps 2-3 for one T by Nelder-Mead (:func:`optimise_point`), with the robust
    variant's reroute: (the point, evaluations spent, whether it left a faded route)."""
    point = optimise_point(density, time, last, last_time, config, log_l, constraints)
    evaluations = point.n_evaluations
    if config.variant == LITERAL and not config.as_written and not accepts(point, log_l) and point.supported \
            and last is not None:
        # step 3 skips the T where p(x, T) "can be negligible everywhere"; here it is not (the model
        # supports T): the search from the previous point stayed on a mode whose component's time
        # support has ended. Step 2 asks for "the most likely location": search again from the
        # component optima and the GMR mean, the mid-point term kept (docs/design.md)
        retry = optimise_point(density, time, last, last_time, config, log_l, constraints, from_previous=False)
        evaluations += retry.n_evaluations
        if accepts(retry, log_l):
            return retry, evaluations, True
        return point, evaluations, False
    if not accepts(point, log_l) and point.supported and last is not None and config.reroute \
            and config.variant == ROBUST:
        # the route the path is on has faded at this T while the model still supports T: leave it
        # for the best supported point rather than skip every remaining T (module docstring)
        # (the mid-points still keep the jump clear of obstacles; only their likelihood goes)
        retry = optimise_point(density, time, last, last_time, config, log_l, constraints, midpoint_weight=0.0)
        evaluations += retry.n_evaluations
        if accepts(retry, log_l):
            return retry, evaluations, True
    return point, evaluations, False


def sequential_points(density: SegmentDensity, grid: FloatArray, start_pin: FloatArray | None,
                       end_pin: FloatArray | None, config: ReproductionConfig, log_l: float,
                       constraints: Constraints | None) -> SegmentPoints:
    """Section 2.2.2 (1)-(4) as written: one Nelder-Mead search per T, each from the last accepted point."""
    n, d = len(grid), density.n_dims
    out = empty_points(n, d)
    last, last_time = None, 0.0
    for i, time in enumerate(grid):
        pin = start_pin if i == 0 else end_pin if i == n - 1 else None
        if pin is not None:
            out.normalised[i], out.accepted[i], out.pinned[i] = pin, True, True
            out.log_densities[i] = density.log_density(pin[None], np.array([time]))[0]
            out.choices[i] = choice_code("pin")
        else:
            point, evaluations, rerouted = nelder_mead_step(density, float(time), last, last_time, config, log_l,
                                                            constraints)
            out.normalised[i], out.log_densities[i], out.rerouted[i] = point.x, point.log_density, rerouted
            out.n_evaluations[i], out.converged[i], out.constrained[i] = evaluations, point.converged, point.constrained
            out.accepted[i] = accepts(point, log_l)
            out.choices[i] = choice_code("skipped" if not out.accepted[i] else "rerouted" if rerouted
                                         else "nelder-mead")
        if out.accepted[i]:
            last, last_time = out.normalised[i], float(time)
    return out
