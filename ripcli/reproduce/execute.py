"""Execution of a reproduction on the simulated PD-controlled stylus (paper section 2.1).

Core module: :func:`execute` samples the spline at the servo rate and drives
ripcli.simulate.stylus.simulate with it.
"""

from __future__ import annotations

import numpy as np

from ripcli.reproduce.values import (
    Reproduction,
)
from ripcli.simulate.stylus import StylusParameters, StylusRun, simulate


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
