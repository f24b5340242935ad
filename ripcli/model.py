"""The behaviour model: what characterise learns and what reproduce and recognise consume.

Core-layer module (numpy; no files, no printing), above ripcli.core and ripcli.gmm and below the stages:
ripcli.characterise builds it, ripcli.reproduce and ripcli.recognise read it, ripcli.io.model_file stores
it. The paper's "behaviour compression system" (section 4): the kept RIPs with their parameters and one
Gaussian mixture over (time, normalised space) per segment between them.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from ripcli.core.alignment import check_timing_knots, real_time
from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.frames import OBJECT, WORLD, segment_object_frame
from ripcli.core.rips import DISPLACEMENT, PAIR, check_pair_reference, check_rip_kind, locate_rip, rip_label
from ripcli.gmm import GaussianMixture, MixtureStatistics, free_parameters

__all__ = ["DISPLACEMENT", "PAIR", "PAUSE_SPEED", "BehaviourModel", "Calibration", "ModelRip", "OrientationStatistics",
           "RipOrientationStatistics", "RipStatistics", "SegmentModel", "SegmentOrientation", "SegmentStatistics",
           "UpdateStatistics"]

PAUSE_SPEED = 0.01             # m/s: below this mean speed at a RIP the demonstrations rest there


@dataclass(frozen=True, eq=False)
class ModelRip:
    """A kept relational interest point as the model stores it (no per-demonstration data).

    kind : DISPLACEMENT (eq. 2) or PAIR (eq. 1)
    fiducials : (j,) or (ref1, ref2)
    offset : ndarray of shape (d,)  m; DISPLACEMENT: the mean x_a; PAIR: the mean position in the
             pair's frame (x along ref2 -> ref1, roll convention of ripcli.core.frames), of which only the
             lateral part offset[1:] is used: the along-line part is carried by K
    K : float or None               eq. 1's extrapolation factor (PAIR only)
    spread : float                  m, sqrt of eq. 5's variance over the demonstrations
    normalised_time : float         mean of T_k / duration_k (section 2.1.2)
    time_spread : float             std of T_k / duration_k
    speed : float or None           m/s, mean speed of the demonstrations at the RIP (None: unknown)
    frame : "world" or "object"     the axes of a displacement's offset: the world's (eq. 2), or the
                                    fiducial's own (x_rip = x_j + R_j offset; ripcli.core.frames)
    reference : ndarray (3,) or None  a 3-D pair's roll reference (ripcli.core.rips.pair_reference);
                                    None: world up (model formats <= 1.3)
    orientation_spread : float or None  degrees, the RMS angle of the tool's orientations at the RIP
                                    from their mean (ripcli.core.rotations.spread_degrees); None: the
                                    demonstrations were position only
    orientation : ndarray (4,) or None  the tool's mean orientation at the RIP (unit quaternion, x y z
                                    w, w >= 0) relative to ``orientation_frame``; None where the
                                    demonstrations do not agree on it (spread over
                                    ripcli.characterise.orientation.LOOSE_DEGREES) or were position only
    orientation_frame : str or None   the fiducial whose own axes ``orientation`` is in (None: the world's)
    by_orientation : bool           found by the tool's orientation relative to its fiducial, not by its
                                    position (ripcli.characterise.orientation.extract_orientation_rips;
                                    format 1.8): precise in ``orientation``, loose in position (``spread``)
    """

    kind: str
    fiducials: tuple[str, ...]
    offset: FloatArray
    K: float | None
    spread: float
    normalised_time: float
    time_spread: float = 0.0
    speed: float | None = None
    frame: str = WORLD
    reference: FloatArray | None = None
    orientation_spread: float | None = None
    orientation: FloatArray | None = None
    orientation_frame: str | None = None
    by_orientation: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset", frozen_array(self.offset, ndim=1, name="offset"))
        object.__setattr__(self, "fiducials", tuple(self.fiducials))
        check_rip_kind(self.kind, self.fiducials, self.K, self.frame)
        object.__setattr__(self, "reference", check_pair_reference(self.kind, self.offset, self.reference))
        if self.orientation is not None or self.orientation_frame is not None or self.orientation_spread is not None:
            self._check_orientation()
        if self.by_orientation and (self.orientation is None or self.frame != OBJECT
                                    or self.orientation_frame != self.fiducials[0]):
            raise ValueError("a RIP found by the tool's orientation needs a displacement in its fiducial's frame "
                             "with a mean orientation in that frame.")

    def _check_orientation(self) -> None:
        if len(self.offset) != 3 or self.orientation_spread is None or not 0 <= self.orientation_spread <= 180:
            raise ValueError("a RIP's tool orientation needs a 3-D RIP and a spread within 0..180 degrees.")
        if self.orientation_frame is not None and self.orientation_frame not in self.fiducials:
            raise ValueError(f"a RIP's orientation frame must be one of its fiducials {list(self.fiducials)}, "
                             f"got {self.orientation_frame!r}.")
        if self.orientation is not None:
            q = frozen_array(self.orientation, ndim=1, name="orientation")
            if q.shape != (4,) or not np.isclose(np.linalg.norm(q), 1.0, atol=1e-9):
                raise ValueError(f"a RIP's orientation must be a unit quaternion (x, y, z, w), got {q.tolist()}.")
            object.__setattr__(self, "orientation", q)

    @property
    def oriented(self) -> bool:
        """The demonstrations agree on the tool's orientation at this RIP (it carries a mean rotation)."""
        return self.orientation is not None

    @property
    def pauses(self) -> bool:
        """The demonstrations rest at this RIP (a dwell): reproduction brings the path to rest there."""
        return self.speed is not None and self.speed < PAUSE_SPEED

    @property
    def label(self) -> str:
        """A short human name: ``ink_cup``, ``paper [object frame]`` or ``paper<-start (K=0.25)``; a RIP
        found by the tool's orientation ``canvas [tool orientation]``."""
        if self.by_orientation:
            return f"{self.fiducials[0]} [tool orientation]"
        return rip_label(self.kind, self.fiducials, self.K, self.frame)

    @property
    def object_frame(self) -> str | None:
        """The fiducial whose own frame the offset is in, or None (world frame)."""
        return self.fiducials[0] if self.frame == OBJECT else None

    def locate(self, fiducials: Mapping[str, FloatArray],
               orientations: Mapping[str, FloatArray] | None = None) -> FloatArray:
        """The most likely position of this RIP in a scene (section 2.2.1), shape (d,); an object-frame
        RIP needs its fiducial's quaternion in ``orientations``."""
        return locate_rip(self.kind, self.fiducials, self.offset, self.K, fiducials, frame=self.frame,
                          orientations=orientations, reference=self.reference)


@dataclass(frozen=True, eq=False)
class SegmentOrientation:
    """A segment's model of the tool's orientation (issue 30; docs/design.md, "The tool's orientation").

    base : ndarray (4,)  the segment's mean rotation (unit quaternion, w >= 0) in its orientation axes:
           the point whose tangent space r lives in, r = log(base^-1 q) (rad,
           ripcli.core.rotations.log_map), q the tool's orientation in those axes
    mixture : GaussianMixture over (t, r1, r2, r3), t the segment's (aligned, with a timing map) time
    frame : str or None  the orientation axes: this fiducial's own (that of the RIP orientation at the
           segment's end, else at its start); None: the segment's normalised axes (the rows of its
           Normalisation.rotation: the world's, a FULL segment's chord frame, or an object's)
    routes : tuple of int or None  per component, the route (the segment's numbering) of the pieces it
           models; None: one route
    """

    base: FloatArray
    mixture: GaussianMixture
    frame: str | None = None
    routes: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        base = frozen_array(self.base, ndim=1, name="base")
        if base.shape != (4,) or not np.isclose(np.linalg.norm(base), 1.0, atol=1e-9):
            raise ValueError(f"a segment's base rotation must be a unit quaternion, got {base.tolist()}.")
        object.__setattr__(self, "base", base)
        if self.mixture.n_features != 4:
            raise ValueError(f"a segment's orientation mixture is over (t, r1, r2, r3), got "
                             f"{self.mixture.n_features} features.")
        if self.routes is not None:
            routes = tuple(int(r) for r in self.routes)
            if len(routes) != self.mixture.n_components or min(routes) < 0:
                raise ValueError(f"a segment orientation's routes must name one route per component "
                                 f"({self.mixture.n_components}), got {list(routes)}.")
            object.__setattr__(self, "routes", routes)

    def route_mixture(self, route: int) -> GaussianMixture:
        """The components of one route, weights renormalised (the whole mixture without routes, or when
        no component is the route's)."""
        if self.routes is None or route not in self.routes:
            return self.mixture
        chosen = np.array(self.routes) == route
        weights = self.mixture.weights[chosen]
        return GaussianMixture(weights=weights / weights.sum(), means=self.mixture.means[chosen],
                               covariances=self.mixture.covariances[chosen])


@dataclass(frozen=True, eq=False)
class SegmentModel:
    """One segment between consecutive anchors and its mixture over (t, normalised position).

    start_rip, end_rip : index into the model's RIPs, or None for the trace's start / end
    kind : "full" or "translate" (ripcli.core.normalisation's FULL, TRANSLATE: how the pieces were normalised)
    duration_mean, duration_std : s, of the training pieces
    mixture : GaussianMixture over columns (t [s], x_n, y_n[, z_n])
    reference : ndarray of shape (3,) or None  the world direction a 3-D FULL frame's roll refers to
                (ripcli.core.frames.roll_reference); None: world up (model format 1.0's rule)
    timing : ndarray of shape (TIMING_KNOTS - 2,) or None  the pieces were aligned in time before the fit
             (``characterise --align dtw``, ripcli.core.alignment): the mixture's t is aligned time and
             these knots map it to the demonstrations' typical real time (:meth:`real_time`); None: t is
             real time (the paper's)
    routes : tuple of int or None  per component, the route of the demonstrations it models
                (ripcli.characterise.routes; 0, 1, ...); None: one route (model formats <= 1.4)
    orientation : SegmentOrientation or None  the tool's orientation over the segment's time (model
                format 1.6); None: position only
    """

    start_rip: int | None
    end_rip: int | None
    kind: str
    duration_mean: float
    duration_std: float
    mixture: GaussianMixture
    reference: FloatArray | None = None
    timing: FloatArray | None = None
    routes: tuple[int, ...] | None = None
    orientation: SegmentOrientation | None = None

    def __post_init__(self) -> None:
        if self.timing is not None:
            object.__setattr__(self, "timing", check_timing_knots(self.timing))
        if self.routes is not None:
            routes = tuple(int(r) for r in self.routes)
            if len(routes) != self.mixture.n_components or set(routes) != set(range(max(routes) + 1)):
                raise ValueError(f"a segment's routes must name one route per component ({self.mixture.n_components}),"
                                 f" numbered 0, 1, ... without gaps, got {list(routes)}.")
            object.__setattr__(self, "routes", routes)
        if self.reference is not None:
            reference = frozen_array(self.reference, ndim=1, name="reference")
            if reference.shape != (3,) or not np.isclose(np.linalg.norm(reference), 1.0, atol=1e-9):
                raise ValueError(f"a segment's roll reference must be a unit 3-vector, got {reference.tolist()}.")
            object.__setattr__(self, "reference", reference)

    def real_time(self, t: FloatArray) -> FloatArray:
        """s: real time at the mixture's time(s) ``t`` in [0, duration_mean] (the identity unless aligned)."""
        if self.timing is None:
            return np.asarray(t, dtype=np.float64)
        return real_time(self.timing, float(self.duration_mean), t)


    @property
    def n_routes(self) -> int:
        """How many routes the demonstrations took through this segment (1 without ``routes``)."""
        return 1 if self.routes is None else max(self.routes) + 1

    @property
    def route_weights(self) -> FloatArray:
        """(n_routes,) each route's share of the mixture: its demonstrations' share of the segment's."""
        routes = np.zeros(self.mixture.n_components, dtype=np.int64) if self.routes is None else np.array(self.routes)
        return np.bincount(routes, weights=self.mixture.weights, minlength=self.n_routes)

    @property
    def majority_route(self) -> int:
        """The route reproduction commits to: the largest share; equal shares (within 1e-9) to the lowest
        number (characterise numbers routes by count, then by their earliest demonstration)."""
        weights = self.route_weights
        return int(np.flatnonzero(weights >= weights.max() - 1e-9)[0])

    def route_mixture(self, route: int | None = None) -> GaussianMixture:
        """The mixture of one route's components (default: the majority route), weights renormalised:
        p(x, T | route). The whole mixture when the segment has one route."""
        if self.routes is None or self.n_routes == 1:
            return self.mixture
        chosen = np.array(self.routes) == (self.majority_route if route is None else route)
        weights = self.mixture.weights[chosen]
        return GaussianMixture(weights=weights / weights.sum(), means=self.mixture.means[chosen],
                               covariances=self.mixture.covariances[chosen])


@dataclass(frozen=True, eq=False)
class Calibration:
    """Recognition's calibration data: per-sample mean log-likelihoods of the training demonstrations.

    training_scores : ndarray of shape (N,)  under the model fitted to all of them
    loo_scores : ndarray of shape (N,)       each under the model refitted without it (leave-one-out)
    loo_stretches : ndarray of shape (N,) or None  each one's worst stretch under the same refit
                                             (``Score.worst_stretch``; format 1.8); None: not calibrated
    """

    training_scores: FloatArray
    loo_scores: FloatArray
    loo_stretches: FloatArray | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "training_scores", frozen_array(self.training_scores, ndim=1,
                                                                  name="training_scores"))
        object.__setattr__(self, "loo_scores", frozen_array(self.loo_scores, ndim=1, name="loo_scores"))
        if self.loo_stretches is not None:
            object.__setattr__(self, "loo_stretches", frozen_array(self.loo_stretches, ndim=1, name="loo_stretches"))
            if len(self.loo_stretches) != len(self.loo_scores):
                raise ValueError(f"calibration needs one worst stretch per leave-one-out score, got "
                                 f"{len(self.loo_stretches)} for {len(self.loo_scores)}.")
        if len(self.loo_scores) < 2 or len(self.training_scores) != len(self.loo_scores):
            raise ValueError(f"calibration needs one training and one leave-one-out score per demonstration "
                             f"(>= 2), got {len(self.training_scores)} and {len(self.loo_scores)}.")


@dataclass(frozen=True, eq=False)
class BehaviourModel:
    """RIPs + one mixture per segment: everything reproduction and recognition need.

    name : str
    n_dims : int                 2 or 3
    fiducials : tuple of str     every fiducial the demonstrations had (sorted)
    rips : tuple of ModelRip     in temporal order
    segments : tuple of SegmentModel, in temporal order
    calibration : Calibration or None
    provenance : JSON-compatible mapping (input digests, seed, parameters, version)
    units : str                  "m": positions in metres, times in seconds
    statistics : UpdateStatistics or None  what ``characterise --update`` needs (``--updatable``, format 1.7)
    """

    name: str
    n_dims: int
    fiducials: tuple[str, ...]
    rips: tuple[ModelRip, ...]
    segments: tuple[SegmentModel, ...]
    calibration: Calibration | None = None
    provenance: Mapping[str, Any] = field(default_factory=dict)
    units: str = "m"
    statistics: UpdateStatistics | None = None

    def __post_init__(self) -> None:
        if self.statistics is not None:
            self.statistics.check(self)
        object.__setattr__(self, "fiducials", tuple(self.fiducials))
        object.__setattr__(self, "rips", tuple(self.rips))
        object.__setattr__(self, "segments", tuple(self.segments))
        object.__setattr__(self, "provenance", MappingProxyType(dict(self.provenance)))
        if len(set(self.fiducials)) != len(self.fiducials):
            raise ValueError(f"fiducials are listed twice: {', '.join(sorted(self.fiducials))}.")
        times = [rip.normalised_time for rip in self.rips]
        if any(later < earlier for earlier, later in itertools.pairwise(times)):
            shown = ", ".join(f"{t:.3g}" for t in times)
            raise ValueError(f"RIPs must be in temporal order (normalised times {shown}).")
        for segment in self.segments:
            for rip in (segment.start_rip, segment.end_rip):
                if rip is not None and not 0 <= rip < len(self.rips):
                    raise ValueError(f"segment refers to RIP {rip}, but the model has {len(self.rips)}.")
            if segment.mixture.n_features != self.n_dims + 1:
                raise ValueError(f"a segment's mixture has {segment.mixture.n_features} features; "
                                 f"a {self.n_dims}-D model needs {self.n_dims + 1} (t and space).")
        self._check_segment_order()  # on anchors known to be in range

    def _check_segment_order(self) -> None:
        """Segments run forward from RIP to RIP, each after the last (a dropped dwell may leave a gap)."""
        last = -1  # the trace's start comes before RIP 0; its end after the last RIP
        for s, segment in enumerate(self.segments):
            start = -1 if segment.start_rip is None else segment.start_rip
            end = len(self.rips) if segment.end_rip is None else segment.end_rip
            if not last <= start < end:
                raise ValueError(f"segment {s} ({_anchor(segment.start_rip, 'trace start')} -> "
                                 f"{_anchor(segment.end_rip, 'trace end')}) is out of temporal order.")
            last = end

    @property
    def required_fiducials(self) -> tuple[str, ...]:
        """The fiducials a scene must give to place every RIP."""
        return tuple(sorted({name for rip in self.rips for name in rip.fiducials}))

    @property
    def oriented(self) -> bool:
        """The model carries the tool's orientation (every segment a SegmentOrientation)."""
        return bool(self.segments) and all(segment.orientation is not None for segment in self.segments)

    @property
    def orientation_fiducials(self) -> tuple[str, ...]:
        """The fiducials whose orientation a scene must give to place the tool's orientation at the RIPs."""
        return tuple(sorted({rip.orientation_frame for rip in self.rips
                             if rip.oriented and rip.orientation_frame is not None}))

    @property
    def oriented_fiducials(self) -> tuple[str, ...]:
        """The fiducials a scene must give with an orientation: those of object-frame RIPs."""
        return tuple(sorted({rip.object_frame for rip in self.rips if rip.object_frame is not None}))

    def segment_frame(self, segment: SegmentModel) -> str | None:
        """The fiducial in whose frame a segment is normalised: both its ends are RIPs in that one
        object's frame (ripcli.core.frames.segment_object_frame); None: the world's axes."""
        return segment_object_frame([rip.object_frame for rip in self.rips], segment.start_rip, segment.end_rip)

    @property
    def n_doubles(self) -> int:
        """Doubles needed to reproduce: RIP offsets (and K), per segment its duration and mixture.

        Covariances count as the lower triangles of their blocks, as the model file stores them, and a
        mixture's weights as K - 1 (section 4's ~100).
        """
        return self.rip_doubles + sum(self.segment_doubles)

    @property
    def rip_doubles(self) -> int:
        """Doubles of the RIPs: each offset (d) and K for a pair; with orientation, its spread (degrees)
        and, where the demonstrations agree, its mean rotation (4)."""
        return sum(self.n_dims + (rip.K is not None) + (rip.orientation_spread is not None) + 4 * rip.oriented
                   for rip in self.rips)

    @property
    def segment_doubles(self) -> tuple[int, ...]:
        """Doubles of each segment: its duration, its mixture's free parameters, its timing map's knots and
        (with routes) one route number per component, as the model file stores them."""
        return tuple(segment_doubles(segment.mixture) + (0 if segment.timing is None else len(segment.timing))
                     + (0 if segment.routes is None else len(segment.routes))
                     + (0 if segment.orientation is None else orientation_doubles(segment.orientation))
                     for segment in self.segments)


def orientation_doubles(orientation: SegmentOrientation) -> int:
    """Doubles of a segment's orientation: its base rotation (4), its mixture's free parameters (as
    :func:`segment_doubles` counts them) and, with routes, one route number per component."""
    return 4 + free_parameters(orientation.mixture) + (0 if orientation.routes is None else len(orientation.routes))


def segment_doubles(mixture: GaussianMixture) -> int:
    """Doubles of one segment with this mixture: its duration, and per component a mean and the free
    entries of its covariance (a lower triangle per block, ``gmm.covariance_blocks``), plus K - 1
    weights (they sum to 1: a single component's weight is 1 and is not stored)."""
    return 1 + free_parameters(mixture)


def _anchor(rip: int | None, otherwise: str) -> str:
    return otherwise if rip is None else f"RIP {rip}"


# -------------------------------------------------------------------------------------------------
# Sufficient statistics for updates (characterise --updatable / --update, model format 1.7)
# -------------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class RipOrientationStatistics:
    """What updating a RIP's tool orientation needs (an oriented model, issue 30 + 32): over its n points'
    relative orientations q_i (unit quaternions in ``frame``'s axes, None: the world's),
    ``outer`` = sum_i q_i q_i^T (4, 4), whose leading eigenvector is the mean (Markley et al. 2007:
    ``ripcli.core.rotations.mean_rotation``); at that mean m, ``tangent_sum`` = sum_i log(m^-1 q_i) (3,)
    and ``squares`` = sum_i |log(m^-1 q_i)|^2 (rad^2), the RMS spread's numerator. Kept for a loose RIP
    too (no mean in the model): ``frame`` is the one its spread was measured in."""

    frame: str | None
    outer: FloatArray
    tangent_sum: FloatArray
    squares: float

    def __post_init__(self) -> None:
        outer = frozen_array(self.outer, ndim=2, name="outer")
        tangent = frozen_array(self.tangent_sum, ndim=1, name="tangent_sum")
        if outer.shape != (4, 4) or tangent.shape != (3,) or not (np.isfinite(self.squares) and self.squares >= 0):
            raise ValueError("a RIP's orientation statistics need a 4x4 outer-product sum, a 3-vector tangent "
                             "sum and a non-negative sum of squared angles.")
        object.__setattr__(self, "outer", outer)
        object.__setattr__(self, "tangent_sum", tangent)

    @property
    def n_doubles(self) -> int:
        """10 free entries of the symmetric outer-product sum, 3 tangent sums, 1 sum of squares."""
        return 14


@dataclass(frozen=True)
class RipStatistics:
    """What updating one RIP needs beyond its fields: the count of its points (eq. 4-5's N) and, for
    a pair, the length Lbar (m) its frame's x is scaled to (None for a displacement); for an oriented
    model, its orientation's statistics (None: position only)."""

    n: int
    length: float | None = None
    orientation: RipOrientationStatistics | None = None


@dataclass(frozen=True, eq=False)
class OrientationStatistics:
    """What updating a segment's orientation mixture over (t, r) needs (SegmentOrientation, issue 30):
    step 3's floor per column as the fit used it (s^2, rad^2) and per component N_k, sums and scatter
    in the tangent space at the segment's orientation base."""

    floor: FloatArray
    mixture: MixtureStatistics

    def __post_init__(self) -> None:
        object.__setattr__(self, "floor", frozen_array(self.floor, ndim=1, name="floor"))

    @property
    def n_doubles(self) -> int:
        return len(self.floor) + self.mixture.n_doubles


@dataclass(frozen=True, eq=False)
class SegmentStatistics:
    """What updating one segment's mixture needs.

    n : int                      demonstrations (pieces) the statistics hold
    floor : ndarray (D,)         step 3's variance floor per column, as characterise used it
    log_likelihood_min : float   nats/row, the training piece least explained by the mixture (its mean)
    mixture : MixtureStatistics  per component N_k, sums and scatter, in the segment's normalised frame
    """

    n: int
    floor: FloatArray
    log_likelihood_min: float
    mixture: MixtureStatistics
    orientation: OrientationStatistics | None = None  # an oriented model's (t, r) mixture's statistics

    def __post_init__(self) -> None:
        object.__setattr__(self, "floor", frozen_array(self.floor, ndim=1, name="floor"))


@dataclass(frozen=True, eq=False)
class UpdateStatistics:
    """A model's sufficient statistics: per RIP, per segment, and what culling's rule needs.

    n_demonstrations : int         demonstrations the model was built from (updates included)
    rip_variance_threshold : float m^2, eq. 5's variance threshold (2.1.1, 1.2.2) the RIPs were kept under
    samples_per_segment : int      resampled rows per piece (characterise's)
    rips, segments : one per model RIP / segment, in model order
    """

    n_demonstrations: int
    rip_variance_threshold: float
    samples_per_segment: int
    rips: tuple[RipStatistics, ...]
    segments: tuple[SegmentStatistics, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "rips", tuple(self.rips))
        object.__setattr__(self, "segments", tuple(self.segments))

    def check(self, model: BehaviourModel) -> None:
        """ValueError unless there is one entry per RIP and segment, each the shape of its mixture."""
        if len(self.rips) != len(model.rips) or len(self.segments) != len(model.segments):
            raise ValueError(f"statistics for {len(self.rips)} RIPs and {len(self.segments)} segments; the model "
                             f"has {len(model.rips)} and {len(model.segments)}.")
        for r, (stats, rip) in enumerate(zip(self.rips, model.rips, strict=True)):
            frame = None if stats.orientation is None else stats.orientation.frame
            if frame is not None and frame not in rip.fiducials:
                raise ValueError(f"RIP {r}'s orientation statistics are in {frame!r}'s axes, not one of its "
                                 f"fiducials {list(rip.fiducials)}.")
        for s, (stats, segment) in enumerate(zip(self.segments, model.segments, strict=True)):
            if (stats.mixture.n_components, stats.mixture.n_features) != (segment.mixture.n_components,
                                                                           segment.mixture.n_features) \
                    or stats.floor.shape != (segment.mixture.n_features,):
                raise ValueError(f"segment {s}'s statistics do not match its mixture "
                                 f"({segment.mixture.n_components} components, {segment.mixture.n_features} features).")
            if stats.orientation is not None and (segment.orientation is None or (
                    stats.orientation.mixture.n_components != segment.orientation.mixture.n_components
                    or stats.orientation.floor.shape != (4,))):
                raise ValueError(f"segment {s}'s orientation statistics do not match its orientation mixture.")

    @property
    def n_doubles(self) -> int:
        """Doubles stored for updates: 3 here, per RIP its count (and a pair's length), per segment its
        count, floor, least piece likelihood and the mixture's statistics; an oriented model's orientation
        statistics (RipOrientationStatistics, OrientationStatistics) besides."""
        return 3 + sum(1 + (r.length is not None) + (0 if r.orientation is None else r.orientation.n_doubles)
                       for r in self.rips) + sum(
            2 + len(s.floor) + s.mixture.n_doubles + (0 if s.orientation is None else s.orientation.n_doubles)
            for s in self.segments)
