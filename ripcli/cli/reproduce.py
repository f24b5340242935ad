"""``ripcli reproduce``: model + a new scene -> the most likely path (and its simulated execution)."""

from __future__ import annotations

import time
from pathlib import Path

import click
import numpy as np

from ripcli import path_io
from ripcli.cli.common import EXIT_CODES_HELP, json_text, state
from ripcli.errors import DataError
from ripcli.fsio import check_output_path
from ripcli.model_file import load_model
from ripcli.reproduction import (
    LITERAL,
    MAX_MIN_RADIUS,
    ROBUST,
    ReproductionConfig,
    check_obstacles,
    check_scene_fiducials,
    execute,
    locate_rips,
)
from ripcli.reproduction import reproduce as reproduce_behaviour
from ripcli.scene import read_scene

EPILOG = """\b
OUTPUT's extension picks the format:
  .csv   t,x,y,z rows: the path sampled at --rate Hz from t = 0
  .json  the exact spline (breakpoints + per-piece cubic coefficients), samples, summary
  .mcap  /reproduce/path, /tf, /scene/objects (+ /stylus/pose with --simulate)

""" + EXIT_CODES_HELP


@click.command(epilog=EPILOG)
@click.argument("model_path", metavar="MODEL.json", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--fiducials", "scene_path", required=True, metavar="SCENE.json",
              type=click.Path(dir_okay=False, path_type=Path),
              help='Scene file: {"fiducials": {"name": [x, y, z]}, "obstacles": [...]} in metres.')
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False, path_type=Path),
              help="Path file to write (.csv, .json or .mcap), atomically.")
@click.option("--points", default=100, show_default=True, type=click.IntRange(min=3, max=100_000),
              help="Optimised points per segment (paper: 100).")
@click.option("--rate", default=100.0, show_default=True,
              type=click.FloatRange(min=0.0, min_open=True, max=1e5),
              help="Sample rate of the written path, Hz.")
@click.option("--simulate", is_flag=True, help="Execute the path on the simulated PD stylus (1 kHz).")
@click.option("--min-radius", type=click.FloatRange(min=0.0, min_open=True, max=MAX_MIN_RADIUS), default=None,
              metavar="R", help="Least radius of curvature of the path, m (extra cost term).")
@click.option("--variant", type=click.Choice([ROBUST, LITERAL]), default=ROBUST, show_default=True,
              help="robust: model-based seeds, scaled simplex, relative threshold; literal: the paper as "
                   "written (previous-point seeds, default simplex, p > 1e-16).")
@click.option("--seed", default=0, show_default=True, type=click.IntRange(min=0),
              help="Seed of the simulated sensor noise (>= 0).")
@click.option("--json", "as_json", is_flag=True, help="Print a machine-readable summary on stdout.")
def reproduce(model_path: Path, scene_path: Path, output: Path, points: int, rate: float, simulate: bool,
              min_radius: float | None, variant: str, seed: int, as_json: bool) -> None:
    """Reproduce a behaviour in a new scene: the most likely path through its RIPs (paper section 2.2)."""
    st = state()
    check_output_path(output, [model_path, scene_path])
    path_io.output_format(output)
    model = load_model(model_path)
    scene = read_scene(scene_path)
    fiducials = check_scene_fiducials(model, scene.fiducials, source=str(scene_path))
    check_obstacles(model, locate_rips(model, fiducials), scene.obstacles, source=str(scene_path))
    check_sample_count(model_path, sum(segment.duration_mean for segment in model.segments), rate, simulate)
    config = ReproductionConfig(points=points, variant=variant, min_radius=min_radius)
    started = time.perf_counter()
    result = reproduce_behaviour(model, fiducials, obstacles=scene.obstacles, config=config)
    reproduced = time.perf_counter()
    run = execute(result, rng=np.random.default_rng(seed)) if simulate else None
    simulated = time.perf_counter()
    path_io.write_path(output, result, model, rate=rate, fiducials=fiducials, obstacles=scene.obstacles,
                       run=run)
    written = time.perf_counter()
    report = path_io.summary(result, model, run=run)
    report["output"] = str(output)
    report["timings_s"] = {"reproduce": reproduced - started, "simulate": simulated - reproduced if simulate
                           else None, "write": written - simulated}
    if as_json:
        st.stdout.print_json(json_text(report))
        return
    for segment in report["segments"]:
        st.info(f"segment {segment['index']} ({segment['normalisation']}, {segment['duration_s']:.3g} s): "
                f"{segment['accepted']} accepted, {segment['skipped']} skipped, "
                f"{segment['evaluations']} evaluations")
    if run is not None:
        error = report["tracking_error"]
        st.info(f"simulated: tracking error rms {error['rms_m'] * 1000:.2f} mm, "
                f"max {error['max_m'] * 1000:.2f} mm")
    st.info(f"wrote {output} ({result.duration:.3g} s path, {len(result.rip_positions)} RIPs, "
            f"{report['timings_s']['reproduce'] * 1000:.0f} ms)")


MAX_SAMPLES = 10_000_000  # samples of a written path or a simulated run: ~10 min at 1 kHz is plenty


def check_sample_count(model_path: Path, duration: float, rate: float, simulate: bool) -> None:
    """Refuse a path that would take millions of samples to write or simulate, before any work."""
    if duration * rate > MAX_SAMPLES:
        raise DataError(f"{model_path}: the path lasts {duration:.3g} s, {duration * rate:.3g} samples at --rate "
                        f"{rate:g} Hz, over the limit of {MAX_SAMPLES:.0e} (lower --rate).")
    if simulate and duration * 1000.0 > MAX_SAMPLES:
        raise DataError(f"{model_path}: the path lasts {duration:.3g} s; --simulate runs the stylus at 1 kHz, "
                        f"over the limit of {MAX_SAMPLES:.0e} samples (--rate does not change that).")
