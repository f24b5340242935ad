"""``ripcli plot``: the paper's figures (2, 3, 5, 6) for the user's own logs, models and scenes.

Shell module: parses, checks which inputs a kind takes, calls the library, and hands the values to
ripcli.io.figures, which imports matplotlib only when it draws.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import click

from ripcli.cli.common import EXIT_CODES_HELP, EXIT_USAGE, fail, json_text, state
from ripcli.cli.stdio import is_stdio, not_stdio, read_stdin
from ripcli.core.demonstration import Demonstration
from ripcli.errors import DataError
from ripcli.io import mcap as mcap_io
from ripcli.io.files import check_output_path
from ripcli.io.mcap import MCAP_MAGIC
from ripcli.model import BehaviourModel

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from ripcli.io.scene import Scene

KINDS = ("demos", "rips", "segments", "reproduction")
NEEDS = {  # kind -> (model, logs, --fiducials): "need", "may" or "no"
    "demos": ("no", "need", "no"),
    "rips": ("need", "need", "no"),
    "segments": ("need", "need", "may"),
    "reproduction": ("need", "no", "need"),
}
USAGE = {
    "demos": "at least one LOG (no MODEL.json, no --fiducials)",
    "rips": "MODEL.json and at least one LOG (no --fiducials)",
    "segments": "MODEL.json and at least one LOG (--fiducials optional)",
    "reproduction": "MODEL.json and --fiducials SCENE.json (no LOG)",
}

EPILOG = """\b
Kinds (paper figure; inputs):
  demos         fig. 2: the LOGs, a black circle at each start, their fiducials
  rips          fig. 3: MODEL's RIPs where the first LOG passes them (red
                circles, labelled); further LOGs in grey
  segments      fig. 5: segment --segment N of every LOG, normalised, with the
                mixture's 1-sd ellipses; below, the generated path (black dots:
                optimised points; red: spline) in the scene of --fiducials, or
                of the first LOG
  reproduction  fig. 6: the path MODEL reproduces in --fiducials SCENE.json,
                fiducials (black circles), obstacles, end (red star)

\b
MODEL.json is the argument that is not a log (.mcap or MCAP content), in any
position. World coordinates are drawn in mm; 3-D data as a top view (x-y) and a
side view (x-z). The same inputs give the same bytes. Needs matplotlib:
pip install 'ripcli[plot]'.

""" + EXIT_CODES_HELP


def is_log(path: Path) -> bool:
    """A .mcap file, or any file (not .json) that starts with the MCAP magic."""
    suffix = path.suffix.lower()
    if suffix in (".mcap", ".json") or str(path) == "-":
        return suffix == ".mcap"
    try:
        with path.open("rb") as handle:
            return handle.read(len(MCAP_MAGIC)) == MCAP_MAGIC
    except OSError:
        return False


def split_inputs(kind: str, inputs: Sequence[Path], scene: Path | None) -> tuple[Path | None, list[Path]]:
    """(MODEL.json or None, LOGs) from the arguments; a one-line usage error (exit 2) when the kind
    does not take what was given."""
    logs = [path for path in inputs if is_log(path)]
    models = [path for path in inputs if not is_log(path)]
    if len(models) > 1:
        fail(f"at most one MODEL.json, got {', '.join(map(str, models))} (logs are MCAP files)", EXIT_USAGE)
    model = models[0] if models else None
    given = ((model is not None, "MODEL.json", f"MODEL.json {model}"), (bool(logs), "LOG", "LOGs"),
             (scene is not None, "--fiducials", "--fiducials"))
    missing = [f"no {name}" for needs, (present, name, _) in zip(NEEDS[kind], given, strict=True)
               if needs == "need" and not present]
    extra = [shown for needs, (present, _, shown) in zip(NEEDS[kind], given, strict=True) if needs == "no" and present]
    if missing or extra:  # say which input is missing or extra, then what the kind takes
        fail(f"--kind {kind} got {' and '.join(missing + extra)}{', which it does not take' if extra else ''}: "
             f"it needs {USAGE[kind]}", EXIT_USAGE)
    return model, logs


@click.command(epilog=EPILOG)
@click.argument("inputs", nargs=-1, metavar="[MODEL.json] [LOG...]",
                type=click.Path(dir_okay=False, path_type=Path))
@click.option("--kind", required=True, type=click.Choice(KINDS), help="Which figure to draw.")
@click.option("--fiducials", "scene_path", metavar="SCENE.json",
              type=click.Path(dir_okay=False, path_type=Path),
              help='Scene file {"fiducials": {...}, "obstacles": [...]} (reproduction; segments: optional).')
@click.option("-o", "--output", required=True, metavar="FIG", type=click.Path(dir_okay=False, path_type=Path),
              help="Figure to write, .png or .svg (atomically).")
@click.option("--segment", "segment_index", type=click.IntRange(min=0), default=None, metavar="N",
              help="Segment to draw with --kind segments, numbered as ripcli inspect does [default: 0].")
@click.option("--json", "as_json", is_flag=True, help="Print what was drawn as JSON on stdout.")
def plot(inputs: tuple[Path, ...], kind: str, scene_path: Path | None, output: Path,
         segment_index: int | None, as_json: bool) -> None:
    """Draw one of the paper's figures for your own logs, model and scene (--fiducials - reads stdin)."""
    model_path, log_paths = split_inputs(kind, inputs, scene_path)
    if any(is_stdio(p) for p in inputs):
        fail("plot reads MODEL.json and LOGs from files; only --fiducials can be - (stdin)", EXIT_USAGE)
    if segment_index is not None and kind != "segments":
        fail(f"--segment is for --kind segments, not --kind {kind}", EXIT_USAGE)
    from ripcli.io import figures as plotting  # deferred with the figures: `ripcli --help` loads no plotting code

    plotting.figure_format(output)
    plotting.require_matplotlib()
    check_output_path(output, not_stdio([*inputs, *([scene_path] if scene_path else [])]))
    from ripcli.io.scene import MAX_SCENE_BYTES, parse_scene_text

    scene = parse_scene_text(read_stdin("a scene file", MAX_SCENE_BYTES)) if is_stdio(scene_path) else None
    figure = build(kind, model_path, log_paths, scene_path, segment_index or 0, scene=scene)
    plotting.save_figure(figure, output)
    if as_json:
        state().stdout.print_json(json_text(plot_json(kind, output, model_path, log_paths, scene_path,
                                                       segment_index)))
        return
    state().info(f"wrote {output} (--kind {kind})")


def plot_json(kind: str, output: Path, model_path: Path | None, log_paths: Sequence[Path],
              scene_path: Path | None, segment_index: int | None) -> dict:
    """``plot --json``: the figure written and what it was drawn from (docs/cli.md)."""
    return {"figure": str(output), "format": output.suffix.lower().lstrip("."), "kind": kind,
            "model": None if model_path is None else str(model_path), "logs": [str(p) for p in log_paths],
            "scene": None if scene_path is None else str(scene_path),
            "segment": (segment_index or 0) if kind == "segments" else None}


def build(kind: str, model_path: Path | None, log_paths: Sequence[Path], scene_path: Path | None,
          segment_index: int, scene: Scene | None = None) -> Figure:
    """Read the inputs and draw the figure of ``kind`` (``scene``: the scene already read, from stdin)."""
    from ripcli.io import figures as plotting
    from ripcli.io.model_file import load_model
    from ripcli.io.scene import read_scene
    from ripcli.reproduce import (
        check_obstacles,
        check_scene_fiducials,
        check_scene_orientations,
        locate_rips,
        reproduce,
    )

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
        fiducials = check_scene_fiducials(model, scene.fiducials, source=str(scene_path))
        orientations = check_scene_orientations(model, scene.orientations, source=str(scene_path))
        check_obstacles(model, locate_rips(model, fiducials, orientations), scene.obstacles, source=str(scene_path))
        result = reproduce(model, fiducials, obstacles=scene.obstacles, orientations=orientations)
        return plotting.reproduction_figure(model, result, fiducials, scene.obstacles)
    if scene is not None:
        fiducials, obstacles = check_scene_fiducials(model, scene.fiducials, source=str(scene_path)), \
            scene.obstacles
        orientations = check_scene_orientations(model, scene.orientations, source=str(scene_path))
    else:  # the first log's scene, at its start
        fiducials = {name: track.initial for name, track in demos[0].fiducials.items()}
        orientations = {name: track.orientations[0] for name, track in demos[0].fiducials.items() if track.oriented}
        obstacles = ()
    try:
        result, reason = reproduce(model, fiducials, obstacles=obstacles, orientations=orientations), ""
    except DataError as exc:  # the top row still says something; the warning says why the bottom is empty
        state().warn(f"no generated path for the lower panels: {exc}")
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
