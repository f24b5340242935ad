r"""RIP matching: where a log passes the model's RIPs, in the model's order (paper sections 2.1.1, 2.1.2, 2.2.1).

The first step of recognition (the paper: the model "can also be used in behaviour recognition",
sections 1 and 4; this subpackage is our reading of it):

1. ``place_rips``: put the model's RIPs in the log's scene at every sample time (section 2.2.1,
   ``ModelRip.locate``), since fiducials may move during a log (eq. 3).
2. ``match_costs`` / ``ordered_assignment`` / ``match_rips``: find where the trace passes the RIPs in
   the model's order -- a dynamic programme over sample indices (O(n_rips * n)) minimising the summed
   negative log-likelihood of the matches: an isotropic Gaussian of each RIP's spread mixed with a
   flat "missed" outcome, plus a weak prior on the RIP's normalised time (section 2.1.2).
3. ``refine_matches``: each match refined to the closest point of the trace within half a sample.

These functions are the rule, written step by step; ``ripcli.recognise.fast`` does the same for
every RIP at once.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import Demonstration
from ripcli.errors import DataError, NotApplicableError
from ripcli.model import BehaviourModel

SENSOR_RESOLUTION = 2.1e-5  # m per axis: the stylus's reading, 0.02 mm noise std and 0.02 mm encoder steps
#                             (sqrt(0.02^2 + 0.02^2 / 12) = 0.021 mm, ripcli.simulate.stylus)
OBSERVATION_STD = 0.0005    # m per axis: measurement uncertainty of a log's positions (anchor placement to a
#                             sample, encoder); scoring widens the segments' mixtures by it too. The floor
#                             of a RIP's tolerance: floored at SENSOR_RESOLUTION instead, LASA lost 4 of
#                             205 decisions (docs/design.md, "RIP tolerance")
TOLERANCE_CONFIDENCE = 0.99  # a RIP's tolerance: the one-sided 99 % upper bound of its spread (rip_tolerance)
FALLBACK_DEMONSTRATIONS = 2  # the count assumed for a model without calibration (the widest bound)
TIME_SPREAD_FLOOR = 0.03    # normalised time: the order prior never pins a RIP tighter than 3 % of the log
MATCH_CAP_SPREADS = 8.0     # beyond this the matcher treats a RIP as missed, wherever it is placed


@dataclass(frozen=True, eq=False)
class RipMatch:
    """Where the trace passes one RIP, in the model's order.

    rip : int                index into model.rips
    sample : int             index of the matched sample in the log
    time : float             s, where the trace passes closest to the RIP within half a sample of it
    normalised_time : float  time / log duration (section 2.1.2's measure)
    distance : float         m, from the trace at ``time`` to the RIP's position
    spreads : float          distance / the RIP's tolerance (``rip_tolerances``)
    log_likelihood : float   log N(x | rip, s^2/d I), s = the RIP's tolerance; x in m
    """

    rip: int
    sample: int
    time: float
    normalised_time: float
    distance: float
    spreads: float
    log_likelihood: float



def check_log(model: BehaviourModel, demo: Demonstration) -> None:
    """DataError unless the log has the model's dimensions, every fiducial it needs, and enough samples;
    NotApplicableError (a DataError) when the log is of another kind: dimensions or fiducials."""
    if not model.rips:
        raise DataError(f"model {model.name!r} has no RIPs, so nothing anchors its segments in a log; "
                        "re-run characterise.")
    if demo.n_dims != model.n_dims:
        raise NotApplicableError(f"log is {demo.n_dims}-D but model {model.name!r} is {model.n_dims}-D; "
                        "use a model learnt from logs of the same kind.")
    missing = [name for name in model.required_fiducials if name not in demo.fiducials]
    if missing:
        found = ", ".join(sorted(demo.fiducials)) or "none"
        raise NotApplicableError(f"log lacks fiducial(s) {', '.join(missing)} that model {model.name!r} needs; "
                        f"found {found} (record the scene with every object the model names).")
    points = [name for name in model.oriented_fiducials if not demo.fiducials[name].oriented]
    if points:
        raise NotApplicableError(f"log gives fiducial(s) {', '.join(points)} as a point only, but model {model.name!r} "
                        f"places RIPs in their own frame (record their orientation on /tf).")
    if demo.n_samples < len(model.rips):
        raise DataError(f"log has {demo.n_samples} samples, fewer than model {model.name!r}'s "
                        f"{len(model.rips)} RIPs; it cannot pass them in order.")


def place_rips(model: BehaviourModel, demo: Demonstration) -> FloatArray:
    """Each RIP's position at each sample time, shape (n_rips, n_samples, d), in m (section 2.2.1).

    Fiducial tracks are piecewise constant, so each RIP is located once per change of its fiducials
    (an "epoch") and the samples index into those positions.
    """
    check_log(model, demo)
    placed = np.empty((len(model.rips), demo.n_samples, demo.n_dims))
    for r, rip in enumerate(model.rips):
        tracks = [demo.fiducials[name] for name in rip.fiducials]
        if all(len(track.times) == 1 for track in tracks):  # fixed fiducials (the usual case): one epoch
            epochs = tracks[0].times[:1]
        else:
            epochs = np.unique(np.concatenate([track.times for track in tracks]))
        located = np.array([rip.locate({name: track.at(np.array([t]))[0]
                                        for name, track in zip(rip.fiducials, tracks, strict=True)},
                                       {name: track.orientation_at(np.array([t]))[0]
                                        for name, track in zip(rip.fiducials, tracks, strict=True)
                                        if track.oriented})
                            for t in epochs])
        index = np.clip(np.searchsorted(epochs, demo.times, side="right") - 1, 0, len(epochs) - 1)
        placed[r] = located[index]
    return placed


def demonstration_count(model: BehaviourModel) -> int:
    """How many demonstrations measured the model's RIPs: its calibration's training scores (one per
    demonstration, every RIP a tuple of one point from each), or FALLBACK_DEMONSTRATIONS without one."""
    return FALLBACK_DEMONSTRATIONS if model.calibration is None else len(model.calibration.training_scores)


def rip_tolerance(spread: float, n_demonstrations: int, n_dims: int, floor: float = OBSERVATION_STD) -> float:
    r"""m, the spread a RIP is scored with: the TOLERANCE_CONFIDENCE upper bound of the RMS distance of a
    new demonstration from the RIP, given the spread s its N demonstrations measured, floored at
    ``floor`` sqrt(d) (the RMS distance of a perfect repetition observed with per-axis std ``floor``:
    OBSERVATION_STD by default, SENSOR_RESOLUTION for the sensor alone).

    With the N points normal about the RIP, per axis variance sigma^2, N s^2 / sigma^2 is chi-square
    with d (N - 1) degrees of freedom (s^2 = eq. 5's variance, the mean squared distance to the tuple's
    mean), and a new point lies from that mean with E|x - mean|^2 = d sigma^2 (1 + 1/N). So

        tolerance = s sqrt(d (N + 1) / chi2_{1 - c}(d (N - 1))),  c = TOLERANCE_CONFIDENCE

    (e.g. 3.7 s from 3 demonstrations in 3-D, 2.3 s from 6 in 2-D, 1.6 s from 20): few demonstrations
    say little about the spread, and the RIP search keeps the tuple of least variance, so a kept
    spread is optimistic (docs/design.md, "RIP tolerance").
    """
    n = max(int(n_demonstrations), 2)
    dof = n_dims * (n - 1)
    bound = float(spread) * math.sqrt(n_dims * (n + 1) / chi_square_quantile(1.0 - TOLERANCE_CONFIDENCE, dof))
    return max(bound, floor * math.sqrt(n_dims))


def rip_tolerances(model: BehaviourModel) -> list[float]:
    """m, each RIP's ``rip_tolerance`` in model order."""
    n = demonstration_count(model)
    return [rip_tolerance(rip.spread, n, model.n_dims) for rip in model.rips]


def chi_square_cdf(x: float, dof: int) -> float:
    """P(X <= x) for chi-square with ``dof`` degrees of freedom: the regularised lower incomplete gamma
    P(dof/2, x/2) by its power series (Abramowitz and Stegun 6.5.29), which converges for every x."""
    if x <= 0.0:
        return 0.0
    a, half = 0.5 * dof, 0.5 * x
    term = total = 1.0 / a
    k = 1
    while term > 1e-17 * total:
        term *= half / (a + k)
        total += term
        k += 1
    return min(1.0, math.exp(a * math.log(half) - half - math.lgamma(a)) * total)


@functools.cache
def chi_square_quantile(probability: float, dof: int) -> float:
    """The ``probability`` quantile (0 < probability < 1) of chi-square with ``dof`` >= 1 degrees of freedom,
    by bisection on ``chi_square_cdf`` (our own, like calibration's Student's t: no scipy import)."""
    if not (0.0 < probability < 1.0) or int(dof) != dof or dof < 1:
        raise ValueError(f"need 0 < probability < 1 and an integer dof >= 1, got {probability!r}, {dof!r}.")
    low, high = 0.0, float(dof) + 1.0
    while chi_square_cdf(high, dof) < probability:
        low, high = high, 2.0 * high
    for _ in range(200):
        middle = 0.5 * (low + high)
        if middle in (low, high):
            break
        low, high = (middle, high) if chi_square_cdf(middle, dof) < probability else (low, middle)
    return high


def rip_log_density(distance: FloatArray, spread: float, n_dims: int) -> FloatArray:
    r"""log N(x | rip, (s^2 / d) I) from the distance |x - rip|, so that E|x - rip|^2 = s^2 (eq. 5)."""
    variance = spread**2 / n_dims
    return -0.5 * n_dims * np.log(2.0 * np.pi * variance) - 0.5 * np.asarray(distance) ** 2 / variance


def match_costs(model: BehaviourModel, demo: Demonstration,
                placed: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Cost of matching each RIP at each sample, and the distances, both shape (n_rips, n_samples).

    cost = softmin(d/2 (|x_i - rip_r(t_i)| / s_r)^2, d/2 MATCH_CAP_SPREADS^2)
           + 1/2 ((t_i / T - nt_r) / max(ts_r, TIME_SPREAD_FLOOR))^2

    The first term is -log N(x_i | rip_r, s_r^2/d I) up to a constant, mixed with a flat "missed" outcome
    (softmin(a, b) = -log(e^-a + e^-b)): a RIP the trace never comes near costs the same everywhere, so
    it cannot drag the RIPs after it out of place. The second is a prior from the RIP's normalised
    time (section 2.1.2) that breaks near-ties between passes of the same place and dwells, and places
    missed RIPs.
    """
    placed = place_rips(model, demo) if placed is None else placed
    distances = np.linalg.norm(demo.positions[None, :, :] - placed, axis=2)
    tau = demo.times / demo.duration
    cap = 0.5 * demo.n_dims * MATCH_CAP_SPREADS**2
    costs = np.empty_like(distances)
    for r, (rip, tolerance) in enumerate(zip(model.rips, rip_tolerances(model), strict=True)):
        spatial = 0.5 * demo.n_dims * (distances[r] / tolerance) ** 2
        time_spread = max(float(rip.time_spread), TIME_SPREAD_FLOOR)
        costs[r] = -np.logaddexp(-spatial, -cap) + 0.5 * ((tau - rip.normalised_time) / time_spread) ** 2
    return costs, distances


def ordered_assignment(costs: FloatArray) -> tuple[np.ndarray, float]:
    """Strictly increasing indices i_0 < i_1 < ... minimising sum_r costs[r, i_r]; O(n_rips * n).

    F_0 = costs_0 and F_r(i) = costs_r(i) + min_{j < i} F_{r-1}(j) (a running minimum per row). The
    optimum is traced back from the last row's minimum: i_r is where F_r is least before i_{r+1}
    (the latest such index on a tie), so no argmin is kept for every sample.
    Returns (indices, total cost). costs : (n_rips, n) with n >= n_rips.
    """
    costs = np.asarray(costs, dtype=np.float64)
    n_rips, n = costs.shape
    if n_rips == 0:
        return np.zeros(0, dtype=np.int64), 0.0
    if n < n_rips:
        raise ValueError(f"cannot place {n_rips} RIPs at strictly increasing indices among {n} samples.")
    totals = np.empty((n_rips, n))
    totals[0] = costs[0]
    for r in range(1, n_rips):
        totals[r, 0] = np.inf  # nothing strictly earlier
        np.add(costs[r, 1:], np.minimum.accumulate(totals[r - 1])[:-1], out=totals[r, 1:])
    indices = np.empty(n_rips, dtype=np.int64)
    end = n
    for r in range(n_rips - 1, -1, -1):
        end = indices[r] = end - 1 - int(np.argmin(totals[r, end - 1::-1]))
    return indices, float(costs[np.arange(n_rips), indices].sum())

def refine_matches(demo: Demonstration, placed: FloatArray,
                   matched: np.ndarray) -> tuple[FloatArray, FloatArray]:
    """Sub-sample anchors: where the trace passes closest to each RIP near its matched sample.

    The closest point of the polyline within half a sample of the match, as a fractional sample index
    u (shape (n_rips,)), with its distance to the RIP in m. Anchoring the pieces there instead of at
    the sample makes the cut, and so the normalisation, independent of the log's rate: a one-sample
    shift of an anchor at 100 Hz moves it ~1 mm, enough to change a segment's score by tens of nats
    under a mixture whose components are a fraction of a millimetre wide.
    Half a sample each way keeps the anchors in model order (the matches are strictly increasing).
    """
    u = np.asarray(matched, dtype=np.float64).copy()
    distances = np.empty(len(u))
    last = demo.n_samples - 1
    for r, i in enumerate(np.asarray(matched, dtype=np.int64)):
        target = placed[r, i]
        best_u = float(i)
        best = float(np.linalg.norm(demo.positions[i] - target))
        for neighbour in (i - 1, i + 1):
            if not 0 <= neighbour <= last:
                continue
            step = demo.positions[neighbour] - demo.positions[i]
            length2 = float(step @ step)
            if length2 == 0.0:
                continue
            fraction = float(np.clip((target - demo.positions[i]) @ step / length2, 0.0, 0.5))
            distance = float(np.linalg.norm(demo.positions[i] + fraction * step - target))
            if distance < best:
                best, best_u = distance, i + fraction * (neighbour - i)
        u[r], distances[r] = best_u, best
    return u, distances


def match_rips(model: BehaviourModel, demo: Demonstration) -> np.ndarray:
    """Sample index where the trace passes each RIP, shape (n_rips,), strictly increasing (model order)."""
    costs, _ = match_costs(model, demo)
    return ordered_assignment(costs)[0]
