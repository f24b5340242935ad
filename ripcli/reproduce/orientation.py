r"""The tool's orientation along a reproduced path (issue 30; docs/design.md, "The tool's orientation").

Core module: numpy only. After the positions (section 2.2.2), each segment's orientation is read off
its SegmentOrientation mixture over (t, x_n, r) at every accepted knot:

    r(T) = sum_k h_k(T, x_n(T)) (mu_k^r + Sigma_k^{r,t} / Sigma_k^{t,t} (T - mu_k^t))

-- Gaussian mixture regression of r on T (the most likely orientation at T), with each component's
weight h_k from the knot's (T, x_n), so where the demonstrations took several routes the orientation
is the route's the path takes; the means are conditioned on T alone, so a detour round an obstacle
(x_n far from every demonstration) does not extrapolate a component's linear gain on x into a
wild rotation. At a RIP that carries an orientation the path's ends are bent onto it (the RIP's mean
rotation, in the scene's frame of its fiducial), a correction linear in T across the segment in the
tangent space, as positions are pinned at RIPs. The knot orientations are q_world = R^T exp_b(r)
(R the segment normalisation's rotation, b its base rotation). Both variants, literal and robust,
call it with their knots; an aligned segment's knots sit at its mixture's (aligned) times.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence

import numpy as np

from ripcli.core import rotations
from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import hemisphere_continuous
from ripcli.errors import RipcliWarning
from ripcli.gmm import GaussianMixture, marginal, responsibilities
from ripcli.model import BehaviourModel, ModelRip, SegmentModel
from ripcli.reproduce.values import SegmentPath


def conditional_tangents(mixture: GaussianMixture, times: FloatArray, normalised: FloatArray) -> FloatArray:
    """r at each knot (module docstring): weights from (T, x_n), means regressed on T; shape (m, 3)."""
    n_in = 1 + normalised.shape[1]
    inputs = np.column_stack([times, normalised])
    h = responsibilities(inputs, marginal(mixture, range(n_in)))                       # (m, K)
    out = np.arange(n_in, n_in + 3)
    gain = mixture.covariances[:, out, 0] / mixture.covariances[:, 0, 0][:, None]      # (K, 3)
    means = mixture.means[None, :, out] + gain[None] * (times[:, None, None] - mixture.means[None, :, 0, None])
    return np.einsum("mk,mko->mo", h, means)


def rip_world_orientation(rip: ModelRip, orientations: Mapping[str, FloatArray]) -> FloatArray | None:
    """The RIP's tool orientation in a scene's world axes (q_j q_rip), or None if it carries none."""
    if rip.orientation is None:
        return None
    if rip.orientation_frame is None:
        return rip.orientation
    return rotations.multiply(rotations.unit(orientations[rip.orientation_frame]), rip.orientation)


def segment_orientations(segment: SegmentModel, path: SegmentPath, pins: tuple[FloatArray | None, FloatArray | None]
                         ) -> FloatArray:
    """World quaternions (q, 4) at the path's accepted knots, bent onto the RIP orientations ``pins``
    (start, end; None: not pinned)."""
    assert segment.orientation is not None
    base, mixture = segment.orientation.base, segment.orientation.mixture
    accepted = path.accepted
    grid, normalised = path.grid[accepted], path.normalised[accepted]
    r = conditional_tangents(mixture, grid, normalised)
    frame = rotations.from_matrix(path.normalisation.rotation)  # world -> normalised axes
    span = grid[-1] - grid[0]
    s = (grid - grid[0]) / span if span > 0 else np.zeros(len(grid))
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
        q = segment_orientations(segment, path, pins)
        if parts and last_time is not None and abs(path.knot_times[0] - last_time) < 1e-12:
            parts[-1] = parts[-1][:-1]
        parts.append(q)
        last_time = float(path.knot_times[-1])
    joined = np.vstack(parts)
    if len(joined) != n_knots:
        raise AssertionError(f"orientations for {len(joined)} knots, the path has {n_knots}.")
    return hemisphere_continuous(rotations.unit(joined))
