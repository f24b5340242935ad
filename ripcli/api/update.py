"""Update a model file with new logs: what ``ripcli characterise --update`` runs (ripcli.characterise.update).

Boundary module (no click, no rich). :func:`update_logs` reads the model and the new logs, updates
the model without the old logs, lists the old logs (as the model records them) and the new ones
(name and SHA-256) in its provenance with the seed of this update, and writes the result atomically.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from ripcli.api.characterise import file_sha256
from ripcli.characterise import CharacteriseConfig
from ripcli.characterise.update import Update, update_model
from ripcli.errors import DataError
from ripcli.io import mcap as mcap_io
from ripcli.io.files import check_output_path, output_suffix
from ripcli.io.model_file import load_model, save_model

__all__ = ["update_logs", "update_json"]


def update_logs(model_path: Path, logs: list[Path], *, output: Path | None, seed: int,
                config: CharacteriseConfig, name: str | None = None) -> Update:
    """The model at ``model_path`` updated with ``logs``; ``output`` written atomically (never over an input)."""
    if output is not None:
        check_output_path(output, [model_path, *logs])
        output_suffix(output, (".json",), "model")
    model = load_model(model_path)
    if model.statistics is None:
        raise DataError(f"{model_path}: the model has no update statistics; re-characterise with --updatable "
                        f"(from the old logs), or pass the old logs with the new ones to characterise.")
    demos = [mcap_io.read_demonstration(path) for path in logs]
    new = [{"file": path.name, "sha256": file_sha256(path)} for path in logs]
    old = list(model.provenance.get("logs", []))
    updates = list(model.provenance.get("updates", [])) + [{"logs": new, "seed": seed}]
    try:
        result = update_model(model, demos, config, rng=np.random.default_rng(seed), names=[str(p) for p in logs],
                              provenance={"logs": old + new, "updates": updates})
    except DataError as exc:
        raise type(exc)(f"{model_path}: {exc}") from exc
    if name is not None:
        result = replace(result, model=replace(result.model, name=name))
    if output is not None:
        save_model(output, result.model)
    return result


def update_json(result: Update, output: Path | None) -> dict:
    """--json of an update: the model's size, each segment's update, the notes."""
    model = result.model
    return {"model": None if output is None else str(output), "name": model.name, "n_new": result.n_new,
            "n_demonstrations": None if model.statistics is None else model.statistics.n_demonstrations,
            "n_doubles": model.n_doubles,
            "statistics_doubles": None if model.statistics is None else model.statistics.n_doubles,
            "rips": [{"index": i, "label": r.label, "offset": [float(v) for v in r.offset], "spread": r.spread,
                      "normalised_time": r.normalised_time,
                      **({} if r.orientation_spread is None else {  # an oriented model's (issue 30)
                          "orientation_spread_degrees": r.orientation_spread,
                          "orientation": None if r.orientation is None else [float(v) for v in r.orientation],
                          "orientation_frame": r.orientation_frame})}
                     for i, r in enumerate(model.rips)],
            "segments": [{"index": s.index, "how": s.how, "new_log_likelihood": s.new_log_likelihood,
                          "training_least": s.training_least, "components": list(s.components)}
                         for s in result.segments],
            "rejected": [{"rip": r.rip, "label": r.label, "demonstration": r.demonstration, "reason": r.reason}
                         for r in result.rejected],
            "notes": list(result.notes)}
