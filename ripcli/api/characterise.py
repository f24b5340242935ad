"""Characterise from log files: what ``ripcli characterise`` runs, with paths in and a model out.

Boundary module (no click, no rich). ``characterise_logs`` reads the demonstration logs, warns about
any salvaged from a truncated recording, records each log's name and SHA-256 with the seed in the
model's provenance, and runs ripcli.characterise's ``characterise`` (section 2.1) on them; given an
``output``, it checks that path before the fit (not one of the logs, a ``.json`` name, writable) and
writes the model file atomically after it. ``characterise_manifest`` does that for every behaviour
of a manifest, in a pool (ripcli.api.fleet: local processes or a Dask cluster), writing each model
as soon as its fit is done. ``summary_json`` is the report of one fit (``--json``).
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ripcli.api import fleet
from ripcli.characterise import Characterisation, CharacteriseConfig, Progress, characterise
from ripcli.characterise.fit_rate import MAX_FIT_SAMPLES, fit_stride, for_the_fit
from ripcli.characterise.update import check_updatable_config, with_statistics
from ripcli.core.demonstration import Demonstration
from ripcli.errors import RipcliError, RipcliWarning
from ripcli.io import mcap as mcap_io
from ripcli.io.files import check_output_path, make_output_directory, output_suffix
from ripcli.io.manifest import resolve
from ripcli.io.model_file import dumps_model, model_from_text, save_model

__all__ = ["Fitting", "characterise_logs", "characterise_manifest", "file_sha256", "fit_task", "summary_json"]


def characterise_logs(logs: Sequence[Path], *, name: str, seed: int, config: CharacteriseConfig,
                      output: Path | None = None, warn: Callable[[str], None] | None = None,
                      callback: Callable[[Progress], None] | None = None,
                      sources: Sequence[str | Path] = (), updatable: bool = False,
                      max_fit_samples: int = MAX_FIT_SAMPLES) -> Characterisation:
    """Read the logs and characterise them: one model, the same whether alone or from a manifest.

    ``seed`` seeds every random choice (``np.random.default_rng(seed)``) and is kept in the provenance
    with each log's file name and SHA-256. ``output``: the model file, checked before the fit and
    written (atomically) after it; None writes nothing. ``warn`` hears what the fit's caller should be
    told about the logs (default: a RipcliWarning); ``callback`` hears characterise's Progress.
    ``sources``: the command's other inputs (the ``--logs-from`` list), which ``output`` must not name.
    ``updatable``: the model carries the statistics ``characterise --update`` needs (format 1.7).
    ``max_fit_samples``: a log longer than this is fitted on 1 sample in k (ripcli.characterise.fit_rate),
    decimated as it is read, so one log at full rate is in memory at a time.
    """
    if output is not None:
        check_output_path(output, [*logs, *sources])
        output_suffix(output, (".json",), "model")  # a mistyped `-o demo.mcap` must not replace a log
    if updatable:
        check_updatable_config(config)
    result, demos = _fit(logs, name=name, seed=seed, config=config, warn=warn or _warning, callback=callback,
                         max_fit_samples=max_fit_samples)
    if updatable:
        result = replace(result, model=with_statistics(result, config, demos))
    if output is not None:
        save_model(output, result.model)
    return result


def _fit(logs: Sequence[Path], *, name: str, seed: int, config: CharacteriseConfig,
         warn: Callable[[str], None], callback: Callable[[Progress], None] | None,
         max_fit_samples: int = MAX_FIT_SAMPLES) -> tuple[Characterisation, list[Demonstration]]:
    demos, strides = [], []
    for path in logs:  # one log at full rate at a time: a long one is decimated for the fit as it is read
        demo = mcap_io.read_demonstration(path)
        if demo.metadata.get("salvaged"):
            warn(f"{path}: salvaged from a truncated recording ({demo.n_samples} samples, "
                 f"{demo.duration:.3f} s); it may end before the behaviour does")
        fitted = for_the_fit(demo, max_fit_samples)
        strides.append(fit_stride(demo.n_samples, max_fit_samples))
        if fitted is not demo:
            warn(f"{path}: {demo.n_samples:,} samples; the fit reads 1 sample in {strides[-1]} "
                 f"({fitted.n_samples:,}, at most {max_fit_samples:,} a log)")
        del demo
        demos.append(fitted)
    provenance = {"logs": [{"file": path.name, "sha256": file_sha256(path),
                            **({"fit_stride": stride} if stride > 1 else {})}
                           for path, stride in zip(logs, strides, strict=True)], "seed": seed}
    return characterise(demos, config, rng=np.random.default_rng(seed), name=name,
                        names=[str(p) for p in logs], provenance=provenance, callback=callback), demos


def _warning(message: str) -> None:
    warnings.warn(message, RipcliWarning, stacklevel=3)


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex), read in 1 MiB blocks: a log's fingerprint in the provenance."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


# ------------------------------------------------------------------------- a manifest: many behaviours

@dataclass(frozen=True)
class Fitting:
    """What every behaviour's fit shares (sent once per worker)."""

    config: CharacteriseConfig
    seed: int
    cwd: str  # the client's: relative log paths are read from here, wherever the worker runs


def fit_task(item: tuple[str, tuple[str, ...], str], fitting: Fitting) -> dict[str, Any]:
    """One behaviour of a manifest: its model and summary, or its error (a local or Dask worker)."""
    name, logs, output = item
    messages: list[str] = []
    outcome: dict[str, Any] = {"behaviour": name, "model": output, "summary": None, "error": None}
    with warnings.catch_warnings(record=True) as caught:  # shown by the client
        warnings.simplefilter("always", RipcliWarning)
        try:
            result = characterise_logs([Path(resolve(log, fitting.cwd)) for log in logs], name=name,
                                       seed=fitting.seed, config=fitting.config, warn=messages.append)
            # the model travels as its file's text: a model holds read-only views that do not pickle
            outcome["summary"], outcome["text"] = summary_json(result, Path(output)), dumps_model(result.model)
        except RipcliError as exc:
            outcome["error"] = f"{name}: {exc}"
    found = messages + [str(w.message) for w in caught if issubclass(w.category, RipcliWarning)]
    outcome["warnings"] = [f"{name}: {message}" for message in found]  # which behaviour, with --jobs interleaving
    return outcome


def characterise_manifest(behaviours: Sequence[tuple[str, Sequence[str]]], out_dir: Path, fitting: Fitting, *,
                          jobs: int, scheduler: str | None,
                          on_done: Callable[[dict[str, Any]], None],
                          sources: Sequence[str | Path] = ()) -> list[dict[str, Any]]:
    """Fit every behaviour (name, its logs) of a manifest into ``out_dir``/name.json, ``jobs`` at a time
    in local processes or on the Dask cluster at ``scheduler``; each model file is written as soon as
    its fit is done, then ``on_done`` hears its outcome.

    An outcome: ``behaviour``, ``model`` (its path), ``summary`` (:func:`summary_json`, None on error),
    ``error`` (one line naming the behaviour, or None) and ``warnings`` (each naming the behaviour).
    Returns the outcomes in manifest order. ``out_dir`` is made (and probed once) before any fit;
    no model path may name a log or one of ``sources`` (the manifest itself: `-o .` beside it).
    """
    targets = [out_dir / f"{name}.json" for name, _ in behaviours]
    if out_dir.is_dir():  # every model path against every input, before the directory is touched
        for target, (_, logs) in zip(targets, behaviours, strict=True):
            check_output_path(target, [*logs, *sources], writable=False)
    make_output_directory(out_dir)  # before any fit: not one "cannot write" per behaviour after all of them
    items = []
    for target, (name, logs) in zip(targets, behaviours, strict=True):
        check_output_path(target, [*logs, *sources], writable=False)  # the directory was probed once, above
        items.append((name, tuple(logs), str(target)))

    def finished(index: int, outcome: dict[str, Any]) -> None:
        if outcome["error"] is None:
            try:
                save_model(outcome["model"], model_from_text(outcome.pop("text"), source=outcome["model"]))
            except RipcliError as exc:
                outcome["summary"], outcome["error"] = None, f"{outcome['behaviour']}: {exc}"
        on_done(outcome)

    def failed(item: tuple[str, tuple[str, ...], str], exc: BaseException) -> dict[str, Any]:
        reason = "every Dask worker that fitted it died" if fleet.is_killed_worker(exc) else \
            f"internal error ({type(exc).__name__}: {exc}) - this is a bug in ripcli; please report it"
        return {"behaviour": item[0], "model": item[2], "summary": None, "error": f"{item[0]}: {reason}",
                "warnings": []}

    with fleet.open_pool(min(jobs, len(items)), scheduler) as pool:
        return list(pool.map(fit_task, items, fitting, on_done=finished, on_error=failed))


def summary_json(result: Characterisation, output: Path) -> dict[str, Any]:
    """One fit's report for ``--json``: the model's RIPs, every candidate's verdict, every segment."""
    model = result.model
    kept_index = {id(rip): i for i, rip in enumerate(result.kept)}
    return {
        "model": str(output),
        "name": model.name,
        "n_dims": model.n_dims,
        "n_doubles": model.n_doubles,
        "threshold_spread_m": float(np.sqrt(result.threshold)),
        "rips": [{"index": i, "kind": rip.kind, "fiducials": list(rip.fiducials), "offset": list(rip.offset),
                  "K": rip.K, "spread": rip.spread, "normalised_time": rip.normalised_time, "frame": rip.frame,
                  **({"found_by": "orientation"} if rip.by_orientation else {})}
                 for i, rip in enumerate(model.rips)],
        "candidates": [{"fiducials": list(v.rip.fiducials), "kind": v.rip.kind, "frame": v.rip.frame,
                        "kept": v.kept,
                        "rip": kept_index.get(id(v.rip)), "reason": v.reason,
                        "spread": float(v.rip.spread),
                        "normalised_time": float(np.mean(v.rip.normalised_times)),
                        **({"found_by": "orientation", "orientation_spread_degrees": v.rip.orientation_spread}
                           if v.rip.orientation_spread is not None else {})} for v in result.verdicts],
        "segments": [{"index": i, "start_rip": s.start_rip, "end_rip": s.end_rip, "normalisation": s.kind,
                      "duration_mean": s.duration_mean, "n_components": s.mixture.n_components,
                      "converged": fit.converged}
                     for i, (s, fit) in enumerate(zip(model.segments, result.fits, strict=True))],
    }
