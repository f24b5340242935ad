"""Section 2.2 for the whole behaviour: every subtrajectory generated, joined, one spline.

Core module. :func:`generate_subtrajectory` is 2.2.2 (1)-(4) for one segment, then the bend onto its
RIPs and the low-pass filter; :func:`reproduce` checks the scene (ripcli.reproduce.scene.check_scene)
and calls :func:`reproduce_in_scene`, which generates every segment in turn, joins them on one time
axis (:func:`join_segments`), re-times and smooths the join (robust variant) and fits the spline.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.normalisation import (
    FULL,
)
from ripcli.core.obstacles import Obstacle, ObstacleField
from ripcli.errors import DataError, RipcliWarning
from ripcli.model import BehaviourModel, SegmentModel
from ripcli.reproduce.clearance import keep_clearance, min_clearance
from ripcli.reproduce.cost import Constraints, relax_curvature
from ripcli.reproduce.density import log_threshold, segment_density
from ripcli.reproduce.literal import (
    sequential_points,
)
from ripcli.reproduce.orientation import path_orientations
from ripcli.reproduce.robust import (
    robust_points,
)
from ripcli.reproduce.scene import (
    CheckedScene,
    check_scene,
    segment_normalisation,
    segment_pins,
)
from ripcli.reproduce.smoothing import (
    blend_to_pins,
    fit_spline,
    low_pass,
    run_back_widths,
)
from ripcli.reproduce.timing import ease_into_pauses, smooth_through_rips, stop_times
from ripcli.reproduce.values import (
    DEFAULT_CONFIG,
    ROBUST,
    Reproduction,
    ReproductionConfig,
    SegmentPath,
)


def generate_subtrajectory(segment: SegmentModel, index: int, start_time: float, rip_positions: FloatArray,
                           config: ReproductionConfig, *,
                           field: ObstacleField | None = None, rotation: FloatArray | None = None) -> SegmentPath:
    """Section 2.2.2 (1)-(4) for one segment, then the low-pass filter, in the new scene.

    T runs over ``config.points`` equal steps from 0 to the segment's mean duration (of aligned time for a
    segment with a timing map: the knots then take the demonstrations' typical timing,
    ``SegmentModel.real_time``, before the filter). A RIP end is
    pinned (normalised origin, and (1, 0[, 0]) for FULL) and not optimised. With ``min_radius`` the
    accepted points are then relaxed by :func:`relax_curvature`.
    """
    mixture = segment.route_mixture()  # one route: p(x, T | the majority route) (docs/design.md, "Routes")
    density = segment_density(mixture)
    normalisation = segment_normalisation(segment, rip_positions, rotation)
    start_pin, end_pin = segment_pins(segment, normalisation, rip_positions)
    log_l = log_threshold(density, config)
    grid = np.linspace(0.0, float(segment.duration_mean), int(config.points))
    scale = np.ones(density.n_dims)
    scale[0] = normalisation.length
    to_world = scale[:, None] * normalisation.rotation  # world = p_n @ to_world + origin

    constraints = None
    if field is not None:
        constraints = Constraints(field=field, to_world=to_world, origin=normalisation.origin,
                                  clearance=config.clearance, obstacle_weight=config.obstacle_weight)
    points = (robust_points if config.variant == ROBUST else sequential_points)(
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
    if config.shapes_joins and config.blend > 0.0:
        width = min(config.blend * float(segment.duration_mean), config.blend_max)
        widths = (width, width)
        if segment.kind == FULL and mixture.n_components == 1 and config.blend_reach > 0.0:
            widths = run_back_widths(density, grid, normalised, accepted & ~pinned, width, config.blend_reach,
                                     log_l, config.blend_max)
        blend_to_pins(grid, normalised, accepted, pinned, widths)
    if config.min_radius is not None:
        evaluations += relax_curvature(density, grid, normalised, accepted, pinned, to_world,
                                       normalisation.origin, config, field)
        log_densities = density.log_density(normalised, grid)
        constrained |= accepted & ~pinned & (log_densities < log_l)
    times = segment.real_time(grid[accepted])  # an aligned segment's clock mapped to its typical timing
    world = normalisation.invert(normalised[accepted])
    width = config.smoothing if config.variant == ROBUST or config.as_written else config.literal_smoothing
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
                       knot_times=start_time + times, knots=knots, choices=points.choices)


def passing_times(model: BehaviourModel, segments: Sequence[SegmentPath]) -> FloatArray:
    times = np.full(len(model.rips), np.nan)
    for path, seg in zip(segments, model.segments, strict=True):
        if seg.start_rip is not None and np.isnan(times[seg.start_rip]):
            times[seg.start_rip] = path.start_time
        if seg.end_rip is not None:
            times[seg.end_rip] = path.start_time + path.duration
    return times


def join_segments(paths: Sequence[SegmentPath], model: BehaviourModel) -> tuple[FloatArray, FloatArray]:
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
              obstacles: Sequence[Obstacle] = (), config: ReproductionConfig = DEFAULT_CONFIG,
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
    The scene is checked by :func:`ripcli.reproduce.scene.check_scene` (without warnings); a caller
    that has checked it already calls :func:`reproduce_in_scene`.
    """
    return reproduce_in_scene(model, check_scene(model, fiducials, orientations, obstacles, warn=False), config)


def reproduce_in_scene(model: BehaviourModel, scene: CheckedScene,
                       config: ReproductionConfig = DEFAULT_CONFIG) -> Reproduction:
    """:func:`reproduce` in a scene already checked against ``model`` (:func:`check_scene`)."""
    rip_positions, field = scene.rip_positions, scene.field
    paths: list[SegmentPath] = []
    start_time = 0.0
    for k, segment in enumerate(model.segments):
        path = generate_subtrajectory(segment, k, start_time, rip_positions, config, field=field,
                                      rotation=scene.rotations[k])
        paths.append(path)
        start_time += path.duration
    times, positions = join_segments(paths, model)
    rip_times = passing_times(model, paths)
    stops = stop_times(model, rip_times)
    if config.shapes_joins:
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
                        variant=config.variant, min_clearance=min_clearance(spline, times[-1], field, paths),
                        config=config, orientations=path_orientations(model, paths, scene.orientations, len(times)))
