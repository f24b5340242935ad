"""The values of a reproduction (paper section 2.2): its parameters and what it found.

Core module. :class:`ReproductionConfig` holds section 2.2.2's parameters (the paper's section 3
defaults where it gives them) and the variant; :class:`SegmentPoints` and :class:`SegmentPath` are one
segment's points before and after filtering; :class:`Reproduction` is the whole behaviour, its knots
and the spline through them (:func:`sample_spline` samples it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import PPoly

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.normalisation import (
    Normalisation,
)
from ripcli.core.units import sample_count
from ripcli.errors import InputError

ROBUST = "robust"
LITERAL = "literal"
GMR = "gmr"  # the variant label of :func:`gmr_path`'s result
VARIANTS = (ROBUST, LITERAL)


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
    literal_smoothing: float = 0.15   # s, literal (not as_written): the low-pass width; the per-T optimum
    #                                   hands over between modes in one step of T (docs/design.md)
    as_written: bool = False          # literal: 2.2.2 exactly as written (absolute L, scipy's simplex from
    #                                   the previous point, no restart, no bend onto the RIPs); False: the
    #                                   documented reading (docs/design.md, "The paper's method on the
    #                                   paper's task")

    @property
    def shapes_joins(self) -> bool:
        """Whether the bend onto the RIPs, the easing into pauses and the join smoothing run: robust, and
        literal unless ``as_written``."""
        return self.variant == ROBUST or not self.as_written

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
        # 0 turns the step off
        for name in ("blend_max", "blend_reach", "smoothing", "literal_smoothing", "join_smoothing"):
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


DEFAULT_CONFIG = ReproductionConfig()  # the default of every entry point's ``config`` (a frozen value)


# why each T's point is what it is (SegmentPoints.choices; the reproduce summary counts them per segment)
CHOICES = (
    "skipped",         # step 3 rejected every candidate: no knot at this T
    "pin",             # a RIP: not optimised
    "mean",            # robust: the GMR mean, likely (>= L) and not in a valley between modes
    "mode-valley",     # robust: the best mode (the paper's optimum), the mean lying between two modes
    "mode-unlikely",   # robust: the best mode, the mean below step 3's L
    "mode",            # robust: the best mode (keep_mean off)
    "nelder-mead",     # the paper's search from the previous point (literal) or near obstacles / a
    #                    step straddling a region below L (robust)
    "rerouted",        # the route faded at T: the best supported point, searched again
)


def choice_code(name: str) -> int:
    return CHOICES.index(name)


@dataclass(frozen=True, eq=False)
class SegmentPoints:
    """Section 2.2.2's points of one segment before filtering (the per-T fields of :class:`SegmentPath`).

    choices : (p,) int8 or None   per T, why its point is what it is: an index into :data:`CHOICES`
    """

    normalised: FloatArray
    log_densities: FloatArray
    accepted: np.ndarray
    pinned: np.ndarray
    constrained: np.ndarray
    rerouted: np.ndarray
    n_evaluations: np.ndarray
    converged: np.ndarray
    choices: np.ndarray | None = field(default=None, kw_only=True)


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
        if self.choices is not None:
            choices = np.array(self.choices, dtype=np.int8)
            choices.setflags(write=False)
            object.__setattr__(self, "choices", choices)

    def choice_counts(self) -> dict[str, int]:
        """How many T took each of :data:`CHOICES` (an empty dict without ``choices``, e.g. GMR)."""
        if self.choices is None:
            return {}
        counts = np.bincount(self.choices, minlength=len(CHOICES))
        return {name: int(count) for name, count in zip(CHOICES, counts, strict=True) if count}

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
    orientations : ndarray of shape (n, 4) or None
                                            the tool's orientation at each knot time (unit quaternions
                                            qx, qy, qz, qw, one hemisphere along the path); None for a
                                            position-only model. The curve through them is
                                            :meth:`orientation_at` (issue 30)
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
    orientations: FloatArray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "times", frozen_array(self.times, ndim=1, name="times"))
        if self.orientations is not None:
            orientations = frozen_array(self.orientations, ndim=2, name="orientations")
            if orientations.shape != (len(self.times), 4):
                raise ValueError(f"a reproduction needs one quaternion per knot, got shape {orientations.shape} "
                                 f"for {len(self.times)} knots.")
            object.__setattr__(self, "orientations", orientations)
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
    def oriented(self) -> bool:
        """The path carries the tool's orientation, not only its position."""
        return self.orientations is not None

    def orientation_at(self, times: FloatArray) -> FloatArray:
        """The tool's orientation at ``times`` (s), quaternions (m, 4): scipy's RotationSpline (cubic in
        the rotation vector, continuous angular rate and acceleration) through the knots' orientations."""
        if self.orientations is None:
            raise ValueError("this reproduction is position-only: it has no orientation.")
        from scipy.spatial.transform import Rotation, RotationSpline  # deferred: position-only paths

        spline = RotationSpline(self.times, Rotation.from_quat(self.orientations))
        at = np.clip(np.asarray(times, dtype=np.float64), self.times[0], self.times[-1])
        return spline(at).as_quat()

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
    n = sample_count(duration, rate)
    times = np.arange(n) / rate
    if duration - times[-1] > 1e-9:
        times = np.append(times, duration)  # end exactly at the last RIP / point
    return times, spline(times)


def empty_points(n: int, d: int) -> SegmentPoints:
    return SegmentPoints(normalised=np.zeros((n, d)), log_densities=np.zeros(n),
                         accepted=np.zeros(n, dtype=bool), pinned=np.zeros(n, dtype=bool),
                         constrained=np.zeros(n, dtype=bool), rerouted=np.zeros(n, dtype=bool),
                         n_evaluations=np.zeros(n, dtype=np.int64), converged=np.ones(n, dtype=bool),
                         choices=np.zeros(n, dtype=np.int8))
