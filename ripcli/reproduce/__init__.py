r"""Reproduction: the most likely path through a new scene (paper section 2.2 and section 3).

Core module: numpy and scipy only; no files, no printing, no clock. Reproduction makes no random
choice: the same model, scene and config give the same path, bit for bit.

The steps map onto named functions:

* 2.2.1 start and end points of the subtrajectories .... :func:`locate_rips` (``ModelRip.locate``)
* 2.2.2 (1)-(4) generation of a subtrajectory ........... :func:`generate_subtrajectory`; robust:
  :func:`robust_points` (all T at once, :func:`conditional_modes`), literal: one Nelder-Mead step
  per time T in :func:`optimise_point`; the threshold L in :func:`log_threshold`
* 2.2.2 "a low pass filter ... then a spline fit" ....... :func:`low_pass`, :func:`fit_spline`
* section 1's extra cost terms: obstacles as a potential with a clearance margin (in every
  step, :class:`StepCost`) and a minimum radius of curvature (:func:`relax_curvature`)
* the GMR mean path the paper argues against ............ :func:`gmr_path`
* execution on the simulated PD-controlled stylus ......... :func:`execute`

Frames. Every segment's mixture lives in the frame its training pieces were normalised to
(ripcli.characterise.segmentation): FULL maps the start RIP to the origin and the end RIP to (1, 0[, 0]);
TRANSLATE shifts the start RIP (or, without one, the end RIP) to the origin. Reproduction builds
the same map from the RIPs located in the new scene and inverts it, so the pinned normalised ends are
exactly the RIPs in the world.
An object-frame RIP is located at x_j + R_j offset with the scene's orientation of fiducial j, and
a segment between two RIPs in one object's frame is normalised in that frame (ripcli.core.frames);
a scene that gives such a fiducial only as a point is refused (``check_scene_orientations``).

Two variants (``ReproductionConfig.variant``):

* ``literal`` -- the paper as written: each Nelder-Mead search starts at the previous accepted point
  with scipy's default simplex (5 % of each coordinate), tolerances 1e-4, and accepts a point when
  p(x, T) > 1e-16 (section 3; an absolute density, so its meaning depends on the units).
* ``robust`` (default) -- every T of a segment at once (:func:`robust_points`): the modes of
  p(x, T) by a fixed-point iteration from every component's conditional mean and the GMR mean
  (:func:`conditional_modes`); the point at T is the GMR mean where it passes step 3's test, else
  the mode with the best step cost (log p plus the mid-point term from the last accepted point);
  Nelder-Mead (:func:`optimise_point`: seeds from the component optima and the GMR mean, a simplex
  in the best component's whitened coordinates) only where a point nears an obstacle or a step
  straddles a region below L. The threshold is relative: L is the density level below which
  ``threshold_quantile`` of the segment's own mixture's probability mass lies (1 %: outside the
  model's 99 % highest-density region; see :func:`log_threshold`). Rescaling the data rescales p
  and L alike.

When the route the path follows fades out at some T (its components' time support ends) while the
model still supports T elsewhere, the literal algorithm skips that T -- and every later one, since
the mid-points keep pulling towards the stale last point. The robust variant then searches once more
without the mid-point term and, if that point clears L, continues from it (``rerouted``): the path
changes route once instead of losing the rest of the segment.

Both variants optimise log p (a sum of logs for the mid-points), never p itself, so far from the
model the cost keeps its slope instead of underflowing to a flat zero.
"""

from __future__ import annotations

import functools
import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import special  # chi-square tails as scipy.stats.chi2 computes them, without loading scipy.stats
from scipy.interpolate import CubicSpline, PPoly
from scipy.optimize import brentq, minimize

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.demonstration import LARGE_EXTENT
from ripcli.core.frames import in_object_frame, rotation_matrix, unit_quaternions
from ripcli.core.normalisation import FULL, TRANSLATE, Normalisation, normalisation_between, piece_in_object_frame
from ripcli.core.obstacles import Obstacle, ObstacleField, as_obstacles
from ripcli.errors import DataError, InputError, RipcliWarning, SceneError
from ripcli.gmm import GaussianMixture, regress
from ripcli.model import BehaviourModel, SegmentModel
from ripcli.simulate.stylus import StylusParameters, StylusRun, simulate

ROBUST = "robust"
LITERAL = "literal"
GMR = "gmr"  # the variant label of :func:`gmr_path`'s result
VARIANTS = (ROBUST, LITERAL)

LOG_2PI = math.log(2.0 * math.pi)
_TINY = 1e-300  # a shifted density sum below this has underflowed: take the exact, slower path
_MIN_RESPONSIBILITY = 1e-6  # components less responsible for T than this are not tried as seeds
_MIN_FULL_LENGTH = 1e-9  # m: a FULL segment's RIPs closer than this cannot fix a direction
MAX_MIN_RADIUS = 1e6  # m, the largest scene (ripcli.io.scene.MAX_COORDINATE); 1e300 overflowed the penalty


@dataclass(frozen=True)
class ReproductionConfig:
    """Parameters of section 2.2.2 (defaults: the paper's section 3 where it gives them)."""

    points: int = 100                 # times T per segment, 0 .. duration inclusive (paper: 100)
    variant: str = ROBUST             # "robust" or "literal" (module docstring)
    threshold_quantile: float = 0.01  # robust: L leaves this fraction of the mixture's own mass below it
    literal_threshold: float = 1e-16  # literal: L as an absolute density (paper section 3)
    midpoints: int = 3                # mid-points between the last accepted point and x (2.2.2 step 2)
    blend: float = 0.15               # fraction of a segment over which the path bends onto its RIPs
    blend_max: float = 0.4            # s, but at most this long: the bend eases the stylus onto a RIP,
    #                                   it does not reshape a long segment's last second (docs/design.md)
    blend_reach: float = 1.5          # robust, FULL segments of one component: a bend lasts >= this many
    #                                   times as long as the free path stays behind its start RIP or past
    #                                   its end RIP along the chord (up to blend_max), so the path does
    #                                   not run back past a RIP (:func:`run_back_widths`; 0: off)
    ease: float = 0.15                # fraction of a segment over which the path slows into (out of) a
    #                                   RIP the demonstrations paused at (ease_into_pauses; 0: none)
    smoothing: float = 0.05           # s, low-pass kernel std (0: none): inside the stylus bandwidth, so
    #                                   the PD tip can follow the plan; in seconds, not steps of T, so a
    #                                   long segment is not smoothed wider (docs/design.md, Reproduction)
    min_radius: float | None = None   # m, least radius of curvature of the path (None: no term)
    clearance: float = 0.01           # m, margin kept from obstacles
    obstacle_weight: float = 1e4      # nats of cost at the obstacle surface (quadratic inside the margin)
    curvature_weight: float = 100.0   # nats of cost at curvature 2 / min_radius (quadratic above 1 / R)
    xatol: float = 0.1                # robust: Nelder-Mead position tolerance, in standard deviations
    fatol: float = 1e-2               # robust: Nelder-Mead cost tolerance, nats
    maxiter: int = 100                # robust: Nelder-Mead iteration cap per point
    simplex_scale: float = 0.1        # robust: initial simplex edge, in standard deviations
    reroute: bool = True              # robust: leave a faded route instead of skipping (module docstring)
    keep_mean: bool = True            # robust: the GMR mean where it is about as likely as the best mode
    #                                   (robust_points; False: always a mode, the 'squared' paths of 3.2)
    curvature_sweeps: int = 4         # with min_radius: relaxation sweeps over the points (relax_curvature)
    join_smoothing: float = 4.0       # robust: low-pass width (steps of T) over the joined path, through
    #                                   the RIPs the demonstrations did not pause at (smooth_through_rips)

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise InputError(f"variant must be one of {', '.join(VARIANTS)}, got {self.variant!r} "
                             f"(use --variant).")
        if int(self.points) != self.points or self.points < 2:
            raise InputError(f"points must be an integer >= 2, got {self.points} (use --points).")
        if not 0.0 < self.threshold_quantile < 1.0:
            raise InputError(f"threshold_quantile must be in (0, 1), got {self.threshold_quantile}.")
        if not self.literal_threshold > 0.0:
            raise InputError(f"literal_threshold must be positive, got {self.literal_threshold}.")
        if int(self.midpoints) != self.midpoints or self.midpoints < 0:
            raise InputError(f"midpoints must be an integer >= 0, got {self.midpoints}.")
        for name in ("blend", "ease"):  # fractions of a segment: the windows at its two ends must not overlap
            if not (0.0 <= getattr(self, name) <= 0.5):
                raise InputError(f"{name} must be within 0..0.5 (a fraction of each segment), "
                                 f"got {getattr(self, name)}.")
        for name in ("blend_max", "blend_reach", "smoothing", "join_smoothing"):  # 0 turns the step off
            if not (getattr(self, name) >= 0.0 and math.isfinite(getattr(self, name))):
                raise InputError(f"{name} must be >= 0, got {getattr(self, name)}.")
        if self.min_radius is not None and not (0.0 < self.min_radius <= MAX_MIN_RADIUS):
            raise InputError(f"min_radius must be within (0, {MAX_MIN_RADIUS:g}] m, got {self.min_radius} m "
                             f"(use --min-radius).")
        for name in ("clearance", "obstacle_weight", "curvature_weight", "xatol", "fatol", "simplex_scale"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise InputError(f"{name} must be positive, got {value}.")
        if int(self.maxiter) != self.maxiter or self.maxiter < 1:
            raise InputError(f"maxiter must be an integer >= 1, got {self.maxiter}.")


# --------------------------------------------------------------------------------------------------
# Values
# --------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SegmentPoints:
    """Section 2.2.2's points of one segment before filtering (the per-T fields of :class:`SegmentPath`)."""

    normalised: FloatArray
    log_densities: FloatArray
    accepted: np.ndarray
    pinned: np.ndarray
    constrained: np.ndarray
    rerouted: np.ndarray
    n_evaluations: np.ndarray
    converged: np.ndarray


@dataclass(frozen=True, eq=False)
class SegmentPath(SegmentPoints):
    """One segment's generated subtrajectory (section 2.2.2) and how it was found: its points
    (the :class:`SegmentPoints` fields) and what filtering made of them.

    index : int                           position in the model's segments
    start_time : float                    s, global time of T = 0
    duration : float                      s, the segment's mean duration (T_end)
    normalisation : Normalisation         world <-> normalised map built from the located RIPs
    grid : ndarray of shape (p,)          s, the times T of section 2.2.2 (relative to start_time)
    normalised : ndarray of shape (p, d)  each T's point in the normalised frame (pins at pinned ends;
                                          rejected points kept for diagnosis)
    log_densities : ndarray of shape (p,) log p(x, T) at each point (model units)
    accepted : ndarray of shape (p,) bool the point became a knot (pins always; step 3 otherwise)
    pinned : ndarray of shape (p,) bool   the point is a RIP, not optimised
    constrained : ndarray of shape (p,) bool  an obstacle or curvature term was active at the optimum
    rerouted : ndarray of shape (p,) bool     robust: the point left a faded route (searched without
                                              the mid-point term after failing step 3 with it)
    n_evaluations : ndarray of shape (p,) int  cost evaluations (nfev) per point, 0 for pins
    converged : ndarray of shape (p,) bool     Nelder-Mead's success flag (True for pins)
    log_threshold : float                 log L of step 3
    knot_times : ndarray of shape (q,)    s, global times of this segment's knots
    knots : ndarray of shape (q, d)       m, the accepted, filtered knots in the world
    """

    index: int
    start_time: float
    duration: float
    normalisation: Normalisation
    grid: FloatArray
    log_threshold: float
    knot_times: FloatArray
    knots: FloatArray

    def __post_init__(self) -> None:
        for name in ("grid", "log_densities", "knot_times"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), ndim=1, name=name))
        for name in ("normalised", "knots"):
            object.__setattr__(self, name, frozen_array(getattr(self, name), ndim=2, name=name))
        for name, dtype in (("accepted", bool), ("pinned", bool), ("constrained", bool), ("rerouted", bool),
                            ("n_evaluations", np.int64), ("converged", bool)):
            array = np.array(getattr(self, name), dtype=dtype)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_accepted(self) -> int:
        """Optimised points that passed step 3 (pins not counted)."""
        return int(np.count_nonzero(self.accepted & ~self.pinned))

    @property
    def n_skipped(self) -> int:
        """Times T skipped by step 3."""
        return int(np.count_nonzero(~self.accepted))

    @property
    def total_evaluations(self) -> int:
        return int(self.n_evaluations.sum())


@dataclass(frozen=True, eq=False)
class Reproduction:
    """A reproduced behaviour: the knots, the spline through them, and the per-segment record.

    times : ndarray of shape (n,)           s, knot times from 0, strictly increasing
    positions : ndarray of shape (n, d)     m, knots in the world (every RIP among them)
    spline : scipy.interpolate.PPoly  the path: cubic, at rest at both ends and at pausing RIPs;
                                            ``spline.x`` breakpoints (n,), ``spline.c`` (4, n-1, d)
                                            with p(t) = sum_k c[k, i] (t - x[i])^(3-k) on piece i
    segments : tuple of SegmentPath
    rip_positions : ndarray of shape (n_rips, d)  m, the located RIPs (section 2.2.1)
    rip_times : ndarray of shape (n_rips,)        s, when the path passes each RIP
    variant : str                           "robust", "literal" or "gmr"
    min_clearance : float or None           m, least signed distance of the spline (sampled at 1 kHz)
                                            to an obstacle; None without obstacles
    config : ReproductionConfig             the parameters used
    """

    times: FloatArray
    positions: FloatArray
    spline: PPoly
    segments: tuple[SegmentPath, ...]
    rip_positions: FloatArray
    rip_times: FloatArray
    variant: str
    min_clearance: float | None = None
    config: ReproductionConfig = field(default_factory=ReproductionConfig)

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", frozen_array(self.times, ndim=1, name="times"))
        object.__setattr__(self, "positions", frozen_array(self.positions, ndim=2, name="positions"))
        object.__setattr__(self, "rip_positions",
                           frozen_array(self.rip_positions, ndim=2, name="rip_positions"))
        object.__setattr__(self, "rip_times", frozen_array(self.rip_times, ndim=1, name="rip_times"))
        object.__setattr__(self, "segments", tuple(self.segments))

    @property
    def duration(self) -> float:
        """s, time of the last knot."""
        return float(self.times[-1])

    @property
    def n_dims(self) -> int:
        return int(self.positions.shape[1])

    @property
    def total_evaluations(self) -> int:
        return sum(segment.total_evaluations for segment in self.segments)

    def sample(self, rate: float) -> tuple[FloatArray, FloatArray]:
        """The spline at ``rate`` Hz from t = 0 (k / rate <= duration), times (m,) s and positions (m, d)."""
        return sample_spline(self.spline, self.duration, rate)


def sample_spline(spline: PPoly, duration: float, rate: float) -> tuple[FloatArray, FloatArray]:
    """A spline at t = k / rate for k = 0 .. floor(duration * rate), with the last knot appended."""
    if not (rate > 0 and math.isfinite(rate)):
        raise InputError(f"sample rate must be positive, got {rate} Hz (use --rate).")
    n = int(math.floor(duration * rate + 1e-9)) + 1
    times = np.arange(n) / rate
    if duration - times[-1] > 1e-9:
        times = np.append(times, duration)  # end exactly at the last RIP / point
    return times, spline(times)


# --------------------------------------------------------------------------------------------------
# Scene checks and 2.2.1
# --------------------------------------------------------------------------------------------------


def check_scene_fiducials(model: BehaviourModel, fiducials: Mapping[str, FloatArray], *,
                          source: str = "scene", warn: bool = True) -> dict[str, FloatArray]:
    """The scene's fiducials the model can use, as (d,) float arrays; SceneError if it cannot.

    Missing required fiducials (all named), a wrong dimension or a non-finite coordinate are errors;
    fiducials the model has never seen are warned about (RipcliWarning, with ``warn``) and ignored, and
    so are fiducials spread over more than LARGE_EXTENT m (a scene given in mm).
    """
    missing = [name for name in model.required_fiducials if name not in fiducials]
    if missing:
        raise SceneError(f"{source}: missing fiducial(s) {', '.join(missing)} that the model needs "
                         f"(the model uses {', '.join(model.required_fiducials)}).")
    unknown = sorted(name for name in fiducials if name not in model.fiducials)
    if unknown and warn:
        warnings.warn(f"{source}: ignoring fiducial(s) {', '.join(unknown)} unknown to the model "
                      f"(it knows {', '.join(model.fiducials)}).", RipcliWarning, stacklevel=2)
    checked: dict[str, FloatArray] = {}
    for name, value in fiducials.items():
        if name in unknown:
            continue
        point = np.asarray(value, dtype=np.float64)
        if point.shape != (model.n_dims,):
            raise SceneError(f"{source}: fiducial {name!r} has {point.size} coordinate(s); the model is "
                             f"{model.n_dims}-D (give {model.n_dims} numbers).")
        if not np.all(np.isfinite(point)):
            raise SceneError(f"{source}: fiducial {name!r} has a non-finite coordinate {point.tolist()}.")
        checked[name] = point
    extent = float(np.ptp(np.array(list(checked.values())), axis=0).max()) if len(checked) > 1 else 0.0
    if extent > LARGE_EXTENT and warn:  # as record replay warns of a trace: scenes are in metres
        warnings.warn(f"{source}: the fiducials span {extent:.4g} m - is the scene in mm? (scenes are in metres)",
                      RipcliWarning, stacklevel=2)
    for i, rip in enumerate(model.rips):
        if len(rip.fiducials) == 2:
            a, b = rip.fiducials
            if np.linalg.norm(checked[a] - checked[b]) < 1e-9:
                raise SceneError(f"{source}: fiducials {a} and {b} coincide; RIP {i} ({rip.label}) lies on the "
                                 f"line through them, so they must be apart.")
    return checked


def check_scene_orientations(model: BehaviourModel, orientations: Mapping[str, FloatArray] | None, *,
                              source: str = "scene") -> dict[str, FloatArray]:
    """The scene's quaternions (x, y, z, w), normalised; SceneError naming every fiducial the model
    needs oriented (its object-frame RIPs') that the scene gives only as a point, or a bad quaternion."""
    given = dict(orientations or {})
    missing = [name for name in model.oriented_fiducials if name not in given]
    if missing:
        raise SceneError(f"{source}: fiducial(s) {', '.join(missing)} given as a point only, but the model "
                         f"places RIPs in their own frame - give {{\"position\": [...], \"orientation\": "
                         f"[qx, qy, qz, qw]}} for {', '.join(missing)}.")
    checked = {}
    for name, value in given.items():
        try:
            checked[name] = unit_quaternions(np.asarray(value, dtype=np.float64).reshape(1, -1))[0]
        except ValueError as exc:
            raise SceneError(f"{source}: fiducial {name!r}: {exc}") from exc
    return checked


def locate_rips(model: BehaviourModel, fiducials: Mapping[str, FloatArray],
                orientations: Mapping[str, FloatArray] | None = None) -> FloatArray:
    """The most likely position of every RIP in the new scene (section 2.2.1), shape (n_rips, d), m;
    object-frame RIPs turn with their fiducial's orientation."""
    if not model.rips:
        return np.zeros((0, model.n_dims))
    return np.array([rip.locate(fiducials, orientations) for rip in model.rips], dtype=np.float64)


def segment_rotations(model: BehaviourModel,
                      orientations: Mapping[str, FloatArray] | None) -> list[FloatArray | None]:
    """Per segment, R_j (object -> world) of the object it is normalised in (None: the world's axes)."""
    out: list[FloatArray | None] = []
    for segment in model.segments:
        frame = model.segment_frame(segment)
        out.append(None if frame is None else rotation_matrix((orientations or {})[frame], model.n_dims))
    return out


def segment_normalisation(segment: SegmentModel, rip_positions: FloatArray,
                          rotation: FloatArray | None = None) -> Normalisation:
    """The normalisation of segment ``segment`` in the new scene: section 2.1.3 with the located RIPs.

    FULL: start RIP -> origin, end RIP -> (1, 0[, 0]). TRANSLATE: shifted to the start RIP, or to the
    end RIP when the segment has no start RIP (as ripcli.characterise.segmentation anchored the training pieces).
    ``rotation``: the segment is in an object's frame (both ends are RIPs in it), R_j of that object
    in the scene (ripcli.core.normalisation.piece_in_object_frame).
    """
    start = None if segment.start_rip is None else rip_positions[segment.start_rip]
    end = None if segment.end_rip is None else rip_positions[segment.end_rip]
    if segment.kind == FULL:
        if start is None or end is None:
            raise DataError("a FULL segment needs a RIP at both ends; the model file is inconsistent.")
        length = float(np.linalg.norm(end - start))
        if length < _MIN_FULL_LENGTH:
            raise DataError(f"RIPs {segment.start_rip} and {segment.end_rip} coincide in this scene "
                            f"({length:.3g} m apart) but the model's segment between them needs a direction "
                            f"(move the fiducials apart).")
        if rotation is not None:  # the same map in the object's axes (ripcli.core.frames)
            return in_object_frame(normalisation_between, start, end, rotation, min_length=0.0,
                                   reference=segment.reference)
        return normalisation_between(start, end, min_length=0.0, reference=segment.reference)
    anchor = start if start is not None else end
    if rotation is not None and start is not None:
        return piece_in_object_frame(TRANSLATE, start, end, rotation)
    return normalisation_between(anchor, None)


def _pins(segment: SegmentModel, normalisation: Normalisation,
          rip_positions: FloatArray) -> tuple[FloatArray | None, FloatArray | None]:
    """The normalised positions of the segment's RIPs: its fixed start and end (None: free)."""
    def at(rip: int | None) -> FloatArray | None:
        return None if rip is None else normalisation.apply(rip_positions[rip][None])[0]

    start, end = at(segment.start_rip), at(segment.end_rip)
    if segment.kind == FULL:  # exact, not rounded through the map
        d = len(normalisation.origin)
        start, end = np.zeros(d), np.eye(d)[0]
    elif segment.kind == TRANSLATE and start is not None:
        start = np.zeros(len(normalisation.origin))
    elif end is not None:
        end = np.zeros(len(normalisation.origin))
    return start, end


# --------------------------------------------------------------------------------------------------
# The density p(x, T) of one segment, fast
# --------------------------------------------------------------------------------------------------


_ONE = np.ones(1)


@dataclass(frozen=True, eq=False)
class _Stencil:
    """Mid-point fractions s_n (the point itself first, s = 1), their weights and derived constants."""

    fractions: FloatArray        # (n,)
    weights: FloatArray          # (n,) 1 for the point, midpoint_weight / m for each mid-point
    complement: FloatArray       # (n, 1, 1) 1 - s_n
    minus_fractions: FloatArray  # (n, 1, 1) -s_n
    quadratic: FloatArray        # (n, K, d*d + d + 1), -s_n^2 / 2 vec(C_k^{-1}) then zeros
    inverse_curvature: float     # 1 / sum_n w_n s_n^2

    @classmethod
    def of(cls, density: SegmentDensity, midpoints: int, midpoint_weight: float = 1.0) -> _Stencil:
        fractions = np.concatenate([[1.0], np.arange(1, midpoints + 1) / (midpoints + 1)])
        weights = np.concatenate([[1.0], np.full(midpoints, midpoint_weight / max(midpoints, 1))])
        d, k = density.n_dims, density.n_components
        quadratic = np.zeros((len(fractions), k, d * d + d + 1))
        quadratic[:, :, : d * d] = (-0.5 * fractions**2)[:, None, None] * density.precisions_flat
        return cls(fractions, weights, (1.0 - fractions)[:, None, None], -fractions[:, None, None],
                   quadratic, 1.0 / float(weights @ fractions**2))


class SegmentDensity:
    r"""p(x, T) of a segment's mixture over (t, x), rearranged for fixed times.

    With the time block separated, component k factors as
    w_k N(T | m_k, s_k) N(x | mu_k + g_k (T - m_k), C_k), with gain g_k = Sigma_k^{xt} / s_k and the
    conditional covariance C_k = Sigma_k^{xx} - Sigma_k^{xt} Sigma_k^{tx} / s_k independent of T. Its
    Cholesky factor and inverse are computed once per segment, so a time slice costs a few
    multiply-adds and a point's log-density one triangular product per component.
    """

    def __init__(self, mixture: GaussianMixture) -> None:
        means, covs = mixture.means, mixture.covariances
        self.mixture = mixture
        self.n_components, self.n_dims = means.shape[0], means.shape[1] - 1
        with np.errstate(divide="ignore"):
            self.log_weights = np.log(mixture.weights)
        self.time_means = means[:, 0].copy()
        self.time_variances = covs[:, 0, 0].copy()
        self.gains = covs[:, 1:, 0] / self.time_variances[:, None]              # (K, d)
        self.space_means = means[:, 1:].copy()                                   # (K, d)
        conditional = covs[:, 1:, 1:] - self.gains[:, :, None] * covs[:, None, 0, 1:]
        conditional = 0.5 * (conditional + conditional.transpose(0, 2, 1))
        self.conditional_covariances = conditional                               # (K, d, d) C_k
        self.conditional_cholesky = np.linalg.cholesky(conditional)             # (K, d, d) lower
        eye = np.broadcast_to(np.eye(self.n_dims), conditional.shape)
        self.precision_cholesky = np.linalg.solve(self.conditional_cholesky, eye)  # L_k^{-1}
        self.precision_cholesky_t = np.ascontiguousarray(self.precision_cholesky.transpose(0, 2, 1))
        self.precisions = np.matmul(self.precision_cholesky_t, self.precision_cholesky)   # C_k^{-1}
        self.precisions_flat = self.precisions.reshape(self.n_components, -1)
        self.conditional_std_min = np.sqrt(np.linalg.eigvalsh(conditional)[:, 0])   # (K,)
        log_det = np.log(np.diagonal(self.conditional_cholesky, axis1=1, axis2=2)).sum(axis=1)
        self.log_space_norm = -0.5 * self.n_dims * LOG_2PI - log_det
        self.log_time_norm = -0.5 * (LOG_2PI + np.log(self.time_variances))
        self._stencils: dict[tuple[int, float], _Stencil] = {}

    def stencil(self, midpoints: int, midpoint_weight: float = 1.0) -> _Stencil:
        """The x-independent parts of a step cost with ``midpoints`` mid-points (cached)."""
        key = (midpoints, midpoint_weight)
        cached = self._stencils.get(key)
        if cached is None:
            cached = self._stencils[key] = _Stencil.of(self, midpoints, midpoint_weight)
        return cached

    def slices(self, times: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Per time and component: conditional means (n, K, d) and log offsets (n, K).

        The offset is log w_k + log N(T | m_k, s_k) + log of C_k's normaliser, so that
        log p(x, T) = logsumexp_k (offset - 1/2 ||L_k^{-1}(x - mean)||^2).
        """
        dt = np.asarray(times, dtype=np.float64)[:, None] - self.time_means[None, :]
        means = self.space_means[None, :, :] + dt[:, :, None] * self.gains[None, :, :]
        offsets = (self.log_weights + self.log_time_norm + self.log_space_norm
                   - 0.5 * dt**2 / self.time_variances)
        return means, offsets

    def log_density(self, points: FloatArray, times: FloatArray) -> FloatArray:
        """log p(x_j, T_j) for paired rows, shape (n,): exact, any distance from the model."""
        means, offsets = self.slices(times)
        diff = np.asarray(points, dtype=np.float64)[:, None, :] - means
        white = np.einsum("kij,nkj->nki", self.precision_cholesky, diff)
        values = offsets - 0.5 * np.einsum("nki,nki->nk", white, white)
        peak = values.max(axis=1)
        peak = np.where(np.isfinite(peak), peak, 0.0)
        return peak + np.log(np.exp(values - peak[:, None]).sum(axis=1))

    def responsibilities(self, time: float) -> FloatArray:
        """How much each component owns time T, h_k(T) summing to 1, shape (K,)."""
        dt = time - self.time_means
        log_h = self.log_weights + self.log_time_norm - 0.5 * dt**2 / self.time_variances
        log_h -= log_h.max()
        h = np.exp(log_h)
        return h / h.sum()


@functools.lru_cache(maxsize=256)
def segment_density(mixture: GaussianMixture) -> SegmentDensity:
    """The SegmentDensity of a model's mixture, built once per mixture object (identity; the cache holds
    the last 256): replanning with one model in scene after scene repeats none of its factorisations."""
    return SegmentDensity(mixture)


@functools.lru_cache(maxsize=256)
def _robust_log_threshold(density: SegmentDensity, quantile: float) -> float:
    return _mass_level(density.mixture, quantile)


def log_threshold(density: SegmentDensity, config: ReproductionConfig) -> float:
    r"""log L of section 2.2.2 step 3 for one segment.

    literal: log of the paper's absolute 1e-16. robust: the level l at which the mixture itself puts
    ``threshold_quantile`` of its mass below density e^l, taking each component alone:
    a draw from component k has log w_k N(x | mu_k, Sigma_k) = a_k - chi^2_D / 2 with
    a_k = log w_k - (D log 2 pi + log det Sigma_k) / 2, so l solves
    sum_k w_k P(chi^2_D > 2 (a_k - l)) = threshold_quantile. Overlapping components only raise the
    density of their draws, so this l is at or below the mixture's exact quantile (slightly lenient).
    No random draws: the level is a property of the model, in its own units.
    """
    if config.variant == LITERAL:
        return math.log(config.literal_threshold)
    return _robust_log_threshold(density, config.threshold_quantile)


def _mass_level(mixture: GaussianMixture, q: float) -> float:
    """The robust log L of :func:`log_threshold` for ``mixture`` and quantile ``q``."""
    n_features = mixture.n_features
    with np.errstate(divide="ignore"):
        peaks = np.log(mixture.weights) - 0.5 * (n_features * LOG_2PI + mixture.log_determinants)
    keep = mixture.weights > 0
    weights, peaks = mixture.weights[keep], peaks[keep]

    def mass_below(level: float) -> float:
        return float(weights @ special.chdtrc(n_features, 2.0 * np.maximum(peaks - level, 0.0))) - q

    low = float(peaks.min() - 0.5 * special.chdtri(n_features, q * weights.min())) - 1.0
    high = float(peaks.max())
    return float(brentq(mass_below, low, high, xtol=1e-6))


# --------------------------------------------------------------------------------------------------
# One step of 2.2.2
# --------------------------------------------------------------------------------------------------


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
        with np.errstate(divide="ignore"):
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
    evaluations); every later evaluation is one ``cost`` call. tests/reproduce/test_reproduction.py checks that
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
                   midpoint_weight: float = 1.0) -> PointResult:
    """Section 2.2.2 step 2: Nelder-Mead maximises p(x, T) and the mid-points' likelihood; step 3's test.

    The last accepted point ``last`` (at ``last_time``) is not changed. Seeding, simplex and
    tolerances follow ``config.variant`` (module docstring). A point is accepted when
    log p(x, T) >= log L; a point that an obstacle or curvature term moved is accepted when the
    model supports T at all (the peak of its best component at T clears L), so the path keeps the
    detour instead of skipping it and cutting through.
    """
    cost = StepCost(density, time, last, last_time, config.midpoints, constraints, midpoint_weight)
    d = density.n_dims
    if config.variant == LITERAL:
        x0 = np.zeros(d) if last is None else np.asarray(last, dtype=np.float64)
        factor = np.eye(d)
        options = {"xatol": 1e-4, "fatol": 1e-4, "maxiter": 200 * d, "maxfev": 200 * d,
                   "initial_simplex": _default_simplex(x0) - x0, "adaptive": False}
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

    if config.variant == LITERAL:  # the paper's search, through scipy as it always was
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
                       supported=cost.peak >= log_l, message=str(message))


def _accept(point: PointResult, log_l: float) -> bool:
    return point.log_density >= log_l or (point.constrained and point.supported)


# --------------------------------------------------------------------------------------------------
# The robust step for every time of a segment at once
# --------------------------------------------------------------------------------------------------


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
    conditional mean, in one step (and stops there: the map no longer depends on x). ``seeds``
    (n, S, d): S starts per time. A point stops when its step is below ``xtol`` times the smallest
    conditional standard deviation, or after ``maxiter`` steps.
    """
    times = np.asarray(times, dtype=np.float64)
    points = np.array(seeds, dtype=np.float64)
    n, s, d = points.shape
    means, offsets = density.slices(times)                                      # (n, K, d), (n, K)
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
        if density.n_components == 1:  # r = 1 exactly: the map is constant, its first value is the mode
            converged[active] = True
            break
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


def nelder_mead_step(density: SegmentDensity, time: float, last: FloatArray | None, last_time: float,
                     config: ReproductionConfig, log_l: float,
                     constraints: Constraints | None) -> tuple[PointResult, int, bool]:
    """Section 2.2.2 steps 2-3 for one T by Nelder-Mead (:func:`optimise_point`), with the robust
    variant's reroute: (the point, evaluations spent, whether it left a faded route)."""
    point = optimise_point(density, time, last, last_time, config, log_l, constraints)
    evaluations = point.n_evaluations
    if not _accept(point, log_l) and point.supported and last is not None and config.reroute \
            and config.variant == ROBUST:
        # the route the path is on has faded at this T while the model still supports T: leave it
        # for the best supported point rather than skip every remaining T (module docstring)
        # (the mid-points still keep the jump clear of obstacles; only their likelihood goes)
        retry = optimise_point(density, time, last, last_time, config, log_l, constraints, midpoint_weight=0.0)
        evaluations += retry.n_evaluations
        if _accept(retry, log_l):
            return retry, evaluations, True
    return point, evaluations, False


def _sequential_points(density: SegmentDensity, grid: FloatArray, start_pin: FloatArray | None,
                       end_pin: FloatArray | None, config: ReproductionConfig, log_l: float,
                       constraints: Constraints | None) -> SegmentPoints:
    """Section 2.2.2 (1)-(4) as written: one Nelder-Mead search per T, each from the last accepted point."""
    n, d = len(grid), density.n_dims
    out = _empty_points(n, d)
    last, last_time = None, 0.0
    for i, time in enumerate(grid):
        pin = start_pin if i == 0 else end_pin if i == n - 1 else None
        if pin is not None:
            out.normalised[i], out.accepted[i], out.pinned[i] = pin, True, True
            out.log_densities[i] = density.log_density(pin[None], np.array([time]))[0]
        else:
            point, evaluations, rerouted = nelder_mead_step(density, float(time), last, last_time, config, log_l,
                                                            constraints)
            out.normalised[i], out.log_densities[i], out.rerouted[i] = point.x, point.log_density, rerouted
            out.n_evaluations[i], out.converged[i], out.constrained[i] = evaluations, point.converged, point.constrained
            out.accepted[i] = _accept(point, log_l)
        if out.accepted[i]:
            last, last_time = out.normalised[i], float(time)
    return out


def _empty_points(n: int, d: int) -> SegmentPoints:
    return SegmentPoints(normalised=np.zeros((n, d)), log_densities=np.zeros(n),
                         accepted=np.zeros(n, dtype=bool), pinned=np.zeros(n, dtype=bool),
                         constrained=np.zeros(n, dtype=bool), rerouted=np.zeros(n, dtype=bool),
                         n_evaluations=np.zeros(n, dtype=np.int64), converged=np.ones(n, dtype=bool))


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

    * the GMR mean, when ``keep_mean`` and it passes step 3's own test (log p(x, T) >= log L): where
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
    search = distinct_modes(density, conditional_modes(density, grid, np.concatenate([means, gmr[:, None]], axis=1)))
    candidates = np.concatenate([search.points, gmr[:, None]], axis=1)             # (n, C, d), GMR mean last
    values = np.concatenate([search.log_densities, density.log_density(gmr, grid)[:, None]], axis=1)
    fixed_converged = np.concatenate([search.converged, np.ones((n, 1), dtype=bool)], axis=1)
    out = _empty_points(n, d)
    at = [i for i, pin in ((0, start_pin), (n - 1, end_pin)) if pin is not None]
    if at:  # both pins' densities in one call
        pins = np.array([pin for pin in (start_pin, end_pin) if pin is not None])
        candidates[at], out.pinned[at] = pins[:, None, :], True
        values[at] = density.log_density(pins, grid[at])[:, None]
    mean_kept = np.zeros(n, dtype=bool)
    if config.keep_mean:
        mean_kept = values[:, -1] >= log_l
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
            out.accepted[i] = _accept(point, log_l)
            if out.accepted[i]:
                last = (i, -1)
            continue
        out.normalised[i], out.log_densities[i], out.accepted[i] = candidates[i, c], values[i, c], ok
        out.converged[i] = fixed_converged[i, c]
        if ok:
            last = (i, c)
    return out


# --------------------------------------------------------------------------------------------------
# A whole subtrajectory, filtering, spline
# --------------------------------------------------------------------------------------------------


def generate_subtrajectory(segment: SegmentModel, index: int, start_time: float, rip_positions: FloatArray,
                           config: ReproductionConfig, *,
                           field: ObstacleField | None = None, rotation: FloatArray | None = None) -> SegmentPath:
    """Section 2.2.2 (1)-(4) for one segment, then the low-pass filter, in the new scene.

    T runs over ``config.points`` equal steps from 0 to the segment's mean duration. A RIP end is
    pinned (normalised origin, and (1, 0[, 0]) for FULL) and not optimised. With ``min_radius`` the
    accepted points are then relaxed by :func:`relax_curvature`.
    """
    density = segment_density(segment.mixture)
    normalisation = segment_normalisation(segment, rip_positions, rotation)
    start_pin, end_pin = _pins(segment, normalisation, rip_positions)
    log_l = log_threshold(density, config)
    grid = np.linspace(0.0, float(segment.duration_mean), int(config.points))
    scale = np.ones(density.n_dims)
    scale[0] = normalisation.length
    to_world = scale[:, None] * normalisation.rotation  # world = p_n @ to_world + origin

    constraints = None
    if field is not None:
        constraints = Constraints(field=field, to_world=to_world, origin=normalisation.origin,
                                  clearance=config.clearance, obstacle_weight=config.obstacle_weight)
    points = (robust_points if config.variant == ROBUST else _sequential_points)(
        density, grid, start_pin, end_pin, config, log_l, constraints)
    n = len(grid)
    normalised, log_densities, accepted = points.normalised, points.log_densities, points.accepted
    pinned = points.pinned
    constrained, rerouted, evaluations, converged = (points.constrained, points.rerouted, points.n_evaluations,
                                                     points.converged)
    if np.count_nonzero(accepted) < 2:
        raise DataError(f"segment {index}: only {np.count_nonzero(accepted)} of {n} points cleared the "
                        f"likelihood threshold; the model gives this scene no path (try --variant robust "
                        f"or more --points).")
    if config.variant == ROBUST and config.blend > 0.0:
        width = min(config.blend * float(segment.duration_mean), config.blend_max)
        widths = (width, width)
        if segment.kind == FULL and segment.mixture.n_components == 1 and config.blend_reach > 0.0:
            widths = run_back_widths(density, grid, normalised, accepted & ~pinned, width, config.blend_reach,
                                     log_l, config.blend_max)
        blend_to_pins(grid, normalised, accepted, pinned, widths)
    if config.min_radius is not None:
        evaluations += relax_curvature(density, grid, normalised, accepted, pinned, to_world,
                                       normalisation.origin, config, field)
        log_densities = density.log_density(normalised, grid)
        constrained |= accepted & ~pinned & (log_densities < log_l)
    times = grid[accepted]
    world = normalisation.invert(normalised[accepted])
    width = config.smoothing
    if config.min_radius is not None and len(times) > 1:
        # the relaxation bends the path at the chord scale (min_radius / 2); filter at that scale too,
        # or the single points it moved leave knot-scale kinks in the spline
        speed = np.linalg.norm(np.diff(world, axis=0), axis=1).sum() / (times[-1] - times[0])
        width = max(width, 0.5 * config.min_radius / max(speed, 1e-9))
    # obstacle-constrained knots stay put: smoothing them would pull a detour back into the obstacle
    held = pinned | constrained if field is not None else pinned
    knots = low_pass(times, world, held[accepted], width)
    return SegmentPath(index=index, start_time=start_time, duration=float(segment.duration_mean),
                       normalisation=normalisation, grid=grid, normalised=normalised,
                       log_densities=log_densities, accepted=accepted, pinned=pinned, constrained=constrained,
                       rerouted=rerouted, n_evaluations=evaluations, converged=converged, log_threshold=log_l,
                       knot_times=start_time + times, knots=knots)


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


def _stop_times(model: BehaviourModel, rip_times: FloatArray) -> list[float]:
    return [float(t) for rip, t in zip(model.rips, rip_times, strict=True) if rip.pauses and np.isfinite(t)]


# --------------------------------------------------------------------------------------------------
# The whole behaviour
# --------------------------------------------------------------------------------------------------


def check_obstacles(model: BehaviourModel, rip_positions: FloatArray, obstacles: Sequence[Obstacle], *,
                    source: str | None = None) -> ObstacleField | None:
    """The obstacles stacked for the cost; DataError if one swallows a RIP (the path must reach it).

    ``source`` (the scene file) starts every message when given.
    """
    prefix = "" if source is None else f"{source}: "
    shapes = as_obstacles(obstacles)
    if not shapes:
        return None
    try:
        field = ObstacleField.of(shapes, model.n_dims)
    except ValueError as exc:
        raise SceneError(f"{prefix}{exc} (give every obstacle {model.n_dims} coordinates)") from exc
    if len(rip_positions):
        distance = field.signed_distances(rip_positions)
        inside = np.argwhere(distance < 0.0)
        if len(inside):
            r, o = (int(v) for v in inside[0])
            position = ", ".join(f"{v:.4g}" for v in rip_positions[r])
            raise DataError(f"{prefix}{field.obstacles[o].label} contains RIP {r} ({model.rips[r].label}) at "
                            f"({position}), {-distance[r, o]:.3g} m deep; the path must pass through that "
                            f"RIP (move the obstacle or the fiducials).")
    return field


def _rip_times(model: BehaviourModel, segments: Sequence[SegmentPath]) -> FloatArray:
    times = np.full(len(model.rips), np.nan)
    for path, seg in zip(segments, model.segments, strict=True):
        if seg.start_rip is not None and np.isnan(times[seg.start_rip]):
            times[seg.start_rip] = path.start_time
        if seg.end_rip is not None:
            times[seg.end_rip] = path.start_time + path.duration
    return times


def _join(paths: Sequence[SegmentPath], model: BehaviourModel) -> tuple[FloatArray, FloatArray]:
    """All segments' knots on one time axis; a shared RIP at a join appears once."""
    times, positions = [], []
    for k, path in enumerate(paths):
        t, p = path.knot_times, path.knots
        if k > 0 and times and abs(t[0] - times[-1][-1]) < 1e-12:
            previous, current = model.segments[k - 1], model.segments[k]
            if previous.end_rip is not None and current.start_rip is not None \
                    and previous.end_rip != current.start_rip:
                gap = float(np.linalg.norm(p[0] - positions[-1][-1]))
                warnings.warn(f"RIPs {previous.end_rip} and {current.start_rip} fall at the same moment "
                              f"but {gap:.3g} m apart in this scene; the path passes RIP "
                              f"{current.start_rip} only.", RipcliWarning, stacklevel=3)
            times[-1], positions[-1] = times[-1][:-1], positions[-1][:-1]
        times.append(t)
        positions.append(p)
    return np.concatenate(times), np.vstack(positions)


def reproduce(model: BehaviourModel, fiducials: Mapping[str, FloatArray], *,
              obstacles: Sequence[Obstacle] = (), config: ReproductionConfig = ReproductionConfig(),
              rng: np.random.Generator | None = None,
              orientations: Mapping[str, FloatArray] | None = None) -> Reproduction:
    """Section 2.2: locate the RIPs (2.2.1), generate every subtrajectory (2.2.2), one spline through all.

    Segments follow each other in time, each lasting its mean duration; the global spline through
    every accepted, filtered, world-frame knot (the RIPs among them) is C2, so position and velocity
    are continuous at the joins. Raises SceneError for an unusable scene and DataError when an
    obstacle contains a RIP or a segment keeps fewer than two points.

    ``rng`` is accepted for the house signature; neither variant draws a random number (the robust
    threshold is computed, not sampled), so the result depends on the model, scene and config only.
    ``orientations`` (name -> quaternion x y z w) places object-frame RIPs and segments.
    """
    scene = check_scene_fiducials(model, fiducials, warn=False)
    turned = check_scene_orientations(model, orientations)
    rip_positions = locate_rips(model, scene, turned)
    rotations = segment_rotations(model, turned)
    field = check_obstacles(model, rip_positions, obstacles)
    paths: list[SegmentPath] = []
    start_time = 0.0
    for k, segment in enumerate(model.segments):
        path = generate_subtrajectory(segment, k, start_time, rip_positions, config, field=field,
                                      rotation=rotations[k])
        paths.append(path)
        start_time += path.duration
    times, positions = _join(paths, model)
    rip_times = _rip_times(model, paths)
    stops = _stop_times(model, rip_times)
    if config.variant == ROBUST:
        joined = positions
        if config.ease > 0.0:
            positions = ease_into_pauses(times, positions, stops, paths, config.ease)
        if config.join_smoothing > 0.0:
            passed = [float(t) for rip, t in zip(model.rips, rip_times, strict=True)
                      if not rip.pauses and np.isfinite(t)]
            positions = smooth_through_rips(times, positions, passed, config.join_smoothing * float(
                np.median(np.diff(times))))
        if field is not None:  # a knot the re-timing or smoothing moved towards an obstacle stays put
            positions = keep_clearance(field, joined, positions, config.clearance)
    spline = fit_spline(times, positions, stops)
    return Reproduction(times=times, positions=positions, spline=spline, segments=tuple(paths),
                        rip_positions=rip_positions, rip_times=rip_times,
                        variant=config.variant, min_clearance=_min_clearance(spline, times[-1], field, paths),
                        config=config)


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


def _min_clearance(spline: PPoly, duration: float, field: ObstacleField | None,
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


def gmr_path(model: BehaviourModel, fiducials: Mapping[str, FloatArray], *,
             config: ReproductionConfig = ReproductionConfig(),
             orientations: Mapping[str, FloatArray] | None = None) -> Reproduction:
    """The Gaussian-mixture-regression mean path (the approach of the paper's ref. [5]), for comparison.

    Per segment the GMR mean E[x | T] on the same grid of T, RIP ends pinned as in :func:`reproduce`,
    mapped to the world and splined the same way (no optimiser, no threshold, no filter). Section 1:
    "a mean path may not be highly probable in the density" -- it runs between two routes.
    """
    scene = check_scene_fiducials(model, fiducials, warn=False)
    turned = check_scene_orientations(model, orientations)
    rip_positions = locate_rips(model, scene, turned)
    rotations = segment_rotations(model, turned)
    paths = []
    start_time = 0.0
    for k, segment in enumerate(model.segments):
        density = segment_density(segment.mixture)
        normalisation = segment_normalisation(segment, rip_positions, rotations[k])
        start_pin, end_pin = _pins(segment, normalisation, rip_positions)
        grid = np.linspace(0.0, float(segment.duration_mean), int(config.points))
        normalised, _ = regress(segment.mixture, grid)
        pinned = np.zeros(len(grid), dtype=bool)
        if start_pin is not None:
            normalised[0], pinned[0] = start_pin, True
        if end_pin is not None:
            normalised[-1], pinned[-1] = end_pin, True
        n = len(grid)
        paths.append(SegmentPath(
            index=k, start_time=start_time, duration=float(segment.duration_mean),
            normalisation=normalisation,
            grid=grid, normalised=normalised, log_densities=density.log_density(normalised, grid),
            accepted=np.ones(n, dtype=bool), pinned=pinned, constrained=np.zeros(n, dtype=bool),
            rerouted=np.zeros(n, dtype=bool),
            n_evaluations=np.zeros(n, dtype=np.int64), converged=np.ones(n, dtype=bool),
            log_threshold=-math.inf, knot_times=start_time + grid, knots=normalisation.invert(normalised)))
        start_time += float(segment.duration_mean)
    times, positions = _join(paths, model)
    rip_times = _rip_times(model, paths)
    spline = fit_spline(times, positions, _stop_times(model, rip_times))
    return Reproduction(times=times, positions=positions, spline=spline, segments=tuple(paths),
                        rip_positions=rip_positions, rip_times=rip_times, variant=GMR,
                        config=config)


def execute(reproduction: Reproduction, params: StylusParameters | None = None, *,
            rng: np.random.Generator) -> StylusRun:
    """Drive the simulated PD stylus along the path (section 2.1: "a PD set point controller that was
    fed points provided by imitation architecture").

    The spline sampled at the servo rate becomes the set points; the tip starts at rest at the first
    point. ``rng`` draws the sensor noise (ripcli.simulate.stylus.simulate).
    """
    params = StylusParameters() if params is None else params
    times, setpoints = reproduction.sample(params.rate)
    return simulate(times, setpoints, params, rng=rng, initial_position=setpoints[0],
                    initial_velocity=np.zeros(reproduction.n_dims))
