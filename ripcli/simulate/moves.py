"""The simulated demonstrator's script: a set-point trajectory as a sum of minimum-jerk submovements
with bell-shaped bows, the one way every scenario (the line drawing, the pour) plans its moves.

Each move i adds displacement_i s(tau_i) + bow_i bell(tau_i), tau_i = clip((t - t_i) / T_i, 0, 1), so
the trajectory is twice continuously differentiable wherever moves start and end. Submovements that
chain through a via point overlap by ``BLEND`` of the first's duration.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray

BLEND = 0.1  # fraction of a move's duration by which the next move through a via point overlaps it


def minimum_jerk(tau: FloatArray) -> FloatArray:
    """s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5: 0 -> 1 with zero velocity and acceleration at both ends."""
    return tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))


def bell(tau: FloatArray) -> FloatArray:
    """64 tau^3 (1 - tau)^3: 0 at both ends (with zero slope and curvature), 1 at the middle."""
    return 64.0 * (tau * (1.0 - tau)) ** 3


class MoveScript:
    """Moves in order, each starting when the last ends (or, blended, just before), with the
    demonstrator's timing varied by ``geometry.timing_spread`` (a fraction either way)."""

    def __init__(self, start: FloatArray, rng: np.random.Generator, geometry: Any) -> None:
        self.rng, self.g = rng, geometry
        self.origin = np.array(start, dtype=np.float64)
        self.at = self.origin.copy()  # m, where the moves so far end
        self.free_at = 0.0  # s, when the last move ends (the next unblended move starts here)
        self.moves: list[tuple[float, float, FloatArray, FloatArray]] = []  # (t_i, T_i, displacement, bow)
        self.events: list[tuple[str, float]] = []

    def spread(self) -> float:
        return float(self.rng.uniform(1.0 - self.g.timing_spread, 1.0 + self.g.timing_spread))

    def pause(self, seconds: float) -> None:
        self.free_at += seconds * self.spread()

    def mark(self, name: str) -> None:
        self.events.append((name, self.free_at))

    def move(self, target: FloatArray, base: float, speed: float, *, bow: FloatArray | None = None,
             blend: bool = False) -> float:
        """Move to ``target`` in (base + distance / speed) s, varied; ``blend`` overlaps the last move.
        Returns the move's duration, s."""
        displacement = np.asarray(target, dtype=np.float64) - self.at
        duration = (base + float(np.linalg.norm(displacement)) / (speed * self.spread())) * self.spread()
        begin = self.free_at
        if blend and self.moves:
            last_begin, last_duration, _, _ = self.moves[-1]
            if last_begin + last_duration == self.free_at:  # no pause since: chain through the via point
                begin = last_begin + (1.0 - BLEND) * last_duration
        self.moves.append((begin, duration, displacement, np.zeros(3) if bow is None else bow))
        self.at = self.at + displacement
        self.free_at = max(self.free_at, begin + duration)
        return duration

    def setpoints(self, times: FloatArray) -> FloatArray:
        """(n, 3) m, the planned position at ``times``: the sum of the moves."""
        begin, duration, displacement, bow = (np.array(column) for column in zip(*self.moves, strict=True))
        tau = np.clip((times[None, :] - begin[:, None]) / duration[:, None], 0.0, 1.0)
        return self.origin + minimum_jerk(tau).T @ displacement + bell(tau).T @ bow
