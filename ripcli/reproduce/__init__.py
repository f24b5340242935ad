r"""Reproduction: the most likely path through a new scene (paper section 2.2 and section 3).

Core subpackage: numpy and scipy only; no files, no printing, no clock. Reproduction makes no random
choice: the same model, scene and config give the same path, bit for bit.

The steps map onto modules and named functions:

* values ...... ReproductionConfig, SegmentPoints, SegmentPath, Reproduction (the parameters and results)
* scene ....... the scene checked once (:func:`check_scene`) and 2.2.1, the start and end points of the
  subtrajectories (:func:`locate_rips`, ``ModelRip.locate``); each segment's normalisation (2.1.3)
* density ..... p(x, T) of a segment (:class:`SegmentDensity`) and step 3's threshold L (:func:`log_threshold`)
* cost ........ step 2's cost (:class:`StepCost`) with section 1's extra terms: obstacles as a potential
  with a clearance margin, a minimum radius of curvature (:func:`relax_curvature`)
* literal ..... 2.2.2 (1)-(4) as written: one Nelder-Mead step per time T (:func:`optimise_point`,
  :func:`nelder_mead`)
* robust ...... 2.2.2 (1)-(4), all T at once (:func:`robust_points`, :func:`conditional_modes`)
* smoothing ... 2.2.2 "a low pass filter ... then a spline fit" (:func:`low_pass`, :func:`fit_spline`)
  and the bend onto the RIPs (:func:`blend_to_pins`)
* timing ...... the joined path at rest at its pauses (:func:`ease_into_pauses`), smooth through the
  RIPs passed in motion (:func:`smooth_through_rips`)
* clearance ... the joined path and the spline kept out of the obstacles
* orientation . the tool's orientation at the knots of an oriented model (:func:`path_orientations`)
* behaviour ... one segment (:func:`generate_subtrajectory`) and the whole behaviour (:func:`reproduce`)
* gmr ......... the GMR mean path the paper argues against (:func:`gmr_path`)
* execute ..... execution on the simulated PD-controlled stylus (:func:`execute`)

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

from ripcli.reproduce.behaviour import generate_subtrajectory, reproduce, reproduce_in_scene
from ripcli.reproduce.clearance import keep_clearance, min_clearance
from ripcli.reproduce.cost import RADIUS_SPEED, Constraints, StepCost, least_radius, relax_curvature
from ripcli.reproduce.density import SegmentDensity, log_threshold, segment_density
from ripcli.reproduce.execute import execute
from ripcli.reproduce.gmr import gmr_path
from ripcli.reproduce.literal import PointResult, SimplexResult, nelder_mead, nelder_mead_step, optimise_point
from ripcli.reproduce.robust import (
    ModeSearch,
    conditional_modes,
    distinct_modes,
    midpoint_log_likelihoods,
    robust_points,
)
from ripcli.reproduce.scene import (
    CheckedScene,
    check_obstacles,
    check_scene,
    check_scene_fiducials,
    check_scene_orientations,
    locate_rips,
    segment_normalisation,
    segment_rotations,
)
from ripcli.reproduce.smoothing import (
    BLEND_VELOCITY_STEPS,
    LOW_PASS_REACH,
    blend_to_pins,
    fit_spline,
    low_pass,
    run_back_widths,
)
from ripcli.reproduce.timing import ease_into_pauses, pause_time_warp, smooth_through_rips
from ripcli.reproduce.values import (
    GMR,
    LITERAL,
    MAX_MIN_RADIUS,
    ROBUST,
    VARIANTS,
    Reproduction,
    ReproductionConfig,
    SegmentPath,
    SegmentPoints,
    sample_spline,
)

__all__ = [
    "BLEND_VELOCITY_STEPS",
    "CheckedScene",
    "Constraints",
    "GMR",
    "LITERAL",
    "LOW_PASS_REACH",
    "MAX_MIN_RADIUS",
    "ModeSearch",
    "PointResult",
    "RADIUS_SPEED",
    "ROBUST",
    "Reproduction",
    "ReproductionConfig",
    "SegmentDensity",
    "SegmentPath",
    "SegmentPoints",
    "SimplexResult",
    "StepCost",
    "VARIANTS",
    "blend_to_pins",
    "check_obstacles",
    "check_scene",
    "check_scene_fiducials",
    "check_scene_orientations",
    "conditional_modes",
    "distinct_modes",
    "ease_into_pauses",
    "execute",
    "fit_spline",
    "generate_subtrajectory",
    "gmr_path",
    "keep_clearance",
    "least_radius",
    "locate_rips",
    "log_threshold",
    "low_pass",
    "midpoint_log_likelihoods",
    "min_clearance",
    "nelder_mead",
    "nelder_mead_step",
    "optimise_point",
    "pause_time_warp",
    "relax_curvature",
    "reproduce",
    "reproduce_in_scene",
    "robust_points",
    "run_back_widths",
    "sample_spline",
    "segment_density",
    "segment_normalisation",
    "segment_rotations",
    "smooth_through_rips",
]
