r"""Seeded scenes in which two models are both reproduced (``ripcli diff``'s behaviour level).

A model stores its fiducials' names, not where they stood in the demonstrations, so the scenes are
generated from the names: the line-drawing task's three fiducials (``start``, ``ink_cup``, ``paper``)
are placed as its synthetic demonstrator places them (``ripcli.simulate.scenarios.random_scene``,
``random_turned_scene`` when the paper's frame is used); any other set uniformly in
:data:`GENERIC_BOX` (m, the Phantom Premium's workspace about the origin, z from the table up), with a
uniform yaw about +z for each fiducial whose orientation a model needs. Scenes in which either
model cannot be reproduced are reported by the caller, not hidden here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.frames import yaw_quaternion
from ripcli.model import BehaviourModel
from ripcli.simulate import scenarios

__all__ = ["GENERIC_BOX", "Generated", "shared_scenes"]

GENERIC_BOX = ((-0.15, 0.15), (-0.10, 0.10), (0.0, 0.15))  # m per axis: x, y, z

Generated = tuple[dict[str, FloatArray], dict[str, FloatArray]]  # (fiducials, orientations)


def shared_scenes(models: Sequence[BehaviourModel], n: int, rng: np.random.Generator) -> list[Generated]:
    """``n`` scenes (fiducial positions (d,) m, orientations (4,)) giving every fiducial the models need."""
    names = sorted({name for model in models for name in model.required_fiducials})
    oriented = sorted({name for model in models for name in model.oriented_fiducials})
    n_dims = models[0].n_dims
    line_drawing = n_dims == 3 and set(names) <= set(scenarios.LINE_DRAWING_FIDUCIALS) and set(oriented) <= {"paper"}
    scenes: list[Generated] = []
    for _ in range(int(n)):
        if line_drawing and oriented:
            fiducials, yaw = scenarios.random_turned_scene(rng)
            orientations = {"paper": yaw_quaternion(yaw)}
        elif line_drawing:
            fiducials, orientations = scenarios.random_scene(rng), {}
        else:
            fiducials = {name: np.array([rng.uniform(*GENERIC_BOX[k]) for k in range(n_dims)]) for name in names}
            orientations = {name: yaw_quaternion(float(rng.uniform(-math.pi, math.pi))) for name in oriented}
        scenes.append(({name: np.asarray(fiducials[name], dtype=np.float64) for name in names}, orientations))
    return scenes
