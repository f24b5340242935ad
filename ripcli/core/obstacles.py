"""Obstacles of a scene as signed-distance shapes, for the collision term of reproduction.

Core module (numpy only). The paper (section 1, 2.2) proposes collision avoidance "in the form of
something like a potential field" as another cost term of the path optimiser; the potential is built
on the signed distance of a point to each obstacle: negative inside, zero on the surface, positive
outside, in metres. Shapes work in 2-D (disc, rectangle) and 3-D (ball, box) alike.

Every shape keeps the :class:`Shape` protocol: its scene-file key and body (``kind``, ``fields``,
``to_json``), its numbers for the scene's limits (``coordinates``), its signed distance, its Foxglove
primitive (``scene_primitive``) and its outline in a figure (``outline``). The readers, writers and
figures call these and never ask which shape they hold, so a new shape is a class here, one entry in
SHAPES (and Obstacle), its kernel in :class:`ObstacleField`, and its parser in ripcli.io.scene.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array


class Outline(NamedTuple):
    """A shape's exact projection onto a plane of a figure: ``kind`` "circle" (``xy`` the centre,
    ``size`` (radius,)) or "rectangle" (``xy`` the lower-left corner, ``size`` (width, height))."""

    kind: str
    xy: tuple[float, float]
    size: tuple[float, ...]


class Shape(Protocol):
    """What every obstacle shape provides (the readers, writers, figures and cost use only this)."""

    kind: ClassVar[str]                # the scene file's key: {"<kind>": {<fields>}}
    fields: ClassVar[tuple[str, ...]]  # the body's keys, also the attributes as_obstacles reads
    name: str                          # how messages name it (e.g. ``obstacles[0]``)

    @property
    def n_dims(self) -> int: ...

    @property
    def label(self) -> str: ...

    def signed_distance(self, points: FloatArray) -> FloatArray: ...

    def to_json(self) -> dict[str, Any]: ...

    def coordinates(self) -> FloatArray: ...

    def scene_primitive(self) -> tuple[str, FloatArray, FloatArray]: ...

    def outline(self, i: int, j: int, scale: float = 1.0) -> Outline: ...


def _points(points: FloatArray, n_dims: int) -> FloatArray:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim == 1:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != n_dims:
        raise ValueError(f"points must have shape (n, {n_dims}) for a {n_dims}-D obstacle, "
                         f"got {array.shape}.")
    return array


@dataclass(frozen=True, eq=False)
class Sphere:
    """A ball (3-D) or disc (2-D).

    centre : ndarray of shape (d,)  m
    radius : float                  m, >= 0 (0: a point to keep the clearance from)
    name : str                      how messages name it (e.g. ``obstacles[0]``)
    """

    kind: ClassVar[str] = "sphere"
    fields: ClassVar[tuple[str, ...]] = ("centre", "radius")

    centre: FloatArray
    radius: float
    name: str = "sphere"

    def __post_init__(self) -> None:
        centre = frozen_array(self.centre, ndim=1, name="centre")
        if centre.shape[0] not in (2, 3) or not np.all(np.isfinite(centre)):
            raise ValueError(f"a sphere's centre must be 2 or 3 finite numbers, got {centre.tolist()}.")
        if not (np.isfinite(self.radius) and self.radius >= 0):
            raise ValueError(f"a sphere's radius must be finite and >= 0, got {self.radius}.")
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "radius", float(self.radius))

    @property
    def n_dims(self) -> int:
        return int(self.centre.shape[0])

    @property
    def label(self) -> str:
        centre = ", ".join(f"{v:.4g}" for v in self.centre)
        return f"{self.name} (sphere at ({centre}), radius {self.radius:.4g} m)"

    def signed_distance(self, points: FloatArray) -> FloatArray:
        """|p - centre| - radius for each point, shape (n,), m."""
        p = _points(points, self.n_dims)
        return np.linalg.norm(p - self.centre, axis=1) - self.radius

    def to_json(self) -> dict[str, Any]:
        """The scene file's body of this shape."""
        return {"centre": self.centre.tolist(), "radius": self.radius}

    def coordinates(self) -> FloatArray:
        """Every coordinate and length, m (the scene's limits check): the centre, then the radius."""
        return np.append(self.centre, self.radius)

    def scene_primitive(self) -> tuple[str, FloatArray, FloatArray]:
        """The Foxglove SceneEntity field, centre (d,) and size per axis (3,), m: a sphere of diameter 2 r."""
        return "spheres", self.centre, np.full(3, 2 * self.radius)

    def outline(self, i: int, j: int, scale: float = 1.0) -> Outline:
        """A circle: the exact projection onto the (i, j) plane, in m times ``scale``."""
        return Outline("circle", (self.centre[i] * scale, self.centre[j] * scale), (self.radius * scale,))


@dataclass(frozen=True, eq=False)
class Box:
    """An axis-aligned box (3-D) or rectangle (2-D).

    min, max : ndarray of shape (d,)  m, the corners with the smallest / largest coordinates (the
                                      scene file's names), min <= max on every axis
    name : str                        how messages name it
    """

    kind: ClassVar[str] = "box"
    fields: ClassVar[tuple[str, ...]] = ("min", "max")

    min: FloatArray
    max: FloatArray
    name: str = "box"

    def __post_init__(self) -> None:
        low = frozen_array(self.min, ndim=1, name="min")
        high = frozen_array(self.max, ndim=1, name="max")
        if low.shape != high.shape or low.shape[0] not in (2, 3):
            raise ValueError(f"a box's corners must both have 2 or 3 numbers, got {low.tolist()} and "
                             f"{high.tolist()}.")
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high >= low)):
            raise ValueError(f"a box needs finite corners with min <= max on every axis, got min "
                             f"{low.tolist()} and max {high.tolist()}.")
        object.__setattr__(self, "min", low)
        object.__setattr__(self, "max", high)

    @property
    def n_dims(self) -> int:
        return int(self.min.shape[0])

    @property
    def label(self) -> str:
        low = ", ".join(f"{v:.4g}" for v in self.min)
        high = ", ".join(f"{v:.4g}" for v in self.max)
        return f"{self.name} (box from ({low}) to ({high}))"

    def signed_distance(self, points: FloatArray) -> FloatArray:
        """Exact Euclidean signed distance to the box surface, shape (n,), m.

        With q = |p - centre| - half-size per axis: outside, |max(q, 0)|; inside, max_i q_i (< 0).
        """
        p = _points(points, self.n_dims)
        centre = 0.5 * (self.min + self.max)
        q = np.abs(p - centre) - 0.5 * (self.max - self.min)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        inside = np.minimum(q.max(axis=1), 0.0)
        return outside + inside

    def to_json(self) -> dict[str, Any]:
        """The scene file's body of this shape."""
        return {"min": self.min.tolist(), "max": self.max.tolist()}

    def coordinates(self) -> FloatArray:
        """Every coordinate, m (the scene's limits check): min, then max."""
        return np.append(self.min, self.max)

    def scene_primitive(self) -> tuple[str, FloatArray, FloatArray]:
        """The Foxglove SceneEntity field, centre (d,) and size per axis (d,), m: a cube."""
        return "cubes", 0.5 * (self.min + self.max), self.max - self.min

    def outline(self, i: int, j: int, scale: float = 1.0) -> Outline:
        """A rectangle: the exact projection onto the (i, j) plane, in m times ``scale``."""
        low, high = self.min * scale, self.max * scale
        return Outline("rectangle", (low[i], low[j]), (high[i] - low[i], high[j] - low[j]))


Obstacle = Sphere | Box
SHAPES: tuple[type[Obstacle], ...] = (Sphere, Box)  # every shape, in the order as_obstacles tries them


def as_obstacles(items: Sequence[object]) -> tuple[Obstacle, ...]:
    """Shape values from anything shaped like one of SHAPES (its ``fields`` as attributes: ``centre`` +
    ``radius``, or ``min`` + ``max``).

    Unnamed shapes are named by position, ``obstacles[i]``, as in the scene file.
    """
    result: list[Obstacle] = []
    for i, item in enumerate(items):
        if isinstance(item, SHAPES):
            result.append(item)
            continue
        shape = next((s for s in SHAPES if all(hasattr(item, f) for f in s.fields)), None)
        if shape is None:
            kinds = " nor ".join(f"a {s.kind}" for s in SHAPES)
            raise TypeError(f"obstacles[{i}] is neither {kinds}: {item!r}")
        result.append(shape(*(getattr(item, f) for f in shape.fields), name=getattr(item, "name", f"obstacles[{i}]")))
    return tuple(result)


_BLOCK_VALUES = 1 << 21  # floats (16 MiB) in signed_distances' per-block temporaries


@dataclass(frozen=True, eq=False)
class ObstacleField:
    """Several obstacles stacked for vectorised signed distances (the reproduction cost's hot loop).

    sphere_centres : (S, d) m;  sphere_radii : (S,) m;  box_centres, box_halves : (B, d) m
    obstacles : the original shapes in order spheres then boxes (for messages)
    """

    sphere_centres: FloatArray
    sphere_radii: FloatArray
    box_centres: FloatArray
    box_halves: FloatArray
    obstacles: tuple[Obstacle, ...]

    @classmethod
    def of(cls, obstacles: Sequence[Obstacle], n_dims: int) -> ObstacleField:
        """Stack ``obstacles`` (all ``n_dims``-D; ValueError naming the first that is not)."""
        for obstacle in obstacles:
            if obstacle.n_dims != n_dims:
                raise ValueError(f"{obstacle.label} is {obstacle.n_dims}-D but the scene is {n_dims}-D.")
        spheres = [o for o in obstacles if isinstance(o, Sphere)]
        boxes = [o for o in obstacles if isinstance(o, Box)]
        if len(spheres) + len(boxes) != len(obstacles):  # a new shape needs its kernel here
            other = next(o for o in obstacles if not isinstance(o, Sphere | Box))
            raise TypeError(f"{other.label}: no signed-distance kernel for a {other.kind} in ObstacleField.")
        centres = np.array([s.centre for s in spheres]).reshape(-1, n_dims)
        radii = np.array([s.radius for s in spheres], dtype=np.float64)
        box_centres = np.array([0.5 * (b.min + b.max) for b in boxes]).reshape(-1, n_dims)
        box_halves = np.array([0.5 * (b.max - b.min) for b in boxes]).reshape(-1, n_dims)
        return cls(centres, radii, box_centres, box_halves, (*spheres, *boxes))

    def __len__(self) -> int:
        return len(self.obstacles)

    def near_box(self, low: FloatArray, high: FloatArray, margin: float) -> ObstacleField:
        """The obstacles closer than ``margin`` (m) to the axis-aligned box [low, high] (each (d,), m),
        in the same order: a point inside the box + margin can be within ``margin`` of no other.

        Exact per shape: a sphere's distance to the box is |centre - clip(centre)| - radius; two boxes'
        gap is the norm of their per-axis gaps."""
        low, high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)
        sphere_gap = np.linalg.norm(self.sphere_centres - np.clip(self.sphere_centres, low, high), axis=1) \
            - self.sphere_radii
        axis_gap = np.maximum(np.abs(self.box_centres - 0.5 * (low + high)) - self.box_halves
                              - 0.5 * (high - low), 0.0)
        keep_spheres = sphere_gap < margin
        keep_boxes = np.linalg.norm(axis_gap, axis=1) < margin
        kept = [o for o, k in zip(self.obstacles, np.concatenate([keep_spheres, keep_boxes]), strict=True) if k]
        if len(kept) == len(self.obstacles):
            return self
        return ObstacleField(self.sphere_centres[keep_spheres], self.sphere_radii[keep_spheres],
                             self.box_centres[keep_boxes], self.box_halves[keep_boxes], tuple(kept))

    def signed_distances(self, points: FloatArray) -> FloatArray:
        """Signed distance of each point (n, d) to each obstacle, shape (n, n_obstacles), m.

        Computed in blocks of points, so the (points, obstacles, d) temporaries stay near
        _BLOCK_VALUES floats whatever the counts (the result itself is (n, n_obstacles))."""
        points = np.asarray(points, dtype=np.float64)
        n_values = max(1, len(self.obstacles) * max(1, points.shape[-1] if points.ndim == 2 else 1))
        block = max(1, _BLOCK_VALUES // n_values)
        if len(points) <= block:
            return self._signed_distances(points)
        out = np.empty((len(points), len(self.obstacles)))
        for first in range(0, len(points), block):
            out[first:first + block] = self._signed_distances(points[first:first + block])
        return out

    def _signed_distances(self, points: FloatArray) -> FloatArray:
        parts = []
        if len(self.sphere_radii):
            offsets = points[:, None, :] - self.sphere_centres[None, :, :]
            parts.append(np.sqrt(np.einsum("nsd,nsd->ns", offsets, offsets)) - self.sphere_radii)
        if len(self.box_centres):
            q = np.abs(points[:, None, :] - self.box_centres[None, :, :]) - self.box_halves
            outside = np.sqrt(np.einsum("nbd,nbd->nb", np.maximum(q, 0.0), np.maximum(q, 0.0)))
            parts.append(outside + np.minimum(q.max(axis=2), 0.0))
        if not parts:
            return np.zeros((len(points), 0))
        return np.concatenate(parts, axis=1)
