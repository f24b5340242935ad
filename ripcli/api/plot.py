"""The paper's figures from files: read the inputs a figure needs, reproduce where it shows a path, draw.

Boundary module (no click, no rich): ``draw_figure`` returns the figure; ripcli.io.figures draws it and
saves it atomically (matplotlib is imported only there, when drawing).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ripcli.core.demonstration import Demonstration
from ripcli.errors import DataError, RipcliWarning
from ripcli.model import BehaviourModel

if TYPE_CHECKING:
    from ripcli.io.figures import Figure
    from ripcli.io.scene import Scene


def draw_figure(kind: str, model_path: Path | None, log_paths: Sequence[Path], scene_path: Path | None,
                segment_index: int, scene: Scene | None = None,
                warn: Callable[[str], None] | None = None) -> Figure:
    """Read the inputs and draw the figure of ``kind`` (``scene``: the scene already read, from stdin).

    ``warn`` hears why a segment figure has no generated path (default: a RipcliWarning).
    """
    from ripcli.io import figures as plotting
    from ripcli.io import mcap as mcap_io
    from ripcli.io.model_file import load_model
    from ripcli.io.scene import read_scene
    from ripcli.reproduce import check_scene, reproduce_in_scene

    model = load_model(model_path) if model_path is not None else None
    if model is not None and kind == "segments":
        plotting.segment_index_check(model, segment_index)  # before reading logs or reproducing
    demos = [mcap_io.read_demonstration(path) for path in log_paths]
    names = [path.name for path in log_paths]
    if kind == "demos":
        return plotting.demos_figure(demos, names)
    if model is not None:
        check_logs(model, demos, log_paths)
    if kind == "rips":
        return plotting.rips_figure(model, demos, names)
    if scene is None and scene_path is not None:
        scene = read_scene(scene_path)
    if kind == "reproduction":
        checked = check_scene(model, scene.fiducials, scene.orientations, scene.obstacles, source=str(scene_path))
        result = reproduce_in_scene(model, checked)
        return plotting.reproduction_figure(model, result, checked.fiducials, scene.obstacles)
    if scene is not None:
        fiducials, orientations, obstacles = scene.fiducials, scene.orientations, scene.obstacles
        source = str(scene_path)
    else:  # the first log's scene, at its start
        fiducials = {name: track.initial for name, track in demos[0].fiducials.items()}
        orientations = {name: track.orientations[0] for name, track in demos[0].fiducials.items() if track.oriented}
        obstacles, source = (), None
    try:
        checked = check_scene(model, fiducials, orientations, obstacles, source=source, warn=scene is not None)
        result, reason = reproduce_in_scene(model, checked), ""
    except DataError as exc:  # the top row still says something; the warning says why the bottom is empty
        (warn or _warning)(f"no generated path for the lower panels: {exc}")
        result, reason = None, str(exc)
    return plotting.segment_figure(model, demos, names, segment_index, result, no_path_reason=reason)


def check_logs(model: BehaviourModel, demos: Sequence[Demonstration], paths: Sequence[Path]) -> None:
    """DataError naming the log unless each has the model's dimensions and the fiducials it needs."""
    from ripcli.recognise import check_log

    for path, demo in zip(paths, demos, strict=True):
        try:
            check_log(model, demo)
        except DataError as exc:
            raise DataError(f"{path}: {exc}") from exc


def _warning(message: str) -> None:
    warnings.warn(message, RipcliWarning, stacklevel=3)
