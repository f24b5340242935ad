"""``ripcli reproduce``: model + a new scene -> the most likely path (and its simulated execution)."""

from __future__ import annotations

from pathlib import Path

import click

from ripcli.api.reproduce import reproduce_behaviour
from ripcli.cli.common import EXIT_CODES_HELP, EXIT_USAGE, FiniteFloatRange, fail, json_text, state
from ripcli.cli.stdio import is_stdio, not_stdio, one_stdin, read_stdin, write_stdout
from ripcli.io import path_file as path_io
from ripcli.io.files import check_output_path
from ripcli.io.model_file import MAX_FILE_BYTES, model_from_text
from ripcli.io.scene import MAX_SCENE_BYTES, parse_scene_text
from ripcli.reproduce import LITERAL, MAX_MIN_RADIUS, ROBUST

EPILOG = """\b
OUTPUT's extension (or --format) picks the format:
  .csv   t,x,y,z rows: the path sampled at --rate Hz from t = 0
  .json  the exact spline (breakpoints + per-piece cubic coefficients), samples, summary
  .mcap  /reproduce/path, /tf, /scene/objects (+ /stylus/pose with --simulate)
-o - --format csv|json writes the path to stdout (then --json is not allowed).
MODEL.json or --fiducials may be - (stdin), not both.

""" + EXIT_CODES_HELP


@click.command(epilog=EPILOG)
@click.argument("model_path", metavar="MODEL.json", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--fiducials", "scene_path", required=True, metavar="SCENE.json",
              type=click.Path(dir_okay=False, path_type=Path),
              help='Scene file: {"fiducials": {"name": [x, y, z]}, "obstacles": [...]} in metres.')
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Path file to write (.csv, .json or .mcap), atomically; - for stdout (with --format).")
@click.option("--format", "fmt", type=click.Choice(["csv", "json", "mcap"]), default=None,
              help="Output format [default: OUTPUT's extension; needed with -o -].")
@click.option("--points", default=100, show_default=True, type=click.IntRange(min=3, max=100_000),
              help="Optimised points per segment (paper: 100).")
@click.option("--rate", default=100.0, show_default=True,
              type=FiniteFloatRange(min=0.0, min_open=True, max=1e5),
              help="Sample rate of the written path, Hz.")
@click.option("--simulate", is_flag=True, help="Execute the path on the simulated PD stylus (1 kHz).")
@click.option("--min-radius", type=FiniteFloatRange(min=0.0, min_open=True, max=MAX_MIN_RADIUS), default=None,
              metavar="R", help="Least radius of curvature of the path, m, wherever it moves faster than "
                                "0.1 m/s (extra cost term; a path that cannot hold it is an error, exit 1).")
@click.option("--allow-tighter", is_flag=True,
              help="With --min-radius: write the path even where it turns tighter (the summary's min_radius_m "
                   "says how tight).")
@click.option("--variant", type=click.Choice([ROBUST, LITERAL]), default=ROBUST, show_default=True,
              help="robust: all times at once, the GMR mean where it is likely, else the best mode on the "
                   "path's route (Nelder-Mead near obstacles), relative threshold; literal: section 2.2.2 "
                   "(Nelder-Mead from the previous point, the mid-point term, p > L; docs/design.md's reading).")
@click.option("--as-written", is_flag=True,
              help="With --variant literal: 2.2.2 exactly as written (default simplex, p > 1e-16, no bend onto "
                   "the RIPs).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of the simulated sensor noise (>= 0).")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def reproduce(model_path: Path, scene_path: Path, output: Path, fmt: str | None, points: int, rate: float,
              simulate: bool, min_radius: float | None, allow_tighter: bool, variant: str, as_written: bool,
              seed: int, as_json: bool) -> None:
    """Reproduce a behaviour in a new scene: the most likely path through its RIPs (paper section 2.2)."""
    st = state()
    one_stdin(model_path, scene_path)
    kind = output_kind(output, fmt, as_json)
    if not is_stdio(output):
        check_output_path(output, not_stdio([model_path, scene_path]))
    model = model_from_text(read_stdin("a model file", MAX_FILE_BYTES), source="-") if is_stdio(model_path) \
        else model_path
    scene = parse_scene_text(read_stdin("a scene file", MAX_SCENE_BYTES)) if is_stdio(scene_path) else scene_path
    done = reproduce_behaviour(model, scene, None if is_stdio(output) else output, kind=kind, points=points,
                               rate=rate, simulate=simulate, min_radius=min_radius, variant=variant, seed=seed,
                               model_source=str(model_path), scene_source=str(scene_path),
                               allow_tighter=allow_tighter, as_written=as_written)
    report = {**done.summary, "output": str(output), "timings_s": done.timings_s}
    if as_json:
        st.stdout.print_json(json_text(report))
        return
    for segment in report["segments"]:
        st.info(f"segment {segment['index']} ({segment['normalisation']}, {segment['duration_s']:.3g} s): "
                f"{segment['accepted']} accepted, {segment['skipped']} skipped, "
                f"{segment['evaluations']} evaluations")
    if done.run is not None:
        error = report["tracking_error"]
        st.info(f"simulated: tracking error rms {error['rms_m'] * 1000:.2f} mm, "
                f"max {error['max_m'] * 1000:.2f} mm")
    if done.text is not None:
        write_stdout(done.text)
    st.info(f"wrote {'the path to stdout' if is_stdio(output) else output} ({done.reproduction.duration:.3g} s "
            f"path, {len(done.reproduction.rip_positions)} RIPs, {report['timings_s']['reproduce'] * 1000:.0f} ms)")


def output_kind(output: Path, fmt: str | None, as_json: bool) -> str:
    """The output format (".csv", ".json", ".mcap"): --format, else the extension; checked for -o -."""
    if is_stdio(output):
        if fmt is None:
            fail("-o - needs --format csv or --format json", EXIT_USAGE)
        if fmt == "mcap":
            fail("-o - writes text; MCAP is binary - give a file name for --format mcap", EXIT_USAGE)
        if as_json:
            fail("-o - writes the path to stdout; --json would mix a summary into it (choose one)", EXIT_USAGE)
        return f".{fmt}"
    kind = path_io.output_format(output)
    if fmt is not None and kind != f".{fmt}":
        fail(f"--format {fmt} but {output} ends in {kind}; they must agree", EXIT_USAGE)
    return kind
