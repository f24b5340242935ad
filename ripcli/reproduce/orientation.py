r"""The tool's orientation along a reproduced path (issue 30; docs/design.md, "The tool's orientation").

Core module: numpy only. After the positions (section 2.2.2), each segment's orientation is read off
its SegmentOrientation mixture over (t, r) at every accepted knot time T by Gaussian mixture
regression, r(T) = E[r | t = T] (the most likely orientation at T; where the segment took several
routes, the components of the route the positions take). At a RIP that carries an orientation the
path's ends are bent onto it (the RIP's mean rotation, in the scene's frame of its fiducial), a
correction across the segment in the tangent space weighted by the smoothstep 3u^2 - 2u^3 of the
segment's phase u (so the correction turns no faster at a RIP than elsewhere), as positions are
pinned at RIPs. The knot orientations are q_world = F^-1 exp_b(r): b the base rotation, F the
world -> orientation axes (the scene's rotation of the segment's orientation fiducial, or the
segment normalisation's rotation). Both variants, literal and robust, call it with their knots; an
aligned segment's knots sit at its mixture's (aligned) times.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ripcli.core import rotations
from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import hemisphere_continuous
from ripcli.errors import RipcliWarning
from ripcli.gmm import GaussianMixture, regress
from ripcli.model import BehaviourModel, ModelRip, SegmentModel
from ripcli.reproduce.values import SegmentPath


def conditional_tangents(mixture: GaussianMixture, times: FloatArray) -> FloatArray:
    """r at each knot time: GMR of the (t, r) mixture on t (the module docstring), shape (m, 3)."""
    return regress(mixture, np.asarray(times, dtype=np.float64))[0]


def rip_world_orientation(rip: ModelRip, orientations: Mapping[str, FloatArray]) -> FloatArray | None:
    """The RIP's tool orientation in a scene's world axes (q_j q_rip), or None if it carries none."""
    if rip.orientation is None:
        return None
    if rip.orientation_frame is None:
        return rip.orientation
    return rotations.multiply(rotations.unit(orientations[rip.orientation_frame]), rip.orientation)


def segment_orientations(segment: SegmentModel, path: SegmentPath, pins: tuple[FloatArray | None, FloatArray | None],
                         orientations: Mapping[str, FloatArray]) -> FloatArray:
    """World quaternions (q, 4) at the path's accepted knots, bent onto the RIP orientations ``pins``
    (start, end; None: not pinned); ``orientations``: the scene's fiducial quaternions."""
    assert segment.orientation is not None
    base = segment.orientation.base
    mixture = segment.orientation.route_mixture(segment.majority_route)  # the route the positions take
    accepted = path.accepted
    grid = path.grid[accepted]
    r = conditional_tangents(mixture, grid)
    if segment.orientation.frame is not None:  # world -> the fiducial's axes
        frame = rotations.conjugate(rotations.unit(orientations[segment.orientation.frame]))
    else:  # world -> the segment's normalised axes
        frame = rotations.from_matrix(path.normalisation.rotation)
    span = grid[-1] - grid[0]
    u = (grid - grid[0]) / span if span > 0 else np.zeros(len(grid))
    s = u * u * (3.0 - 2.0 * u)  # smoothstep: the correction's rate is 0 at both ends (no kink at a RIP)
    for pin, weight, at in ((pins[0], 1.0 - s, 0), (pins[1], s, -1)):
        if pin is not None:
            target = rotations.log_map(base, rotations.multiply(frame, pin)[None, :])[0]
            r = r + weight[:, None] * (target - r[at])[None, :]
    local = rotations.exp_map(base, r)
    return rotations.multiply(rotations.conjugate(frame), local)


def path_orientations(model: BehaviourModel, paths: Sequence[SegmentPath], orientations: Mapping[str, FloatArray],
                      n_knots: int) -> FloatArray | None:
    """The tool's orientation at every knot of the joined path (``behaviour.join_segments``' rule: a knot
    shared at a join appears once), shape (n_knots, 4), hemisphere-continuous; None for a position-only
    model, or (with a warning) a scene that does not give the orientation of a fiducial whose frame a
    RIP's orientation is in."""
    if not model.oriented:
        return None
    missing = [name for name in model.orientation_fiducials if name not in orientations]
    if missing:
        warnings.warn(f"the model holds the tool's orientation relative to fiducial(s) {', '.join(missing)}, "
                      f"which the scene gives as a point only; the path is position only (give "
                      f"\"orientation\": [qx, qy, qz, qw] for {', '.join(missing)}).", RipcliWarning, stacklevel=3)
        return None
    at_rips = [rip_world_orientation(rip, orientations) for rip in model.rips]
    parts: list[FloatArray] = []
    last_time = None
    for path, segment in zip(paths, model.segments, strict=True):
        pins = (None if segment.start_rip is None else at_rips[segment.start_rip],
                None if segment.end_rip is None else at_rips[segment.end_rip])
        q = segment_orientations(segment, path, pins, orientations)
        if parts and last_time is not None and abs(path.knot_times[0] - last_time) < 1e-12:
            parts[-1] = parts[-1][:-1]
        parts.append(q)
        last_time = float(path.knot_times[-1])
    joined = np.vstack(parts)
    if len(joined) != n_knots:
        raise AssertionError(f"orientations for {len(joined)} knots, the path has {n_knots}.")
    return hemisphere_continuous(rotations.unit(joined))
