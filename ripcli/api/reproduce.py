"""Reproducing a behaviour from files: model + scene -> checked scene -> path (-> stylus run) -> path file.

Boundary module (files, the clock for timings); the command ``ripcli reproduce`` is a thin shell over
:func:`reproduce_behaviour`. The scene is checked once, against the model (ripcli.reproduce.check_scene:
the fiducials it needs, the orientations of its object-frame RIPs, no obstacle containing a RIP), then
reproduced in (ripcli.reproduce.reproduce_in_scene, paper section 2.2), optionally executed on the
simulated stylus (ripcli.reproduce.execute) and written through ripcli.io.path_file.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ripcli.errors import DataError
from ripcli.io import path_file as path_io
from ripcli.io.model_file import load_model
from ripcli.io.scene import Scene, read_scene
from ripcli.model import BehaviourModel
from ripcli.reproduce import (
    RADIUS_SPEED,
    ROBUST,
    Reproduction,
    ReproductionConfig,
    check_scene,
    execute,
    least_radius,
    reproduce_in_scene,
)
from ripcli.simulate.stylus import StylusRun

MAX_SAMPLES = 10_000_000  # samples of a written path or a simulated run: ~10 min at 1 kHz is plenty


@dataclass(frozen=True, eq=False)
class ReproducedBehaviour:
    """What :func:`reproduce_behaviour` made and how long each step took.

    model : BehaviourModel            the model reproduced
    reproduction : Reproduction       the path (section 2.2)
    run : StylusRun or None           its execution on the simulated stylus (``simulate``)
    summary : dict                    ripcli.io.path_file.summary of the path (JSON-compatible)
    timings_s : dict                  s, "reproduce", "simulate" (None without ``simulate``), "write"
    text : str or None                the path file's text when no ``output`` was given
    """

    model: BehaviourModel
    reproduction: Reproduction
    run: StylusRun | None
    summary: dict[str, Any]
    timings_s: dict[str, float | None]
    text: str | None = None


def reproduce_behaviour(model: BehaviourModel | str | os.PathLike[str], scene: Scene | str | os.PathLike[str],
                        output: str | os.PathLike[str] | None, *, kind: str | None = None, points: int = 100,
                        rate: float = 100.0, simulate: bool = False, min_radius: float | None = None,
                        variant: str = ROBUST, seed: int = 0, model_source: str | None = None,
                        scene_source: str | None = None, allow_tighter: bool = False,
                        as_written: bool = False) -> ReproducedBehaviour:
    """Read the model and the scene (paths, or values already read), check the scene once, reproduce,
    optionally execute on the simulated stylus (sensor noise from ``seed``), and write the path.

    output : the path file (.csv, .json or .mcap by its extension), written atomically; None: the
             text of a ``kind`` (".csv" or ".json") file is returned in ``text`` instead
    rate : Hz of the written samples; points, min_radius, variant: ripcli.reproduce.ReproductionConfig
    model_source, scene_source : how messages name the inputs (default: their paths)
    allow_tighter : write a path whose least radius (where it moves faster than RADIUS_SPEED) is below
             ``min_radius``; without it such a path is a DataError saying where and by how much
    as_written : literal only: section 2.2.2 exactly as written (ReproductionConfig.as_written)
    Errors name the files: SceneError for an unusable scene, DataError for a path this model cannot give
    in this scene ("MODEL in SCENE: ..."), or one that would take over MAX_SAMPLES samples.
    """
    model_name = model_source if model_source is not None else str(model)
    scene_name = scene_source if scene_source is not None else str(scene)
    if not isinstance(model, BehaviourModel):
        model = load_model(model)
    if not isinstance(scene, Scene):
        scene = read_scene(scene)
    checked = check_scene(model, scene.fiducials, scene.orientations, scene.obstacles, source=scene_name)
    check_sample_count(model_name, sum(segment.duration_mean for segment in model.segments), rate, simulate)
    config = ReproductionConfig(points=points, variant=variant, min_radius=min_radius, as_written=as_written)
    started = time.perf_counter()
    try:
        reproduction = reproduce_in_scene(model, checked, config)
    except DataError as exc:  # this model in this scene: name both files
        raise DataError(f"{model_name} in {scene_name}: {exc}") from exc
    if min_radius is not None and not allow_tighter:
        check_radius(reproduction, min_radius, model_name, scene_name)
    reproduced = time.perf_counter()
    run = execute(reproduction, rng=np.random.default_rng(seed)) if simulate else None
    simulated = time.perf_counter()
    text = None
    if output is None:
        text = path_io.path_text(str(kind), reproduction, model, rate=rate, run=run)
    else:
        path_io.write_path(output, reproduction, model, rate=rate, fiducials=checked.fiducials,
                           obstacles=scene.obstacles, run=run)
    written = time.perf_counter()
    timings = {"reproduce": reproduced - started, "simulate": simulated - reproduced if simulate else None,
               "write": written - simulated}
    return ReproducedBehaviour(model=model, reproduction=reproduction, run=run,
                               summary=path_io.summary(reproduction, model, run=run), timings_s=timings, text=text)


RADIUS_TOLERANCE = 1e-3  # relative: a radius this close to --min-radius holds it (1 kHz sampling)


def check_radius(reproduction: Reproduction, min_radius: float, model_name: str, scene_name: str) -> None:
    """DataError unless the path's least radius where it moves faster than RADIUS_SPEED is >= min_radius."""
    radius, when = least_radius(reproduction.spline, reproduction.duration)
    if radius < min_radius * (1.0 - RADIUS_TOLERANCE):
        speed = float(np.linalg.norm(reproduction.spline(when, 1)))
        raise DataError(f"{model_name} in {scene_name}: --min-radius {min_radius:g} m not held: the path turns at "
                        f"{radius * 1000:.3g} mm ({(min_radius - radius) * 1000:.3g} mm tighter) at t = {when:.3f} s, "
                        f"moving {speed:.3g} m/s (above {RADIUS_SPEED:g} m/s); --allow-tighter writes it anyway.")


def check_sample_count(model_path: str | os.PathLike[str], duration: float, rate: float, simulate: bool) -> None:
    """Refuse a path that would take millions of samples to write or simulate, before any work."""
    if duration * rate > MAX_SAMPLES:
        raise DataError(f"{model_path}: the path lasts {duration:.3g} s, {duration * rate:.3g} samples at --rate "
                        f"{rate:g} Hz, over the limit of {MAX_SAMPLES:.0e} (lower --rate).")
    if simulate and duration * 1000.0 > MAX_SAMPLES:
        raise DataError(f"{model_path}: the path lasts {duration:.3g} s; --simulate runs the stylus at 1 kHz, "
                        f"over the limit of {MAX_SAMPLES:.0e} samples (--rate does not change that).")


__all__ = ["MAX_SAMPLES", "RADIUS_TOLERANCE", "ReproducedBehaviour", "check_radius", "check_sample_count",
           "reproduce_behaviour"]
