"""Fiducial and scene files: where the scene objects are, and what to keep clear of.

Boundary module. A fiducial file is JSON ``{"fiducials": {"name": [x, y, z], ...}}`` in metres
(two numbers per fiducial for a 2-D task). A scene file is the same plus optional obstacles::

    {"fiducials": {"start": [0, 0, 0], "cup": [0.3, 0.1, 0]},
     "obstacles": [{"sphere": {"centre": [0.15, 0.05, 0], "radius": 0.02}},
                   {"box": {"min": [0.2, -0.1, 0], "max": [0.25, 0.0, 0.1]}}]}

A fiducial is either a point ``[x, y, z]`` (orientation unknown) or an oriented object
``{"position": [x, y, z], "orientation": [qx, qy, qz, qw]}``: a quaternion in the x y z w order of ROS
and Foxglove, object -> world, normalised on read (a zero or non-finite one is an error naming the
fiducial). Models with object-frame RIPs need the orientation (ripcli.core.frames).

Every problem is a SceneError naming the file: not JSON, a key given twice, not an object, no "fiducials", a bad
name, mixed or wrong dimensions, a non-finite number, a negative radius, a box with min > max,
or a file over MAX_SCENE_BYTES (checked before reading). Unknown top-level keys are warned about,
not rejected. A scene read from a file (``read_scene``) must also keep within the limits of what
a real scene can be: every coordinate and radius within +-MAX_COORDINATE, names of at most 256
characters without control or format characters (they would reach terminals in messages and tables).
"""

from __future__ import annotations

import json
import math
import os
import unicodedata
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from ripcli.core.arrays import FloatArray, frozen_array
from ripcli.core.frames import unit_quaternions
from ripcli.core.obstacles import Box, Obstacle, Sphere  # the shapes reproduction uses; one definition
from ripcli.errors import RipcliWarning, SceneError, first_line
from ripcli.io import strict_json
from ripcli.io.files import read_bounded, read_errors

MAX_SCENE_BYTES = 1 << 20  # 1 MiB: far above any real scene, small enough to refuse junk quickly
MAX_COORDINATE = 1e6       # m: no workspace is larger; near 1e300 reproduction's arithmetic overflows
_KNOWN_KEYS = ("fiducials", "obstacles")




@dataclass(frozen=True, eq=False)
class Scene:
    """The fiducials of a new scene (section 2.2) and optional obstacles for collision avoidance.

    fiducials : mapping name -> ndarray (d,), m
    obstacles : tuple of Sphere | Box, m
    n_dims : int, 2 or 3
    orientations : mapping name -> ndarray (4,), unit quaternion (qx, qy, qz, qw), for the fiducials
                   given with one
    """

    fiducials: Mapping[str, FloatArray]
    obstacles: tuple[Obstacle, ...] = ()
    n_dims: int = 3
    orientations: Mapping[str, FloatArray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        fiducials = {name: frozen_array(value, ndim=1, name=f"fiducial {name!r}")
                     for name, value in self.fiducials.items()}
        if self.n_dims not in (2, 3):
            raise ValueError(f"a scene is 2-D or 3-D, got n_dims = {self.n_dims}.")
        for name, value in fiducials.items():
            if value.shape != (self.n_dims,):
                raise ValueError(f"fiducial {name!r} has shape {value.shape}, the scene is {self.n_dims}-D.")
        object.__setattr__(self, "fiducials", MappingProxyType(fiducials))
        object.__setattr__(self, "obstacles", tuple(self.obstacles))
        orientations = {}
        for name, value in self.orientations.items():
            if name not in fiducials:
                raise ValueError(f"orientation for {name!r}, which is not a fiducial of the scene.")
            orientations[name] = unit_quaternions(np.asarray(value, dtype=np.float64).reshape(1, -1))[0]
        object.__setattr__(self, "orientations", MappingProxyType(orientations))


def _where(source: str, key: str) -> str:
    return f"{source}: {key}"


def _point(value: Any, source: str, key: str) -> FloatArray:
    """A list of 2 or 3 finite numbers."""
    if not isinstance(value, list) or not all(
            isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        raise SceneError(f"{_where(source, key)} must be a list of 2 or 3 numbers, "
                         f"got {json.dumps(value)[:60]}")
    if len(value) not in (2, 3):
        raise SceneError(f"{_where(source, key)} must have 2 or 3 coordinates, got {len(value)}")
    return np.array([_finite(v, source, key) for v in value], dtype=np.float64)


def _finite(value: int | float, source: str, key: str) -> float:
    """A coordinate or radius as a finite float (an integer literal with 400 digits is not one)."""
    try:
        number = float(value)
    except OverflowError:
        number = math.inf
    if not math.isfinite(number):
        raise SceneError(f"{_where(source, key)} has a non-finite coordinate {_short(value)}")
    return number


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def parse_fiducials_mapping(mapping: Any, *, source: str = "fiducials") -> dict[str, FloatArray]:
    """``{"name": [x, y(, z)], ...}`` -> name -> ndarray (d,); one dimension for all (SceneError)."""
    if not isinstance(mapping, Mapping):
        raise SceneError(f"{source}: \"fiducials\" must be an object of name -> [x, y(, z)], "
                         f"got {type(mapping).__name__}")
    if not mapping:
        raise SceneError(f"{source}: \"fiducials\" is empty - give at least one fiducial")
    fiducials: dict[str, FloatArray] = {}
    for name, value in mapping.items():
        if not isinstance(name, str) or not name.strip():
            raise SceneError(f"{source}: fiducial names must be non-empty strings, got {_short(name)}")
        fiducials[name] = _point(_position(value, source, name), source, f"fiducial {name!r}")
    dims = sorted({len(v) for v in fiducials.values()})
    if len(dims) > 1:
        raise SceneError(f"{source}: fiducials mix 2-D and 3-D positions - use one dimension throughout")
    for value in fiducials.values():
        value.setflags(write=False)
    return fiducials


def _position(value: Any, source: str, name: str) -> Any:
    """The position part of a fiducial entry: the entry itself, or its "position" (checked by _point)."""
    if not isinstance(value, Mapping):
        return value
    unknown = sorted(set(value) - {"position", "orientation"})
    if "position" not in value or unknown:
        raise SceneError(f"{_where(source, f'fiducial {name!r}')} must be [x, y(, z)] or "
                         f"{{\"position\": [x, y(, z)], \"orientation\": [qx, qy, qz, qw]}}, "
                         f"got keys {', '.join(map(repr, value))}")
    return value["position"]


def parse_fiducial_orientations(mapping: Any, *, source: str = "fiducials") -> dict[str, FloatArray]:
    """name -> unit quaternion (4,) (qx, qy, qz, qw) for every fiducial given with an "orientation";
    SceneError naming the fiducial for a malformed, zero or non-finite quaternion."""
    out: dict[str, FloatArray] = {}
    if not isinstance(mapping, Mapping):
        return out
    for name, value in mapping.items():
        if not isinstance(value, Mapping) or "orientation" not in value:
            continue
        where = _where(source, f"fiducial {name!r}.orientation")
        raw = value["orientation"]
        if not isinstance(raw, list) or len(raw) != 4 or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in raw):
            raise SceneError(f"{where} must be a quaternion of 4 numbers [qx, qy, qz, qw], "
                             f"got {json.dumps(raw)[:60]}")
        numbers = [_finite(v, source, f"fiducial {name!r}.orientation") for v in raw]
        try:
            out[name] = unit_quaternions([numbers])[0]
        except ValueError as exc:
            raise SceneError(f"{where}: {exc}") from exc
    return out


def _obstacle(item: Any, index: int, source: str, n_dims: int) -> Obstacle:
    key = f"obstacles[{index}]"
    if not isinstance(item, Mapping) or len(item) != 1 or next(iter(item)) not in ("sphere", "box"):
        raise SceneError(f"{_where(source, key)} must be {{\"sphere\": {{...}}}} or {{\"box\": {{...}}}}, "
                         f"got {json.dumps(item)[:60]}")
    kind, body = next(iter(item.items()))
    fields = ("centre", "radius") if kind == "sphere" else ("min", "max")
    if not isinstance(body, Mapping) or sorted(body) != sorted(fields):
        raise SceneError(f"{_where(source, key)}: a {kind} needs exactly {' and '.join(fields)}")
    if kind == "sphere":
        centre = _point(body["centre"], source, f"{key}.centre")
        radius = body["radius"]
        if isinstance(radius, bool) or not isinstance(radius, int | float):
            raise SceneError(f"{_where(source, key)}.radius must be a finite number, got {_short(radius)}")
        radius = _finite(radius, source, f"{key}.radius")
        if radius < 0:
            raise SceneError(f"{_where(source, key)}.radius must be >= 0, got {radius}")
        points = [centre]
    else:
        low, high = _point(body["min"], source, f"{key}.min"), _point(body["max"], source, f"{key}.max")
        if len(low) == len(high) and np.any(low > high):
            raise SceneError(f"{_where(source, key)}: min {low.tolist()} exceeds max {high.tolist()} "
                             f"in some coordinate")
        points = [low, high]
    if any(len(p) != n_dims for p in points):
        raise SceneError(f"{_where(source, key)} is not {n_dims}-D like the fiducials")
    return Sphere(centre, radius, name=key) if kind == "sphere" else Box(low, high, name=key)


def parse_scene(document: Any, *, source: str = "scene") -> Scene:
    """A decoded JSON document -> Scene (SceneError names ``source``)."""
    if not isinstance(document, Mapping):
        raise SceneError(f"{source}: must be a JSON object with \"fiducials\", got {type(document).__name__}")
    if "fiducials" not in document:
        raise SceneError(f"{source}: missing \"fiducials\" - expected "
                         f"{{\"fiducials\": {{\"name\": [x, y, z]}}}}")
    unknown = [key for key in document if key not in _KNOWN_KEYS]
    if unknown:
        warnings.warn(f"{source}: ignoring unknown key(s) {', '.join(map(repr, unknown))}",
                      RipcliWarning, stacklevel=2)
    fiducials = parse_fiducials_mapping(document["fiducials"], source=source)
    n_dims = len(next(iter(fiducials.values())))
    raw_obstacles = document.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise SceneError(f"{source}: \"obstacles\" must be a list, got {type(raw_obstacles).__name__}")
    obstacles = tuple(_obstacle(item, i, source, n_dims) for i, item in enumerate(raw_obstacles))
    return Scene(fiducials=fiducials, obstacles=obstacles, n_dims=n_dims,
                 orientations=parse_fiducial_orientations(document["fiducials"], source=source))


def _load_json(path: str | os.PathLike[str]) -> Any:
    path = Path(path)
    with read_errors(path, SceneError, expected="a scene file"):
        data = read_bounded(path, MAX_SCENE_BYTES)
        if data is None:
            size = path.stat().st_size
            shown = f"{size} bytes" if size > MAX_SCENE_BYTES else f"more than {MAX_SCENE_BYTES} bytes"
            raise SceneError(f"{path}: {shown} is over the {MAX_SCENE_BYTES}-byte limit for a "
                             f"scene file (is this the right file?)")
    try:
        text = strict_json.decode_text(data)  # a BOM, as Windows editors write, is dropped
    except UnicodeDecodeError as exc:
        raise SceneError(f"{path}: cannot read (not UTF-8 text)") from exc
    return _decode_json(text, path)


def _decode_json(text: str, path: str | os.PathLike[str]) -> Any:
    if len(text) > MAX_SCENE_BYTES:
        raise SceneError(f"{path}: more than {MAX_SCENE_BYTES} bytes is over the {MAX_SCENE_BYTES}-byte "
                         f"limit for a scene file (is this the right file?)")
    try:
        return strict_json.loads(text, duplicate=strict_json.duplicate_key, constant=_not_finite)
    except json.JSONDecodeError as exc:
        raise SceneError(f"{path}: not JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from exc
    except RecursionError as exc:
        raise SceneError(f"{path}: JSON nested too deeply - not a scene file") from exc
    except ValueError as exc:
        raise SceneError(f"{path}: {first_line(exc)}") from exc


def _not_finite(name: str) -> ValueError:
    return ValueError(f"{name} is not a finite number (JSON has no NaN or Infinity)")


def check_limits(scene: Scene, *, source: str = "scene") -> Scene:
    """The scene, if every number is within +-MAX_COORDINATE and every name is short and printable."""
    for name, value in scene.fiducials.items():
        # control characters (terminal escapes), format characters (U+202E turns the rest of a line
        # around), lone surrogates: a name reaches terminals in messages and tables
        if len(name) > 256 or any(unicodedata.category(c) in ("Cc", "Cf", "Cs") for c in name):
            raise SceneError(f"{source}: fiducial name {_short(name)} is over 256 characters or has "
                             f"control characters (or format characters such as bidi overrides)")
        _within(value, source, f"fiducial {name!r}")
    for index, obstacle in enumerate(scene.obstacles):
        _within(obstacle.coordinates(), source, f"obstacles[{index}]")
    return scene


def _within(values: FloatArray, source: str, key: str) -> None:
    worst = float(np.max(np.abs(values)))
    if worst > MAX_COORDINATE:
        raise SceneError(f"{_where(source, key)} has {worst:.6g} m, beyond the +-{MAX_COORDINATE:g} m a "
                         f"scene can span (is the unit wrong?)")


def read_scene(path: str | os.PathLike[str]) -> Scene:
    """Read a scene file (fiducials + optional obstacles) and check it is within the limits."""
    return check_limits(parse_scene(_load_json(path), source=str(path)), source=str(path))


def read_fiducials(path: str | os.PathLike[str]) -> dict[str, FloatArray]:
    """Read a fiducial file: name -> ndarray (d,) m. Obstacles, if present, are ignored."""
    return dict(read_scene(path).fiducials)


def parse_scene_text(text: str, source: str = "-") -> Scene:
    """A scene file's content already read (stdin), checked like ``read_scene``; ``source`` names it."""
    return check_limits(parse_scene(_decode_json(text, source), source=source), source=source)


def parse_fiducials(source: str | os.PathLike[str], text: str) -> dict[str, FloatArray]:
    """A fiducial file's content already read (stdin): name -> ndarray (d,) m."""
    return dict(parse_scene_text(text, str(source)).fiducials)


def scene_to_json(scene: Scene) -> str:
    """The scene as the JSON that read_scene reads back to equal arrays (floats as shortest repr)."""
    fiducials: dict[str, Any] = {name: value.tolist() for name, value in scene.fiducials.items()}
    for name, quaternion in scene.orientations.items():
        fiducials[name] = {"position": fiducials[name], "orientation": quaternion.tolist()}
    document: dict[str, Any] = {"fiducials": fiducials}
    if scene.obstacles:
        document["obstacles"] = [{o.kind: o.to_json()} for o in scene.obstacles]
    return json.dumps(document, indent=2) + "\n"
