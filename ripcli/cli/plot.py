"""``ripcli plot``: the paper's figures (2, 3, 5, 6) for the user's own logs, models and scenes.

Shell module: parses, checks which inputs a kind takes, calls ripcli.api.plot.draw_figure (which reads the
inputs and draws through ripcli.io.figures, importing matplotlib only then), and saves the figure.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import click

from ripcli.api.plot import draw_figure
from ripcli.cli.common import EXIT_CODES_HELP, EXIT_USAGE, fail, json_text, state
from ripcli.cli.stdio import is_stdio, not_stdio, read_stdin
from ripcli.io.files import check_output_path
from ripcli.io.mcap import MCAP_MAGIC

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
    figure = draw_figure(kind, model_path, log_paths, scene_path, segment_index or 0, scene=scene,
                         warn=state().warn)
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
