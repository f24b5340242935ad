"""Diff two model files: what ``ripcli diff`` runs (ripcli.compare over files).

Boundary module (no click, no rich). :func:`diff_files` reads both models (a path, or ``-`` for one
of them from stdin's text), runs ``ripcli.compare.diff_models`` with the seed of the generated scenes,
and names both files in any error; :func:`diff_json` is the ``--json`` document and
:func:`write_report` writes it atomically.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from ripcli.compare import ModelDiff, SegmentChange, Tolerances, cross_recognition_loss, diff_models
from ripcli.errors import DataError, NotApplicableError
from ripcli.io.files import check_output_path, write_text_atomic
from ripcli.io.model_file import load_model, model_from_text
from ripcli.model import BehaviourModel

__all__ = ["diff_files", "diff_json", "write_report"]


def read_model(path: str | os.PathLike[str], stdin_text: str | None = None) -> BehaviourModel:
    """A model from a file, or from ``stdin_text`` when the path is ``-`` (ModelFileError naming it)."""
    if str(path) == "-":
        return model_from_text(stdin_text or "", source="-")
    return load_model(path)


def diff_files(a: str | os.PathLike[str], b: str | os.PathLike[str], *, tolerances: Tolerances | None = None,
               scenes: int = 8, seed: int = 0, stdin_text: str | None = None,
               output: str | os.PathLike[str] | None = None) -> ModelDiff:
    """Read A and B and compare them (``ripcli.compare.diff_models``); errors name both files.

    ``output``: the --json document is also written there (atomically; checked before the work, and
    never over A or B)."""
    inputs = [Path(p) for p in (a, b) if str(p) != "-"]
    if output is not None:
        check_output_path(output, inputs)
    model_a, model_b = read_model(a, stdin_text), read_model(b, stdin_text)
    try:
        result = diff_models(model_a, model_b, rng=np.random.default_rng(seed), n_scenes=scenes,
                             tolerances=tolerances or Tolerances())
    except NotApplicableError as exc:
        raise NotApplicableError(f"{a} and {b}: {exc}") from exc
    except DataError as exc:
        raise DataError(f"{a} and {b}: {exc}") from exc
    if output is not None:
        write_report(Path(output), json.dumps(diff_json(result, str(a), str(b)), indent=2, allow_nan=False) + "\n",
                     inputs)
    return result


def _number(value: float | None) -> float | None:
    return None if value is None or not math.isfinite(value) else float(value)


def diff_json(diff: ModelDiff, a: str, b: str) -> dict[str, Any]:
    """The --json document: verdict, changes (largest first), RIPs, segments, scenes; lengths in mm."""
    return {
        "a": a, "b": b, "verdict": diff.verdict, "same": diff.same,
        "tolerances": {"mm": diff.tolerances.mm, "divergence_nats": diff.tolerances.divergence,
                       "score_nats_per_sample": diff.tolerances.score, "degrees": diff.tolerances.degrees},
        "changes": [{"what": c.what, "value": _number(c.value), "structural": math.isinf(c.value),
                     "tolerance": c.tolerance, "exceeds": c.exceeds, "message": c.message} for c in diff.changes],
        "rips": {"matching": "hungarian on offset distance within each (kind, fiducials, frame)",
                 "pairs": [{"a": r.a, "b": r.b, "label": r.label, "offset_moved_mm": r.offset_moved_mm,
                            "spread_change_mm": r.spread_change_mm, "time_moved": r.time_moved,
                            "time_moved_s": r.time_moved_s, "K_change": r.K_change,
                            "orientation": r.orientation, "orientation_degrees": r.orientation_degrees,
                            "orientation_spread_change_degrees": r.orientation_spread_change_degrees}
                           for r in diff.rips],
                 "removed": [{"a": i, "label": diff.a_labels[i]} for i in diff.pairing.removed],
                 "added": [{"b": j, "label": diff.b_labels[j]} for j in diff.pairing.added],
                 "order_crossed": diff.pairing.crossed},
        "segments": {"pairs": [{"a": s.a, "b": s.b, "anchors": s.anchors, "duration_change_s": s.duration_change_s,
                                "components": list(s.components), "doubles": list(s.doubles),
                                "normalisation": list(s.normalisation), "cauchy_schwarz_nats": s.cauchy_schwarz,
                                "kl_ab_nats": None if s.kl_ab is None else {"value": s.kl_ab[0], "se": s.kl_ab[1]},
                                "kl_ba_nats": None if s.kl_ba is None else {"value": s.kl_ba[0], "se": s.kl_ba[1]},
                                "orientation": _orientation(s)}
                               for s in diff.segments],
                     "unmatched_a": list(diff.unmatched_segments[0]), "unmatched_b": list(diff.unmatched_segments[1])},
        "behaviour": {"scenes": len(diff.scenes), "frechet_median_mm": diff.frechet_median_mm,
                      "cross_recognition_loss": _losses(diff),
                      "per_scene": [{"index": s.index, "frechet_mm": s.frechet_mm,
                                     "scores": {k: _number(v) for k, v in s.scores.items()},
                                     "accepted": dict(s.accepted), "error": s.error} for s in diff.scenes]},
    }


def _orientation(segment: SegmentChange) -> dict[str, Any] | None:
    """A segment's orientation mixtures compared (None when neither model has one)."""
    if segment.orientation is None:
        return None if segment.oriented == (False, False) else {"oriented": list(segment.oriented)}
    o = segment.orientation
    return {"oriented": list(segment.oriented), "how": o.how, "cauchy_schwarz_nats": o.cauchy_schwarz,
            "kl_ab_nats": None if o.kl_ab is None else {"value": o.kl_ab[0], "se": o.kl_ab[1]},
            "kl_ba_nats": None if o.kl_ba is None else {"value": o.kl_ba[0], "se": o.kl_ba[1]},
            "path_degrees": o.path_degrees}


def _losses(diff: ModelDiff) -> dict[str, float | None] | None:
    """nats/sample: how much lower A scores B's paths than its own ("a"), and B A's ("b")."""
    scenes = [s for s in diff.scenes if s.frechet_mm is not None]
    if not scenes:
        return None
    return {"a": _number(cross_recognition_loss(scenes, "a", "b")),
            "b": _number(cross_recognition_loss(scenes, "b", "a"))}


def write_report(path: Path, text: str, inputs: list[Path]) -> None:
    """Write the report atomically, never over one of the inputs."""
    check_output_path(path, inputs)
    write_text_atomic(path, text)
