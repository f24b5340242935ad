"""A 2-D loop 16 cm across whose own chord is 3 cm, and demonstrations of it: the cases for choosing
a segment's normalisation (FULL or TRANSLATE) by held-out likelihood in the world."""

from __future__ import annotations

import numpy as np

from ripcli.core.demonstration import Demonstration, FiducialTrack

TIMES = np.linspace(0.0, 2.0, 400)
TAU = TIMES / TIMES[-1]
# a loop 16 cm across whose own chord is 3 cm: turning it with a noisy chord moves it a lot
LOOP = np.column_stack([0.03 * TAU + 0.08 * np.sin(2 * np.pi * TAU), 0.08 * (1 - np.cos(2 * np.pi * TAU))])


def loop_paths(kind: str, rng: np.random.Generator, n: int = 6) -> list[np.ndarray]:
    """World paths of one loop: "world" keeps its world orientation while its end moves ~1 cm; "chord"
    turns (+-57 degrees) and stretches with its chord; "same" is one scene (ends alike up to noise)."""
    paths = []
    for _ in range(n):
        start = rng.uniform(-0.2, 0.2, 2)
        if kind == "world":
            path = start + LOOP + np.outer(TAU, rng.normal(0.0, 0.01, 2))
        elif kind == "chord":
            a, s = rng.uniform(-1.0, 1.0), rng.uniform(0.7, 1.4)
            path = start + s * LOOP @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
        else:
            path = start + LOOP
        paths.append(path + rng.normal(0.0, 3e-4, path.shape))
    return paths


def loop_demo(path: np.ndarray) -> Demonstration:
    return Demonstration(times=TIMES, positions=path, fiducials={"start": FiducialTrack.fixed(path[0]),
                                                                  "goal": FiducialTrack.fixed(path[-1])})
