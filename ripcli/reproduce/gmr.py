"""The Gaussian-mixture-regression mean path (the paper's ref. [5]), for comparison with section 2.2.

Core module: section 1 argues "a mean path may not be highly probable in the density"; :func:`gmr_path`
draws it through the same scene so the two can be compared.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.gmm import regress
from ripcli.model import BehaviourModel
from ripcli.reproduce.behaviour import (
    join_segments,
    passing_times,
)
from ripcli.reproduce.density import segment_density
from ripcli.reproduce.orientation import path_orientations
from ripcli.reproduce.scene import (
    check_scene,
    segment_normalisation,
    segment_pins,
)
from ripcli.reproduce.smoothing import (
    fit_spline,
)
from ripcli.reproduce.timing import stop_times
from ripcli.reproduce.values import (
    DEFAULT_CONFIG,
    GMR,
    Reproduction,
    ReproductionConfig,
    SegmentPath,
)


def gmr_path(model: BehaviourModel, fiducials: Mapping[str, FloatArray], *,
             config: ReproductionConfig = DEFAULT_CONFIG,
             orientations: Mapping[str, FloatArray] | None = None) -> Reproduction:
    """The Gaussian-mixture-regression mean path (the approach of the paper's ref. [5]), for comparison.

    Per segment the GMR mean E[x | T] on the same grid of T, RIP ends pinned as in :func:`reproduce`,
    mapped to the world and splined the same way (no optimiser, no threshold, no filter). Section 1:
    "a mean path may not be highly probable in the density" -- it runs between two routes. An oriented
    model's path carries the tool's orientation at its knots by reproduce's rule
    (``reproduce.orientation.path_orientations``: GMR of each segment's (t, r) mixture, pinned at the RIPs).
    """
    scene = check_scene(model, fiducials, orientations, warn=False)
    rip_positions, rotations = scene.rip_positions, scene.rotations
    paths = []
    start_time = 0.0
    for k, segment in enumerate(model.segments):
        density = segment_density(segment.mixture)
        normalisation = segment_normalisation(segment, rip_positions, rotations[k])
        start_pin, end_pin = segment_pins(segment, normalisation, rip_positions)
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
            log_threshold=-math.inf, knot_times=start_time + segment.real_time(grid),
            knots=normalisation.invert(normalised)))
        start_time += float(segment.duration_mean)
    times, positions = join_segments(paths, model)
    rip_times = passing_times(model, paths)
    spline = fit_spline(times, positions, stop_times(model, rip_times))
    return Reproduction(times=times, positions=positions, spline=spline, segments=tuple(paths),
                        rip_positions=rip_positions, rip_times=rip_times, variant=GMR,
                        config=config, orientations=path_orientations(model, paths, scene.orientations, len(times)))
