"""Logs that pass a RIP a chosen distance off: a correct demonstration with its samples near the RIP shifted."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ripcli.core.demonstration import Demonstration
from ripcli.model import BehaviourModel

CORE = 0.003    # m: samples within 2 * distance + CORE of the RIP move rigidly
TAPER = 0.005   # m: beyond that the shift fades out over this much distance


def grasp_off_rip(demo: Demonstration, model: BehaviourModel, r: int, distance: float) -> Demonstration:
    """``demo`` with the part of its trace near RIP ``r`` moved so that its closest approach is ``distance`` (m).

    The samples within 2 distance + CORE of the RIP move rigidly by one vector, which puts the trace's
    closest approach (the polyline's, between samples too) at ``distance`` from the RIP along the
    direction the trace spreads least in there (across the local path, so no other moved sample comes
    closer); beyond, the shift fades out (cosine) over
    TAPER. The RIP's position is its place in the log's own scene (section 2.2.1).
    """
    placed = model.rips[r].locate({name: track.at(demo.times[:1])[0] for name, track in demo.fiducials.items()},
                                  {name: track.orientation_at(demo.times[:1])[0]
                                   for name, track in demo.fiducials.items() if track.oriented})
    offsets = demo.positions - placed
    gaps = np.linalg.norm(offsets, axis=1)
    closest = int(np.argmin(gaps))
    core = 2.0 * distance + CORE
    near = offsets[gaps < core + TAPER]
    across = np.linalg.svd(near - near.mean(axis=0))[2][-1]  # the least-spread direction of the local trace
    shift = placed + distance * across - demo.positions[closest]
    weight = np.clip((core + TAPER - gaps) / TAPER, 0.0, 1.0)
    weight = 0.5 - 0.5 * np.cos(np.pi * weight)
    for _ in range(4):  # the polyline between two noisy samples may pass closer than the closest sample
        moved = demo.positions + weight[:, None] * shift
        shift = shift + (distance - polyline_distance(moved, placed)) * across
    return replace(demo, positions=demo.positions + weight[:, None] * shift)


def polyline_distance(positions: np.ndarray, point: np.ndarray) -> float:
    """m: the least distance from ``point`` to the polyline through ``positions`` (its segments, not only
    its vertices), by the closed-form projection onto each segment."""
    a, b = positions[:-1], positions[1:]
    step = b - a
    length2 = np.einsum("ij,ij->i", step, step)
    fraction = np.clip(np.einsum("ij,ij->i", point - a, step) / np.where(length2 > 0, length2, 1.0), 0.0, 1.0)
    return float(np.linalg.norm(a + fraction[:, None] * step - point, axis=1).min())
