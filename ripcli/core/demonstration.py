"""The demonstration: the one value that every reader produces and every algorithm consumes.

Core module: numpy only. Times are float seconds from the first sample here; integer nanoseconds
live only at the MCAP boundary (``start_ns`` keeps the absolute origin so a round trip is exact).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.frames import rotation_matrices, to_object_frame, unit_quaternions

UNIT_ULPS = 4  # a tool quaternion whose length is within this many eps of 1 is kept bit for bit (not
#                renormalised: normalising twice can move a component by an ulp, so a rewritten log would drift)
LARGE_EXTENT = 5.0  # m: a desktop haptic trace or scene spanning more than this was surely given in mm


@dataclass(frozen=True, eq=False)
class FiducialTrack:
    """Where one fiducial (scene object) is over time; piecewise constant between updates.

    The paper's eq. 3 subtracts x_fid,j(t), so a fiducial may move during a demonstration.

    times : ndarray of shape (m,)        s, from the demonstration's first sample, strictly increasing
    positions : ndarray of shape (m, d)  m, position from each time until the next
    orientations : ndarray of shape (m, 4) or None
                                         unit quaternions (qx, qy, qz, qw), object -> world, from each
                                         time until the next (normalised here); None: a point whose
                                         orientation is unknown (ripcli.core.frames)
    """

    times: FloatArray
    positions: FloatArray
    orientations: FloatArray | None = None

    def __post_init__(self) -> None:
        times = frozen_array(self.times, ndim=1, name="times")
        positions = frozen_array(self.positions, ndim=2, name="positions")
        if len(times) == 0 or len(times) != len(positions):
            raise ValueError(f"a fiducial track needs >= 1 time and one position per time, "
                             f"got {len(times)} times and {len(positions)} positions.")
        if np.any(np.diff(times) <= 0):
            raise ValueError("fiducial track times must be strictly increasing.")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise ValueError("fiducial track has non-finite values.")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        if self.orientations is not None:
            orientations = unit_quaternions(self.orientations)
            if len(orientations) != len(times):
                raise ValueError(f"a fiducial track needs one orientation per time, got {len(orientations)} "
                                 f"for {len(times)} times.")
            object.__setattr__(self, "orientations", orientations)

    @classmethod
    def fixed(cls, position: Any, orientation: Any = None) -> FiducialTrack:
        """A fiducial that never moves (and, given an orientation (4,), never turns)."""
        return cls(times=np.zeros(1), positions=np.asarray(position, dtype=np.float64)[None, :],
                   orientations=None if orientation is None else np.asarray(orientation, dtype=np.float64)[None, :])

    @property
    def oriented(self) -> bool:
        """The track carries an orientation (an object frame), not only a point."""
        return self.orientations is not None

    def orientation_at(self, times: FloatArray) -> FloatArray:
        """Quaternion (x, y, z, w) in force at each time, shape (n, 4); ValueError for a point track."""
        if self.orientations is None:
            raise ValueError("this fiducial is a point: it has no orientation.")
        return self.orientations[self._index(times)]

    def rotation_at(self, times: FloatArray) -> FloatArray:
        """R_j(t) (object -> world) in force at each time, shape (n, d, d) (ripcli.core.frames)."""
        return rotation_matrices(self.orientation_at(times), self.positions.shape[1])

    def _index(self, times: FloatArray) -> NDArray[np.intp]:
        index = np.searchsorted(self.times, np.asarray(times, dtype=np.float64), side="right") - 1
        return np.clip(index, 0, len(self.times) - 1)

    @property
    def initial(self) -> FloatArray:
        """The position at the start of the demonstration, shape (d,)."""
        return self.positions[0]

    @property
    def is_static(self) -> bool:
        moves = len(self.times) > 1 and not bool(np.all(self.positions == self.positions[0]))
        turns = self.orientations is not None and not bool(np.all(self.orientations == self.orientations[0]))
        return not (moves or turns)

    def at(self, times: FloatArray) -> FloatArray:
        """Position in force at each time, shape (n, d); before the first update, the first."""
        return self.positions[self._index(times)]


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One recorded demonstration of a behaviour.

    times : ndarray of shape (n,)        s from the first sample (times[0] == 0), strictly increasing
    positions : ndarray of shape (n, d)  m, manipulator (stylus tip) position x_m(t); d is 2 or 3
    fiducials : mapping name -> FiducialTrack, the scene objects ("fiducials", section 2.1)
    start_ns : int                       ns, absolute log time of the first sample
    metadata : mapping of JSON-compatible values (scenario, source, seed, ...)
    orientations : ndarray of shape (n, 4) or None
                                         the tool's orientation (tool -> world) at each sample, unit
                                         quaternions (qx, qy, qz, qw), 3-D traces only; made unit and
                                         hemisphere-continuous here (q and -q are one rotation, so each
                                         sample takes the sign nearer its predecessor); None: position only
    """

    times: FloatArray
    positions: FloatArray
    fiducials: Mapping[str, FiducialTrack]
    start_ns: int = 0
    metadata: Mapping[str, Any] = field(default_factory=dict)
    orientations: FloatArray | None = None

    def __post_init__(self) -> None:
        times = frozen_array(self.times, ndim=1, name="times")
        positions = frozen_array(self.positions, ndim=2, name="positions")
        if len(times) < 2 or len(times) != len(positions):
            raise ValueError(f"a demonstration needs >= 2 samples and one position per time, "
                             f"got {len(times)} times and {len(positions)} positions.")
        if positions.shape[1] not in (2, 3):
            raise ValueError(f"positions must be 2-D or 3-D, got {positions.shape[1]} columns.")
        if not (np.all(np.isfinite(times)) and np.all(np.isfinite(positions))):
            raise ValueError("demonstration has non-finite samples.")
        if np.any(np.diff(times) <= 0):
            raise ValueError("demonstration times must be strictly increasing.")
        for name, track in self.fiducials.items():
            if track.positions.shape[1] != positions.shape[1]:
                raise ValueError(f"fiducial {name!r} is {track.positions.shape[1]}-D but the "
                                 f"trace is {positions.shape[1]}-D.")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "fiducials", MappingProxyType(dict(self.fiducials)))
        object.__setattr__(self, "start_ns", int(self.start_ns))
        object.__setattr__(self, "metadata", MappingProxyType(dict(self.metadata)))
        if self.orientations is not None:
            object.__setattr__(self, "orientations", self._tool_orientations(self.orientations))

    def _tool_orientations(self, values: Any) -> FloatArray:
        if self.positions.shape[1] != 3:
            raise ValueError("a tool orientation needs a 3-D trace; this one is 2-D.")
        q = np.array(unit_quaternions(values))
        given = np.asarray(values, dtype=np.float64)
        exact = np.abs(np.linalg.norm(given, axis=1) - 1.0) <= UNIT_ULPS * np.finfo(np.float64).eps
        q[exact] = given[exact]  # unit to rounding already: kept as given, so a log's round trip is exact
        if len(q) != len(self.times):
            raise ValueError(f"a demonstration needs one orientation per sample, got {len(q)} "
                             f"for {len(self.times)} samples.")
        return frozen_array(hemisphere_continuous(q), ndim=2, name="orientations")

    @property
    def oriented(self) -> bool:
        """The trace carries the tool's orientation, not only its position."""
        return self.orientations is not None

    @property
    def n_samples(self) -> int:
        return len(self.times)

    @property
    def n_dims(self) -> int:
        return int(self.positions.shape[1])

    @property
    def duration(self) -> float:
        """s, time of the last sample."""
        return float(self.times[-1])

    def fiducial_at(self, name: str, times: FloatArray | None = None) -> FloatArray:
        """x_fid,j(t) of eq. 3 at ``times`` (default: every sample time), shape (n, d)."""
        return self.fiducials[name].at(self.times if times is None else times)

    def relative_to(self, name: str) -> FloatArray:
        """x_rel,j(t) = x_m(t) - x_fid,j(t), eq. 3, shape (n, d)."""
        return self.positions - self.fiducial_at(name)

    def relative_in_frame(self, name: str) -> FloatArray:
        """R_j(t)^T (x_m(t) - x_fid,j(t)): eq. 3 in fiducial j's own frame, shape (n, d).

        Tracks are piecewise constant, so one rotation per update is applied to its run of samples.
        """
        track = self.fiducials[name]
        index = track._index(self.times)
        rotations = track.rotation_at(track.times)[index]
        return to_object_frame(self.positions, track.positions[index], rotations)


def hemisphere_continuous(quaternions: FloatArray) -> FloatArray:
    """The same rotations with each quaternion's sign chosen so that consecutive ones have a
    non-negative dot product (q and -q are one rotation; a trace must not jump between the two)."""
    q = np.asarray(quaternions, dtype=np.float64)
    if len(q) < 2:
        return q.copy()
    flips = np.concatenate([[False], np.einsum("ij,ij->i", q[1:], q[:-1]) < 0])
    signs = np.where(np.logical_xor.accumulate(flips), -1.0, 1.0)
    return q * signs[:, None]


def speeds_at(demo: Demonstration, indices: Sequence[int] | np.ndarray) -> FloatArray:
    """m/s, the manipulator's speed at samples ``indices``: central differences over about 50 ms."""
    at = np.asarray(indices, dtype=np.int64)
    half = np.maximum(np.searchsorted(demo.times, demo.times[at] + 0.025) - at, 1)
    first, last = np.maximum(at - half, 0), np.minimum(at + half, demo.n_samples - 1)
    return np.linalg.norm(demo.positions[last] - demo.positions[first], axis=1) / (demo.times[last] - demo.times[first])


def median_speed(demo: Demonstration) -> float:
    """m/s, the median of :func:`speeds_at` over up to 512 evenly spaced samples: what a RIP's speed is
    measured against, so a stop is near 0 whatever the units, the rate or the sensor noise (which sets
    a dwell's apparent speed)."""
    return float(np.median(speeds_at(demo, np.unique(np.linspace(0, demo.n_samples - 1,
                                                                 min(demo.n_samples, 512)).astype(np.int64)))))
