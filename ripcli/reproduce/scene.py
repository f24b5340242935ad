"""The new scene checked against the model, and section 2.2.1: where the RIPs are in it.

Core module. The scene-check sequence runs once (:func:`check_scene`): the fiducials the model needs
(:func:`check_scene_fiducials`), the orientations its object-frame RIPs need
(:func:`check_scene_orientations`), the RIPs located (2.2.1, :func:`locate_rips`), no obstacle
containing a RIP (:func:`check_obstacles`). Per segment, the normalisation of section 2.1.3 built
from the located RIPs (:func:`segment_normalisation`) and the pinned ends it maps them to
(:func:`segment_pins`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ripcli.core.arrays import FloatArray
from ripcli.core.demonstration import LARGE_EXTENT
from ripcli.core.frames import in_object_frame, rotation_matrix, unit_quaternions
from ripcli.core.normalisation import (
    FULL,
    MIN_FULL_LENGTH,
    TRANSLATE,
    Normalisation,
    normalisation_between,
    piece_in_object_frame,
)
from ripcli.core.obstacles import Obstacle, ObstacleField, as_obstacles
from ripcli.errors import DataError, RipcliWarning, SceneError
from ripcli.model import BehaviourModel, SegmentModel


def check_scene_fiducials(model: BehaviourModel, fiducials: Mapping[str, FloatArray], *,
                          source: str = "scene", warn: bool = True) -> dict[str, FloatArray]:
    """The scene's fiducials the model can use, as (d,) float arrays; SceneError if it cannot.

    Missing required fiducials (all named), a wrong dimension or a non-finite coordinate are errors;
    fiducials the model has never seen are warned about (RipcliWarning, with ``warn``) and ignored, and
    so are fiducials spread over more than LARGE_EXTENT m (a scene given in mm).
    """
    missing = [name for name in model.required_fiducials if name not in fiducials]
    if missing:
        raise SceneError(f"{source}: missing fiducial(s) {', '.join(missing)} that the model needs "
                         f"(the model uses {', '.join(model.required_fiducials)}).")
    unknown = sorted(name for name in fiducials if name not in model.fiducials)
    if unknown and warn:
        warnings.warn(f"{source}: ignoring fiducial(s) {', '.join(unknown)} unknown to the model "
                      f"(it knows {', '.join(model.fiducials)}).", RipcliWarning, stacklevel=2)
    checked: dict[str, FloatArray] = {}
    for name, value in fiducials.items():
        if name in unknown:
            continue
        point = np.asarray(value, dtype=np.float64)
        if point.shape != (model.n_dims,):
            raise SceneError(f"{source}: fiducial {name!r} has {point.size} coordinate(s); the model is "
                             f"{model.n_dims}-D (give {model.n_dims} numbers).")
        if not np.all(np.isfinite(point)):
            raise SceneError(f"{source}: fiducial {name!r} has a non-finite coordinate {point.tolist()}.")
        checked[name] = point
    extent = float(np.ptp(np.array(list(checked.values())), axis=0).max()) if len(checked) > 1 else 0.0
    if extent > LARGE_EXTENT and warn:  # as record replay warns of a trace: scenes are in metres
        warnings.warn(f"{source}: the fiducials span {extent:.4g} m - is the scene in mm? (scenes are in metres)",
                      RipcliWarning, stacklevel=2)
    for i, rip in enumerate(model.rips):
        if len(rip.fiducials) == 2:
            a, b = rip.fiducials
            if np.linalg.norm(checked[a] - checked[b]) < 1e-9:
                raise SceneError(f"{source}: fiducials {a} and {b} coincide; RIP {i} ({rip.label}) lies on the "
                                 f"line through them, so they must be apart.")
    return checked


def check_scene_orientations(model: BehaviourModel, orientations: Mapping[str, FloatArray] | None, *,
                              source: str = "scene") -> dict[str, FloatArray]:
    """The scene's quaternions (x, y, z, w), normalised; SceneError naming every fiducial the model
    needs oriented (its object-frame RIPs') that the scene gives only as a point, or a bad quaternion."""
    given = dict(orientations or {})
    missing = [name for name in model.oriented_fiducials if name not in given]
    if missing:
        raise SceneError(f"{source}: fiducial(s) {', '.join(missing)} given as a point only, but the model "
                         f"places RIPs in their own frame - give {{\"position\": [...], \"orientation\": "
                         f"[qx, qy, qz, qw]}} for {', '.join(missing)}.")
    checked = {}
    for name, value in given.items():
        try:
            checked[name] = unit_quaternions(np.asarray(value, dtype=np.float64).reshape(1, -1))[0]
        except ValueError as exc:
            raise SceneError(f"{source}: fiducial {name!r}: {exc}") from exc
    return checked


def locate_rips(model: BehaviourModel, fiducials: Mapping[str, FloatArray],
                orientations: Mapping[str, FloatArray] | None = None) -> FloatArray:
    """The most likely position of every RIP in the new scene (section 2.2.1), shape (n_rips, d), m;
    object-frame RIPs turn with their fiducial's orientation."""
    if not model.rips:
        return np.zeros((0, model.n_dims))
    return np.array([rip.locate(fiducials, orientations) for rip in model.rips], dtype=np.float64)


def segment_rotations(model: BehaviourModel,
                      orientations: Mapping[str, FloatArray] | None) -> list[FloatArray | None]:
    """Per segment, R_j (object -> world) of the object it is normalised in (None: the world's axes)."""
    out: list[FloatArray | None] = []
    for segment in model.segments:
        frame = model.segment_frame(segment)
        out.append(None if frame is None else rotation_matrix((orientations or {})[frame], model.n_dims))
    return out


def segment_normalisation(segment: SegmentModel, rip_positions: FloatArray,
                          rotation: FloatArray | None = None) -> Normalisation:
    """The normalisation of segment ``segment`` in the new scene: section 2.1.3 with the located RIPs.

    FULL: start RIP -> origin, end RIP -> (1, 0[, 0]). TRANSLATE: shifted to the start RIP, or to the
    end RIP when the segment has no start RIP (as ripcli.characterise.segmentation anchored the training pieces).
    ``rotation``: the segment is in an object's frame (both ends are RIPs in it), R_j of that object
    in the scene (ripcli.core.normalisation.piece_in_object_frame).
    """
    start = None if segment.start_rip is None else rip_positions[segment.start_rip]
    end = None if segment.end_rip is None else rip_positions[segment.end_rip]
    if segment.kind == FULL:
        if start is None or end is None:
            raise DataError("a FULL segment needs a RIP at both ends; the model file is inconsistent.")
        length = float(np.linalg.norm(end - start))
        if length < MIN_FULL_LENGTH:
            raise DataError(f"RIPs {segment.start_rip} and {segment.end_rip} coincide in this scene "
                            f"({length:.3g} m apart) but the model's segment between them needs a direction "
                            f"(move the fiducials apart).")
        if rotation is not None:  # the same map in the object's axes (ripcli.core.frames)
            return in_object_frame(normalisation_between, start, end, rotation, min_length=0.0,
                                   reference=segment.reference)
        return normalisation_between(start, end, min_length=0.0, reference=segment.reference)
    anchor = start if start is not None else end
    if rotation is not None and start is not None:
        return piece_in_object_frame(TRANSLATE, start, end, rotation)
    return normalisation_between(anchor, None)


def segment_pins(segment: SegmentModel, normalisation: Normalisation,
          rip_positions: FloatArray) -> tuple[FloatArray | None, FloatArray | None]:
    """The normalised positions of the segment's RIPs: its fixed start and end (None: free)."""
    def at(rip: int | None) -> FloatArray | None:
        return None if rip is None else normalisation.apply(rip_positions[rip][None])[0]

    start, end = at(segment.start_rip), at(segment.end_rip)
    if segment.kind == FULL:  # exact, not rounded through the map
        d = len(normalisation.origin)
        start, end = np.zeros(d), np.eye(d)[0]
    elif segment.kind == TRANSLATE and start is not None:
        start = np.zeros(len(normalisation.origin))
    elif end is not None:
        end = np.zeros(len(normalisation.origin))
    return start, end


REACH_SIGMAS = 6.0   # a segment's reach: its components' means +- this many standard deviations
REACH_MARGIN = 0.05  # m, with a quarter of the reach's diagonal: how far outside it an obstacle still counts


def path_reach(model: BehaviourModel, rip_positions: FloatArray,
               rotations: Sequence[FloatArray | None] | None = None) -> tuple[FloatArray, FloatArray]:
    """An axis-aligned box (low, high), each (d,) m, that every reproduction in this scene stays in
    with a wide margin: the RIPs' bounding box and each segment's mixture (every component's mean
    +- REACH_SIGMAS standard deviations on each normalised axis, over its time range) mapped into
    the world by the segment's normalisation (section 2.1.3 in the new scene). GMR's conditional
    means and the optimiser's points lie where the density is (section 2.2.2), well inside it."""
    d = model.n_dims
    points = [np.asarray(rip_positions, dtype=np.float64).reshape(-1, d)]
    for k, segment in enumerate(model.segments):
        rotation = None if rotations is None else rotations[k]
        normalisation = segment_normalisation(segment, rip_positions, rotation)
        means = segment.mixture.means[:, 1:]
        spread = REACH_SIGMAS * np.sqrt(np.maximum(np.diagonal(segment.mixture.covariances, axis1=1, axis2=2)[:, 1:],
                                                   0.0))
        low, high = (means - spread).min(axis=0), (means + spread).max(axis=0)
        corners = np.array(np.meshgrid(*zip(low, high, strict=True), indexing="ij")).reshape(d, -1).T
        points.append(normalisation.invert(corners))
    stacked = np.concatenate(points)
    return stacked.min(axis=0), stacked.max(axis=0)


def check_obstacles(model: BehaviourModel, rip_positions: FloatArray, obstacles: Sequence[Obstacle], *,
                    source: str | None = None,
                    rotations: Sequence[FloatArray | None] | None = None) -> ObstacleField | None:
    """The obstacles within the path's reach stacked for the cost; DataError if one swallows a RIP
    (the path must reach it).

    Obstacles farther than a quarter of the reach box's diagonal + REACH_MARGIN from :func:`path_reach` are left
    out: none of them can come within the clearance margin of any path the model gives, and they
    would cost memory and time per point (20,000 spheres far from the path once took 5.2 GB).
    ``rotations``: each segment's object rotation (:func:`segment_rotations`; None: world axes).
    ``source`` (the scene file) starts every message when given.
    """
    prefix = "" if source is None else f"{source}: "
    shapes = as_obstacles(obstacles)
    if not shapes:
        return None
    try:
        field = ObstacleField.of(shapes, model.n_dims)
    except ValueError as exc:
        raise SceneError(f"{prefix}{exc} (give every obstacle {model.n_dims} coordinates)") from exc
    if len(rip_positions) and model.segments:
        low, high = path_reach(model, rip_positions, rotations)
        field = field.near_box(low, high, 0.25 * float(np.linalg.norm(high - low)) + REACH_MARGIN)
        if not len(field):  # every obstacle out of reach: the cost has none to keep clear of
            return None
    if len(rip_positions):
        distance = field.signed_distances(rip_positions)
        inside = np.argwhere(distance < 0.0)
        if len(inside):
            r, o = (int(v) for v in inside[0])
            position = ", ".join(f"{v:.4g}" for v in rip_positions[r])
            raise DataError(f"{prefix}{field.obstacles[o].label} contains RIP {r} ({model.rips[r].label}) at "
                            f"({position}), {-distance[r, o]:.3g} m deep; the path must pass through that "
                            f"RIP (move the obstacle or the fiducials).")
    return field


@dataclass(frozen=True, eq=False)
class CheckedScene:
    """A scene checked against a model (:func:`check_scene`), ready to reproduce in.

    fiducials : mapping name -> ndarray (d,), m     the fiducials the model uses
    orientations : mapping name -> ndarray (4,)     unit quaternions (x, y, z, w) of the oriented ones
    rip_positions : ndarray of shape (n_rips, d)    m, every RIP located in the scene (section 2.2.1)
    rotations : tuple of ndarray (d, d) or None     per segment, R_j (object -> world) of the object
                                                    it is normalised in (None: the world's axes)
    field : ObstacleField or None                   the obstacles stacked for the cost (None: none)
    """

    fiducials: Mapping[str, FloatArray]
    orientations: Mapping[str, FloatArray]
    rip_positions: FloatArray
    rotations: tuple[FloatArray | None, ...]
    field: ObstacleField | None


def check_scene(model: BehaviourModel, fiducials: Mapping[str, FloatArray],
                orientations: Mapping[str, FloatArray] | None = None, obstacles: Sequence[Obstacle] = (), *,
                source: str | None = None, warn: bool = True) -> CheckedScene:
    """The scene-check sequence, once: fiducials, orientations, the RIPs located (2.2.1), obstacles.

    SceneError for an unusable scene, DataError when an obstacle contains a RIP. ``source`` (the scene
    file) starts every message (without it the fiducial and orientation messages start "scene");
    ``warn``: warn of fiducials unknown to the model and of a scene that looks like mm
    (:func:`check_scene_fiducials`).
    """
    named = "scene" if source is None else source
    checked = check_scene_fiducials(model, fiducials, source=named, warn=warn)
    turned = check_scene_orientations(model, orientations, source=named)
    rip_positions = locate_rips(model, checked, turned)
    rotations = tuple(segment_rotations(model, turned))
    field = check_obstacles(model, rip_positions, obstacles, source=source, rotations=rotations)
    return CheckedScene(fiducials=checked, orientations=turned, rip_positions=rip_positions,
                        rotations=rotations, field=field)
