"""Oriented demonstrations built directly (issue 30's tests, before and beside ``record synth --scenario pour``):
a jug carried upright from ``start`` to a point above a ``cup`` whose yaw turns from scene to scene,
tilted about the cup's own x axis there, and carried back; wrong variants ``no-tilt`` and ``wrong-way``."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ripcli.core.demonstration import Demonstration, FiducialTrack

TILT_DEGREES = 100.0
POUR_OFFSET = np.array([0.0, -0.06, 0.12])  # m, in the cup's axes: the jug's lip above the cup
START = np.array([0.0, 0.0, 0.1])


def cup_pose(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A cup 25-40 cm from the start, turned -60..60 degrees about the vertical."""
    position = np.array([0.3 + rng.uniform(-0.05, 0.1), rng.uniform(-0.15, 0.15), 0.0])
    return position, Rotation.from_rotvec([0, 0, rng.uniform(-np.pi / 3, np.pi / 3)]).as_quat()


def pour_point(cup: np.ndarray, cup_q: np.ndarray) -> np.ndarray:
    return cup + Rotation.from_quat(cup_q).apply(POUR_OFFSET)


def _minimum_jerk(tau: np.ndarray) -> np.ndarray:
    tau = np.clip(tau, 0.0, 1.0)
    return 10 * tau**3 - 15 * tau**4 + 6 * tau**5


def pour(rng: np.random.Generator, *, variant: str = "correct", scene: tuple[np.ndarray, np.ndarray] | None = None,
         rate: float = 50.0, orientation_noise_deg: float = 1.5, position_noise: float = 0.0005) -> Demonstration:
    """One pour: carry 1.2-1.6 s, rest and tilt over 1.4-1.8 s, carry back 1.2-1.6 s (timing varies)."""
    cup, cup_q = scene if scene is not None else cup_pose(rng)
    carry, dwell, back = rng.uniform(1.2, 1.6), rng.uniform(1.4, 1.8), rng.uniform(1.2, 1.6)
    duration = carry + dwell + back
    t = np.arange(0.0, duration, 1.0 / rate)
    target = pour_point(cup, cup_q) + rng.normal(0, 0.001, 3)
    there = _minimum_jerk(t / carry) - _minimum_jerk((t - carry - dwell) / back)
    positions = START + there[:, None] * (target - START) + rng.normal(0, position_noise, (len(t), 3))
    tilt = {"correct": TILT_DEGREES, "no-tilt": 0.0, "wrong-way": -TILT_DEGREES}[variant]
    # the jug's own wobble: a constant offset per demonstration plus a slow drift
    wobble = Rotation.from_rotvec(rng.normal(0, np.radians(orientation_noise_deg), 3))
    upright = Rotation.from_quat(cup_q)  # upright, facing the cup as it is carried
    poured = Rotation.from_quat(cup_q) * Rotation.from_rotvec([np.radians(tilt), 0, 0])
    keys = Slerp([0.0, 1.0], Rotation.concatenate([upright, poured]))
    phase = _minimum_jerk((t - carry - 0.2 * dwell) / (0.3 * dwell)) - _minimum_jerk((t - carry - 0.6 * dwell) /
                                                                                      (0.3 * dwell))
    orientations = (keys(np.clip(phase, 0, 1)) * wobble).as_quat()
    fiducials = {"start": FiducialTrack.fixed(START), "cup": FiducialTrack.fixed(cup, cup_q)}
    return Demonstration(times=t, positions=positions, fiducials=fiducials, orientations=orientations,
                         metadata={"scenario": "pour", "variant": variant})


def pours(seed: int, n: int, *, variant: str = "correct") -> list[Demonstration]:
    rng = np.random.default_rng(seed)
    return [pour(rng, variant=variant) for _ in range(n)]
