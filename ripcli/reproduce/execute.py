"""Execution of a reproduction on the simulated PD-controlled stylus (paper section 2.1).

Core module: :func:`execute` samples the spline at the servo rate and drives
ripcli.simulate.stylus.simulate with it.
"""

from __future__ import annotations

import numpy as np

from ripcli.core.demonstration import hemisphere_continuous
from ripcli.reproduce.values import (
    Reproduction,
)
from ripcli.simulate.stylus import StylusParameters, StylusRun, follow_orientation, simulate


def execute(reproduction: Reproduction, params: StylusParameters | None = None, *,
            rng: np.random.Generator) -> StylusRun:
    """Drive the simulated PD stylus along the path (section 2.1: "a PD set point controller that was
    fed points provided by imitation architecture").

    The spline sampled at the servo rate becomes the set points; the tip starts at rest at the first
    point. ``rng`` draws the sensor noise (ripcli.simulate.stylus.simulate). An oriented reproduction
    (issue 30) also commands the tool's orientation ``Reproduction.orientation_at`` at the ticks: the
    run reports the gimbal's reading of the commanded path (``follow_orientation``: no orientation servo,
    the Phantom's wrist is passive), drawn from ``rng`` after the position's noise, so a position-only
    execution is unchanged.
    """
    params = StylusParameters() if params is None else params
    times, setpoints = reproduction.sample(params.rate)
    run = simulate(times, setpoints, params, rng=rng, initial_position=setpoints[0],
                   initial_velocity=np.zeros(reproduction.n_dims))
    if not reproduction.oriented:
        return run
    return follow_orientation(run, hemisphere_continuous(reproduction.orientation_at(run.times)), rng=rng)
